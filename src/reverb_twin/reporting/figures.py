"""The paper's Figs. 3-5, and the optimality gap of REVERB's scheduler, drawn from a results
folder.

Each function reads what it needs from the folder, writes one PNG there atomically and returns
its path. Data that a figure needs but the folder lacks raise :class:`MissingDataError`, which
says which file is missing; :func:`draw_all` skips those figures with a note.

Matplotlib is used through :class:`matplotlib.figure.Figure` and the Agg canvas directly, not
through pyplot, so drawing needs no display and changes no global backend of the caller.
"""

from __future__ import annotations

import io
import logging
import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from reverb_twin.core.schemes import display_name
from reverb_twin.reporting.colors import scheme_color
from reverb_twin.results.atomic import atomic_write_bytes
from reverb_twin.results.folder import ResultsFolder
from reverb_twin.results.storage import STATE_SPACE, STATE_SPACE_ARRAYS, TRAJECTORIES
from reverb_twin.results.summaries import across_seeds, read_seed_summary, read_summary
from reverb_twin.stats.columns import EQUAL_RTOL, SHADOW_SCHEMES
from reverb_twin.stats.state_space import NEWER_STATE_SPACE_ARRAYS

log = logging.getLogger(__name__)

DPI = 150

FIG3_TRAJECTORIES = "fig3_trajectories.png"
FIG3_STATE_SPACE = "fig3_state_space.png"
FIG4_POWER_MRMSE = "fig4_power_mrmse.png"
FIG5_UNCERTAINTY = "fig5_uncertainty_evolution.png"
FIG_OPTIMALITY_GAP = "fig_optimality_gap.png"


class MissingDataError(FileNotFoundError):
    """A figure's input data are not in the results folder."""


def save_figure(fig: Figure, path: Path) -> Path:
    """Draw ``fig`` as a PNG on an Agg canvas and write it to ``path`` atomically."""
    FigureCanvasAgg(fig)  # attach an Agg canvas: no display, no pyplot state
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    return atomic_write_bytes(path, buffer.getvalue())


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------
def trajectory_runs(folder: str | os.PathLike[str], scheme: str) -> list[int]:
    """The run indices stored in ``trajectories/<scheme>.npz`` (sorted); [] if none."""
    path = Path(folder) / TRAJECTORIES / f"{scheme}.npz"
    if not path.is_file():
        return []
    with np.load(path) as data:
        runs = {int(k.split("/")[0][4:]) for k in data.files if k.startswith("run_")}
    return sorted(runs)


def load_trajectory(
    folder: str | os.PathLike[str], scheme: str, run: int | None = None
) -> dict[str, Any]:
    """One stored episode of ``scheme``: the arrays of the runner's format plus ``run``,
    ``feature_names`` and ``xi2``. ``run`` defaults to the lowest stored run index."""
    path = Path(folder) / TRAJECTORIES / f"{scheme}.npz"
    if not path.is_file():
        raise MissingDataError(f"{path} does not exist: no stored trajectory for {scheme!r}")
    runs = trajectory_runs(folder, scheme)
    if not runs:
        raise MissingDataError(f"{path} holds no run_<i>/... arrays")
    if run is None:
        run = runs[0]
    if run not in runs:
        raise MissingDataError(f"{path} has no run {run}; stored runs: {runs}")
    prefix = f"run_{run}/"
    with np.load(path) as data:
        episode = {k[len(prefix) :]: data[k] for k in data.files if k.startswith(prefix)}
        if "feature_names" in data.files:
            episode["feature_names"] = [str(n) for n in data["feature_names"]]
        if "xi2" in data.files:
            episode["xi2"] = np.asarray(data["xi2"], dtype=float)
        if "sensor_measures" in data.files:  # (M, K): which features each SA reads
            episode["sensor_measures"] = np.asarray(data["sensor_measures"], dtype=bool)
    needed = {"true_state", "mean", "variance", "xi2_bar", "action", "mask", "power"}
    missing = sorted(needed - set(episode))
    if missing:
        raise MissingDataError(f"{path}, run {run}, lacks the arrays {missing}")
    k = episode["true_state"].shape[1]
    if "feature_names" not in episode or "xi2" not in episode:
        results = ResultsFolder(folder)
        known = results.features
        episode.setdefault(
            "feature_names", known if len(known) == k else [f"feature {i}" for i in range(k)]
        )
        xi2 = results.xi2_array(k)
        if xi2 is not None:
            episode.setdefault("xi2", xi2)
    episode["run"] = run
    return episode


# --------------------------------------------------------------------------------------------
# Fig. 3 (a)-(c): trajectories and action
# --------------------------------------------------------------------------------------------
def fig3_trajectories(
    folder: str | os.PathLike[str],
    schemes: Sequence[str] = ("reverb", "perfect", "traditional"),
    run: int | None = None,
    feature: int = 0,
) -> Path:
    """Fig. 3(a)-(c): one feature (the first by default) and the applied action vs QI, one panel
    per scheme present, with the plant's goal line where it has one."""
    folder = Path(folder)
    present = [s for s in schemes if (folder / TRAJECTORIES / f"{s}.npz").is_file()]
    if not present:
        raise MissingDataError(
            f"no trajectories of {list(schemes)} under {folder / TRAJECTORIES}: nothing to plot"
        )
    episodes = {s: load_trajectory(folder, s, run) for s in present}
    longest = max(len(e["action"]) for e in episodes.values())
    name = episodes[present[0]]["feature_names"][feature]
    results = ResultsFolder(folder)
    unit = results.units.get(name, "-")
    plant = results.plant
    goal = results.goal_lines.get(name)
    action_low, action_high = (
        (-1.0, 1.0) if plant is None else (plant.action_low[0], plant.action_high[0])
    )
    margin = 0.075 * (action_high - action_low)

    action_color = "tab:red"
    fig = Figure(figsize=(4.6 * len(present), 4.0), layout="constrained")
    # Not sharey: each panel keeps its own feature tick labels, so that nobody reads the
    # feature off the action axis of the panel beside it.
    axes = fig.subplots(1, len(present), squeeze=False)[0]
    handles: dict[str, Any] = {}
    for i, (ax, scheme) in enumerate(zip(axes, present, strict=True)):
        ep = episodes[scheme]
        qi = np.arange(1, len(ep["action"]) + 1)
        twin = ax.twinx()
        (action,) = twin.step(
            qi, ep["action"][:, 0], where="mid", color=action_color, lw=0.8, alpha=0.5
        )
        handles["applied action a (right axis)"] = action
        twin.set_ylim(action_low - margin, action_high + margin)
        twin.set_ylabel("action a", color=action_color)
        twin.tick_params(axis="y", colors=action_color)
        # Draw the feature above the action, whose twin axis would otherwise cover it.
        ax.set_zorder(twin.get_zorder() + 1)
        ax.patch.set_visible(False)
        (true_line,) = ax.plot(qi, ep["true_state"][:, feature], color="tab:blue", lw=2.2)
        handles[f"{name} (true)"] = true_line
        if scheme != "perfect":  # Perfect's belief is the true state
            (belief,) = ax.plot(qi, ep["mean"][:, feature], color="k", lw=0.8, ls="--", alpha=0.8)
            handles[f"DT belief of {name}"] = belief
        if goal is not None:
            handles[f"goal {name} = {goal:g}"] = ax.axhline(goal, color="k", ls=":", lw=1.4)
        if plant is not None:
            low, high = plant().low[feature], plant().high[feature]
            ax.set_ylim(low - 0.05 * (high - low), high + 0.05 * (high - low))
        ax.set_xlim(0, longest * 1.02)  # a common QI axis shows which scheme takes longer
        ax.set_xlabel("query interval t [QI]")
        ax.set_ylabel(f"{name} [{unit}]", color="tab:blue")
        ax.set_title(f"({'abc'[i] if i < 3 else i}) {display_name(scheme)} ({len(qi)} QIs)")
        ax.grid(alpha=0.3)
    fig.legend(
        list(handles.values()), list(handles), loc="outside lower center", ncols=len(handles)
    )
    fig.suptitle(
        f"Trajectory and applied action of one episode (run {episodes[present[0]]['run']})"
    )
    return save_figure(fig, folder / FIG3_TRAJECTORIES)


# --------------------------------------------------------------------------------------------
# Fig. 3 (d)-(f): REVERB over the state space
# --------------------------------------------------------------------------------------------
def _log_norm(values: np.ndarray) -> LogNorm:
    positive = values[np.isfinite(values) & (values > 0)]
    if positive.size == 0:
        return LogNorm(1e-3, 1.0)
    low, high = float(positive.min()), float(positive.max())
    if high <= low * 1.0001:  # a flat map: widen so that LogNorm has a range
        low, high = low / 2, high * 2
    return LogNorm(low, high)


def fig3_state_space(folder: str | os.PathLike[str]) -> Path:
    """Fig. 3(d)-(f): REVERB's mean requested std of two features and its mean number of SAs,
    over bins of those features; bins never visited stay blank (grey)."""
    folder = Path(folder)
    path = folder / STATE_SPACE
    if not path.is_file():
        raise MissingDataError(f"{path} does not exist: no state-space data")
    with np.load(path) as data:
        needed = [n for n in STATE_SPACE_ARRAYS if n not in NEWER_STATE_SPACE_ARRAYS]
        missing = [n for n in needed if n not in data.files]
        if missing:
            raise MissingDataError(f"{path} lacks the arrays {missing}")
        names = [str(n) for n in data["feature_names"]]
        d = {n: np.asarray(data[n], dtype=float) for n in needed[1:]}
    count = d["count"]
    if count.shape != (len(d["x_edges"]) - 1, len(d["y_edges"]) - 1):
        raise ValueError(
            f"{path}: count has shape {count.shape}, expected (len(x_edges) - 1, "
            f"len(y_edges) - 1) = ({len(d['x_edges']) - 1}, {len(d['y_edges']) - 1})"
        )
    visited = count > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        means = {n: np.where(visited, d[f"sum_{n}"] / count, np.nan) for n in ("std_x", "std_y")}
        means["sensors"] = np.where(visited, d["sum_sensors"] / count, np.nan)
    results = ResultsFolder(folder)
    units = results.units
    x, y = names
    c_max = results.max_sensors
    panels = [
        (
            "std_x",
            f"(d) {x} uncertainty",
            rf"mean requested std $\bar\xi$ of {x} [{units.get(x, '-')}]",
        ),
        (
            "std_y",
            f"(e) {y} uncertainty",
            rf"mean requested std $\bar\xi$ of {y} [{units.get(y, '-')}]",
        ),
        ("sensors", "(f) No. selected SAs", "mean no. of selected SAs per QI"),
    ]
    goals = results.goal_lines
    fig = Figure(figsize=(15, 4.4), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    for ax, (name, title, label) in zip(axes, panels, strict=True):
        values = means[name]
        if name == "sensors":
            norm: Normalize = Normalize(0.0, c_max or max(1.0, float(np.nanmax(values))))
            cmap = "plasma"
        else:
            norm = _log_norm(values)
            cmap = "viridis"
        mesh = ax.pcolormesh(
            d["x_edges"],
            d["y_edges"],
            np.ma.masked_invalid(values).T,
            norm=norm,
            cmap=cmap,
            shading="flat",
        )
        fig.colorbar(mesh, ax=ax, label=label)
        if x in goals:
            ax.axvline(goals[x], color="k", ls=":", lw=1.2)
        ax.set_title(title)
        ax.set_xlabel(f"{x} [{units.get(x, '-')}]")
        ax.set_facecolor("0.88")  # unvisited bins are masked and show this grey
    axes[0].set_ylabel(f"{y} [{units.get(y, '-')}]")
    goal = f"; dotted: goal {x} = {goals[x]:g}" if x in goals else ""
    fig.suptitle(f"REVERB over the state space ({int(count.sum())} QIs; grey: never visited{goal})")
    return save_figure(fig, folder / FIG3_STATE_SPACE)


# --------------------------------------------------------------------------------------------
# Fig. 4: power and MRMSE per scheme
# --------------------------------------------------------------------------------------------
def _wants_log(means: Sequence[float]) -> bool:
    positive = [m for m in means if m > 0]
    return len(positive) >= 2 and max(positive) / min(positive) > 30


def _bar_panel(
    ax: Any,
    schemes: Sequence[str],
    entries: Sequence[Mapping[str, float]],
    ylabel: str,
    title: str,
    fmt: Callable[[float], str],
    dots: Sequence[Sequence[float]] = (),
) -> None:
    """Bars of ``entries``' means with their CIs, and ``dots`` (per scheme: the per-seed means)
    as points over each bar."""
    means = np.array([e["mean"] for e in entries])
    low = np.array([e["low"] for e in entries])
    high = np.array([e["high"] for e in entries])
    log_scale = _wants_log(means)
    if log_scale:
        # The lower CI end of a small positive mean can be <= 0, which a log axis cannot show.
        low = np.where(means > 0, np.maximum(low, means * 1e-3), means)
    x = np.arange(len(schemes))
    colors = [scheme_color(s, i) for i, s in enumerate(schemes)]
    ax.bar(x, means, color=colors, width=0.65, edgecolor="k", linewidth=0.5)
    ax.errorbar(
        x,
        means,
        yerr=[np.maximum(means - low, 0), np.maximum(high - means, 0)],
        fmt="none",
        ecolor="k",
        capsize=4,
        lw=1,
    )
    for xi, values in zip(x, dots, strict=False):
        ax.plot(np.full(len(values), xi), values, "o", ms=3.5, mfc="white", mec="k", mew=0.8)
    if dots:  # the axis must reach the highest seed too
        high = np.maximum(high, [max(v, default=0.0) for v in dots])
    if log_scale:
        ax.set_yscale("log")
        positive = means[means > 0]
        bottom = float(positive.min()) / 5
        ax.set_ylim(bottom, float(max(high.max(), positive.max())) * 3)
    else:
        bottom = 0.0
        ax.set_ylim(0, float(max(high.max(), means.max(), 1e-12)) * 1.2)
    top_text = [max(h, m) for h, m in zip(high, means, strict=True)]
    for xi, m, t in zip(x, means, top_text, strict=True):
        if m > 0:
            y = t * 1.15 if log_scale else t + 0.02 * ax.get_ylim()[1]
            ax.text(xi, y, fmt(m), ha="center", va="bottom", fontsize=8)
        else:  # a zero bar is invisible (and cannot sit on a log axis): say so
            y = bottom * 1.3 if log_scale else 0.02 * ax.get_ylim()[1]
            ax.text(xi, y, "0", ha="center", va="bottom", fontsize=8, fontweight="bold")
    ax.set_xticks(x, [display_name(s) for s in schemes], rotation=20, ha="right")
    ax.set_ylabel(ylabel + (" (log scale)" if log_scale else ""))
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)


def fig4_power_mrmse(folder: str | os.PathLike[str]) -> Path:
    """Fig. 4: power consumption (sum per episode) and MRMSE per feature, per scheme, with
    95% CI error bars (from ``summary.json``), plus the DT requirement xi on the MRMSE panels.

    Where every scheme has two training seeds or more, the bars are the across-seed IQMs with
    their stratified bootstrap CIs and the dots each seed's mean; otherwise (one seed, or a
    summary written before seeds) the means and CIs over runs."""
    folder = Path(folder)
    try:
        summary = read_summary(folder)
        seeds = read_seed_summary(folder)
    except FileNotFoundError as err:
        raise MissingDataError(str(err)) from None
    across = across_seeds(seeds)
    summary = across or summary
    schemes = list(summary)

    def dots(metric: str) -> list[list[float]]:
        return [[e[metric]["mean"] for e in seeds[s]["per_seed"].values()] for s in schemes]

    features = [m[len("mrmse_") :] for m in next(iter(summary.values())) if m.startswith("mrmse_")]
    results = ResultsFolder(folder)
    units, xi2 = results.units, results.xi2

    fig = Figure(figsize=(4.2 * (1 + len(features)), 4.2), layout="constrained")
    axes = fig.subplots(1, 1 + len(features), squeeze=False)[0]
    _bar_panel(
        axes[0],
        schemes,
        [summary[s]["power_sum_w"] for s in schemes],
        "transmit power, sum per episode [W]",
        "(a) Power consumption",
        lambda v: f"{v:.3g} W",
        dots("power_sum_w") if across else (),
    )
    for i, feature in enumerate(features, start=1):
        ax = axes[i]
        _bar_panel(
            ax,
            schemes,
            [summary[s][f"mrmse_{feature}"] for s in schemes],
            f"MRMSE of {feature} [{units.get(feature, '-')}]",
            f"({'abcdefg'[i]}) MRMSE, {feature}",
            lambda v: f"{v:.2g}",
            dots(f"mrmse_{feature}") if across else (),
        )
        if feature in xi2:
            xi = math.sqrt(xi2[feature])
            low, high = ax.get_ylim()
            label = rf"DT requirement $\xi$ = {xi:.3g}"
            if ax.get_yscale() == "log" or xi <= high * 3:
                ax.axhline(xi, color="k", ls="--", lw=1, label=label)
                ax.set_ylim(low, max(high, xi * (2 if ax.get_yscale() == "log" else 1.15)))
                ax.legend(loc="upper left", fontsize=8)
            else:  # drawing the line would squash the bars; say where it is instead
                ax.text(
                    0.02,
                    0.97,
                    f"{label}\n(above this axis: {xi / high:.0f} x its top)",
                    transform=ax.transAxes,
                    ha="left",
                    va="top",
                    fontsize=8,
                    bbox={"boxstyle": "round", "fc": "white", "ec": "0.7"},
                )
    runs = sorted({summary[s]["n_runs"] for s in schemes})
    n_text = f"{runs[0]}" if len(runs) == 1 else f"{runs[0]}-{runs[-1]}"
    if across:
        counts = "/".join(map(str, sorted({summary[s]["n_seeds"] for s in schemes})))
        what = f"IQM and 95% stratified bootstrap CI over {counts} training seeds (dots: each "
        what += f"seed's mean), {n_text} runs"
    else:
        what = f"mean and 95% CI over {n_text} runs"
    fig.suptitle(f"Power consumption and MRMSE per scheme ({what})")
    return save_figure(fig, folder / FIG4_POWER_MRMSE)


# --------------------------------------------------------------------------------------------
# Fig. 5: uncertainty evolution and SAs per QI in one REVERB episode
# --------------------------------------------------------------------------------------------
def fig5_uncertainty_evolution(
    folder: str | os.PathLike[str], scheme: str = "reverb", run: int | None = None
) -> Path:
    """:func:`uncertainty_figure`, written to ``fig5_uncertainty_evolution.png``."""
    return save_figure(uncertainty_figure(folder, scheme, run), Path(folder) / FIG5_UNCERTAINTY)


def uncertainty_figure(
    folder: str | os.PathLike[str], scheme: str = "reverb", run: int | None = None
) -> Figure:
    """Fig. 5: per feature, posterior variance vs QI against xi_bar^2 and the DT requirement
    xi^2 (log y); below, the number of selected SAs per QI and, when the trajectory holds the
    choice (``order``), which SAs: a marker per SA and QI, with rings for the exact
    minimum-power schedule's choice on the same QI where the run was scored against it."""
    folder = Path(folder)
    ep = load_trajectory(folder, scheme, run)
    names = ep["feature_names"]
    results = ResultsFolder(folder)
    units = results.units
    t = len(ep["action"])
    qi = np.arange(1, t + 1)
    xi2 = ep.get("xi2")
    counts = ep["mask"].sum(axis=1)
    chosen = "order" in ep  # which SAs were chosen: a panel of markers, one per SA and QI
    ratios = [1.4] * len(names) + [1.0] + ([1.6] if chosen else [])
    fig = Figure(figsize=(9.0, 2.5 * len(names) + 3.0 + 3.0 * chosen), layout="constrained")
    axes = fig.subplots(len(ratios), 1, sharex=True, height_ratios=ratios)
    handles: dict[str, Any] = {}
    for k, (ax, name) in enumerate(zip(axes, names, strict=False)):
        variance = np.where(ep["variance"][:, k] > 0, ep["variance"][:, k], np.nan)
        (line,) = ax.plot(qi, variance, color="tab:blue", lw=1.6)
        handles[r"posterior variance $\Psi_{kk}$"] = line
        (step,) = ax.step(qi, ep["xi2_bar"][:, k], where="mid", color="tab:orange", lw=1.3)
        handles[r"requested $\bar\xi_k^2 = \min(\xi_k^2, 1/\eta_k)$"] = step
        title = name
        if xi2 is not None:
            handles[r"DT requirement $\xi_k^2$"] = ax.axhline(xi2[k], color="k", ls="--", lw=1.2)
            title += rf" ($\xi^2$ = {xi2[k]:g})"
        ax.set_yscale("log")
        unit = units.get(name, "-")
        squared = f"({unit})²" if "/" in unit else f"{unit}²"
        ax.set_ylabel(f"variance [{squared}]" if unit != "-" else "variance")
        ax.set_title(title, fontsize=10, loc="left")
        ax.grid(alpha=0.3, which="major")
    bar_ax = axes[len(names)]
    handles["no. selected SAs"] = bar_ax.bar(qi, counts, width=0.9, color="tab:green")
    c_max = results.max_sensors
    if c_max is not None:
        handles[f"capacity C = {c_max}"] = bar_ax.axhline(c_max, color="k", ls=":", lw=1)
        bar_ax.set_ylim(0, c_max * 1.15)
    bar_ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    bar_ax.set_ylabel("no. selected SAs")
    bar_ax.set_xlim(0, t + 1)
    bar_ax.grid(axis="y", alpha=0.3)
    bar_ax.set_title("selected SAs per QI", fontsize=10, loc="left")
    if chosen:
        handles |= _choice_panel(axes[-1], ep, scheme)
    axes[-1].set_xlabel("query interval t [QI]")
    fig.legend(
        list(handles.values()), list(handles), loc="outside lower center", ncols=3, fontsize=9
    )
    fig.suptitle(
        f"{display_name(scheme)}, one episode (run {ep['run']}): {t} QIs, "
        f"{int(counts.sum())} SA transmission{'' if counts.sum() == 1 else 's'}, "
        f"{float(np.sum(ep['power'])):.3g} W in total"
    )
    return fig


def _choice_panel(ax: Any, ep: Mapping[str, Any], scheme: str) -> dict[str, Any]:
    """Fig. 5's last panel: a marker per SA chosen per QI (its index; coloured by the feature it
    reads), and rings where the exact minimum-power schedule would have chosen on the same QI
    (shadow scheduling, when recorded). Returns the legend handles."""
    handles: dict[str, Any] = {}
    measures = ep.get("sensor_measures")
    names = ep["feature_names"]
    qi, slot = np.nonzero(ep["order"] >= 0)
    sa = ep["order"][qi, slot]
    feature = np.zeros(len(sa), dtype=int) if measures is None else measures[sa].argmax(axis=1)
    for k in np.unique(feature):
        mine = feature == k
        label = f"{display_name(scheme)}'s SAs" + (
            f" reading {names[k]}" if measures is not None else ""
        )
        handles[label] = ax.scatter(
            qi[mine] + 1, sa[mine], marker="s", s=14, color=f"C{k % 10}", linewidths=0
        )
    if "shadow_optimal_order" in ep:
        shadow = ep["shadow_optimal_order"]
        qi, slot = np.nonzero(shadow >= 0)
        handles["Optimal's SAs on the same QI (not acted on)"] = ax.scatter(
            qi + 1, shadow[qi, slot], marker="o", s=30, facecolors="none", edgecolors="k", lw=0.7
        )
    ax.set_ylim(-0.5, ep["mask"].shape[1] - 0.5)  # every SA of the network
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("SA index")
    ax.grid(alpha=0.3)
    ax.set_title("SAs chosen per QI", fontsize=10, loc="left")
    return handles


# --------------------------------------------------------------------------------------------
# The optimality gap: Algorithm 1's power per QI against the exact minimum-power schedule's
# --------------------------------------------------------------------------------------------
def own_scheduler_name(scheme: str) -> str:
    """How the gap figure and report name a scheme's own scheduler."""
    return "Algorithm 1 (REVERB)" if scheme == "reverb" else f"{display_name(scheme)}'s scheduler"


def gap_points(folder: str | os.PathLike[str], scheme: str = "reverb") -> dict[str, np.ndarray]:
    """Per QI of every stored run of ``scheme`` (in run order): its own power ``power`` and
    ``met`` (its posterior met xi_bar^2), and each shadow s's ``<s>_power`` and ``<s>_met`` on
    the same QI. :class:`MissingDataError` when the runs were not scored against optimal."""
    first = load_trajectory(folder, scheme)  # MissingDataError without stored runs
    if "shadow_optimal_power" not in first:
        raise MissingDataError(
            f"{Path(folder) / TRAJECTORIES / f'{scheme}.npz'} holds no shadow_optimal_power: "
            f"{scheme}'s runs were not scored against optimal"
        )
    later = trajectory_runs(folder, scheme)[1:]
    episodes = [first, *(load_trajectory(folder, scheme, run) for run in later)]
    keys = {"power": "power", "met": "requirement_met"}
    keys |= {
        f"{s}_{part}": f"shadow_{s}_{part}"
        for s in SHADOW_SCHEMES
        if f"shadow_{s}_power" in first
        for part in ("power", "met")
    }
    points = {name: np.concatenate([e[key] for e in episodes]) for name, key in keys.items()}
    points["run"] = np.concatenate([np.full(len(e["power"]), e["run"]) for e in episodes])
    return points


def optimality_gap_figure(folder: str | os.PathLike[str], scheme: str = "reverb") -> Figure:
    """Power per QI of ``scheme``'s own scheduler (Algorithm 1 for REVERB), and of the energy
    scheduler where recorded, against the exact minimum-power schedule's on the same QI, one
    point per QI of the stored runs, with the line y = x. Filled points: QIs where both meet
    xi_bar^2 (there optimal's power is the least, so no point lies below the line); crosses:
    the others. Axes are symlog, so a QI without transmissions sits at 0."""
    points = gap_points(folder, scheme)
    compared = [("power", "met", own_scheduler_name(scheme))]
    if "energy_power" in points:
        compared.append(("energy_power", "energy_met", display_name("energy")))
    optimal, optimal_met = points["optimal_power"], points["optimal_met"]
    positive = np.concatenate(
        [points[p][points[p] > 0] for p, _, _ in compared] + [optimal[optimal > 0]]
    )
    floor = float(positive.min()) if positive.size else 1e-3
    top = float(positive.max()) * 2 if positive.size else 1.0
    fig = Figure(figsize=(5.2 * len(compared), 5.0), layout="constrained")
    axes = fig.subplots(1, len(compared), squeeze=False)[0]
    for ax, (power, met, label) in zip(axes, compared, strict=True):
        both = points[met] & optimal_met
        idle = both & (optimal == 0) & (points[power] == 0)
        ax.plot([0, top], [0, top], color="k", lw=0.8, ls="--", label="y = x")
        ax.scatter(
            optimal[both],
            points[power][both],
            s=12,
            color="tab:blue",
            alpha=0.6,
            label=f"both meet xi_bar ({int(both.sum())} QIs, {int(idle.sum())} of them at "
            "(0, 0): no SA needed)",
        )
        ax.scatter(
            optimal[~both],
            points[power][~both],
            s=16,
            marker="x",
            color="tab:red",
            alpha=0.7,
            label=f"either misses xi_bar ({int((~both).sum())} QIs)",
        )
        ax.set_xscale("symlog", linthresh=floor)
        ax.set_yscale("symlog", linthresh=floor)
        ax.set_xlim(-floor * 0.1, top)
        ax.set_ylim(-floor * 0.1, top)
        equal = both & np.isclose(points[power], optimal, rtol=EQUAL_RTOL, atol=0.0)
        ax.set_title(
            f"{label}: at Optimal's power on {int(equal.sum())}\nof the {int(both.sum())} QIs "
            "where both meet xi_bar",
            fontsize=10,
        )
        ax.set_xlabel("Optimal's power on the QI [W] (symlog)")
        ax.set_ylabel(f"{label}'s power on the same QI [W] (symlog)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    runs = len(np.unique(points["run"]))
    fig.suptitle(
        f"Power per QI against the exact minimum-power schedule ({len(optimal)} QIs of "
        f"{runs} stored runs of {display_name(scheme)}, under its own policy)"
    )
    return fig


def fig_optimality_gap(folder: str | os.PathLike[str], scheme: str = "reverb") -> Path:
    """:func:`optimality_gap_figure`, written to ``fig_optimality_gap.png``."""
    return save_figure(optimality_gap_figure(folder, scheme), Path(folder) / FIG_OPTIMALITY_GAP)


# --------------------------------------------------------------------------------------------
FIGURES: dict[str, Callable[[Path], Path]] = {
    FIG3_TRAJECTORIES: fig3_trajectories,
    FIG3_STATE_SPACE: fig3_state_space,
    FIG4_POWER_MRMSE: fig4_power_mrmse,
    FIG5_UNCERTAINTY: fig5_uncertainty_evolution,
    FIG_OPTIMALITY_GAP: fig_optimality_gap,
}


def draw_all(folder: str | os.PathLike[str], notes: list[str] | None = None) -> list[Path]:
    """Draw every figure whose data the folder holds; returns the paths written.

    A figure whose data are missing is skipped; a note saying why is logged and, when
    ``notes`` is given, appended to it.
    """
    folder = Path(folder)
    written = []
    for name, draw in FIGURES.items():
        try:
            written.append(draw(folder))
        except MissingDataError as err:
            note = f"{name} skipped: {err}"
            log.warning(note)
            if notes is not None:
                notes.append(note)
    return written
