"""``sweep.json``, the manifest of a sweep folder: what the sweep is, and what of it is done.

It holds ``format`` (1) and ``kind`` ("sweep"); ``spec``, the spec as resolved (base config
files with their sha256, [set], grid, explicit points, schemes, seeds, runs, eval_seed,
controller, imports); ``fields``, the swept dotted fields in order; ``columns``, those of every
point file; ``points``, each point's id, overrides and config fingerprint; ``completed``, per
finished point its file, sha256 and rows;
``policies``, per cached policy fingerprint its file, sha256, scheme and seed; the command
line and the package version. Only the driver writes it, atomically, after every finished
training and point. It is read and checked by the one manifest reader, in the format
:data:`reverb_twin.results.formats.SWEEP`, which also says what makes two sweeps the same.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from reverb_twin import __version__
from reverb_twin.results import manifest
from reverb_twin.results.formats import SWEEP
from reverb_twin.results.sweep_tables import episode_table_columns
from reverb_twin.studies.sweep.spec import SweepSpec

MANIFEST = SWEEP.file
FORMAT = SWEEP.version


def make_manifest(spec: SweepSpec, command: str | None = None) -> dict[str, Any]:
    """The manifest of a sweep that has done nothing yet."""
    return {
        "format": FORMAT,
        "kind": SWEEP.kind,
        "spec": spec.resolved(),
        "fields": spec.fields,
        "columns": episode_table_columns(spec.fields, spec.features, spec.shadow),
        "points": [
            {
                "point": p.id,
                "overrides": p.overrides,
                "config_fingerprint": p.config.fingerprint(),
            }
            for p in spec.points
        ],
        "completed": {},
        "policies": {},
        "command": command,
        "version": __version__,
        "created": manifest.created(),
    }


def write_manifest(folder: Path, data: Mapping[str, Any]) -> Path:
    """Write ``sweep.json`` atomically."""
    return manifest.write_manifest(folder, SWEEP, data)


def read_manifest(folder: str | Path) -> dict[str, Any]:
    """Read and check ``sweep.json``; :class:`ResultsDamagedError` naming what is wrong,
    FileNotFoundError when the folder holds no sweep."""
    return manifest.read_manifest(folder, SWEEP)
