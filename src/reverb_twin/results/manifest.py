"""The one reader, writer and compatibility check of a results folder's manifest.

A manifest is the JSON object a command keeps in its folder: what was run, and what of it is
done. Each command writes its own file with its own content, described by a
:class:`ManifestFormat` (:mod:`reverb_twin.results.formats` holds them); its ``kind`` field
names the command. Reading checks, in this order, that the file is a JSON object, of this
kind, of the format version this package reads, with every required field of the right type,
and passes the format's own check; anything else is a :class:`ResultsDamagedError` naming the
file. The compatibility check compares what makes two runs the same experiment, the format's
``identity``, entry by entry.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from reverb_twin.results.atomic import atomic_write_text
from reverb_twin.results.errors import ResultsConflictError, ResultsDamagedError


@dataclass(frozen=True)
class ManifestFormat:
    """One command's manifest: where it lives, what it must hold, and what identifies it."""

    kind: str
    """The command that writes it, and the value of its ``kind`` field."""
    file: str
    """Its file name in the folder."""
    version_key: str
    version: int
    """The format version this package reads and writes, under ``version_key``."""
    fields: Mapping[str, type]
    """Fields that must be present, with their types (an int is never a bool)."""
    identity: Callable[[Mapping[str, Any]], dict[str, Any]]
    """What must match for a folder's results to be those of this run, by name."""
    folder_noun: str
    """What a folder of this kind is called: 'results', 'sweep', 'calibration'."""
    this: str
    """How a difference names the new side: 'this run', 'this spec'."""
    other: str
    """How the refusal names an experiment that differs: 'a different experiment'."""
    kind_required: bool = True
    """False where manifests written before the ``kind`` field are still read."""
    old_versions: Mapping[Any, str] = field(default_factory=dict)
    """Why a manifest of an older version is refused."""
    check: Callable[[Path, dict[str, Any]], None] | None = None
    """The format's own check of a manifest read from the given path."""
    describe: Callable[[str, Any, Any], str | None] | None = None
    """How a differing identity entry is said, where not by both values (None)."""
    marks: tuple[str, ...] = ()
    """Outputs that only this command writes: a folder holding one is this command's, its
    manifest lost or not (another command must not take it, nor delete what they share)."""


def created() -> str:
    """The ``created`` time stamp of a manifest: now, UTC, to the second."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def load_json(path: Path) -> Any:
    """The JSON document at ``path``; :class:`ResultsDamagedError` naming it if it is not one."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ResultsDamagedError(f"{path} is not valid JSON: {err}") from None


def read_manifest(folder: str | os.PathLike[str], fmt: ManifestFormat) -> dict[str, Any]:
    """Read and check ``fmt``'s manifest in ``folder`` (module doc); FileNotFoundError when the
    folder has none."""
    path = Path(folder) / fmt.file
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} does not exist: {folder} is not a {fmt.folder_noun} folder"
        )
    manifest = load_json(path)
    if not isinstance(manifest, dict):
        raise ResultsDamagedError(f"{path} holds a {type(manifest).__name__}, not an object")
    kind = manifest.get("kind")
    if kind != fmt.kind and (kind is not None or fmt.kind_required):
        raise ResultsDamagedError(
            f"{path} is not a {fmt.kind} manifest (kind = {kind!r}, not {fmt.kind!r})"
        )
    version = manifest.get(fmt.version_key)
    if version != fmt.version:
        why = fmt.old_versions.get(version, "this version of reverb-twin does not read it")
        raise ResultsDamagedError(
            f"{path} has format version {version!r}, not {fmt.version}: {why}; rerun "
            f"{fmt.kind} (with --resume into this folder, or into a new folder)"
        )
    for name, kind_ in fmt.fields.items():
        value = manifest.get(name)
        if not isinstance(value, kind_) or (kind_ is int and isinstance(value, bool)):
            raise ResultsDamagedError(
                f"{path}: field {name!r} is missing or not a {kind_.__name__}"
            )
    if fmt.check is not None:
        fmt.check(path, manifest)
    return manifest


def read_previous(
    folder: str | os.PathLike[str], fmt: ManifestFormat
) -> tuple[dict[str, Any] | None, str | None]:
    """The folder's checked manifest and None; or None and why it cannot be read (None too
    when there is no manifest)."""
    if not (Path(folder) / fmt.file).is_file():
        return None, None
    try:
        return read_manifest(folder, fmt), None
    except ResultsDamagedError as err:
        return None, str(err)


def write_manifest(
    folder: str | os.PathLike[str], fmt: ManifestFormat, manifest: Mapping[str, Any]
) -> Path:
    """Write ``fmt``'s manifest into ``folder`` atomically; ValueError if it lacks a field."""
    missing = sorted({fmt.version_key, *fmt.fields} - set(manifest))
    if missing:
        raise ValueError(f"manifest is missing {missing}")
    text = json.dumps(manifest, indent=2, allow_nan=False)
    return atomic_write_text(Path(folder) / fmt.file, text + "\n")


def _said(fmt: ManifestFormat, name: str, old: Any, new: Any) -> str:
    said = fmt.describe(name, old, new) if fmt.describe is not None else None
    return said or f"{name}: folder has {old!r}, {fmt.this} has {new!r}"


def compare(
    fmt: ManifestFormat, recorded: Mapping[str, Any], current: Mapping[str, Any]
) -> list[str]:
    """How the identity ``recorded`` in a folder differs from ``current``, entry by entry.

    ``current`` is compared as JSON would give it back (tuples as lists)."""
    current = json.loads(json.dumps(current))
    names = dict.fromkeys([*recorded, *current])
    return [
        _said(fmt, name, recorded.get(name), current.get(name))
        for name in names
        if recorded.get(name) != current.get(name)
    ]


def differences(fmt: ManifestFormat, old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """How the experiment of the manifest ``old`` differs from that of ``new``."""
    return compare(fmt, fmt.identity(old), fmt.identity(new))


def conflict_error(folder: str | os.PathLike[str], fmt: ManifestFormat, found: list[str]):
    """The refusal of a folder whose results are of another experiment (``found`` says how)."""
    return ResultsConflictError(
        f"{folder} already holds {fmt.kind} results of {fmt.other} ({'; '.join(found)}): "
        "choose another output folder, or pass --force to replace them"
    )


def check_compatible(
    folder: str | os.PathLike[str],
    fmt: ManifestFormat,
    old: Mapping[str, Any] | None,
    new: Mapping[str, Any],
    force: bool = False,
) -> list[str]:
    """How the folder's manifest ``old`` differs from ``new``'s experiment ([] without one);
    :class:`ResultsConflictError` if it differs, unless ``force``."""
    found = differences(fmt, old, new) if old is not None else []
    if found and not force:
        raise conflict_error(folder, fmt, found)
    return found
