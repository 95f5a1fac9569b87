"""The sweep figures (issue 9), drawn from a sweep folder's summary, once it is verified: the
summary recomputed from the point files (each checked against ``sweep.json``: sha256 and the
identity of its point) must be the one in ``summary.parquet``.

- ``pareto.png``: per plant feature, the transmit power (sum per episode) against the MRMSE,
  one marker series per scheme over every point, with 95% CI bars: down and left is better;
- a 1-D grid, ``metrics.png``: each main metric against the swept field, one line per scheme
  with its 95% CI band;
- a 2-D grid, ``power_ratio_<baseline>.png``: the baseline's power over REVERB's at each pair
  of values of the two fields, one heatmap per baseline scheme (> 1: REVERB spends less).

A grid of more fields gets the Pareto view only. Each ``*_figure`` function builds a
:class:`~matplotlib.figure.Figure` from a :class:`SweepSummary` and returns it, so that the
drawn data can be read back; :func:`draw_sweep_figures` verifies a folder and
:func:`save_sweep_figures` saves its figures under ``figures/`` atomically, as the
reproduction figures are saved (:mod:`reverb_twin.reporting.figures`).
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from reverb_twin.core.schemes import display_name
from reverb_twin.reporting.colors import scheme_color
from reverb_twin.reporting.figures import save_figure
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.formats import SWEEP
from reverb_twin.results.manifest import read_manifest
from reverb_twin.results.sweep_tables import verified_summary
from reverb_twin.results.tables import read_table

log = logging.getLogger(__name__)

SWEEP_MANIFEST = "sweep.json"
SUMMARY = "summary.parquet"
FIGURES = "figures"
PARETO = "pareto.png"
METRICS = "metrics.png"
REFERENCE = "reverb"  # the scheme the power ratios divide by
POWER = "power_sum_w"

LABELS = {
    "steps": "steps per episode [QI]",
    POWER: "transmit power, sum per episode [W]",
    "sensors_per_qi": "SAs per QI",
    "success_rate": "success rate",
}
SUMMARY_COLUMNS = ("point", "scheme", "metric", "mean", "low", "high")


def _label(metric: str) -> str:
    if metric.startswith("mrmse_"):
        return f"MRMSE of {metric[len('mrmse_') :]}"
    return LABELS.get(metric, metric)


def _spans_decades(means: np.ndarray) -> bool:
    """A log axis shows these means better: all positive, spanning more than a decade."""
    means = np.asarray(means, dtype=float)
    return bool(means.size >= 2 and np.all(means > 0) and means.max() > 10 * means.min())


def _log_safe(mean: np.ndarray, low: np.ndarray) -> np.ndarray:
    # The lower CI end of a small positive mean can be <= 0, which a log axis cannot show.
    return np.where(low > 0, low, mean * 1e-3)


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FieldAxis:
    """How a swept field is drawn: its distinct values in axis order, and whether they are
    numbers (drawn at their values, on a log axis when they span more than a decade) or
    categories (strings, booleans, lists as JSON text: drawn at 0, 1, ... in order of first
    appearance)."""

    name: str
    values: tuple[Any, ...]
    numeric: bool

    @classmethod
    def of(cls, name: str, column: np.ndarray) -> FieldAxis:
        """The axis of field ``name`` from its column: numeric if every value is a finite number."""
        numeric = column.dtype.kind in "iu" or (
            column.dtype.kind == "f" and bool(np.all(np.isfinite(column)))
        )
        if numeric:
            return cls(name, tuple(np.unique(column).tolist()), True)
        return cls(name, tuple(dict.fromkeys(column.tolist())), False)

    @property
    def log(self) -> bool:
        """Whether the axis is drawn on a log scale (numeric values spanning decades)."""
        return self.numeric and _spans_decades(np.array(self.values))

    def indices(self, column: np.ndarray) -> np.ndarray:
        """The index of each value of ``column`` in :attr:`values`."""
        index = {value: i for i, value in enumerate(self.values)}
        return np.array([index[v] for v in column.tolist()], dtype=int)

    def positions(self, column: np.ndarray) -> np.ndarray:
        """Where values of this field lie on the axis."""
        if self.numeric:
            return np.asarray(column, dtype=float)
        return self.indices(column).astype(float)

    @property
    def labels(self) -> list[str]:
        """The tick labels of the axis' values."""
        return [f"{v:g}" if self.numeric else str(v) for v in self.values]

    def apply(self, ax: Axes) -> None:
        """Scale, ticks and label of ``ax``'s x axis."""
        if self.log:
            ax.set_xscale("log")
        if not self.numeric or len(self.values) <= 12:  # else matplotlib's own ticks read better
            ticks = self.values if self.numeric else range(len(self.values))
            ax.set_xticks(list(ticks), self.labels)
            ax.xaxis.set_minor_locator(NullLocator())  # a log axis's minor labels would clash
        ax.set_xlabel(self.name)


@dataclass(frozen=True)
class SweepSummary:
    """A sweep's ``summary.parquet`` (long format: one row per point, scheme and metric) and
    the swept ``fields`` named by its ``sweep.json``, in order."""

    path: Path
    fields: tuple[str, ...]
    columns: dict[str, np.ndarray]

    @property
    def schemes(self) -> list[str]:
        """The schemes, in order of first appearance."""
        return list(dict.fromkeys(self.columns["scheme"].tolist()))

    @property
    def metrics(self) -> list[str]:
        """The metric names of the summary, in first-seen order."""
        return list(dict.fromkeys(self.columns["metric"].tolist()))

    @property
    def features(self) -> list[str]:
        """The plant's features, from the MRMSE metrics."""
        return [m[len("mrmse_") :] for m in self.metrics if m.startswith("mrmse_")]

    def axis(self, field: str) -> FieldAxis:
        """How ``field`` is drawn; categories in the order of the points that set them."""
        order = np.argsort(self.columns["point"], kind="stable")
        return FieldAxis.of(field, self.columns[field][order])

    def rows(self, scheme: str, metric: str) -> dict[str, np.ndarray]:
        """Every column of the rows of one scheme and metric, ordered by point id."""
        keep = np.flatnonzero(
            (self.columns["scheme"] == scheme) & (self.columns["metric"] == metric)
        )
        keep = keep[np.argsort(self.columns["point"][keep], kind="stable")]
        return {name: values[keep] for name, values in self.columns.items()}

    @property
    def runs_text(self) -> str:
        """How many episodes each mean pools, as a caption says it."""
        if "n" not in self.columns:
            return "runs"
        low, high = int(self.columns["n"].min()), int(self.columns["n"].max())
        return f"{low} runs" if low == high else f"{low}-{high} runs"


def load_sweep_summary(folder: str | os.PathLike[str]) -> SweepSummary:
    """Read ``sweep.json``'s swept fields and ``summary.parquet`` as they are (unverified:
    :func:`verified_sweep_summary` checks them); a missing or damaged file, or a table without
    the columns of the sweep format, raises :class:`ResultsDamagedError` naming it."""
    folder = Path(folder)
    manifest = folder / SWEEP_MANIFEST
    try:
        fields = json.loads(manifest.read_text(encoding="utf-8")).get("fields")
    except FileNotFoundError:
        raise ResultsDamagedError(f"{manifest} is missing: {folder} holds no sweep") from None
    except (OSError, ValueError, AttributeError) as err:
        raise ResultsDamagedError(f"{manifest} is damaged or not a JSON object ({err})") from None
    if not isinstance(fields, list) or not all(isinstance(f, str) for f in fields):
        raise ResultsDamagedError(f"{manifest} lacks 'fields', the list of swept field names")
    path = folder / SUMMARY
    columns = read_table(path)
    missing = [c for c in (*SUMMARY_COLUMNS, *fields) if c not in columns]
    if missing:
        raise ResultsDamagedError(f"{path} lacks the columns {missing} of a sweep summary")
    if not len(columns["point"]):
        raise ResultsDamagedError(f"{path} holds no rows")
    return SweepSummary(path, tuple(fields), columns)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))


def verified_sweep_summary(folder: str | os.PathLike[str]) -> SweepSummary:
    """A finished sweep's summary, verified: ``sweep.json`` checked by the one manifest reader,
    every point file checked against it (:func:`.sweep_tables.verified_summary`), and the
    summary recomputed from them equal to ``summary.parquet``; anything else raises
    :class:`ResultsDamagedError` naming the file."""
    folder = Path(folder)
    recomputed = verified_summary(folder, read_manifest(folder, SWEEP))
    summary = load_sweep_summary(folder)
    stored = summary.columns
    if list(stored) != list(recomputed) or not all(
        _same(stored[name], recomputed[name]) for name in recomputed
    ):
        raise ResultsDamagedError(
            f"{summary.path} is not the summary of the point files beside it: run the sweep "
            "again with --resume to rewrite it"
        )
    return summary


# --------------------------------------------------------------------------------------------
# The figures
# --------------------------------------------------------------------------------------------
def _common_points(
    a: dict[str, np.ndarray], b: dict[str, np.ndarray]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Two sets of rows (of :meth:`SweepSummary.rows`) cut to the points they share."""
    _, i, j = np.intersect1d(a["point"], b["point"], return_indices=True)
    return {k: v[i] for k, v in a.items()}, {k: v[j] for k, v in b.items()}


def _error_bars(rows: dict[str, np.ndarray], log_scale: bool) -> list[np.ndarray]:
    """The lengths of the CI bars below and above each mean."""
    low = _log_safe(rows["mean"], rows["low"]) if log_scale else rows["low"]
    return [np.maximum(rows["mean"] - low, 0), np.maximum(rows["high"] - rows["mean"], 0)]


def pareto_figure(summary: SweepSummary) -> Figure:
    """Power against MRMSE, one panel per feature and one marker series per scheme across all
    points, with 95% CI bars on both axes; log axes where the means span over a decade."""
    features = summary.features
    if POWER not in summary.metrics or not features:
        raise ResultsDamagedError(
            f"{summary.path} lacks the metrics {POWER!r} and mrmse_<feature> of a Pareto view"
        )
    fig = Figure(figsize=(4.6 * len(features) + 1.0, 4.2), layout="constrained")
    axes = fig.subplots(1, len(features), squeeze=False)[0]
    for ax, feature in zip(axes, features, strict=True):
        series = {
            s: _common_points(summary.rows(s, f"mrmse_{feature}"), summary.rows(s, POWER))
            for s in summary.schemes
        }
        series = {s: xy for s, xy in series.items() if len(xy[0]["point"])}
        log_x = _spans_decades(np.concatenate([[], *(x["mean"] for x, _ in series.values())]))
        log_y = _spans_decades(np.concatenate([[], *(y["mean"] for _, y in series.values())]))
        for scheme, (x, y) in series.items():
            ax.errorbar(
                x["mean"],
                y["mean"],
                xerr=_error_bars(x, log_x),
                yerr=_error_bars(y, log_y),
                fmt="o",
                color=scheme_color(scheme, summary.schemes.index(scheme)),
                label=display_name(scheme),
                capsize=3,
                lw=1,
                ms=5,
            )
        if log_x:
            ax.set_xscale("log")
        if log_y:
            ax.set_yscale("log")
        ax.set_xlabel(_label(f"mrmse_{feature}"))
        ax.set_ylabel(_label(POWER))
        ax.set_title(f"power vs MRMSE of {feature}")
        ax.grid(alpha=0.3, which="both")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center")
    fig.suptitle(
        f"Power against accuracy over {len(np.unique(summary.columns['point']))} sweep points "
        f"(mean and 95% CI over {summary.runs_text})"
    )
    return fig


def metrics_figure(summary: SweepSummary, field: str | None = None) -> Figure:
    """Each main metric (steps, power, SAs per QI, every MRMSE, success rate) against one swept
    field (the first by default), one line per scheme with its 95% CI band."""
    field = field or summary.fields[0]
    axis = summary.axis(field)
    wanted = ["steps", POWER, "sensors_per_qi"]
    wanted += [f"mrmse_{f}" for f in summary.features] + ["success_rate"]
    metrics = [m for m in wanted if m in summary.metrics]
    ncols = min(3, len(metrics))
    nrows = -(-len(metrics) // ncols)
    fig = Figure(figsize=(4.4 * ncols, 3.4 * nrows + 0.8), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, metric in zip(axes, metrics, strict=False):
        curves = {s: summary.rows(s, metric) for s in summary.schemes}
        curves = {s: rows for s, rows in curves.items() if len(rows["point"])}
        log_scale = _spans_decades(np.concatenate([r["mean"] for r in curves.values()]))
        for scheme, rows in curves.items():
            x = axis.positions(rows[field])
            order = np.argsort(x, kind="stable")
            x, mean = x[order], rows["mean"][order]
            low, high = rows["low"][order], rows["high"][order]
            color = scheme_color(scheme, summary.schemes.index(scheme))
            ax.plot(x, mean, marker="o", ms=4, color=color, label=display_name(scheme))
            low = _log_safe(mean, low) if log_scale else low
            ax.fill_between(x, low, high, color=color, alpha=0.2, lw=0)
        if log_scale:
            ax.set_yscale("log")
        axis.apply(ax)
        ax.set_ylabel(_label(metric) + (" (log)" if ax.get_yscale() == "log" else ""))
        ax.grid(alpha=0.3)
    for ax in axes[len(metrics) :]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=max(1, len(labels)))
    fig.suptitle(f"Metrics over {field} (mean and 95% CI band over {summary.runs_text})")
    return fig


def power_ratio_figures(summary: SweepSummary, notes: list[str] | None = None) -> dict[str, Figure]:
    """For a 2-D grid, one heatmap per baseline scheme of its power over REVERB's at each pair
    of values of the two fields. Without REVERB or a baseline: {}, and a note saying why is
    logged and, when ``notes`` is given, appended to it."""
    schemes = [s for s in summary.schemes if len(summary.rows(s, POWER)["point"])]
    baselines = [s for s in schemes if s != REFERENCE]
    if REFERENCE in schemes and baselines:
        return {f"power_ratio_{b}.png": power_ratio_figure(summary, b) for b in baselines}
    why = f"the sweep has no {REFERENCE!r} scheme" if baselines else "it has no baseline scheme"
    note = f"power ratio heatmaps skipped: {why} (schemes: {', '.join(summary.schemes)})"
    log.warning(note)
    if notes is not None:
        notes.append(note)
    return {}


def power_ratios(summary: SweepSummary, baseline: str) -> tuple[FieldAxis, FieldAxis, np.ndarray]:
    """The two fields' axes and the ratio baseline power / REVERB power, (len y, len x): x is
    the first field, y the second; NaN where a pair has no point with both schemes."""
    x_axis, y_axis = (summary.axis(f) for f in summary.fields[:2])
    ratio = np.full((len(y_axis.values), len(x_axis.values)), np.nan)
    ours, theirs = _common_points(summary.rows(REFERENCE, POWER), summary.rows(baseline, POWER))
    cells = y_axis.indices(ours[y_axis.name]), x_axis.indices(ours[x_axis.name])
    with np.errstate(divide="ignore", invalid="ignore"):  # REVERB at 0 W: inf (or 0/0: NaN)
        ratio[cells] = theirs["mean"] / ours["mean"]
    return x_axis, y_axis, ratio


def power_ratio_figure(summary: SweepSummary, baseline: str) -> Figure:
    """A heatmap of baseline power / REVERB power over the first two fields, the ratio written
    in each cell; a log colour scale centred on 1, where both spend the same."""
    x_axis, y_axis, ratio = power_ratios(summary, baseline)
    finite = ratio[np.isfinite(ratio) & (ratio > 0)]
    reach = float(max(finite.max(), 1 / finite.min())) if finite.size else 2.0
    reach = max(reach, 1.5)  # a flat map still needs a colour range
    fig = Figure(figsize=(1.2 * len(x_axis.values) + 3.0, 0.8 * len(y_axis.values) + 2.0))
    fig.set_layout_engine("constrained")
    ax = fig.subplots()
    ax.set_facecolor("0.88")  # masked cells (no data, or REVERB spent nothing) show this grey
    image = ax.imshow(
        np.ma.masked_invalid(np.where(ratio > 0, ratio, np.nan)),
        origin="lower",
        aspect="auto",
        cmap="RdYlGn",
        norm=LogNorm(1 / reach, reach),
    )
    for (j, i), value in np.ndenumerate(ratio):
        text = "n/a" if np.isnan(value) else f"{value:.3g}" if np.isfinite(value) else "inf"
        ax.text(i, j, text, ha="center", va="center", fontsize=9)
    ax.set_xticks(range(len(x_axis.values)), x_axis.labels)
    ax.set_yticks(range(len(y_axis.values)), y_axis.labels)
    ax.set_xlabel(x_axis.name)
    ax.set_ylabel(y_axis.name)
    fig.colorbar(image, ax=ax, label=f"{display_name(baseline)} power / REVERB power")
    ax.set_title(
        f"{display_name(baseline)} / REVERB transmit power (> 1: REVERB spends less)",
        fontsize=10,
    )
    return fig


# --------------------------------------------------------------------------------------------
def draw_sweep_figures(
    folder: str | os.PathLike[str], notes: list[str] | None = None
) -> list[Path]:
    """Verify a sweep folder (:func:`verified_sweep_summary`), then draw its figures into
    ``folder/figures/`` (:func:`save_sweep_figures`); returns the paths written."""
    return save_sweep_figures(verified_sweep_summary(folder), folder, notes)


def save_sweep_figures(
    summary: SweepSummary, folder: str | os.PathLike[str], notes: list[str] | None = None
) -> list[Path]:
    """Draw ``summary``'s figures into ``folder/figures/``; returns the paths written.

    Always the Pareto view; the metrics against the field for a 1-D grid; the power ratio
    heatmaps for a 2-D grid (skipped without a REVERB scheme or a baseline: a note saying so
    is logged and, when ``notes`` is given, appended to it, as :func:`figures.draw_all` does).
    """
    folder = Path(folder)
    figures = {PARETO: pareto_figure(summary)}
    if len(summary.fields) == 1:
        figures[METRICS] = metrics_figure(summary)
    elif len(summary.fields) == 2:
        figures.update(power_ratio_figures(summary, notes))
    return [save_figure(fig, folder / FIGURES / name) for name, fig in figures.items()]
