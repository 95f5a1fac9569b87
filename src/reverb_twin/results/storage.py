"""Writing and reading a results folder safely.

Every file is written atomically (:mod:`reverb_twin.results.atomic`): a crash or a full disk leaves
either the old file or the new one, never half of one (docs/design.md, 'Conventions').

A results folder holds ``manifest.json`` (what was run: config, fingerprint, runs, seed,
controller, schemes), ``episodes/<scheme>.parquet`` (one row per run, in run order),
``trajectories/<scheme>.npz`` and ``state_space.npz``; :mod:`reverb_twin.stats.metrics`,
``figures`` and ``report`` add the summary, the figures and ``report.md``.

Completeness is proven by the data, not by a flag: for each finished scheme the manifest records
its row count, its run indices and the sha256 of every file it wrote (:class:`SchemeRecord`).
Resume and every reader check them (:func:`verify_files`)."""

from __future__ import annotations

import csv
import hashlib
import io
import os
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.results import manifest as _manifest
from reverb_twin.results.atomic import (
    atomic_write,
    atomic_write_text,  # re-exported
)
from reverb_twin.results.errors import ResultsConflictError as ResultsConflictError  # re-exported
from reverb_twin.results.errors import ResultsDamagedError as ResultsDamagedError  # re-exported
from reverb_twin.results.formats import OLD_REPRODUCE_FORMATS, REPRODUCE
from reverb_twin.results.manifest import load_json as load_json  # re-exported
from reverb_twin.results.records import SchemeRecord as SchemeRecord  # re-exported
from reverb_twin.results.records import SeedPart as SeedPart  # re-exported
from reverb_twin.results.tables import TableWriter
from reverb_twin.stats.state_space import STATE_SPACE_ARRAYS as STATE_SPACE_ARRAYS  # re-exported

MANIFEST = REPRODUCE.file
MANIFEST_VERSION = REPRODUCE.version
"""4: each scheme's runs split by training seed; 3: episode tables in Parquet; 2: in CSV; 1
(reverb-twin 0.1.0): no checksums."""
OLD_FORMATS = OLD_REPRODUCE_FORMATS
"""Why a manifest of an older format is refused."""
EPISODES = "episodes"
"""Folder of ``<scheme>.parquet`` episode tables, one per finished scheme."""
TRAJECTORIES = "trajectories"
STATE_SPACE = "state_space.npz"


# --------------------------------------------------------------------------------------------
# Atomic writes (the writer itself lives in reverb_twin.results.atomic, shared with policy files)
# --------------------------------------------------------------------------------------------
def atomic_save_npz(path: str | os.PathLike[str], **arrays: Any) -> Path:
    """``numpy.savez_compressed`` to ``path`` atomically (``path`` should end in ``.npz``)."""
    if not arrays:
        raise ValueError("atomic_save_npz needs at least one array")
    return atomic_write(path, lambda handle: np.savez_compressed(handle, **arrays))


# --------------------------------------------------------------------------------------------
# Episode tables (Parquet) and the CSV summary for people
# --------------------------------------------------------------------------------------------
def episode_writer(path: str | os.PathLike[str]) -> TableWriter:
    """A writer of one scheme's episode table, chunk by chunk (one Parquet row group each):

    >>> with episode_writer(episodes_path(folder, scheme)) as writer:  # doctest: +SKIP
    ...     for chunk in chunks_in_run_order:
    ...         writer.write(chunk)

    Memory holds one chunk; the file appears, atomically, only when the block ends without
    error. Chunks must come in run order: readers verify ``run`` against the recorded range.
    """
    return TableWriter(path)


def _cell(value: Any) -> Any:
    # numpy scalars print as 'np.float64(...)' under repr and booleans as 'True'; the CSV
    # holds plain numbers, 0/1 for flags, and floats at full (round-trip) precision.
    if isinstance(value, bool | np.bool_):
        return int(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return repr(float(value))
    if isinstance(value, float):
        return repr(value)
    return value


def write_csv(
    path: str | os.PathLike[str], rows: Iterable[Mapping[str, Any]], columns: Sequence[str]
) -> Path:
    """Write ``rows`` (dicts) with exactly ``columns``, in that order, atomically.

    A row that lacks a column or has one not in ``columns`` is an error, raised before anything
    is written, so a typo in a key cannot silently drop or blank a column.
    """
    columns = list(columns)
    if len(set(columns)) != len(columns):
        raise ValueError(f"write_csv: duplicate column names in {columns}")
    rows = list(rows)
    wanted = set(columns)
    for i, row in enumerate(rows):
        missing = [c for c in columns if c not in row]
        extra = [k for k in row if k not in wanted]
        if missing or extra:
            raise ValueError(
                f"write_csv: row {i} does not match the columns: missing {missing}, "
                f"unexpected {extra}"
            )
    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in columns])
    return atomic_write_text(path, buffer.getvalue())


# --------------------------------------------------------------------------------------------
# Manifest: what was run, and what each finished scheme wrote (with checksums). It is read,
# written and checked by the one manifest reader (reverb_twin.results.manifest), in the format
# REPRODUCE (reverb_twin.results.formats).
# --------------------------------------------------------------------------------------------
def sha256_file(path: str | os.PathLike[str]) -> str:
    """The sha256 hex digest of a file, read in blocks."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def make_manifest(
    config: Any,
    runs: int,
    seed: int,
    schemes: Sequence[str],
    controller: str,
    completed: Mapping[str, SchemeRecord] | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """A manifest dict for a :class:`reverb_twin.core.config.schema.Config` (see the module
    docstring)."""
    return {
        "format_version": MANIFEST_VERSION,
        "kind": REPRODUCE.kind,
        "config": config.to_dict(),
        "config_fingerprint": config.fingerprint(),
        "git_revision": git_revision(),
        "runs": int(runs),
        "seed": int(seed),
        "schemes": list(schemes),
        "controller": controller,
        "completed": {s: r.to_json() for s, r in (completed or {}).items()},
        "command": command,
        "created": _manifest.created(),
    }


def write_manifest(folder: str | os.PathLike[str], manifest: Mapping[str, Any]) -> Path:
    """Write ``manifest.json`` into ``folder`` atomically."""
    return _manifest.write_manifest(folder, REPRODUCE, manifest)


def read_manifest(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check ``manifest.json``; :class:`ResultsDamagedError` naming what is wrong.

    A manifest of an older format is refused too (:data:`OLD_FORMATS` says why): its results
    cannot be read or proven complete here; ``reproduce --resume`` reruns every scheme.
    """
    return _manifest.read_manifest(folder, REPRODUCE)


def scheme_records(manifest: Mapping[str, Any]) -> dict[str, SchemeRecord]:
    """The manifest's finished schemes, in the order they finished."""
    return {
        scheme: SchemeRecord.from_json(f"completed.{scheme}", record)
        for scheme, record in manifest["completed"].items()
    }


def record_scheme(
    folder: str | os.PathLike[str],
    scheme: str,
    files: Sequence[Path],
    run_range: tuple[int, int],
    controller: str,
    command: str | None = None,
    parts: Sequence[SeedPart] | None = None,
) -> dict[str, Any]:
    """Mark ``scheme`` finished, with the checksums of ``files`` and the runs each policy drove
    (``parts``; default: one part of ``controller``, no seed); returns the new manifest."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    record = SchemeRecord(
        rows=run_range[1] - run_range[0],
        run_range=run_range,
        files={p.relative_to(folder).as_posix(): sha256_file(p) for p in files},
        controller=controller,
        command=command,
        parts=tuple(parts) if parts else (SeedPart(None, run_range, controller),),
    )
    manifest["completed"].pop(scheme, None)
    manifest["completed"][scheme] = record.to_json()
    write_manifest(folder, manifest)
    return manifest


def verify_files(folder: str | os.PathLike[str], record: SchemeRecord) -> list[str]:
    """What is wrong with a finished scheme's files (missing, or changed since written)."""
    folder = Path(folder)
    problems = []
    for name, digest in record.files.items():
        path = folder / name
        if not path.is_file():
            problems.append(f"{path} is missing")
        elif sha256_file(path) != digest:
            problems.append(f"{path} has changed since it was written (sha256 differs)")
    return problems


def check_compatible(
    folder: str | os.PathLike[str],
    manifest: Mapping[str, Any],
    force: bool = False,
) -> list[str]:
    """Check that ``folder`` holds nothing, or results of the same experiment as ``manifest``.

    The same experiment means the same config, runs, seed and controller. Returns the list of
    differences (empty when compatible or when there is no manifest). Raises
    :class:`ResultsConflictError` when there are differences, unless ``force``; with ``force``
    the caller should start afresh rather than resume, since the old results belong to another
    experiment. A damaged or old-format manifest holds nothing verifiable: no differences.
    (``reproduce`` itself goes through :func:`reverb_twin.results.lifecycle.open_results`.)
    """
    old, _ = _manifest.read_previous(folder, REPRODUCE)
    return _manifest.check_compatible(folder, REPRODUCE, old, manifest, force)


# --------------------------------------------------------------------------------------------
# Provenance
# --------------------------------------------------------------------------------------------
def git_revision() -> str:
    """Short git revision of the package's repository, or 'unknown'.

    '-dirty' marks edits to tracked files; untracked ones (such as the results being written
    into a checkout) do not count.

    Never raises: results must be written even without git or outside a checkout.
    """
    here = Path(__file__).resolve().parent

    def git(*args: str) -> str:
        done = subprocess.run(
            ["git", "-C", str(here), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return done.stdout.strip()

    try:
        revision = git("rev-parse", "--short", "HEAD")
        if not revision:
            return "unknown"
        if git("status", "--porcelain", "--untracked-files=no"):
            revision += "-dirty"
        return revision
    except (OSError, subprocess.SubprocessError, ValueError):
        return "unknown"
