"""Monte Carlo runs of one scheme and controller, as one vectorized batch (paper Sec. V).

R episodes run side by side through the batched engine. Run r of base seed S draws from its own
Generator, ``SeedSequence(S, spawn_key=(r,))``, so a run is reproducible by its index and every
scheme starts run r from the same initial state. A run of a plant whose episodes end at the goal
stops there (and stops being stepped); the others run to the step limit. Per-episode metrics
follow DESIGN.md (:mod:`reverb_twin.experiments.accumulator`); chosen runs also keep their full
trajectory, and for the schemes whose agent asks for accuracy (REVERB) the requested accuracy
and the number of SAs are binned over two features (:class:`StateSpaceGrid`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from reverb_twin.agents.base import Controller
from reverb_twin.config import Config
from reverb_twin.envs.engine import TwinEngine
from reverb_twin.experiments.accumulator import EpisodeAccumulator
from reverb_twin.experiments.storage import STATE_SPACE_ARRAYS
from reverb_twin.plants.base import Plant, feature_names, state_dim
from reverb_twin.schemes import get_scheme
from reverb_twin.sensors import network_from_config
from reverb_twin.twin import NonFiniteError

STATE_SPACE_BINS = (24, 24)
"""Bins of the two-feature aggregation of Fig. 3(d)-(f), kept for the schemes whose agent asks
for accuracy (REVERB)."""


def check_runs(runs: int) -> int:
    """A clear error for a run count that is not a positive integer."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs = {runs!r} is out of range: allowed [1, inf)")
    return runs


def run_generator(seed: int, run: int) -> np.random.Generator:
    """The Generator of run ``run`` under base seed ``seed``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run,))))


@dataclass
class StateSpaceGrid:
    """Sums over bins of two features (x, y) of the requested std of each and the SAs selected
    per QI: the data of Fig. 3(d)-(f)."""

    features: tuple[int, int]
    feature_names: tuple[str, str]
    x_edges: np.ndarray
    y_edges: np.ndarray
    count: np.ndarray = field(init=False)
    sum_std_x: np.ndarray = field(init=False)
    sum_std_y: np.ndarray = field(init=False)
    sum_sensors: np.ndarray = field(init=False)

    @classmethod
    def over(cls, plant: Plant, features: tuple[int, int] = (0, 1)) -> StateSpaceGrid:
        """A grid over two of the plant's features, spanning their bounds."""
        names = feature_names(plant)
        i, j = features
        return cls(
            features,
            (names[i], names[j]),
            np.linspace(plant.low[i], plant.high[i], STATE_SPACE_BINS[0] + 1),
            np.linspace(plant.low[j], plant.high[j], STATE_SPACE_BINS[1] + 1),
        )

    def __post_init__(self) -> None:
        shape = (len(self.x_edges) - 1, len(self.y_edges) - 1)
        for name in ("count", "sum_std_x", "sum_std_y", "sum_sensors"):
            setattr(self, name, np.zeros(shape))

    def _bin(self, edges: np.ndarray, values: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(edges, values, side="right") - 1, 0, len(edges) - 2)

    def add(self, state: np.ndarray, xi2_bar: np.ndarray, n_sensors: np.ndarray) -> None:
        fx, fy = self.features
        cell = (self._bin(self.x_edges, state[:, fx]), self._bin(self.y_edges, state[:, fy]))
        np.add.at(self.count, cell, 1)
        np.add.at(self.sum_std_x, cell, np.sqrt(xi2_bar[:, fx]))
        np.add.at(self.sum_std_y, cell, np.sqrt(xi2_bar[:, fy]))
        np.add.at(self.sum_sensors, cell, n_sensors)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays of ``state_space.npz``."""
        values = {name: getattr(self, name) for name in STATE_SPACE_ARRAYS[1:]}
        return {"feature_names": np.array(self.feature_names), **values}


@dataclass
class MonteCarloResult:
    """Per-episode columns (``accumulator.episode_columns``), recorded trajectories, the
    state-space grid.

    ``columns`` holds one array per metric with one entry per run; ``rows`` gives the same as
    dicts, for small results.
    """

    scheme: str
    columns: dict[str, np.ndarray]
    trajectories: dict[int, dict[str, np.ndarray]]
    state_space: StateSpaceGrid | None

    @property
    def rows(self) -> list[dict]:
        names = list(self.columns)
        lists = [self.columns[n].tolist() for n in names]
        return [dict(zip(names, values, strict=True)) for values in zip(*lists, strict=True)]


_TRAJECTORY_KEYS = ("true_state", "mean", "variance", "xi2_bar", "action", "eta", "mask", "power")

CHUNK_RUNS = 4096
"""Runs stepped side by side at most. Larger batches gain little speed and cost memory in
proportion; chunks keep the peak memory of any ``runs`` at that of one chunk plus the results."""

_COLUMN_BYTES = 8 * 14 * 3  # 13 metric columns of 8 bytes, the run ids, and copies when merging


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


def check_memory(runs: int, config: Config, chunk_runs: int = CHUNK_RUNS) -> int:
    """Refuse, before any work, a job whose arrays cannot fit in memory; returns its bytes.

    The largest arrays are the results (a few columns per run) and one chunk's engine state
    (per episode: belief, readings and the scheduler's (M, D) work arrays).
    """
    m, d, k = network_from_config(config).H.shape
    per_episode = 8 * (24 * m * d + 24 * k**2 + 64)
    needed = runs * _COLUMN_BYTES + min(runs, chunk_runs) * per_episode
    available = _available_memory()
    if available is not None and needed > 0.8 * available:
        raise ValueError(
            f"runs = {runs} needs about {needed / 2**30:.1f} GiB, more than this machine has "
            f"free ({available / 2**30:.1f} GiB): allowed up to about "
            f"{int(0.8 * available / _COLUMN_BYTES):,} runs per call; split a larger job "
            "with run_offset"
        )
    return needed


def run_monte_carlo(
    scheme: str,
    controller: Controller,
    config: Config,
    runs: int,
    seed: int = 0,
    record: Sequence[int] = (0,),
    progress: bool = True,
    run_offset: int = 0,
    chunk_runs: int = CHUNK_RUNS,
    log: Callable[[str], None] | None = None,
    state_space: tuple[int, int] = (0, 1),
) -> MonteCarloResult:
    """Run ``runs`` episodes (indices run_offset .. run_offset + runs - 1) of ``scheme``.

    The runs go in chunks of at most ``chunk_runs``; a run's numbers depend only on its index,
    so the result equals one batch of all runs. With ``log``, a job expected to take over a
    minute says how long, after its first chunk. ``state_space`` names the two features (by
    index) whose bins the grid of Fig. 3(d)-(f) sums over.
    """
    check_runs(runs)
    check_runs(chunk_runs)
    check_memory(runs, config, chunk_runs)
    engine = TwinEngine(config, scheme, n_episodes=min(runs, chunk_runs))
    grid = None
    if get_scheme(scheme).requests_accuracy and state_dim(engine.plant) >= 2:
        grid = StateSpaceGrid.over(engine.plant, state_space)
    # At most one refresh a second: in a log file (no terminal) every refresh is a new line.
    bar = tqdm(
        total=runs,
        desc=f"{scheme:>11}",
        unit="run",
        disable=not progress,
        dynamic_ncols=True,
        mininterval=1.0,
    )
    parts: list[dict[str, np.ndarray]] = []
    trajectories: dict[int, dict[str, np.ndarray]] = {}
    started = time.perf_counter()
    with bar:
        for first in range(run_offset, run_offset + runs, chunk_runs):
            n = min(chunk_runs, run_offset + runs - first)
            if n != engine.n:
                engine = TwinEngine(config, scheme, n_episodes=n)
            columns, traces = _run_chunk(engine, controller, seed, first, record, grid, bar)
            parts.append(columns)
            trajectories |= traces
            if log is not None and first == run_offset and n < runs:
                left = (time.perf_counter() - started) * (runs - n) / n
                if left > 60:
                    log(f"{scheme}: {runs:,} runs, about {left / 60:.0f} min to go")
    columns = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return MonteCarloResult(scheme, columns, trajectories, grid)


def _run_chunk(
    engine: TwinEngine,
    controller: Controller,
    seed: int,
    run_offset: int,
    record: Sequence[int],
    grid: StateSpaceGrid | None,
    bar: tqdm,
) -> tuple[dict[str, np.ndarray], dict[int, dict[str, np.ndarray]]]:
    """Run episodes run_offset .. run_offset + engine.n - 1 to their end, one batch."""
    runs = engine.n
    run_ids = np.arange(run_offset, run_offset + runs)
    rngs = [run_generator(seed, int(r)) for r in run_ids]
    obs = engine.reset(np.arange(runs), rngs)
    tally = EpisodeAccumulator(runs, engine.plant, engine.config.channel.max_latency_s)
    recorded = {int(r) - run_offset for r in record if run_offset <= r < run_offset + runs}
    traces: dict[int, dict[str, list]] = {i: {k: [] for k in _TRAJECTORY_KEYS} for i in recorded}
    active = np.arange(runs)
    while active.size:
        action = controller.act(obs[active])
        try:
            out = engine.step(action, [rngs[i] for i in active], active)
        except NonFiniteError as err:
            raise ValueError(
                f"{engine.scheme}, run {run_offset + err.episode}, QI {err.qi}: the "
                f"{err.quantity} is not finite; nothing of this scheme is saved (check the "
                "config's channel and noise values)"
            ) from None
        obs[active] = out.observation
        info = out.info
        tally.add(active, info, out.reward, out.env_reward)
        if grid is not None:
            grid.add(info["true_state"], info["xi2_bar"], info["mask"].sum(axis=1))
        for pos in np.flatnonzero(np.isin(active, list(recorded))):
            _record(traces[int(active[pos])], info, pos, engine.k)
        done = out.terminated | out.truncated
        active = active[~done]
        bar.update(int(done.sum()))
    columns = tally.columns(engine.scheme, run_ids, seed)
    _check_finite(engine.scheme, columns)
    trajectories = {
        int(run_ids[i]): {k: np.asarray(v) for k, v in t.items()} for i, t in traces.items()
    }
    return columns, trajectories


def _check_finite(scheme: str, columns: dict[str, np.ndarray]) -> None:
    """Refuse results that hold a non-finite number, before anything is saved."""
    for name, values in columns.items():
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            i = int(np.flatnonzero(~np.isfinite(values))[0])
            raise ValueError(
                f"{scheme}, run {int(columns['run'][i])}: {name} is {values[i]}, not finite; "
                "nothing of this scheme is saved (check the config's channel and noise values)"
            )


def _record(trace: dict[str, list], info: dict[str, np.ndarray], pos: int, k: int) -> None:
    trace["true_state"].append(info["true_state"][pos])
    trace["mean"].append(info["belief_mean"][pos])
    trace["variance"].append(info["belief_variance"][pos])
    trace["xi2_bar"].append(info["xi2_bar"][pos])
    trace["action"].append(info["action"][pos])
    trace["eta"].append(info["eta"][pos] if "eta" in info else np.full(k, np.nan))
    trace["mask"].append(info["mask"][pos])
    trace["power"].append(info["power"][pos])
