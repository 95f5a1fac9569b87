"""Figures across training seeds: the interquartile mean (IQM) and its stratified bootstrap
confidence interval, as rliable computes them (Agarwal et al., "Deep Reinforcement Learning at
the Edge of the Statistical Precipice", NeurIPS 2021; ``rliable.library.get_interval_estimates``
with ``metrics.aggregate_iqm``, method ``percentile``, without task bootstrap).

Scores are an array (S, T): one row per training seed (rliable's "runs"), one column per task;
``reproduce`` has one task, a scheme's per-seed mean of a metric. With ``x`` all S*T scores,

    IQM = mean(x_(k+1), ..., x_(n-k)),   k = floor(n / 4)   (scipy.stats.trim_mean(x, 0.25)),

the mean of the middle half of the sorted scores (a quarter, rounded down, cut from each end).
The stratified bootstrap draws ``reps`` resamples, each resampling the seeds with replacement
within each task independently (score[i_st, t] with i_st uniform on 0..S-1), takes the IQM of
each, and gives the percentile interval: the (1 - c)/2 and (1 + c)/2 quantiles of those IQMs
(numpy's linear interpolation). With one seed the interval is the point itself.

Randomness comes from an explicit Generator; the default is seeded with :data:`DEFAULT_SEED`,
so the same scores give the same interval (the report is reproducible).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_SEED = 20211206
"""The default bootstrap Generator's seed (rliable's paper date): a fixed report."""
DEFAULT_REPS = 50_000
"""Bootstrap resamples, rliable's default."""
CONFIDENCE = 0.95
TRIM = 0.25
"""The share cut from each end for the IQM."""


@dataclass(frozen=True)
class Interval:
    """A point estimate with its confidence interval: ``point``, ``low``, ``high``."""

    point: float
    low: float
    high: float

    def contains(self, value: float) -> bool:
        """Whether ``value`` lies within [low, high]."""
        return self.low <= value <= self.high

    def to_json(self) -> dict[str, float]:
        """The interval as ``{mean, low, high}``."""
        return {"mean": self.point, "low": self.low, "high": self.high}


def _scores(scores: np.ndarray) -> np.ndarray:
    """``scores`` as a float array (S, T) (a vector is one task), checked finite and non-empty."""
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be an array (seeds, tasks) with a score, got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError("scores must be finite numbers")
    return x


def iqm(scores: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """The interquartile mean of ``scores`` (all of them, or along ``axis``), computed as
    ``scipy.stats.trim_mean(., 0.25)`` does (partition, then the mean of the middle), which
    costs a scipy.stats import (a second on a busy machine) that a report need not pay."""
    x = np.asarray(scores, dtype=np.float64)
    if axis is None:
        x, axis = x.ravel(), 0
    n = x.shape[axis]
    cut = int(TRIM * n)
    middle = np.partition(x, (cut, n - cut - 1), axis)  # entries cut..n-cut-1 in sorted place
    return np.mean(np.take(middle, np.arange(cut, n - cut), axis=axis), axis=axis)


def stratified_resample_indices(
    seeds: int, tasks: int, reps: int, rng: np.random.Generator
) -> np.ndarray:
    """Seed indices (reps, seeds, tasks), uniform on 0..seeds-1: resample r takes score
    [idx[r, s, t], t] for its s-th seed of task t (rliable's ``StratifiedBootstrap``)."""
    return rng.integers(0, seeds, size=(reps, seeds, tasks))


def iqm_interval(
    scores: np.ndarray,
    confidence: float = CONFIDENCE,
    reps: int = DEFAULT_REPS,
    rng: np.random.Generator | None = None,
) -> Interval:
    """The IQM of ``scores`` (S, T) with its stratified bootstrap percentile interval (module
    doc); ``rng`` defaults to a Generator seeded with :data:`DEFAULT_SEED`."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence} is out of range: allowed (0, 1)")
    if isinstance(reps, bool) or int(reps) != reps or reps < 1:
        raise ValueError(f"reps = {reps!r} is out of range: allowed integers >= 1")
    x = _scores(scores)
    point = float(iqm(x))
    seeds, tasks = x.shape
    if seeds == 1:
        return Interval(point, point, point)
    rng = np.random.default_rng(DEFAULT_SEED) if rng is None else rng
    idx = stratified_resample_indices(seeds, tasks, int(reps), rng)
    resampled = x[idx, np.arange(tasks)]  # (reps, S, T)
    boot = iqm(resampled.reshape(int(reps), -1), axis=1)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(boot, [tail, 100.0 - tail])
    return Interval(point, float(low), float(high))
