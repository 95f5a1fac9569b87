"""Benchmark: one sweep on 2 local workers against the same sweep on 1, side by side.

The sweep crosses the path-loss exponent (channel only: shared policies) with C (a policy per
value and scheme): 2 schemes x 3 C = 6 PPO trainings, then 2 x 3 points x 2 schemes
evaluations. Both runs start from an empty folder; the 2-worker time includes starting its
processes. Their summary.parquet must be byte-identical. Target: >= 1.7x.

    .venv/bin/python benchmarks/bench_sweep.py [--timesteps 30000] [--runs 1000] [--max-steps N]

``--quick`` is a check that it works: ``--timesteps 512 --runs 50 --max-steps 30``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from reverb_twin.studies.sweep import run_sweep

SPEC = """schemes = ["reverb", "error"]
seeds = [0]
runs = {runs}
eval_seed = 1000
controller = "train"
[set]
"ppo.total_timesteps" = {timesteps}
{steps}
[grid]
"channel.path_loss_exponent" = [2.0, 3.0]
"twin.max_sensors" = [2, 5, 10]
"""


def timed(spec: Path, out: Path, workers: int) -> float:
    start = time.perf_counter()
    run_sweep(spec, out, workers=workers, progress=False, log=lambda _: None)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=30_000, help="PPO steps per policy")
    parser.add_argument("--runs", type=int, default=1000, help="Monte Carlo runs per point")
    parser.add_argument("--max-steps", type=int, default=None, help="plant.max_episode_steps")
    parser.add_argument("--quick", action="store_true", help="a small run: does it still work")
    args = parser.parse_args()
    if args.quick:
        args.timesteps, args.runs, args.max_steps = 512, 50, 30
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        spec = folder / "sweep.toml"
        # PPO needs n_steps * n_envs <= timesteps; the paper's 128 x 8 = 1024 fits 30k.
        small = args.timesteps < 1024
        steps = '"ppo.n_steps" = 64\n"ppo.n_envs" = 8\n' if small else ""
        if args.max_steps:
            steps += f'"plant.max_episode_steps" = {args.max_steps}\n'
        spec.write_text(
            SPEC.format(runs=args.runs, timesteps=args.timesteps, steps=steps), encoding="utf-8"
        )
        one = timed(spec, folder / "one", workers=1)
        two = timed(spec, folder / "two", workers=2)
        same = (folder / "one" / "summary.parquet").read_bytes() == (
            folder / "two" / "summary.parquet"
        ).read_bytes()
    print(
        f"sweep of 6 points x 2 schemes: {args.timesteps} PPO timesteps per policy (6 trainings), "
        f"{args.runs} runs per point and scheme"
    )
    print(f"  1 worker : {one:8.2f} s")
    print(f"  2 workers: {two:8.2f} s")
    print(f"  speed-up : {one / two:8.2f}x (target >= 1.7x); summaries identical: {same}")


if __name__ == "__main__":
    main()
