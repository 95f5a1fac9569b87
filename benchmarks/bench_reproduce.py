"""Benchmark: the Monte Carlo runner's vectorized pass against the same episodes one at a time.

Both sides run the same R episodes of one scheme with the same controller: ours as one batch
through `run_monte_carlo`, the reference through a single `TwinEnv` per episode,
stepped in a Python loop (the way a user would without the batched runner). Target: >= 30x.

    .venv/bin/python benchmarks/bench_reproduce.py [--runs 200] [--scheme reverb] [--heuristic]
        [--quick]

``--quick`` runs 8 episodes: does it still run and agree.
"""

from __future__ import annotations

import argparse
import time

from reverb_twin.agents import EnergyPumpingController, load_policy, shipped_policy_path
from reverb_twin.core.loading import load_config
from reverb_twin.envs import TwinEnv
from reverb_twin.simulation.montecarlo import run_generator, run_monte_carlo


def one_at_a_time(scheme, controller, config, runs: int, seed: int) -> list[int]:
    """Each episode through its own single env, seeded like the runner's run r."""
    env = TwinEnv(scheme, config)
    steps = []
    for run in range(runs):
        env.np_random = run_generator(seed, run)  # reset() without a seed keeps this stream
        obs, _ = env.reset()
        done, n = False, 0
        while not done:
            obs, _, terminated, truncated, _ = env.step(controller.act(obs[None])[0])
            done, n = terminated or truncated, n + 1
        steps.append(n)
    return steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--scheme", default="reverb")
    parser.add_argument("--heuristic", action="store_true", help="heuristic, not the policy")
    parser.add_argument("--quick", action="store_true", help="a small run: does it still work")
    args = parser.parse_args()
    if args.quick:
        args.runs = 8
    config = load_config()
    controller = (
        EnergyPumpingController(args.scheme, config)
        if args.heuristic
        else load_policy(shipped_policy_path(args.scheme), config, args.scheme)
    )
    start = time.perf_counter()
    result = run_monte_carlo(
        args.scheme, controller, config, args.runs, seed=0, record=(), progress=False
    )
    batched = time.perf_counter() - start
    start = time.perf_counter()
    steps = one_at_a_time(args.scheme, controller, config, args.runs, seed=0)
    looped = time.perf_counter() - start
    same = [row["steps"] for row in result.rows] == steps
    print(f"scheme {args.scheme}, {args.runs} episodes, controller: {controller.describe()}")
    print(f"  vectorized runner : {batched:8.2f} s  ({args.runs / batched:9.1f} episodes/s)")
    print(f"  one env at a time : {looped:8.2f} s  ({args.runs / looped:9.1f} episodes/s)")
    print(f"  speed-up          : {looped / batched:8.1f}x   (target >= 30x)")
    print(f"  same episode lengths both ways: {same}")


if __name__ == "__main__":
    main()
