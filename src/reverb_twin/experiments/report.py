"""``report.md``: what was run, by which controller and command, the summary, the figures and
the parameters, for any plant and schemes. Results of the paper's scenario also get the paper's
checks and numbers beside ours (:mod:`reverb_twin.experiments.paper`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from reverb_twin.experiments import figures
from reverb_twin.experiments.markdown import ci, table
from reverb_twin.experiments.metrics import (
    SUMMARY_CSV,
    SUMMARY_JSON,
    read_summary,
    write_summary,
)
from reverb_twin.experiments.paper.checks import DIFFERENCES_NOTE, paper_sections
from reverb_twin.experiments.paper.parameters import parameters_table
from reverb_twin.experiments.results_folder import ResultsFolder
from reverb_twin.experiments.storage import (
    ResultsDamagedError,
    atomic_write_text,
    git_revision,
)
from reverb_twin.schemes import display_name

REPORT = "report.md"

FIGURE_CAPTIONS = {
    figures.FIG3_TRAJECTORIES: "Fig. 3(a)-(c): trajectory and applied action of one episode",
    figures.FIG3_STATE_SPACE: "Fig. 3(d)-(f): REVERB's requested uncertainty and selected SAs "
    "over the state space",
    figures.FIG4_POWER_MRMSE: "Fig. 4: power consumption and MRMSE per scheme",
    figures.FIG5_UNCERTAINTY: "Fig. 5: uncertainty evolution and selected SAs in one REVERB "
    "episode",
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

    if results.is_paper_scenario:
        lines += ["", *paper_sections(folder, summary)]
    lines += ["", "## Figures", ""]
    for name, caption in FIGURE_CAPTIONS.items():
        if (folder / name).is_file():
            lines += [f"### {caption}", "", f"![{caption}]({name})", ""]
        else:
            lines += [f"### {caption}", "", "Not drawn: its data are not in this folder.", ""]

    lines += ["## Parameters", ""]
    if results.is_paper_scenario:
        lines += parameters_table(config, runs)
        lines += ["", "## Why the absolute numbers differ from the paper's", "", DIFFERENCES_NOTE]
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
    for note in notes:
        log(note)
    written = [folder / SUMMARY_CSV, folder / SUMMARY_JSON, *drawn]
    written.append(write_report(folder))
    log(f"wrote {len(drawn)} figures, summary and report.md to {folder}")
    return written
