"""Scoring configs on a backend: every scheme the targets need runs as one task
(:func:`~reverb_twin.studies.calibration.objective.measure_scheme`), and each config's
:class:`ConfigScore` (its figures and loss) is assembled as its last task arrives."""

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
class ConfigScore:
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


def score_configs(
    spec: CalibrationSpec,
    configs: Sequence[Config | str],
    pool: Backend,
    policy: bytes | None,
    on_done: Callable[[int, ConfigScore], None] | None = None,
) -> list[ConfigScore]:
    """Each config's :class:`ConfigScore` (a string in ``configs`` is a refusal, kept as the
    error); ``on_done(index, score)`` is called as each config completes."""
    scores = [ConfigScore(error=c) if isinstance(c, str) else ConfigScore() for c in configs]
    tasks = [
        objective.SchemeTask((i,), scheme, config, spec.runs, spec.eval_seed, policy)
        for i, config in enumerate(configs)
        if not isinstance(config, str)
        for scheme in spec.schemes
    ]
    for i, score in enumerate(scores):
        if score.error is not None and on_done is not None:
            on_done(i, score)
    for index, result in pool.run_unordered(objective.measure_scheme, tasks):
        task = tasks[index]
        (i,) = task.key
        score = scores[i]
        score.seconds += result.seconds
        score.pids.append(result.pid)
        if result.error is not None:
            score.error = score.error or f"{task.scheme}: {result.error}"
        else:
            score.means[task.scheme] = result.means
        if len(score.pids) == len(spec.schemes):
            if score.error is None:
                figures = [objective.figure(t, score.means) for t in spec.targets]
                score.figures = {t.label: f for t, f in zip(spec.targets, figures, strict=True)}
                score.loss = objective.loss(spec.targets, figures)
            if on_done is not None:
                on_done(i, score)
    return scores
