"""A scheme registered in a user's module trains, saves, loads, evaluates and reproduces,
through the CLI with ``--import`` (in a fresh process, so the registry of this one stays the
paper's) and through the ``reverb_twin.plugins`` entry-point group."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from conftest import PLAIN_TRAINING
from reverb_twin import plugins
from reverb_twin.core import schemes

HERE = Path(__file__).resolve().parent
TINY = ["--set", "ppo.n_envs=2", "--set", "ppo.n_steps=64", "--set", "ppo.batch_size=64"]
TINY += ["--set", "ppo.n_epochs=1", "--set", "plant.max_episode_steps=60"]


def _cli(*argv: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(HERE))
    return subprocess.run(
        [sys.executable, "-m", "reverb_twin", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


@pytest.mark.slow
def test_a_users_scheme_end_to_end_through_the_cli(tmp_path):
    policies = tmp_path / "policies"
    done = _cli(
        "train", "--scheme", "two_nearest", "--timesteps", "256", "--eval-episodes", "2",
        "--out", str(policies), "--quiet", "--import", "plugin_scheme", *TINY,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "two_nearest: 2 episodes" in done.stdout
    policy = policies / "two_nearest.zip"
    done = _cli(
        "--import", "plugin_scheme", "evaluate", "--scheme", "two_nearest", "--episodes", "3",
        "--policy", str(policy), "--quiet", *TINY,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    out = tmp_path / "results"
    done = _cli(
        "--import", "plugin_scheme", "reproduce", "--runs", "3", "--schemes", "two_nearest",
        "error", "--policy", f"two_nearest={policy}", "--heuristic", "--quiet", "--out",
        str(out), *TINY,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())["schemes"]
    assert summary["two_nearest"]["sensors_per_qi"]["mean"] <= 2
    assert "Two nearest" in (out / "report.md").read_text()
    # Without the import the scheme is unknown, and its policy file says how to register it.
    done = _cli("evaluate", "--scheme", "error", "--policy", str(policy), "--quiet")
    assert done.returncode == 2 and "--import MODULE" in done.stderr


@pytest.mark.slow
def test_an_unimportable_module_is_a_clear_error():
    done = _cli("--import", "no_such_module_here", "config")
    assert done.returncode == 2
    assert done.stderr.strip().startswith("reverb-twin: error: --import no_such_module_here")


def test_entry_point_plugins_are_loaded(monkeypatch):
    entry = metadata.EntryPoint(name="demo", value="plugin_scheme", group=plugins.GROUP)
    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group: [entry])
    monkeypatch.syspath_prepend(str(HERE))
    try:
        assert plugins.load_entry_points() == ["demo"]
        assert schemes.display_name("two_nearest") == "Two nearest"
    finally:
        schemes.SCHEME_REGISTRY.pop("two_nearest", None)
        sys.modules.pop("plugin_scheme", None)
    broken = metadata.EntryPoint(name="bad", value="no_such_module_here", group=plugins.GROUP)
    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group: [broken])
    with pytest.raises(ValueError, match="plugin 'bad'"):
        plugins.load_entry_points()


@pytest.mark.slow
def test_a_users_scheme_end_to_end_through_the_python_api(tmp_path, monkeypatch):
    """Register, train, save, load, evaluate and reproduce, all in this process."""
    from reverb_twin.agents import load_policy
    from reverb_twin.agents.ppo import train
    from reverb_twin.core.loading import load_config
    from reverb_twin.studies.evaluation import evaluate_controller
    from reverb_twin.studies.reproduce import reproduce

    monkeypatch.syspath_prepend(str(HERE))
    import plugin_scheme  # noqa: F401  (registers two_nearest)

    try:
        small = {"ppo.n_envs": 2, "ppo.n_steps": 64, "ppo.batch_size": 64, "ppo.n_epochs": 1}
        small |= PLAIN_TRAINING
        config = load_config(overrides=small)
        policy = train("two_nearest", config, total_timesteps=128, progress=False)
        path = policy.save(tmp_path / "two_nearest.zip")
        loaded = load_policy(path, config, "two_nearest")
        assert loaded.meta["total_timesteps"] == policy.meta["total_timesteps"]
        summary = evaluate_controller("two_nearest", loaded, config, 3, progress=False)
        assert summary["sensors_per_qi"]["mean"] <= 2
        out = reproduce(
            tmp_path / "results",
            runs=3,
            schemes=["two_nearest"],
            controller="heuristic",
            config=config,
            progress=False,
            log=lambda _: None,
            policy_files={"two_nearest": path},
        )
        assert "Two nearest" in (out / "report.md").read_text()
    finally:
        schemes.SCHEME_REGISTRY.pop("two_nearest", None)
        sys.modules.pop("plugin_scheme", None)
