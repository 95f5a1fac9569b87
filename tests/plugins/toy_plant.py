"""A toy linear plant with K = 3 features, as a user would add one: it keeps the layers above
the core generic (a feature dropped or a Mountain Car assumption shows up as a failure).

    s' = A s + B u,   A = [[1, dt, 0], [0, 1, dt], [0, 0, 0.9]],   B = [0, 0, dt]

Registered as ``toy3`` when imported, with its default config ``toy3.toml`` beside this file.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np

from reverb_twin.core.plants import PLANTS
from reverb_twin.core.plants.base import Feature
from reverb_twin.core.random_streams import RandomSource, uniform


class ToyLinear:
    name: ClassVar[str] = "toy3"
    features: ClassVar[tuple[Feature, ...]] = (
        Feature("place", "m"),
        Feature("speed", "m/s"),
        Feature("push", "m/s2"),
    )
    action_low: ClassVar[tuple[float, ...]] = (-1.0,)
    action_high: ClassVar[tuple[float, ...]] = (1.0,)
    max_episode_steps: ClassVar[int] = 40
    terminates_at_goal: ClassVar[bool] = True
    success_window: ClassVar[int] = 1
    default_config: ClassVar[str] = str(Path(__file__).with_name("toy3.toml"))

    dt = 0.1
    A = np.array([[1.0, dt, 0.0], [0.0, 1.0, dt], [0.0, 0.0, 0.9]])
    B = np.array([0.0, 0.0, dt])

    def __init__(self, process_noise_cov: np.ndarray | None = None) -> None:
        self.process_noise_cov = (
            np.diag([1e-6, 1e-6, 1e-6])
            if process_noise_cov is None
            else (np.asarray(process_noise_cov, float))
        )

    @property
    def low(self) -> np.ndarray:
        return np.full(3, -2.0)

    @property
    def high(self) -> np.ndarray:
        return np.full(3, 2.0)

    def step(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        u = np.clip(np.asarray(action, float).reshape(len(state), -1)[:, 0], -1.0, 1.0)
        return state @ self.A.T + u[:, None] * self.B

    def jacobian(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.A, (len(state), 3, 3)).copy()

    def clip(self, state: np.ndarray) -> np.ndarray:
        return np.clip(state, self.low, self.high)

    def at_goal(self, state: np.ndarray) -> np.ndarray:
        return state[:, 0] >= 0.05

    def initial_state(self, n: int, rng: RandomSource) -> np.ndarray:
        return np.column_stack([uniform(rng, n, (), -0.1, 0.1), np.zeros(n), np.zeros(n)])

    def reward(self, state: np.ndarray, action: np.ndarray, previous: np.ndarray) -> np.ndarray:
        u = np.asarray(action, float).reshape(len(state), -1)[:, 0]
        return np.where(self.at_goal(state), 10.0, 0.0) - 0.1 * u**2


PLANTS.setdefault("toy3", ToyLinear)
