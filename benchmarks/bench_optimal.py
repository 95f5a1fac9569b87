"""Benchmark: the exact minimum-power scheduler (`optimal`) against Algorithm 1 (REVERB) and the
energy greedy, on the same B = 1000 scheduling problems of the default config (its M and C,
printed).

    python benchmarks/bench_optimal.py [--qis 20] [--repeats 7] [--quick]

The problems are real: the priors and requirements of a REVERB twin's closed loop (a bang-bang
controller pumping energy, eta log-uniform in [1, 1e6] per episode and QI), recorded after 50
warm-up QIs. Each scheduler is timed over the ``--qis`` recorded QIs, posterior included (the
twin needs it), ``--repeats`` times after a warm-up; the median counts. ``--quick``: B = 100,
2 QIs, 1 repeat.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from reverb_twin.core import ekf
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import noisy_step
from reverb_twin.core.scheduling.energy import energy_schedule
from reverb_twin.core.scheduling.optimal import optimal_schedule
from reverb_twin.core.scheduling.voi import voi_schedule
from reverb_twin.core.twin import DigitalTwin
from reverb_twin.core.world import World

B = 1000


def record_problems(qis: int, batch: int, seed: int = 0) -> tuple[DigitalTwin, list]:
    """``qis`` QIs of (prior covariance, requirement) for ``batch`` episodes of a REVERB
    closed loop."""
    cfg = load_config()
    rng = np.random.default_rng(seed)
    twin = DigitalTwin(cfg, "reverb", batch_size=batch)
    state, force = twin.plant.initial_state(batch, rng), np.zeros(batch)
    lo, hi = math.log(cfg.agent.eta_min), math.log(cfg.agent.eta_max)
    problems = []
    for t in range(50 + qis):
        eta = np.exp(rng.uniform(lo, hi, (batch, 2)))
        if t >= 50:
            _, prior = ekf.predict(twin.mean, twin.cov, twin.plant, force[:, None])
            problems.append((prior, twin.xi2_bar(eta)))
        state = noisy_step(twin.plant, state, force, rng)
        out = twin.step(force, eta, World(twin.plant, twin.network).observer(state, rng), rng)
        force = np.where(out.mean[:, 1] >= 0, 1.0, -1.0)
    return twin, problems


def time_scheduler(scheduler, twin: DigitalTwin, problems: list, repeats: int) -> float:
    """Median seconds per QI of B episodes, the posterior included."""

    def run() -> None:
        for prior, xi2_bar in problems:
            _ = scheduler(prior, twin.network, xi2_bar, twin.max_sensors).posterior

    run()  # warm-up (the optimal scheduler's per-network tables are built here)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append((time.perf_counter() - start) / len(problems))
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--qis", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--quick", action="store_true", help="a small run: does it still work")
    args = parser.parse_args()
    batch = B
    if args.quick:
        batch, args.qis, args.repeats = 100, 2, 1
    twin, problems = record_problems(args.qis, batch)
    seconds = {
        "Algorithm 1 (reverb)": time_scheduler(voi_schedule, twin, problems, args.repeats),
        "optimal": time_scheduler(optimal_schedule, twin, problems, args.repeats),
        "energy (alpha 0.2)": time_scheduler(energy_schedule, twin, problems, args.repeats),
    }
    base = seconds["Algorithm 1 (reverb)"]
    m, c = twin.network.n_sensors, twin.max_sensors
    print(
        f"one QI of B = {batch}, M = {m}, C = {c} ({args.qis} QIs, median of {args.repeats} runs)"
    )
    for name, s in seconds.items():
        print(f"  {name:<22} {s * 1e3:8.2f} ms   {s / base:5.2f}x Algorithm 1")


if __name__ == "__main__":
    main()
