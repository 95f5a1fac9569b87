"""Per-episode metrics, their means and 95% confidence intervals (docs/design.md, 'Metrics').

The runner writes one row per run to ``episodes/<scheme>.parquet``, with the columns of
:func:`reverb_twin.stats.columns.episode_columns`. :func:`summarize_columns` turns those
columns into, per scheme, the mean and a confidence interval of every metric: a Student t
interval for the means, clipped to the metric's range (no negative watts), and a Wilson score
interval for the success rate (the t interval of a 0/1 sample collapses to a point when every
run succeeds).

:class:`RunningSummary` computes the same summary chunk by chunk, merging each chunk's count,
mean and sum of squared deviations (Chan, Golub and LeVeque's parallel algorithm), so memory
does not grow with the number of runs; :func:`summarize_folder` streams a results folder's
verified episode tables through it, one Parquet row group at a time."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import special  # not scipy.stats: the same quantiles, in a third of its import time

from reverb_twin.core.schemes import scheme_names


def summary_metrics(features: Sequence[str]) -> dict[str, str]:
    """Summary metric -> the episode column it averages (MRMSE = mean over runs of the RMSE),
    for a plant with these feature names."""
    return {
        "steps": "steps",
        "success_rate": "success",
        "goal_share": "goal_share",
        "power_sum_w": "power_sum_w",
        "energy_j": "energy_j",
        "sensors_per_qi": "sensors_per_qi",
        **{f"mrmse_{name}": f"rmse_{name}" for name in features},
        "requirement_share": "requirement_share",
        "env_return": "env_return",
        "shaped_return": "shaped_return",
    }


def features_of(columns: Iterable[str]) -> list[str]:
    """The feature names of an episode table (or summary), from its RMSE columns."""
    prefixes = ("rmse_", "mrmse_")
    return [c.split("_", 1)[1] for c in columns if c.startswith(prefixes)]


_SHARES = ("success_rate", "goal_share", "requirement_share")
_NON_NEGATIVE = ("steps", "power_sum_w", "energy_j", "sensors_per_qi")


def metric_range(metric: str) -> tuple[float, float]:
    """Where a metric can lie. The symmetric t interval of a skewed sample near 0 (e.g. the power
    of a scheme that rarely transmits) can reach below 0; it is clipped to this range."""
    if metric in _SHARES:
        return 0.0, 1.0
    if metric in _NON_NEGATIVE or metric.startswith("mrmse_"):
        return 0.0, math.inf
    return -math.inf, math.inf


def summary_columns(metrics: Iterable[str]) -> list[str]:
    """The columns of ``summary.csv`` for these summary metrics."""
    return ["scheme", "n_runs"] + [
        f"{m}_{part}" for m in metrics for part in ("mean", "low", "high")
    ]


CONFIDENCE = 0.95


def mean_ci(values: Iterable[float], confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """Sample mean and its two-sided Student t confidence interval: (mean, low, high).

    With one value, or no spread, the interval is the mean itself (mean == low == high).
    """
    x = np.asarray(list(values), dtype=np.float64)
    if x.size == 0:
        raise ValueError("mean_ci needs at least one value, got none")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"mean_ci needs finite values, got {x[~np.isfinite(x)][:5]}")
    _check_confidence(confidence)
    mean = x.mean()
    return _t_interval(float(mean), float(((x - mean) ** 2).sum()), x.size, confidence)


def metric_means(columns: Mapping[str, np.ndarray]) -> dict[str, float]:
    """The mean of every summary metric (:func:`summary_metrics`) over an episode table of one
    scheme: the means of :func:`mean_ci`, without their intervals."""
    metrics = summary_metrics(features_of(columns))
    return {metric: mean_ci(columns[column])[0] for metric, column in metrics.items()}


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence} is out of range: allowed (0, 1)")


def _t_interval(mean: float, m2: float, n: int, confidence: float) -> tuple[float, float, float]:
    """(mean, low, high) of the Student t interval of n values with this mean and sum of
    squared deviations ``m2``: mean +- t_{n-1} * sqrt(m2 / (n - 1) / n)."""
    if n == 1:
        return mean, mean, mean
    sem = math.sqrt(m2 / (n - 1)) / math.sqrt(n)
    if sem == 0.0:
        return mean, mean, mean
    half = float(special.stdtrit(n - 1, 0.5 + confidence / 2.0)) * sem  # Student t quantile
    return mean, mean - half, mean + half


def proportion_ci(
    successes: int, n: int, confidence: float = CONFIDENCE
) -> tuple[float, float, float]:
    """Share of successes and its Wilson score interval: (p, low, high).

    Unlike the normal (Wald) interval it stays inside [0, 1] and does not collapse at p = 0 or 1.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n = {n!r} is out of range: allowed integers >= 1")
    if int(successes) != successes or not 0 <= successes <= n:
        raise ValueError(f"successes = {successes!r} is out of range: allowed [0, n = {n}]")
    _check_confidence(confidence)
    p = successes / n
    z = float(special.ndtri(0.5 + confidence / 2.0))  # the standard normal quantile
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    low, high = max(0.0, centre - half), min(1.0, centre + half)
    # In exact arithmetic the bound is 0 at p = 0 and 1 at p = 1; floats leave ~1e-17 over.
    if successes == 0:
        low = 0.0
    if successes == n:
        high = 1.0
    return p, low, high


def _scheme_order(schemes: Iterable[str]) -> list[str]:
    """The registry's order (the paper's five first), then any scheme not registered here."""
    seen = list(dict.fromkeys(schemes))
    known = scheme_names()
    return [s for s in known if s in seen] + [s for s in seen if s not in known]


def summarize_columns(
    columns: Mapping[str, np.ndarray], confidence: float = CONFIDENCE
) -> dict[str, dict[str, Any]]:
    """Per scheme: ``n_runs`` and, per metric of :func:`summary_metrics`, mean/low/high, from
    episode columns (arrays of equal length, one entry per run).

    A (scheme, run) pair that appears twice is an error: it would weigh that run double.
    """
    summary = RunningSummary(confidence)
    summary.add(columns)
    return summary.result()


@dataclass
class _Moments:
    """One scheme's running tallies: run count, successes, and per averaged metric the mean
    and the sum of squared deviations from it (M2); ``last_run`` is the highest run seen."""

    n: int
    successes: int
    mean: np.ndarray
    m2: np.ndarray
    last_run: int

    def merge(self, other: _Moments) -> None:
        """Absorb ``other`` (Chan et al.): with d = mean_b - mean_a and n = n_a + n_b,
        mean = mean_a + d n_b / n and M2 = M2_a + M2_b + d^2 n_a n_b / n."""
        n = self.n + other.n
        delta = other.mean - self.mean
        self.mean = self.mean + delta * (other.n / n)
        self.m2 = self.m2 + other.m2 + delta**2 * (self.n * other.n / n)
        self.n, self.successes = n, self.successes + other.successes
        self.last_run = other.last_run


class RunningSummary:
    """:func:`summarize_columns` over chunks of episode columns, in memory independent of the
    number of runs.

    >>> summary = RunningSummary()  # doctest: +SKIP
    >>> for chunk in chunks:  # one or more schemes each, every scheme in run order
    ...     summary.add(chunk)
    >>> summary.result()  # the structure of summarize_columns

    Instead of holding every run id to catch duplicates, each scheme's runs must come in
    increasing order across chunks (any order, each run once, within a chunk).
    """

    def __init__(self, confidence: float = CONFIDENCE) -> None:
        _check_confidence(confidence)
        self.confidence = confidence
        self._metrics: dict[str, str] | None = None
        self._schemes: dict[str, _Moments] = {}

    def add(self, columns: Mapping[str, np.ndarray]) -> None:
        """Tally one chunk of episode columns (the columns of the first chunk, every time)."""
        metrics = summary_metrics(features_of(columns))
        if self._metrics is None:
            self._metrics = metrics
        elif metrics != self._metrics:
            raise ValueError(
                f"a chunk's metrics {list(metrics)} differ from the first chunk's "
                f"{list(self._metrics)}"
            )
        missing = [c for c in ["scheme", "run", *metrics.values()] if c not in columns]
        if missing:
            raise ValueError(f"episode rows lack the columns {missing}")
        scheme_of = np.asarray(columns["scheme"]).astype(str)
        for scheme in dict.fromkeys(scheme_of.tolist()):
            moments = self._moments(scheme, columns, scheme_of == scheme)
            if scheme in self._schemes:
                self._schemes[scheme].merge(moments)
            else:
                self._schemes[scheme] = moments

    def _moments(
        self, scheme: str, columns: Mapping[str, np.ndarray], mine: np.ndarray
    ) -> _Moments:
        """The chunk's tallies of one scheme, checked: runs in order, finite numbers."""
        runs = np.asarray(columns["run"])[mine].astype(np.int64)
        unique, counts = np.unique(runs, return_counts=True)
        if (counts > 1).any():
            raise ValueError(
                f"episode rows hold scheme {scheme!r} run {int(unique[counts > 1][0])} twice"
            )
        before = self._schemes.get(scheme)
        if before is not None and unique[0] <= before.last_run:
            raise ValueError(
                f"scheme {scheme!r}: a chunk starts at run {int(unique[0])}, not after run "
                f"{before.last_run}: each scheme's chunks must come in increasing run order"
            )
        averaged = self._averaged()
        values = np.empty((runs.size, len(averaged)))
        for k, column in enumerate(averaged.values()):
            values[:, k] = _floats(scheme, column, np.asarray(columns[column])[mine])
            if not np.isfinite(values[:, k]).all():
                raise ValueError(f"scheme {scheme!r}, column {column!r}: needs finite values")
        success = _floats(scheme, "success", np.asarray(columns["success"])[mine])
        if not np.isin(success, (0.0, 1.0)).all():
            raise ValueError(f"scheme {scheme!r}: success must be 0 or 1")
        mean = values.mean(axis=0)
        return _Moments(
            n=runs.size,
            successes=int(success.sum()),
            mean=mean,
            m2=((values - mean) ** 2).sum(axis=0),
            last_run=int(unique[-1]),
        )

    def _averaged(self) -> dict[str, str]:
        """The metrics with a t interval (all but the success rate) -> their columns."""
        assert self._metrics is not None
        return {m: c for m, c in self._metrics.items() if m != "success_rate"}

    def result(self) -> dict[str, dict[str, Any]]:
        """Per scheme (the registry's order): ``n_runs`` and per metric mean/low/high."""
        if not self._schemes or self._metrics is None:
            raise ValueError("summarize needs at least one episode row, got none")
        index = {metric: k for k, metric in enumerate(self._averaged())}
        summary: dict[str, dict[str, Any]] = {}
        for scheme in _scheme_order(self._schemes):
            tally = self._schemes[scheme]
            entry: dict[str, Any] = {"n_runs": tally.n}
            for metric in self._metrics:
                if metric == "success_rate":
                    p, low, high = proportion_ci(tally.successes, tally.n, self.confidence)
                else:
                    k = index[metric]
                    p, low, high = _t_interval(
                        float(tally.mean[k]), float(tally.m2[k]), tally.n, self.confidence
                    )
                    lo, hi = metric_range(metric)
                    low, high = max(low, lo), min(high, hi)
                entry[metric] = {"mean": p, "low": low, "high": high}
            summary[scheme] = entry
        return summary


def _floats(scheme: str, column: str, values: np.ndarray) -> np.ndarray:
    try:
        return values.astype(np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"scheme {scheme!r}, column {column!r}: {err}") from None


def summary_rows(summary: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Flatten a summary (:func:`summarize_columns`) into one CSV row per scheme
    (:func:`summary_columns`)."""
    out = []
    for scheme, entry in summary.items():
        row: dict[str, Any] = {"scheme": scheme, "n_runs": entry["n_runs"]}
        for metric in (m for m in entry if m != "n_runs"):
            for part in ("mean", "low", "high"):
                row[f"{metric}_{part}"] = entry[metric][part]
        out.append(row)
    return out
