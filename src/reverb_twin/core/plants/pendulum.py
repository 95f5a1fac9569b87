"""Gymnasium's Pendulum-v1, batched over episodes.

State s = (theta, theta_dot), theta = 0 upright; the action is one torque u. Gymnasium's step is

    u'          = clip(u, -2, 2)
    theta_dot'  = clip(theta_dot + (3 g / (2 l) sin theta + 3 / (m l^2) u') dt, -8, 8)
    theta'      = theta + theta_dot' dt

with g = 10, m = l = 1, dt = 0.05. We add a viscous damping b (0 in Gymnasium): the bracket
gains a term - b theta_dot. g, m, l and b are the plant's physical parameters
(:data:`Pendulum.nominal`), which a world may draw per episode. Gymnasium's reward, for the
state the action was taken in, is -(theta^2 + 0.1 theta_dot^2 + 0.001 u'^2) with theta
normalized to [-pi, pi). Gymnasium lets theta run freely; our state keeps it wrapped to
[-pi, pi), which changes no reward and no observation (both see theta only through sin, cos or
its normalized value).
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
    wrap_angle,
)
from reverb_twin.core.random_streams import RandomSource, uniform


class Pendulum:
    """Batched Pendulum-v1 dynamics, reward and upright test, in float64."""

    name: ClassVar[str] = "pendulum"
    features: ClassVar[tuple[Feature, ...]] = (
        Feature("theta", "rad", periodic=True),
        Feature("theta_dot", "rad/s"),
    )
    action_low: ClassVar[tuple[float, ...]] = (-2.0,)
    action_high: ClassVar[tuple[float, ...]] = (2.0,)
    max_episode_steps: ClassVar[int] = 200  # Gymnasium's TimeLimit
    terminates_at_goal: ClassVar[bool] = False
    success_window: ClassVar[int] = 100  # issue 8: the share of the last 100 steps held upright
    default_config: ClassVar[str] = "pendulum.toml"

    nominal: ClassVar[dict[str, float]] = {"g": 10.0, "m": 1.0, "length": 1.0, "damping": 0.0}
    """Gymnasium's gravity, mass and length, and no damping."""
    parameter_limits: ClassVar[dict[str, tuple[float, float]]] = {
        "g": (0.0, 100.0),
        "m": (0.01, 100.0),
        "length": (0.01, 100.0),
        "damping": (0.0, 10.0),  # [1/s]
    }
    dt = 0.05
    max_speed = 8.0
    max_torque = 2.0
    upright_angle = 0.3  # |theta| below this counts as upright (issue 8)
    reset_angle, reset_speed = np.pi, 1.0  # Gymnasium's reset: U[-pi, pi] x U[-1, 1]

    def __init__(
        self, process_noise_cov: np.ndarray | None = None, parameters: ParameterValues = None
    ) -> None:
        """``process_noise_cov`` is C_u (2, 2); default diagonal, std (1e-3 rad, 1e-2 rad/s).
        ``parameters`` replace :data:`nominal` values: floats, or (B,) arrays, one per episode.

        The default is chosen small against one step's control authority (full torque changes
        theta_dot by 0.3 rad/s per step), so the task stays Gymnasium's, yet nonzero, so that the
        twin's prior keeps growing between readings (pendulum.toml gives the reasoning).
        """
        self.process_noise_cov = process_noise(process_noise_cov, np.diag([1e-6, 1e-4]))
        self.g, self.m, self.length, self.damping = physical(self, parameters)

    @property
    def low(self) -> np.ndarray:
        """The state's lower bounds (2,): [-pi rad, -max speed [rad/s]]."""
        return np.array([-np.pi, -self.max_speed])

    @property
    def high(self) -> np.ndarray:
        """The state's upper bounds (2,): [pi rad, max speed [rad/s]]."""
        return np.array([np.pi, self.max_speed])

    def _raw_speed(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """theta_dot + (3 g / (2 l) sin theta + 3 / (m l^2) u' - b theta_dot) dt, before the
        speed clip."""
        u = np.clip(scalar_action(action, len(state)), -self.max_torque, self.max_torque)
        g, m, length, dt = self.g, self.m, self.length, self.dt
        # The same expression as Gymnasium's, so that the two round alike.
        speed = state[:, 1]
        return (
            speed
            + (
                3 * g / (2 * length) * np.sin(state[:, 0])
                + 3.0 / (m * length**2) * u
                - self.damping * speed
            )
            * dt
        )

    def step(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """f(s) + B a for a batch: state (B, 2), torque (B, 1) -> next state (B, 2)."""
        speed = np.clip(self._raw_speed(state, action), -self.max_speed, self.max_speed)
        return np.stack([wrap_angle(state[:, 0] + speed * self.dt), speed], axis=1)

    def jacobian(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """P = d step / d state (B, 2, 2), the EKF's linearization (eq. prior_error).

        Where the speed clip is active theta_dot' no longer depends on the state, so its row is 0
        and theta' = theta + 8 dt moves one for one with theta. The wrap has derivative 1.
        """
        free = np.abs(self._raw_speed(state, action)) < self.max_speed
        gravity = 3 * self.g / (2 * self.length) * np.cos(state[:, 0]) * self.dt
        jac = np.zeros((len(state), 2, 2))
        jac[:, 1, 0] = np.where(free, gravity, 0.0)
        jac[:, 1, 1] = np.where(free, 1.0 - self.damping * self.dt, 0.0)
        jac[:, 0, 0] = 1.0 + self.dt * jac[:, 1, 0]
        jac[:, 0, 1] = self.dt * jac[:, 1, 1]
        return jac

    def parameter_jacobian(
        self, state: np.ndarray, action: np.ndarray, names: tuple[str, ...]
    ) -> np.ndarray:
        """d step / d theta (B, 2, P) for the parameters ``names``, the F_theta of parameter
        tracking. Of theta_dot' (times dt): d/dg = 3 / (2 l) sin theta, d/dm = -3 u' / (m^2 l^2),
        d/dl = -3 g / (2 l^2) sin theta - 6 u' / (m l^3), d/db = -theta_dot; theta' moves dt times
        as much. Where the speed clip is active both are 0."""
        u = np.clip(scalar_action(action, len(state)), -self.max_torque, self.max_torque)
        g, m, length = self.g, self.m, self.length
        sin = np.sin(state[:, 0])
        of_speed = {
            "g": 3 / (2 * length) * sin,
            "m": -3.0 / (m**2 * length**2) * u,
            "length": -3 * g / (2 * length**2) * sin - 6.0 / (m * length**3) * u,
            "damping": -state[:, 1],
        }
        free = np.abs(self._raw_speed(state, action)) < self.max_speed
        jac = np.zeros((len(state), 2, len(names)))
        for j, name in enumerate(names):
            jac[:, 1, j] = np.where(free, of_speed[name] * self.dt, 0.0)
            jac[:, 0, j] = self.dt * jac[:, 1, j]
        return jac

    def clip(self, state: np.ndarray) -> np.ndarray:
        """Wrap theta to [-pi, pi) and clip theta_dot to +-8."""
        speed = np.clip(state[:, 1], -self.max_speed, self.max_speed)
        return np.stack([wrap_angle(state[:, 0]), speed], axis=1)

    def at_goal(self, state: np.ndarray) -> np.ndarray:
        """Upright: ``|theta| < 0.3`` rad (theta wrapped first: a belief mean may be unwrapped)."""
        return np.abs(wrap_angle(state[:, 0])) < self.upright_angle

    def initial_state(self, n: int, rng: RandomSource) -> np.ndarray:
        """Gymnasium's reset: theta ~ U[-pi, pi), theta_dot ~ U[-1, 1), drawn in that order.

        numpy's ``uniform(low, high)`` is low + (high - low) * U[0, 1), so scaling our unit draws
        the same way gives Gymnasium's numbers for the same Generator, bit for bit.
        """
        high = np.array([self.reset_angle, self.reset_speed])
        low = -high
        return low + (high - low) * uniform(rng, n, (2,))

    def reward(self, state: np.ndarray, action: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Gymnasium's reward for ``action`` taken in ``previous``; ``state`` is not needed.

        -(theta^2 + 0.1 theta_dot^2 + 0.001 u'^2), theta wrapped, u' the clipped torque.
        """
        u = np.clip(scalar_action(action, len(previous)), -self.max_torque, self.max_torque)
        theta, speed = wrap_angle(previous[:, 0]), previous[:, 1]
        return -(theta**2 + 0.1 * speed**2 + 0.001 * (u**2))
