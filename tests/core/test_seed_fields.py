"""Every seed a user can give, a config field, a spec entry or a command-line option, is refused
in one line naming it and its range when numpy's generators, our int64 tables or the libraries
we seed would not take it (issue 18). The fields are found, not listed: a new ``*_seed`` field,
spec key or ``--*seed*`` option is covered as it is added."""

from __future__ import annotations

import argparse
import dataclasses
import re
import typing

import pytest

from reverb_twin.cli import build_parser
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.config.schema import Config
from reverb_twin.core.loading import load_config
from reverb_twin.studies.calibration import load_calibration_spec
from reverb_twin.studies.calibration import spec as calibration_spec
from reverb_twin.studies.specs import SpecError
from reverb_twin.studies.sweep import load_spec
from reverb_twin.studies.sweep import spec as sweep_spec
from tiny_specs import CALIBRATION_SPEC, SWEEP_SPEC

INT64_MAX = 2**63 - 1
BAD = [-1, 2**63, 2**64, 2**200]
REFUSAL = r" = \S+ is out of range: allowed \[0, (\d+)\]"  # a long value is cut short


def _config_seed_fields() -> list[str]:
    sections = typing.get_type_hints(Config)
    return [
        f"{name}.{f.name}"
        for name, section in sections.items()
        for f in dataclasses.fields(section)
        if f.name.endswith("_seed")
    ]


def _spec_seed_keys(module) -> list[str]:
    return [key for key in module.KEYS if "seed" in key]


def test_the_seed_fields_are_found():
    assert {"network.layout_seed", "ppo.select_seed"} <= set(_config_seed_fields())
    assert _spec_seed_keys(sweep_spec) == ["seeds", "eval_seed"]
    assert _spec_seed_keys(calibration_spec) == ["eval_seed", "sampler_seed"]


@pytest.mark.parametrize("field", _config_seed_fields())
def test_a_config_seed_out_of_range_is_refused_naming_the_field(field):
    for value in BAD:
        with pytest.raises(ConfigError, match=rf"^{re.escape(field)}{REFUSAL}") as got:
            load_config(overrides={field: value})
        high = int(got.value.args[0].split("allowed [0, ")[1].split("]")[0])
        assert high <= INT64_MAX
    load_config(overrides={field: high})  # the top of the range is taken


@pytest.mark.parametrize(
    ("load", "body", "key"),
    [(load_spec, SWEEP_SPEC, k) for k in _spec_seed_keys(sweep_spec)]
    + [(load_calibration_spec, CALIBRATION_SPEC, k) for k in _spec_seed_keys(calibration_spec)],
)
def test_a_spec_seed_out_of_range_is_refused_naming_the_file_and_key(tmp_path, load, body, key):
    path = tmp_path / "spec.toml"
    body = "".join(line for line in body.splitlines(True) if not line.startswith(f"{key} ="))
    for value in BAD:
        given, where = ([value], f"{key}[0]") if key == "seeds" else (value, key)
        path.write_text(f"{key} = {given}\n{body}", encoding="utf-8")
        with pytest.raises(SpecError, match=rf"^{re.escape(f'{path}: {where}')}{REFUSAL}"):
            load(path)


def _seed_options() -> list[tuple[str, str, argparse.Action]]:
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [
        (command, action.option_strings[0], action)
        for command, sub in commands.choices.items()
        for action in sub._actions
        if "seed" in action.dest and action.option_strings
    ]


def test_the_seed_options_are_found():
    found = {(command, option) for command, option, _ in _seed_options()}
    assert {("reproduce", "--seed"), ("train", "--seed"), ("evaluate", "--seed")} <= found


@pytest.mark.parametrize(
    "option", _seed_options(), ids=lambda o: f"{o[0]} {o[1]}" if isinstance(o, tuple) else ""
)
def test_a_seed_option_out_of_range_is_refused_naming_the_option(option):
    _, flag, action = option
    for value in BAD:
        with pytest.raises(argparse.ArgumentError, match=rf"^{re.escape(flag)}{REFUSAL}"):
            action.type(str(value))
