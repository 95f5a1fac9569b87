"""A sweep's tables in Parquet, long format: one file per point, then all points combined.

The format, and how a point file is verified, is :mod:`reverb_twin.results.sweep_tables`'s
(every reader's, ``plot`` included); here the driver writes them. Rows are sorted by point,
then the spec's scheme order, seed and run, so the combined files depend only on the point
files, never on the order in which tasks finished.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.results.storage import sha256_file
from reverb_twin.results.sweep_tables import (
    EPISODES_FILE,
    POINTS,
    SUMMARY_FILE,
    identity_metadata,
    metric_columns,
    point_path,
    point_summary,
)
from reverb_twin.results.tables import TableWriter, read_table, write_table

__all__ = ["EPISODES_FILE", "POINTS", "SUMMARY_FILE", "combine", "point_table", "write_point"]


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


def write_point(
    folder: Path, point: int, table: Mapping[str, np.ndarray], identity: Mapping[str, Any]
) -> dict[str, object]:
    """Write a finished point's file atomically, carrying its ``identity``
    (:func:`~reverb_twin.results.sweep_tables.point_identity`); returns its manifest record."""
    path = write_table(point_path(folder, point), table, identity_metadata(identity))
    return {
        "file": path.relative_to(folder).as_posix(),
        "sha256": sha256_file(path),
        "rows": len(table["point"]),
    }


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
