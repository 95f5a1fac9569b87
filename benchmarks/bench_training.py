"""Benchmark: PPO training from scratch, for each scheme and seed, then 200 evaluation episodes.

This is the issue's reliability check ("reaches the goal in >= 95% of 200 evaluation episodes
for each of 3 training seeds, in <= 3 minutes of training each"). It prints, per scheme and
seed: timesteps, training wall time, success rate, mean steps to goal and SAs per QI.

    .venv/bin/python benchmarks/bench_training.py [--schemes reverb perfect] [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import time

from reverb_twin.agents.ppo import train
from reverb_twin.config import load_config
from reverb_twin.experiments.evaluation import evaluate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", nargs="+", default=["reverb", "perfect"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=200)
    args = parser.parse_args()
    config = load_config()
    print(
        f"{'scheme':<12}{'seed':>5}{'timesteps':>11}{'train [s]':>11}{'success':>9}"
        f"{'steps':>8}{'SAs/QI':>8}"
    )
    for scheme in args.schemes:
        for seed in args.seeds:
            start = time.perf_counter()
            policy = train(scheme, config, seed=seed, progress=False)
            seconds = time.perf_counter() - start
            s = evaluate(scheme, policy, config, args.episodes, seed=1000, progress=False)
            print(
                f"{scheme:<12}{seed:>5}{policy.meta['total_timesteps']:>11}{seconds:>11.1f}"
                f"{s['success_rate']['mean']:>9.3f}{s['steps']['mean']:>8.1f}"
                f"{s['sensors_per_qi']['mean']:>8.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
