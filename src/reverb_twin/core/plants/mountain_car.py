"""Gymnasium's MountainCarContinuous-v0, batched over episodes.

The paper's text writes f(s) = [v, -phi cos 3x]; the real plant (and so the twin's model) is
Gymnasium's, with a velocity-proportional drag c that Gymnasium does not have (c = 0 there):

    v' = clip(v + a * power - gravity * cos(3x) - c v, +-v_max),   x' = clip(x + v', x_min, x_max),

and v' = 0 when the car sits on the left wall moving left (docs/design.md, 'Reading the paper').
power, gravity and drag are the plant's physical parameters (:data:`MountainCar.nominal`): a
world may draw them per episode (model mismatch, ``plant.parameter_ranges``) and the twin may
assume other values (``twin.model_parameters``).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from reverb_twin.core.plants.base import (
    Feature,
    ParameterValues,
    physical,
    process_noise,
    scalar_action,
)
from reverb_twin.core.random_streams import RandomSource, uniform


class MountainCar:
    """Batched MountainCarContinuous-v0 dynamics, reward and goal test, in float64."""

    name: ClassVar[str] = "mountain_car"
    features: ClassVar[tuple[Feature, ...]] = (
        Feature("position", "m"),
        Feature("velocity", "m/QI"),
    )
    action_low: ClassVar[tuple[float, ...]] = (-1.0,)
    action_high: ClassVar[tuple[float, ...]] = (1.0,)
    max_episode_steps: ClassVar[int] = 999  # Gymnasium's TimeLimit
    terminates_at_goal: ClassVar[bool] = True
    success_window: ClassVar[int] = 1
    default_config: ClassVar[str] = "paper.toml"

    nominal: ClassVar[dict[str, float]] = {"power": 0.0015, "gravity": 0.0025, "drag": 0.0}
    """Gymnasium's engine power and gravity, and no drag."""
    parameter_limits: ClassVar[dict[str, tuple[float, float]]] = {
        "power": (0.0, 0.01),  # up to about 7x Gymnasium's
        "gravity": (0.0, 0.01),  # up to 4x Gymnasium's
        "drag": (0.0, 0.5),  # the share of v lost per QI
    }
    max_speed = 0.07
    min_position = -1.2
    max_position = 0.6
    goal_position = 0.45
    goal_lines: ClassVar[dict[str, float]] = {"position": goal_position}  # drawn in the figures
    goal_velocity = 0.0
    reset_low, reset_high = -0.6, -0.4

    def __init__(
        self, process_noise_cov: np.ndarray | None = None, parameters: ParameterValues = None
    ) -> None:
        """``process_noise_cov`` is C_u (2, 2); default: std 1e-3, 1e-4, rho 0.5
        (docs/design.md, 'Parameters'). ``parameters`` replace :data:`nominal` values: floats,
        or (B,) arrays, one value per episode of a batch."""
        self.process_noise_cov = process_noise(
            process_noise_cov, np.array([[1e-6, 5e-8], [5e-8, 1e-8]])
        )
        self.power, self.gravity, self.drag = physical(self, parameters)

    @property
    def low(self) -> np.ndarray:
        """The state's lower bounds (2,): [min position [m], -max speed [m/QI]]."""
        return np.array([self.min_position, -self.max_speed])

    @property
    def high(self) -> np.ndarray:
        """The state's upper bounds (2,): [max position [m], max speed [m/QI]]."""
        return np.array([self.max_position, self.max_speed])

    def _velocity_and_position(self, state: np.ndarray, action: np.ndarray):
        force = np.clip(scalar_action(action, len(state)), -1.0, 1.0)
        velocity = state[:, 1]
        raw_velocity = (
            velocity + force * self.power - self.gravity * np.cos(3 * state[:, 0])
        ) - self.drag * velocity
        velocity = np.clip(raw_velocity, -self.max_speed, self.max_speed)
        raw_position = state[:, 0] + velocity
        position = np.clip(raw_position, self.min_position, self.max_position)
        on_left_wall = (position == self.min_position) & (velocity < 0)
        return raw_velocity, velocity, raw_position, position, on_left_wall

    def step(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """f(s) + B a for a batch: state (B, 2), force (B, 1) -> next state (B, 2)."""
        _, velocity, _, position, on_left_wall = self._velocity_and_position(state, action)
        return np.stack([position, np.where(on_left_wall, 0.0, velocity)], axis=1)

    def jacobian(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """P = d step / d state (B, 2, 2), the EKF's linearization (eq. prior_error).

        Where a clip is active the clipped output no longer depends on the input, so its row is 0.
        """
        raw_v, _, raw_x, _, on_left_wall = self._velocity_and_position(state, action)
        dv_dx = 3 * self.gravity * np.sin(3 * state[:, 0])
        v_free = np.abs(raw_v) < self.max_speed
        x_free = (raw_x > self.min_position) & (raw_x < self.max_position)
        jac = np.zeros((len(state), 2, 2))
        jac[:, 1, 0] = np.where(v_free, dv_dx, 0.0)
        jac[:, 1, 1] = np.where(v_free, 1.0 - self.drag, 0.0)
        jac[:, 0, 0] = np.where(x_free, 1.0 + jac[:, 1, 0], 0.0)
        jac[:, 0, 1] = np.where(x_free, jac[:, 1, 1], 0.0)
        jac[on_left_wall, 1, :] = 0.0
        return jac

    def parameter_jacobian(
        self, state: np.ndarray, action: np.ndarray, names: tuple[str, ...]
    ) -> np.ndarray:
        """d step / d theta (B, 2, P) for the parameters ``names``, the F_theta of parameter
        tracking: d v'/d power = a, d v'/d gravity = -cos 3x, d v'/d drag = -v, and x' = x + v'
        moves with v'. A clipped output has derivative 0, as in :meth:`jacobian`."""
        raw_v, _, raw_x, _, on_left_wall = self._velocity_and_position(state, action)
        force = np.clip(scalar_action(action, len(state)), -1.0, 1.0)
        of_velocity = {"power": force, "gravity": -np.cos(3 * state[:, 0]), "drag": -state[:, 1]}
        v_free = (np.abs(raw_v) < self.max_speed) & ~on_left_wall
        x_free = (raw_x > self.min_position) & (raw_x < self.max_position)
        jac = np.zeros((len(state), 2, len(names)))
        for j, name in enumerate(names):
            dv = np.where(v_free, of_velocity[name], 0.0)
            jac[:, 1, j] = dv
            jac[:, 0, j] = np.where(x_free, dv, 0.0)
        return jac

    def clip(self, state: np.ndarray) -> np.ndarray:
        """States (B, 2) clipped to the bounds, as Gymnasium's env clips them."""
        return np.clip(state, self.low, self.high)

    def at_goal(self, state: np.ndarray) -> np.ndarray:
        """Whether each state (B, 2) reached the goal position and velocity: (B,) bools."""
        return (state[:, 0] >= self.goal_position) & (state[:, 1] >= self.goal_velocity)

    def initial_state(self, n: int, rng: RandomSource) -> np.ndarray:
        """Gymnasium's reset: position ~ U[-0.6, -0.4], velocity 0."""
        position = uniform(rng, n, (), self.reset_low, self.reset_high)
        return np.stack([position, np.zeros(n)], axis=1)

    def reward(
        self, state: np.ndarray, action: np.ndarray, previous: np.ndarray | None = None
    ) -> np.ndarray:
        """Gymnasium's reward on arriving in ``state``: -0.1 a^2 per step, +100 at the goal
        (a unclipped). ``previous`` is not needed."""
        force = scalar_action(action, len(state))
        return np.where(self.at_goal(state), 100.0, 0.0) - 0.1 * force**2
