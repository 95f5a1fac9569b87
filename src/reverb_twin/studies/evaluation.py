"""Quick evaluations: one controller over Monte Carlo episodes (:func:`evaluate_controller`, the
``reverb-twin evaluate`` command), or several schemes side by side (:func:`compare_schemes`), as
means with 95% CIs.

The episodes run in chunks on any backend, and their summary is tallied chunk by chunk
(:class:`~reverb_twin.stats.metrics.RunningSummary`), so memory does not grow with the
number of episodes. ``evaluate`` is the deprecated name of :func:`evaluate_controller` (a
DeprecationWarning; it goes in 0.4).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from typing import Any

from reverb_twin.agents.base import Controller
from reverb_twin.core.config.schema import Config
from reverb_twin.simulation.backends import Backend
from reverb_twin.simulation.montecarlo import run_monte_carlo
from reverb_twin.stats.metrics import RunningSummary

METRICS = {
    "success_rate": ("success rate", "{:.3f}"),
    "goal_share": ("goal share (last QIs)", "{:.3f}"),
    "steps": ("steps [QIs]", "{:.1f}"),
    "power_sum_w": ("transmit power sum [W]", "{:.4f}"),
    "sensors_per_qi": ("SAs per QI", "{:.3f}"),
    "requirement_share": ("requirement met", "{:.3f}"),
    "env_return": ("return", "{:.2f}"),
}
"""How each summary metric is labelled and printed; MRMSE rows are added per feature."""

EVALUATION_METRICS = (
    "success_rate",
    "goal_share",
    "steps",
    "env_return",
    "power_sum_w",
    "sensors_per_qi",
    "mrmse",
)
COMPARISON_METRICS = ("steps", "power_sum_w", "sensors_per_qi", "mrmse", "requirement_share")
"""``mrmse`` stands for one column per feature of the plant."""


def _label_and_format(metric: str) -> tuple[str, str]:
    if metric.startswith("mrmse_"):
        return f"RMSE {metric[len('mrmse_') :]}", "{:.5g}"
    return METRICS[metric]


def _expand(metrics: Sequence[str], summary: dict) -> list[str]:
    """The metrics with ``mrmse`` replaced by the summary's per-feature MRMSE metrics."""
    features = [m for m in summary if m.startswith("mrmse_")]
    return [f for m in metrics for f in (features if m == "mrmse" else [m])]


def evaluate_controller(
    scheme: str,
    controller: Controller,
    config: Config,
    episodes: int,
    seed: int = 1000,
    progress: bool = True,
    backend: Backend | None = None,
    chunk_runs: int | None = None,
) -> dict:
    """Run ``episodes`` episodes in chunks of ``chunk_runs`` (default
    :data:`~reverb_twin.simulation.montecarlo.CHUNK_RUNS`) on ``backend`` (None: in this
    process) and return the scheme's summary (mean, low, high per metric)."""
    summary = RunningSummary()
    run_monte_carlo(
        scheme,
        controller,
        config,
        episodes,
        seed=seed,
        record=(),
        progress=progress,
        chunk_runs=chunk_runs,
        backend=backend,
        on_chunk=summary.add,
    )
    return summary.result()[scheme]


def print_evaluation(
    scheme: str,
    controller: Controller,
    config: Config,
    episodes: int,
    seed: int = 1000,
    **run: Any,
) -> dict:
    """:func:`evaluate_controller` (``run``: its other keyword arguments) and print its table."""
    summary = evaluate_controller(scheme, controller, config, episodes, seed, **run)
    describe = getattr(controller, "describe", lambda: type(controller).__name__)()
    print(f"{scheme}: {episodes} episodes, seed {seed}, {describe}")
    for key in _expand(EVALUATION_METRICS, summary):
        label, fmt = _label_and_format(key)
        m = summary[key]
        print(
            f"  {label:<24} {fmt.format(m['mean'])}  "
            f"[95% CI {fmt.format(m['low'])}, {fmt.format(m['high'])}]"
        )
    return summary


def compare_schemes(
    schemes: Sequence[str],
    controller_for: Callable[[str], Controller],
    config: Config,
    runs: int,
    seed: int = 0,
    backend: Backend | None = None,
) -> dict[str, dict]:
    """Every scheme on the same ``runs`` episodes: run r starts from the same state under each,
    and draws its noise from its own stream, so differences come from the scheme alone.
    ``controller_for(scheme)`` gives the controller of each scheme."""
    return {
        scheme: evaluate_controller(
            scheme, controller_for(scheme), config, runs, seed, False, backend
        )
        for scheme in schemes
    }


def comparison_table(
    summaries: dict[str, dict], metrics: Sequence[str] = COMPARISON_METRICS
) -> str:
    """The means of :func:`compare_schemes` as a plain-text table, one row per scheme."""
    metrics = _expand(metrics, next(iter(summaries.values())))
    labels = [_label_and_format(key)[0] for key in metrics]
    widths = [max(len(label), 8) + 2 for label in labels]
    lines = [
        f"{'scheme':<12}"
        + "".join(f"{label:>{w}}" for label, w in zip(labels, widths, strict=True))
    ]
    for scheme, summary in summaries.items():
        cells = [_label_and_format(key)[1].format(summary[key]["mean"]) for key in metrics]
        lines.append(
            f"{scheme:<12}" + "".join(f"{c:>{w}}" for c, w in zip(cells, widths, strict=True))
        )
    return "\n".join(lines)


def __getattr__(name: str) -> Any:
    """``evaluate``, the deprecated name of :func:`evaluate_controller` (PEP 562)."""
    if name == "evaluate":
        warnings.warn(
            "reverb_twin.studies.evaluation.evaluate is deprecated and goes in 0.4: use "
            "evaluate_controller",
            DeprecationWarning,
            stacklevel=2,
        )
        return evaluate_controller
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
