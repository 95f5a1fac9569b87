"""Reading a results folder's episodes chunk by chunk, and writing and reading its summary: per
scheme over all its runs, and per training seed with the across-seed IQM and its stratified
bootstrap CI (:mod:`reverb_twin.stats.aggregate`), from the records' seed parts."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.results.atomic import atomic_write_text
from reverb_twin.results.errors import ResultsDamagedError
from reverb_twin.results.storage import (
    EPISODES,
    SchemeRecord,
    read_manifest,
    scheme_records,
    verify_files,
    write_csv,
)
from reverb_twin.results.tables import iter_row_groups
from reverb_twin.stats.aggregate import iqm_interval
from reverb_twin.stats.columns import episode_columns, shadows_of
from reverb_twin.stats.metrics import (
    CONFIDENCE,
    RunningSummary,
    features_of,
    summarize_columns,
    summary_columns,
    summary_rows,
)

SUMMARY_JSON = "summary.json"
SUMMARY_CSV = "summary.csv"


def episodes_path(folder: str | os.PathLike[str], scheme: str) -> Path:
    """Where a scheme's episode table lives: ``episodes/<scheme>.parquet``."""
    return Path(folder) / EPISODES / f"{scheme}.parquet"


def scheme_chunks(
    folder: str | os.PathLike[str],
    scheme: str,
    record: SchemeRecord,
    columns: Sequence[str] | None = None,
) -> Iterator[dict[str, np.ndarray]]:
    """A finished scheme's episode columns (all, or only ``columns``), row group by row group
    in run order, each chunk verified whole before it is yielded (memory: one row group).

    Its files must be those written (sha256), and its episode table must hold one row per run
    of ``record.run_range``, in order, with the expected columns and finite numbers. Anything
    else is a :class:`ResultsDamagedError` naming the file and what is wrong, raised at the
    first chunk that shows it (so a consumer must not act on the chunks before the end).
    """
    path = episodes_path(folder, scheme)
    if path.relative_to(Path(folder)).as_posix() not in record.files:
        raise ResultsDamagedError(f"the manifest records no checksum of {path}")
    problems = verify_files(folder, record)
    if problems:
        raise ResultsDamagedError(problems[0])
    first, stop = record.run_range
    done = first  # the next run expected
    for chunk in iter_row_groups(path):
        expected = episode_columns(features_of(chunk), shadows_of(chunk))
        if list(chunk) != expected:
            raise ResultsDamagedError(f"{path} has columns {list(chunk)}, expected {expected}")
        runs = chunk["run"]
        want = np.arange(done, min(done + runs.size, stop))
        if runs.dtype.kind != "i" or not np.array_equal(runs, want):
            raise ResultsDamagedError(
                f"{path} does not hold one row per run {first}..{stop - 1} in order (from "
                f"row {done - first} on)"
            )
        if not (chunk["scheme"] == scheme).all():
            raise ResultsDamagedError(f"{path} holds rows of another scheme than {scheme!r}")
        for column in expected[3:]:
            values = chunk[column]
            if values.dtype.kind not in "if" or not np.isfinite(values).all():
                raise ResultsDamagedError(
                    f"{path}, column {column!r}: not all values are finite numbers"
                )
        done += runs.size
        yield chunk if columns is None else {c: chunk[c] for c in columns}
    if done != stop:
        raise ResultsDamagedError(
            f"{path} holds {done - first} rows, not one per run {first}..{stop - 1}"
        )


def check_scheme_results(
    folder: str | os.PathLike[str], scheme: str, record: SchemeRecord
) -> str | None:
    """What is wrong with a finished scheme's results, or None when they are proven complete.

    Streams the table (memory: one row group), keeping nothing."""
    try:
        for _ in scheme_chunks(folder, scheme, record):
            pass
    except ResultsDamagedError as err:
        return str(err)
    return None


def folder_chunks(
    folder: str | os.PathLike[str], columns: Sequence[str] | None = None
) -> Iterator[dict[str, np.ndarray]]:
    """The verified episode chunks (all columns, or only ``columns``) of every finished
    scheme, in the order they finished.

    :class:`ResultsDamagedError` naming the file and what is wrong (and that ``--resume``
    reruns the scheme) when a scheme's results are not proven complete; FileNotFoundError when
    no scheme has finished.
    """
    records = scheme_records(read_manifest(folder))
    if not records:
        raise FileNotFoundError(f"{folder}: no scheme has finished, so no episodes are recorded")
    for scheme, record in records.items():
        try:
            yield from scheme_chunks(folder, scheme, record, columns)
        except ResultsDamagedError as err:
            raise ResultsDamagedError(
                f"{err}; `reverb-twin reproduce --resume` reruns {scheme!r}"
            ) from None


def read_episodes(
    folder: str | os.PathLike[str], columns: Sequence[str] | None = None
) -> dict[str, np.ndarray]:
    """The episode columns (all, or only ``columns``) of every finished scheme, verified, in
    the order they finished. They are all in memory: stream :func:`folder_chunks` instead
    where that matters."""
    parts = list(folder_chunks(folder, columns))
    return {c: np.concatenate([p[c] for p in parts]) for c in parts[0]}


def summarize_folder(
    folder: str | os.PathLike[str], confidence: float = CONFIDENCE
) -> dict[str, dict[str, Any]]:
    """:func:`summarize_columns` of a folder's verified episodes, streamed row group by row
    group through :class:`RunningSummary`: memory does not grow with the number of runs."""
    summary = RunningSummary(confidence)
    for chunk in folder_chunks(folder):
        summary.add(chunk)
    return summary.result()


def summarize_seeds(
    folder: str | os.PathLike[str], confidence: float = CONFIDENCE
) -> dict[str, dict[str, Any]]:
    """Per scheme whose runs were driven by policies of training seeds: ``seeds`` (in run
    order), ``n_runs``, ``per_seed`` (seed -> the summary entry of its runs, as
    :func:`summarize_columns` gives it) and ``aggregate`` (metric -> the IQM over the seeds of
    their means, with its stratified bootstrap CI: ``mean`` holds the IQM)."""
    out: dict[str, dict[str, Any]] = {}
    for scheme, record in scheme_records(read_manifest(folder)).items():
        parts = [p for p in record.parts if p.seed is not None]
        if not parts:
            continue
        tallies = {p.seed: RunningSummary(confidence) for p in parts}
        for chunk in scheme_chunks(folder, scheme, record):
            for part in parts:
                first, stop = part.run_range
                mine = (chunk["run"] >= first) & (chunk["run"] < stop)
                if mine.any():
                    tallies[part.seed].add({c: v[mine] for c, v in chunk.items()})
        per_seed = {str(k): tally.result()[scheme] for k, tally in tallies.items()}
        metrics = [m for m in next(iter(per_seed.values())) if m != "n_runs"]
        aggregate = {
            m: iqm_interval([e[m]["mean"] for e in per_seed.values()], confidence).to_json()
            for m in metrics
        }
        out[scheme] = {
            "seeds": [p.seed for p in parts],
            "n_runs": record.rows,
            "per_seed": per_seed,
            "aggregate": aggregate,
        }
    return out


def across_seeds(seeds: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """The aggregates of :func:`summarize_seeds` in the shape of a summary (scheme -> ``n_runs``,
    ``n_seeds`` and per metric mean/low/high, the mean being the IQM), for the schemes of two
    training seeds or more; {} unless every scheme has them (a one-seed folder keeps its CIs
    over runs)."""
    if not seeds or any(len(entry["seeds"]) < 2 for entry in seeds.values()):
        return {}
    return {
        scheme: {"n_runs": e["n_runs"], "n_seeds": len(e["seeds"]), **e["aggregate"]}
        for scheme, e in seeds.items()
    }


def write_summary(
    folder: str | os.PathLike[str],
    columns: Mapping[str, np.ndarray] | None = None,
    confidence: float = CONFIDENCE,
) -> dict[str, dict[str, Any]]:
    """Summarize the episode ``columns`` (default: the folder's verified episodes, streamed by
    :func:`summarize_folder`) into ``summary.csv`` and ``summary.json``, both written
    atomically; returns the summary."""
    folder = Path(folder)
    seeds: dict[str, dict[str, Any]] = {}
    if columns is None:
        summary = summarize_folder(folder, confidence)
        seeds = summarize_seeds(folder, confidence)
    else:
        summary = summarize_columns(columns, confidence)
    metrics = [m for m in next(iter(summary.values())) if m != "n_runs"]
    write_csv(folder / SUMMARY_CSV, summary_rows(summary), summary_columns(metrics))
    document = {
        "confidence": confidence,
        "intervals": "Student t for means, clipped to the metric's range; Wilson score for "
        "success_rate",
        "schemes": summary,
        "seeds_intervals": "per seed as above; across seeds the interquartile mean of the "
        "per-seed means with its stratified bootstrap percentile CI (rliable)",
        "seeds": seeds,
    }
    atomic_write_text(folder / SUMMARY_JSON, json.dumps(document, indent=2, allow_nan=False) + "\n")
    return summary


def _summary_document(folder: str | os.PathLike[str]) -> dict[str, Any]:
    path = Path(folder) / SUMMARY_JSON
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: run write_summary({str(folder)!r}) first")
    return json.loads(path.read_text(encoding="utf-8"))


def read_summary(folder: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """The per-scheme summary from ``folder/summary.json``."""
    return _summary_document(folder)["schemes"]


def read_seed_summary(folder: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """The per-seed summary and across-seed aggregate of ``folder/summary.json``
    (:func:`summarize_seeds`); {} for a summary written before there were any."""
    return _summary_document(folder).get("seeds", {})
