"""The work a sweep hands to its workers: train one policy; evaluate one point, scheme and
training seed over a range of runs.

Tasks are plain picklable dataclasses and the functions that run them live at module level, so
any backend can ship them (:mod:`reverb_twin.simulation.backends`). Workers only compute and
return: a trained policy comes back as the bytes of its safe policy file, an evaluation as its
episode columns. A task's result depends on the task alone, whatever worker runs it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reverb_twin.core.config.schema import Config

TASK_RUNS = 16_384
"""Runs per evaluation task at most: a point of many runs is split so that every worker gets a
share. The split depends on ``runs`` alone, so results do not depend on the worker count."""


@dataclass(frozen=True)
class TrainTask:
    """Train ``scheme``'s PPO policy under ``config`` with training seed ``seed``."""

    fingerprint: str
    scheme: str
    seed: int
    config: Config


@dataclass(frozen=True)
class EvalTask:
    """Monte Carlo runs ``first .. first + runs - 1`` (base seed ``eval_seed``) of one point,
    scheme and training seed. ``policy`` holds a policy file's bytes; None: the heuristic."""

    point: int
    scheme: str
    seed: int
    config: Config
    first: int
    runs: int
    eval_seed: int
    policy: bytes | None
    shadow: tuple[str, ...] = ()  # schedulers scored on the runs' own QIs (the optimality gap)


def train_policy(task: TrainTask) -> bytes:
    """The trained policy, as the bytes of its policy file."""
    from reverb_twin.agents.ppo import train  # local: torch only where training runs

    return train(task.scheme, task.config, seed=task.seed, progress=False).to_bytes()


def run_episodes(task: EvalTask) -> dict[str, np.ndarray]:
    """The episode columns (``accumulator.episode_columns``) of the task's runs."""
    from reverb_twin.agents import EnergyPumpingController
    from reverb_twin.agents.policy_file import policy_from_bytes
    from reverb_twin.simulation.montecarlo import run_monte_carlo

    if task.policy is None:
        controller = EnergyPumpingController(task.scheme, task.config)
    else:
        name = f"the {task.scheme} policy of seed {task.seed}"
        controller = policy_from_bytes(task.policy, task.config, task.scheme, name)
    result = run_monte_carlo(
        task.scheme,
        controller,
        task.config,
        task.runs,
        seed=task.eval_seed,
        record=(),
        progress=False,
        run_offset=task.first,
        shadow=task.shadow,
    )
    return result.columns


def run_ranges(runs: int, size: int | None = None) -> list[tuple[int, int]]:
    """``(first, count)`` of each evaluation task of a point of ``runs`` runs, ``size`` runs
    each at most (default :data:`TASK_RUNS`)."""
    size = size or TASK_RUNS
    return [(first, min(size, runs - first)) for first in range(0, runs, size)]
