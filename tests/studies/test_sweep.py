"""Sweeps end to end, on tiny points (512 PPO steps, 50 runs of 30 QIs): the folder format, the
same summary.parquet byte for byte on every backend and worker count and after a kill -9 of the
driver or of a worker and a resume, one point equal to `evaluate_controller`, and policies shared
by the points that differ only in the channel."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from conftest import PLAIN_TRAINING
from reverb_twin.agents import load_policy
from reverb_twin.agents.policy_file import policy_from_bytes
from reverb_twin.cli import main
from reverb_twin.core.loading import load_config
from reverb_twin.results import storage
from reverb_twin.simulation import montecarlo
from reverb_twin.studies.evaluation import evaluate_controller
from reverb_twin.studies.sweep import load_spec, run_sweep
from reverb_twin.studies.sweep.cache import policy_fingerprint

pytestmark = pytest.mark.slow  # whole sweeps: most train their points (PPO), two kill a CLI run

TINY = {
    "ppo.total_timesteps": 512,
    "ppo.n_steps": 64,
    "ppo.n_envs": 8,
    "plant.max_episode_steps": 30,
    **PLAIN_TRAINING,
}
SPEC = (
    'schemes = ["reverb", "error"]\nseeds = [0]\nruns = 50\neval_seed = 1000\n[set]\n'
    + "".join(f'"{k}" = {v}\n' for k, v in TINY.items())
    + '[grid]\n"channel.path_loss_exponent" = [2.0, 2.5, 3.0]\n'
    + '[[points]]\n"twin.max_sensors" = 3\n'
)
"""Four points: three that differ only in the channel, and one of another C."""


def quiet(_: str) -> None:
    pass


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "sweep.toml"
    path.write_text(SPEC, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def reference(spec_path, tmp_path_factory):
    """The sweep run in this process (local, 1 worker), counting the trainings."""
    from reverb_twin.agents import ppo

    calls = []
    real = ppo.train

    def counted(*args, **kwargs):
        calls.append(args[:1])
        return real(*args, **kwargs)

    out = tmp_path_factory.mktemp("reference")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(ppo, "train", counted)
        run_sweep(spec_path, out, workers=1, progress=False, log=quiet)
    return out, calls


def same_results(a: Path, b: Path) -> None:
    for name in ("summary.parquet", "episodes.parquet"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_the_folder_holds_the_documented_tables(reference):
    out, _ = reference
    manifest = json.loads((out / "sweep.json").read_text())
    assert (manifest["format"], manifest["kind"]) == (1, "sweep")
    assert manifest["fields"] == ["channel.path_loss_exponent", "twin.max_sensors"]
    assert [p["overrides"] for p in manifest["points"]] == [
        {"channel.path_loss_exponent": 2.0},
        {"channel.path_loss_exponent": 2.5},
        {"channel.path_loss_exponent": 3.0},
        {"twin.max_sensors": 3},
    ]
    assert set(manifest["completed"]) == {"0", "1", "2", "3"}
    for record in manifest["completed"].values():
        assert storage.sha256_file(out / record["file"]) == record["sha256"]
        assert record["rows"] == 2 * 50

    episodes = pd.read_parquet(out / "episodes.parquet")
    features = ("position", "velocity")
    assert list(episodes.columns) == [
        "point",
        "channel.path_loss_exponent",
        "twin.max_sensors",
        "scheme",
        "seed",
        "run",
        "eval_seed",
        "success",
        "goal_share",
        "steps",
        "power_sum_w",
        "energy_j",
        "sensors_per_qi",
        *[f"rmse_{f}" for f in features],
        "requirement_share",
        "env_return",
        "shaped_return",
    ]
    assert len(episodes) == 4 * 2 * 50
    # Sorted by point, the spec's scheme order, seed and run.
    expected = [(p, s, r) for p in range(4) for s in ("reverb", "error") for r in range(50)]
    assert list(zip(episodes.point, episodes.scheme, episodes.run, strict=True)) == expected
    assert (episodes.seed == 0).all() and (episodes.eval_seed == 1000).all()
    assert episodes["twin.max_sensors"].tolist() == [10] * 300 + [3] * 100
    default = load_config().channel.path_loss_exponent  # point 3 does not set it
    assert episodes["channel.path_loss_exponent"].tolist() == (
        [2.0] * 100 + [2.5] * 100 + [3.0] * 100 + [default] * 100
    )
    assert (episodes.steps <= 30).all()

    summary = pd.read_parquet(out / "summary.parquet")
    assert list(summary.columns) == [
        "point",
        "channel.path_loss_exponent",
        "twin.max_sensors",
        "scheme",
        "metric",
        "mean",
        "low",
        "high",
        "n",
    ]
    metrics = summary[(summary.point == 0) & (summary.scheme == "reverb")].metric.tolist()
    assert metrics[:3] == ["steps", "success_rate", "goal_share"]
    assert "mrmse_position" in metrics and "power_sum_w" in metrics
    assert (summary.n == 50).all()


def test_the_summary_is_the_mean_and_t_interval_of_the_episodes(reference):
    out, _ = reference
    episodes = pd.read_parquet(out / "episodes.parquet")
    summary = pd.read_parquet(out / "summary.parquet").set_index(["point", "scheme", "metric"])
    for (point, scheme), rows in episodes.groupby(["point", "scheme"]):
        x = rows.power_sum_w.to_numpy()
        low, high = (x.mean(), x.mean())  # no spread: the interval is the mean
        if x.std() > 0:
            low, high = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
        got = summary.loc[(point, scheme, "power_sum_w")]
        assert got["mean"] == pytest.approx(x.mean(), rel=1e-12)
        assert (got["low"], got["high"]) == pytest.approx((max(low, 0.0), high), rel=1e-9)
        got = summary.loc[(point, scheme, "mrmse_velocity")]
        assert got["mean"] == pytest.approx(rows.rmse_velocity.mean(), rel=1e-12)


def test_channel_only_points_train_no_new_policy(reference):
    out, calls = reference
    # Two schemes times two configs of what the agent sees (C = 10 and C = 3), not 2 x 4 points.
    assert len(calls) == 4
    policies = json.loads((out / "sweep.json").read_text())["policies"]
    assert len(policies) == 4
    assert sorted((p["scheme"], p["seed"]) for p in policies.values()) == [
        ("error", 0),
        ("error", 0),
        ("reverb", 0),
        ("reverb", 0),
    ]
    spec = load_spec(Path(json.loads((out / "sweep.json").read_text())["spec"]["path"]))
    shared = {policy_fingerprint(p.config, "reverb", 0) for p in spec.points[:3]}
    assert len(shared) == 1
    for fp, record in policies.items():
        assert storage.sha256_file(out / "policies" / f"{fp}.zip") == record["sha256"]


def test_a_point_equals_evaluate_with_the_same_config_policy_and_seed(reference):
    out, _ = reference
    config = load_config(overrides={**TINY, "channel.path_loss_exponent": 2.5})
    path = out / "policies" / f"{policy_fingerprint(config, 'reverb', 0)}.zip"
    want = evaluate_controller(
        "reverb", load_policy(path, config, "reverb"), config, 50, 1000, False
    )
    summary = pd.read_parquet(out / "summary.parquet")
    rows = summary[(summary.point == 1) & (summary.scheme == "reverb")]
    assert set(rows.metric) == set(want) - {"n_runs"}
    for row in rows.itertuples():
        expected = want[row.metric]
        assert (row.mean, row.low, row.high) == pytest.approx(
            (expected["mean"], expected["low"], expected["high"]), rel=1e-12, abs=1e-15
        )
    assert (rows.n == want["n_runs"]).all()


def test_a_policy_moves_between_processes_as_its_file_bytes(reference):
    out, _ = reference
    path = next((out / "policies").glob("*.zip"))
    loaded = load_policy(path)
    again = policy_from_bytes(loaded.to_bytes(), loaded.config, loaded.scheme)
    obs = np.random.default_rng(0).uniform(-1, 1, (16, loaded.obs_mean.size))
    np.testing.assert_array_equal(again.act(obs), loaded.act(obs))
    assert again.to_bytes() == loaded.to_bytes()


def test_two_local_workers_give_the_same_results(spec_path, reference, tmp_path):
    run_sweep(spec_path, tmp_path, workers=2, progress=False, log=quiet)
    same_results(reference[0], tmp_path)


@pytest.fixture(scope="module")
def dask_scheduler():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        yield cluster.scheduler_address


def test_a_dask_cluster_gives_the_same_results(spec_path, reference, dask_scheduler, tmp_path):
    run_sweep(
        spec_path, tmp_path, backend="dask", scheduler=dask_scheduler, progress=False, log=quiet
    )
    same_results(reference[0], tmp_path)


def test_resume_reruns_what_no_longer_matches_and_says_why(spec_path, reference, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(reference[0], out)
    manifest = json.loads((out / "sweep.json").read_text())
    with (out / "points" / "1.parquet").open("ab") as handle:
        handle.write(b"x")
    (out / "points" / "3.parquet").unlink()
    damaged = next(fp for fp, p in manifest["policies"].items() if p["scheme"] == "error")
    (out / "policies" / f"{damaged}.zip").write_bytes(b"not a policy")
    said = []
    run_sweep(spec_path, out, workers=1, progress=False, resume=True, log=said.append)
    assert any("rerunning point 1" in s and "sha256 differs" in s for s in said)
    assert any("rerunning point 3" in s and "is missing" in s for s in said)
    assert any(s.startswith("retraining error seed 0") for s in said)
    same_results(reference[0], out)
    # A finished sweep resumes with nothing to do.
    manifest = json.loads((out / "sweep.json").read_text())
    run_sweep(spec_path, out, workers=1, progress=False, resume=True, log=said.append)
    assert said[-1] == f"resuming in {out}: 4 of 4 points done"
    assert json.loads((out / "sweep.json").read_text())["completed"] == manifest["completed"]


def test_a_folder_of_another_spec_is_refused(spec_path, reference, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(reference[0], out)
    other = tmp_path / "other.toml"
    other.write_text(SPEC.replace("runs = 50", "runs = 60"), encoding="utf-8")
    with pytest.raises(storage.ResultsConflictError, match="runs: folder has 50, this spec has 60"):
        run_sweep(other, out, resume=True, log=quiet)
    reproduce_folder = tmp_path / "reproduced"
    reproduce_folder.mkdir()
    (reproduce_folder / storage.MANIFEST).write_text("{}")
    with pytest.raises(storage.ResultsConflictError, match="holds reproduce results"):
        run_sweep(spec_path, reproduce_folder, log=quiet)


# --- kill -9 -------------------------------------------------------------------------------------
def start_cli(spec_path: Path, out: Path, workers: int) -> subprocess.Popen:
    command = [sys.executable, "-m", "reverb_twin", "sweep", str(spec_path), "--out", str(out)]
    command += ["--workers", str(workers), "--quiet"]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(proc: subprocess.Popen, folder: Path, pattern: str, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not list(folder.glob(pattern)):
        assert proc.poll() is None, f"the sweep ended first: {proc.communicate()}"
        assert time.monotonic() < deadline, "no file appeared"
        time.sleep(0.01)


def worker_processes(parent: int) -> list[int]:
    """The pool's worker processes among the children of ``parent`` (read from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (entry / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == parent and b"spawn_main" in cmdline:
            found.append(int(entry.name))
    return found


def test_a_driver_killed_then_resumed_gives_the_same_summary(spec_path, reference, tmp_path):
    proc = start_cli(spec_path, tmp_path, workers=1)
    wait_for(proc, tmp_path / "points", "[0-9]*.parquet")
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    assert not (tmp_path / "summary.parquet").exists()
    code = main(["sweep", str(spec_path), "--out", str(tmp_path), "--workers", "1", "--resume"])
    assert code == 0
    same_results(reference[0], tmp_path)


def test_a_worker_killed_then_resumed_gives_the_same_summary(spec_path, reference, tmp_path):
    proc = start_cli(spec_path, tmp_path, workers=2)
    wait_for(proc, tmp_path / "policies", "*.zip")
    workers = worker_processes(proc.pid)
    assert workers, "the driver has no worker process"
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert "a worker process died" in err and "--resume" in err
    assert not (tmp_path / "summary.parquet").exists()
    run_sweep(spec_path, tmp_path, workers=1, resume=True, progress=False, log=quiet)
    same_results(reference[0], tmp_path)


def test_training_seeds_are_pooled_in_the_summary(tmp_path, monkeypatch):
    """Two seeds of one scheme at one point: n counts both seeds' episodes."""
    spec = tmp_path / "seeds.toml"
    spec.write_text(
        SPEC.split("[grid]")[0]
        .replace('["reverb", "error"]', '["error"]')
        .replace("seeds = [0]", "seeds = [0, 1]"),
        encoding="utf-8",
    )
    monkeypatch.setattr(montecarlo, "CHUNK_RUNS", 20)  # three chunks per seed: 20, 20, 10 runs
    run_sweep(spec, tmp_path / "out", workers=1, progress=False, log=quiet)
    episodes = pd.read_parquet(tmp_path / "out" / "episodes.parquet")
    assert list(zip(episodes.seed, episodes.run, strict=True)) == [
        (s, r) for s in (0, 1) for r in range(50)
    ]
    summary = pd.read_parquet(tmp_path / "out" / "summary.parquet").set_index("metric")
    assert (summary.n == 100).all()
    assert summary.loc["steps", "mean"] == pytest.approx(episodes.steps.mean(), rel=1e-12)


def test_plot_draws_a_sweep_folders_figures(reference, tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(reference[0], out)
    assert main(["plot", str(out)]) == 0
    assert f"wrote {out / 'figures' / 'pareto.png'}" in capsys.readouterr().out
    assert (out / "figures" / "pareto.png").stat().st_size > 0


def test_plot_refuses_a_summary_that_is_not_that_of_the_point_files(reference, tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(reference[0], out)
    summary = pd.read_parquet(out / "summary.parquet")
    summary["mean"] = 999.0
    summary.to_parquet(out / "summary.parquet")
    assert main(["plot", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{out / 'summary.parquet'} is not the summary of the point files" in err
    assert len(err.strip().splitlines()) == 1
    assert not (out / "figures").exists()


def test_plot_refuses_a_sweep_with_a_point_file_missing(reference, tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(reference[0], out)
    (out / "points" / "2.parquet").unlink()
    assert main(["plot", str(out)]) == 2
    assert f"{out / 'points' / '2.parquet'} is missing" in capsys.readouterr().err
    assert not (out / "figures").exists()


def swap_points(out: Path, a: int, b: int) -> None:
    """Swap two point files and their records in sweep.json, sha256 and all: every digest
    still matches the file beside it."""
    first, second = out / "points" / f"{a}.parquet", out / "points" / f"{b}.parquet"
    data = first.read_bytes()
    first.write_bytes(second.read_bytes())
    second.write_bytes(data)
    manifest = json.loads((out / "sweep.json").read_text())
    done = manifest["completed"]
    for key in ("sha256", "rows"):
        done[str(a)][key], done[str(b)][key] = done[str(b)][key], done[str(a)][key]
    (out / "sweep.json").write_text(json.dumps(manifest))


def test_swapped_point_files_are_refused_by_plot_and_rerun_by_resume(
    spec_path, reference, tmp_path, capsys
):
    out = tmp_path / "copy"
    shutil.copytree(reference[0], out)
    swap_points(out, 0, 1)
    assert main(["plot", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{out / 'points' / '0.parquet'} is not the file of point 0" in err
    said = []
    run_sweep(spec_path, out, workers=1, progress=False, resume=True, log=said.append)
    assert any(s.startswith("rerunning point 0: ") and "holds point 1" in s for s in said)
    assert any(s.startswith("rerunning point 1: ") and "holds point 0" in s for s in said)
    assert f"resuming in {out}: 2 of 4 points done" in said
    same_results(reference[0], out)


@pytest.mark.parametrize("controller", ["shipped", "heuristic"])
def test_controllers_without_training_equal_evaluate(controller, tmp_path, monkeypatch):
    from reverb_twin.agents import EnergyPumpingController, ppo, shipped_policy_path

    monkeypatch.setattr(ppo, "train", lambda *a, **k: pytest.fail("nothing is to be trained"))
    # The shipped policies were trained with the paper's plant: its step limit stays.
    steps = {} if controller == "shipped" else {"plant.max_episode_steps": 30}
    spec = tmp_path / "spec.toml"
    spec.write_text(
        f'schemes = ["reverb", "error"]\nseeds = [4, 5]\nruns = 20\ncontroller = "{controller}"\n'
        + "[set]\n"
        + "".join(f'"{k}" = {v}\n' for k, v in steps.items())
        + '[grid]\n"channel.path_loss_exponent" = [2.0, 3.0]\n',
        encoding="utf-8",
    )
    run_sweep(spec, tmp_path / "out", workers=1, progress=False, log=quiet)
    episodes = pd.read_parquet(tmp_path / "out" / "episodes.parquet")
    assert len(episodes) == 2 * 2 * 20 and (episodes.seed == 0).all()
    summary = pd.read_parquet(tmp_path / "out" / "summary.parquet")
    config = load_config(overrides={**steps, "channel.path_loss_exponent": 3.0})
    for scheme in ("reverb", "error"):
        if controller == "shipped":
            agent = load_policy(shipped_policy_path(scheme), config, scheme)
        else:
            agent = EnergyPumpingController(scheme, config)
        want = evaluate_controller(scheme, agent, config, 20, 1000, False)
        rows = summary[(summary.point == 1) & (summary.scheme == scheme)].set_index("metric")
        assert rows["mean"].to_dict() == pytest.approx(
            {m: want[m]["mean"] for m in rows.index}, rel=1e-12, abs=1e-15
        )


def test_a_reverb_sweep_carries_the_optimality_gap(tmp_path):
    from reverb_twin.agents import shipped_policy_path
    from reverb_twin.simulation.montecarlo import default_shadow, run_monte_carlo
    from reverb_twin.stats.columns import shadow_columns

    spec = tmp_path / "spec.toml"
    spec.write_text(
        'schemes = ["reverb"]\nruns = 20\ncontroller = "shipped"\n'
        '[grid]\n"channel.path_loss_exponent" = [3.0]\n',
        encoding="utf-8",
    )
    run_sweep(spec, tmp_path / "out", workers=1, progress=False, log=quiet)
    episodes = pd.read_parquet(tmp_path / "out" / "episodes.parquet")
    config = load_config(overrides={"channel.path_loss_exponent": 3.0})
    agent = load_policy(shipped_policy_path("reverb"), config, "reverb")
    shadow = default_shadow("reverb")
    want = run_monte_carlo("reverb", agent, config, 20, 1000, (), False, shadow=shadow).columns
    gap = shadow_columns(shadow)
    assert gap and all(name in episodes for name in gap)
    for name in gap:
        np.testing.assert_array_equal(episodes[name].to_numpy(), want[name])
    summary = pd.read_parquet(tmp_path / "out" / "summary.parquet").set_index("metric")
    for name in gap:
        assert summary.loc[name, "mean"] == pytest.approx(want[name].mean(), rel=1e-12)
    # A sweep whose schemes are shadowed differently keeps one set of columns: none.
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(spec.read_text().replace('["reverb"]', '["reverb", "error"]'))
    run_sweep(mixed, tmp_path / "mixed", workers=1, progress=False, log=quiet)
    assert not set(gap) & set(pd.read_parquet(tmp_path / "mixed" / "episodes.parquet"))
