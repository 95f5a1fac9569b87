"""One scheme's trained policy steering another scheme on that scheme's own view of the state.

Perfect, Cost, Error and Traditional share the action space (the plant's force alone). Their
observations begin alike: the state as the scheme's belief holds it, scaled to [-1, 1] (the
true state for Perfect, the EKF mean for Cost and Error, the least-squares readings for
Traditional); the EKF schemes append their scaled log-std (K). A policy that reads the leading
state part alone (Perfect's) so steers every such scheme, certainty-equivalently, on that
scheme's own belief: the calibration's fixed controller. REVERB's action also carries eta, so
no such policy acts for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reverb_twin.agents.policy_file import TrainedPolicy
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import TwinEngine


@dataclass
class StateOnlyPolicy:
    """A trained policy acting for another ``scheme``: it is shown the leading state part of
    that scheme's observation (the part its own observation holds) and nothing else."""

    scheme: str
    policy: TrainedPolicy
    state_columns: int

    @classmethod
    def for_scheme(cls, policy: TrainedPolicy, scheme: str, config: Config) -> StateOnlyPolicy:
        """Check that ``policy`` can steer ``scheme`` under ``config``: the same action space,
        and an observation that starts with the state as the policy saw it."""
        engine = TwinEngine(config, scheme, n_episodes=1)
        columns = policy.actor.obs_dim
        k = engine.k if engine.twin.belief.shows_uncertainty else 0
        if engine.action_dim != policy.actor.action_dim:
            raise ValueError(
                f"the {policy.scheme} policy cannot act for scheme {scheme!r}: its actions have "
                f"shape {(engine.action_dim,)}, the {policy.scheme} policy's "
                f"{(policy.actor.action_dim,)} (REVERB's carry eta)"
            )
        if engine.observation_dim - k != columns:
            raise ValueError(
                f"the {policy.scheme} policy cannot act for scheme {scheme!r}: its state part "
                f"has {engine.observation_dim - k} columns, the {policy.scheme} "
                f"policy reads {columns}"
            )
        return cls(scheme, policy, columns)

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Act on the state columns of ``observation`` (B, obs_dim) alone: (B, action_dim)."""
        state = np.atleast_2d(observation)[:, : self.state_columns]
        return self.policy.act(state)

    def describe(self) -> str:
        """A one-line description: the policy and the scheme whose state it acts on."""
        return (
            f"the {self.policy.scheme} policy ({self.policy.describe()}) on {self.scheme}'s state"
        )
