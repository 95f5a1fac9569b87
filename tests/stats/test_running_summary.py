"""The streaming summary: chunk by chunk, it equals one batch and scipy's intervals."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from fake_results import EPISODE_COLUMNS, make_fake_results
from reverb_twin.results.summaries import read_episodes, summarize_folder
from reverb_twin.stats.metrics import (
    RunningSummary,
    metric_range,
    summarize_columns,
    summary_metrics,
)

FEATURES = ["position", "velocity"]


def _table(rng: np.random.Generator, runs: dict[str, int]) -> dict[str, np.ndarray]:
    """Episode columns of several schemes, ordered by run and then scheme, so that any cut into
    contiguous chunks keeps each scheme's runs increasing. Perfect's RMSE is exactly 0 (no
    spread), as in real results."""
    rows = sorted((run, scheme) for scheme, n in runs.items() for run in range(n))
    n = len(rows)
    columns = {c: rng.uniform(0.1, 2.0, n) for c in EPISODE_COLUMNS[3:]}
    columns["scheme"] = np.array([scheme for _, scheme in rows])
    columns["run"] = np.array([run for run, _ in rows], dtype=np.int64)
    columns["seed"] = columns["run"] + 1000
    columns["success"] = (rng.random(n) < 0.8).astype(np.int64)
    columns["steps"] = rng.integers(50, 999, n)
    columns["env_return"] = rng.normal(-50.0, 30.0, n)  # of either sign: never clipped
    columns["power_sum_w"] = np.where(rng.random(n) < 0.9, 0.0, 1.0)  # skewed at 0: clipped
    for share in ("goal_share", "requirement_share"):
        columns[share] = rng.random(n)
    for feature in FEATURES:
        columns[f"rmse_{feature}"][columns["scheme"] == "perfect"] = 0.0
    return {c: columns[c] for c in EPISODE_COLUMNS}


def _chunks(columns: dict[str, np.ndarray], cuts: list[int]) -> list[dict[str, np.ndarray]]:
    n = len(columns["run"])
    edges = [0, *sorted({c % (n + 1) for c in cuts}), n]
    return [{k: v[a:b] for k, v in columns.items()} for a, b in itertools.pairwise(edges)]


def _close(got: dict, want: dict, rel: float) -> None:
    assert list(got) == list(want)
    for scheme, entry in want.items():
        assert got[scheme]["n_runs"] == entry["n_runs"]
        for metric in (m for m in entry if m != "n_runs"):
            for part, value in entry[metric].items():
                assert got[scheme][metric][part] == pytest.approx(value, rel=rel, abs=1e-300), (
                    scheme,
                    metric,
                    part,
                )


_runs = st.dictionaries(
    st.sampled_from(["reverb", "perfect", "error", "traditional"]),
    st.integers(1, 40),
    min_size=1,
    max_size=4,
)


@given(seed=st.integers(0, 2**32 - 1), runs=_runs, cuts=st.lists(st.integers(0, 200), max_size=8))
def test_chunks_equal_one_batch(seed, runs, cuts):
    columns = _table(np.random.default_rng(seed), runs)
    summary = RunningSummary()
    for chunk in _chunks(columns, cuts):
        summary.add(chunk)
    _close(summary.result(), summarize_columns(columns), rel=1e-12)


@given(seed=st.integers(0, 2**32 - 1), runs=_runs, cuts=st.lists(st.integers(0, 200), max_size=8))
def test_chunks_match_scipy(seed, runs, cuts):
    """Student t (stats.t.interval) clipped to the metric's range; Wilson (stats.binomtest)."""
    confidence = 0.9
    columns = _table(np.random.default_rng(seed), runs)
    summary = RunningSummary(confidence)
    for chunk in _chunks(columns, cuts):
        summary.add(chunk)
    got = summary.result()
    for scheme, n in runs.items():
        mine = columns["scheme"] == scheme
        assert got[scheme]["n_runs"] == n
        for metric, column in summary_metrics(FEATURES).items():
            x = columns[column][mine].astype(float)
            if metric == "success_rate":
                wilson = stats.binomtest(int(x.sum()), n).proportion_ci(confidence, "wilson")
                want = (x.mean(), wilson.low, wilson.high)
            elif n == 1 or np.ptp(x) == 0:
                want = (x.mean(), x.mean(), x.mean())
            else:
                low, high = stats.t.interval(confidence, n - 1, loc=x.mean(), scale=stats.sem(x))
                lo, hi = metric_range(metric)
                want = (x.mean(), max(low, lo), min(high, hi))
            entry = got[scheme][metric]
            assert (entry["mean"], entry["low"], entry["high"]) == pytest.approx(
                want, rel=1e-10, abs=1e-14
            ), (scheme, metric)


def test_merged_variance_is_stable_far_from_zero():
    """Values 1e9 + N(0, 1): the sum of squares minus n mean^2 would lose every digit; the
    merge of chunk moments keeps the two-pass variance."""
    x = 1e9 + np.random.default_rng(3).normal(0.0, 1.0, 1000)
    columns = _table(np.random.default_rng(4), {"reverb": 1000})
    columns["env_return"] = x
    summary = RunningSummary()
    for chunk in _chunks(columns, list(range(7, 1000, 97))):
        summary.add(chunk)
    entry = summary.result()["reverb"]["env_return"]
    half = stats.t.ppf(0.975, 999) * x.std(ddof=1) / np.sqrt(1000)
    assert entry["high"] - entry["mean"] == pytest.approx(half, rel=1e-6)


def test_runs_must_come_in_increasing_order():
    columns = _table(np.random.default_rng(5), {"reverb": 6, "error": 6})
    first, second = _chunks(columns, [6])
    summary = RunningSummary()
    summary.add(second)
    with pytest.raises(ValueError, match=r"'error'.*starts at run 0, not after run 5"):
        summary.add(first)
    summary = RunningSummary()
    summary.add(first)
    with pytest.raises(ValueError, match="increasing run order"):
        summary.add(first)  # the same runs again
    shuffled = {k: v[::-1] for k, v in columns.items()}  # any order within one chunk is fine
    _close(summarize_columns(shuffled), summarize_columns(columns), rel=1e-12)
    twice = {k: np.concatenate([v, v[:1]]) for k, v in columns.items()}
    with pytest.raises(ValueError, match="run 0 twice"):
        RunningSummary().add(twice)


def test_bad_chunks_and_arguments_are_refused():
    columns = _table(np.random.default_rng(6), {"reverb": 4})
    summary = RunningSummary()
    with pytest.raises(ValueError, match="at least one"):
        summary.result()
    summary.add(columns)
    other = {k: v for k, v in columns.items() if k != "rmse_velocity"}
    with pytest.raises(ValueError, match="differ from the first chunk's"):
        summary.add(other)
    nan = dict(columns, steps=np.array([1.0, np.nan, 2.0, 3.0]))
    with pytest.raises(ValueError, match="'steps': needs finite values"):
        RunningSummary().add(nan)
    with pytest.raises(ValueError, match="confidence"):
        RunningSummary(confidence=1.0)


def test_summarize_folder_streams_row_groups(tmp_path, monkeypatch):
    """The folder's summary comes from the tables' row groups (the runner's chunks), and
    equals the summary of all its episodes at once."""
    rng = np.random.default_rng(7)
    folder = make_fake_results(tmp_path, rng, runs=10, trajectories=False, chunk_rows=4)
    sizes = []
    add = RunningSummary.add
    monkeypatch.setattr(
        RunningSummary,
        "add",
        lambda self, chunk: (sizes.append(len(chunk["run"])), add(self, chunk)),
    )
    streamed = summarize_folder(folder)
    assert sizes == [4, 4, 2] * 5
    _close(streamed, summarize_columns(read_episodes(folder)), rel=1e-12)
