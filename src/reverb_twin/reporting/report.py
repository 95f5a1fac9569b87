"""``report.md``: what was run, by which controller and command, the summary, the figures and
the parameters, for any plant and schemes. Results of the paper's scenario also get the paper's
checks and numbers beside ours: :mod:`reverb_twin.reporting.paper` registers them here
(:func:`register_scenario_sections`), so this module knows no scenario. A scheme whose runs were
scored against other schedulers on its own QIs (shadow scheduling; REVERB in ``reproduce``) gets
an "Optimality gap" section, from its episode table's gap columns
(:func:`reverb_twin.stats.columns.shadow_columns`). Any folder may also carry sections that
apply whatever its scenario, each with its own figures, when it holds their data: the fixed-eta
ablation (:mod:`reverb_twin.reporting.ablation`) registers one (:func:`register_report_section`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.core.schemes import display_name
from reverb_twin.reporting import figures
from reverb_twin.reporting.markdown import ci, g, table
from reverb_twin.results.atomic import atomic_write_text
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.folder import ResultsFolder
from reverb_twin.results.storage import SchemeRecord, git_revision
from reverb_twin.results.summaries import (
    SUMMARY_CSV,
    SUMMARY_JSON,
    across_seeds,
    read_seed_summary,
    read_summary,
    scheme_chunks,
    write_summary,
)
from reverb_twin.stats.columns import GAP_REFERENCE, compared_schedulers, shadow_columns, shadows_of

REPORT = "report.md"


@dataclass(frozen=True)
class ScenarioSections:
    """What a scenario adds to the report of its results (the paper's scenario: its checks,
    its numbers beside ours and its parameter table).

    :param applies: whether a results folder is of this scenario.
    :param findings: the sections after the summary, from the folder and its summary.
    :param parameters: the "Parameters" section's lines, from the config dict and the runs;
        they replace the config's JSON dump.
    """

    applies: Callable[[ResultsFolder], bool]
    findings: Callable[[Path, Mapping[str, Any]], list[str]]
    parameters: Callable[[Mapping[str, Any], int | None], list[str]]


SCENARIO_SECTIONS: list[ScenarioSections] = []
"""The registered scenarios, first match wins (:func:`register_scenario_sections`)."""


def register_scenario_sections(sections: ScenarioSections) -> None:
    """Add a scenario's sections to every report of its results (once)."""
    if sections not in SCENARIO_SECTIONS:
        SCENARIO_SECTIONS.append(sections)


def scenario_sections(results: ResultsFolder) -> ScenarioSections | None:
    """The registered sections for ``results``' scenario, if any."""
    return next((s for s in SCENARIO_SECTIONS if s.applies(results)), None)


@dataclass(frozen=True)
class ReportSection:
    """A section of any report whose folder holds its data, beside the scenario's (the fixed-eta
    ablation).

    :param applies: whether a results folder holds its data.
    :param draw: its figures, written into the folder; returns their paths.
    :param lines: the section's lines (after the optimality gap), from the folder.
    """

    applies: Callable[[ResultsFolder], bool]
    draw: Callable[[Path], list[Path]]
    lines: Callable[[Path], list[str]]


REPORT_SECTIONS: list[ReportSection] = []
"""The registered sections, in the order of registration; every one that applies is included."""


def register_report_section(section: ReportSection) -> None:
    """Add a section to every report whose folder it applies to (once)."""
    if section not in REPORT_SECTIONS:
        REPORT_SECTIONS.append(section)


def report_sections(results: ResultsFolder) -> list[ReportSection]:
    """The registered sections that apply to ``results``."""
    return [s for s in REPORT_SECTIONS if s.applies(results)]


FIGURE_CAPTIONS = {
    figures.FIG3_TRAJECTORIES: "Fig. 3(a)-(c): trajectory and applied action of one episode",
    figures.FIG3_STATE_SPACE: "Fig. 3(d)-(f): REVERB's requested uncertainty and selected SAs "
    "over the state space",
    figures.FIG4_POWER_MRMSE: "Fig. 4: power consumption and MRMSE per scheme",
    figures.FIG5_UNCERTAINTY: "Fig. 5: uncertainty evolution and selected SAs in one REVERB "
    "episode",
    figures.FIG_OPTIMALITY_GAP: "Optimality gap: REVERB's power per QI against the exact "
    "minimum-power schedule's on the same QIs",
}


# --------------------------------------------------------------------------------------------
def summary_table(
    summary: Mapping[str, Mapping[str, Any]],
    units: Mapping[str, str] | None = None,
    goal_window: int = 1,
) -> list[str]:
    """Markdown table lines: one row per scheme, mean [95% CI] per metric; ``units`` maps a
    feature to its unit. With ``goal_window`` > 1 (a plant whose episodes run to the step
    limit) the share of the last QIs at the goal gets a column."""
    units = units or {}
    shares = goal_window > 1
    features = [m[len("mrmse_") :] for m in next(iter(summary.values())) if m.startswith("mrmse_")]
    header = [
        "scheme",
        "runs",
        "success rate",
        *([f"goal share [last {goal_window} QIs]"] if shares else []),
        "steps [QIs]",
        "power sum [W]",
        "energy [J]",
        "SAs per QI",
        *[f"MRMSE {f} [{units.get(f, '-')}]" for f in features],
        "requirement met [share of QIs]",
        "env. return",
        "shaped return",
    ]
    rows = []
    for scheme, entry in summary.items():
        rows.append(
            [
                display_name(scheme),
                str(entry["n_runs"]),
                ci(entry["success_rate"], percent=True),
                *([ci(entry["goal_share"], percent=True)] if shares else []),
                ci(entry["steps"]),
                ci(entry["power_sum_w"]),
                ci(entry["energy_j"]),
                ci(entry["sensors_per_qi"]),
                *[ci(entry[f"mrmse_{f}"]) for f in features],
                ci(entry["requirement_share"], percent=True),
                ci(entry["env_return"]),
                ci(entry["shaped_return"]),
            ]
        )
    return table(header, rows)


@dataclass
class GapTotals:
    """A shadowed scheme's episode columns over all its runs: the sums of the counts and powers
    (``sums``, by column; ``met_qis`` counts the scheme's own QIs meeting xi_bar^2) and the
    largest per-episode worst gaps (``worst``, by column)."""

    scheme: str
    shadow: tuple[str, ...]
    runs: int = 0
    sums: dict[str, float] = field(default_factory=dict)
    worst: dict[str, float] = field(default_factory=dict)

    def add(self, chunk: Mapping[str, np.ndarray]) -> None:
        """Tally one chunk of the scheme's episode columns."""
        self.runs += len(chunk["run"])
        own_met = np.rint(chunk["requirement_share"] * chunk["steps"])
        sums = {"steps": chunk["steps"], "power_sum_w": chunk["power_sum_w"], "met_qis": own_met}
        for column in shadow_columns(self.shadow):
            if column.endswith(("_max_w", "_max_ratio")):
                worst = float(chunk[column].max())
                self.worst[column] = max(self.worst.get(column, -np.inf), worst)
            else:
                sums[column] = chunk[column]
        for column, values in sums.items():
            self.sums[column] = self.sums.get(column, 0.0) + float(values.sum())

    def mean(self, column: str) -> float:
        """The column's mean over runs (per episode)."""
        return self.sums[column] / self.runs


def gap_totals(folder: Path, scheme: str, record: SchemeRecord) -> GapTotals | None:
    """The gap totals of a finished scheme, streamed from its verified episode table (memory:
    one row group); None when its runs were not scored against other schedulers."""
    totals = None
    for chunk in scheme_chunks(folder, scheme, record):
        shadow = shadows_of(chunk)
        if not shadow:
            return None
        totals = totals or GapTotals(scheme, shadow)
        totals.add(chunk)
    return totals


def _count(part: float, whole: float) -> str:
    return f"{int(part)} ({part / whole:.1%})" if whole else f"{int(part)}"


def gap_section(totals: GapTotals) -> list[str]:
    """The report's "Optimality gap" section of one shadowed scheme: each scheduler's power and
    the QIs where it meets xi_bar^2, then each against optimal where both meet it."""
    scheme, runs, qis = totals.scheme, totals.runs, totals.sums["steps"]
    own = figures.own_scheduler_name(scheme)
    lines = [
        f"## Optimality gap ({display_name(scheme)}'s runs)",
        "",
        f"On every QI of {display_name(scheme)}'s {runs} runs ({int(qis)} QIs, under its own "
        "policy), "
        + " and ".join(display_name(s) for s in totals.shadow)
        + " also solved the QI's problem (the same prior, xi_bar^2, C and schedulable SAs) "
        "without acting on it, so these numbers compare the schedulers alone, on the same QIs. "
        "Means are per episode over the runs; per QI, over all their QIs.",
        "",
    ]
    rows = [
        [
            own,
            g(totals.mean("power_sum_w")),
            g(totals.sums["power_sum_w"] / qis),
            _count(totals.sums["met_qis"], qis),
        ]
    ]
    for s in totals.shadow:
        power = totals.sums[f"shadow_{s}_power_sum_w"]
        rows.append(
            [
                f"{display_name(s)} (shadow)",
                g(power / runs),
                g(power / qis),
                _count(totals.sums[f"shadow_{s}_met_qis"], qis),
            ]
        )
    header = ["scheduler", "power sum per episode [W]", "power per QI [W]", "QIs meeting xi_bar"]
    lines += table(header, rows)
    compared = compared_schedulers(totals.shadow)
    if not compared:
        return [*lines, ""]
    reference = display_name(GAP_REFERENCE)
    rows = []
    for c in compared:
        column = f"gap_{c}_"
        both, equal = totals.sums[column + "both_met_qis"], totals.sums[column + "equal_qis"]
        sending = totals.sums[column + "transmit_qis"]
        mine, best = totals.sums[column + "power_w"], totals.sums[column + "optimal_power_w"]
        rows.append(
            [
                own if c == "own" else display_name(c),
                _count(both, qis),
                _count(equal, both),
                _count(totals.sums[column + "transmit_equal_qis"], sending) + f" of {int(sending)}",
                g(mine / both) if both else "-",
                g(best / both) if both else "-",
                g(mine / best) if best else "-",
                g(totals.worst[column + "max_w"]),
                g(totals.worst[column + "max_ratio"]),
            ]
        )
    header = [
        "scheduler",
        f"QIs where it and {reference} meet xi_bar",
        f"of those, at {reference}'s power",
        f"of those where {reference} transmits, at its power",
        "its power per such QI [W]",
        f"{reference}'s [W]",
        f"its / {reference}'s",
        "worst gap on one QI [W]",
        "worst ratio on one QI",
    ]
    lines += ["", *table(header, rows)]
    lines += [
        "",
        "The gap is compared at equal constraint satisfaction: over the QIs where both the "
        f"scheduler and {reference} meet xi_bar, where {reference}'s power is the least there "
        "is. Two powers count as equal within 1e-9 relative. On a QI where the prior alone "
        "meets xi_bar nobody transmits and there is no choice to make; the QIs where "
        f"{reference} transmits are those with one, and the worst ratio is over them. Where no "
        f"C SAs can meet xi_bar, {reference} takes the most accurate set C allows, which may "
        "cost more than the others; such QIs are counted in the first table only. "
        f"{reference} is optimal per QI, not over an episode: meeting "
        "xi_bar exactly leaves a larger prior for the next QI.",
        "",
    ]
    return lines


def seed_sections(
    seeds: Mapping[str, Mapping[str, Any]], units: Mapping[str, str], goal_window: int
) -> list[str]:
    """The report's "Across training seeds" section: the IQM [95% CI] over the seeds of every
    metric per scheme (where every scheme has two seeds or more), then each seed's own means
    [95% CI over its runs]; [] for a folder without training seeds."""
    if not seeds:
        return []
    lines = ["## Across training seeds", ""]
    across = across_seeds(seeds)
    if across:
        lines += [
            "Interquartile mean (IQM) over the training seeds of each seed's mean, with its "
            "stratified bootstrap 95% CI (rliable's; the seeds resampled with replacement). "
            "The paper's checks use these figures.",
            "",
            *summary_table(across, units, goal_window),
            "",
        ]
    else:
        lines += ["Not every scheme has two training seeds or more: no across-seed IQM.", ""]
    per_seed = {
        f"{display_name(scheme)}, seed {k}": entry
        for scheme, e in seeds.items()
        for k, entry in e["per_seed"].items()
    }
    lines += ["Per training seed (mean [95% CI] over its runs):", ""]
    return [*lines, *summary_table(per_seed, units, goal_window), ""]


def render_report(folder: str | os.PathLike[str], command: str | None = None) -> str:
    """The text of ``report.md`` for ``folder`` (needs manifest.json and summary.json)."""
    results = ResultsFolder(folder)
    folder = results.path
    manifest = results.manifest
    summary = read_summary(folder)
    config = results.config
    runs = manifest["runs"]
    command = command or manifest.get("command") or f"reverb-twin reproduce --out {folder}"
    revision = manifest.get("git_revision", "unknown")
    now = git_revision()

    lines = ["# REVERB reproduction report", ""]
    lines += [
        f"- Command: `{command}`",
        f"- Git revision of the results: `{revision}`"
        + (f" (report written at `{now}`)" if now != revision else ""),
        f"- Monte Carlo runs per scheme: {runs}; seed: {manifest['seed']}; "
        f"created: {manifest.get('created', 'unknown')}",
        f"- Config fingerprint: `{manifest['config_fingerprint']}`",
    ]
    if "wall_seconds" in manifest:
        lines.append(f"- Wall time: {manifest['wall_seconds']} s")
    lines.append(f"- Controller: {manifest['controller']}")
    if results.unfinished:
        names = ", ".join(display_name(s) for s in results.unfinished)
        lines.append(f"- **Incomplete**: {names} did not finish; the results below lack them.")
    if results.records:
        lines += ["", "Each scheme's controller, and the command that ran it:", ""]
        lines += [
            f"- {display_name(s)}: {r.controller}; `{r.command or command}`"
            for s, r in results.records.items()
        ]

    lines += ["", "## Summary (mean [95% CI] over runs)", ""]
    plant = results.plant
    window = plant.success_window if plant is not None else 1
    lines += summary_table(summary, results.units, window)
    limit = config.get("plant", {}).get("max_episode_steps")
    if plant is None or plant.terminates_at_goal:
        steps = f"Steps count the {limit}-QI limit for episodes that did not reach the goal."
    else:
        steps = (
            f"Every episode runs to the {limit}-QI limit; success means at the goal in its last "
            f"QI, and the goal share is the share of its last {window} QIs at the goal."
        )
    lines += [
        "",
        "Intervals: Student t for means (clipped to the metric's range, e.g. no negative watts), "
        f"Wilson score for the success rate. {steps} Power is the sum over the episode of the "
        "scheduled SAs' transmit powers, as the paper reports it; energy is power times "
        "transmission time.",
    ]

    lines += ["", *seed_sections(read_seed_summary(folder), results.units, window)]
    scenario = scenario_sections(results)
    if scenario is not None:
        lines += ["", *scenario.findings(folder, summary)]
    for scheme, record in results.records.items():
        totals = gap_totals(folder, scheme, record)
        if totals is not None:
            lines += ["", *gap_section(totals)]
    for section in report_sections(results):
        lines += ["", *section.lines(folder)]
    lines += ["", "## Figures", ""]
    for name, caption in FIGURE_CAPTIONS.items():
        if (folder / name).is_file():
            lines += [f"### {caption}", "", f"![{caption}]({name})", ""]
        else:
            lines += [f"### {caption}", "", "Not drawn: its data are not in this folder.", ""]

    lines += ["## Parameters", ""]
    if scenario is not None:
        lines += scenario.parameters(config, runs)
    else:
        lines += ["```json", json.dumps(config, indent=2), "```"]
    lines.append("")
    return "\n".join(lines)


def write_report(folder: str | os.PathLike[str], command: str | None = None) -> Path:
    """Write ``folder/report.md`` atomically and return its path.

    ``command`` is the command line shown; default: the manifest's ``command`` if it has one.
    """
    folder = Path(folder)
    return atomic_write_text(folder / REPORT, render_report(folder, command))


def write_outputs(folder: str | os.PathLike[str], log: Callable[[str], None] = print) -> list[Path]:
    """From the verified episodes on: the summary, every figure with data, and report.md.

    Serves both ``reproduce`` and ``plot``. The summary is recomputed from the episodes every
    time, so it cannot disagree with them. A folder whose planned schemes have not all finished,
    or whose data differ from what the manifest recorded, is refused with
    :class:`ResultsDamagedError`.
    """
    results = ResultsFolder(folder)
    folder = results.path
    if results.unfinished:
        raise ResultsDamagedError(
            f"{folder}: {', '.join(results.unfinished)} did not finish; "
            f"`reverb-twin reproduce --resume --out {folder}` completes the run"
        )
    write_summary(folder)  # streamed from the verified episode tables, row group by row group
    notes: list[str] = []
    drawn = figures.draw_all(folder, notes)
    drawn += [path for section in report_sections(results) for path in section.draw(folder)]
    for note in notes:
        log(note)
    written = [folder / SUMMARY_CSV, folder / SUMMARY_JSON, *drawn]
    written.append(write_report(folder))
    log(f"wrote {len(drawn)} figures, summary and report.md to {folder}")
    return written
