"""Monte Carlo runs of one scheme and controller, as one vectorized batch (paper Sec. V).

R episodes run side by side through the batched engine. Run r of base seed S draws from its own
Generator, ``SeedSequence(S, spawn_key=(r,))``, so a run is reproducible by its index and every
scheme starts run r from the same initial state. A run that reaches the goal stops at
termination (and stops being stepped); the others count up to the step limit and are flagged as
failures. Per-episode metrics follow DESIGN.md; chosen runs also keep their full trajectory, and
for REVERB the requested accuracy and number of SAs are binned over (position, velocity).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from reverb_twin.agents.base import Controller
from reverb_twin.config import Config
from reverb_twin.envs.engine import TwinEngine
from reverb_twin.experiments.storage import STATE_SPACE_ARRAYS

STATE_SPACE_BINS = (24, 24)
"""Grid of the (position, velocity) aggregation of Fig. 3(d)-(f)."""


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
    """Sums over (position, velocity) bins of the requested std and the SAs selected per QI."""

    position_edges: np.ndarray
    velocity_edges: np.ndarray
    count: np.ndarray = field(init=False)
    sum_std_position: np.ndarray = field(init=False)
    sum_std_velocity: np.ndarray = field(init=False)
    sum_sensors: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        shape = (len(self.position_edges) - 1, len(self.velocity_edges) - 1)
        for name in ("count", "sum_std_position", "sum_std_velocity", "sum_sensors"):
            setattr(self, name, np.zeros(shape))

    def add(self, state: np.ndarray, xi2_bar: np.ndarray, n_sensors: np.ndarray) -> None:
        i = np.clip(
            np.searchsorted(self.position_edges, state[:, 0], side="right") - 1,
            0,
            self.count.shape[0] - 1,
        )
        j = np.clip(
            np.searchsorted(self.velocity_edges, state[:, 1], side="right") - 1,
            0,
            self.count.shape[1] - 1,
        )
        np.add.at(self.count, (i, j), 1)
        np.add.at(self.sum_std_position, (i, j), np.sqrt(xi2_bar[:, 0]))
        np.add.at(self.sum_std_velocity, (i, j), np.sqrt(xi2_bar[:, 1]))
        np.add.at(self.sum_sensors, (i, j), n_sensors)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays of ``state_space.npz``."""
        return {name: getattr(self, name) for name in STATE_SPACE_ARRAYS}


@dataclass
class MonteCarloResult:
    """Per-episode rows (``metrics.EPISODE_COLUMNS``), recorded trajectories, state-space grid."""

    scheme: str
    rows: list[dict]
    trajectories: dict[int, dict[str, np.ndarray]]
    state_space: StateSpaceGrid | None


_TRAJECTORY_KEYS = ("true_state", "mean", "variance", "xi2_bar", "force", "eta", "mask", "power")


def run_monte_carlo(
    scheme: str,
    controller: Controller,
    config: Config,
    runs: int,
    seed: int = 0,
    record: Sequence[int] = (0,),
    progress: bool = True,
    run_offset: int = 0,
) -> MonteCarloResult:
    """Run ``runs`` episodes (indices run_offset .. run_offset + runs - 1) of ``scheme``."""
    check_runs(runs)
    engine = TwinEngine(config, scheme, n_episodes=runs)
    run_ids = np.arange(run_offset, run_offset + runs)
    rngs = [run_generator(seed, int(r)) for r in run_ids]
    obs = engine.reset(np.arange(runs), rngs)
    env_return, shaped_return = np.zeros(runs), np.zeros(runs)
    success = np.zeros(runs, dtype=bool)
    recorded = {int(r) - run_offset for r in record if run_offset <= r < run_offset + runs}
    traces: dict[int, dict[str, list]] = {i: {k: [] for k in _TRAJECTORY_KEYS} for i in recorded}
    grid = None
    if scheme == "reverb":
        grid = StateSpaceGrid(
            np.linspace(engine.plant.low[0], engine.plant.high[0], STATE_SPACE_BINS[0] + 1),
            np.linspace(engine.plant.low[1], engine.plant.high[1], STATE_SPACE_BINS[1] + 1),
        )
    active = np.arange(runs)
    # At most one refresh a second: in a log file (no terminal) every refresh is a new line.
    bar = tqdm(
        total=runs,
        desc=f"{scheme:>11}",
        unit="run",
        disable=not progress,
        dynamic_ncols=True,
        mininterval=1.0,
    )
    while active.size:
        action = controller.act(obs[active])
        out = engine.step(action, [rngs[i] for i in active], active)
        obs[active] = out.observation
        env_return[active] += out.env_reward
        shaped_return[active] += out.reward
        info = out.info
        if grid is not None:
            grid.add(info["true_state"], info["xi2_bar"], info["selected"].sum(axis=1))
        for pos in np.flatnonzero(np.isin(active, list(recorded))):
            _record(traces[int(active[pos])], info, pos, engine.k)
        success[active[out.terminated]] = True
        done = out.terminated | out.truncated
        active = active[~done]
        bar.update(int(done.sum()))
    bar.close()
    rows = _episode_rows(scheme, engine, run_ids, seed, success, env_return, shaped_return)
    trajectories = {
        int(run_ids[i]): {k: np.asarray(v) for k, v in t.items()} for i, t in traces.items()
    }
    return MonteCarloResult(scheme=scheme, rows=rows, trajectories=trajectories, state_space=grid)


def _record(trace: dict[str, list], info: dict[str, np.ndarray], pos: int, k: int) -> None:
    trace["true_state"].append(info["true_state"][pos])
    trace["mean"].append(info["belief_mean"][pos])
    trace["variance"].append(info["belief_variance"][pos])
    trace["xi2_bar"].append(info["xi2_bar"][pos])
    trace["force"].append(info["force"][pos])
    trace["eta"].append(info["eta"][pos] if "eta" in info else np.full(k, np.nan))
    trace["mask"].append(info["selected"][pos])
    trace["power"].append(info["power"][pos])


def _episode_rows(
    scheme: str,
    engine: TwinEngine,
    run_ids: np.ndarray,
    seed: int,
    success: np.ndarray,
    env_return: np.ndarray,
    shaped_return: np.ndarray,
) -> list[dict]:
    t = engine.twin.tallies
    steps = np.maximum(t.steps, 1)
    rmse = np.sqrt(t.squared_error / steps[:, None])
    return [
        {
            "scheme": scheme,
            "run": int(run_ids[i]),
            "seed": int(seed),
            "success": int(success[i]),
            "steps": int(t.steps[i]),
            "power_sum_w": float(t.power_sum[i]),
            "energy_j": float(t.energy[i]),
            "sensors_per_qi": float(t.sensors_sum[i] / steps[i]),
            "rmse_position": float(rmse[i, 0]),
            "rmse_velocity": float(rmse[i, 1]),
            "requirement_share": float(t.requirement_met[i] / steps[i]),
            "env_return": float(env_return[i]),
            "shaped_return": float(shaped_return[i]),
        }
        for i in range(len(run_ids))
    ]
