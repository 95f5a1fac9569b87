"""What a calibration writes in its folder, from the study's trials and the sensitivity scan.

- ``calibration.json``: the spec, the best trial's parameters and loss, and per target the
  paper's value, the fitted figure and the residual; the elasticities; the timing;
- ``trials.parquet``: a row per trial: number, state, loss, each parameter, each target's
  figure and residual (``figure <label>``, ``residual <label>``), each scheme's metric means
  (``<scheme>.<metric>``), the CPU seconds of its tasks, and the error of a failed one;
- ``sensitivity.parquet``: a row per probe and target (parameter, value, kind, target, figure,
  loss); ``elasticities.parquet``: a row per parameter and target;
- ``history.png``, ``sensitivity.png``, ``residuals.png``
  (:mod:`reverb_twin.studies.calibration.figures`) and ``report.md``
  (:mod:`reverb_twin.studies.calibration.report`);
- ``calibration-manifest.json`` (:func:`make_manifest`), written when the study opens, and
  ``study.journal`` (:mod:`.study`).

Every file is written atomically.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from reverb_twin import __version__
from reverb_twin.results import manifest
from reverb_twin.results.atomic import atomic_write_text
from reverb_twin.results.formats import CALIBRATE
from reverb_twin.results.tables import write_table
from reverb_twin.studies.calibration import figures, objective, report, study
from reverb_twin.studies.calibration.scoring import ConfigScore
from reverb_twin.studies.calibration.sensitivity import Probe, elasticities
from reverb_twin.studies.calibration.spec import CalibrationSpec

CALIBRATION_JSON = "calibration.json"
TRIALS_FILE = "trials.parquet"
SENSITIVITY_FILE = "sensitivity.parquet"
ELASTICITIES_FILE = "elasticities.parquet"
REPORT_FILE = "report.md"
OUTPUTS = (
    study.JOURNAL,
    CALIBRATION_JSON,
    TRIALS_FILE,
    SENSITIVITY_FILE,
    ELASTICITIES_FILE,
    REPORT_FILE,
    *figures.FIGURES,
)
"""What a calibration writes beside its manifest: what ``force`` deletes."""


def make_manifest(spec: CalibrationSpec, command: str | None) -> dict[str, Any]:
    """``calibration-manifest.json``: the kind of the folder and the spec it calibrates (its
    identity, :meth:`CalibrationSpec.identity`), in the format
    :data:`reverb_twin.results.formats.CALIBRATE`."""
    return {
        "format": CALIBRATE.version,
        "kind": CALIBRATE.kind,
        "spec": spec.identity(),
        "command": command,
        "version": __version__,
        "created": manifest.created(),
    }


def trial_columns(spec: CalibrationSpec, trials: Sequence[FrozenTrial]) -> dict[str, list]:
    """The columns of ``trials.parquet``, one entry per trial (NaN where a trial has none)."""
    schemes_metrics = sorted(
        {
            (s, m)
            for t in trials
            for s, means in t.user_attrs.get("means", {}).items()
            for m in means
        }
    )
    columns: dict[str, list] = {"number": [], "state": [], "loss": []}
    for t in trials:
        figures_ = t.user_attrs.get("figures", {})
        columns["number"].append(t.number)
        columns["state"].append(t.state.name)
        columns["loss"].append(t.value if t.state == TrialState.COMPLETE else math.nan)
        for p in spec.parameters:
            columns.setdefault(p.name, []).append(float(t.params.get(p.name, math.nan)))
        for target in spec.targets:
            value = figures_.get(target.label, math.nan)
            columns.setdefault(f"figure {target.label}", []).append(value)
            measured = objective.residual(target, value) if math.isfinite(value) else math.nan
            columns.setdefault(f"residual {target.label}", []).append(measured)
        for scheme, metric in schemes_metrics:
            mean = t.user_attrs.get("means", {}).get(scheme, {}).get(metric, math.nan)
            columns.setdefault(f"{scheme}.{metric}", []).append(mean)
        columns.setdefault("seconds", []).append(t.user_attrs.get("seconds", math.nan))
        columns.setdefault("error", []).append(t.user_attrs.get(study.ERROR_ATTR, ""))
    return columns


def sensitivity_columns(
    spec: CalibrationSpec, probes: Sequence[Probe], evaluations: Sequence[ConfigScore]
) -> dict[str, list]:
    """The columns of ``sensitivity.parquet``: a row per probe and target."""
    rows = [
        {
            "parameter": probe.parameter,
            "value": probe.value,
            "kind": probe.kind,
            "target": target.label,
            "figure": ev.figures.get(target.label, math.nan),
            "loss": ev.loss,
            "error": ev.error or "",
        }
        for probe, ev in zip(probes, evaluations, strict=True)
        for target in spec.targets
    ]
    names = ("parameter", "value", "kind", "target", "figure", "loss", "error")
    return {name: [row[name] for row in rows] for name in names}


def summary(
    spec: CalibrationSpec,
    trials: Sequence[FrozenTrial],
    best: Mapping[str, float],
    elasticity_rows: list[dict[str, Any]],
    seconds: float,
    command: str | None,
) -> dict[str, Any]:
    """What ``calibration.json`` holds."""
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    winner = min(complete, key=lambda t: t.value)
    fitted = winner.user_attrs["figures"]
    cpu = [t.user_attrs["seconds"] for t in complete if "seconds" in t.user_attrs]
    return {
        "spec": spec.resolved(),
        "command": command,
        "optuna": optuna.__version__,
        "trials": {
            "requested": spec.trials,
            "complete": len(complete),
            "failed": sum(t.state == TrialState.FAIL for t in trials),
        },
        "best": {"trial": winner.number, "loss": winner.value, "parameters": dict(best)},
        "targets": [
            {
                "label": t.label,
                "scheme": t.scheme,
                "metric": t.metric,
                "relative_to": t.relative_to,
                "weight": t.weight,
                "paper": t.value,
                "fitted": fitted[t.label],
                "residual": objective.residual(t, fitted[t.label]),
            }
            for t in spec.targets
        ],
        "elasticities": elasticity_rows,
        "seconds": {
            "wall": round(seconds, 2),
            "trial_cpu_mean": round(float(np.mean(cpu)), 3) if cpu else None,
        },
    }


def _plain(value: Any) -> Any:
    """``value`` with every non-finite float as None (null): strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def write_all(
    folder: Path,
    spec: CalibrationSpec,
    trials: Sequence[FrozenTrial],
    best: Mapping[str, float],
    probes: Sequence[Probe],
    scanned: Sequence[ConfigScore],
    seconds: float,
    command: str | None,
) -> None:
    """Write every output of the calibration (module doc)."""
    rows = elasticities(spec, best, probes, scanned) if probes else []
    result = summary(spec, trials, best, rows, seconds, command)
    trial_table = trial_columns(spec, trials)
    sensitivity_table = sensitivity_columns(spec, probes, scanned)
    write_table(folder / TRIALS_FILE, trial_table)
    write_table(folder / SENSITIVITY_FILE, sensitivity_table)
    names = ("parameter", "target", "best", "elasticity")
    write_table(folder / ELASTICITIES_FILE, {n: [r[n] for r in rows] for n in names})
    text = json.dumps(_plain(result), indent=2, allow_nan=False)
    atomic_write_text(folder / CALIBRATION_JSON, text + "\n")
    figures.draw_all(folder, spec, result, trials=trial_table, sensitivity=sensitivity_table)
    atomic_write_text(folder / REPORT_FILE, report.report(spec, result, sensitivity_table))
