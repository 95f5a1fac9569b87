"""Benchmark: per-episode random streams drawn in blocks against 0.1.0's loop, on the same runs.

Both sides run the same Monte Carlo job (REVERB, the shipped policy, runs 0..R-1 of seed 0):
ours draws each episode's numbers a block at a time (`EpisodeStreams`), the reference is the
loop it replaced, which asked every episode's Generator for its numbers at every draw of every
QI and stacked them (`np.stack([g.standard_normal(shape) for g in generators])`). Both give
every run its own Generator, so the job's statistics agree; the numbers differ because the
reference consumes each Generator in another order.

    .venv/bin/python benchmarks/bench_streams.py [--runs 20000] [--scheme reverb] [--quick]

``--quick`` runs 64 runs: does it still run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from reverb_twin.agents import load_policy, shipped_policy_path
from reverb_twin.core.loading import load_config
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.simulation import montecarlo
from reverb_twin.stats.metrics import summarize_columns


class LoopStreams(EpisodeStreams):
    """0.1.0's per-episode streams: every draw loops over the episodes' Generators."""

    def __getitem__(self, index):
        view = LoopStreams([])
        view.generators, view.index = self.generators, self.index[index]
        return view

    def standard_normal(self, shape):
        return np.stack([self.generators[i].standard_normal(shape) for i in self.index])

    def random(self, shape):
        return np.stack([self.generators[i].random(shape) for i in self.index])


def timed(streams: type[EpisodeStreams], scheme, controller, config, runs: int):
    montecarlo.EpisodeStreams = streams  # the runner builds its streams through this name
    try:
        start = time.perf_counter()
        result = montecarlo.run_monte_carlo(
            scheme, controller, config, runs, seed=0, record=(), progress=False
        )
        return time.perf_counter() - start, summarize_columns(result.columns)[scheme]
    finally:
        montecarlo.EpisodeStreams = EpisodeStreams


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20000)
    parser.add_argument("--scheme", default="reverb")
    parser.add_argument("--quick", action="store_true", help="a small run: does it still work")
    args = parser.parse_args()
    if args.quick:
        args.runs = 64
    config = load_config()
    controller = load_policy(shipped_policy_path(args.scheme), config, args.scheme)
    ours, mine = timed(EpisodeStreams, args.scheme, controller, config, args.runs)
    loop, theirs = timed(LoopStreams, args.scheme, controller, config, args.runs)
    print(f"scheme {args.scheme}, {args.runs} runs, {controller.describe()}, one process")
    print(f"  blocks (ours)   {ours:8.2f} s   {args.runs / ours:9.0f} runs/s")
    print(f"  per-draw loop   {loop:8.2f} s   {args.runs / loop:9.0f} runs/s")
    print(f"  speed-up        {loop / ours:8.2f}x")
    for metric in ("steps", "power_sum_w", "sensors_per_qi"):
        a, b = mine[metric], theirs[metric]
        print(
            f"  {metric:<15} ours {a['mean']:.4g} [{a['low']:.4g}, {a['high']:.4g}]"
            f"   loop {b['mean']:.4g} [{b['low']:.4g}, {b['high']:.4g}]"
        )


if __name__ == "__main__":
    main()
