"""The across-seed IQM and its stratified bootstrap CI, against a literal loop reference and
scipy.stats.bootstrap."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from reverb_twin.stats.aggregate import (
    DEFAULT_SEED,
    iqm,
    iqm_interval,
    stratified_resample_indices,
)


def _reference_iqm(values: list[float]) -> float:
    """A quarter (rounded down) cut from each end of the sorted values, then the plain mean."""
    ordered = sorted(values)
    cut = math.floor(0.25 * len(ordered))
    kept = ordered[cut : len(ordered) - cut]
    return sum(kept) / len(kept)


def _reference_percentile(values: list[float], q: float) -> float:
    """numpy's default (linear) percentile, by hand."""
    ordered = sorted(values)
    where = q / 100.0 * (len(ordered) - 1)
    below = math.floor(where)
    above = min(below + 1, len(ordered) - 1)
    return ordered[below] + (where - below) * (ordered[above] - ordered[below])


def _reference_interval(scores: np.ndarray, idx: np.ndarray, confidence: float):
    """Resample r holds, for every task t and seed slot s, the score of seed idx[r, s, t] on
    task t (seeds resampled within each task); the interval is the percentile one."""
    seeds, tasks = scores.shape
    boot = []
    for r in range(idx.shape[0]):
        resample = [float(scores[idx[r, s, t], t]) for s in range(seeds) for t in range(tasks)]
        boot.append(_reference_iqm(resample))
    tail = 50.0 * (1.0 - confidence)
    point = _reference_iqm([float(v) for v in scores.ravel()])
    return point, _reference_percentile(boot, tail), _reference_percentile(boot, 100.0 - tail)


@pytest.mark.parametrize("n", [1, 3, 4, 5, 8, 10, 13])
def test_iqm_is_the_mean_of_the_middle_half(n):
    values = np.random.default_rng(n).normal(size=n) * 10.0
    assert iqm(values) == pytest.approx(_reference_iqm(values.tolist()), rel=1e-12)


def test_iqm_of_five_seeds_drops_the_best_and_the_worst():
    assert iqm([100.0, 1.0, 2.0, 3.0, -50.0]) == pytest.approx(2.0)


@pytest.mark.parametrize(("seeds", "tasks"), [(5, 1), (4, 3), (10, 2)])
def test_interval_matches_the_literal_reference_on_the_same_draws(seeds, tasks):
    rng = np.random.default_rng(seeds * 100 + tasks)
    scores = rng.gamma(2.0, 30.0, size=(seeds, tasks))
    reps = 400
    got = iqm_interval(scores, reps=reps, rng=np.random.default_rng(7))
    idx = stratified_resample_indices(seeds, tasks, reps, np.random.default_rng(7))
    point, low, high = _reference_interval(scores, idx, 0.95)
    assert got.point == pytest.approx(point, rel=1e-12)
    assert got.low == pytest.approx(low, rel=1e-12)
    assert got.high == pytest.approx(high, rel=1e-12)


def test_resampling_is_stratified_by_task():
    # Task 1's scores are 1000 above task 0's: a resample that mixed tasks would show it.
    idx = stratified_resample_indices(6, 2, 2000, np.random.default_rng(0))
    scores = np.stack([np.arange(6.0), 1000.0 + np.arange(6.0)], axis=1)
    resampled = scores[idx, np.arange(2)]
    assert (resampled[:, :, 0] < 6).all() and (resampled[:, :, 1] >= 1000).all()
    assert set(np.unique(idx)) == set(range(6))


def test_one_task_agrees_with_scipy_bootstrap_percentile():
    # With one task the stratified bootstrap is the ordinary one over seeds.
    scores = np.array([81.5, 74.1, 70.2, 85.7, 83.4, 88.5, 79.0, 77.7])
    ours = iqm_interval(scores, reps=50_000, rng=np.random.default_rng(1))
    theirs = stats.bootstrap(
        (scores,),
        lambda x, axis: stats.trim_mean(x, 0.25, axis=axis),
        n_resamples=50_000,
        method="percentile",
        random_state=np.random.default_rng(2),
    ).confidence_interval
    assert ours.point == pytest.approx(_reference_iqm(scores.tolist()))
    assert ours.low == pytest.approx(theirs.low, abs=0.4)
    assert ours.high == pytest.approx(theirs.high, abs=0.4)


def test_default_generator_is_fixed_and_one_seed_has_no_spread():
    scores = np.array([[3.0], [9.0], [4.0], [1.0], [5.0]])
    first, again = iqm_interval(scores, reps=1000), iqm_interval(scores, reps=1000)
    assert first == again
    assert first == iqm_interval(scores, reps=1000, rng=np.random.default_rng(DEFAULT_SEED))
    assert first.low <= first.point <= first.high and first.low < first.high
    assert iqm_interval([[42.0]]).to_json() == {"mean": 42.0, "low": 42.0, "high": 42.0}


@pytest.mark.parametrize(
    ("scores", "kwargs", "message"),
    [
        ([], {}, "scores must be an array"),
        ([[1.0, np.nan]], {}, "finite"),
        ([1.0, 2.0], {"confidence": 1.0}, r"confidence = 1.0 is out of range"),
        ([1.0, 2.0], {"reps": 0}, r"reps = 0 is out of range"),
    ],
)
def test_bad_input_is_a_one_line_error(scores, kwargs, message):
    with pytest.raises(ValueError, match=message):
        iqm_interval(scores, **kwargs)


@pytest.mark.parametrize("shape, axis", [((5, 1), None), ((7, 3), 0), ((4, 9), 1), ((13,), None)])
def test_iqm_is_scipys_trim_mean_to_the_bit(shape, axis):
    x = np.random.default_rng(len(shape) + (axis or 0)).normal(size=shape)
    np.testing.assert_array_equal(iqm(x, axis), stats.trim_mean(x, 0.25, axis=axis))
