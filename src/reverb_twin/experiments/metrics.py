"""Per-episode metrics, their means and 95% confidence intervals (DESIGN.md, 'Metrics').

The runner writes one row per run to ``episodes/<scheme>.csv``, with the columns of
:func:`reverb_twin.experiments.accumulator.episode_columns`.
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

from reverb_twin.experiments.accumulator import episode_columns
from reverb_twin.experiments.storage import (
    EPISODES,
    ResultsDamagedError,
    SchemeRecord,
    atomic_write_text,
    read_columns_csv,
    read_manifest,
    scheme_records,
    verify_files,
    write_csv,
)
from reverb_twin.schemes import scheme_names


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


SUMMARY_JSON = "summary.json"
SUMMARY_CSV = "summary.csv"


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
    """The registry's order (the paper's five first), then any scheme not registered here."""
    seen = list(dict.fromkeys(schemes))
    known = scheme_names()
    return [s for s in known if s in seen] + [s for s in seen if s not in known]


def summarize(
    rows: Iterable[Mapping[str, Any]], confidence: float = CONFIDENCE
) -> dict[str, dict[str, Any]]:
    """Per scheme: ``n_runs`` and, per metric of :func:`summary_metrics`, mean/low/high.

    ``rows`` are episode rows (dicts; numbers may still be strings). See
    :func:`summarize_columns` for the same on columns.
    """
    rows = list(rows)
    if not rows:
        raise ValueError("summarize needs at least one episode row, got none")
    needed = ["scheme", "run", *summary_metrics(features_of(rows[0])).values()]
    missing = [c for c in needed if c not in rows[0]]
    if missing:
        raise ValueError(f"episode rows lack the columns {missing}")
    columns = {c: np.array([r.get(c) for r in rows], dtype=object) for c in needed}
    columns["scheme"] = columns["scheme"].astype(str)
    return summarize_columns(columns, confidence)


def summarize_columns(
    columns: Mapping[str, np.ndarray], confidence: float = CONFIDENCE
) -> dict[str, dict[str, Any]]:
    """:func:`summarize` on episode columns (arrays of equal length, one entry per run).

    A (scheme, run) pair that appears twice is an error: it would weigh that run double.
    """
    metrics = summary_metrics(features_of(columns))
    needed = ["scheme", "run", *metrics.values()]
    missing = [c for c in needed if c not in columns]
    if missing:
        raise ValueError(f"episode rows lack the columns {missing}")
    scheme_of = np.asarray(columns["scheme"]).astype(str)
    if scheme_of.size == 0:
        raise ValueError("summarize needs at least one episode row, got none")
    summary: dict[str, dict[str, Any]] = {}
    for scheme in _scheme_order(dict.fromkeys(scheme_of.tolist())):
        mine = scheme_of == scheme
        runs = np.asarray(columns["run"])[mine].astype(np.int64)
        unique, counts = np.unique(runs, return_counts=True)
        if (counts > 1).any():
            raise ValueError(
                f"episode rows hold scheme {scheme!r} run {int(unique[counts > 1][0])} twice"
            )
        entry: dict[str, Any] = {"n_runs": int(mine.sum())}
        for metric, column in metrics.items():
            try:
                values = np.asarray(columns[column])[mine].astype(np.float64)
            except (TypeError, ValueError) as err:
                raise ValueError(f"scheme {scheme!r}, column {column!r}: {err}") from None
            if metric == "success_rate":
                if not np.isin(values, (0.0, 1.0)).all():
                    raise ValueError(f"scheme {scheme!r}: success must be 0 or 1")
                p, low, high = proportion_ci(int(values.sum()), values.size, confidence)
            else:
                try:
                    p, low, high = mean_ci(values, confidence)
                except ValueError as err:
                    raise ValueError(f"scheme {scheme!r}, column {column!r}: {err}") from None
                lo, hi = metric_range(metric)
                low, high = max(low, lo), min(high, hi)
            entry[metric] = {"mean": p, "low": low, "high": high}
        summary[scheme] = entry
    return summary


def summary_rows(summary: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Flatten :func:`summarize`'s output into one CSV row per scheme (:func:`summary_columns`)."""
    out = []
    for scheme, entry in summary.items():
        row: dict[str, Any] = {"scheme": scheme, "n_runs": entry["n_runs"]}
        for metric in (m for m in entry if m != "n_runs"):
            for part in ("mean", "low", "high"):
                row[f"{metric}_{part}"] = entry[metric][part]
        out.append(row)
    return out


def episodes_path(folder: str | os.PathLike[str], scheme: str) -> Path:
    """Where a scheme's episode table lives: ``episodes/<scheme>.csv``."""
    return Path(folder) / EPISODES / f"{scheme}.csv"


def load_scheme_episodes(
    folder: str | os.PathLike[str], scheme: str, record: SchemeRecord
) -> dict[str, np.ndarray]:
    """A finished scheme's episode columns, once they are proven complete.

    Its files must be those written (sha256), and its episode table must hold one row per run
    of ``record.run_range``, with the expected columns and finite numbers. Anything else is a
    :class:`ResultsDamagedError` naming the file and what is wrong.
    """
    path = episodes_path(folder, scheme)
    if path.relative_to(Path(folder)).as_posix() not in record.files:
        raise ResultsDamagedError(f"the manifest records no checksum of {path}")
    problems = verify_files(folder, record)
    if problems:
        raise ResultsDamagedError(problems[0])
    columns = read_columns_csv(path)
    expected = episode_columns(features_of(columns))
    if list(columns) != expected:
        raise ResultsDamagedError(f"{path} has columns {list(columns)}, expected {expected}")
    first, stop = record.run_range
    runs = columns["run"]
    if runs.dtype.kind != "i" or not np.array_equal(runs, np.arange(first, stop)):
        raise ResultsDamagedError(
            f"{path} holds {runs.size} rows, not one per run {first}..{stop - 1}"
        )
    if not (columns["scheme"].astype(str) == scheme).all():
        raise ResultsDamagedError(f"{path} holds rows of another scheme than {scheme!r}")
    for column in expected[3:]:
        values = columns[column]
        if values.dtype.kind not in "if" or not np.isfinite(values).all():
            raise ResultsDamagedError(
                f"{path}, column {column!r}: not all values are finite numbers"
            )
    return columns


def check_scheme_results(
    folder: str | os.PathLike[str], scheme: str, record: SchemeRecord
) -> str | None:
    """What is wrong with a finished scheme's results, or None when they are proven complete."""
    try:
        load_scheme_episodes(folder, scheme, record)
    except ResultsDamagedError as err:
        return str(err)
    return None


def read_episodes(folder: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """The episode columns of every finished scheme, verified, in the order they finished.

    Raises :class:`ResultsDamagedError` naming the file and what is wrong when a scheme's
    results are not proven complete (see :func:`load_scheme_episodes`).
    """
    records = scheme_records(read_manifest(folder))
    if not records:
        raise FileNotFoundError(f"{folder}: no scheme has finished, so no episodes are recorded")
    parts = []
    for scheme, record in records.items():
        try:
            parts.append(load_scheme_episodes(folder, scheme, record))
        except ResultsDamagedError as err:
            raise ResultsDamagedError(
                f"{err}; `reverb-twin reproduce --resume` reruns {scheme!r}"
            ) from None
    return {c: np.concatenate([p[c] for p in parts]) for c in parts[0]}


def write_summary(
    folder: str | os.PathLike[str],
    columns: Mapping[str, np.ndarray] | None = None,
    confidence: float = CONFIDENCE,
) -> dict[str, dict[str, Any]]:
    """Summarize the episode ``columns`` (default: the folder's verified episodes) into
    ``summary.csv`` and ``summary.json``, both written atomically; returns the summary."""
    folder = Path(folder)
    if columns is None:
        columns = read_episodes(folder)
    summary = summarize_columns(columns, confidence)
    metrics = [m for m in next(iter(summary.values())) if m != "n_runs"]
    write_csv(folder / SUMMARY_CSV, summary_rows(summary), summary_columns(metrics))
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
