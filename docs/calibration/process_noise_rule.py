"""The rule that chooses the default process noise C_u (issue 10), and its table.

    reverb-twin sweep docs/calibration/process_noise_perfect.toml \
        --out docs/calibration/process_noise_perfect
    .venv/bin/python docs/calibration/process_noise_rule.py

The paper's plant is Gymnasium's MountainCarContinuous-v0, which is deterministic. Our true
plant draws the process noise C_u too (std (1e-3, 1e-4) times plant.process_noise_scale s), so a
large C_u is a different plant. The rule: the largest s, to a factor of two (s = 2^k; the 1%
thresholds are round numbers, and a finer step would only chase sampling noise), at which

1. Perfect under the energy-pumping heuristic needs within 1% of the QIs it needs at the
   smallest s (the sweep), and
2. a constant full push (a = +1 every QI), which never reaches the goal in the noiseless plant,
   reaches it in at most 1% of 2000 episodes: above that the noise itself carries the car over,
   and PPO can settle on pushing (measured: at s = 6 REVERB seeds 0 and 2 and Perfect seed 7
   learned the push, 46.5-48.5% success).

Writes docs/calibration/process_noise_rule.md.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from reverb_twin.core.loading import load_config
from reverb_twin.studies.evaluation import evaluate_controller

HERE = Path(__file__).parent
FIELD = "plant.process_noise_scale"
MAX_STEPS_CHANGE = 0.01
MAX_PUSH_SUCCESS = 0.01
PUSH_EPISODES = 2000
EVALUATION_SEED = 1000


class ConstantPush:
    """Full force to the right every QI, whatever the observation."""

    scheme = "perfect"

    def act(self, observation: np.ndarray) -> np.ndarray:
        return np.ones((len(observation), 1), dtype=np.float32)

    def describe(self) -> str:
        return "constant push a = +1"


def main() -> None:
    summary = pd.read_parquet(HERE / "process_noise_perfect" / "summary.parquet")
    steps = summary[summary.metric == "steps"].sort_values(FIELD)
    reference = float(steps["mean"].iloc[0])
    rows, chosen = [], None
    for scale, mean in zip(steps[FIELD], steps["mean"], strict=True):
        config = load_config(overrides={FIELD: float(scale)})
        push = evaluate_controller(
            "perfect", ConstantPush(), config, PUSH_EPISODES, seed=EVALUATION_SEED, progress=False
        )
        change = mean / reference - 1.0
        success = push["success_rate"]["mean"]
        ok = abs(change) <= MAX_STEPS_CHANGE and success <= MAX_PUSH_SUCCESS
        if ok and math.log2(scale).is_integer():
            chosen = scale
        rows.append(
            f"| {scale:g} | {mean:.2f} | {change:+.2%} | {success:.1%} | {'yes' if ok else 'no'} |"
        )
        print(rows[-1], flush=True)
    lines = [
        "# The default process noise C_u",
        "",
        "C_u = s^2 x the covariance of std (1e-3, 1e-4), correlation 0.5. Perfect's steps: the",
        "energy-pumping heuristic, 1000 runs (process_noise_perfect/); constant push:",
        f"{PUSH_EPISODES} episodes of a = +1, seed {EVALUATION_SEED}. Rule: the largest s with",
        f"|change| <= {MAX_STEPS_CHANGE:.0%} and push success <= {MAX_PUSH_SUCCESS:.0%}, among",
        "the powers of two (the other rows show where between them the rule stops holding).",
        "",
        "| s | Perfect steps | change | constant push success | rule holds |",
        "|---:|---:|---:|---:|---|",
        *rows,
        "",
        f"Chosen: s = {chosen:g}.",
        "",
    ]
    (HERE / "process_noise_rule.md").write_text("\n".join(lines))
    print(f"chosen s = {chosen:g}")


if __name__ == "__main__":
    main()
