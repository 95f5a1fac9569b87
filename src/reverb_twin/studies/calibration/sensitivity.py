"""How each fitted figure moves with each parameter, at the best point.

One parameter at a time, the others held at their best values:

- a *scan* over ``points`` values across the parameter's range (evenly spaced, or evenly on
  the log scale for a ``log`` parameter; integers rounded, each once);
- two *steps* beside the best value b, b * exp(-STEP) and b * exp(+STEP) (b - 1 and b + 1 for an
  integer), each kept within the range, for the elasticity of each figure f,

      e = d log f / d log p  ~  (log f(p+) - log f(p-)) / (log p+ - log p-),

  the central difference (one-sided at an end of the range). It is NaN where a value or figure
  is not positive or the steps coincide. Every evaluation runs the trial's runs (common random
  numbers), so the difference sees the parameter, not the Monte Carlo noise of fresh runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from reverb_twin.studies.calibration.scoring import ConfigScore
from reverb_twin.studies.calibration.spec import CalibrationSpec, Parameter

STEP = 0.05
"""The log step of the elasticity's central difference: about 5% each way."""


@dataclass(frozen=True)
class Probe:
    """One value of one parameter, the others at the best point; ``kind`` is scan or step."""

    parameter: str
    value: float
    kind: str


def scan_values(parameter: Parameter, points: int) -> list[float]:
    """``points`` values across the parameter's range (module doc)."""
    if points == 0:
        return []
    if parameter.log:
        values = np.geomspace(parameter.low, parameter.high, points)
    else:
        values = np.linspace(parameter.low, parameter.high, points)
    if parameter.integer:
        return [float(v) for v in dict.fromkeys(np.rint(values))]
    return [float(v) for v in values]


def step_values(parameter: Parameter, best: float) -> tuple[float, float]:
    """The two values beside ``best`` for the elasticity, within the range."""
    if parameter.integer:
        below, above = best - 1, best + 1
    else:
        below, above = best * math.exp(-STEP), best * math.exp(STEP)
        if best <= 0:  # no relative step from zero: step by STEP of the range instead
            width = STEP * (parameter.high - parameter.low)
            below, above = best - width, best + width
    return max(below, parameter.low), min(above, parameter.high)


def plan(spec: CalibrationSpec, best: Mapping[str, float]) -> list[Probe]:
    """Every parameter's scan, then every parameter's two steps beside ``best``."""
    scans = [
        Probe(p.name, v, "scan")
        for p in spec.parameters
        for v in scan_values(p, spec.sensitivity_points)
    ]
    steps = [
        Probe(p.name, v, "step") for p in spec.parameters for v in step_values(p, best[p.name])
    ]
    return scans + steps


def elasticities(
    spec: CalibrationSpec,
    best: Mapping[str, float],
    probes: Sequence[Probe],
    scores: Sequence[ConfigScore],
) -> list[dict[str, object]]:
    """A row per (parameter, target): the best value and the elasticity (module doc), from
    the scores of :func:`plan`'s probes."""
    rows = []
    for p in spec.parameters:
        steps = [
            (probe.value, ev)
            for probe, ev in zip(probes, scores, strict=True)
            if probe.parameter == p.name and probe.kind == "step"
        ]
        (low, below), (high, above) = steps
        for t in spec.targets:
            f_low, f_high = (
                below.figures.get(t.label, math.nan),
                above.figures.get(t.label, math.nan),
            )
            usable = all(x > 0 for x in (low, high, f_low, f_high)) and high > low
            e = (
                (math.log(f_high) - math.log(f_low)) / (math.log(high) - math.log(low))
                if usable
                else math.nan
            )
            rows.append(
                {"parameter": p.name, "target": t.label, "best": best[p.name], "elasticity": e}
            )
    return rows
