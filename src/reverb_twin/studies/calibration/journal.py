"""The seal of ``DIR/study.journal``: its length and sha256, recorded in
``calibration-manifest.json`` (``journal``) each time a trial is told, as reproduce records the
sha256 of each episode file, and checked before a resumed study is read.

The journal only grows, and a trial is sealed after Optuna has appended it, so a journal that
verifies begins with the sealed bytes: a killed calibration may leave a tail after them (trials
asked or told after the last seal), which is cut off, and those trials run again. A journal
that is missing, shorter than its seal (cut), or whose sealed bytes differ (edited) is refused,
naming the file: nothing in it can be trusted, and only ``--force`` starts afresh.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from reverb_twin.results.errors import ResultsDamagedError

SEAL = "journal"
"""The manifest's entry: ``{"bytes": n, "sha256": hex}``."""


def _digest(path: Path, size: int) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        left = size
        while left > 0:
            block = f.read(min(left, 1 << 20))
            if not block:
                break
            digest.update(block)
            left -= len(block)
    return digest.hexdigest()


def seal(path: Path) -> dict[str, Any]:
    """The seal of the journal at ``path`` as it is now."""
    size = path.stat().st_size
    return {"bytes": size, "sha256": _digest(path, size)}


def _refuse(path: Path, why: str) -> ResultsDamagedError:
    return ResultsDamagedError(
        f"{path} {why}: the trials of the calibration in {path.parent} cannot be verified; "
        "pass --force to start afresh"
    )


def verify(path: Path, recorded: Any, log) -> None:
    """Check the journal at ``path`` against its ``recorded`` seal (module doc); cut a tail
    after the sealed bytes, saying so. ResultsDamagedError naming the file if it fails."""
    if not (
        isinstance(recorded, dict)
        and isinstance(recorded.get("bytes"), int)
        and isinstance(recorded.get("sha256"), str)
    ):
        raise _refuse(path, f"has no valid seal in the manifest ({SEAL!r})")
    if not path.is_file():
        raise _refuse(path, "does not exist")
    size, sealed = path.stat().st_size, recorded["bytes"]
    if size < sealed:
        raise _refuse(path, f"is cut or changed: {size} bytes, {sealed} sealed")
    if _digest(path, sealed) != recorded["sha256"]:
        raise _refuse(path, "was changed after it was written (sha256 differs)")
    if size > sealed:
        os.truncate(path, sealed)
        log(f"{path}: {size - sealed} bytes after the last sealed trial cut off")
