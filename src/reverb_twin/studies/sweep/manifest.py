"""``sweep.json``, the manifest of a sweep folder: what the sweep is, and what of it is done.

It holds ``format`` (1) and ``kind`` ("sweep"); ``spec``, the spec as resolved (base config
files with their sha256, [set], grid, explicit points, schemes, seeds, runs, eval_seed,
controller, imports); ``fields``, the swept dotted fields in order; ``points``, each point's id,
overrides and config fingerprint; ``completed``, per finished point its file, sha256 and rows;
``policies``, per cached policy fingerprint its file, sha256, scheme and seed; the command
line and the package version. Only the driver writes it, atomically, after every finished
training and point.
"""

from __future__ import annotations

import datetime as _dt
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from reverb_twin import __version__
from reverb_twin.results.atomic import atomic_write_text
from reverb_twin.results.errors import ResultsConflictError, ResultsDamagedError
from reverb_twin.results.storage import load_json
from reverb_twin.studies.sweep.spec import SweepSpec

MANIFEST = "sweep.json"
FORMAT = 1
IDENTITY = ("schemes", "seeds", "runs", "eval_seed", "controller")
"""The spec entries that make two sweeps the same experiment, with their fields and each
point's config (by fingerprint)."""

_FIELDS: dict[str, type] = {
    "spec": dict,
    "fields": list,
    "points": list,
    "completed": dict,
    "policies": dict,
}


def make_manifest(spec: SweepSpec, command: str | None = None) -> dict[str, Any]:
    """The manifest of a sweep that has done nothing yet."""
    return {
        "format": FORMAT,
        "kind": "sweep",
        "spec": spec.resolved(),
        "fields": spec.fields,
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
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def write_manifest(folder: Path, manifest: Mapping[str, Any]) -> Path:
    """Write ``sweep.json`` atomically."""
    text = json.dumps(manifest, indent=2, allow_nan=False)
    return atomic_write_text(folder / MANIFEST, text + "\n")


def read_manifest(folder: str | Path) -> dict[str, Any]:
    """Read and check ``sweep.json``; :class:`ResultsDamagedError` naming what is wrong,
    FileNotFoundError when the folder holds no sweep."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: {folder} is not a sweep folder")
    manifest = load_json(path)
    if not isinstance(manifest, dict) or manifest.get("kind") != "sweep":
        raise ResultsDamagedError(f"{path} is not a sweep manifest (no kind = 'sweep')")
    if manifest.get("format") != FORMAT:
        raise ResultsDamagedError(
            f"{path} has format {manifest.get('format')!r}; this reverb-twin reads format {FORMAT}"
        )
    for name, kind in _FIELDS.items():
        if not isinstance(manifest.get(name), kind):
            raise ResultsDamagedError(f"{path}: field {name!r} is missing or not a {kind.__name__}")
    return manifest


def differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """How the sweep recorded in ``old`` differs from ``new``, field by field."""
    found = [
        f"{name}: folder has {old['spec'].get(name)!r}, this spec has {new['spec'][name]!r}"
        for name in IDENTITY
        if old["spec"].get(name) != new["spec"][name]
    ]
    if old["fields"] != new["fields"]:
        found.append(f"fields: folder has {old['fields']}, this spec has {new['fields']}")
    before = [p.get("config_fingerprint") if isinstance(p, dict) else None for p in old["points"]]
    after = [p["config_fingerprint"] for p in new["points"]]
    if len(before) != len(after):
        found.append(f"points: folder has {len(before)}, this spec has {len(after)}")
    else:
        changed = [i for i, (a, b) in enumerate(zip(before, after, strict=True)) if a != b]
        if changed:
            found.append(f"points {changed[:5]}: their configs differ (config fingerprint)")
    return found


def check_compatible(folder: Path, new: Mapping[str, Any], force: bool) -> dict[str, Any] | None:
    """The manifest of the sweep already in ``folder`` if it is ``new``'s, else None.

    A folder of another sweep, or of ``reproduce`` results, is refused
    (:class:`ResultsConflictError`, naming each difference) unless ``force``; a damaged
    manifest holds nothing verifiable, so it is no conflict.
    """
    if not (folder / MANIFEST).is_file():
        if (folder / "manifest.json").is_file() and not force:
            raise ResultsConflictError(
                f"{folder} holds reproduce results (manifest.json), not a sweep: choose another "
                "output folder, or pass --force to write the sweep there anyway"
            )
        return None
    try:
        old = read_manifest(folder)
    except ResultsDamagedError:
        return None
    found = differences(old, new)
    if found and not force:
        raise ResultsConflictError(
            f"{folder} already holds a sweep of another spec ({'; '.join(found)}). Choose "
            "another output folder, or pass --force to overwrite it."
        )
    return None if found else old
