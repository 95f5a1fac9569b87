"""When a local Monte Carlo job starts a pool of workers, and when it runs in this process."""

from __future__ import annotations

import argparse

import pytest

from reverb_twin import cli


class _Pool:
    """Stands in for a started pool: records that it was closed."""

    closed = False

    def close(self) -> None:
        self.closed = True


@pytest.fixture
def started(monkeypatch) -> list[_Pool]:
    pools: list[_Pool] = []

    def start(args):
        pools.append(_Pool())
        return pools[-1]

    monkeypatch.setattr(cli, "_backend", start)
    return pools


def _args(workers: int | None = None, backend: str = "local") -> argparse.Namespace:
    return argparse.Namespace(backend=backend, workers=workers, scheduler=None, modules=[])


@pytest.mark.parametrize(
    ("workers", "runs", "chunks", "pool"),
    [
        (None, cli.POOL_RUNS, 2, True),  # the default reproduce: 12 x 1000 runs, 60 chunks
        (None, cli.POOL_RUNS - 1, 7, False),  # too small to pay a pool's start-up
        (None, 10**6, 1, False),  # one chunk: nothing to share
        (2, 12, 3, True),  # workers asked for: given, however small the job
        (2, 10**6, 1, False),
        (1, 10**6, 244, False),  # one worker: this process
    ],
)
def test_a_local_job_starts_a_pool_where_it_can_share_its_chunks(
    started, workers, runs, chunks, pool
):
    with cli._monte_carlo_backend(_args(workers), runs, chunks) as backend:
        assert (backend is not None) == pool
        assert len(started) == int(pool)
    assert all(p.closed for p in started)


def test_a_dask_job_always_gets_its_cluster(started):
    with cli._monte_carlo_backend(_args(1, "dask"), 12, 1) as backend:
        assert backend is started[0]
    assert started[0].closed
