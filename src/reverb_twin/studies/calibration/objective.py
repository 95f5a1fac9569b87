"""What a calibration trial measures, and how far it is from the paper.

A trial is one config. Each scheme the targets need runs ``runs`` Monte Carlo episodes under
the spec's fixed controller (:mod:`.scoring`); every trial runs the same runs (base seed
``eval_seed``), so two trials differ by their parameters alone (common random numbers). What a
scheme measures is its mean of every summary metric
(:func:`~reverb_twin.stats.metrics.metric_means`).

Each target's figure is a scheme's mean (or the ratio of two schemes' means, ``relative_to``);
its residual and the loss are

    residual_i = log(figure_i / value_i),      loss = sum_i weight_i * residual_i^2,

so a figure twice the paper's costs as much as one half of it, and targets of any unit weigh
alike. A figure of 0 (a scheme that never transmits) is taken as :data:`FLOOR` times its
target, so that the loss stays finite: residual log(1e-6) = -13.8.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from reverb_twin.studies.calibration.spec import Target

FLOOR = 1e-6
"""A figure below FLOOR times its target counts as that: log(0) would make the loss infinite."""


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
