"""Scoring configs on a backend: the Monte Carlo chunks of every scheme the targets need, each
scheme's means taken as its last chunk arrives, and each config's :class:`ConfigScore` (its
figures and loss) as its last scheme's arrive."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from reverb_twin.agents.resolver import PortableController
from reverb_twin.agents.transport import PolicyBytes
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.config.schema import Config
from reverb_twin.simulation.backends import Backend
from reverb_twin.simulation.montecarlo import chunk_tasks, joined_columns, run_jobs
from reverb_twin.stats.metrics import metric_means
from reverb_twin.studies.calibration import objective
from reverb_twin.studies.calibration.spec import CalibrationSpec


@dataclass
class ConfigScore:
    """One config's outcome: each target's figure (by label), the loss, every scheme's metric
    means; or the error that stopped it (a refused config, a non-finite run). ``seconds`` and
    ``pids`` say how long its chunks ran, and where."""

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
    policy: PolicyBytes | None,
    on_done: Callable[[int, ConfigScore], None] | None = None,
) -> list[ConfigScore]:
    """Each config's :class:`ConfigScore` (a string in ``configs`` is a refusal, kept as the
    error), every scheme driven by the spec's controller with ``policy`` (its policy's bytes,
    :meth:`CalibrationSpec.controller_bytes`); ``on_done(index, score)`` is called as each
    config completes."""
    scores = [ConfigScore(error=c) if isinstance(c, str) else ConfigScore() for c in configs]
    controller = PortableController(spec.source, policy)
    owners = [
        (i, scheme)
        for i, config in enumerate(configs)
        if not isinstance(config, str)
        for scheme in spec.schemes
    ]
    jobs = [
        chunk_tasks(
            scheme,
            controller,
            configs[i],
            spec.runs,
            seed=spec.eval_seed,
            record=(),
            state_space=None,
        )
        for i, scheme in owners
    ]
    for i, score in enumerate(scores):
        if score.error is not None and on_done is not None:
            on_done(i, score)
    arrived = [0] * len(configs)
    for job, results in run_jobs(jobs, pool):
        i, scheme = owners[job]
        score = scores[i]
        score.seconds += sum(r.seconds for r in results)
        score.pids += [r.pid for r in results]
        try:  # a run that is not finite: this config fails, the search goes on
            score.means[scheme] = metric_means(joined_columns(results))
        except ValueError as err:
            score.error = score.error or f"{scheme}: {err}"
        arrived[i] += 1
        if arrived[i] == len(spec.schemes):
            if score.error is None:
                figures = [objective.figure(t, score.means) for t in spec.targets]
                score.figures = {t.label: f for t, f in zip(spec.targets, figures, strict=True)}
                score.loss = objective.loss(spec.targets, figures)
            if on_done is not None:
                on_done(i, score)
    return scores
