"""Evaluate configs on a backend: every scheme the targets need, one task each, assembled per
config into its figures and loss as its last task arrives."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.config.schema import Config
from reverb_twin.simulation.backends import Backend
from reverb_twin.studies.calibration import objective
from reverb_twin.studies.calibration.spec import CalibrationSpec


@dataclass
class Evaluation:
    """One config's outcome: each target's figure (by label), the loss, every scheme's metric
    means; or the error that stopped it (a refused config, a non-finite run)."""

    figures: dict[str, float] = field(default_factory=dict)
    loss: float = math.nan
    means: dict[str, dict[str, float]] = field(default_factory=dict)
    seconds: float = 0.0
    pids: list[int] = field(default_factory=list)
    error: str | None = None


def config_or_error(spec: CalibrationSpec, values: dict[str, float]) -> Config | str:
    """The config of these parameter values, or why it is refused."""
    try:
        return spec.config_at(values)
    except ConfigError as err:
        return f"config refused: {err}"


def evaluate_configs(
    spec: CalibrationSpec,
    configs: Sequence[Config | str],
    pool: Backend,
    policy: bytes | None,
    on_done: Callable[[int, Evaluation], None] | None = None,
) -> list[Evaluation]:
    """Each config's :class:`Evaluation` (a string in ``configs`` is a refusal, kept as the
    error); ``on_done(index, evaluation)`` is called as each config completes."""
    evaluations = [Evaluation(error=c) if isinstance(c, str) else Evaluation() for c in configs]
    tasks = [
        objective.SchemeTask((i,), scheme, config, spec.runs, spec.eval_seed, policy)
        for i, config in enumerate(configs)
        if not isinstance(config, str)
        for scheme in spec.schemes
    ]
    for i, evaluation in enumerate(evaluations):
        if evaluation.error is not None and on_done is not None:
            on_done(i, evaluation)
    for index, result in pool.run_unordered(objective.evaluate_scheme, tasks):
        task = tasks[index]
        (i,) = task.key
        evaluation = evaluations[i]
        evaluation.seconds += result.seconds
        evaluation.pids.append(result.pid)
        if result.error is not None:
            evaluation.error = evaluation.error or f"{task.scheme}: {result.error}"
        else:
            evaluation.means[task.scheme] = result.means
        if len(evaluation.pids) == len(spec.schemes):
            if evaluation.error is None:
                figures = [objective.figure(t, evaluation.means) for t in spec.targets]
                evaluation.figures = {
                    t.label: f for t, f in zip(spec.targets, figures, strict=True)
                }
                evaluation.loss = objective.loss(spec.targets, figures)
            if on_done is not None:
                on_done(i, evaluation)
    return evaluations
