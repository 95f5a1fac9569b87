"""The paper's own numbers and acceptance checks (Section V, Figs. 3 and 4), for results of
the paper's scenario: Mountain Car with the five schemes.

The checks are evaluated from the summary on the means over runs and reported as PASS or FAIL
with the measured values, or SKIPPED when a scheme they need was not run. Nothing here softens a
failure: the report states it and the numbers behind it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reverb_twin.experiments import figures
from reverb_twin.experiments.markdown import ci, g, table
from reverb_twin.experiments.results_folder import ResultsFolder
from reverb_twin.schemes import display_name

PAPER_PLANT = "mountain_car"
"""The plant of the paper's Section V: the checks apply to its results only."""

# The paper's reported numbers (Section V, Figs. 3 and 4).
PAPER_STEPS = {"reverb": 75.0, "perfect": 74.0, "traditional": 143.0}
PAPER_POWER_W = {"reverb": 1.09, "error": 5.98, "traditional": 5.4}
PAPER_OVERHEAD_REDUCTION = 5.0  # "reducing the communication overhead up to five times"

# Acceptance thresholds (issue 4).
MAX_STEPS_RATIO_TO_PERFECT = 1.05
MIN_SUCCESS = 0.99
MIN_TRADITIONAL_STEPS_RATIO = 1.3
MAX_POWER_RATIO_TO_ERROR = 1 / 5


@dataclass(frozen=True)
class Check:
    """One acceptance criterion, its verdict (PASS, FAIL or SKIPPED) and what was measured."""

    criterion: str
    status: str
    measured: str
    why: str = ""

    def line(self) -> str:
        text = f"- **{self.status}**: {self.criterion}. Measured: {self.measured}."
        return f"{text} Why: {self.why}" if self.why else text


def _mean(summary: Mapping[str, Any], scheme: str, metric: str) -> float:
    return float(summary[scheme][metric]["mean"])


def _skip(criterion: str, summary: Mapping[str, Any], needed: Sequence[str]) -> Check | None:
    missing = [display_name(s) for s in needed if s not in summary]
    if missing:
        return Check(criterion, "SKIPPED", f"not evaluated, {', '.join(missing)} not in results")
    return None


def _ratio(a: float, b: float) -> float:
    if b == 0:
        return math.inf if a > 0 else (math.nan if a == 0 else -math.inf)
    return a / b


def evaluate_checks(
    summary: Mapping[str, Mapping[str, Any]], xi2: Mapping[str, float]
) -> list[Check]:
    """The acceptance checks on the means of ``summary``; ``xi2`` maps feature -> xi^2."""
    checks = []

    criterion = (
        f"REVERB mean steps <= {MAX_STEPS_RATIO_TO_PERFECT} x Perfect's, with REVERB success "
        f">= {MIN_SUCCESS:.0%}"
    )
    check = _skip(criterion, summary, ("reverb", "perfect"))
    if check is None:
        steps, perfect = _mean(summary, "reverb", "steps"), _mean(summary, "perfect", "steps")
        success = _mean(summary, "reverb", "success_rate")
        ratio = _ratio(steps, perfect)
        ok = ratio <= MAX_STEPS_RATIO_TO_PERFECT and success >= MIN_SUCCESS
        check = Check(
            criterion,
            "PASS" if ok else "FAIL",
            f"REVERB {steps:.4g} steps vs Perfect {perfect:.4g}, ratio {ratio:.4g} "
            f"(limit {MAX_STEPS_RATIO_TO_PERFECT}); REVERB success {success:.1%} "
            f"(needed >= {MIN_SUCCESS:.0%})",
        )
    checks.append(check)

    criterion = f"Traditional mean steps >= {MIN_TRADITIONAL_STEPS_RATIO} x REVERB's"
    check = _skip(criterion, summary, ("traditional", "reverb"))
    if check is None:
        trad, steps = _mean(summary, "traditional", "steps"), _mean(summary, "reverb", "steps")
        ratio = _ratio(trad, steps)
        ok = ratio >= MIN_TRADITIONAL_STEPS_RATIO
        check = Check(
            criterion,
            "PASS" if ok else "FAIL",
            f"Traditional {trad:.4g} steps vs REVERB {steps:.4g}, ratio {ratio:.4g} "
            f"(needed >= {MIN_TRADITIONAL_STEPS_RATIO})",
            "" if ok else TRADITIONAL_NOTE,
        )
    checks.append(check)

    criterion = "REVERB mean power sum <= 1/5 of Error-based's"
    check = _skip(criterion, summary, ("reverb", "error"))
    if check is None:
        mine = _mean(summary, "reverb", "power_sum_w")
        error = _mean(summary, "error", "power_sum_w")
        ratio = _ratio(mine, error)
        times = f"Error-based uses {1 / ratio:.3g} x REVERB's" if ratio > 0 else "REVERB uses 0 W"
        check = Check(
            criterion,
            "PASS" if ratio <= MAX_POWER_RATIO_TO_ERROR else "FAIL",
            f"REVERB {mine:.4g} W vs Error-based {error:.4g} W, ratio {ratio:.4g} "
            f"(limit {MAX_POWER_RATIO_TO_ERROR:.1f}; {times})",
        )
    checks.append(check)

    for feature, requirement in xi2.items():
        criterion = f"REVERB MRMSE^2 <= xi^2 for {feature}"
        check = _skip(criterion, summary, ("reverb",))
        metric = f"mrmse_{feature}"
        if check is None and metric not in summary["reverb"]:
            check = Check(criterion, "SKIPPED", f"no {metric} in the summary")
        if check is None:
            mrmse = _mean(summary, "reverb", metric)
            check = Check(
                criterion,
                "PASS" if mrmse**2 <= requirement else "FAIL",
                f"MRMSE {mrmse:.4g}, squared {mrmse**2:.4g} vs xi^2 = {requirement:g}",
            )
        checks.append(check)
    return checks


def paper_comparison(summary: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Markdown table lines: the paper's reported numbers, ours and the ratio ours/paper."""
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
    label = "Overhead reduction: Error-based power / REVERB power"
    if "reverb" in summary and "error" in summary:
        ours = _ratio(
            _mean(summary, "error", "power_sum_w"), _mean(summary, "reverb", "power_sum_w")
        )
        paper = '5 ("up to five times")'
        ours_text = f"{ours:.3g} (ratio of means)"
        rows.append([label, paper, ours_text, g(ours / PAPER_OVERHEAD_REDUCTION)])
    else:
        rows.append([label, '5 ("up to five times")', "not run", "-"])
    return table(["quantity", "paper", "ours: mean [95% CI]", "ours / paper"], rows)


TRADITIONAL_NOTE = (
    "Traditional's agent sees one fresh raw reading of every feature each QI (DESIGN.md reads "
    "the paper's 'one SA' as one SA per feature). With our SA noise levels (velocity std at most "
    "0.01 against speeds up to 0.07), a PPO policy trained on those readings still learns the "
    "energy-pumping swing, so it needs about as many QIs as REVERB; how noisy the paper's "
    "readings were is not stated. The evaluation was not tuned to make this check pass."
)

DIFFERENCES_NOTE = (
    "The paper does not give its path-loss exponent, the SAs' noise levels, the network layout "
    "(number and placement of the SAs) or the process noise. Ours are chosen and listed above "
    "with their sources (DESIGN.md); they differ from the paper's unknown ones. The power that "
    "Lemma 1 assigns grows with the distance to the power alpha, and how many SAs a requirement "
    "needs depends on their noise and on the process noise, so absolute numbers (watts, SAs per "
    "QI, MRMSE) are not expected to match the paper's; the comparison that carries over is "
    "between schemes under the same parameters. The paper's QI counts (75, 74, 143) are those "
    "of the single episode drawn in its Fig. 3; ours in the table are means over all runs "
    "(failed episodes count the 999-QI limit)."
)


def episode_lengths(folder: Path) -> str:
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
    lines = ["## Checks", ""]
    checks = evaluate_checks(summary, ResultsFolder(folder).xi2)
    lines += [c.line() for c in checks]
    failed = [c for c in checks if c.status == "FAIL"]
    skipped = [c for c in checks if c.status == "SKIPPED"]
    verdict = f"{len(checks) - len(failed) - len(skipped)} of {len(checks)} checks pass"
    if failed:
        verdict += f"; {len(failed)} fail"
    if skipped:
        verdict += f"; {len(skipped)} not evaluated"
    lines += ["", verdict + ". Checks use the means over runs."]
    lines += ["", "## Comparison with the paper", ""]
    lines += paper_comparison(summary)
    lengths = episode_lengths(folder)
    if lengths:
        lines += ["", f"The episode drawn in our Fig. 3: {lengths}."]
    return [*lines, ""]
