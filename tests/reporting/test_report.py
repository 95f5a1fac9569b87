"""report.md: the summary rows, the paper comparison, parameters and PASS/FAIL checks."""

from __future__ import annotations

import numpy as np
import pytest

from fake_results import make_fake_results
from reverb_twin.core.loading import load_config
from reverb_twin.reporting.paper.checks import PAPER_OVERHEAD, paper_comparison
from reverb_twin.reporting.paper.parameters import parameters_table
from reverb_twin.reporting.report import (
    GapTotals,
    gap_section,
    render_report,
    write_outputs,
    write_report,
)
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.storage import make_manifest, read_manifest, write_manifest
from reverb_twin.results.summaries import read_summary, write_summary


@pytest.fixture(scope="module")
def passing(tmp_path_factory):
    folder = make_fake_results(tmp_path_factory.mktemp("pass"), np.random.default_rng(3))
    write_summary(folder)
    return folder


def _check_lines(text):
    return [line for line in text.splitlines() if line.startswith("- **")]


def test_report_on_passing_fake_data(passing):
    text = write_report(passing, command="reverb-twin reproduce --runs 20").read_text()
    assert "`reverb-twin reproduce --runs 20`" in text
    assert read_manifest(passing)["git_revision"] in text
    summary = read_summary(passing)
    names = {"reverb": "REVERB", "perfect": "Perfect", "cost": "Cost-based"}
    names.update(error="Error-based", traditional="Traditional")
    for scheme, name in names.items():
        (row,) = [line for line in text.splitlines() if line.startswith(f"| {name} | 20 |")]
        steps = summary[scheme]["steps"]
        assert f"{steps['mean']:.3g} [{steps['low']:.3g}, {steps['high']:.3g}]" in row
    lines = _check_lines(text)
    assert len(lines) == 10 and all(line.startswith("- **PASS**") for line in lines), lines
    assert "10 of 10 checks pass" in text
    assert "Note:" not in text  # notes only accompany failures
    # figures were not drawn here: the report says so instead of linking missing files
    assert "Not drawn" in text and "](fig4_power_mrmse.png)" not in text


def test_report_on_failing_fake_data(tmp_path):
    folder = make_fake_results(tmp_path, np.random.default_rng(4), passing=False, runs=30)
    write_summary(folder)
    text = render_report(folder)
    lines = _check_lines(text)
    others = [line for line in lines if "Perfect is the fastest" not in line]
    assert len(lines) == 10 and all(line.startswith("- **FAIL**") for line in others), lines
    assert "1 of 10 checks pass; 9 fail" in text  # Perfect is still the fastest
    traditional = [line for line in lines if "Traditional steps" in line]
    assert len(traditional) == 1 and "Note: Traditional acts on one raw reading" in traditional[0]


def test_paper_comparison_ratios(passing):
    summary = read_summary(passing)
    table = "\n".join(paper_comparison(summary))
    reverb_steps = summary["reverb"]["steps"]["mean"]
    assert "| 75 | " in table and f"| {reverb_steps / 75:.3g} |" in table
    error_w = summary["error"]["power_sum_w"]["mean"]
    assert f"| {error_w / 5.98:.3g} |" in table
    overhead = error_w / summary["reverb"]["power_sum_w"]["mean"]
    assert f"{overhead:.3g} (ratio of means over runs) | {overhead / PAPER_OVERHEAD:.3g} |" in table
    assert "| MRMSE of velocity: REVERB / Error-based |" in table
    assert "| REVERB SAs per QI: near the goal (position >= 0) / far from it" in table
    partial = "\n".join(paper_comparison({"reverb": summary["reverb"]}))
    assert "Traditional: QIs to the goal | 143 | not run" in partial


def test_parameters_table_sources():
    config = load_config().with_overrides(
        {"channel.path_loss_exponent": 3.0, "twin.dt_requirement": [0.02, 0.001]}
    )
    table = "\n".join(parameters_table(config.to_dict(), runs=1000))
    rows = {line.split(" | ")[0].lstrip("| "): line for line in table.splitlines()[2:]}
    assert rows["bandwidth W per SA"].endswith("| paper |")
    assert "override (the paper's is (0.01, 0.001))" in rows["DT requirement xi^2 (pos, vel)"]
    default_alpha = load_config().channel.path_loss_exponent
    assert f"override (default: {default_alpha:g})" in rows["path-loss exponent alpha"]
    noise = rows["SA noise std ranges (pos, vel); weight of distance w"]
    assert noise.endswith("| calibrated (docs/calibration) |")
    assert rows["Monte Carlo runs"].endswith("| paper |")
    assert "chosen" in rows["learning rate (actor and critic)"]  # 3e-4, tuned; paper 1e-3


def test_subset_run_gets_every_output(tmp_path):
    folder = make_fake_results(tmp_path, np.random.default_rng(5), schemes=("reverb", "perfect"))
    manifest = read_manifest(folder)
    manifest["command"] = "reverb-twin reproduce --schemes reverb perfect"
    write_manifest(folder, manifest)
    paths = write_outputs(folder, log=lambda _: None)
    names = [p.name for p in paths]
    assert names[:2] == ["summary.csv", "summary.json"] and names[-1] == "report.md"
    assert "fig4_power_mrmse.png" in names and "fig3_state_space.png" in names
    text = (folder / "report.md").read_text()
    assert "`reverb-twin reproduce --schemes reverb perfect`" in text
    assert "- REVERB: fake policy for reverb;" in text  # each scheme's controller
    assert "](fig3_trajectories.png)" in text
    statuses = [line.split("**")[1] for line in _check_lines(text)]
    assert statuses.count("SKIPPED") == 4  # Traditional's, the power ratio, MRMSE vs Error
    assert "| Cost-based |" not in text


def test_an_unfinished_run_is_refused_but_its_report_says_so(tmp_path):
    folder = make_fake_results(tmp_path, np.random.default_rng(5), schemes=("reverb", "perfect"))
    manifest = read_manifest(folder)
    manifest["schemes"] = ["reverb", "perfect", "traditional"]
    write_manifest(folder, manifest)
    with pytest.raises(ResultsDamagedError, match=r"traditional did not finish.*--resume"):
        write_outputs(folder, log=lambda _: None)
    assert not (folder / "summary.json").exists()
    write_summary(folder)
    assert "**Incomplete**: Traditional did not finish" in render_report(folder)


def test_xi2_from_the_config_drives_the_mrmse_check(tmp_path):
    folder = make_fake_results(tmp_path, np.random.default_rng(6), schemes=("reverb",))
    write_summary(folder)
    strict = load_config().with_overrides({"twin.dt_requirement": [1e-4, 1e-6]})
    manifest = make_manifest(strict, 20, 7, ["reverb"], controller="fake")
    manifest["completed"] = read_manifest(folder)["completed"]
    write_manifest(folder, manifest)
    lines = _check_lines(render_report(folder))
    mrmse = [line for line in lines if "MRMSE^2" in line]
    assert len(mrmse) == 2 and all(line.startswith("- **FAIL**") for line in mrmse)
    assert "xi^2 = 0.0001" in mrmse[0]


def test_gap_section_with_no_qi_where_both_meet_the_requirement():
    """Every QI missed xi_bar (an infeasible requirement): the gap has nothing to compare, and
    the section says so with dashes instead of dividing by zero."""
    totals = GapTotals("reverb", ("optimal", "energy"), runs=2)
    totals.sums = {"steps": 10.0, "power_sum_w": 4.0, "met_qis": 0.0}
    totals.sums |= {f"shadow_{s}_power_sum_w": 6.0 for s in ("optimal", "energy")}
    totals.sums |= {f"shadow_{s}_met_qis": 0.0 for s in ("optimal", "energy")}
    for c in ("own", "energy"):
        totals.sums |= {
            f"gap_{c}_{p}": 0.0
            for p in ("both_met_qis", "equal_qis", "transmit_qis", "transmit_equal_qis")
        }
        totals.sums |= {f"gap_{c}_{p}": 0.0 for p in ("power_w", "optimal_power_w")}
        totals.worst |= {f"gap_{c}_max_w": 0.0, f"gap_{c}_max_ratio": 1.0}
    text = "\n".join(gap_section(totals))
    assert "| Algorithm 1 (REVERB) | 2 | 0.4 | 0 (0.0%) |" in text
    assert "| Optimal (shadow) | 3 | 0.6 | 0 (0.0%) |" in text
    assert "| Algorithm 1 (REVERB) | 0 (0.0%) | 0 | 0 of 0 | - | - | - | 0 | 1 |" in text
    assert "| Energy-weighted | 0 (0.0%) | 0 | 0 of 0 | - | - | - | 0 | 1 |" in text
    # Without optimal among the shadows there is no gap table.
    alone = GapTotals("reverb", ("energy",), runs=2, sums=dict(totals.sums))
    assert "worst gap" not in "\n".join(gap_section(alone))
