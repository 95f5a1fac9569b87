"""A command that trains, without the train extra installed, is refused at once: one line
naming the extra, exit 2, nothing written."""

from __future__ import annotations

import pytest

from reverb_twin.agents import training_extra
from reverb_twin.agents.training_extra import MissingExtraError, require_training
from reverb_twin.cli import main

MISSING = "reverb_twin_no_such_package"


@pytest.fixture
def without_training(monkeypatch):
    """As if one training package were not installed."""
    monkeypatch.setattr(training_extra, "TRAINING_PACKAGES", ("torch", MISSING))


def test_installed_training_packages_pass():
    require_training("reverb-twin train")


def test_a_missing_package_names_the_extra(without_training):
    with pytest.raises(MissingExtraError) as err:
        require_training("reverb-twin train")
    message = str(err.value)
    assert message.startswith("reverb-twin train trains PPO, which needs the train extra")
    assert f"({MISSING} not installed)" in message
    assert message.endswith("pip install 'reverb-twin[train]' -c constraints.txt")
    assert isinstance(err.value, ValueError)  # the CLI's exit 2


@pytest.mark.parametrize(
    "argv, what",
    [
        (["train", "--scheme", "reverb", "--out"], "reverb-twin train"),
        (["reproduce", "--train", "--runs", "2", "--out"], "reproduce --train"),
    ],
)
def test_the_cli_refuses_with_exit_2_before_writing(without_training, tmp_path, capsys, argv, what):
    out = tmp_path / "out"
    assert main([*argv, str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"reverb-twin: error: {what} trains PPO")
    assert "pip install 'reverb-twin[train]' -c constraints.txt" in err
    assert not out.exists()


def test_a_sweep_that_trains_is_refused_before_writing(without_training, tmp_path, capsys):
    spec = tmp_path / "sweep.toml"
    spec.write_text('schemes = ["reverb"]\nseeds = [0]\nruns = 2\n', encoding="utf-8")  # trains
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("reverb-twin: error: a sweep with controller = 'train' trains PPO")
    assert "pip install 'reverb-twin[train]' -c constraints.txt" in err
    assert not out.exists()
