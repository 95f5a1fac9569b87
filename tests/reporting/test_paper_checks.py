"""The paper's claims as checks: each at and past its threshold, SKIPPED without its data, the
near/far SAs per QI against a brute-force sum, and REVERB's grid read from a results folder."""

from __future__ import annotations

import numpy as np
import pytest

from fake_results import make_fake_results
from reverb_twin.reporting.paper.checks import (
    FAR_FROM_GOAL_POSITION,
    NEAR_GOAL_POSITION,
    evaluate_checks,
    paper_comparison,
    sensors_near_far,
)
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.folder import ResultsFolder
from reverb_twin.results.storage import STATE_SPACE, atomic_save_npz
from reverb_twin.stats.state_space import StateSpaceGrid

# binary-exact values, so that the boundaries hold in floats too: 0.75 = 1.5 x 0.5 and
# 0.75**2 = 0.5625
XI2 = {"position": 0.5625, "velocity": 0.140625}


def _entry(mean):
    return {"mean": mean, "low": mean, "high": mean}


def _summary(**schemes):
    """Means per scheme: steps, power, mrmse_position, mrmse_velocity (and fixed context)."""
    out = {}
    for scheme, (steps, power, rmse_p, rmse_v) in schemes.items():
        out[scheme] = {
            "n_runs": 10,
            "steps": _entry(steps),
            "success_rate": _entry(1.0),
            "power_sum_w": _entry(power),
            "sensors_per_qi": _entry(2.0),
            "mrmse_position": _entry(rmse_p),
            "mrmse_velocity": _entry(rmse_v),
            "requirement_share": _entry(0.9),
        }
    return out


def _grid(count, sensors, names=("position", "velocity"), x=(-1.2, 0.6), y=(-0.07, 0.07), asks=0.5):
    """A grid of these counts and SA sums, whose eta asks on a share ``asks`` of every bin's
    QIs."""
    count, sensors = np.asarray(count, float), np.asarray(sensors, float)
    x_edges = np.linspace(*x, count.shape[0] + 1)
    y_edges = np.linspace(*y, count.shape[1] + 1)
    grid = StateSpaceGrid((0, 1), names, x_edges, y_edges)
    grid.count, grid.sum_sensors, grid.sum_asks = count, sensors, asks * count
    return grid


# 4 position bins of 0.45 m, centres -0.975 and -0.525 (far), -0.075 (neither), 0.375 (near):
# 3 SAs per QI near the goal, 1 far from it
AT_THRESHOLDS = _summary(
    reverb=(105.0, 1.0, 0.75, 0.375),
    perfect=(100.0, 0.0, 0.0, 0.0),
    error=(100.0, 3.0, 0.5, 0.25),
    traditional=(157.5, 5.0, 0.0, 0.0),
)
GRID = _grid([[1, 1], [2, 0], [5, 5], [1, 1]], [[1, 1], [2, 0], [50, 50], [3, 3]])


def _by(checks, text):
    (match,) = [c for c in checks if text in c.criterion]
    return match


def _edited(summary, scheme, metric, value):
    out = {s: dict(e) for s, e in summary.items()}
    out[scheme][metric] = _entry(value)
    return out


def test_every_check_passes_exactly_at_its_threshold():
    checks = evaluate_checks(AT_THRESHOLDS, XI2, GRID)
    assert len(checks) == 10
    assert [c.status for c in checks] == ["PASS"] * 10, [c.line() for c in checks]
    assert all(c.note == "" for c in checks)  # notes accompany failures only
    assert "ratio 1.05 " in _by(checks, "1.05 x Perfect").measured
    assert "ratio 3 " in _by(checks, "between 3 and 15").measured
    upper = _edited(AT_THRESHOLDS, "error", "power_sum_w", 15.0)
    assert _by(evaluate_checks(upper, XI2, GRID), "between 3 and 15").status == "PASS"


@pytest.mark.parametrize(
    ("scheme", "metric", "value", "failing"),
    [
        # a slower REVERB also fails Traditional's check, whose threshold is relative to it
        ("reverb", "steps", 105.1, ["1.05 x Perfect", "Traditional steps"]),
        ("traditional", "steps", 157.4, ["Traditional steps"]),
        ("error", "power_sum_w", 2.99, ["between 3 and 15"]),
        ("error", "power_sum_w", 15.01, ["between 3 and 15"]),
        ("reverb", "power_sum_w", 0.0, ["between 3 and 15"]),  # infinite reduction
        ("error", "mrmse_position", 0.4999, ["Error-based's for position"]),
        ("error", "mrmse_velocity", 0.2499, ["Error-based's for velocity"]),
        ("reverb", "mrmse_position", 0.7501, ["Error-based's for position", "for position"]),
        ("reverb", "mrmse_velocity", 0.3751, ["Error-based's for velocity", "for velocity"]),
    ],
)
def test_a_nudge_past_a_threshold_fails_that_check(scheme, metric, value, failing):
    checks = evaluate_checks(_edited(AT_THRESHOLDS, scheme, metric, value), XI2, GRID)
    failed = [c for c in checks if c.status == "FAIL"]
    assert len(failed) == len(failing), [c.line() for c in failed]
    for text in failing:
        assert any(text in c.criterion for c in failed), text
    assert all(c.note for c in failed)  # every FAIL here has a note, filled in with numbers
    assert "{" not in "".join(c.note for c in failed)


def test_equal_sensors_near_and_far_fail_and_the_note_gives_the_ratio():
    flat = _grid(GRID.count, 2 * GRID.count)
    check = _by(evaluate_checks(AT_THRESHOLDS, XI2, flat), "near the goal")
    assert check.status == "FAIL" and "2 SAs per QI near the goal over 2 QIs" in check.measured
    slow = _edited(AT_THRESHOLDS, "traditional", "steps", 126.0)
    trad = _by(evaluate_checks(slow, XI2, GRID), "Traditional steps")
    assert trad.status == "FAIL" and "needed 1.2 x REVERB's QIs" in trad.note
    assert "Note: Traditional acts on" in trad.line()


def test_perfect_fastest_passes_within_its_ci_and_a_failure_names_who_is_faster():
    summary = {s: dict(e) for s, e in AT_THRESHOLDS.items()}
    summary["perfect"]["steps"] = {"mean": 100.0, "low": 96.0, "high": 104.0}
    summary["error"]["steps"] = _entry(96.0)  # at Perfect's low end: within its CI
    check = _by(evaluate_checks(summary, XI2, GRID, "IQMs across 5 training seeds"), "fastest")
    assert check.status == "PASS" and check.criterion.endswith(
        "(compared: IQMs across 5 training seeds)"
    )
    summary["error"]["steps"] = _entry(95.0)
    summary["reverb"]["steps"] = _entry(90.0)
    check = _by(evaluate_checks(summary, XI2, GRID), "fastest")
    assert check.status == "FAIL", check.line()
    assert "the fastest other scheme, REVERB, 90" in check.measured
    assert check.note == (
        "Faster than Perfect beyond its CI: REVERB by 10 QIs (10.0%), Error-based by 5 QIs (5.0%)."
    )
    assert _by(evaluate_checks({"reverb": summary["reverb"]}, XI2), "fastest").status == "SKIPPED"


def test_checks_without_their_data_are_skipped():
    summary = {s: AT_THRESHOLDS[s] for s in ("reverb", "perfect")}
    checks = evaluate_checks(summary, XI2)
    statuses = {c.criterion: c.status for c in checks}
    assert (
        list(statuses.values()) == ["PASS"] * 2 + ["SKIPPED"] * 4 + ["PASS"] * 2 + ["SKIPPED"] * 2
    )
    assert "Traditional not in results" in _by(checks, "Traditional").measured
    assert "Error-based not in results" in _by(checks, "between 3 and 15").measured
    assert "no state-space grid" in _by(checks, "near the goal").measured
    assert "no state-space grid" in _by(checks, "asks for more accuracy").measured
    no_velocity = _summary(reverb=(105.0, 1.0, 0.75, 0.375), error=(100.0, 3.0, 0.5, 0.25))
    del no_velocity["error"]["mrmse_velocity"]
    skipped = _by(evaluate_checks(no_velocity, XI2), "Error-based's for velocity")
    assert skipped.status == "SKIPPED" and "no mrmse_velocity" in skipped.measured


def test_near_far_is_skipped_without_position_or_without_qis_on_a_side():
    other = _grid(GRID.count, GRID.sum_sensors, names=("velocity", "angle"))
    assert sensors_near_far(other) is None
    assert "bins velocity and angle" in _by(evaluate_checks({}, {}, other), "near the").measured
    never_near = _grid([[1, 1], [2, 0], [5, 5], [0, 0]], GRID.sum_sensors)
    check = _by(evaluate_checks({}, {}, never_near), "near the goal")
    assert check.status == "SKIPPED" and "no QI near the goal" in check.measured


def _brute_force(grid, axis):
    """Sum bin by bin, each classified by its centre."""
    edges = (grid.x_edges, grid.y_edges)[axis]
    sums = {"near": [0.0, 0.0], "far": [0.0, 0.0]}
    for i in range(grid.count.shape[0]):
        for j in range(grid.count.shape[1]):
            k = (i, j)[axis]
            centre = (edges[k] + edges[k + 1]) / 2
            side = "near" if centre >= NEAR_GOAL_POSITION else None
            side = "far" if centre < FAR_FROM_GOAL_POSITION else side
            if side:
                sums[side][0] += grid.sum_sensors[i, j]
                sums[side][1] += grid.count[i, j]
    return sums


@pytest.mark.parametrize("names", [("position", "velocity"), ("velocity", "position")])
def test_sensors_near_far_against_a_brute_force_sum(names):
    rng = np.random.default_rng(0)
    # 7 position bins of 0.2 m from -1.0: [-0.6, -0.4] straddles -0.5 with its centre at -0.5,
    # not below it, so it is not far; [-0.2, 0] ends at 0 and is not near; [0, 0.2] is
    shape = (7, 3) if names[0] == "position" else (3, 7)
    count = rng.integers(0, 20, shape).astype(float)
    sensors = count * rng.uniform(0, 10, shape)
    ranges = {"position": (-1.0, 0.4), "velocity": (-0.07, 0.07)}
    grid = _grid(count, sensors, names, x=ranges[names[0]], y=ranges[names[1]])
    axis = names.index("position")
    sides = sensors_near_far(grid)
    expected = _brute_force(grid, axis)
    assert sides.near == pytest.approx(expected["near"][0] / expected["near"][1])
    assert sides.far == pytest.approx(expected["far"][0] / expected["far"][1])
    assert (sides.near_qis, sides.far_qis) == (expected["near"][1], expected["far"][1])
    # the classification itself: bins 0 and 1 are far (centres -0.9, -0.7), 5 and 6 near
    assert (grid.x_edges, grid.y_edges)[axis][2:4].mean() == FAR_FROM_GOAL_POSITION
    per_bin = count.sum(axis=1 - axis)
    assert sides.far_qis == per_bin[:2].sum() and sides.near_qis == per_bin[5:].sum()


def test_bins_centred_on_a_threshold_count_as_near_but_not_as_far():
    # centres -1 (far), -0.5 (on the far threshold: neither), 0 (on the near one: near), 0.5
    grid = StateSpaceGrid((0, 1), ("position", "velocity"), np.arange(-1.25, 1, 0.5), np.ones(2))
    grid.count, grid.sum_sensors = np.ones((4, 1)), np.array([[1.0], [100.0], [3.0], [5.0]])
    sides = sensors_near_far(grid)
    assert (sides.near, sides.near_qis, sides.far, sides.far_qis) == (4.0, 2.0, 1.0, 1.0)


def test_paper_comparison_lists_mrmse_ratios_and_near_far():
    table = "\n".join(paper_comparison(AT_THRESHOLDS, GRID))
    assert "| MRMSE of position: REVERB / Error-based | ~1 " in table
    assert "| 1.5 (0.75 [0.75, 0.75] vs 0.5 [0.5, 0.5]) | - |" in table
    # GRID: near 6 SAs over 2 QIs; far (2 + 2) over (2 + 2); the middle bin's 10 per QI left out
    assert "| 3 / 1 | - |" in table
    assert "| 3 (ratio of means over runs) | 0.547 |" in table  # 3 / (5.98 / 1.09)


def test_a_folder_gives_its_grid_or_none_and_refuses_a_damaged_one(tmp_path):
    folder = make_fake_results(tmp_path, np.random.default_rng(1), schemes=("reverb",))
    grid = ResultsFolder(folder).state_space()
    with np.load(folder / STATE_SPACE) as data:
        np.testing.assert_array_equal(grid.count, data["count"])
        np.testing.assert_array_equal(grid.sum_sensors, data["sum_sensors"])
        np.testing.assert_array_equal(grid.x_edges, data["x_edges"])
        arrays = dict(data)
    assert grid.feature_names == ("position", "velocity") and grid.features == (0, 1)
    sides = sensors_near_far(grid)
    assert sides.near > sides.far  # the fake REVERB requests more accuracy near the goal

    for edit, message in [
        ({"y_edges": None}, r"lacks the arrays \['y_edges'\]"),
        ({"count": arrays["count"][:-1]}, r"\['count'\] do not have the shape"),
        ({"feature_names": np.array(["position", "angle"])}, "bins the features"),
    ]:
        damaged = {k: v for k, v in {**arrays, **edit}.items() if v is not None}
        atomic_save_npz(folder / STATE_SPACE, **damaged)
        with pytest.raises(ResultsDamagedError, match=message):
            ResultsFolder(folder).state_space()
    (folder / STATE_SPACE).write_bytes(b"not a zip")
    with pytest.raises(ResultsDamagedError, match="cannot be read"):
        ResultsFolder(folder).state_space()
    (folder / STATE_SPACE).unlink()
    assert ResultsFolder(folder).state_space() is None


@pytest.mark.parametrize(
    ("asks", "status", "measured"),
    [
        (0.1, "PASS", "10.0% of 16 QIs"),
        (0.0999, "FAIL", "10.0% of 16 QIs"),
        (np.nan, "SKIPPED", ""),
    ],
)
def test_the_share_of_asking_qis_is_checked_against_ten_percent(asks, status, measured):
    grid = _grid(GRID.count, GRID.sum_sensors, asks=asks)
    check = _by(evaluate_checks(AT_THRESHOLDS, XI2, grid), "asks for more accuracy")
    assert check.status == status and measured in check.measured
    if status == "SKIPPED":
        assert "no count of asking QIs" in check.measured
