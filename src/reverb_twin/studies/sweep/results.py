"""A sweep's tables in Parquet, long format: one file per point, then all points combined.

``points/<id>.parquet`` and ``episodes.parquet`` hold one row per (point, scheme, training
seed, run), with the columns of :func:`episode_table_columns`; ``summary.parquet`` one row per
(point, scheme, metric) with the mean, the 95% CI and the episodes pooled over the training
seeds (:func:`summary_table_columns`). Rows are sorted by point, then the spec's scheme order,
seed and run, so the combined files depend only on the point files, never on the order in which
tasks finished.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.storage import sha256_file
from reverb_twin.results.tables import TableWriter, read_table, write_table
from reverb_twin.stats.columns import episode_columns, shadow_columns, shadows_of
from reverb_twin.stats.metrics import features_of, mean_ci, summarize_columns

POINTS = "points"
EPISODES_FILE = "episodes.parquet"
SUMMARY_FILE = "summary.parquet"

_RUN_COLUMNS = 3
"""``episode_columns`` starts with scheme, run and seed (Monte Carlo's base seed); the metrics
follow."""


def metric_columns(features: Sequence[str], shadow: Sequence[str] = ()) -> list[str]:
    """The per-episode metrics: success, goal_share, ..., rmse_<feature>, ..., shaped_return,
    then the optimality-gap columns of the ``shadow`` schedulers (accumulator.shadow_columns)."""
    return episode_columns(features, shadow)[_RUN_COLUMNS:]


def episode_table_columns(
    fields: Sequence[str], features: Sequence[str], shadow: Sequence[str] = ()
) -> list[str]:
    """The columns of a point file and of ``episodes.parquet``, in order."""
    metrics = metric_columns(features, shadow)
    return ["point", *fields, "scheme", "seed", "run", "eval_seed", *metrics]


def summary_table_columns(fields: Sequence[str]) -> list[str]:
    """The columns of ``summary.parquet``, in order."""
    return ["point", *fields, "scheme", "metric", "mean", "low", "high", "n"]


def point_path(folder: Path, point: int) -> Path:
    """Where a finished point's episode table lives."""
    return folder / POINTS / f"{point}.parquet"


def point_table(
    point: int,
    fields: Mapping[str, np.ndarray],
    parts: Sequence[tuple[int, Mapping[str, np.ndarray]]],
    features: Sequence[str],
    shadow: Sequence[str] = (),
) -> dict[str, np.ndarray]:
    """One point's episode table from its evaluations, ``(training seed, episode columns)`` in
    row order; ``fields`` holds each swept field's value per point id."""
    rows = sum(len(columns["run"]) for _, columns in parts)

    def joined(name: str) -> np.ndarray:
        return np.concatenate([columns[name] for _, columns in parts])

    table = {"point": np.full(rows, point, dtype=np.int64)}
    table |= {name: np.repeat(values[point : point + 1], rows) for name, values in fields.items()}
    table["scheme"] = joined("scheme")
    table["seed"] = np.concatenate([np.full(len(c["run"]), s, np.int64) for s, c in parts])
    table["run"] = joined("run")
    table["eval_seed"] = joined("seed")  # Monte Carlo's base seed
    table |= {name: joined(name) for name in metric_columns(features, shadow)}
    return table


def write_point(folder: Path, point: int, table: Mapping[str, np.ndarray]) -> dict[str, object]:
    """Write a finished point's file atomically; returns its manifest record."""
    path = write_table(point_path(folder, point), table)
    return {
        "file": path.relative_to(folder).as_posix(),
        "sha256": sha256_file(path),
        "rows": len(table["point"]),
    }


def check_point(
    folder: Path, record: Mapping[str, object], columns: Sequence[str], rows: int
) -> str | None:
    """What is wrong with a recorded point file, or None when it is the one written, with
    ``rows`` rows and these ``columns``."""
    path = folder / str(record.get("file"))
    if not path.is_file():
        return f"{path} is missing"
    if sha256_file(path) != record.get("sha256"):
        return f"{path} has changed since it was written (sha256 differs)"
    try:
        table = read_table(path)
    except ResultsDamagedError as err:
        return str(err)
    if list(table) != list(columns):
        return f"{path} has the columns {list(table)}, expected {list(columns)}"
    if len(table["point"]) != rows or record.get("rows") != rows:
        return f"{path} holds {len(table['point'])} rows, expected {rows}"
    return None


def point_summary(
    table: Mapping[str, np.ndarray], fields: Sequence[str], schemes: Sequence[str]
) -> dict[str, np.ndarray]:
    """The summary rows of one point's episode table: per scheme (in ``schemes`` order) and
    metric (``metrics.summary_metrics``), the mean, its 95% CI and n.

    The episodes of every training seed are pooled: each (seed, run) is one sample.
    """
    metrics = metric_columns(features_of(table))
    pooled = {"scheme": table["scheme"], "run": np.arange(len(table["scheme"]))}
    summary = summarize_columns(pooled | {name: table[name] for name in metrics})
    for name in shadow_columns(shadows_of(table)):  # the optimality gap, as plain means
        for scheme in schemes:
            values = table[name][table["scheme"] == scheme]
            mean, low, high = mean_ci(values.astype(np.float64))
            summary[scheme][name] = {"mean": mean, "low": low, "high": high}
    rows: dict[str, list] = {name: [] for name in summary_table_columns(fields)}
    for scheme in schemes:
        entry = summary[scheme]
        for metric, stats in entry.items():
            if metric == "n_runs":
                continue
            rows["scheme"].append(scheme)
            rows["metric"].append(metric)
            for part in ("mean", "low", "high"):
                rows[part].append(stats[part])
            rows["n"].append(entry["n_runs"])
    count = len(rows["metric"])
    out = {"point": np.repeat(table["point"][:1], count)}
    out |= {name: np.repeat(table[name][:1], count) for name in fields}
    out |= {
        "scheme": np.array(rows["scheme"], dtype=str),
        "metric": np.array(rows["metric"], dtype=str),
        **{part: np.array(rows[part], dtype=np.float64) for part in ("mean", "low", "high")},
        "n": np.array(rows["n"], dtype=np.int64),
    }
    return out


def combine(
    folder: Path, points: Sequence[int], fields: Sequence[str], schemes: Sequence[str]
) -> tuple[Path, Path]:
    """Write ``episodes.parquet`` (one row group per point, streamed: memory holds one point)
    and ``summary.parquet`` from the point files, in point order; returns their paths."""
    parts = []
    with TableWriter(folder / EPISODES_FILE) as writer:
        for point in points:
            table = read_table(point_path(folder, point))
            writer.write(table)
            parts.append(point_summary(table, fields, schemes))
    summary = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    return folder / EPISODES_FILE, write_table(folder / SUMMARY_FILE, summary)
