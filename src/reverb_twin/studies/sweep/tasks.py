"""The training a sweep hands to its workers: one policy per fingerprint, scheme and seed.

A task is a plain picklable dataclass and the function that runs it lives at module level, so
any backend can ship it (:mod:`reverb_twin.simulation.backends`). A worker only computes and
returns: a trained policy comes back as the bytes of its safe policy file. The evaluations are
Monte Carlo chunks like every other (:func:`reverb_twin.simulation.montecarlo.run_jobs`).
"""

from __future__ import annotations

from dataclasses import dataclass

from reverb_twin.core.config.schema import Config


@dataclass(frozen=True)
class TrainTask:
    """Train ``scheme``'s PPO policy under ``config`` with training seed ``seed``."""

    fingerprint: str
    scheme: str
    seed: int
    config: Config


def train_policy(task: TrainTask) -> bytes:
    """The trained policy, as the bytes of its policy file."""
    from reverb_twin.agents.ppo import train  # local: torch only where training runs

    return train(task.scheme, task.config, seed=task.seed, progress=False).to_bytes()
