"""Per-episode metrics, their means and 95% confidence intervals (DESIGN.md, 'Metrics').

The runner writes one row per (scheme, run) to ``episodes.csv`` with :data:`EPISODE_COLUMNS`.
:func:`summarize` turns those rows into, per scheme, the mean and a confidence interval of every
metric: a Student t interval for the means, clipped to the metric's range (no negative
watts), and a Wilson score interval for the success rate (the t interval of a 0/1 sample
collapses to a point when every run succeeds).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from reverb_twin.config import SCHEMES
from reverb_twin.experiments.storage import (
    EPISODES,
    atomic_write_text,
    read_csv,
    write_csv,
)

EPISODE_COLUMNS: list[str] = [
    "scheme",
    "run",
    "seed",
    "success",
    "steps",
    "power_sum_w",
    "energy_j",
    "sensors_per_qi",
    "rmse_position",
    "rmse_velocity",
    "requirement_share",
    "env_return",
    "shaped_return",
]
"""The columns of ``episodes.csv``, in order (the contract with the Monte Carlo runner)."""

SUMMARY_METRICS: dict[str, str] = {
    "steps": "steps",
    "success_rate": "success",
    "power_sum_w": "power_sum_w",
    "energy_j": "energy_j",
    "sensors_per_qi": "sensors_per_qi",
    "mrmse_position": "rmse_position",
    "mrmse_velocity": "rmse_velocity",
    "requirement_share": "requirement_share",
    "env_return": "env_return",
    "shaped_return": "shaped_return",
}
"""Summary metric -> the episode column it averages (MRMSE = mean over runs of the RMSE)."""

METRIC_RANGES: dict[str, tuple[float, float]] = {
    "steps": (0.0, math.inf),
    "success_rate": (0.0, 1.0),
    "power_sum_w": (0.0, math.inf),
    "energy_j": (0.0, math.inf),
    "sensors_per_qi": (0.0, math.inf),
    "mrmse_position": (0.0, math.inf),
    "mrmse_velocity": (0.0, math.inf),
    "requirement_share": (0.0, 1.0),
}
"""Where a metric can lie. The symmetric t interval of a skewed sample near 0 (e.g. the power
of a scheme that rarely transmits) can reach below 0; it is clipped to this range."""

SUMMARY_JSON = "summary.json"
SUMMARY_CSV = "summary.csv"
SUMMARY_COLUMNS: list[str] = ["scheme", "n_runs"] + [
    f"{metric}_{part}" for metric in SUMMARY_METRICS for part in ("mean", "low", "high")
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
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence} is out of range: allowed (0, 1)")
    mean = float(x.mean())
    if x.size == 1:
        return mean, mean, mean
    sem = float(x.std(ddof=1)) / math.sqrt(x.size)
    if sem == 0.0:
        return mean, mean, mean
    half = float(stats.t.ppf(0.5 + confidence / 2.0, df=x.size - 1)) * sem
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
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence} is out of range: allowed (0, 1)")
    p = successes / n
    z = float(stats.norm.ppf(0.5 + confidence / 2.0))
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
    """The paper's order first (REVERB, Perfect, Cost, Error, Traditional), then the rest."""
    seen = list(dict.fromkeys(schemes))
    return [s for s in SCHEMES if s in seen] + [s for s in seen if s not in SCHEMES]


def summarize(
    rows: Iterable[Mapping[str, Any]], confidence: float = CONFIDENCE
) -> dict[str, dict[str, Any]]:
    """Per scheme: ``n_runs`` and, per metric of :data:`SUMMARY_METRICS`, mean/low/high.

    ``rows`` are episode rows (as from ``episodes.csv``; numbers may still be strings).
    A (scheme, run) pair that appears twice is an error: it would weigh that run double.
    """
    rows = list(rows)
    if not rows:
        raise ValueError("summarize needs at least one episode row, got none")
    needed = ["scheme", "run", *SUMMARY_METRICS.values()]
    missing = [c for c in needed if c not in rows[0]]
    if missing:
        raise ValueError(f"episode rows lack the columns {missing}; expected {EPISODE_COLUMNS}")
    by_scheme: dict[str, list[Mapping[str, Any]]] = {}
    seen: set[tuple[str, int]] = set()
    for row in rows:
        key = (str(row["scheme"]), int(row["run"]))
        if key in seen:
            raise ValueError(f"episode rows hold scheme {key[0]!r} run {key[1]} twice")
        seen.add(key)
        by_scheme.setdefault(key[0], []).append(row)

    summary: dict[str, dict[str, Any]] = {}
    for scheme in _scheme_order(by_scheme):
        group = by_scheme[scheme]
        entry: dict[str, Any] = {"n_runs": len(group)}
        for metric, column in SUMMARY_METRICS.items():
            try:
                values = [float(r[column]) for r in group]
            except (TypeError, ValueError) as err:
                raise ValueError(f"scheme {scheme!r}, column {column!r}: {err}") from None
            if metric == "success_rate":
                if any(v not in (0.0, 1.0) for v in values):
                    raise ValueError(f"scheme {scheme!r}: success must be 0 or 1")
                p, low, high = proportion_ci(int(sum(values)), len(values), confidence)
            else:
                try:
                    p, low, high = mean_ci(values, confidence)
                except ValueError as err:
                    raise ValueError(f"scheme {scheme!r}, column {column!r}: {err}") from None
                lo, hi = METRIC_RANGES.get(metric, (-math.inf, math.inf))
                low, high = max(low, lo), min(high, hi)
            entry[metric] = {"mean": p, "low": low, "high": high}
        summary[scheme] = entry
    return summary


def summary_rows(summary: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Flatten :func:`summarize`'s output into one CSV row per scheme (:data:`SUMMARY_COLUMNS`)."""
    out = []
    for scheme, entry in summary.items():
        row: dict[str, Any] = {"scheme": scheme, "n_runs": entry["n_runs"]}
        for metric in SUMMARY_METRICS:
            for part in ("mean", "low", "high"):
                row[f"{metric}_{part}"] = entry[metric][part]
        out.append(row)
    return out


def read_episodes(folder: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of ``folder/episodes.csv``, numbers parsed."""
    path = Path(folder) / EPISODES
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: no episodes have been recorded yet")
    rows = read_csv(path)
    if rows and list(rows[0]) != EPISODE_COLUMNS:
        raise ValueError(f"{path} has columns {list(rows[0])}, expected {EPISODE_COLUMNS}")
    return rows


def write_summary(
    folder: str | os.PathLike[str],
    rows: Sequence[Mapping[str, Any]] | None = None,
    confidence: float = CONFIDENCE,
) -> dict[str, dict[str, Any]]:
    """Summarize episode ``rows`` (default: ``folder/episodes.csv``) into ``summary.csv`` and
    ``summary.json``, both written atomically; returns the summary."""
    folder = Path(folder)
    if rows is None:
        rows = read_episodes(folder)
    summary = summarize(rows, confidence)
    write_csv(folder / SUMMARY_CSV, summary_rows(summary), SUMMARY_COLUMNS)
    document = {
        "confidence": confidence,
        "intervals": "Student t for means, clipped to the metric's range; Wilson score for "
        "success_rate",
        "schemes": summary,
    }
    atomic_write_text(folder / SUMMARY_JSON, json.dumps(document, indent=2, allow_nan=False) + "\n")
    return summary


def read_summary(folder: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """The per-scheme summary from ``folder/summary.json``."""
    path = Path(folder) / SUMMARY_JSON
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: run write_summary({str(folder)!r}) first")
    return json.loads(path.read_text(encoding="utf-8"))["schemes"]
