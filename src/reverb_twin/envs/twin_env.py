"""``TwinEnv``: one episode of a DT-controlled plant, as a Gymnasium env.

The agent acts on the twin's belief. Its action is the plant's action, scaled to [-1, 1] per
component, and for REVERB also the requested accuracy eta per feature, mapped log-scale onto
[eta_min, eta_max] (Mountain Car: ``[force, eta_pos, eta_vel]``). The reward is the plant's reward
minus kappa * mean(eta) (docs/design.md, 'Reading the paper': '+' must be a cost). The episode
truncates by itself at ``config.plant.max_episode_steps``. As Gymnasium's own envs do, a finite
action outside [-1, 1] is clipped; an action of another shape raises ValueError, and a
non-finite one :class:`~reverb_twin.core.twin.NonFiniteError` (a ValueError).
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec

from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.twin import check_shape
from reverb_twin.envs.defaults import resolve_config
from reverb_twin.envs.options import check_reset_options
from reverb_twin.envs.spaces import action_space, observation_space


def check_render_mode(render_mode: str | None, allowed: list[str]) -> str | None:
    """A clear error for a render mode the env does not draw."""
    if render_mode is not None and render_mode not in allowed:
        raise ValueError(f"render_mode={render_mode!r} is not supported: allowed None, {allowed}")
    return render_mode


class TwinEnv(gym.Env):
    """A physical plant, its sensors and its digital twin, for one ``scheme``.

    Parameters
    ----------
    scheme:
        ``reverb``, ``perfect``, ``cost``, ``error``, ``traditional`` (docs/design.md, 'Schemes') or
        one registered with :func:`reverb_twin.core.schemes.register_scheme`.
    config:
        The experiment's :class:`~reverb_twin.core.config.schema.Config`; by default the default
        config of
        ``plant`` (the paper's Mountain Car set-up when no plant is named).
    overrides:
        Dotted config fields to change, e.g. ``{"plant.max_episode_steps": 2000}``.
    plant:
        A plant name of :data:`reverb_twin.core.plants.PLANTS`; with ``config``, it must be the
        config's plant. Each registered Gymnasium ID passes its own.
    render_mode:
        ``None`` or ``"rgb_array"``: :meth:`render` draws the true state, the DT's belief
        (mean +- 2 std per feature) and this QI's scheduled SAs (:mod:`reverb_twin.envs.render`).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}
    _spec: EnvSpec | None = None

    def __init__(
        self,
        scheme: str = "reverb",
        config: Config | None = None,
        overrides: dict[str, Any] | None = None,
        *,
        plant: str | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.config = resolve_config(plant, config, overrides)
        self.engine = TwinEngine(self.config, scheme, n_episodes=1)
        self.scheme = scheme
        self.action_space = action_space(self.engine)
        self.observation_space = observation_space(self.engine)
        self._selected: np.ndarray | None = None  # the SAs of the last QI, for render()
        self._renderer = None
        if render_mode == "rgb_array":
            from reverb_twin.envs.render import FrameRenderer  # matplotlib only when drawing

            self._renderer = FrameRenderer()

    @property
    def spec(self) -> EnvSpec | None:
        """Gymnasium's spec, with ``max_episode_steps`` the step limit this env truncates at by
        itself: ``config.plant.max_episode_steps`` (it is registered without a TimeLimit, so
        ``gymnasium.make`` would leave None here)."""
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        steps = self.config.plant.max_episode_steps
        self._spec = None if value is None else dataclasses.replace(value, max_episode_steps=steps)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        check_reset_options(options)
        super().reset(seed=seed)
        obs = self.engine.reset(np.array([0]), self._streams())
        self._selected = None
        return obs[0], {"true_state": self.engine.true_state[0].copy()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One QI of the episode (Gymnasium's ``Env.step``).

        :param action: the agent's action (action_dim,): the plant's action, then for a scheme
            that asks for accuracy one entry per feature that maps to eta (eq. glob_qos).
        :returns: (observation, shaped reward (eq. reward_shaping), terminated, truncated,
            info); info holds the QI's ``mask`` (M,) of scheduled SAs, its ``power`` [W],
            ``belief_mean`` and ``belief_variance`` (K,), ``true_state`` and ``env_reward``, the
            plant's own reward.
        """
        action = check_shape(action, "action", self.action_space.shape, "(action_dim,)")
        out = self.engine.step(action[None], self._streams())
        info = {key: value[0] for key, value in out.info.items()}
        info["env_reward"] = float(out.env_reward[0])
        self._selected = info["mask"]
        return (
            out.observation[0],
            float(out.reward[0]),
            bool(out.terminated[0]),
            bool(out.truncated[0]),
            info,
        )

    def _streams(self) -> EpisodeStreams:
        """The episode's stream over ``self.np_random``, rebuilt when that Generator changes
        (a seeded reset, or a user setting it), so that this env draws what sub-env 0 of a
        vector env seeded alike draws."""
        if getattr(self, "_stream_source", None) is not self.np_random:
            self._stream_source = self.np_random
            self._stream = EpisodeStreams([self.np_random])
        return self._stream

    def render(self) -> np.ndarray | None:
        """An (H, W, 3) uint8 frame for ``render_mode="rgb_array"``; None (and Gymnasium's
        warning) without a render mode."""
        if self._renderer is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode: "
                'create the env with render_mode="rgb_array"'
            )
            return None
        return self._renderer.draw(self.engine, episode=0, selected=self._selected)
