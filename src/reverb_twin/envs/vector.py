"""``TwinVectorEnv``: N episodes stepped as one batch through the batched core, no env loop.

A Gymnasium 1.x ``VectorEnv`` with next-step autoreset (an episode that ended is reset by the
following ``step``, which ignores its action and returns its first observation with reward 0),
and the ``vector_entry_point`` of every registered ID. Sub-env i seeded with ``seed`` draws
exactly what a single ``TwinEnv`` seeded with ``seed + i`` draws. The SB3 adapter over the same
engine is :class:`reverb_twin.envs.sb3.TwinVecEnv`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.twin import check_count, check_shape
from reverb_twin.envs.defaults import resolve_config
from reverb_twin.envs.options import check_reset_options
from reverb_twin.envs.spaces import action_space, observation_space


def episode_streams(seed: int | Sequence[int | None] | None, n: int) -> EpisodeStreams:
    """One stream per episode, its Generator seeded as Gymnasium seeds sub-envs: seed + i, or
    the i-th of a list."""
    if seed is None or isinstance(seed, int | np.integer):
        seeds = [None if seed is None else int(seed) + i for i in range(n)]
    else:
        seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"got {len(seeds)} seeds for {n} environments")
    return EpisodeStreams([seeding.np_random(s)[0] for s in seeds])


class EngineBatch(ABC):
    """What both batched envs are built around: the engine of ``num_envs`` episodes of one
    scheme, with the config resolved as ``TwinEnv`` does (``scheme``, ``config``, ``overrides``
    and ``plant`` are those of :class:`~reverb_twin.envs.twin_env.TwinEnv`), and one random
    stream per episode. Each adapter sets up its own interface in :meth:`_adapt`."""

    def __init__(
        self,
        num_envs: int,
        scheme: str = "reverb",
        config: Config | None = None,
        overrides: dict[str, Any] | None = None,
        *,
        plant: str | None = None,
    ) -> None:
        num_envs = check_count(num_envs, "num_envs")
        config = resolve_config(plant, config, overrides)
        self.engine = TwinEngine(config, scheme, n_episodes=num_envs)
        self.config = self.engine.config
        self.scheme = scheme
        self._rngs = episode_streams(None, num_envs)
        self._adapt(num_envs)

    @abstractmethod
    def _adapt(self, num_envs: int) -> None:
        """The adapter's spaces and state, after the engine is built."""


class TwinVectorEnv(EngineBatch, VectorEnv):
    """``num_envs`` episodes of one scheme as a Gymnasium vector env (next-step autoreset); the
    arguments are those of :class:`EngineBatch`."""

    metadata: ClassVar[dict[str, Any]] = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def _adapt(self, num_envs: int) -> None:
        self.num_envs = num_envs
        self.single_action_space = action_space(self.engine)
        self.single_observation_space = observation_space(self.engine)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._needs_reset = np.zeros(num_envs, dtype=bool)

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        check_reset_options(options)
        if seed is not None:
            self._rngs = episode_streams(seed, self.num_envs)
        self._needs_reset[:] = False
        obs = self.engine.reset(np.arange(self.num_envs), self._rngs)
        # The single env's reset info, batched the Gymnasium way (value and '_' mask).
        every = np.ones(self.num_envs, dtype=bool)
        return obs, {"true_state": self.engine.true_state.copy(), "_true_state": every}

    def step(self, actions: np.ndarray):
        n = self.num_envs
        # Every row has the action's shape; the engine checks that the stepped ones are finite
        # (an episode to restart ignores its action).
        shape = (n, self.engine.action_dim)
        actions = check_shape(actions, "actions", shape, "(num_envs, action_dim)")
        live_mask = ~self._needs_reset
        restart = np.flatnonzero(self._needs_reset)
        live = np.flatnonzero(live_mask)
        obs = np.zeros((n, *self.single_observation_space.shape), dtype=np.float32)
        reward = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        info: dict[str, Any] = {}
        if live.size:
            out = self.engine.step(actions[live], self._rngs[live], live)
            obs[live], reward[live] = out.observation, out.reward
            terminated[live], truncated[live] = out.terminated, out.truncated
            for key, value in dict(out.info, env_reward=out.env_reward).items():
                info[key] = np.zeros((n, *value.shape[1:]), dtype=value.dtype)
                info[key][live] = value
                info[f"_{key}"] = live_mask.copy()
        if restart.size:
            obs[restart] = self.engine.reset(restart, self._rngs[restart])
            # As Gymnasium's vector envs do, a restarted episode reports its reset info.
            if "true_state" not in info:
                info["true_state"] = np.zeros_like(self.engine.true_state)
                info["_true_state"] = np.zeros(n, dtype=bool)
            info["true_state"][restart] = self.engine.true_state[restart]
            info["_true_state"][restart] = True
        self._needs_reset = terminated | truncated
        return obs, reward, terminated, truncated, info
