"""Native vector envs: N episodes stepped as one batch through the batched core, no env loop.

``MountainCarTwinVectorEnv`` is a Gymnasium 1.x ``VectorEnv`` with next-step autoreset (an
episode that ended is reset by the following ``step``, which ignores its action and returns its
first observation with reward 0). ``MountainCarTwinVecEnv`` adapts the same engine to
Stable-Baselines3's ``VecEnv`` (same-step autoreset with ``terminal_observation``), so PPO
collects from it directly. Sub-env i seeded with ``seed`` draws exactly what a single
``MountainCarTwinEnv`` seeded with ``seed + i`` draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from reverb_twin.config import Config, load_config
from reverb_twin.envs.engine import TwinEngine
from reverb_twin.twin import check_count, check_shape


def episode_streams(seed: int | Sequence[int | None] | None, n: int) -> list[np.random.Generator]:
    """One Generator per episode, as Gymnasium seeds sub-envs: seed + i, or the i-th of a list."""
    if seed is None or isinstance(seed, int | np.integer):
        seeds = [None if seed is None else int(seed) + i for i in range(n)]
    else:
        seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"got {len(seeds)} seeds for {n} environments")
    return [seeding.np_random(s)[0] for s in seeds]


def _make_engine(
    num_envs: int, scheme: str, config: Config | None, overrides: dict[str, Any] | None
) -> TwinEngine:
    num_envs = check_count(num_envs, "num_envs")
    config = config or load_config()
    config = config.with_overrides(overrides) if overrides else config
    return TwinEngine(config, scheme, n_episodes=num_envs)


class MountainCarTwinVectorEnv(VectorEnv):
    """``num_envs`` episodes of one scheme as a Gymnasium vector env (next-step autoreset)."""

    metadata: ClassVar[dict[str, Any]] = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self,
        num_envs: int,
        scheme: str = "reverb",
        config: Config | None = None,
        overrides: dict[str, Any] | None = None,
    ) -> None:
        self.engine = _make_engine(num_envs, scheme, config, overrides)
        self.config = self.engine.config
        self.num_envs = num_envs
        self.scheme = scheme
        self.single_action_space = self.engine.action_space
        self.single_observation_space = self.engine.observation_space
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._rngs = episode_streams(None, num_envs)
        self._needs_reset = np.zeros(num_envs, dtype=bool)

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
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
            out = self.engine.step(actions[live], [self._rngs[i] for i in live], live)
            obs[live], reward[live] = out.observation, out.reward
            terminated[live], truncated[live] = out.terminated, out.truncated
            for key, value in dict(out.info, env_reward=out.env_reward).items():
                info[key] = np.zeros((n, *value.shape[1:]), dtype=value.dtype)
                info[key][live] = value
                info[f"_{key}"] = live_mask.copy()
        if restart.size:
            obs[restart] = self.engine.reset(restart, [self._rngs[i] for i in restart])
            # As Gymnasium's vector envs do, a restarted episode reports its reset info.
            if "true_state" not in info:
                info["true_state"] = np.zeros_like(self.engine.true_state)
                info["_true_state"] = np.zeros(n, dtype=bool)
            info["true_state"][restart] = self.engine.true_state[restart]
            info["_true_state"][restart] = True
        self._needs_reset = terminated | truncated
        return obs, reward, terminated, truncated, info


class MountainCarTwinVecEnv(VecEnv):
    """The same engine as a Stable-Baselines3 ``VecEnv`` (same-step autoreset)."""

    def __init__(
        self,
        num_envs: int,
        scheme: str = "reverb",
        config: Config | None = None,
        overrides: dict[str, Any] | None = None,
    ) -> None:
        self.engine = _make_engine(num_envs, scheme, config, overrides)
        self.config = self.engine.config
        self.scheme = scheme
        self.render_mode = None  # read by VecEnv.__init__; nothing here renders
        super().__init__(num_envs, self.engine.observation_space, self.engine.action_space)
        self._rngs = episode_streams(None, num_envs)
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
            obs[restart] = self.engine.reset(restart, [self._rngs[i] for i in restart])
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
