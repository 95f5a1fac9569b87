"""Confidence intervals and the per-scheme summary."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from scipy import stats

from fake_results import (
    EPISODE_COLUMNS,
    make_fake_results,
    read_csv,
    rewrite_episodes,
    write_episodes,
)
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.storage import read_manifest, scheme_records
from reverb_twin.results.summaries import (
    check_scheme_results,
    read_episodes,
    read_summary,
    write_summary,
)
from reverb_twin.results.tables import read_table
from reverb_twin.stats.metrics import (
    mean_ci,
    proportion_ci,
    summarize_columns,
    summary_columns,
    summary_metrics,
    summary_rows,
)


@pytest.mark.parametrize("n", [2, 5, 30, 1000])
@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_mean_ci_matches_scipy_t_interval(n, confidence):
    x = np.random.default_rng(n).normal(3.0, 2.0, n)
    mean, low, high = mean_ci(x, confidence)
    want_low, want_high = stats.t.interval(confidence, df=n - 1, loc=np.mean(x), scale=stats.sem(x))
    assert mean == pytest.approx(np.mean(x), rel=1e-12)
    assert low == pytest.approx(want_low, rel=1e-10)
    assert high == pytest.approx(want_high, rel=1e-10)


def test_mean_ci_degenerate_cases():
    assert mean_ci([4.2]) == (4.2, 4.2, 4.2)
    assert mean_ci([7.0, 7.0, 7.0]) == (7.0, 7.0, 7.0)
    for bad in ([], [1.0, np.nan], [np.inf]):
        with pytest.raises(ValueError):
            mean_ci(bad)
    with pytest.raises(ValueError, match="confidence"):
        mean_ci([1.0, 2.0], confidence=1.5)


def test_proportion_ci_wilson():
    # Wilson's interval for 8 of 10 at 95 %, computed from the formula by hand
    z = stats.norm.ppf(0.975)
    p, n = 0.8, 10
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z / (1 + z**2 / n) * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    assert proportion_ci(8, 10) == pytest.approx((0.8, centre - half, centre + half))
    # all successes: the interval does not collapse, the upper end is 1
    p, low, high = proportion_ci(50, 50)
    assert p == 1.0 and high == 1.0 and 0.9 < low < 1.0
    p, low, high = proportion_ci(0, 50)
    assert p == 0.0 and low == 0.0 and 0.0 < high < 0.1
    for args in ((3, 0), (5, 4), (-1, 4)):
        with pytest.raises(ValueError):
            proportion_ci(*args)


def summarize(rows):
    """Episode rows (dicts) summarized the one way the package does: as columns (object
    arrays, numbers possibly strings, as rows read from a CSV would be)."""
    rows = list(rows)
    names = list(rows[0]) if rows else EPISODE_COLUMNS
    return summarize_columns({c: np.array([r.get(c) for r in rows], dtype=object) for c in names})


def _rows(rng, schemes=("reverb", "perfect"), runs=7):
    rows = []
    for scheme in schemes:
        for run in range(runs):
            row = {c: float(rng.uniform(0.1, 2.0)) for c in EPISODE_COLUMNS[3:]}
            row.update(scheme=scheme, run=run, seed=run, success=int(rng.random() < 0.7))
            row.update(goal_share=rng.random(), requirement_share=rng.random())  # shares in [0, 1]
            rows.append(row)
    return rows


def test_summarize_agrees_with_numpy():
    rng = np.random.default_rng(5)
    rows = _rows(rng, schemes=("traditional", "reverb", "perfect"))
    summary = summarize(rows)
    assert list(summary) == ["reverb", "perfect", "traditional"]  # the paper's order
    for scheme in summary:
        mine = [r for r in rows if r["scheme"] == scheme]
        assert summary[scheme]["n_runs"] == len(mine)
        steps = np.array([r["steps"] for r in mine])
        assert summary[scheme]["steps"]["mean"] == pytest.approx(steps.mean())
        low, high = stats.t.interval(0.95, len(steps) - 1, steps.mean(), stats.sem(steps))
        assert summary[scheme]["steps"]["low"] == pytest.approx(low)
        assert summary[scheme]["steps"]["high"] == pytest.approx(high)
        rmse = np.array([r["rmse_velocity"] for r in mine])
        assert summary[scheme]["mrmse_velocity"]["mean"] == pytest.approx(rmse.mean())
        wins = sum(r["success"] for r in mine)
        assert summary[scheme]["success_rate"]["mean"] == pytest.approx(wins / len(mine))
        for metric in summary_metrics(["position", "velocity"]):
            entry = summary[scheme][metric]
            assert entry["low"] <= entry["mean"] <= entry["high"]


def test_summarize_rejects_bad_rows():
    rng = np.random.default_rng(6)
    rows = _rows(rng)
    with pytest.raises(ValueError, match="twice"):
        summarize([*rows, rows[0]])
    with pytest.raises(ValueError, match="lack the columns"):
        summarize([{k: v for k, v in r.items() if k != "energy_j"} for r in rows])
    bad = [dict(r) for r in rows]
    bad[0]["success"] = 0.5
    with pytest.raises(ValueError, match="success must be 0 or 1"):
        summarize(bad)
    bad[0]["success"] = 1
    bad[1]["steps"] = "oops"
    with pytest.raises(ValueError, match="steps"):
        summarize(bad)
    with pytest.raises(ValueError, match="at least one"):
        summarize([])


def test_summary_rows_flatten():
    summary = summarize(_rows(np.random.default_rng(7)))
    rows = summary_rows(summary)
    assert [r["scheme"] for r in rows] == ["reverb", "perfect"]
    metrics = summary_metrics(["position", "velocity"])
    assert all(list(r) == summary_columns(metrics) for r in rows)
    assert rows[0]["power_sum_w_mean"] == summary["reverb"]["power_sum_w"]["mean"]


def test_write_summary_from_folder(tmp_path):
    folder = make_fake_results(tmp_path, np.random.default_rng(8), runs=6)
    summary = write_summary(folder)
    episodes = read_episodes(folder)
    assert list(episodes) == EPISODE_COLUMNS
    assert all(len(column) == 5 * 6 for column in episodes.values())
    csv_rows = read_csv(folder / "summary.csv")
    assert [r["scheme"] for r in csv_rows] == list(summary)
    assert csv_rows[0]["steps_mean"] == pytest.approx(summary["reverb"]["steps"]["mean"])
    document = json.loads((folder / "summary.json").read_text())
    assert document["confidence"] == 0.95
    assert read_summary(folder) == summary
    power = episodes["power_sum_w"][episodes["scheme"] == "error"].mean()
    assert summary["error"]["power_sum_w"]["mean"] == pytest.approx(power)
    assert not [p for p in folder.iterdir() if p.name.endswith(".tmp")]


def test_summarize_columns_equals_summarize_on_rows():
    rows = _rows(np.random.default_rng(10), schemes=("error", "reverb"), runs=9)
    columns = {c: np.array([r[c] for r in rows]) for c in EPISODE_COLUMNS}
    assert summarize_columns(columns) == summarize(rows)


def test_read_helpers_missing_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a results folder"):
        read_episodes(tmp_path)
    with pytest.raises(FileNotFoundError, match="write_summary"):
        read_summary(tmp_path)


def _edit_one_value(path):
    columns = read_table(path)
    columns["steps"] = columns["steps"] + np.eye(1, 6, 2, dtype=np.int64)[0]  # one plausible edit
    write_episodes(path, columns, None)


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]), "sha256 differs"),
        (lambda p: p.write_bytes(p.read_bytes()[:-9]), "sha256 differs"),
        (_edit_one_value, "sha256 differs"),
        (lambda p: p.write_bytes(b""), "sha256 differs"),
        (lambda p: p.write_bytes(b"\xff\xfe garbage"), "sha256 differs"),
        (lambda p: p.unlink(), "is missing"),
    ],
)
def test_damaged_episodes_are_refused_by_name(tmp_path, damage, message):
    folder = make_fake_results(tmp_path, np.random.default_rng(11), runs=6)
    path = folder / "episodes" / "error.parquet"
    damage(path)
    with pytest.raises(ResultsDamagedError, match=message) as raised:
        read_episodes(folder)
    assert str(path) in str(raised.value) and "--resume" in str(raised.value)


def _rows_of(columns, rows):
    return {k: v[rows] for k, v in columns.items()}


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda c: _rows_of(c, slice(0, 4)), r"holds 4 rows, not one per run 0\.\.5"),
        (lambda c: _rows_of(c, [0, 1, 2, 3, 4, 5, 5]), r"not hold one row per run 0\.\.5"),
        (lambda c: _rows_of(c, [1, 0, 2, 3, 4, 5]), r"in order \(from row 0 on\)"),
        (lambda c: dict(c, run=c["run"] + 1), r"not hold one row per run 0\.\.5"),
        (lambda c: dict(c, scheme=np.full(6, "error")), "rows of another scheme"),
        (lambda c: {k: v for k, v in c.items() if k != "energy_j"}, "has columns"),
        (lambda c: dict(c, extra=c["run"]), "has columns"),
        (lambda c: dict(c, steps=c["steps"].astype(str)), "'steps': not all values"),
    ],
)
def test_rows_must_match_the_recorded_runs_even_with_a_matching_checksum(tmp_path, edit, message):
    """A writer bug (wrong rows or columns, recorded with their checksum) is caught."""
    folder = make_fake_results(tmp_path, np.random.default_rng(12), runs=6)
    path = rewrite_episodes(folder, "cost", edit)
    with pytest.raises(ResultsDamagedError, match=message) as raised:
        read_episodes(folder)
    assert str(path) in str(raised.value)
    with pytest.raises(ResultsDamagedError, match=message):
        read_episodes(folder, ["run"])  # a subset is read only from a table verified whole
    records = scheme_records(read_manifest(folder))
    assert re.search(message, check_scheme_results(folder, "cost", records["cost"]))
    assert check_scheme_results(folder, "error", records["error"]) is None


def test_a_table_cut_between_row_groups_is_refused(tmp_path):
    """Rows missing at the end of a table streamed in several row groups."""
    rng = np.random.default_rng(12)
    folder = make_fake_results(tmp_path, rng, runs=10, schemes=("cost",), chunk_rows=4)
    rewrite_episodes(folder, "cost", lambda c: _rows_of(c, slice(0, 8)))
    with pytest.raises(ResultsDamagedError, match=r"holds 8 rows, not one per run 0\.\.9"):
        read_episodes(folder)


def test_non_finite_episode_values_are_refused(tmp_path):
    folder = make_fake_results(tmp_path, np.random.default_rng(13), runs=4, schemes=("reverb",))
    power = np.array([1.0, np.nan, 2.0, 3.0])
    rewrite_episodes(folder, "reverb", lambda c: dict(c, power_sum_w=power))
    with pytest.raises(ResultsDamagedError, match=r"power_sum_w.*finite"):
        read_episodes(folder)


def test_intervals_are_clipped_to_the_metric_range():
    rng = np.random.default_rng(9)
    rows = _rows(rng, schemes=("reverb",), runs=8)
    for i, row in enumerate(rows):  # one run in eight transmits: the t interval reaches below 0
        row["power_sum_w"] = 1.0 if i == 0 else 0.0
        row["requirement_share"] = 1.0 if i else 0.9
        row["env_return"] = -5.0 + i  # unbounded: not clipped
    entry = summarize(rows)["reverb"]
    _, t_low, _ = mean_ci([r["power_sum_w"] for r in rows])
    assert t_low < 0
    assert entry["power_sum_w"]["low"] == 0.0
    assert entry["power_sum_w"]["high"] == pytest.approx(mean_ci([1.0] + [0.0] * 7)[2])
    assert entry["requirement_share"]["high"] == 1.0
    assert entry["env_return"]["low"] == pytest.approx(mean_ci(range(-5, 3))[1])
