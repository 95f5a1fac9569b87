"""A quick evaluation of one controller: Monte Carlo episodes and their means with 95% CIs."""

from __future__ import annotations

from reverb_twin.agents.base import Controller
from reverb_twin.config import Config
from reverb_twin.experiments.metrics import summarize
from reverb_twin.experiments.montecarlo import run_monte_carlo

_SHOWN = (
    ("success_rate", "success rate", "{:.3f}"),
    ("steps", "steps to goal [QIs]", "{:.1f}"),
    ("power_sum_w", "transmit power sum [W]", "{:.4f}"),
    ("sensors_per_qi", "SAs per QI", "{:.3f}"),
    ("mrmse_position", "RMSE position", "{:.5f}"),
    ("mrmse_velocity", "RMSE velocity", "{:.6f}"),
)


def evaluate(
    scheme: str,
    controller: Controller,
    config: Config,
    episodes: int,
    seed: int = 1000,
    progress: bool = True,
) -> dict:
    """Run ``episodes`` episodes and return the scheme's summary (mean, low, high per metric)."""
    result = run_monte_carlo(
        scheme, controller, config, episodes, seed=seed, record=(), progress=progress
    )
    return summarize(result.rows)[scheme]


def print_evaluation(
    scheme: str,
    controller: Controller,
    config: Config,
    episodes: int,
    seed: int = 1000,
    progress: bool = True,
) -> dict:
    """:func:`evaluate` and print its table."""
    summary = evaluate(scheme, controller, config, episodes, seed, progress)
    describe = getattr(controller, "describe", lambda: type(controller).__name__)()
    print(f"{scheme}: {episodes} episodes, seed {seed}, {describe}")
    for key, label, fmt in _SHOWN:
        m = summary[key]
        print(
            f"  {label:<24} {fmt.format(m['mean'])}  "
            f"[95% CI {fmt.format(m['low'])}, {fmt.format(m['high'])}]"
        )
    return summary
