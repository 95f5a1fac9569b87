"""The Monte Carlo runner: runs reproducible by index, stopping rules, recorded data."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.config.schema import Config
from reverb_twin.core.loading import load_config
from reverb_twin.simulation import montecarlo
from reverb_twin.simulation.montecarlo import (
    check_memory,
    chunk_count,
    chunk_sizes,
    chunk_tasks,
    in_job_order,
    joined_columns,
    run_chunk,
    run_generator,
    run_jobs,
    run_monte_carlo,
    stream_jobs,
)
from reverb_twin.stats.columns import SHADOW_SCHEMES


@pytest.fixture(scope="module")
def config() -> Config:
    return load_config()


def _run(config, scheme="reverb", runs=8, **kwargs):
    controller = EnergyPumpingController(scheme, config)
    return run_monte_carlo(scheme, controller, config, runs, progress=False, **kwargs)


def test_a_shipped_policy_s_run_is_the_same_alone_as_beside_others(config):
    """Bit for bit. Run 130 of seed 0 took 449 steps among 200 runs and 447 alone while the
    actor's float32 products took their rounding from the batch's size, and its RMSE moved by
    an ulp while the twin's float64 products did."""
    from reverb_twin.agents import load_policy, shipped_policy_path

    policy = load_policy(shipped_policy_path("reverb"), config, "reverb")
    batch = run_monte_carlo("reverb", policy, config, 200, seed=0, record=(), progress=False)
    alone = run_monte_carlo(
        "reverb", policy, config, 1, seed=0, run_offset=130, record=(), progress=False
    )
    for name, column in alone.columns.items():
        assert column[0] == batch.columns[name][130], name


def test_a_run_is_reproducible_by_its_index(config):
    batch = _run(config, runs=8, seed=3)
    alone = _run(config, runs=1, seed=3, run_offset=5, record=(5,))
    a, b = batch.rows[5], alone.rows[0]
    assert a["run"] == b["run"] == 5
    assert a["steps"] == b["steps"] and a["success"] == b["success"]
    assert a == b  # every column, bit for bit (row_products)


def test_same_seed_same_rows_and_other_seed_differs(config):
    first, second = _run(config, seed=1), _run(config, seed=1)
    assert first.rows == second.rows
    other = _run(config, seed=2)
    assert [r["rmse_position"] for r in other.rows] != [r["rmse_position"] for r in first.rows]


def test_every_scheme_starts_run_r_from_the_same_state(config):
    starts = {}
    for scheme in ("reverb", "traditional", "perfect"):
        result = _run(config, scheme=scheme, runs=3, seed=4, record=(2,))
        starts[scheme] = result.trajectories[2]["true_state"][0]
    # The first step differs only by the scheme's own draws after the shared initial state.
    expected = run_generator(4, 2).uniform(-0.6, -0.4)
    for state in starts.values():
        assert abs(state[0] - expected) < 0.01


def test_successful_runs_stop_at_termination(config):
    result = _run(config, runs=6, record=(0, 1))
    for row in result.rows:
        assert row["success"] == 1 and row["steps"] < config.plant.max_episode_steps
    for run, trace in result.trajectories.items():
        steps = result.rows[run]["steps"]
        assert len(trace["true_state"]) == steps
        assert trace["true_state"][-1][0] >= 0.45  # the goal, reached only at the last QI
        assert np.all(trace["true_state"][:-1, 0] < 0.45)


def test_failures_count_to_the_step_limit(config):
    short = config.with_overrides({"plant.max_episode_steps": 30})
    result = _run(short, runs=4)
    assert all(r["success"] == 0 and r["steps"] == 30 for r in result.rows)


def test_recorded_trajectory_agrees_with_the_episode_row(config):
    result = _run(config, scheme="error", runs=3, record=(1,))
    trace, row = result.trajectories[1], result.rows[1]
    assert trace["power"].sum() == pytest.approx(row["power_sum_w"], rel=1e-12)
    assert trace["mask"].sum(axis=1).mean() == pytest.approx(row["sensors_per_qi"])
    error = trace["mean"] - trace["true_state"]
    assert np.sqrt(np.mean(error[:, 0] ** 2)) == pytest.approx(row["rmse_position"], rel=1e-9)
    assert np.all(np.isnan(trace["eta"]))  # Error-based has no eta action
    # The choice per QI: the SAs in order of choice and the power of each.
    assert np.array_equal((trace["order"] >= 0).sum(axis=1), trace["mask"].sum(axis=1))
    np.testing.assert_allclose(np.nansum(trace["order_power"], axis=1), trace["power"], rtol=1e-12)
    assert trace["requirement_met"].mean() == pytest.approx(row["requirement_share"])


def test_state_space_grid_counts_every_reverb_qi(config):
    result = _run(config, runs=5, record=range(5))
    grid = result.state_space
    assert grid.count.sum() == sum(r["steps"] for r in result.rows)
    assert grid.sum_sensors.sum() == pytest.approx(
        sum(r["sensors_per_qi"] * r["steps"] for r in result.rows)
    )
    # A QI asks when its xi_bar^2 is below xi^2 for some feature; each asking QI counts once.
    traces = result.trajectories.values()
    xi2 = np.asarray(config.twin.dt_requirement)
    asking = sum(int((t["xi2_bar"] < xi2).any(axis=1).sum()) for t in traces)
    assert 0 < grid.sum_asks.sum() == asking < grid.count.sum()
    assert _run(config, scheme="cost", runs=2).state_space is None


def test_bad_run_count_is_refused(config):
    with pytest.raises(ValueError, match="runs = 0 is out of range"):
        _run(config, runs=0)


def test_chunks_give_the_result_of_one_batch(config):
    # Scored against the shadows too: their columns and per-QI choices chunk alike.
    shadowed = {"record": (0, 7), "shadow": SHADOW_SCHEMES}
    whole = _run(config, scheme="reverb", runs=10, seed=6, **shadowed)
    chunked = _run(config, scheme="reverb", runs=10, seed=6, chunk_runs=3, **shadowed)
    assert "gap_own_max_w" in whole.columns
    for name, column in whole.columns.items():
        if column.dtype.kind == "f":
            np.testing.assert_allclose(chunked.columns[name], column, rtol=1e-12, atol=1e-15)
        else:
            assert np.array_equal(chunked.columns[name], column), name
    assert whole.trajectories.keys() == chunked.trajectories.keys() == {0, 7}
    for run in (0, 7):
        assert "shadow_optimal_order" in whole.trajectories[run]
        for key, value in whole.trajectories[run].items():
            np.testing.assert_allclose(chunked.trajectories[run][key], value, rtol=1e-12)
    np.testing.assert_array_equal(chunked.state_space.count, whole.state_space.count)
    np.testing.assert_allclose(chunked.state_space.sum_sensors, whole.state_space.sum_sensors)


def test_a_non_finite_state_names_the_run_and_the_qi(config, monkeypatch):
    """Run 5's plant state turns infinite at its third QI: the error names run 5 and QI 3."""
    from reverb_twin.core.world import World

    real = World.advance
    qi = {"n": 0}

    def poisoned(self, state, action, rngs, parameters=None):
        qi["n"] += 1
        out = real(self, state, action, rngs, parameters)
        if qi["n"] == 3:
            out[5 - 4, 0] = np.inf  # the chunk starts at run 4: its row 1 is run 5
        return out

    monkeypatch.setattr(World, "advance", poisoned)
    with pytest.raises(ValueError, match=r"reverb, run 5, QI 3: the true_state is not finite"):
        _run(config, runs=4, run_offset=4, record=())


def test_a_job_too_large_for_memory_is_refused_up_front(config):
    with pytest.raises(
        ValueError,
        match=r"runs = 1000000000 is out of range: allowed up to about [0-9,]+ runs per call "
        r"kept in memory \(1000000000 need about [0-9.]+ GiB",
    ):
        _run(config, runs=10**9)


def test_streamed_chunks_come_in_run_order_and_equal_the_kept_columns(config):
    whole = _run(config, runs=10, seed=6, chunk_runs=3)
    streamed = []
    result = _run(config, runs=10, seed=6, chunk_runs=3, on_chunk=streamed.append)
    assert result.columns == {}  # streamed, not kept
    assert [c["run"].tolist() for c in streamed] == [[0, 1, 2, 3], [4, 5, 6], [7, 8, 9]]
    for name, column in whole.columns.items():
        assert np.array_equal(np.concatenate([c[name] for c in streamed]), column), name
    np.testing.assert_array_equal(result.state_space.count, whole.state_space.count)
    np.testing.assert_array_equal(result.state_space.sum_std_x, whole.state_space.sum_std_x)


def _fed(arrivals, consumed):
    """``arrivals`` one by one, each noted in ``consumed`` as it is taken."""
    for arrival in arrivals:
        consumed.append(arrival[:2])
        yield arrival


def test_in_job_order_gives_each_chunk_once_its_job_s_earlier_ones_arrived():
    rng = np.random.default_rng(0)
    chunks = [(j, i) for j, size in enumerate((7, 1, 4)) for i in range(size)]
    for _ in range(20):
        arrivals = [(int(j), int(i), f"job {j} chunk {i}") for j, i in rng.permutation(chunks)]
        consumed: list[tuple[int, int]] = []
        for j, i, label in in_job_order(_fed(arrivals, consumed)):
            assert label == f"job {j} chunk {i}"
            # out once every chunk of its job up to it has arrived, and no later
            assert all((j, k) in consumed for k in range(i + 1))
            assert consumed[-1][0] == j
        assert len(consumed) == len(chunks)
    every = list(in_job_order((j, i, None) for j, i in reversed(chunks)))
    assert [(j, i) for j, i, _ in every] == sorted(chunks, key=lambda c: (-c[0], c[1]))


def test_chunk_tasks_cover_the_runs_and_hand_each_its_recorded_runs(config):
    controller = EnergyPumpingController("reverb", config)
    tasks = chunk_tasks(
        "reverb",
        controller,
        config,
        10,
        record=(9, 0, 4, 12),
        run_offset=2,
        chunk_runs=4,
        state_space=None,
    )
    # 10 / 4 = 2.5 chunks: 3, as even as possible, in run order
    assert [(t.first, t.runs) for t in tasks] == [(2, 4), (6, 3), (9, 3)]
    assert [t.record for t in tasks] == [(4,), (), (9,)]


@pytest.mark.parametrize(
    ("runs", "chunk_runs", "sizes"),
    [
        (10**4, 4096, [5000, 5000]),  # 2.44 chunks: 2, not 4096 + 4096 + 1808
        (6143, 4096, [6143]),  # 1.4998: one chunk, under 1.5 chunk_runs
        (6144, 4096, [3072, 3072]),  # 1.5: two
        (100, 4096, [100]),
        (10, 4, [4, 3, 3]),
        (1, 4, [1]),
    ],
)
def test_chunks_are_as_many_as_nearest_runs_over_chunk_runs_and_even(runs, chunk_runs, sizes):
    assert chunk_sizes(runs, chunk_runs) == sizes


def test_the_chunk_count_of_a_huge_job_comes_without_building_its_chunks():
    assert chunk_count(10**18, 4096) == 244_140_625_000_000  # 10^18 / 4096, exactly
    assert chunk_count(6143, 4096) == 1 and chunk_count(6144, 4096) == 2


def test_every_chunking_holds_each_run_once_and_under_one_and_a_half_chunk_runs():
    for runs in [*range(1, 60), 10**4, 10**5, 10**6 + 1]:
        for chunk_runs in (1, 3, 7, 4096):
            sizes = chunk_sizes(runs, chunk_runs)
            assert sum(sizes) == runs and max(sizes) - min(sizes) <= 1
            assert max(sizes) < 1.5 * chunk_runs
            assert abs(len(sizes) - runs / chunk_runs) <= 0.5 or len(sizes) == 1


def test_streaming_bounds_memory_by_the_chunk_not_the_runs(config):
    kept = check_memory(10**6, config)
    streamed = check_memory(10**6, config, keep_columns=False)
    # Streamed, only the task list grows with the runs (one task per chunk), beside one chunk's
    # engines of about CHUNK_RUNS runs (4099 at 10^6, 4096 at 10^9).
    grown = check_memory(10**9, config, keep_columns=False) - streamed
    chunks = chunk_count(10**9) - chunk_count(10**6)
    assert grown == pytest.approx(chunks * montecarlo._TASK_BYTES, rel=1e-2)
    assert streamed * 10 < kept
    assert check_memory(10**6, config, keep_columns=False, workers=2) > streamed


def test_a_bad_state_space_feature_is_refused(config):
    with pytest.raises(ValueError, match=r"state_space = \(0, 2\) is out of range"):
        _run(config, runs=2, state_space=(0, 2))
    with pytest.raises(ValueError, match=r"state_space = \(1, 1\) is out of range"):
        _run(config, runs=2, state_space=(1, 1))


class _Reversed:
    """A backend that finishes its tasks last first, in this process."""

    workers = 2

    def run_unordered(self, fn, tasks):
        results = [(i, fn(t)) for i, t in enumerate(tasks)]
        return reversed(results)


def test_run_jobs_gives_each_job_its_chunks_in_run_order(config):
    """Two schemes' chunk tasks on one backend at once: each job comes back whole, in run order,
    equal to run_monte_carlo's runs of it in the same chunks, however the chunks arrive."""
    short = config.with_overrides({"plant.max_episode_steps": 40})
    jobs = [
        chunk_tasks(s, EnergyPumpingController(s, short), short, 7, 3, (), chunk_runs=3)
        for s in ("cost", "error")
    ]
    finished = list(run_jobs(jobs, _Reversed()))
    assert [j for j, _ in finished] == [1, 0]  # error's last chunk arrived first
    for j, results in finished:
        scheme = ("cost", "error")[j]
        assert [(r.first, r.runs) for r in results] == [(0, 4), (4, 3)]  # 7 / 3: 2 chunks
        alone = _run(short, scheme, runs=7, seed=3, record=(), chunk_runs=3)
        joined = joined_columns(results)
        for name, column in alone.columns.items():
            assert np.array_equal(joined[name], column), name


def test_stream_jobs_gives_each_job_its_chunks_in_run_order_as_they_come(config):
    """Chunks of two jobs, arriving last first: each job's in run order, equal to its runs
    alone, the later job's first, since its chunks arrived first."""
    short = config.with_overrides({"plant.max_episode_steps": 40})
    jobs = [
        chunk_tasks(s, EnergyPumpingController(s, short), short, 7, 3, (), chunk_runs=3)
        for s in ("cost", "error")
    ]
    streamed = list(stream_jobs(jobs, _Reversed(), progress=False))
    assert [(j, r.first) for j, r in streamed] == [(1, 0), (1, 4), (0, 0), (0, 4)]
    for j, scheme in enumerate(("cost", "error")):
        alone = _run(short, scheme, runs=7, seed=3, record=(), chunk_runs=3)
        joined = joined_columns([r for k, r in streamed if k == j])
        for name, column in alone.columns.items():
            assert np.array_equal(joined[name], column), name


class _Timed:
    """A two-worker backend whose chunks each say they took ``seconds``, at once."""

    workers = 2

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def run_unordered(self, fn, tasks):
        for i, t in enumerate(tasks):
            yield i, montecarlo.ChunkResult(t.first, t.runs, {}, {}, None, seconds=self.seconds)


def test_the_time_left_is_told_from_the_first_chunk_s_own_seconds(config):
    """Not from the time since the start, which holds the workers' start-up: here nothing."""
    controller = EnergyPumpingController("cost", config)
    tasks = chunk_tasks("cost", controller, config, 100, chunk_runs=10, state_space=None)
    said: list[str] = []
    list(stream_jobs([tasks], _Timed(30.0), progress=False, log=said.append))
    # 90 runs at 3 s on 2 workers: 135 s; said once, though the bar (disabled) counts nothing
    assert said == ["cost: 100 runs, about 2 min to go"]
    said.clear()
    list(stream_jobs([tasks], _Timed(10.0), progress=False, log=said.append))
    assert said == []  # 45 s: not worth a line


def test_a_chunk_s_error_comes_back_as_its_result(config, monkeypatch):
    """A calibration goes on past a run that is not finite: the chunk returns the error,
    joined_columns raises it."""
    from reverb_twin.core.world import World

    real = World.advance

    def poisoned(self, state, action, rngs, parameters=None):
        out = real(self, state, action, rngs, parameters)
        out[0, 0] = np.nan
        return out

    monkeypatch.setattr(World, "advance", poisoned)
    (task,) = chunk_tasks("error", EnergyPumpingController("error", config), config, 2, record=())
    result = run_chunk(task)
    assert result.columns == {} and "error, run 0, QI 1: the true_state is not finite" in (
        result.error
    )
    with pytest.raises(ValueError, match=r"error, run 0, QI 1: the true_state is not finite"):
        joined_columns([result])
