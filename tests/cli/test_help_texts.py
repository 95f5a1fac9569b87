"""Every option of every subcommand says what it does in ``--help`` (issue 19)."""

import argparse

from reverb_twin.cli import build_parser


def _parsers(parser: argparse.ArgumentParser, prog: str):
    yield prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, f"{prog} {name}")


def _missing_help(parser: argparse.ArgumentParser) -> list[str]:
    return [
        "/".join(action.option_strings) or action.dest
        for action in parser._actions
        if not isinstance(action, argparse._HelpAction | argparse._SubParsersAction)
        and not (action.help or "").strip()
    ]


def test_every_option_of_every_subcommand_has_help():
    missing = {
        prog: names
        for prog, parser in _parsers(build_parser(), "reverb-twin")
        if (names := _missing_help(parser))
    }
    assert missing == {}


def test_the_walk_sees_every_subcommand_and_can_fail():
    progs = {prog for prog, _ in _parsers(build_parser(), "reverb-twin")}
    assert {"reverb-twin evaluate", "reverb-twin train", "reverb-twin power"} <= progs
    bare = argparse.ArgumentParser()
    bare.add_argument("--quiet", action="store_true")
    assert _missing_help(bare) == ["--quiet"]
