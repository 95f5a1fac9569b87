"""A user's module that fails, at import or inside a run, is a one-line error naming the module
or the scheme and the exception, never a traceback (issue 18)."""

from __future__ import annotations

import sys
from importlib import metadata
from pathlib import Path

import pytest

from reverb_twin import cli, plugins
from reverb_twin.core import schemes

HERE = Path(__file__).resolve().parent

RAISES = {
    "RuntimeError": "raise RuntimeError('boom')",
    "KeyError": "{}['missing']",
    "TypeError": "len(3)",
    "AttributeError": "object().nope",
    "ZeroDivisionError": "1 / 0",
    # BaseExceptions that are no Exception: a module that exits, or raises its own.
    "SystemExit": "import sys\nsys.exit(0)",
    "GeneratorExit": "raise GeneratorExit",
    "Halt": "class Halt(BaseException):\n    pass\nraise Halt('stop')",
}


@pytest.fixture
def failing_module(tmp_path, monkeypatch):
    """``make(kind)`` writes a module that raises ``kind`` when imported; returns its name."""
    monkeypatch.syspath_prepend(str(tmp_path))
    made = []

    def make(kind: str) -> str:
        name = f"fails_with_{kind.lower()}"
        (tmp_path / f"{name}.py").write_text(RAISES[kind] + "\n")
        made.append(name)
        return name

    yield make
    for name in made:
        sys.modules.pop(name, None)


@pytest.mark.parametrize("kind", RAISES)
def test_a_module_that_raises_at_import_names_itself_and_the_exception(failing_module, kind):
    name = failing_module(kind)
    with pytest.raises(plugins.PluginError, match=f"^--import {name}: importing it raised {kind}"):
        plugins.import_modules([name])


@pytest.mark.parametrize("kind", RAISES)
def test_an_entry_point_that_raises_names_itself(failing_module, monkeypatch, kind):
    name = failing_module(kind)
    entry = metadata.EntryPoint(name="bad", value=name, group=plugins.GROUP)
    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group: [entry])
    with pytest.raises(plugins.PluginError, match=f"^plugin 'bad' .*raised {kind}"):
        plugins.load_entry_points()


def test_an_entry_point_callable_that_raises_names_itself(monkeypatch):
    entry = metadata.EntryPoint(name="call", value="json:loads", group=plugins.GROUP)
    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group: [entry])
    with pytest.raises(plugins.PluginError, match=r"^plugin 'call' .*calling it raised TypeError"):
        plugins.load_entry_points()  # json.loads() without its argument


@pytest.mark.parametrize("name", ["..evil", ".evil", "evil.", "a..b", "os/path", "", "a b"])
def test_a_name_that_is_not_an_absolute_module_is_refused(name):
    with pytest.raises(plugins.PluginError, match="is not a module name: allowed an absolute"):
        plugins.import_modules([name])
    with pytest.raises(plugins.PluginError, match=r"^imports "):
        plugins.import_modules([name], option="imports")


def test_the_cli_reports_a_module_that_raises_in_one_line(failing_module, capsys):
    name = failing_module("KeyError")
    assert cli.main(["--import", name, "config"]) == 2
    err = capsys.readouterr().err
    assert err == f"reverb-twin: error: --import {name}: importing it raised KeyError: 'missing'\n"
    assert cli.main(["--import", "..evil", "config"]) == 2
    assert "'..evil' is not a module name" in capsys.readouterr().err


def test_a_scheduler_that_raises_inside_a_run_is_one_line_naming_its_scheme(
    monkeypatch, capsys, tmp_path
):
    monkeypatch.syspath_prepend(str(HERE))
    try:
        argv = ["--import", "raising_scheme", "evaluate", "--scheme", "raising", "--episodes"]
        argv += ["1", "--policy", "heuristic", "--quiet", "--workers", "1"]
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1
        assert "scheme 'raising': its scheduler raised ZeroDivisionError" in err
    finally:
        schemes.SCHEME_REGISTRY.pop("raising", None)
        sys.modules.pop("raising_scheme", None)


def test_a_keyboard_interrupt_while_importing_is_not_swallowed(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "interrupted.py").write_text("raise KeyboardInterrupt\n")
    try:
        with pytest.raises(KeyboardInterrupt):
            plugins.import_modules(["interrupted"])
    finally:
        sys.modules.pop("interrupted", None)


def test_the_cli_reports_a_module_that_exits_in_one_line(failing_module, capsys):
    name = failing_module("SystemExit")
    assert cli.main(["--import", name, "config"]) == 2
    err = capsys.readouterr().err
    assert err == f"reverb-twin: error: --import {name}: importing it raised SystemExit: 0\n"


@pytest.mark.parametrize("error", [SystemExit(1), GeneratorExit()])
def test_a_scheduler_that_exits_is_one_line_naming_its_scheme(error):
    def scheduler(*args):
        raise error

    with pytest.raises(
        plugins.PluginError, match=f"^scheme 'x': its scheduler raised {type(error).__name__}"
    ):
        plugins.guarded(scheduler, "x")()
    with pytest.raises(KeyboardInterrupt):
        plugins.guarded(lambda: (_ for _ in ()).throw(KeyboardInterrupt), "x")()
