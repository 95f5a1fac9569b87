"""One writer per folder: an advisory lock held for the whole of a command that writes there.

``fcntl.flock`` on ``<folder>/.reverb-twin.lock``. The kernel releases the lock when the holder
exits, however it exits (kill -9 included), so a stale lock cannot outlive its process and no
``--force`` is needed, or offered, to break one. The file itself stays: deleting a lock file
while another process waits on it would let two writers in.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

LOCK_FILE = ".reverb-twin.lock"


class FolderLockedError(ValueError):
    """Another live process holds the folder's lock."""


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike[str], command: str = "reverb-twin") -> Iterator[Path]:
    """Hold the lock of ``folder`` (created if missing) for the ``with`` block.

    Fails at once, naming the holder's pid and command, when another process holds it.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            holder = path.read_text(encoding="utf-8", errors="replace").strip() or "unknown"
            raise FolderLockedError(
                f"{folder} is in use by another reverb-twin ({holder}); wait for it to finish "
                "or choose another folder"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}: {command}\n".encode())
        yield folder
    finally:
        os.close(fd)  # closing the descriptor releases the lock
