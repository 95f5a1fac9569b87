"""`reverb-twin reproduce` on a small scale: files, consistency, determinism, resume, refusal."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from reverb_twin import cli
from reverb_twin.agents import load_policy, shipped_policy_path
from reverb_twin.core.loading import load_config
from reverb_twin.results.errors import ResultsConflictError
from reverb_twin.results.storage import read_manifest, scheme_records
from reverb_twin.results.summaries import read_summary
from reverb_twin.results.tables import read_table
from reverb_twin.simulation import montecarlo
from reverb_twin.studies import reproduce

RUNS = 12
SCHEMES = reproduce.REPRODUCE_SCHEMES  # the paper's five, optimal and energy
FILES = [
    "manifest.json",
    *[f"episodes/{s}.parquet" for s in SCHEMES],
    "summary.csv",
    "summary.json",
    "state_space.npz",
    "report.md",
    "fig3_trajectories.png",
    "fig3_state_space.png",
    "fig4_power_mrmse.png",
    "fig5_uncertainty_evolution.png",
    "fig_optimality_gap.png",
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


@pytest.mark.slow
def test_every_file_is_written_and_recorded(results):
    for name in FILES:
        assert (results / name).is_file(), name
    records = scheme_records(read_manifest(results))
    assert list(records) == list(SCHEMES)
    assert records["reverb"].files.keys() == {
        "episodes/reverb.parquet",
        "trajectories/reverb.npz",
        "state_space.npz",
    }
    assert all(r.rows == RUNS and r.run_range == (0, RUNS) for r in records.values())
    assert list(SCHEMES) == [
        "reverb",
        "perfect",
        "cost",
        "error",
        "traditional",
        "optimal",
        "energy",
    ]


@pytest.mark.slow
def test_reverb_alone_is_scored_against_the_shadows_and_keeps_the_gap_runs(results):
    m = load_config().network.n_sensors
    for scheme in SCHEMES:
        columns = read_table(results / "episodes" / f"{scheme}.parquet")
        assert ("gap_own_max_w" in columns) == (scheme == "reverb"), scheme
        with np.load(results / "trajectories" / f"{scheme}.npz") as data:
            runs = {key.split("/")[0] for key in data.files if key.startswith("run_")}
            assert data["sensor_measures"].shape == (m, 2)
            assert ("run_0/shadow_optimal_power" in data.files) == (scheme == "reverb")
            assert {"run_0/order", "run_0/order_power"} <= set(data.files)
        assert len(runs) == (RUNS if scheme == "reverb" else 1)  # GAP_RUNS = 20 > RUNS
    assert "## Optimality gap (REVERB's runs)" in (results / "report.md").read_text()


@pytest.mark.slow
def test_summary_agrees_with_episodes(results):
    summary = read_summary(results)
    for scheme in SCHEMES:
        mine = read_table(results / "episodes" / f"{scheme}.parquet")
        assert len(mine["run"]) == RUNS == summary[scheme]["n_runs"]
        for metric, column in (
            ("steps", "steps"),
            ("power_sum_w", "power_sum_w"),
            ("mrmse_position", "rmse_position"),
        ):
            assert summary[scheme][metric]["mean"] == pytest.approx(
                np.mean(mine[column]), rel=1e-9, abs=1e-15
            )
        assert summary[scheme]["success_rate"]["mean"] == pytest.approx(np.mean(mine["success"]))


@pytest.mark.slow
def test_same_seed_gives_identical_files(results, tmp_path):
    again = _reproduce(tmp_path / "again")
    for name in (
        *[f"episodes/{s}.parquet" for s in SCHEMES],
        "summary.csv",
        "summary.json",
        "fig4_power_mrmse.png",
        "fig3_trajectories.png",
    ):
        assert (results / name).read_bytes() == (again / name).read_bytes(), name
    for name in ("state_space.npz", *[f"trajectories/{s}.npz" for s in SCHEMES]):
        assert _same_npz(results / name, again / name), name


class _LastFirst:
    """A two-worker backend in this process that records the schemes of each call's tasks and
    hands the results back last first."""

    name, workers = "local", 2

    def __init__(self) -> None:
        self.calls: list[list[str]] = []

    def run_unordered(self, fn, tasks):
        self.calls.append([t.scheme for t in tasks])
        return reversed([(i, fn(t)) for i, t in enumerate(tasks)])

    def close(self) -> None:
        pass


def test_all_schemes_share_the_workers_and_are_recorded_in_their_order(results, tmp_path):
    """Every scheme's chunks go to the backend at once (no worker idles while one scheme's last
    chunk runs); the last scheme's chunks arrive first, yet the manifest and the tables list the
    schemes in order, and every file is the one a run in this process writes."""
    backend = _LastFirst()
    out = _reproduce(tmp_path / "last first", backend=backend)
    assert len(backend.calls) == 1 and set(backend.calls[0]) == set(SCHEMES)
    assert list(read_manifest(out)["completed"]) == list(SCHEMES)
    for name in (*[f"episodes/{s}.parquet" for s in SCHEMES], "summary.csv", "summary.json"):
        assert (out / name).read_bytes() == (results / name).read_bytes(), name
    for name in ("state_space.npz", *[f"trajectories/{s}.npz" for s in SCHEMES]):
        assert _same_npz(out / name, results / name), name


@pytest.mark.slow
def test_resume_after_an_interruption_matches_an_uninterrupted_run(results, tmp_path, monkeypatch):
    real = montecarlo.run_chunk
    schemes = []

    def interrupted(task):  # in this process, the chunks run scheme by scheme
        if task.scheme not in schemes:
            schemes.append(task.scheme)
        if len(schemes) == 3:
            raise KeyboardInterrupt
        return real(task)

    out = tmp_path / "interrupted"
    monkeypatch.setattr(montecarlo, "run_chunk", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _reproduce(out)
    done = list(read_manifest(out)["completed"])
    assert done == list(SCHEMES[:2])
    kept = {s: (out / "episodes" / f"{s}.parquet").read_bytes() for s in done}

    monkeypatch.setattr(montecarlo, "run_chunk", real)
    _reproduce(out, resume=True)
    for scheme, data in kept.items():  # verified and kept, not rerun
        assert (out / "episodes" / f"{scheme}.parquet").read_bytes() == data
    for name in (*FILES[1 : 1 + len(SCHEMES)], "summary.csv", "summary.json"):
        assert (out / name).read_bytes() == (results / name).read_bytes(), name
    assert _same_npz(out / "state_space.npz", results / "state_space.npz")


@pytest.mark.slow
def test_a_folder_of_another_config_is_refused_unless_forced(results, tmp_path):
    out = _reproduce(tmp_path / "other", schemes=["perfect"])
    other = load_config().with_overrides({"twin.max_sensors": 4})
    with pytest.raises(ResultsConflictError, match="different experiment"):
        _reproduce(out, schemes=["perfect"], config=other)
    _reproduce(out, schemes=["perfect"], config=other, force=True)
    assert read_manifest(out)["config"]["twin"]["max_sensors"] == 4


@pytest.mark.slow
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


@pytest.mark.slow
def test_plot_redraws_from_saved_results(results, tmp_path, capsys):
    figure = results / "fig4_power_mrmse.png"
    before = figure.read_bytes()
    figure.unlink()
    assert cli.main(["plot", str(results)]) == 0
    assert figure.read_bytes() == before
    assert "fig4_power_mrmse.png" in capsys.readouterr().out


@pytest.mark.slow
def test_shipped_policies_drive_a_small_reproduction(tmp_path):
    out = reproduce.reproduce(
        tmp_path / "shipped",
        runs=5,
        schemes=["reverb", "perfect", "optimal", "energy"],
        progress=False,
        log=lambda _: None,
    )
    summary = json.loads((out / "summary.json").read_text())["schemes"]
    records = scheme_records(read_manifest(out))
    for scheme in ("reverb", "optimal", "energy"):  # each its own trained policy
        assert summary[scheme]["success_rate"]["mean"] == 1.0, scheme
        assert "PPO" in records[scheme].controller
    for scheme in ("optimal", "energy"):  # trained for that scheme, as the others are
        policy = load_policy(shipped_policy_path(scheme), load_config(), scheme)
        assert policy.meta["scheme"] == scheme and policy.meta["seed"] == 0


@pytest.mark.slow
def test_resume_after_sigkill_loses_nothing(tmp_path):
    """Kill the real command after its first scheme, then resume: equal to an unbroken run."""
    import signal
    import subprocess
    import sys
    import time

    schemes = ["perfect", "error", "cost"]
    args = ["reproduce", "--runs", "60", "--seed", "2", "--heuristic", "--quiet"]
    args += ["--schemes", *schemes]
    killed = tmp_path / "killed"
    command = [sys.executable, "-m", "reverb_twin.cli", *args, "--out", str(killed)]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if read_manifest(killed)["completed"]:
                break
        except (FileNotFoundError, ValueError):
            pass
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = list(read_manifest(killed)["completed"])
    assert 1 <= len(done) < len(schemes)  # killed mid-run, after a scheme was saved
    assert cli.main([*args, "--out", str(killed), "--resume"]) == 0
    whole = tmp_path / "whole"
    assert cli.main([*args, "--out", str(whole)]) == 0
    for name in (*[f"episodes/{s}.parquet" for s in schemes], "summary.csv", "summary.json"):
        assert (killed / name).read_bytes() == (whole / name).read_bytes(), name


@pytest.mark.slow
def test_two_workers_write_what_one_writes(tmp_path, monkeypatch):
    monkeypatch.setattr(montecarlo, "CHUNK_RUNS", 5)  # three chunks per scheme, one short
    schemes = ["reverb", "error"]
    args = ["reproduce", "--runs", str(RUNS), "--seed", "5", "--heuristic", "--quiet"]
    args += ["--schemes", *schemes]
    for workers in ("1", "2"):
        assert cli.main([*args, "--workers", workers, "--out", str(tmp_path / workers)]) == 0
    one, two = tmp_path / "1", tmp_path / "2"
    for name in (*[f"episodes/{s}.parquet" for s in schemes], "summary.csv", "summary.json"):
        assert (one / name).read_bytes() == (two / name).read_bytes(), name
    for name in ("state_space.npz", *[f"trajectories/{s}.npz" for s in schemes]):
        assert _same_npz(one / name, two / name), name
    assert len(read_table(one / "episodes" / "reverb.parquet")["run"]) == RUNS


def test_episodes_too_large_for_the_disk_are_refused_before_anything_is_written(
    tmp_path, monkeypatch
):
    two_schemes = 2 * RUNS * reproduce.EPISODE_BYTES
    usage = reproduce.shutil.disk_usage(tmp_path)
    monkeypatch.setattr(
        reproduce.shutil, "disk_usage", lambda _: usage._replace(free=two_schemes - 1)
    )
    out = tmp_path / "not" / "yet"
    with pytest.raises(ValueError, match=rf"runs = {RUNS} needs about .* GiB of disk for 2"):
        _reproduce(out, schemes=["perfect", "error"])
    assert not out.exists()
    _reproduce(out, schemes=["perfect"])  # one scheme fits
    assert scheme_records(read_manifest(out)).keys() == {"perfect"}


def test_default_schemes_are_those_shipped_for_the_plant():
    from reverb_twin.core.schemes import ABLATION_SWEEP, PAPER_SCHEMES, REPRODUCE_SCHEMES

    said = []
    mountain_car = reproduce.default_schemes("mountain_car", log=said.append)
    assert mountain_car == [*REPRODUCE_SCHEMES, *ABLATION_SWEEP]  # the ablation is shipped too
    assert not said
    assert reproduce.default_schemes("mountain_car", "train") == list(REPRODUCE_SCHEMES)
    assert reproduce.default_schemes("pendulum", log=said.append) == list(PAPER_SCHEMES)
    assert said == [
        "optimal, energy: no shipped policy for pendulum; left out (--train, or --schemes "
        "with --policy SCHEME=FILE, runs them)"
    ]
    assert reproduce.default_schemes("pendulum", "train") == list(REPRODUCE_SCHEMES)


def test_runs_split_evenly_over_the_seeds_or_within_one_run():
    assert reproduce.seed_run_ranges(1000, 5) == [(i * 200, (i + 1) * 200) for i in range(5)]
    assert reproduce.seed_run_ranges(7, 3) == [(0, 2), (2, 4), (4, 7)]
    assert reproduce.seed_run_ranges(1, 1) == [(0, 1)]
    with pytest.raises(ValueError, match=r"runs = 3 is out of range: allowed >= 5"):
        reproduce.seed_run_ranges(3, 5)


@pytest.mark.slow
def test_two_shipped_seeds_split_the_runs_and_resume_verifies_each(tmp_path, monkeypatch):
    """Seed 1 is a copy of seed 0: a run's episode is then the same whichever seed drives it,
    so the split folder's episodes equal a one-seed folder's; the summary gets both seeds and
    their IQM, and a changed seed file makes resume rerun the scheme."""
    import shutil

    from reverb_twin.agents import policy_file
    from reverb_twin.results.summaries import read_seed_summary

    config = load_config()
    folders = {}
    for name, seeds in (("one", (0,)), ("two", (0, 1))):  # shipped folders of one and two seeds
        folders[name] = tmp_path / f"shipped-{name}"
        for scheme in ("perfect", "error"):
            (folders[name] / scheme).mkdir(parents=True)
            for seed in seeds:
                shutil.copy(
                    policy_file.shipped_seed_path(scheme, 0),
                    folders[name] / scheme / f"seed{seed}.zip",
                )
    run = dict(runs=6, schemes=["perfect", "error"], seed=3, config=config, progress=False)
    monkeypatch.setattr(policy_file, "SHIPPED_POLICIES", folders["one"])
    one = reproduce.reproduce(tmp_path / "one", log=lambda _: None, **run)
    monkeypatch.setattr(policy_file, "SHIPPED_POLICIES", folders["two"])
    shipped = folders["two"]
    two = reproduce.reproduce(tmp_path / "two", log=lambda _: None, **run)
    for scheme in ("perfect", "error"):
        # The policy's float32 batch of 3 runs may round its last bit unlike one of 6: the
        # returns agree to 1e-6 relative, every count exactly.
        name = f"episodes/{scheme}.parquet"
        a, b = read_table(one / name), read_table(two / name)
        assert a.keys() == b.keys()
        for k in a:
            same = np.allclose if a[k].dtype.kind == "f" else np.array_equal
            assert same(a[k], b[k], **({"rtol": 1e-6} if same is np.allclose else {})), k
        parts = scheme_records(read_manifest(two))[scheme].parts
        assert [(p.seed, p.run_range) for p in parts] == [(0, (0, 3)), (1, (3, 6))]
    seeds = read_seed_summary(two)
    assert seeds["perfect"]["seeds"] == [0, 1]
    assert seeds["perfect"]["per_seed"]["0"]["n_runs"] == 3
    assert set(seeds["perfect"]["aggregate"]["steps"]) == {"mean", "low", "high"}
    assert read_seed_summary(one)["perfect"]["seeds"] == [0]
    text = (two / "report.md").read_text()
    assert "## Across training seeds" in text and "Perfect, seed 1" in text
    # With seed 1 gone, seed 0 alone would drive every run of Perfect: that scheme reruns.
    (shipped / "perfect" / "seed1.zip").unlink()
    said = []
    reproduce.reproduce(two, resume=True, log=said.append, **run)
    assert any(s.startswith("rerunning perfect: its runs were driven by other") for s in said)
    assert any("error verified complete" in s for s in said)
