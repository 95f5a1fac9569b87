"""The calibration's figures: the loss per trial, the sensitivity grid, paper vs fitted.

Drawn with :class:`matplotlib.figure.Figure` on the Agg canvas and written atomically through
:func:`reverb_twin.reporting.figures.save_figure`, like every figure of the package.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator, NullFormatter

from reverb_twin.reporting.figures import save_figure
from reverb_twin.studies.calibration.spec import CalibrationSpec

HISTORY = "history.png"
SENSITIVITY = "sensitivity.png"
RESIDUALS = "residuals.png"
FIGURES = (HISTORY, SENSITIVITY, RESIDUALS)

Columns = Mapping[str, Sequence[Any]]
"""A table as columns: the trials', or the sensitivity scan's."""
Point = Mapping[str, float]
"""A value per calibrated parameter (the best trial's, say)."""


def draw_history(path: Path, trials: Columns) -> Path:
    """Each complete trial's loss, and the best so far, against the trial number."""
    number = np.asarray(trials["number"], dtype=float)
    loss = np.asarray(trials["loss"], dtype=float)
    done = np.isfinite(loss)
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.add_subplot()
    ax.scatter(number[done], loss[done], s=12, color="tab:blue", label="trial")
    order = np.argsort(number[done])
    best = np.minimum.accumulate(loss[done][order])
    ax.step(number[done][order], best, where="post", color="tab:red", label="best so far")
    if done.any() and loss[done].min() > 0:
        ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel("loss = sum w (log figure / paper)^2")
    ax.legend()
    return save_figure(fig, path)


def draw_sensitivity(
    path: Path,
    spec: CalibrationSpec,
    best: Point,
    table: Columns,
) -> Path:
    """A grid, targets (rows) x parameters (columns): each figure over the parameter's scan,
    the others at the best point; the paper's value dashed, the best value dotted."""
    rows, cols = len(spec.targets), len(spec.parameters)
    fig = Figure(figsize=(2.6 * cols + 0.6, 2.0 * rows + 0.6), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex="col")
    parameter = np.asarray(table["parameter"], dtype=str)
    target = np.asarray(table["target"], dtype=str)
    kind = np.asarray(table["kind"], dtype=str)
    value = np.asarray(table["value"], dtype=float)
    figure = np.asarray(table["figure"], dtype=float)
    for i, t in enumerate(spec.targets):
        for j, p in enumerate(spec.parameters):
            ax = axes[i, j]
            chosen = (parameter == p.name) & (target == t.label) & (kind == "scan")
            order = np.argsort(value[chosen])
            ax.plot(value[chosen][order], figure[chosen][order], "o-", color="tab:blue", ms=3)
            ax.axhline(t.value, color="tab:green", ls="--", lw=1)
            ax.axvline(best[p.name], color="tab:red", ls=":", lw=1)
            if p.log:
                ax.set_xscale("log")
                ax.xaxis.set_minor_formatter(NullFormatter())
            shown = figure[chosen][np.isfinite(figure[chosen])]
            if shown.size and shown.min() > 0 and shown.max() > 20 * shown.min():
                ax.set_yscale("log")  # a figure over orders of magnitude (power vs alpha)
            if i == rows - 1:
                ax.set_xlabel(p.name, fontsize=8)
            if j == 0:
                ax.set_ylabel(t.label, fontsize=8)
            ax.tick_params(labelsize=7)
    fig.suptitle("sensitivity at the best point (dashed: paper; dotted: fitted value)", fontsize=9)
    return save_figure(fig, path)


def draw_residuals(path: Path, targets: Sequence[Mapping[str, Any]]) -> Path:
    """Per target, the paper's value and the fitted figure side by side, in the target's own
    units (one panel each)."""
    fig = Figure(figsize=(2.4 * len(targets) + 0.4, 3.2), layout="constrained")
    axes = fig.subplots(1, len(targets), squeeze=False)[0]
    for ax, t in zip(axes, targets, strict=True):
        ax.bar([0, 1], [t["paper"], t["fitted"]], color=["tab:green", "tab:blue"])
        ax.set_xticks([0, 1], ["paper", "fitted"])
        ax.set_title(f"{t['label']}\nresidual {t['residual']:+.3f}", fontsize=8)
        ax.tick_params(labelsize=7)
    return save_figure(fig, path)


def draw_all(
    folder: Path,
    spec: CalibrationSpec,
    result: Mapping[str, Any],
    *,
    trials: Columns,
    sensitivity: Columns,
) -> list[Path]:
    """Every figure of the calibration; the sensitivity grid only where there was a scan."""
    paths = [draw_history(folder / HISTORY, trials)]
    if len(sensitivity["parameter"]):
        best = result["best"]["parameters"]
        paths.append(draw_sensitivity(folder / SENSITIVITY, spec, best, sensitivity))
    paths.append(draw_residuals(folder / RESIDUALS, result["targets"]))
    return paths
