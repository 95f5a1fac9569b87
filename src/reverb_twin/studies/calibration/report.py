"""``report.md``: the fitted values, the residuals, the elasticities and the sensitivity
ranges of a calibration, and how to rerun it."""

from __future__ import annotations

import math
import shlex
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from reverb_twin.reporting.markdown import g, table
from reverb_twin.studies.calibration import figures
from reverb_twin.studies.calibration.objective import FLOOR
from reverb_twin.studies.calibration.spec import CalibrationSpec

CONTROLLER_NOTE = {
    "perfect-policy": "Every scheme is steered by the Perfect policy, certainty-"
    "equivalently: it is shown the state part of each scheme's observation (the EKF mean for "
    "Cost- and Error-based, the least-squares readings for Traditional), not the uncertainty "
    "the filtering schemes also observe (agents.state_only.StateOnlyPolicy). No policy is "
    "retrained per trial, so the figures measure what the sensing does under one controller.",
    "heuristic": "Every scheme is steered by the energy-pumping heuristic (no learning): the "
    "figures measure what the sensing does under one fixed controller.",
}


def _number(value: float | None) -> str:
    return "n/a" if value is None or not math.isfinite(value) else g(value)


def report(
    spec: CalibrationSpec, result: Mapping[str, Any], sensitivity: Mapping[str, Sequence[Any]]
) -> str:
    """The report's Markdown text."""
    best = result["best"]
    trials = result["trials"]
    lines = [
        "# Calibration",
        "",
        f"Spec: `{spec.path}`; controller `{spec.controller}`; {spec.runs} runs per scheme per "
        f"trial (eval seed {spec.eval_seed}, the same runs in every trial); TPE sampler seed "
        f"{spec.sampler_seed}. {trials['complete']} trials complete, {trials['failed']} failed, "
        f"of {trials['requested']} requested. Best: trial {best['trial']}, loss "
        f"{g(best['loss'])}.",
        "",
        f"Each target's residual is log(fitted / paper) (a figure of 0 counts as {FLOOR:g} "
        "times the paper's); the loss is the weighted sum of the squared residuals.",
        "",
        CONTROLLER_NOTE[spec.controller]
        + (
            f" Policy: `{spec.policy.name}` (sha256 {spec.resolved()['policy_sha256'][:16]}...)."
            if spec.policy is not None
            else ""
        ),
        "",
        "## Fitted values",
        "",
    ]
    lines += table(
        ["parameter", "range", "scale", "fitted"],
        [
            [
                f"`{p.name}`",
                f"[{g(p.low)}, {g(p.high)}]",
                "integer" if p.integer else ("log" if p.log else "linear"),
                g(best["parameters"][p.name], 4),
            ]
            for p in spec.parameters
        ],
    )
    lines += ["", "## Residuals", ""]
    lines += table(
        ["target", "paper", "fitted", "residual", "weight"],
        [
            [
                t["label"],
                g(t["paper"]),
                _number(t["fitted"]),
                f"{t['residual']:+.3f}",
                g(t["weight"]),
            ]
            for t in result["targets"]
        ],
    )
    lines += ["", f"![paper vs fitted]({figures.RESIDUALS})", ""]
    if result["elasticities"]:
        lines += _sensitivity(spec, result, sensitivity)
    lines += [
        "## Loss per trial",
        "",
        f"![loss per trial]({figures.HISTORY})",
        "",
        "## Rerun",
        "",
        "```",
        result["command"] or f"reverb-twin calibrate {shlex.quote(str(spec.path))} --out DIR",
        "```",
        "",
        "`--resume` continues the study in the folder's `study.journal` to `--trials N`; "
        "`trials.parquet` holds every trial's parameters, figures and scheme means.",
        "",
    ]
    return "\n".join(lines)


def _sensitivity(
    spec: CalibrationSpec, result: Mapping[str, Any], sensitivity: Mapping[str, Sequence[Any]]
) -> list[str]:
    """The elasticity table, and each figure's range over each parameter's scan."""
    e = {(r["parameter"], r["target"]): r["elasticity"] for r in result["elasticities"]}
    labels = [t.label for t in spec.targets]
    lines = [
        "## Sensitivity",
        "",
        "Elasticity d log figure / d log parameter at the best point (central difference, "
        "about 5% each way, the same runs):",
        "",
    ]
    lines += table(
        ["parameter", *labels],
        [
            [f"`{p.name}`", *[_number(e[p.name, label]) for label in labels]]
            for p in spec.parameters
        ],
    )
    parameter = np.asarray(sensitivity["parameter"], dtype=str)
    target = np.asarray(sensitivity["target"], dtype=str)
    kind = np.asarray(sensitivity["kind"], dtype=str)
    figure = np.asarray(sensitivity["figure"], dtype=float)
    rows = []
    for p in spec.parameters:
        cells = []
        for label in labels:
            chosen = figure[(parameter == p.name) & (target == label) & (kind == "scan")]
            chosen = chosen[np.isfinite(chosen)]
            cells.append(f"{g(chosen.min())} to {g(chosen.max())}" if chosen.size else "n/a")
        rows.append([f"`{p.name}`", *cells])
    lines += [
        "",
        f"Each figure's range as one parameter moves over its range ({spec.sensitivity_points} "
        "values), the others at the best point:",
        "",
    ]
    lines += table(["parameter", *labels], rows)
    lines += ["", f"![sensitivity]({figures.SENSITIVITY})", ""]
    return lines
