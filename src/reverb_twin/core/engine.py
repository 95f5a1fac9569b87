"""The batched engine behind every env: N episodes of the physical world and its digital twin.

One step of the engine, for every episode at once (docs/design.md, 'The query-interval cycle')::

    physical world  s_{t+1} = clip(f(s_t) + B a_t + u_t)      (the true plant with process noise)
    digital twin    one QI: predict, require, schedule, observe, update, power
    agent's view    the belief for the twin schemes, the true state for Perfect, raw readings for
                    Traditional; an angle as (cos, sin), every other feature scaled to [-1, 1]
    reward          r_t - kappa * mean_k eta_{t,k}             (eq. reward_shaping, as a cost)

REVERB's eta comes from the policy's action; a fixed-eta scheme (``reverb-eta-min``,
``reverb-eta-max``, ``reverb-eta-<value>``) holds it constant, and the reward charges it all the
same.

The single env, the native vector env and the SB3 adapter all drive this class, so they cannot
drift apart. Each episode draws from its own stream
(:class:`reverb_twin.core.random_streams.EpisodeStreams`).
The engine checks its batch size, indices and actions (shape and finiteness) as the twin does
(:mod:`reverb_twin.core.twin`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reverb_twin.core.config.schema import Config
from reverb_twin.core.plants import make_plant
from reverb_twin.core.plants.base import periodic, state_dim
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.schemes import get_scheme
from reverb_twin.core.twin import DigitalTwin, check_count, check_finite, check_index, check_shape
from reverb_twin.core.world import World

_LOG_STD_FLOOR = 1e-12  # Perfect's oracle belief has zero variance

OBSERVATION_BOUND = 5.0
"""Every observation is clipped to [-OBSERVATION_BOUND, OBSERVATION_BOUND]; its features are
scaled to about [-1, 1], so only an extreme belief reaches the bound."""


def check_scheme(scheme: str) -> str:
    """A clear error for an unknown scheme (the paper's five, ``all``, or a registered one)."""
    get_scheme(scheme)
    return scheme


def _state_columns(angles: np.ndarray) -> np.ndarray:
    """Column order of the agent's state: [scaled (K), cos (angles), sin (angles)] rearranged
    so that each feature keeps its place, an angle's cos and sin side by side."""
    k, n_angles = len(angles), int(angles.sum())
    angle_rank = np.cumsum(angles) - 1
    columns: list[int] = []
    for feature in range(k):
        if angles[feature]:
            columns += [k + angle_rank[feature], k + n_angles + angle_rank[feature]]
        else:
            columns.append(feature)
    return np.array(columns, dtype=np.intp)


@dataclass(frozen=True)
class EngineStep:
    """The batched result of one engine step."""

    observation: np.ndarray  # (N, obs_dim) float32
    reward: np.ndarray  # (N,) shaped reward
    env_reward: np.ndarray  # (N,) the plant's own reward
    terminated: np.ndarray  # (N,) bool, reached the goal
    truncated: np.ndarray  # (N,) bool, hit the step limit
    info: dict[str, np.ndarray]  # per-episode arrays: the true state, the belief, the
    # twin's schedule (mask, order, power), xi2_bar, requirement_met, prior_cov, the action


class TwinEngine:
    """N episodes of one scheme; each draws from its own random stream."""

    def __init__(self, config: Config, scheme: str, n_episodes: int) -> None:
        self.config = config
        self.scheme = check_scheme(scheme)
        self.n = n_episodes = check_count(n_episodes, "n_episodes")
        self.twin = DigitalTwin(config, scheme, batch_size=n_episodes)
        # The true plant: the true C_u, and under mismatch each episode's own parameters.
        self.plant = make_plant(config.plant.name, config.plant.scaled_process_noise_cov)
        self.world = World(self.plant, self.twin.network, config.plant.parameter_ranges)
        self.k = state_dim(self.plant)
        self.uses_eta = get_scheme(scheme).requests_accuracy
        self.max_steps = config.plant.max_episode_steps
        self.log_eta_min = np.log(config.agent.eta_min)
        self.log_eta_max = np.log(config.agent.eta_max)
        self._action_low = np.asarray(self.plant.action_low, dtype=np.float64)
        self._action_high = np.asarray(self.plant.action_high, dtype=np.float64)
        self._angles = periodic(self.plant)
        self._state_columns = _state_columns(self._angles)
        self.true_state = np.zeros((n_episodes, self.k))
        # Each episode's physical parameters {name: (N,)}, drawn at its reset (mismatch only).
        self.true_parameters = {
            name: np.full(n_episodes, getattr(self.plant, name))
            for name in self.world.parameter_ranges
        }
        self.steps = np.zeros(n_episodes, dtype=np.int64)
        self._last: dict[str, np.ndarray] = {}

    # --- sizes (the Gymnasium spaces are built from them in reverb_twin.envs.spaces) ----------
    @property
    def action_dim(self) -> int:
        """A (the plant's action) or, for REVERB, A + K (the action and eta per feature); the
        policy gives each in [-1, 1]. A fixed-eta scheme's policy gives the action alone."""
        return len(self._action_low) + (self.k if self.uses_eta else 0)

    @property
    def observation_dim(self) -> int:
        """The state (K, plus one per angle: an angle is (cos, sin)) and, for the filtering
        schemes, the scaled log-std (K); each within +-:data:`OBSERVATION_BOUND`."""
        return len(self._state_columns) + (self.k if self.twin.belief.shows_uncertainty else 0)

    # --- the agent's interface ---------------------------------------------------------------
    def plant_action(self, action: np.ndarray) -> np.ndarray:
        """Map the policy's first A outputs from [-1, 1] onto the plant's action bounds.

        Not clipped: the plant clips, and its reward may see the raw action (Gymnasium's
        Mountain Car does). Written as centre + u * half-width, so [-1, 1] maps exactly onto
        itself.
        """
        centre = (self._action_high + self._action_low) / 2.0
        half = (self._action_high - self._action_low) / 2.0
        return centre + action[:, : len(centre)] * half

    def eta_from_action(self, action: np.ndarray) -> np.ndarray | None:
        """Map the policy's eta outputs in [-1, 1] log-scale onto [eta_min, eta_max]; a
        fixed-eta scheme's constant (n, K) whatever the action; None for a scheme without eta."""
        if self.twin.fixed_eta is not None:
            return np.full((len(action), self.k), self.twin.fixed_eta)
        if not self.uses_eta:
            return None
        u = np.clip(action[:, len(self._action_low) :], -1.0, 1.0)
        return np.exp(self.log_eta_min + (u + 1.0) / 2.0 * (self.log_eta_max - self.log_eta_min))

    def observation(self, index: np.ndarray | None = None) -> np.ndarray:
        """What the agent sees, scaled to about [-1, 1] and clipped to the observation box.

        Each feature is mapped from the plant's bounds onto [-1, 1], except an angle, which is
        shown as (cos, sin) in its place: no jump where it wraps at +-pi.
        """
        rows = slice(None) if index is None else index
        low, high = self.plant.low, self.plant.high
        seen = self.twin.mean[rows]  # Perfect's oracle belief is the true state
        state = 2.0 * (seen - low) / (high - low) - 1.0
        if self._angles.any():
            angle = seen[:, self._angles]
            state = np.concatenate([state, np.cos(angle), np.sin(angle)], axis=1)
            state = state[:, self._state_columns]
        parts = [state]
        if self.twin.belief.shows_uncertainty:
            variance = np.diagonal(self.twin.cov[rows], axis1=1, axis2=2)
            std = np.sqrt(np.maximum(variance, 0.0))
            ratio = np.maximum(std, _LOG_STD_FLOOR) / np.sqrt(self.twin.xi2)
            parts.append((np.log10(ratio) + 1.5) / 1.5)  # std from xi/1000 to xi -> [-1, 1]
        bound = OBSERVATION_BOUND
        return np.clip(np.concatenate(parts, axis=1), -bound, bound).astype(np.float32)

    def reset(self, index: np.ndarray, streams: EpisodeStreams) -> np.ndarray:
        """Start episodes ``index`` (indices or a boolean mask (N,)) afresh, drawing from
        ``streams`` (theirs, in ``index`` order), and return their first observations."""
        index = check_index(index, self.n)
        self.true_state[index] = self.plant.initial_state(len(index), streams)
        for name, drawn in self.world.draw_parameters(len(index), streams).items():
            self.true_parameters[name][index] = drawn
        self.steps[index] = 0
        self.twin.reset(index, self.true_state[index])
        return self.observation(index)

    def step(
        self,
        action: np.ndarray,
        streams: EpisodeStreams,
        index: np.ndarray | None = None,
    ) -> EngineStep:
        """Advance episodes ``index`` (all by default) one QI under ``action`` (n, action_dim).

        ``streams`` are those episodes' random streams; the others neither change nor draw.
        Every returned array holds just the stepped episodes, in ``index`` order. Finite actions
        outside [-1, 1] are clipped; a non-finite one raises
        :class:`~reverb_twin.core.twin.NonFiniteError`, as does a non-finite result of the twin.
        """
        if index is None:
            index, n = np.arange(self.n), "N"
        else:
            index, n = check_index(index, self.n, empty=False), "len(index)"
        action = check_shape(action, "action", (len(index), self.action_dim), f"({n}, action_dim)")
        check_finite({"action": np.isfinite(action)}, index, self.steps[index] + 1)
        plant_action = self.plant_action(action)
        eta = self.eta_from_action(action)
        previous = self.true_state[index]
        parameters = {name: value[index] for name, value in self.true_parameters.items()}
        true_state = self.world.advance(previous, plant_action, streams, parameters)
        check_finite({"true_state": np.isfinite(true_state)}, index, self.steps[index] + 1)
        observe = self.world.observer(true_state, streams)
        out = self.twin.step(plant_action, eta, observe, streams, index=index)
        self.true_state[index] = true_state
        self.steps[index] += 1
        env_reward = self.plant.reward(true_state, plant_action, previous)
        cost = 0.0 if eta is None else self.config.agent.kappa * eta.mean(axis=1)
        if self.plant.terminates_at_goal:
            terminated = self.plant.at_goal(true_state)
        else:
            terminated = np.zeros(len(index), dtype=bool)
        truncated = ~terminated & (self.steps[index] >= self.max_steps)
        info = {
            "true_state": true_state,
            "belief_mean": out.mean,
            "belief_variance": np.diagonal(out.cov, axis1=1, axis2=2).copy(),
            "mask": out.mask,
            "order": out.order,
            "power": out.power,
            "xi2_bar": out.xi2_bar,
            "requirement_met": out.requirement_met,
            "prior_cov": out.prior_cov,
            "action": np.clip(plant_action, self._action_low, self._action_high),
        }
        if eta is not None:
            info["eta"] = eta
        return EngineStep(
            observation=self.observation(index),
            reward=env_reward - cost,
            env_reward=env_reward,
            terminated=terminated,
            truncated=truncated,
            info=info,
        )
