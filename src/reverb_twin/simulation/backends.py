"""Where work runs: in this process, on a pool of local processes, or on a Dask cluster.

A driver hands a backend a function and a list of tasks and reads the results back as they
finish (:meth:`Backend.run_unordered`). Workers only compute and return; the driver alone writes
files, so a killed worker loses only its tasks in flight. Every worker runs its numerical
libraries on one thread and imports the user's plugin modules first, so that fresh processes
know their schemes and plants. A task's result depends on the task alone, never on the worker
that ran it: results are the same whatever the backend and the number of workers.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, Protocol

from reverb_twin.core.config.checks import COUNT, check_choice, check_integer
from reverb_twin.core.schemes import SCHEME_REGISTRY
from reverb_twin.plugins import load_plugins

BACKENDS = ("local", "dask")


class WorkerLostError(RuntimeError):
    """A worker process died (killed, or out of memory) before it returned its task."""


class Backend(Protocol):
    """Runs tasks and yields ``(task index, result)`` pairs as they finish."""

    name: str
    workers: int

    def run_unordered(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        """Run ``fn`` on every task; yield ``(index into tasks, result)`` in finishing order."""
        ...

    def close(self) -> None:
        """Release the workers."""
        ...


_PREPARED: set[tuple[str, ...]] = set()


def _imported_torch() -> Any:
    """torch if this process has imported it already, else None. Policies act in numpy, so a
    process that only evaluates never imports it (seconds, and the train extra); one that
    trains imports it there and runs it on one thread (:mod:`reverb_twin.agents.ppo`)."""
    return sys.modules.get("torch")


@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    """torch on one thread inside, the caller's setting restored after (if torch is imported)."""
    torch = _imported_torch()
    if torch is None:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def prepare_worker(imports: Sequence[str] = ()) -> None:
    """Once per process: one OpenMP thread (torch, imported later by a training task, reads
    it), torch on one thread if it is imported already, then the installed plugins and the
    modules named by ``imports`` (``--import``) loaded, as the command line does."""
    key = tuple(imports)
    if key in _PREPARED:
        return
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch = _imported_torch()
    if torch is not None:
        torch.set_num_threads(1)
    load_plugins(imports, SCHEME_REGISTRY)  # as the driver's CLI did: its schedulers guarded
    _PREPARED.add(key)


def _call(fn: Callable[[Any], Any], imports: tuple[str, ...], task: Any) -> Any:
    prepare_worker(imports)
    return fn(task)


class SerialBackend:
    """Every task in this process, one after another, in order (``--workers 1``).

    Each task runs on one torch thread (where torch is imported), as on a worker; the caller's
    setting is restored after it, so work the driver does itself (training, say) is not slowed
    down."""

    name = "local"
    workers = 1

    def __init__(self, imports: Sequence[str] = ()) -> None:
        self.imports = tuple(imports)

    def run_unordered(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        """Run the tasks one after the other in this process; yields (index, result)."""
        for i, task in enumerate(tasks):
            with _one_torch_thread():
                prepare_worker(self.imports)
                result = fn(task)
            yield i, result

    def close(self) -> None:
        """Nothing to release."""
        pass


class ProcessBackend:
    """A pool of ``workers`` fresh local processes (spawned, so no state leaks from the driver)."""

    name = "local"

    def __init__(self, workers: int, imports: Sequence[str] = ()) -> None:
        self.workers = workers
        self.imports = tuple(imports)
        self._pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=prepare_worker,
            initargs=(self.imports,),
        )

    def run_unordered(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        """Run the tasks on the pool; yields (index, result) as each finishes."""
        futures = {self._pool.submit(_call, fn, self.imports, t): i for i, t in enumerate(tasks)}
        try:
            for future in cf.as_completed(futures):
                try:
                    result = future.result()
                except cf.process.BrokenProcessPool:
                    raise WorkerLostError(
                        "a worker process died before it returned its task (killed, or out of "
                        "memory); the finished tasks are kept"
                    ) from None
                yield futures[future], result
        finally:
            for future in futures:
                future.cancel()

    def close(self) -> None:
        """Shut the pool down, cancelling what has not started."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend:
    """A ``dask.distributed`` client: a new LocalCluster, or the cluster at ``address``.

    Dask reschedules the tasks of a worker that dies, so a killed worker costs only time.
    """

    name = "dask"

    def __init__(
        self, workers: int | None, address: str | None = None, imports: Sequence[str] = ()
    ) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ValueError(
                "--backend dask needs Dask: pip install 'reverb-twin[dask]' "
                "(with -c constraints.txt)"
            ) from None
        self.imports = tuple(imports)
        self._cluster = None
        if address is None:
            self._cluster = LocalCluster(
                n_workers=workers or _cpu_count(),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
            )
            self._client = Client(self._cluster)
        else:
            try:
                self._client = Client(address, timeout="30s")
            except OSError as err:
                raise ValueError(f"--scheduler {address}: cannot connect ({err})") from None
        self.workers = len(self._client.scheduler_info().get("workers", {})) or (workers or 1)

    def run_unordered(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        """Submit the tasks to the Dask cluster; yields (index, result) as each finishes."""
        from dask.distributed import as_completed

        # Keys unique to this call: a key reused from an earlier call would name that call's
        # futures, which its clean-up cancels.
        batch = uuid.uuid4().hex
        futures = [
            self._client.submit(
                _call, fn, self.imports, t, pure=False, key=f"reverb-twin-{batch}-{i}"
            )
            for i, t in enumerate(tasks)
        ]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                yield index[future.key], future.result()
        finally:
            self._client.cancel(futures)

    def close(self) -> None:
        """Close the client, and the cluster if this backend started it."""
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def _cpu_count() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)


def make_backend(
    name: str = "local",
    workers: int | None = None,
    scheduler: str | None = None,
    imports: Iterable[str] = (),
) -> Backend:
    """The backend called ``name`` (:data:`BACKENDS`).

    ``workers`` defaults to the CPUs this process may use; ``local`` with one worker runs in
    this process. ``scheduler`` is the address of a running Dask scheduler (``dask`` only).
    """
    check_choice("backend", name, BACKENDS)
    if workers is not None:
        check_integer("workers", workers, COUNT)
    if scheduler is not None and name != "dask":
        raise ValueError("--scheduler needs --backend dask")
    imports = tuple(imports)
    if name == "dask":
        return DaskBackend(workers, scheduler, imports)
    workers = workers or _cpu_count()
    return SerialBackend(imports) if workers == 1 else ProcessBackend(workers, imports)
