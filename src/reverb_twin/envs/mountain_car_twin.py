"""``MountainCarTwinEnv``: one episode of the DT-controlled Mountain Car, as a Gymnasium env.

The agent acts on the twin's belief. For REVERB its action carries the requested accuracy:
``[force, eta_pos, eta_vel]`` in [-1, 1]^3, with eta mapped log-scale onto [eta_min, eta_max];
the other schemes act with ``[force]`` alone. The reward is the plant's reward minus
kappa * mean(eta) (DESIGN.md explains why the paper's '+' must be a cost). As Gymnasium's
MountainCarContinuous does, a finite action outside [-1, 1] is clipped; an action of another shape
raises ValueError, and a non-finite one :class:`~reverb_twin.twin.NonFiniteError` (a ValueError).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from reverb_twin.config import Config, load_config
from reverb_twin.envs.engine import TwinEngine
from reverb_twin.twin import check_shape


class MountainCarTwinEnv(gym.Env):
    """The physical Mountain Car, its sensors and its digital twin, for one ``scheme``.

    Parameters
    ----------
    scheme:
        ``reverb``, ``perfect``, ``cost``, ``error`` or ``traditional`` (DESIGN.md, 'Schemes').
    config:
        The experiment's :class:`~reverb_twin.config.Config`; the paper's set-up by default.
    overrides:
        Dotted config fields to change, e.g. ``{"twin.max_sensors": 5}``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        scheme: str = "reverb",
        config: Config | None = None,
        overrides: dict[str, Any] | None = None,
    ) -> None:
        config = config or load_config()
        self.config = config.with_overrides(overrides) if overrides else config
        self.engine = TwinEngine(self.config, scheme, n_episodes=1)
        self.scheme = scheme
        self.action_space = self.engine.action_space
        self.observation_space = self.engine.observation_space

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        obs = self.engine.reset(np.array([0]), [self.np_random])
        return obs[0], {"true_state": self.engine.true_state[0].copy()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = check_shape(action, "action", self.action_space.shape, "(action_dim,)")
        out = self.engine.step(action[None], [self.np_random])
        info = {key: value[0] for key, value in out.info.items()}
        info["env_reward"] = float(out.env_reward[0])
        return (
            out.observation[0],
            float(out.reward[0]),
            bool(out.terminated[0]),
            bool(out.truncated[0]),
            info,
        )
