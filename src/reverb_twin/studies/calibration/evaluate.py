"""Evaluate configs on a backend: the Monte Carlo chunks of every scheme the targets need, each
scheme's means taken as its last chunk arrives, and each config's figures and loss as its last
scheme's arrive."""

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
class Evaluation:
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


def evaluate_configs(
    spec: CalibrationSpec,
    configs: Sequence[Config | str],
    pool: Backend,
    policy: PolicyBytes | None,
    on_done: Callable[[int, Evaluation], None] | None = None,
) -> list[Evaluation]:
    """Each config's :class:`Evaluation` (a string in ``configs`` is a refusal, kept as the
    error), every scheme driven by the spec's controller with ``policy`` (its policy's bytes,
    :meth:`CalibrationSpec.controller_bytes`); ``on_done(index, evaluation)`` is called as each
    config completes."""
    evaluations = [Evaluation(error=c) if isinstance(c, str) else Evaluation() for c in configs]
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
    for i, evaluation in enumerate(evaluations):
        if evaluation.error is not None and on_done is not None:
            on_done(i, evaluation)
    arrived = [0] * len(configs)
    for job, results in run_jobs(jobs, pool):
        i, scheme = owners[job]
        evaluation = evaluations[i]
        evaluation.seconds += sum(r.seconds for r in results)
        evaluation.pids += [r.pid for r in results]
        try:  # a run that is not finite: this config fails, the search goes on
            evaluation.means[scheme] = metric_means(joined_columns(results))
        except ValueError as err:
            evaluation.error = evaluation.error or f"{scheme}: {err}"
        arrived[i] += 1
        if arrived[i] == len(spec.schemes):
            if evaluation.error is None:
                figures = [objective.figure(t, evaluation.means) for t in spec.targets]
                evaluation.figures = {
                    t.label: f for t, f in zip(spec.targets, figures, strict=True)
                }
                evaluation.loss = objective.loss(spec.targets, figures)
            if on_done is not None:
                on_done(i, evaluation)
    return evaluations
