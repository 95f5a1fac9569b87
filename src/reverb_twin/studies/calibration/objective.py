"""What a calibration trial measures, and how far it is from the paper.

A trial is one config. Each scheme the targets need runs ``runs`` Monte Carlo episodes under
the spec's fixed controller (:func:`measure_scheme`, one task per scheme, through
:func:`~reverb_twin.simulation.montecarlo.run_monte_carlo`); every trial runs the same runs
(base seed ``eval_seed``), so two trials differ by their parameters alone (common random
numbers). A task returns the scheme's mean of every summary metric.

Each target's figure is a scheme's mean (or the ratio of two schemes' means, ``relative_to``);
its residual and the loss are

    residual_i = log(figure_i / value_i),      loss = sum_i weight_i * residual_i^2,

so a figure twice the paper's costs as much as one half of it, and targets of any unit weigh
alike. A figure of 0 (a scheme that never transmits) is taken as :data:`FLOOR` times its
target, so that the loss stays finite: residual log(1e-6) = -13.8.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from reverb_twin.core.config.schema import Config
from reverb_twin.simulation.montecarlo import run_monte_carlo
from reverb_twin.stats.metrics import features_of, summary_metrics
from reverb_twin.studies.calibration.controller import make_controller
from reverb_twin.studies.calibration.spec import Target

FLOOR = 1e-6
"""A figure below FLOOR times its target counts as that: log(0) would make the loss infinite."""


@dataclass(frozen=True)
class SchemeTask:
    """``runs`` runs (base seed ``eval_seed``) of ``scheme`` under ``config``, driven by the
    policy of the bytes ``policy`` (None: the heuristic). ``key`` says what it belongs to."""

    key: tuple[int | str, ...]
    scheme: str
    config: Config
    runs: int
    eval_seed: int
    policy: bytes | None


@dataclass(frozen=True)
class SchemeResult:
    """A scheme's mean of each summary metric, where and how long it ran; or the error that
    stopped its runs (a non-finite number), the means then empty."""

    means: dict[str, float]
    seconds: float
    pid: int
    error: str | None = None


def measure_scheme(task: SchemeTask) -> SchemeResult:
    """Run the task's episodes; the means of every summary metric (a worker's task)."""
    started = time.perf_counter()
    controller = make_controller(task.scheme, task.config, task.policy)
    try:
        columns = run_monte_carlo(
            task.scheme,
            controller,
            task.config,
            task.runs,
            seed=task.eval_seed,
            record=(),
            progress=False,
        ).columns
    except ValueError as err:  # a run that is not finite: this trial fails, the search goes on
        return SchemeResult({}, time.perf_counter() - started, os.getpid(), str(err))
    metrics = summary_metrics(features_of(columns))
    means = {metric: float(np.mean(columns[column])) for metric, column in metrics.items()}
    return SchemeResult(means, time.perf_counter() - started, os.getpid())


def figure(target: Target, means: Mapping[str, Mapping[str, float]]) -> float:
    """The target's figure from the schemes' means (``means[scheme][metric]``)."""
    value = means[target.scheme][target.metric]
    if target.relative_to is None:
        return value
    reference = means[target.relative_to][target.metric]
    return value / reference if reference > 0 else math.inf


def residual(target: Target, measured: float) -> float:
    """log(measured / target), the measured figure floored at FLOOR * target (module doc)."""
    if not math.isfinite(measured):
        return math.inf
    return math.log(max(measured, FLOOR * target.value) / target.value)


def loss(targets: Sequence[Target], figures: Sequence[float]) -> float:
    """sum_i weight_i * residual_i^2 over the targets and their measured figures."""
    return sum(t.weight * residual(t, f) ** 2 for t, f in zip(targets, figures, strict=True))
