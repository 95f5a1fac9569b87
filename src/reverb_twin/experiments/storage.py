"""Writing and reading a results folder safely.

Every file is written atomically (:mod:`reverb_twin.atomic`): a crash or a full disk leaves
either the old file or the new one, never half of one (DESIGN.md, 'Conventions').

A results folder holds ``manifest.json`` (what was run: config, fingerprint, runs, seed, schemes,
which schemes are complete), ``episodes.csv`` (one row per scheme and run), ``trajectories/`` and
``state_space.npz``; :mod:`reverb_twin.experiments.metrics`, ``figures`` and ``report`` add the
summary, the figures and ``report.md``.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import os
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.atomic import atomic_write
from reverb_twin.atomic import atomic_write_bytes as atomic_write_bytes  # re-exported
from reverb_twin.atomic import atomic_write_text as atomic_write_text  # re-exported

MANIFEST = "manifest.json"
EPISODES = "episodes.csv"
TRAJECTORIES = "trajectories"
STATE_SPACE = "state_space.npz"
STATE_SPACE_ARRAYS = (
    "position_edges",
    "velocity_edges",
    "count",
    "sum_std_position",
    "sum_std_velocity",
    "sum_sensors",
)
"""The arrays of ``state_space.npz``: bin edges, QI counts and per-bin sums (Fig. 3(d)-(f))."""


class ResultsConflictError(ValueError):
    """A results folder already holds results of a different experiment."""


# --------------------------------------------------------------------------------------------
# Atomic writes (the writer itself lives in reverb_twin.atomic, shared with policy files)
# --------------------------------------------------------------------------------------------
def atomic_save_npz(path: str | os.PathLike[str], **arrays: Any) -> Path:
    """``numpy.savez_compressed`` to ``path`` atomically (``path`` should end in ``.npz``)."""
    if not arrays:
        raise ValueError("atomic_save_npz needs at least one array")
    return atomic_write(path, lambda handle: np.savez_compressed(handle, **arrays))


# --------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------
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


def _number(text: str) -> Any:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_csv(path: str | os.PathLike[str], numeric: bool = True) -> list[dict[str, Any]]:
    """Read a CSV with a header into dicts; with ``numeric``, numbers become int or float."""
    path = Path(path)
    with path.open(newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        rows = list(reader)
    if numeric:
        rows = [{k: _number(v) for k, v in row.items()} for row in rows]
    return rows


# --------------------------------------------------------------------------------------------
# Manifest
# --------------------------------------------------------------------------------------------
def make_manifest(
    config: Any,
    runs: int,
    seed: int,
    schemes: Sequence[str],
    policies: Mapping[str, str] | None = None,
    completed: Sequence[str] = (),
) -> dict[str, Any]:
    """A manifest dict for a :class:`reverb_twin.config.Config` (see the module docstring)."""
    return {
        "config": config.to_dict(),
        "config_fingerprint": config.fingerprint(),
        "git_revision": git_revision(),
        "runs": int(runs),
        "seed": int(seed),
        "schemes": list(schemes),
        "completed": list(completed),
        "policies": dict(policies or {}),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def write_manifest(folder: str | os.PathLike[str], manifest: Mapping[str, Any]) -> Path:
    """Write ``manifest.json`` into ``folder`` atomically."""
    required = {"config", "config_fingerprint", "runs", "seed", "schemes", "completed"}
    missing = sorted(required - set(manifest))
    if missing:
        raise ValueError(f"manifest is missing {missing}")
    text = json.dumps(manifest, indent=2, sort_keys=False, allow_nan=False)
    return atomic_write_text(Path(folder) / MANIFEST, text + "\n")


def read_manifest(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """Read ``manifest.json`` from ``folder``; a clear error when it is missing or corrupt."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: {folder} is not a results folder")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from None


def mark_completed(folder: str | os.PathLike[str], scheme: str) -> dict[str, Any]:
    """Record that ``scheme`` finished (for resume); returns the updated manifest."""
    manifest = read_manifest(folder)
    if scheme not in manifest["completed"]:
        manifest["completed"].append(scheme)
    write_manifest(folder, manifest)
    return manifest


def check_compatible(
    folder: str | os.PathLike[str],
    config_fingerprint: str,
    runs: int,
    seed: int,
    force: bool = False,
) -> list[str]:
    """Check that ``folder`` holds nothing, or results of the same config, runs and seed.

    Returns the list of differences (empty when compatible or when there is no manifest).
    Raises :class:`ResultsConflictError` when there are differences, unless ``force``; with
    ``force`` the caller should start afresh rather than resume, since the old results belong
    to another experiment.
    """
    path = Path(folder) / MANIFEST
    if not path.is_file():
        return []
    old = read_manifest(folder)
    differences = []
    for name, new in (("config_fingerprint", config_fingerprint), ("runs", runs), ("seed", seed)):
        if old.get(name) != new:
            differences.append(f"{name}: folder has {old.get(name)!r}, this run has {new!r}")
    if differences and not force:
        raise ResultsConflictError(
            f"{folder} already holds results of a different experiment ("
            + "; ".join(differences)
            + "). Choose another output folder, or pass force to overwrite them."
        )
    return differences


def completed_schemes(folder: str | os.PathLike[str]) -> list[str]:
    """The schemes the manifest marks complete, in order; [] when there is no manifest."""
    if not (Path(folder) / MANIFEST).is_file():
        return []
    return list(read_manifest(folder).get("completed", []))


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
