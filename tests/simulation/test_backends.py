"""Backends, and Monte Carlo chunks spread over them: the same results, bit for bit, on every
backend and worker count, equal to one batch of all runs."""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np
import pytest

from reverb_twin.agents import EnergyPumpingController, load_policy, shipped_policy_path
from reverb_twin.core.loading import load_config
from reverb_twin.simulation.backends import WorkerLostError, make_backend
from reverb_twin.simulation.montecarlo import MonteCarloResult, run_monte_carlo
from reverb_twin.studies.evaluation import evaluate_controller

RUNS, CHUNK, RECORD = 200, 48, (0, 97, 199)  # five chunks, the last one short


@pytest.fixture(scope="module")
def processes():
    backend = make_backend("local", workers=2)
    yield backend
    backend.close()


@pytest.fixture(scope="module")
def dask_cluster():
    pytest.importorskip("dask.distributed")
    backend = make_backend("dask", workers=2)
    yield backend
    backend.close()


class Reversed:
    """A backend whose tasks finish last first: the worst arrival order."""

    name, workers = "reversed", 2

    def run_unordered(self, fn, tasks) -> Iterator:
        results = [fn(t) for t in tasks]
        yield from reversed(list(enumerate(results)))

    def close(self) -> None:
        pass


def _heuristic_run(backend=None, chunk_runs=CHUNK) -> MonteCarloResult:
    config = load_config()
    controller = EnergyPumpingController("reverb", config)
    return run_monte_carlo(
        "reverb",
        controller,
        config,
        RUNS,
        seed=4,
        record=RECORD,
        progress=False,
        chunk_runs=chunk_runs,
        backend=backend,
    )


@pytest.fixture(scope="module")
def single_batch() -> MonteCarloResult:
    return _heuristic_run(chunk_runs=RUNS)


@pytest.fixture(scope="module")
def chunked() -> MonteCarloResult:
    return _heuristic_run()


def _assert_identical(a: MonteCarloResult, b: MonteCarloResult, grid_sums_exact=True) -> None:
    assert a.columns.keys() == b.columns.keys()
    for name, column in a.columns.items():
        assert np.array_equal(column, b.columns[name]), name
    assert a.trajectories.keys() == b.trajectories.keys() == set(RECORD)
    for run, trace in a.trajectories.items():
        for key, value in trace.items():
            assert np.array_equal(value, b.trajectories[run][key], equal_nan=True), (run, key)
    for name in ("count", "sum_sensors"):  # whole numbers: exact in any order
        assert np.array_equal(getattr(a.state_space, name), getattr(b.state_space, name))
    for name in ("sum_std_x", "sum_std_y"):
        x, y = getattr(a.state_space, name), getattr(b.state_space, name)
        if grid_sums_exact:
            assert np.array_equal(x, y), name
        else:  # summed chunk by chunk: the same numbers added in another order
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=0)


def test_chunks_equal_one_batch(chunked, single_batch):
    assert chunked.columns["steps"].min() < chunked.columns["steps"].max()  # mixed lengths
    _assert_identical(chunked, single_batch, grid_sums_exact=False)


@pytest.mark.parametrize(
    "backend",
    [
        "serial",
        pytest.param("processes", marks=pytest.mark.slow),
        pytest.param("dask", marks=pytest.mark.slow),
        "reversed",
    ],
)
def test_every_backend_gives_the_serial_result_bit_for_bit(backend, chunked, request):
    chosen = {
        "serial": lambda: make_backend("local", workers=1),
        "processes": lambda: request.getfixturevalue("processes"),
        "dask": lambda: request.getfixturevalue("dask_cluster"),
        "reversed": Reversed,
    }[backend]()
    _assert_identical(_heuristic_run(chosen), chunked)


@pytest.mark.slow
def test_a_ppo_policy_travels_to_the_workers(processes):
    config = load_config()
    policy = load_policy(shipped_policy_path("reverb", config.plant.name), config, "reverb")
    runs = dict(runs=40, seed=1, record=(3,), progress=False, chunk_runs=16)
    here = run_monte_carlo("reverb", policy, config, **runs)
    there = run_monte_carlo("reverb", policy, config, **runs, backend=processes)
    for name, column in here.columns.items():
        assert np.array_equal(column, there.columns[name]), name
    np.testing.assert_array_equal(here.trajectories[3]["action"], there.trajectories[3]["action"])


@pytest.mark.slow
def test_evaluate_on_a_backend_equals_evaluate_here(processes):
    config = load_config().with_overrides({"plant.max_episode_steps": 60})
    controller = EnergyPumpingController("error", config)
    kwargs = dict(seed=2, progress=False, chunk_runs=16)
    here = evaluate_controller("error", controller, config, 50, **kwargs)
    assert here == evaluate_controller("error", controller, config, 50, **kwargs, backend=processes)
    assert here["steps"]["mean"] == pytest.approx(
        run_monte_carlo("error", controller, config, 50, seed=2, progress=False)
        .columns["steps"]
        .mean()
    )


def _die(_task: int) -> int:
    os._exit(1)


@pytest.mark.slow
def test_a_dead_worker_is_a_worker_lost_error():
    backend = make_backend("local", workers=2)
    try:
        with pytest.raises(WorkerLostError, match="worker process died"):
            list(backend.run_unordered(_die, [1, 2]))
    finally:
        backend.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(name="spark"), "backend = 'spark' is unknown: allowed local, dask"),
        (dict(workers=0), r"workers = 0 is out of range: allowed \[1, inf\)"),
        (dict(workers=True), r"workers must be an integer in \[1, inf\), got True"),
        (dict(scheduler="tcp://127.0.0.1:8786"), "--scheduler needs --backend dask"),
    ],
)
def test_bad_backend_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_backend(**kwargs)


def _threads(_: object) -> int:
    import torch

    return torch.get_num_threads()


def test_the_serial_backend_runs_tasks_on_one_thread_and_restores_the_drivers():
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        backend = make_backend("local", 1)
        assert [r for _, r in backend.run_unordered(_threads, [0, 1])] == [1, 1]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
