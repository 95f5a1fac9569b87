"""Monte Carlo runs of one scheme and controller, in chunks of runs (paper Sec. V).

R episodes run through the batched engine in chunks of about ``chunk_runs`` side by side. Run
r of base seed S draws from its own Generator, ``SeedSequence(S, spawn_key=(r,))``, so a run is
reproducible by its index and every scheme starts run r from the same initial state. A run of a
plant whose episodes end at the goal stops there (and stops being stepped); the others run to
the step limit. Per-episode metrics follow docs/design.md, 'Metrics'
(:mod:`reverb_twin.simulation.accumulator`); chosen runs also keep their full trajectory, and
for the schemes whose agent asks for accuracy (REVERB) the requested accuracy and the number of
SAs are binned over two features (:class:`StateSpaceGrid`).

With ``shadow``, every QI's problem (the run's EKF prior, xi_bar^2, C and the schedulable SAs) is
solved again by other schedulers (``optimal``, ``energy``) whose choice is never acted on, so the
run is also scored against them under its own policy: the optimality gap of its scheduler
(:func:`reverb_twin.stats.columns.shadow_columns`).

A chunk of about :data:`CHUNK_RUNS` runs is the one task of all Monte Carlo work
(:class:`ChunkTask` -> :func:`run_chunk`): ``evaluate`` hands one scheme's chunks to a backend
(:func:`run_monte_carlo`); ``reproduce`` the chunks of all its schemes at once, each streamed in
run order (:func:`stream_jobs`); a sweep and a calibration those of many schemes and configs,
each job whole (:func:`run_jobs`); so any backend runs them
(:mod:`reverb_twin.simulation.backends`). A task's controller travels as it is, or built on the
worker from its source (a PPO policy as the bytes of its safe policy file,
:class:`~reverb_twin.agents.resolver.PortableController`). The driver takes the chunks as they
finish but hands them on strictly in run order, so the result is the same, bit for bit, on every
backend and worker count. A caller that streams the chunks (``on_chunk``) holds one chunk's
columns at a time, whatever the number of runs."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from itertools import accumulate

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from reverb_twin.agents.base import Controller
from reverb_twin.agents.resolver import PortableController, portable
from reverb_twin.core.beliefs import KalmanBelief
from reverb_twin.core.config.checks import COUNT, check_integer, out_of_range
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.plants import Plant
from reverb_twin.core.plants.base import state_dim
from reverb_twin.core.radio.sensors import network_from_config
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.scheduling.base import meets_requirement
from reverb_twin.core.schemes import get_scheme
from reverb_twin.core.twin import DigitalTwin, NonFiniteError
from reverb_twin.simulation.accumulator import EpisodeAccumulator, ShadowAccumulator
from reverb_twin.simulation.backends import Backend
from reverb_twin.stats.columns import SHADOW_SCHEMES, shadow_columns
from reverb_twin.stats.state_space import StateSpaceGrid


def check_runs(runs: int) -> int:
    """A clear error for a run count that is not a positive integer."""
    return check_integer("runs", runs, COUNT)


def check_shadow(scheme: str, shadow: Iterable[str]) -> tuple[str, ...]:
    """The shadow schedulers, in :data:`SHADOW_SCHEMES` order, each once; a clear error for an
    unknown one, or for a scheme whose scheduler does not plan with an EKF prior."""
    if isinstance(shadow, str):  # a name where a tuple of names belongs
        shadow = (shadow,)
    shadow = tuple(shadow)
    unknown = [s for s in shadow if s not in SHADOW_SCHEMES]
    if unknown:
        raise out_of_range("shadow", shadow, f"any of {', '.join(SHADOW_SCHEMES)}")
    if shadow and get_scheme(scheme).belief is not KalmanBelief:
        raise ValueError(
            f"shadow = {shadow!r} needs a scheme whose twin plans with the EKF prior; "
            f"{scheme!r} does not: allowed () for it"
        )
    return tuple(s for s in SHADOW_SCHEMES if s in shadow)


def default_shadow(scheme: str) -> tuple[str, ...]:
    """The shadows ``reproduce`` scores a scheme against: optimal and energy for REVERB (the
    optimality gap of Algorithm 1 under REVERB's own policy), none for the others."""
    return SHADOW_SCHEMES if scheme == "reverb" else ()


def run_generator(seed: int, run: int) -> np.random.Generator:
    """The Generator of run ``run`` under base seed ``seed``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run,))))


@dataclass
class MonteCarloResult:
    """Per-episode columns (``accumulator.episode_columns``), recorded trajectories, the
    state-space grid.

    ``columns`` holds one array per metric with one entry per run (empty when the columns were
    streamed to ``on_chunk`` instead); ``rows`` gives the same as dicts, for small results.
    """

    scheme: str
    columns: dict[str, np.ndarray]
    trajectories: dict[int, dict[str, np.ndarray]]
    state_space: StateSpaceGrid | None

    def add(self, chunk: ChunkResult) -> None:
        """Keep a chunk's trajectories and add its runs to the state-space grid (the chunks in
        run order, so that the grid's sums are the same on every backend)."""
        self.trajectories |= chunk.trajectories
        if self.state_space is not None and chunk.state_space is not None:
            self.state_space.merge(chunk.state_space)

    @property
    def rows(self) -> list[dict]:
        """The episode table as a list of dicts, one per run."""
        names = list(self.columns)
        lists = [self.columns[n].tolist() for n in names]
        return [dict(zip(names, values, strict=True)) for values in zip(*lists, strict=True)]


@dataclass(frozen=True)
class ChunkTask:
    """Runs ``first`` .. ``first + runs - 1`` of one scheme: everything a worker needs.

    ``controller`` is the controller itself (it must pickle to reach a worker) or what builds
    it on the worker (:func:`~reverb_twin.agents.resolver.portable`); ``record`` holds the runs
    of this chunk whose trajectories are kept; ``state_space`` the two features the grid bins
    over, or None for no grid; ``shadow`` the schedulers each QI is also solved by
    (:func:`check_shadow`).
    """

    scheme: str
    controller: Controller | PortableController
    config: Config
    seed: int
    first: int
    runs: int
    record: tuple[int, ...]
    state_space: tuple[int, int] | None
    shadow: tuple[str, ...] = ()


@dataclass
class ChunkResult:
    """What one chunk returns: its episode columns (one entry per run, in run order), the
    trajectories of its recorded runs (by run index) and its own state-space grid; or the
    ``error`` that stopped its runs (a number not finite, a config the engine refuses), the
    columns then empty. ``seconds`` and ``pid`` say how long it ran, and where."""

    first: int
    runs: int
    columns: dict[str, np.ndarray]
    trajectories: dict[int, dict[str, np.ndarray]]
    state_space: StateSpaceGrid | None
    error: str | None = None
    seconds: float = 0.0
    pid: int = 0

    def checked(self) -> ChunkResult:
        """This result; its error raised as a ValueError if it has one."""
        if self.error is not None:
            raise ValueError(self.error)
        return self


CHUNK_RUNS = 4096
"""Runs stepped side by side, about (:func:`chunk_sizes`), in every Monte Carlo job. Chunks keep
the peak memory of any ``runs`` at that of one chunk plus the results, and give every worker a
share of a large job."""


def chunk_count(runs: int, chunk_runs: int = CHUNK_RUNS) -> int:
    """How many chunks ``runs`` runs go in: the whole number nearest ``runs / chunk_runs`` (half
    up), at least one; each then holds fewer than 1.5 ``chunk_runs`` runs (:func:`chunk_sizes`)."""
    return max(1, (2 * runs + chunk_runs) // (2 * chunk_runs))


def chunk_sizes(runs: int, chunk_runs: int = CHUNK_RUNS) -> list[int]:
    """The sizes of the :func:`chunk_count` chunks ``runs`` runs go in, in run order, as even as
    possible (the larger first).

    A chunk pays a fixed cost whatever its size: its slowest episodes step almost alone to its
    end (under the default config about one in a few thousand runs to the 999-step limit; a
    chunk of 512 runs costs half the CPU of one of 4096). The nearest count keeps that cost per
    run the same at every job size (10^4 runs: 2 chunks of 5000, not 4096 + 4096 + 1808), and
    splits 10^4 runs evenly over 2 workers. The chunks never depend on the workers, so neither
    does any sum over them.
    """
    count = chunk_count(runs, chunk_runs)
    size, larger = divmod(runs, count)
    return [size + 1] * larger + [size] * (count - larger)


_COLUMN_BYTES = 8 * 3  # per column and run: 8 bytes, and copies when merging
_COLUMNS = 14  # 13 metric columns and the run ids, before any shadow's
_TASK_BYTES = 1024  # a ChunkTask and its slot in the task list (a few hundred bytes), rounded up


def _available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes, or None where it cannot be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_memory(
    runs: int,
    config: Config,
    chunk_runs: int = CHUNK_RUNS,
    keep_columns: bool = True,
    workers: int = 1,
    shadow: Sequence[str] = (),
) -> int:
    """Refuse, before any work, a job whose arrays cannot fit in memory; returns its bytes.

    The largest arrays are one chunk's engine state per worker on this machine (per episode:
    belief, readings and the scheduler's (M, D) work arrays) and the results: a few columns per
    run (more with a ``shadow``) when they are kept in memory (``keep_columns``), one chunk's
    when they are streamed; and the list of chunk tasks, one per chunk.
    """
    m, d, k = network_from_config(config).H.shape
    per_episode = 8 * (24 * m * d + 24 * k**2 + 64)
    count = chunk_count(runs, chunk_runs)
    chunk = -(-runs // count)  # the largest
    engines = min(workers, count)
    kept = runs if keep_columns else chunk
    per_run = _COLUMN_BYTES * (_COLUMNS + len(shadow_columns(shadow)))
    needed = kept * per_run + engines * chunk * per_episode + count * _TASK_BYTES
    available = _available_memory()
    if available is not None and needed > 0.8 * available:
        raise out_of_range(
            "runs",
            runs,
            f"up to about {int(0.8 * available / per_run):,} runs per call kept in memory "
            f"({runs} need about {needed / 2**30:.1f} GiB, more than this machine has free, "
            f"{available / 2**30:.1f} GiB; stream the chunks (on_chunk), or split a larger job "
            "with run_offset)",
        )
    return needed


def chunk_tasks(
    scheme: str,
    controller: Controller | PortableController,
    config: Config,
    runs: int,
    seed: int = 0,
    record: Iterable[int] = (0,),
    run_offset: int = 0,
    chunk_runs: int | None = None,
    state_space: tuple[int, int] | None = (0, 1),
    shadow: Sequence[str] = (),
) -> list[ChunkTask]:
    """The chunks of runs run_offset .. run_offset + runs - 1, in run order, of about
    ``chunk_runs`` runs each (default :data:`CHUNK_RUNS`; :func:`chunk_sizes`). A run's numbers
    depend on its index alone, so the chunking never changes them."""
    check_runs(runs)
    shadow = check_shadow(scheme, shadow)
    chunk_runs = check_runs(CHUNK_RUNS if chunk_runs is None else chunk_runs)
    record = sorted(set(record))
    sizes = chunk_sizes(runs, chunk_runs)
    firsts = accumulate(sizes[:-1], initial=run_offset)
    return [
        ChunkTask(
            scheme,
            controller,
            config,
            seed,
            first,
            size,
            tuple(r for r in record if first <= r < first + size),
            state_space,
            shadow,
        )
        for first, size in zip(firsts, sizes, strict=True)
    ]


def run_chunk(task: ChunkTask) -> ChunkResult:
    """Run one chunk to the end of its episodes, as one batch (a worker's task). A ValueError
    of its runs comes back as the result's ``error``: a calibration records it and goes on, the
    others raise it (:meth:`ChunkResult.checked`).

    The chunk runs on one BLAS thread: the policy's batched matrix products are too small for
    OpenBLAS's pool, whose threads spin against the engine and the other workers (a 10^4-run
    REVERB job took 2.2x the CPU with the default pool on 2 cores).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _timed_chunk(task)


def _timed_chunk(task: ChunkTask) -> ChunkResult:
    started = time.perf_counter()
    controller = task.controller
    if isinstance(controller, PortableController):
        controller = controller.build(task.scheme, task.config)
    try:
        engine = TwinEngine(task.config, task.scheme, n_episodes=task.runs)
        features = task.state_space
        grid = None if features is None else StateSpaceGrid.over(engine.plant, features)
        columns, trajectories = _run_chunk(
            engine, controller, task.seed, task.first, task.record, grid, task.shadow
        )
    except ValueError as err:
        seconds = time.perf_counter() - started
        return ChunkResult(task.first, task.runs, {}, {}, None, str(err), seconds, os.getpid())
    seconds = time.perf_counter() - started
    return ChunkResult(
        task.first, task.runs, columns, trajectories, grid, None, seconds, os.getpid()
    )


def joined_columns(results: Sequence[ChunkResult]) -> dict[str, np.ndarray]:
    """The episode columns of chunk results in run order, joined; the first error raised."""
    parts = [r.checked().columns for r in results]
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]} if parts else {}


def _arrivals(
    jobs: Sequence[Sequence[ChunkTask]], backend: Backend | None
) -> Iterator[tuple[int, int, ChunkResult]]:
    """The chunks of many jobs on ``backend`` at once (None: one after another in this
    process), as ``(job index, chunk index in the job, result)`` in finishing order."""
    tasks = [task for job in jobs for task in job]
    owner = [(j, i) for j, job in enumerate(jobs) for i in range(len(job))]
    if backend is None:
        results: Iterable[tuple[int, ChunkResult]] = (
            (n, run_chunk(t)) for n, t in enumerate(tasks)
        )
    else:
        results = backend.run_unordered(run_chunk, tasks)
    for n, result in results:
        j, i = owner[n]
        yield j, i, result


def run_jobs(
    jobs: Sequence[Sequence[ChunkTask]], backend: Backend | None
) -> Iterator[tuple[int, list[ChunkResult]]]:
    """The chunks of many jobs (each a list of :func:`chunk_tasks`) on ``backend`` at once, so
    that every worker stays busy; yields ``(job index, its results in run order)`` as each
    job's last chunk arrives."""
    arrived: dict[int, dict[int, ChunkResult]] = {j: {} for j, job in enumerate(jobs) if job}
    for j, i, result in _arrivals(jobs, backend):
        arrived[j][i] = result
        if len(arrived[j]) == len(jobs[j]):
            done = arrived.pop(j)
            yield j, [done[k] for k in range(len(done))]


def in_job_order(
    arrivals: Iterable[tuple[int, int, ChunkResult]],
) -> Iterator[tuple[int, int, ChunkResult]]:
    """``(job, chunk index, result)`` triples in any order -> the same, each job's chunks in
    their order: a chunk that arrives before an earlier one of its job waits for it."""
    waiting: dict[int, dict[int, ChunkResult]] = {}
    following: dict[int, int] = {}
    for j, i, result in arrivals:
        mine = waiting.setdefault(j, {})
        mine[i] = result
        k = following.get(j, 0)
        while k in mine:
            yield j, k, mine.pop(k)
            k += 1
        following[j] = k


def stream_jobs(
    jobs: Sequence[Sequence[ChunkTask]],
    backend: Backend | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    desc: str | None = None,
) -> Iterator[tuple[int, ChunkResult]]:
    """Run the chunks of many jobs on ``backend`` at once (None: one after another in this
    process) and yield ``(job index, result)``, each job's chunks in run order as soon as its
    earlier ones have arrived, with one progress bar over all the runs (``desc``: its label,
    by default the first job's scheme). A chunk's error is raised as it arrives.

    All jobs share the workers, so a job of a few chunks never leaves one idle. With ``log``, a
    run of jobs expected to take over a minute says how long, after its first chunk.
    """
    runs = sum(t.runs for job in jobs for t in job)
    workers = 1 if backend is None else backend.workers
    first = next(t for job in jobs for t in job)
    # At most one refresh a second: in a log file (no terminal) every refresh is a new line.
    bar = tqdm(
        total=runs,
        desc=f"{desc or first.scheme:>11}",
        unit="run",
        disable=not progress,
        dynamic_ncols=True,
        mininterval=1.0,
    )

    def arrived(
        triples: Iterable[tuple[int, int, ChunkResult]],
    ) -> Iterator[tuple[int, int, ChunkResult]]:
        first_to_arrive = True  # not bar.n, which a disabled bar (--quiet) leaves at 0
        for j, i, result in triples:
            if log is not None and first_to_arrive and result.runs < runs:
                # From the chunk's own seconds: the time since the start holds the workers'
                # start-up, which does not recur (in a fresh venv, many seconds of compiling).
                left = result.seconds * (runs - result.runs) / result.runs / workers
                if left > 60:
                    log(f"{desc or first.scheme}: {runs:,} runs, about {left / 60:.0f} min to go")
            first_to_arrive = False
            bar.update(result.runs)
            yield j, i, result

    with bar:
        for j, _, result in in_job_order(arrived(_arrivals(jobs, backend))):
            yield j, result.checked()


def state_space_grid(
    scheme: str, plant: Plant, features: tuple[int, int] = (0, 1)
) -> StateSpaceGrid | None:
    """The empty grid of a job whose agent asks for accuracy (REVERB), over two features of a
    plant that has two; None for the others."""
    if get_scheme(scheme).requests_accuracy and state_dim(plant) >= 2:
        return StateSpaceGrid.over(plant, features)
    return None


def run_monte_carlo(
    scheme: str,
    controller: Controller,
    config: Config,
    runs: int,
    seed: int = 0,
    record: Sequence[int] = (0,),
    progress: bool = True,
    run_offset: int = 0,
    chunk_runs: int | None = None,
    log: Callable[[str], None] | None = None,
    state_space: tuple[int, int] = (0, 1),
    backend: Backend | None = None,
    on_chunk: Callable[[dict[str, np.ndarray]], None] | None = None,
    shadow: Sequence[str] = (),
) -> MonteCarloResult:
    """Run ``runs`` episodes (indices run_offset .. run_offset + runs - 1) of ``scheme``.

    The runs go in chunks of about ``chunk_runs`` (default :data:`CHUNK_RUNS`), on
    ``backend`` (None: in this process); a
    run's numbers depend only on its index, so the result equals one batch of all runs, and the
    chunks are merged in run order, so it is the same on every backend (a PPO policy travels
    to the workers as its file's bytes, :func:`~reverb_twin.agents.resolver.portable`; any
    other controller must pickle). With ``on_chunk``, each
    chunk's columns go to it in run order and are not kept (the result's ``columns`` stay
    empty), so memory holds one chunk's whatever ``runs`` is. With ``log``, a job expected to
    take over a minute says how long. ``state_space`` names the two features (by index) whose
    bins the grid of Fig. 3(d)-(f) sums over. ``shadow`` names the schedulers that solve each QI's
    problem again without acting on it (:func:`check_shadow`; e.g. ``("optimal", "energy")``):
    the columns of :func:`~reverb_twin.stats.columns.shadow_columns` follow the others,
    and the recorded trajectories hold each shadow's choice per QI.
    """
    check_runs(runs)
    shadow = check_shadow(scheme, shadow)
    chunk_runs = check_runs(CHUNK_RUNS if chunk_runs is None else chunk_runs)
    workers = 1 if backend is None else backend.workers
    check_memory(
        runs, config, chunk_runs, keep_columns=on_chunk is None, workers=workers, shadow=shadow
    )
    plant = TwinEngine(config, scheme, n_episodes=1).plant  # also refuses a bad scheme or config
    grid = state_space_grid(scheme, plant, state_space)
    tasks = chunk_tasks(
        scheme,
        controller if backend is None else portable(controller),
        config,
        runs,
        seed,
        record,
        run_offset,
        chunk_runs,
        None if grid is None else grid.features,
        shadow,
    )
    result = MonteCarloResult(scheme, {}, {}, grid)
    kept: list[ChunkResult] = []
    for _, chunk in stream_jobs([tasks], backend, progress, log):
        if on_chunk is None:
            kept.append(chunk)
        else:
            on_chunk(chunk.columns)
        result.add(chunk)
    result.columns = joined_columns(kept)
    return result


def _run_chunk(
    engine: TwinEngine,
    controller: Controller,
    seed: int,
    run_offset: int,
    record: Sequence[int],
    grid: StateSpaceGrid | None,
    shadow: tuple[str, ...] = (),
) -> tuple[dict[str, np.ndarray], dict[int, dict[str, np.ndarray]]]:
    """Run episodes run_offset .. run_offset + engine.n - 1 to their end, one batch."""
    runs = engine.n
    run_ids = np.arange(run_offset, run_offset + runs)
    rngs = EpisodeStreams([run_generator(seed, int(r)) for r in run_ids])
    obs = engine.reset(np.arange(runs), rngs)
    tally = EpisodeAccumulator(runs, engine.plant, engine.config.channel.max_latency_s)
    # Each shadow's twin: the same network, channel and power limit, another scheduler.
    shadows = {
        s: DigitalTwin(engine.config, s, network=engine.twin.network, plant=engine.plant)
        for s in shadow
    }
    shadow_tally = ShadowAccumulator(runs, shadow)
    recorded = {int(r) - run_offset for r in record if run_offset <= r < run_offset + runs}
    traces: dict[int, dict[str, list]] = {i: {} for i in recorded}
    active = np.arange(runs)
    while active.size:
        action = controller.act(obs[active])
        try:
            out = engine.step(action, rngs[active], active)
        except NonFiniteError as err:
            raise ValueError(
                f"{engine.scheme}, run {run_offset + err.episode}, QI {err.qi}: the "
                f"{err.quantity} is not finite; nothing of this scheme is saved (check the "
                "config's channel and noise values)"
            ) from None
        obs[active] = out.observation
        info = out.info
        tally.add(active, info, out.reward, out.env_reward)
        choices = {s: _shadow_choice(twin, info) for s, twin in shadows.items()}
        if shadows:
            shadow_tally.add(
                active,
                info["power"],
                info["requirement_met"],
                {s: c.power for s, c in choices.items()},
                {s: c.met for s, c in choices.items()},
            )
        if grid is not None:
            asks = (info["xi2_bar"] < engine.twin.xi2).any(axis=1)
            grid.add(info["true_state"], info["xi2_bar"], info["mask"].sum(axis=1), asks)
        positions = np.flatnonzero(np.isin(active, list(recorded)))
        if positions.size:
            arrays = _trace_arrays(info, engine, choices)
            for pos in positions:
                trace = traces[int(active[pos])]
                for key, values in arrays.items():
                    trace.setdefault(key, []).append(values[pos])
        done = out.terminated | out.truncated
        active = active[~done]
    columns = tally.columns(engine.scheme, run_ids, seed) | shadow_tally.columns()
    _check_finite(engine.scheme, columns)
    trajectories = {
        int(run_ids[i]): {k: np.asarray(v) for k, v in t.items()} for i, t in traces.items()
    }
    return columns, trajectories


@dataclass(frozen=True)
class ShadowChoice:
    """What a shadow scheduler chose on one QI of each stepped episode, never acted on."""

    order: np.ndarray  # (n, C) its SAs, -1 padded
    power: np.ndarray  # (n,) their Lemma 1 power [W]
    met: np.ndarray  # (n,) bool: its posterior meets xi_bar^2


def _shadow_choice(twin: DigitalTwin, info: dict[str, np.ndarray]) -> ShadowChoice:
    """Schedule the QI the run's twin just planned (its prior and xi_bar^2) with ``twin``."""
    xi2_bar = info["xi2_bar"]
    # rng None: the shadow schedulers (SHADOW_SCHEMES) draw nothing.
    chosen = twin.schedule(info["prior_cov"], xi2_bar, rng=None)
    met = meets_requirement(chosen.posterior, xi2_bar)
    return ShadowChoice(chosen.order, twin.scheduled_power(chosen.mask), met)


def _trace_arrays(
    info: dict[str, np.ndarray], engine: TwinEngine, choices: dict[str, ShadowChoice]
) -> dict[str, np.ndarray]:
    """What a recorded trajectory keeps of one QI, for every stepped episode (rows).

    Besides the states and the belief: which SAs the scheme chose (``order``, (C,), -1 padded;
    their features are the network's ``measures`` rows), the power of each (``order_power``,
    NaN padded), the prior it planned with and whether it met xi_bar^2; and for each shadow s
    its choice on the same QI (``shadow_<s>_order``, ``shadow_<s>_power``, ``shadow_<s>_met``).
    """
    n, k = info["true_state"].shape
    order = info["order"]
    sa_power = engine.twin.sensor_power
    arrays = {
        "true_state": info["true_state"],
        "mean": info["belief_mean"],
        "variance": info["belief_variance"],
        "xi2_bar": info["xi2_bar"],
        "action": info["action"],
        "eta": info["eta"] if "eta" in info else np.full((n, k), np.nan),
        "mask": info["mask"],
        "power": info["power"],
        "order": order,
        "order_power": np.where(order >= 0, sa_power[np.maximum(order, 0)], np.nan),
        "prior_cov": info["prior_cov"],
        "requirement_met": info["requirement_met"],
    }
    for s, choice in choices.items():
        arrays[f"shadow_{s}_order"] = choice.order
        arrays[f"shadow_{s}_power"] = choice.power
        arrays[f"shadow_{s}_met"] = choice.met
    return arrays


def _check_finite(scheme: str, columns: dict[str, np.ndarray]) -> None:
    """Refuse results that hold a non-finite number, before anything is saved."""
    for name, values in columns.items():
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            i = int(np.flatnonzero(~np.isfinite(values))[0])
            raise ValueError(
                f"{scheme}, run {int(columns['run'][i])}: {name} is {values[i]}, not finite; "
                "nothing of this scheme is saved (check the config's channel and noise values)"
            )
