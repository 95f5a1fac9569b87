"""`reverb-twin reproduce` on a small scale: files, consistency, determinism, resume, refusal."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from reverb_twin import cli
from reverb_twin.config import SCHEMES, Config
from reverb_twin.experiments import montecarlo, reproduce
from reverb_twin.experiments.metrics import read_episodes, read_summary
from reverb_twin.experiments.storage import ResultsConflictError, read_manifest

RUNS = 12
FILES = [
    "manifest.json",
    "episodes.csv",
    "summary.csv",
    "summary.json",
    "state_space.npz",
    "report.md",
    "fig3_trajectories.png",
    "fig3_state_space.png",
    "fig4_power_mrmse.png",
    "fig5_uncertainty_evolution.png",
    *[f"trajectories/{s}.npz" for s in SCHEMES],
]


def _reproduce(out: Path, **kwargs) -> Path:
    kwargs.setdefault("controller", "heuristic")
    return reproduce.reproduce(out, runs=RUNS, seed=5, progress=False, log=lambda _: None, **kwargs)


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    return _reproduce(tmp_path_factory.mktemp("first"))


def _npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def _same_npz(a: Path, b: Path) -> bool:
    x, y = _npz(a), _npz(b)
    return x.keys() == y.keys() and all(
        np.array_equal(x[k], y[k], equal_nan=x[k].dtype.kind == "f") for k in x
    )


def test_every_file_is_written(results):
    for name in FILES:
        assert (results / name).is_file(), name
    assert read_manifest(results)["completed"] == list(SCHEMES)


def test_summary_agrees_with_episodes(results):
    rows = read_episodes(results)
    summary = read_summary(results)
    for scheme in SCHEMES:
        mine = [r for r in rows if r["scheme"] == scheme]
        assert len(mine) == RUNS == summary[scheme]["n_runs"]
        for metric, column in (
            ("steps", "steps"),
            ("power_sum_w", "power_sum_w"),
            ("mrmse_position", "rmse_position"),
        ):
            assert summary[scheme][metric]["mean"] == pytest.approx(
                np.mean([r[column] for r in mine]), rel=1e-9, abs=1e-15
            )
        assert summary[scheme]["success_rate"]["mean"] == pytest.approx(
            np.mean([r["success"] for r in mine])
        )


def test_same_seed_gives_identical_files(results, tmp_path):
    again = _reproduce(tmp_path / "again")
    for name in (
        "episodes.csv",
        "summary.csv",
        "summary.json",
        "fig4_power_mrmse.png",
        "fig3_trajectories.png",
    ):
        assert (results / name).read_bytes() == (again / name).read_bytes(), name
    for name in ("state_space.npz", *[f"trajectories/{s}.npz" for s in SCHEMES]):
        assert _same_npz(results / name, again / name), name


def test_resume_after_an_interruption_matches_an_uninterrupted_run(results, tmp_path, monkeypatch):
    real = montecarlo.run_monte_carlo
    calls = []

    def interrupted(scheme, *args, **kwargs):
        calls.append(scheme)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(scheme, *args, **kwargs)

    out = tmp_path / "interrupted"
    monkeypatch.setattr(reproduce, "run_monte_carlo", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _reproduce(out)
    done = read_manifest(out)["completed"]
    assert done == list(SCHEMES[:2])
    kept = (out / "episodes.csv").read_bytes()
    assert {r["scheme"] for r in read_episodes(out)} == set(done)

    monkeypatch.setattr(reproduce, "run_monte_carlo", real)
    calls.clear()
    _reproduce(out, resume=True)
    assert (out / "episodes.csv").read_bytes().startswith(kept.rstrip(b"\n").rsplit(b"\n")[0])
    for name in ("episodes.csv", "summary.csv", "summary.json"):
        assert (out / name).read_bytes() == (results / name).read_bytes(), name
    assert _same_npz(out / "state_space.npz", results / "state_space.npz")


def test_a_folder_of_another_config_is_refused_unless_forced(results, tmp_path):
    out = _reproduce(tmp_path / "other", schemes=["perfect"])
    other = Config().with_overrides({"twin.max_sensors": 4})
    with pytest.raises(ResultsConflictError, match="different experiment"):
        _reproduce(out, schemes=["perfect"], config=other)
    _reproduce(out, schemes=["perfect"], config=other, force=True)
    assert read_manifest(out)["config"]["twin"]["max_sensors"] == 4


def test_cli_reproduce_refuses_a_conflict_with_exit_code_2(tmp_path, capsys):
    out = tmp_path / "cli"
    args = [
        "reproduce",
        "--runs",
        "3",
        "--schemes",
        "perfect",
        "--heuristic",
        "--quiet",
        "--out",
        str(out),
    ]
    assert cli.main(args) == 0
    assert cli.main([*args, "--set", "twin.max_sensors=4"]) == 2
    assert "different experiment" in capsys.readouterr().err
    assert cli.main([*args, "--set", "twin.max_sensors=4", "--force"]) == 0


def test_plot_redraws_from_saved_results(results, tmp_path, capsys):
    figure = results / "fig4_power_mrmse.png"
    before = figure.read_bytes()
    figure.unlink()
    assert cli.main(["plot", str(results)]) == 0
    assert figure.read_bytes() == before
    assert "fig4_power_mrmse.png" in capsys.readouterr().out


def test_shipped_policies_drive_a_small_reproduction(tmp_path):
    out = reproduce.reproduce(
        tmp_path / "shipped",
        runs=4,
        schemes=["reverb", "perfect"],
        progress=False,
        log=lambda _: None,
    )
    summary = json.loads((out / "summary.json").read_text())["schemes"]
    assert summary["reverb"]["success_rate"]["mean"] == 1.0
    assert "PPO" in read_manifest(out)["policies"]["reverb"]


def test_resume_after_sigkill_loses_nothing(tmp_path):
    """Kill the real command mid-run, then resume: the result equals an uninterrupted run."""
    import signal
    import subprocess
    import sys
    import time

    base = [
        sys.executable,
        "-m",
        "reverb_twin.cli",
        "reproduce",
        "--runs",
        "150",
        "--seed",
        "2",
        "--heuristic",
        "--quiet",
    ]
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [*base, "--out", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if read_manifest(killed)["completed"]:
                break
        except (FileNotFoundError, ValueError, KeyError):
            pass
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = read_manifest(killed)["completed"]
    assert 1 <= len(done) < len(SCHEMES)  # killed mid-run, after a scheme was saved
    subprocess.run(
        [*base, "--out", str(killed), "--resume"],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    whole = tmp_path / "whole"
    subprocess.run(
        [*base, "--out", str(whole)],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    for name in ("episodes.csv", "summary.csv", "summary.json"):
        assert (killed / name).read_bytes() == (whole / name).read_bytes(), name
