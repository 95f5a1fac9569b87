"""A sweep folder's tables, as every reader sees them: the point files verified against
``sweep.json``, and the summary computed from them.

``points/<id>.parquet`` and ``episodes.parquet`` hold one row per (point, scheme, training
seed, run), with the columns of :func:`episode_table_columns`; ``summary.parquet`` one row per
(point, scheme, metric) with the mean, the 95% CI and the episodes pooled over the training
seeds (:func:`summary_table_columns`). A point file carries the identity of its point in its
Parquet metadata (:func:`point_identity`: the point's id, overrides and config fingerprint, the
spec's schemes, seeds, runs, eval_seed and controller, and the table's columns), so a file that
is another point's, or of another spec, is refused even where its sha256 in ``sweep.json`` was
changed to match it. ``sweep --resume`` and ``plot`` both verify with :func:`check_point`;
``plot`` draws only a summary that :func:`verified_summary` recomputes from the point files.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.storage import sha256_file
from reverb_twin.results.tables import read_metadata, read_table
from reverb_twin.stats.columns import episode_columns, shadow_columns, shadows_of
from reverb_twin.stats.metrics import features_of, mean_ci, summarize_columns

POINTS = "points"
EPISODES_FILE = "episodes.parquet"
SUMMARY_FILE = "summary.parquet"
IDENTITY_KEY = "reverb_twin.sweep_point"
"""The Parquet metadata key of a point file's identity (JSON)."""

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


def evaluated_seeds(controller: str, seeds: Sequence[int]) -> list[int]:
    """The training seeds a sweep evaluates: ``seeds`` when it trains, else [0] (no
    training)."""
    return list(seeds) if controller == "train" else [0]


def point_identity(manifest: Mapping[str, Any], point: int) -> dict[str, Any]:
    """What point ``point`` of the sweep whose manifest is ``manifest`` is: its entry in
    ``points`` (id, overrides, config fingerprint), the spec's schemes, seeds, runs, eval_seed
    and controller, and the episode table's ``columns``; as JSON gives it back."""
    spec = manifest["spec"]
    entries = [p for p in manifest["points"] if isinstance(p, dict) and p.get("point") == point]
    identity = {
        **(entries[0] if entries else {"point": point}),
        **{name: spec.get(name) for name in ("schemes", "seeds", "runs", "eval_seed")},
        "controller": spec.get("controller"),
        "columns": manifest.get("columns"),
    }
    return json.loads(json.dumps(identity))


def identity_metadata(identity: Mapping[str, Any]) -> dict[str, str]:
    """The Parquet metadata that carries a point file's identity."""
    return {IDENTITY_KEY: json.dumps(identity, sort_keys=True)}


def _expected_keys(identity: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The point, scheme, seed and run columns of the point file of ``identity``: every
    scheme in order, then every training seed, then the runs 0 .. runs - 1."""
    schemes, runs = identity["schemes"], identity["runs"]
    seeds = evaluated_seeds(identity["controller"], identity["seeds"])
    count = len(schemes) * len(seeds) * runs
    return {
        "point": np.full(count, identity["point"]),
        "scheme": np.repeat(np.array(schemes, dtype=str), len(seeds) * runs),
        "seed": np.tile(np.repeat(np.array(seeds), runs), len(schemes)),
        "run": np.tile(np.arange(runs), len(schemes) * len(seeds)),
    }


def check_point(folder: Path, record: Mapping[str, Any], identity: Mapping[str, Any]) -> str | None:
    """What is wrong with a recorded point file, or None when it is the one written (sha256),
    of the point and spec of ``identity`` (its metadata), and holds the rows and columns that
    identity says (every scheme, training seed and run, in order)."""
    path = folder / str(record.get("file"))
    if not path.is_file():
        return f"{path} is missing"
    if sha256_file(path) != record.get("sha256"):
        return f"{path} has changed since it was written (sha256 differs)"
    try:
        carried = read_metadata(path).get(IDENTITY_KEY)
        found = json.loads(carried) if carried is not None else None
    except (ResultsDamagedError, ValueError) as err:
        return str(err) if isinstance(err, ResultsDamagedError) else f"{path}: {err}"
    if found is None:
        return f"{path} does not carry the identity of its point (written by an older reverb-twin)"
    if found != identity:
        differ = [k for k in dict.fromkeys([*identity, *found]) if found.get(k) != identity.get(k)]
        return (
            f"{path} is not the file of point {identity.get('point')} of this sweep (its "
            f"{', '.join(differ)} differ: it holds point {found.get('point')!r})"
        )
    try:
        table = read_table(path)
    except ResultsDamagedError as err:
        return str(err)
    if list(table) != identity["columns"]:
        return f"{path} has the columns {list(table)}, expected {identity['columns']}"
    expected = _expected_keys(identity)
    if record.get("rows") != len(expected["run"]) or len(table["run"]) != len(expected["run"]):
        return f"{path} holds {len(table['run'])} rows, expected {len(expected['run'])}"
    for name, values in expected.items():
        if not np.array_equal(table[name], values):
            return f"{path}: its {name} column is not that of point {identity['point']}"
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


def verified_summary(folder: Path, manifest: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The summary of a finished sweep, recomputed from its point files, each verified
    (:func:`check_point`) against the folder's checked ``manifest``; ResultsDamagedError
    naming the first point file that is missing, unfinished or not the one written."""
    fields, schemes = manifest["fields"], manifest["spec"].get("schemes")
    parts = []
    for entry in manifest["points"]:
        point = entry.get("point") if isinstance(entry, dict) else None
        if not isinstance(point, int):
            raise ResultsDamagedError(f"{folder / 'sweep.json'}: a points entry has no id")
        record = manifest["completed"].get(str(point))
        if not isinstance(record, dict):
            raise ResultsDamagedError(
                f"{point_path(folder, point)}: point {point} is not finished: run the sweep "
                "again with --resume"
            )
        problem = check_point(folder, record, point_identity(manifest, point))
        if problem:
            raise ResultsDamagedError(problem)
        parts.append(point_summary(read_table(folder / record["file"]), fields, schemes))
    if not parts:
        raise ResultsDamagedError(f"{folder / 'sweep.json'} records no points")
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
