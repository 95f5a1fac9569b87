"""How a study runs, apart from what it runs: the options that ``sweep`` and ``calibrate``
share, in one type."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from reverb_twin.simulation.backends import Backend, make_backend


@dataclass(frozen=True)
class StudyRun:
    """Where a study's tasks run, what it keeps of its folder, and what it tells.

    :param backend: "local" (a pool of processes, or this process with one worker) or "dask".
    :param workers: how many local workers (None: one per core).
    :param scheduler: a Dask scheduler's address (None: a local cluster).
    :param resume: keep what verifies in the folder and run the rest.
    :param force: replace the command's own results in the folder.
    :param progress: show a progress bar.
    :param command: the command line recorded in the folder (None: none).
    :param imports: modules every worker imports first (a user's schemes and plants).
    :param log: where messages go.
    """

    backend: str = "local"
    workers: int | None = None
    scheduler: str | None = None
    resume: bool = False
    force: bool = False
    progress: bool = True
    command: str | None = None
    imports: Sequence[str] = ()
    log: Callable[[str], None] = print

    @classmethod
    def of(cls, run: StudyRun | None, options: dict[str, Any]) -> StudyRun:
        """``run`` (default: the defaults) with the keyword ``options`` replaced; an unknown
        option is a TypeError, as for any keyword argument."""
        return replace(run or cls(), **options)

    def backend_for(self, imports: Sequence[str] = ()) -> Backend:
        """The backend this run asks for; its workers import ``imports`` too."""
        return make_backend(self.backend, self.workers, self.scheduler, [*self.imports, *imports])
