"""Benchmark: what the shipped REVERB policy costs per QI, against the energy-pumping heuristic.

Both sides run REVERB episodes of the default config through `run_monte_carlo` in this process
(one chunk, one BLAS thread), alternately, ``--repeats`` times: one with the shipped policy
(seed 0, acting in numpy), one with the heuristic. A side's per-QI rate is marginal, as issue 20
measured it: the extra episode-QIs (sums of the episodes' steps) of the larger run count over
its extra seconds, so the fixed cost of a job (set-up, and the few longest episodes that step
almost alone at its end) cancels. QIs, not episodes, are the unit, since the two sides' episodes
differ in length. Target (issue 20): the policy keeps >= 0.7x the heuristic's per-QI rate.

    .venv/bin/python benchmarks/bench_policy.py [--runs 1000 6000] [--repeats 3] [--quick]

``--quick`` runs 32 and 128 episodes once: that it runs and prints its ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time

from reverb_twin.agents import EnergyPumpingController, load_policy, shipped_policy_path
from reverb_twin.core.loading import load_config
from reverb_twin.simulation.montecarlo import run_monte_carlo

SCHEME = "reverb"


def timed_qis(controller, config, runs: int) -> tuple[int, float]:
    """The episode-QIs of one Monte Carlo of ``runs`` episodes, and its seconds."""
    start = time.perf_counter()
    result = run_monte_carlo(SCHEME, controller, config, runs, seed=0, record=(), progress=False)
    return int(result.columns["steps"].sum()), time.perf_counter() - start


def marginal_rate(controller, config, small: int, large: int) -> tuple[float, int]:
    """Episode-QIs per second of the ``large - small`` extra runs, and the large run's QIs."""
    qis_small, seconds_small = timed_qis(controller, config, small)
    qis_large, seconds_large = timed_qis(controller, config, large)
    return (qis_large - qis_small) / (seconds_large - seconds_small), qis_large


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, nargs=2, default=[1000, 6000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="a small run: does it still work")
    args = parser.parse_args()
    if args.quick:
        args.runs, args.repeats = [32, 128], 1
    config = load_config()
    sides = {
        "shipped policy": load_policy(shipped_policy_path(SCHEME), config, SCHEME),
        "heuristic": EnergyPumpingController(SCHEME, config),
    }
    for controller in sides.values():  # warm-up: imports, caches
        timed_qis(controller, config, 8)
    rates: dict[str, list[float]] = {name: [] for name in sides}
    qis: dict[str, int] = {}
    for _ in range(args.repeats):
        for name, controller in sides.items():
            rate, qis[name] = marginal_rate(controller, config, *args.runs)
            rates[name].append(rate)
    small, large = args.runs
    print(f"REVERB, {large} against {small} episodes, default config, median of {args.repeats}")
    for name in sides:
        median = statistics.median(rates[name])
        print(f"  {name:15s}: {median:10,.0f} episode-QIs/s ({qis[name]:,} QIs in {large} runs)")
    ratio = statistics.median(rates["shipped policy"]) / statistics.median(rates["heuristic"])
    print(f"  policy / heuristic per-QI rate: {ratio:.2f}x   (target >= 0.7x)")


if __name__ == "__main__":
    main()
