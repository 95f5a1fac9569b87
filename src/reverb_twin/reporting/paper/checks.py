"""The paper's own numbers and its claims as acceptance checks (Section V, Figs. 3 and 4), for
results of the paper's scenario: Mountain Car with the five schemes.

The checks are evaluated on the across-seed figures where every scheme has two training seeds or
more (the IQM of the per-seed means, with its stratified bootstrap CI,
:func:`reverb_twin.results.summaries.across_seeds`), otherwise on the means over runs; each
check says which it compared. REVERB's state-space grid, pooled over all its runs, gives the
near/far check. They are reported as PASS or FAIL with the measured values, or SKIPPED when a
scheme or the grid they need is not in the results. Nothing here softens a failure: the report
states it and the numbers behind it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.core.schemes import display_name
from reverb_twin.reporting import figures
from reverb_twin.reporting.markdown import ci, g, table
from reverb_twin.results.folder import ResultsFolder
from reverb_twin.results.summaries import across_seeds, read_seed_summary
from reverb_twin.stats.metrics import features_of
from reverb_twin.stats.state_space import StateSpaceGrid

PAPER_PLANT = "mountain_car"
"""The plant of the paper's Section V: the checks apply to its results only."""

# The paper's reported numbers (Section V, Figs. 3 and 4).
PAPER_STEPS = {"reverb": 75.0, "perfect": 74.0, "traditional": 143.0}
PAPER_POWER_W = {"reverb": 1.09, "error": 5.98, "traditional": 5.4}
PAPER_OVERHEAD = PAPER_POWER_W["error"] / PAPER_POWER_W["reverb"]
"""5.49: the ratio behind "reducing the communication overhead up to five times"."""

# The paper's claims as acceptance checks (issue 10).
MAX_STEPS_RATIO_TO_PERFECT = 1.05
MIN_TRADITIONAL_STEPS_RATIO = 1.5  # the paper's 143 / 75 = 1.9
OVERHEAD_RANGE = (3.0, 15.0)  # Error-based power / REVERB's; the paper's 5.49
MAX_MRMSE_RATIO_TO_ERROR = 1.5  # "at approximately the same low level as" Error-based

# Fig. 3(f): "DT gathers more data as uncertainty increases and the agent approaches the target
# (position >= 0.45)", while "far from the target (position < -0.5)" more observations are
# "ineffective". Near the goal is position >= 0 (issue 10): the slope up to the goal at 0.45.
POSITION = "position"
NEAR_GOAL_POSITION = 0.0
FAR_FROM_GOAL_POSITION = -0.5

WHY_DEFAULT = (
    "Under 0.2's exact-model scenario (configs/exact-model.toml) docs/calibration/report.md "
    "(section 4) measured why: REVERB's agent kept eta at eta_min and read once per episode, "
    "since the twin's own prediction sufficed. Under the default's drag, the state-space figure "
    "shows where REVERB asks for accuracy and the ablation section what its eta is worth."
)
ASKS_SHARE = 0.10
"""The least share of REVERB's QIs on which its eta should ask for more than the DT requires
(issue 17: the learned accuracy must do real work)."""

FAILURE_NOTES = {
    "steps": (
        "A failed episode counts the episode limit in the mean steps; REVERB reached the goal in "
        "{reverb_success:.1%} of runs, Perfect in {perfect_success:.1%}."
    ),
    "traditional": (
        "Traditional acts on one raw reading per feature each QI; it needed {ratio:.3g} x "
        "REVERB's QIs (the paper's 1.9) and reached the goal in {traditional_success:.1%} of runs."
    ),
    "overhead": (
        "REVERB selected {reverb_sensors:.3g} SAs per QI on average, Error-based "
        "{error_sensors:.3g}. " + WHY_DEFAULT
    ),
    "mrmse": (
        "REVERB selected {reverb_sensors:.3g} SAs per QI on average, Error-based "
        "{error_sensors:.3g}; REVERB's belief met the accuracy its policy requested "
        "(xi_bar^2) in {reverb_share:.1%} of QIs. " + WHY_DEFAULT
    ),
    "requirement": (
        "REVERB's belief met the accuracy its policy requested (xi_bar^2) in "
        "{reverb_share:.1%} of QIs."
    ),
    "near_far": WHY_DEFAULT,
    "asks": WHY_DEFAULT,
}
"""What the report adds to a FAIL, by check: a template over the check's measured values (the
keyword arguments of :func:`_verdict`). These give measured context only; a reason found by
measurement belongs here too. An empty note adds nothing."""


@dataclass(frozen=True)
class Check:
    """One acceptance criterion, its verdict (PASS, FAIL or SKIPPED) and what was measured."""

    criterion: str
    status: str
    measured: str
    note: str = ""

    def line(self) -> str:
        """The check as one Markdown bullet: status, criterion, measured value, note."""
        text = f"- **{self.status}**: {self.criterion}. Measured: {self.measured}."
        return f"{text} Note: {self.note}" if self.note else text


def _mean(summary: Mapping[str, Any], scheme: str, metric: str) -> float:
    """The mean of a metric over runs; NaN where the scheme or the metric is not in ``summary``."""
    entry = summary.get(scheme, {}).get(metric)
    return float(entry["mean"]) if entry is not None else math.nan


def _skip(criterion: str, summary: Mapping[str, Any], needed: Sequence[str]) -> Check | None:
    missing = [display_name(s) for s in needed if s not in summary]
    if missing:
        return Check(criterion, "SKIPPED", f"not evaluated, {', '.join(missing)} not in results")
    return None


def _ratio(a: float, b: float) -> float:
    if b == 0:
        return math.inf if a > 0 else (math.nan if a == 0 else -math.inf)
    return a / b


def _verdict(criterion: str, ok: bool, measured: str, note: str, **values: float) -> Check:
    """PASS or FAIL; a FAIL carries ``FAILURE_NOTES[note]`` filled in with ``values``."""
    if ok:
        return Check(criterion, "PASS", measured)
    return Check(criterion, "FAIL", measured, FAILURE_NOTES[note].format(**values))


def _steps_ratio_check(
    summary: Mapping[str, Any],
    criterion: str,
    schemes: tuple[str, str],
    passes: Callable[[float], bool],
    bound: str,
    note: str,
    **values: float,
) -> Check:
    """The mean steps of ``schemes[0]`` over those of ``schemes[1]``: PASS where
    ``passes(ratio)``; ``bound`` closes the measured text, the FAIL note also gets ``ratio``."""
    skipped = _skip(criterion, summary, schemes)
    if skipped:
        return skipped
    mine, other = (_mean(summary, s, "steps") for s in schemes)
    ratio = _ratio(mine, other)
    names = [display_name(s) for s in schemes]
    measured = f"{names[0]} {mine:.4g} steps vs {names[1]} {other:.4g}, ratio {ratio:.4g} ({bound})"
    return _verdict(criterion, passes(ratio), measured, note, ratio=ratio, **values)


def _steps_check(summary: Mapping[str, Any]) -> Check:
    return _steps_ratio_check(
        summary,
        f"REVERB steps <= {MAX_STEPS_RATIO_TO_PERFECT} x Perfect's",
        ("reverb", "perfect"),
        lambda ratio: ratio <= MAX_STEPS_RATIO_TO_PERFECT,
        f"limit {MAX_STEPS_RATIO_TO_PERFECT}",
        "steps",
        reverb_success=_mean(summary, "reverb", "success_rate"),
        perfect_success=_mean(summary, "perfect", "success_rate"),
    )


def _traditional_check(summary: Mapping[str, Any]) -> Check:
    return _steps_ratio_check(
        summary,
        f"Traditional steps >= {MIN_TRADITIONAL_STEPS_RATIO} x REVERB's",
        ("traditional", "reverb"),
        lambda ratio: ratio >= MIN_TRADITIONAL_STEPS_RATIO,
        f"needed >= {MIN_TRADITIONAL_STEPS_RATIO}",
        "traditional",
        traditional_success=_mean(summary, "traditional", "success_rate"),
    )


def _sensors(summary: Mapping[str, Any]) -> dict[str, float]:
    """The mean SAs per QI of REVERB and Error-based, for the notes."""
    return {f"{s}_sensors": _mean(summary, s, "sensors_per_qi") for s in ("reverb", "error")}


def _overhead_check(summary: Mapping[str, Any]) -> Check:
    low, high = OVERHEAD_RANGE
    criterion = f"Error-based power sum / REVERB's between {low:g} and {high:g}"
    skipped = _skip(criterion, summary, ("reverb", "error"))
    if skipped:
        return skipped
    mine = _mean(summary, "reverb", "power_sum_w")
    error = _mean(summary, "error", "power_sum_w")
    ratio = _ratio(error, mine)  # inf when REVERB transmits nothing: outside the range
    measured = (
        f"Error-based {error:.4g} W vs REVERB {mine:.4g} W, ratio {ratio:.4g} "
        f"(the paper's {PAPER_OVERHEAD:.3g})"
    )
    return _verdict(criterion, low <= ratio <= high, measured, "overhead", **_sensors(summary))


def _mrmse_check(summary: Mapping[str, Any], feature: str) -> Check:
    criterion = f"REVERB MRMSE <= {MAX_MRMSE_RATIO_TO_ERROR} x Error-based's for {feature}"
    metric = f"mrmse_{feature}"
    skipped = _skip(criterion, summary, ("reverb", "error"))
    if skipped:
        return skipped
    if metric not in summary["reverb"] or metric not in summary["error"]:
        return Check(criterion, "SKIPPED", f"no {metric} in the summary")
    mine, error = _mean(summary, "reverb", metric), _mean(summary, "error", metric)
    measured = f"REVERB {mine:.4g} vs Error-based {error:.4g}, ratio {_ratio(mine, error):.4g}"
    # as a product, so that two zero MRMSEs pass (they are the same low level)
    return _verdict(
        criterion,
        mine <= MAX_MRMSE_RATIO_TO_ERROR * error,
        measured,
        "mrmse",
        reverb_share=_mean(summary, "reverb", "requirement_share"),
        **_sensors(summary),
    )


def _requirement_check(summary: Mapping[str, Any], feature: str, requirement: float) -> Check:
    criterion = f"REVERB MRMSE^2 <= xi^2 for {feature}"
    metric = f"mrmse_{feature}"
    skipped = _skip(criterion, summary, ("reverb",))
    if skipped:
        return skipped
    if metric not in summary["reverb"]:
        return Check(criterion, "SKIPPED", f"no {metric} in the summary")
    mrmse = _mean(summary, "reverb", metric)
    measured = f"MRMSE {mrmse:.4g}, squared {mrmse**2:.4g} vs xi^2 = {requirement:g}"
    share = _mean(summary, "reverb", "requirement_share")
    return _verdict(criterion, mrmse**2 <= requirement, measured, "requirement", reverb_share=share)


@dataclass(frozen=True)
class SensorsNearFar:
    """REVERB's mean SAs per QI near the goal and far from it, and the QIs each mean is over."""

    near: float
    far: float
    near_qis: float
    far_qis: float


def sensors_near_far(grid: StateSpaceGrid) -> SensorsNearFar | None:
    """SAs per QI = sum(sum_sensors) / sum(count) over the position bins whose centre is
    >= NEAR_GOAL_POSITION (near) or < FAR_FROM_GOAL_POSITION (far), over all bins of the other
    feature. A bin belongs wholly to the side its centre is on (a centre on the near threshold
    is near, one on the far threshold is not far), so a bin straddling a threshold counts where
    most of its width lies: in the default grid (24 bins over [-1.2, 0.6]) 0 is a bin edge and
    the bin [-0.525, -0.45] is not far. NaN for a side without QIs; None if the grid does not
    bin position."""
    if POSITION not in grid.feature_names:
        return None
    axis = grid.feature_names.index(POSITION)
    edges = (grid.x_edges, grid.y_edges)[axis]
    centres = (edges[:-1] + edges[1:]) / 2
    count = grid.count.sum(axis=1 - axis)  # per position bin
    sensors = grid.sum_sensors.sum(axis=1 - axis)

    def per_qi(side: np.ndarray) -> tuple[float, float]:
        qis = float(count[side].sum())
        return (float(sensors[side].sum()) / qis if qis > 0 else math.nan), qis

    (near, near_qis), (far, far_qis) = (
        per_qi(centres >= NEAR_GOAL_POSITION),
        per_qi(centres < FAR_FROM_GOAL_POSITION),
    )
    return SensorsNearFar(near, far, near_qis, far_qis)


_NEAR = f"{POSITION} >= {NEAR_GOAL_POSITION:g}"
_FAR = f"{POSITION} < {FAR_FROM_GOAL_POSITION:g}"


def _near_far_check(grid: StateSpaceGrid | None) -> Check:
    criterion = (
        f"REVERB selects more SAs per QI near the goal ({_NEAR}) than far from it ({_FAR}), as in "
        "the paper's Fig. 3(f)"
    )
    if grid is None:
        return Check(criterion, "SKIPPED", "not evaluated, no state-space grid in results")
    sides = sensors_near_far(grid)
    if sides is None:
        names = " and ".join(grid.feature_names)
        return Check(criterion, "SKIPPED", f"not evaluated, the grid bins {names}, not {POSITION}")
    if sides.near_qis == 0 or sides.far_qis == 0:
        side = "near the goal" if sides.near_qis == 0 else "far from it"
        return Check(criterion, "SKIPPED", f"not evaluated, REVERB spent no QI {side}")
    measured = (
        f"{sides.near:.3g} SAs per QI near the goal over {sides.near_qis:.0f} QIs vs "
        f"{sides.far:.3g} far from it over {sides.far_qis:.0f} QIs (a position bin counts on "
        "the side of its centre)"
    )
    return _verdict(criterion, sides.near > sides.far, measured, "near_far")


def _asks_check(grid: StateSpaceGrid | None) -> Check:
    criterion = (
        "REVERB asks for more accuracy than the DT requires (1 / eta < xi^2 for some feature) "
        f"on >= {ASKS_SHARE:.0%} of its QIs"
    )
    if grid is None:
        return Check(criterion, "SKIPPED", "not evaluated, no state-space grid in results")
    asks, qis = float(grid.sum_asks.sum()), float(grid.count.sum())
    if not (math.isfinite(asks) and qis > 0):
        return Check(criterion, "SKIPPED", "not evaluated, the grid holds no count of asking QIs")
    share = asks / qis
    return _verdict(criterion, share >= ASKS_SHARE, f"{share:.1%} of {qis:.0f} QIs", "asks")


def _perfect_fastest_check(summary: Mapping[str, Any]) -> Check:
    """Perfect, which sees the true state, should need the fewest QIs: its steps <= every
    other scheme's, or the other's within Perfect's CI (at or above its low end)."""
    criterion = "Perfect is the fastest scheme, or within its CI"
    skipped = _skip(criterion, summary, ("perfect",))
    if skipped:
        return skipped
    others = {s: _mean(summary, s, "steps") for s in summary if s != "perfect"}
    if not others:
        return Check(criterion, "SKIPPED", "not evaluated, no other scheme in results")
    perfect = summary["perfect"]["steps"]
    point, low = float(perfect["mean"]), min(float(perfect["low"]), float(perfect["mean"]))
    fastest = min(others, key=others.__getitem__)
    measured = (
        f"Perfect {point:.4g} steps [95% CI {low:.4g}, {float(perfect['high']):.4g}]; the "
        f"fastest other scheme, {display_name(fastest)}, {others[fastest]:.4g}"
    )
    faster = {s: v for s, v in others.items() if v < point and v < low}
    if not faster:
        return Check(criterion, "PASS", measured)
    said = ", ".join(
        f"{display_name(s)} by {point - v:.3g} QIs ({(point - v) / point:.1%})"
        for s, v in sorted(faster.items(), key=lambda item: item[1])
    )
    return Check(criterion, "FAIL", measured, f"Faster than Perfect beyond its CI: {said}.")


def evaluate_checks(
    summary: Mapping[str, Mapping[str, Any]],
    xi2: Mapping[str, float],
    grid: StateSpaceGrid | None = None,
    compared: str = "means over runs",
) -> list[Check]:
    """The paper's claims on the figures of ``summary`` (``compared`` names them: the means over
    runs, or the IQMs across training seeds) and on REVERB's state-space ``grid`` (None: that
    check is SKIPPED); ``xi2`` maps feature -> xi^2."""
    on_summary = [
        _steps_check(summary),
        _perfect_fastest_check(summary),
        _traditional_check(summary),
        _overhead_check(summary),
        *(_mrmse_check(summary, feature) for feature in xi2),
        *(_requirement_check(summary, f, requirement) for f, requirement in xi2.items()),
    ]
    said = [replace(c, criterion=f"{c.criterion} (compared: {compared})") for c in on_summary]
    return [*said, _near_far_check(grid), _asks_check(grid)]


def checked_figures(
    folder: Path, summary: Mapping[str, Mapping[str, Any]]
) -> tuple[Mapping[str, Mapping[str, Any]], str]:
    """The figures the checks compare, and their name: the across-seed IQMs where every scheme
    has two training seeds or more, the means over runs of ``summary`` otherwise."""
    across = across_seeds(read_seed_summary(folder))
    if across:
        seeds = sorted({entry["n_seeds"] for entry in across.values()})
        counts = "/".join(map(str, seeds))
        return across, f"IQMs across {counts} training seeds"
    return summary, "means over runs"


def paper_comparison(
    summary: Mapping[str, Mapping[str, Any]],
    grid: StateSpaceGrid | None = None,
    compared: str = "means over runs",
) -> list[str]:
    """Markdown table lines: the paper's reported numbers and claims, ours (the ``compared``
    figures of ``summary``) and the ratio ours/paper where the paper gives a number."""
    rows = []

    def row(label: str, paper: float, scheme: str, metric: str) -> None:
        if scheme not in summary:
            rows.append([label, g(paper), "not run", "-"])
            return
        entry = summary[scheme][metric]
        rows.append([label, g(paper), ci(entry), g(_ratio(entry["mean"], paper))])

    for scheme, steps in PAPER_STEPS.items():
        row(f"{display_name(scheme)}: QIs to the goal", steps, scheme, "steps")
    for scheme, power in PAPER_POWER_W.items():
        label = f"{display_name(scheme)}: power sum per episode [W]"
        row(label, power, scheme, "power_sum_w")

    both = "reverb" in summary and "error" in summary
    label = "Overhead reduction: Error-based power / REVERB power"
    paper = f'{PAPER_OVERHEAD:.3g} ("up to five times")'
    if both:
        ours = _ratio(
            _mean(summary, "error", "power_sum_w"), _mean(summary, "reverb", "power_sum_w")
        )
        rows.append([label, paper, f"{ours:.3g} (ratio of {compared})", g(ours / PAPER_OVERHEAD)])
    else:
        rows.append([label, paper, "not run", "-"])

    paper = '~1 ("approximately the same low level")'
    for feature in features_of(next(iter(summary.values()), {})):
        label = f"MRMSE of {feature}: REVERB / Error-based"
        if not both:
            rows.append([label, paper, "not run", "-"])
            continue
        mine, error = (summary[s][f"mrmse_{feature}"] for s in ("reverb", "error"))
        ratio = _ratio(mine["mean"], error["mean"])
        rows.append([label, paper, f"{ratio:.3g} ({ci(mine)} vs {ci(error)})", "-"])

    label = f"REVERB SAs per QI: near the goal ({_NEAR}) / far from it ({_FAR})"
    paper = "more near the goal (Fig. 3(f))"
    sides = sensors_near_far(grid) if grid is not None else None
    ours = f"{sides.near:.3g} / {sides.far:.3g}" if sides else "no state-space grid"
    rows.append([label, paper, ours, "-"])
    return table(["quantity", "paper", f"ours: {compared} [95% CI]", "ours / paper"], rows)


DIFFERENCES_NOTE = (
    "The paper does not give its path-loss exponent, the SAs' noise levels, the network layout "
    "or the process noise C_u. Ours are calibrated to the paper's baseline figures "
    "(docs/calibration): the path-loss exponent, the SA noise ranges, the weight of an SA's "
    "distance in its noise, and C_u were fitted to the QIs and power of Perfect, Error-based "
    "and Traditional. REVERB's figures were not fitted: they are out-of-sample predictions, "
    "compared with the paper's in the checks above. Fitted values need not be the paper's, so "
    "absolute numbers (watts, SAs per QI, MRMSE) may still differ from its. The paper's QI "
    "counts (75, 74, 143) are those of the single episode drawn in its Fig. 3; ours in the "
    "table are means over all runs (a failed episode counts the episode limit)."
)


def episode_lengths(folder: Path) -> str:
    """A sentence giving each scheme's steps in the recorded trajectories of ``folder``."""
    parts = []
    for scheme in PAPER_STEPS:
        try:
            episode = figures.load_trajectory(folder, scheme)
        except figures.MissingDataError:
            continue
        parts.append(f"{display_name(scheme)} {len(episode['action'])} QIs")
    return ", ".join(parts)


def paper_sections(folder: Path, summary: Mapping[str, Any]) -> list[str]:
    """The report's sections on the paper: its checks and its numbers beside ours."""
    results = ResultsFolder(folder)
    grid = results.state_space()
    summary, compared = checked_figures(folder, summary)
    lines = ["## Checks", ""]
    checks = evaluate_checks(summary, results.xi2, grid, compared)
    lines += [c.line() for c in checks]
    failed = [c for c in checks if c.status == "FAIL"]
    skipped = [c for c in checks if c.status == "SKIPPED"]
    verdict = f"{len(checks) - len(failed) - len(skipped)} of {len(checks)} checks pass"
    if failed:
        verdict += f"; {len(failed)} fail"
    if skipped:
        verdict += f"; {len(skipped)} not evaluated"
    lines += ["", f"{verdict}. Checks use the {compared} and REVERB's state-space grid."]
    lines += ["", "## Comparison with the paper", ""]
    lines += paper_comparison(summary, grid, compared)
    lengths = episode_lengths(folder)
    if lengths:
        lines += ["", f"The episode drawn in our Fig. 3: {lengths}."]
    return [*lines, ""]
