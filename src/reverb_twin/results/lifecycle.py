"""The life of a results folder, the same for ``reproduce``, ``sweep`` and ``calibrate``.

:func:`open_results` holds the folder's lock (:mod:`reverb_twin.results.lock`) for the whole
command and applies one rule before anything is written:

- a folder that holds another command's manifest, or an output only that command writes
  (its ``marks``: a folder whose manifest was lost is still that command's), is refused, even
  with ``force``: ``--force`` replaces a command's own earlier results, never another
  command's (``reproduce`` and ``calibrate`` both write ``report.md``);
- a folder of this command whose manifest records another experiment (the format's
  ``identity``) is refused unless ``force``;
- a folder that holds results of this command (its manifest, damaged or not, or any of its
  outputs) is refused unless ``resume`` or ``force``: nothing written before is deleted or
  overwritten without one of them;
- ``force`` (without ``resume``, or with it where the experiment differs) deletes the
  command's manifest and outputs, then the command starts afresh;
- ``resume`` hands the command the folder's checked manifest (:class:`Previous`); the command
  keeps what verifies against it and reruns the rest. Where the manifest is missing or
  unreadable (damaged, or of an older format) nothing can be verified against it: the
  command's outputs are deleted and it starts afresh, saying why (``Previous.problem``).

An empty folder, a missing one, or one that holds only files of no command (the lock file
left by a killed run included) is a fresh start whatever the flags.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reverb_twin.results.errors import ResultsConflictError
from reverb_twin.results.formats import FORMATS
from reverb_twin.results.lock import folder_lock
from reverb_twin.results.manifest import ManifestFormat, check_compatible, read_previous


@dataclass(frozen=True)
class Previous:
    """What a command may resume from: the folder's checked manifest of this experiment; or
    None, and, where ``resume`` found results of this command that no readable manifest
    vouches for (deleted, then), why. Both None on a fresh start."""

    manifest: dict[str, Any] | None = None
    problem: str | None = None


def refuse_other_commands(folder: Path, fmt: ManifestFormat) -> None:
    """ResultsConflictError if ``folder`` holds the manifest, or one of the marks, of another
    command than ``fmt``'s."""
    for other in FORMATS:
        if other.kind == fmt.kind:
            continue
        found = [n for n in (other.file, *other.marks) if (folder / n).exists()]
        if found:
            raise ResultsConflictError(
                f"{folder} holds {other.kind} results ({found[0]}), not {fmt.kind} results: "
                f"choose another output folder (--force replaces only {fmt.kind}'s own results)"
            )


def clear(folder: Path, fmt: ManifestFormat, outputs: Sequence[str]) -> None:
    """Delete ``fmt``'s manifest, then ``outputs`` (files and folders): a stop between the two
    leaves outputs that no manifest vouches for, never a manifest that vouches for none."""
    (folder / fmt.file).unlink(missing_ok=True)
    for name in outputs:
        path = folder / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)


def prepare(
    folder: Path,
    fmt: ManifestFormat,
    new: Mapping[str, Any],
    outputs: Sequence[str],
    resume: bool,
    force: bool,
) -> Previous:
    """Apply the rule (module doc) to ``folder`` for a run whose manifest is ``new``;
    ``outputs`` are the names the command writes in the folder besides its manifest."""
    refuse_other_commands(folder, fmt)
    old, problem = read_previous(folder, fmt)
    if old is None and problem is None:
        if not any((folder / name).exists() for name in outputs):
            return Previous()  # nothing of this command's is here
        problem = f"{folder / fmt.file} does not exist"
    differ = check_compatible(folder, fmt, old, new, force)
    if not (resume or force):
        raise ResultsConflictError(
            f"{folder} already holds {fmt.kind} results: pass --resume to keep what verifies "
            "and run the rest, or --force to replace them"
        )
    if problem is not None or (force and (differ or not resume)):
        clear(folder, fmt, outputs)  # nothing here verifies, or the user asked to replace it
        return Previous(problem=problem if resume else None)
    return Previous(old)


@contextlib.contextmanager
def open_results(
    folder: str | os.PathLike[str],
    fmt: ManifestFormat,
    new: Mapping[str, Any],
    outputs: Sequence[str],
    resume: bool = False,
    force: bool = False,
    command: str | None = None,
) -> Iterator[Previous]:
    """Hold ``folder``'s lock for the block, after :func:`prepare` has applied the rule; the
    block gets what it may resume from, and writes its manifest itself
    (:func:`reverb_twin.results.manifest.write_manifest`)."""
    with folder_lock(folder, command or fmt.kind):
        yield prepare(Path(folder), fmt, new, outputs, resume, force)
