"""What belongs to the paper rather than to REVERB in general: its reported numbers, its
acceptance checks and its parameter table (:mod:`reverb_twin.reporting.paper.checks`,
:mod:`.parameters`).

Importing this package registers them with the generic report
(:func:`reverb_twin.reporting.report.register_scenario_sections`) for results of the paper's
scenario, its plant (Mountain Car); :mod:`reverb_twin.reporting` imports it, so every report
of such results has them.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from reverb_twin.reporting.paper.checks import DIFFERENCES_NOTE, paper_sections
from reverb_twin.reporting.paper.parameters import parameters_table
from reverb_twin.reporting.report import ScenarioSections, register_scenario_sections
from reverb_twin.results.folder import ResultsFolder

PAPER_PLANT = "mountain_car"


def is_paper_scenario(results: ResultsFolder) -> bool:
    """Results of the paper's plant, to which the paper's checks apply."""
    return results.config.get("plant", {}).get("name") == PAPER_PLANT


def paper_parameters(config: Mapping[str, Any], runs: int | None) -> list[str]:
    """The paper's parameter table beside ours, and why the absolute numbers differ."""
    return [
        *parameters_table(config, runs),
        "",
        "## Why the absolute numbers differ from the paper's",
        "",
        DIFFERENCES_NOTE,
    ]


PAPER_SECTIONS = ScenarioSections(is_paper_scenario, paper_sections, paper_parameters)
register_scenario_sections(PAPER_SECTIONS)
