"""Benchmark: PPO training from scratch, for each scheme and seed, then 200 evaluation episodes.

This is issue 17's reliability check: under the default config every scheme reaches the goal in
>= 95% of 200 evaluation episodes on every training seed, each in <= 5 minutes of training
(self-evaluation and restarts included) on this machine. It prints a Markdown row per scheme and
seed (timesteps, training wall time, attempts, success rate, mean steps to the goal, SAs per QI)
and, at the end, the verdict per scheme. Evaluation uses seed 1000, never a training seed.

    .venv/bin/python benchmarks/bench_training.py [--schemes reverb perfect] [--seeds 0 1 2]
        [--config FILE] [--set section.field=value] [--save DIR] [--quick]

``--save DIR`` keeps every policy as ``DIR/<scheme>-seed<k>.zip`` (the shipped policies are
those of seeds 0-4). ``--quick`` trains the first scheme only, 2,048 timesteps on one seed, and
evaluates 4 episodes, only to show that the benchmark still runs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from reverb_twin.agents.ppo import train
from reverb_twin.core.loading import load_config, parse_override
from reverb_twin.core.schemes import REPRODUCE_SCHEMES
from reverb_twin.studies.evaluation import evaluate_controller

MIN_SUCCESS = 0.95
MAX_TRAIN_SECONDS = 300.0
EVALUATION_SEED = 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", nargs="+", default=list(REPRODUCE_SCHEMES))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(range(10)))
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--config", action="append", default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--save", type=Path, default=None)
    parser.add_argument("--quick", action="store_true", help="a tiny run: does it still work")
    args = parser.parse_args()
    timesteps = None
    if args.quick:
        timesteps, args.seeds, args.episodes = 2048, args.seeds[:1], 4
        args.schemes = args.schemes[:1]
    config = load_config(args.config, dict(parse_override(o) for o in args.overrides))
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
    print(
        "| scheme | seed | timesteps | train [s] | attempts | success | steps to goal "
        "| SAs per QI |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    passed: dict[str, list[bool]] = {}
    slowest: dict[str, float] = {}
    kept: list[tuple[str, int, dict]] = []
    for scheme in args.schemes:
        for seed in args.seeds:
            start = time.perf_counter()
            policy = train(scheme, config, seed=seed, total_timesteps=timesteps, progress=False)
            seconds = time.perf_counter() - start
            if args.save is not None:
                policy.save(args.save / f"{scheme}-seed{seed}.zip")
            s = evaluate_controller(
                scheme, policy, config, args.episodes, seed=EVALUATION_SEED, progress=False
            )
            success = s["success_rate"]["mean"]
            attempts = len(policy.meta.get("selection", {}).get("attempts", [None]))
            ok = success >= MIN_SUCCESS and seconds <= MAX_TRAIN_SECONDS
            passed.setdefault(scheme, []).append(ok)
            slowest[scheme] = max(slowest.get(scheme, 0.0), seconds)
            kept.append((scheme, seed, policy.meta))
            shown = f"{success:.1%}" if ok else f"**{success:.1%}**"
            print(
                f"| {scheme} | {seed} | {policy.meta['total_timesteps']:,} | {seconds:.1f} | "
                f"{attempts} | {shown} | {s['steps']['mean']:.1f} | "
                f"{s['sensors_per_qi']['mean']:.3g} |",
                flush=True,
            )
    print()
    print("\n".join(attempt_lines(kept)))
    print()
    for scheme, results in passed.items():
        n, good = len(results), sum(results)
        needed = n
        verdict = "met" if good >= needed else "NOT met"
        print(
            f"{scheme}: {good} of {n} seeds reach >= {MIN_SUCCESS:.0%} success within "
            f"{MAX_TRAIN_SECONDS:.0f} s (needed {needed}): {verdict}; the slowest training "
            f"took {slowest[scheme] / MAX_TRAIN_SECONDS:.2f}x the budget"
        )


def attempt_lines(kept: list[tuple[str, int, dict]]) -> list[str]:
    """Every attempt of every training (its seed and each self-evaluation score: timesteps,
    success, mean steps), and which one was kept, as Markdown list items."""
    lines = ["Every attempt (timesteps: success on the self-evaluation, its mean steps):"]
    for scheme, seed, meta in kept:
        selection = meta.get("selection")
        if selection is None:
            lines.append(f"- {scheme} seed {seed}: one training, no self-evaluation")
            continue
        for k, attempt in enumerate(selection["attempts"]):
            scores = ", ".join(
                f"{s['timesteps'] // 1000}k: {s['success']:.0%} {s['steps']:.0f}"
                for s in attempt["scores"]
            )
            mark = " (kept)" if k == selection["chosen_attempt"] else ""
            lines.append(
                f"- {scheme} seed {seed}, attempt {k} (seed {attempt['seed']}){mark}: {scores}"
            )
    return lines


if __name__ == "__main__":
    main()
