"""``TwinVecEnv``: the batched engine as a Stable-Baselines3 ``VecEnv``, so PPO collects from it
directly, with no env loop.

Same-step autoreset, as SB3 expects: a finished episode's last observation is in its info's
``terminal_observation``, with ``TimeLimit.truncated`` and the ``episode`` statistics that SB3's
``Monitor`` would add; the returned observation is already the next episode's first. Sub-env i
seeded with ``seed`` draws exactly what a single ``TwinEnv`` seeded with ``seed + i`` draws.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from reverb_twin.envs.spaces import action_space, observation_space
from reverb_twin.envs.vector import EngineBatch, episode_streams


class TwinVecEnv(EngineBatch, VecEnv):
    """``num_envs`` episodes of one scheme as a Stable-Baselines3 ``VecEnv`` (same-step
    autoreset); the arguments are those of :class:`~reverb_twin.envs.vector.EngineBatch`, as
    for :class:`~reverb_twin.envs.vector.TwinVectorEnv`."""

    def _adapt(self, num_envs: int) -> None:
        self.render_mode = None  # read by VecEnv.__init__; nothing here renders
        VecEnv.__init__(self, num_envs, observation_space(self.engine), action_space(self.engine))
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(num_envs)

    def reset(self) -> np.ndarray:
        if self._seeds[0] is not None:
            self._rngs = episode_streams(list(self._seeds), self.num_envs)
        self._reset_seeds()
        self._returns[:] = 0.0
        return self.engine.reset(np.arange(self.num_envs), self._rngs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        out = self.engine.step(self._actions, self._rngs)
        obs, done = out.observation, out.terminated | out.truncated
        self._returns += out.reward
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i]["terminal_observation"] = obs[i].copy()
            infos[i]["TimeLimit.truncated"] = bool(out.truncated[i])
            infos[i]["episode"] = {"r": float(self._returns[i]), "l": int(self.engine.steps[i])}
        if done.any():
            restart = np.flatnonzero(done)
            obs = obs.copy()
            obs[restart] = self.engine.reset(restart, self._rngs[restart])
            self._returns[restart] = 0.0
        return obs, out.reward.astype(np.float32), done, infos

    def close(self) -> None:
        return None

    # SB3's VecEnv interface for attribute access; the batch has one shared set of attributes.
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._indices(indices)]
