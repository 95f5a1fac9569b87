"""The ablation the paper does not run: REVERB's learned eta against REVERB with eta held
constant (``reverb-eta-min``, ``reverb-eta-max``, ``reverb-eta-<value>``;
:data:`reverb_twin.core.schemes.ABLATION_SCHEMES`), from a results folder holding them.

Each scheme is a point: its transmit power (sum per episode) against its QIs to the goal, and
against its MRMSE per feature, lower-left being better on both axes. The fixed-eta points are
joined as their Pareto front (the points no other fixed-eta point dominates); learned-eta REVERB
reaches the front when no fixed-eta point dominates it. A point ``a`` dominates ``b`` when
``a <= b`` on both axes and ``a < b`` on one (on the means); it does so beyond the 95% CIs when
``a``'s upper CI end lies below ``b``'s lower one on both axes.

Importing this module registers its figure and report section
(:func:`reverb_twin.reporting.report.register_report_section`); a report includes them when its
folder holds a fixed-eta scheme.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from reverb_twin.core.config.schema import AgentConfig
from reverb_twin.core.schemes import display_name, get_scheme, is_scheme
from reverb_twin.reporting.figures import MissingDataError, save_figure
from reverb_twin.reporting.markdown import ci, g, table
from reverb_twin.reporting.report import ReportSection, register_report_section
from reverb_twin.results.folder import ResultsFolder
from reverb_twin.results.summaries import across_seeds, read_seed_summary, read_summary
from reverb_twin.stats.metrics import features_of

FIG_ABLATION = "fig_ablation_pareto.png"
LEARNED = "reverb"
POWER = "power_sum_w"
STEPS = "steps"
ETA_COLOURS = "viridis"  # the fixed-eta points, by log eta


def scheme_estimates(folder: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Per scheme, metric -> {mean, low, high}: the one place this module reads a folder's
    figures. The across-seed IQM and its stratified bootstrap 95% CI where every scheme has two
    training seeds or more, else the mean and 95% CI over Monte Carlo runs (``summary.json``),
    as the paper checks choose (:func:`~reverb_twin.reporting.paper.checks.checked_figures`)."""
    try:
        return across_seeds(read_seed_summary(folder)) or read_summary(folder)
    except FileNotFoundError as err:
        raise MissingDataError(str(err)) from None


def fixed_eta(scheme: str, agent: Mapping[str, Any]) -> float | None:
    """The constant eta of a fixed-eta scheme under a folder's ``agent`` config section (None
    for any other scheme, or one not known here)."""
    if not is_scheme(scheme):
        return None
    default = AgentConfig()
    eta_min = float(agent.get("eta_min", default.eta_min))
    eta_max = float(agent.get("eta_max", default.eta_max))
    return get_scheme(scheme).fixed_eta_value(eta_min, eta_max)


def has_fixed_eta(results: ResultsFolder) -> bool:
    """Whether a finished scheme of the folder holds eta constant: the section applies."""
    agent = results.config.get("agent", {})
    return results.has_manifest and any(fixed_eta(s, agent) is not None for s in results.records)


@dataclass(frozen=True)
class Point:
    """One scheme of the ablation: its eta (None: learned) and its metrics' estimates."""

    scheme: str
    eta: float | None
    metrics: Mapping[str, Any]  # metric -> {"mean", "low", "high"}, and "n_runs"

    def at(self, metric: str) -> float:
        """The mean of ``metric`` at this point."""
        return float(self.metrics[metric]["mean"])


def ablation_points(folder: str | os.PathLike[str]) -> tuple[Point | None, list[Point]]:
    """Learned-eta REVERB (None if the folder lacks it) and the fixed-eta schemes, by eta."""
    estimates = scheme_estimates(folder)
    agent = ResultsFolder(folder).config.get("agent", {})
    etas = {s: fixed_eta(s, agent) for s in estimates}
    fixed = [Point(s, eta, estimates[s]) for s, eta in etas.items() if eta is not None]
    learned = Point(LEARNED, None, estimates[LEARNED]) if LEARNED in estimates else None
    return learned, sorted(fixed, key=lambda p: p.eta or 0.0)


# --------------------------------------------------------------------------------------------
def pareto_front(points: np.ndarray) -> np.ndarray:
    """(N,) bool: the points of ``points`` (N, 2) that no other point dominates, both
    coordinates to be minimised. Equal points do not dominate each other.

    A sweep in lexicographic order: a point is dominated exactly when some point before its
    group of equal points has a coordinate y at most its own (x is then at most its own too).
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {points.shape}")
    order = np.lexsort((points[:, 1], points[:, 0]))
    front = np.zeros(len(points), dtype=bool)
    best_y, i = math.inf, 0
    while i < len(order):
        j = i
        while j < len(order) and (points[order[j]] == points[order[i]]).all():
            j += 1  # the group of points equal to points[order[i]]
        y = points[order[i], 1]
        front[order[i:j]] = y < best_y
        best_y = min(best_y, y)
        i = j
    return front


def dominates(a: Point, b: Point, metric: str) -> bool:
    """Whether ``a`` dominates ``b`` in power against ``metric``, on the means."""
    pa, pb = (a.at(POWER), a.at(metric)), (b.at(POWER), b.at(metric))
    return pa[0] <= pb[0] and pa[1] <= pb[1] and pa != pb


def beyond_cis(a: Point, b: Point, metric: str) -> bool:
    """Whether ``a``'s upper 95% CI ends lie below ``b``'s lower ones in power and ``metric``."""
    return all(a.metrics[m]["high"] < b.metrics[m]["low"] for m in (POWER, metric))


def objectives(points: Sequence[Point]) -> list[str]:
    """What power is weighed against: the steps to the goal, then the MRMSE of each feature."""
    return [STEPS, *(f"mrmse_{f}" for f in features_of(points[0].metrics))] if points else []


def _label(metric: str) -> str:
    return "QIs to the goal" if metric == STEPS else f"MRMSE of {metric[len('mrmse_') :]}"


def _value(metric: str, value: float) -> str:
    return f"{g(value)} QIs" if metric == STEPS else f"MRMSE {g(value)}"


def eta_text(eta: float | None) -> str:
    """An eta as the names write it (1e3, not 1e+03); None is the learned one."""
    if eta is None:
        return "learned"
    return g(eta).replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def dominating(learned: Point, fixed: Sequence[Point], metric: str) -> list[Point]:
    """The fixed-eta points that dominate learned REVERB in power against ``metric``."""
    return [p for p in fixed if dominates(p, learned, metric)]


# --------------------------------------------------------------------------------------------
def ablation_figure(folder: str | os.PathLike[str]) -> Figure:
    """Power against QIs to the goal and against each feature's MRMSE: the fixed-eta points
    (coloured by eta) joined as their Pareto front, learned-eta REVERB as a red star, each with
    its 95% CIs. MissingDataError when the folder has no fixed-eta scheme."""
    learned, fixed = ablation_points(folder)
    if not fixed:
        raise MissingDataError(f"{folder} holds no fixed-eta scheme (e.g. reverb-eta-min)")
    metrics = objectives(fixed)
    fig = Figure(figsize=(4.6 * len(metrics) + 1.0, 4.4), layout="constrained")
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    etas = [p.eta or 1.0 for p in fixed]
    colours = ScalarMappable(LogNorm(min(etas), max(max(etas), min(etas) * 10)), ETA_COLOURS)
    for i, (ax, metric) in enumerate(zip(axes, metrics, strict=True)):
        xy = np.array([(p.at(POWER), p.at(metric)) for p in fixed])
        front = pareto_front(xy)
        joined = xy[front][np.argsort(xy[front, 0])]
        ax.plot(*joined.T, color="0.4", lw=1.2, zorder=1, label="fixed-eta Pareto front")
        for p, on in zip(fixed, front, strict=True):
            label = f"eta = {eta_text(p.eta)}" + ("" if on else " (off the front)")
            _point(ax, p, metric, colours.to_rgba(p.eta), "o" if on else "s", 7, label)
        if learned is not None:
            label = f"{display_name(learned.scheme)}, learned eta"
            _point(ax, learned, metric, "tab:red", "*", 14, label)
        positive = xy[:, 0][xy[:, 0] > 0]
        if len(positive) >= 2 and positive.max() / positive.min() > 30:
            ax.set_xscale("log")
        ax.set_xlabel("transmit power, sum per episode [W]")
        ax.set_ylabel(_label(metric))
        title = f"({'abcdefg'[i]}) power against {_label(metric)}"
        if learned is not None:
            by = [eta_text(p.eta) for p in dominating(learned, fixed, metric)]
            reach = f"dominated by eta = {', '.join(by)}" if by else "reaches the front"
            title += f"\nlearned eta: {reach}"
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.colorbar(colours, ax=list(axes), label="fixed eta")
    points = fixed + ([learned] if learned else [])
    fig.suptitle(
        f"REVERB's learned eta against eta held constant (lower-left is better; {basis(points)})"
    )
    return fig


def basis(points: Sequence[Point]) -> str:
    """What the points' estimates are: IQMs across training seeds, or means over runs."""
    seeds = sorted({int(p.metrics["n_seeds"]) for p in points if "n_seeds" in p.metrics})
    if seeds:
        return f"IQM and 95% CI across {'/'.join(map(str, seeds))} training seeds"
    runs = sorted({int(p.metrics["n_runs"]) for p in points})
    return f"mean and 95% CI over {runs[0] if len(runs) == 1 else f'{runs[0]}-{runs[-1]}'} runs"


def _point(ax: Any, p: Point, metric: str, colour: Any, marker: str, size: float, label: str):
    """One scheme's point in power against ``metric``, with its CIs as error bars."""
    x, y = p.metrics[POWER], p.metrics[metric]
    xerr = [[max(x["mean"] - x["low"], 0.0)], [max(x["high"] - x["mean"], 0.0)]]
    yerr = [[max(y["mean"] - y["low"], 0.0)], [max(y["high"] - y["mean"], 0.0)]]
    ax.errorbar(x["mean"], y["mean"], xerr=xerr, yerr=yerr, fmt="none", ecolor=colour, lw=1)
    ax.plot(x["mean"], y["mean"], marker, color=colour, ms=size, mec="k", ls="none", label=label)


def draw_ablation(folder: str | os.PathLike[str]) -> list[Path]:
    """The ablation figure, written to ``fig_ablation_pareto.png``."""
    return [save_figure(ablation_figure(folder), Path(folder) / FIG_ABLATION)]


# --------------------------------------------------------------------------------------------
def verdict(learned: Point, fixed: Sequence[Point], metric: str) -> str:
    """Whether learned-eta REVERB reaches the fixed-eta front in power against ``metric``, and
    if not, which fixed-eta points dominate it, with their numbers."""
    what = f"power against {_label(metric)}"
    better = dominating(learned, fixed, metric)
    mine = f"{g(learned.at(POWER))} W and {_value(metric, learned.at(metric))}"
    if not better:
        return f"In {what} learned-eta REVERB reaches the fixed-eta front ({mine})."
    beaten = "; ".join(
        f"eta = {eta_text(p.eta)} at {g(p.at(POWER))} W and {_value(metric, p.at(metric))}"
        + (" (beyond the 95% CIs)" if beyond_cis(p, learned, metric) else " (within the CIs)")
        for p in better
    )
    return (
        f"In {what} learned-eta REVERB does **not** reach the fixed-eta front: at {mine} it is "
        f"dominated by {beaten}."
    )


def comparison(learned: Point, reference: Point) -> str:
    """Learned REVERB's QIs and power against one fixed eta's (the issue's targets: >= 10%
    fewer QIs than eta_min; within 5% of eta_max's QIs at <= 1/3 of its power)."""
    steps, power = learned.at(STEPS), learned.at(POWER)
    ref_steps, ref_power = reference.at(STEPS), reference.at(POWER)
    change = (steps - ref_steps) / ref_steps
    ratio = f"{power / ref_power:.3g}x its power" if ref_power > 0 else "its power of 0 W"
    return (
        f"Against {display_name(reference.scheme)} (eta = {eta_text(reference.eta)}): learned "
        f"REVERB needs {g(steps)} QIs against {g(ref_steps)} ({abs(change):.1%} "
        f"{'fewer' if change <= 0 else 'more'}), at {g(power)} W against {g(ref_power)} W "
        f"({ratio})."
    )


def best_constant(fixed: Sequence[Point]) -> Point | None:
    """The fixed-eta point of the highest shaped return (the reward the agents maximize, its
    eta cost included); None without that metric."""
    scored = [p for p in fixed if "shaped_return" in p.metrics]
    return max(scored, key=lambda p: p.at("shaped_return")) if scored else None


def ablation_table(
    learned: Point | None, fixed: Sequence[Point], units: Mapping[str, str]
) -> list[str]:
    """Markdown lines: one row per scheme (learned REVERB first), mean [95% CI] of QIs, power
    and MRMSE per feature, and per objective whether the point is on the fixed-eta front (for
    learned REVERB: whether it reaches it, or which eta dominates it)."""
    metrics = objectives(fixed)
    features = [m[len("mrmse_") :] for m in metrics[1:]]
    fronts = {m: pareto_front(np.array([(p.at(POWER), p.at(m)) for p in fixed])) for m in metrics}
    header = [
        "scheme",
        "eta",
        "runs",
        "steps [QIs]",
        "power sum [W]",
        *[f"MRMSE {f} [{units.get(f, '-')}]" for f in features],
        *[f"on the front: {'steps' if m == STEPS else m[len('mrmse_') :]}" for m in metrics],
    ]
    rows = []
    for p in ([learned] if learned else []) + list(fixed):
        if p.eta is None:
            marks = []
            for m in metrics:
                by = [eta_text(q.eta) for q in dominating(p, fixed, m)]
                marks.append("reaches it" if not by else f"no (eta = {', '.join(by)})")
        else:
            marks = ["yes" if fronts[m][fixed.index(p)] else "no" for m in metrics]
        rows.append(
            [
                display_name(p.scheme),
                eta_text(p.eta),
                str(p.metrics["n_runs"]),
                ci(p.metrics[STEPS]),
                ci(p.metrics[POWER]),
                *[ci(p.metrics[m]) for m in metrics[1:]],
                *marks,
            ]
        )
    return table(header, rows)


def ablation_section(folder: Path) -> list[str]:
    """The report's "Ablation: learned against fixed eta" section: the verdicts, the table and
    the figure."""
    learned, fixed = ablation_points(folder)
    lines = [
        "## Ablation: learned eta against fixed eta",
        "",
        "REVERB's scheduler and EKF with eta held constant (the agent gives the plant action "
        "alone; the reward still charges kappa * mean eta), against REVERB's learned eta. A point "
        "is on the fixed-eta Pareto front when no other fixed-eta point has at most its power "
        "and at most its QIs (or MRMSE), and less of one; learned REVERB reaches the front when "
        "no fixed-eta point dominates it. Dominance is judged on the means; a dominating point "
        "is marked 'beyond the 95% CIs' when its upper CI ends lie below learned REVERB's lower "
        f"ones on both axes. Figures: {basis([*fixed, *([learned] if learned else [])])}.",
        "",
    ]
    if learned is None:
        lines += ["This folder holds no learned-eta REVERB (`reverb`) to compare.", ""]
    else:
        lines += [f"- {verdict(learned, fixed, m)}" for m in objectives(fixed)]
        ends = [fixed[0], fixed[-1]] if len(fixed) > 1 else fixed
        lines += [f"- {comparison(learned, p)}" for p in ends]
        best = best_constant(fixed)
        if best is not None:
            lines.append(
                f"- The sweep's best constant by the agent's own objective (the highest shaped "
                f"return, r_t - kappa mean eta) is eta = {eta_text(best.eta)}. "
                + comparison(learned, best)
            )
        lines.append("")
    lines += ablation_table(learned, fixed, ResultsFolder(folder).units)
    lines.append("")
    if (folder / FIG_ABLATION).is_file():
        caption = "Ablation: power against QIs and MRMSE, the fixed-eta Pareto front"
        lines += [f"![{caption}]({FIG_ABLATION})", ""]
    return lines


ABLATION_SECTION = ReportSection(has_fixed_eta, draw_ablation, ablation_section)
register_report_section(ABLATION_SECTION)
