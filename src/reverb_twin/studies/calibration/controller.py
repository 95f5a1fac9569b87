"""The fixed controller a calibration measures every scheme with.

Calibrating the sensing parameters means asking what they do to each baseline scheme with the
control held fixed: no policy is retrained per trial. Two controllers need no training:

- ``heuristic``: the energy-pumping controller (:mod:`reverb_twin.agents.heuristic`);
- ``perfect-policy``: the shipped Perfect PPO policy, acting on each scheme's view of the state
  (:class:`StateOnlyPolicy`).

Perfect, Cost, Error and Traditional share the action space (the plant's force alone). Their
observations begin alike: the state as the scheme's belief holds it, scaled to [-1, 1] (the
true state for Perfect, the EKF mean for Cost and Error, the least-squares readings for
Traditional); the EKF schemes append their scaled log-std (K). The Perfect policy reads the
leading state part, so it steers every such scheme on that scheme's own belief. REVERB's action
also carries eta, so it has no such controller (and is never a calibration target).
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reverb_twin.agents import EnergyPumpingController, shipped_policy_path
from reverb_twin.agents.base import Controller
from reverb_twin.agents.policy_file import MAX_FILE_BYTES, TrainedPolicy, policy_from_bytes
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import TwinEngine

CONTROLLERS = ("heuristic", "perfect-policy")
"""The controllers a calibration spec may name."""
POLICY_SCHEME = "perfect"
"""The scheme whose shipped policy ``perfect-policy`` acts with."""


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
        own = policy.actor_critic
        columns = own.observation_space.shape[0]
        k = engine.k if engine.twin.belief.shows_uncertainty else 0
        if (engine.action_dim,) != own.action_space.shape:
            raise ValueError(
                f"controller = 'perfect-policy' cannot act for scheme {scheme!r}: its actions "
                f"have shape {(engine.action_dim,)}, the {policy.scheme} policy's "
                f"{own.action_space.shape} (REVERB's carry eta; it is never a calibration target)"
            )
        if engine.observation_dim - k != columns:
            raise ValueError(
                f"controller = 'perfect-policy' cannot act for scheme {scheme!r}: its state "
                f"part has {engine.observation_dim - k} columns, the {policy.scheme} "
                f"policy reads {columns}"
            )
        return cls(scheme, policy, columns)

    def act(self, observation: np.ndarray) -> np.ndarray:
        state = np.atleast_2d(observation)[:, : self.state_columns]
        return self.policy.act(state)

    def describe(self) -> str:
        return (
            f"the {self.policy.scheme} policy ({self.policy.describe()}) on {self.scheme}'s state"
        )


def controller_bytes(controller: str, plant: str, path: Path | None = None) -> bytes | None:
    """What a worker needs to build ``controller``: the bytes of the policy file at ``path``
    (default: the shipped one), or None for the heuristic. The file is read, never trusted: a
    worker loads it through the weights-only loader."""
    if controller == "heuristic":
        return None
    if path is None:
        path = shipped_policy_path(POLICY_SCHEME, plant)
        if not path.is_file():
            raise ValueError(
                f"controller = {controller!r}: no {POLICY_SCHEME} policy is shipped for {plant}"
            )
    if path.stat().st_size > MAX_FILE_BYTES:
        raise ValueError(f"policy file {str(path)!r} is larger than {MAX_FILE_BYTES} bytes")
    return path.read_bytes()


def policy_sha256(controller: str, plant: str, path: Path | None = None) -> str | None:
    """The sha256 of the controller's policy file (None for the heuristic): two studies with
    different policies are different searches."""
    data = controller_bytes(controller, plant, path)
    return None if data is None else hashlib.sha256(data).hexdigest()


def make_controller(scheme: str, config: Config, policy: bytes | None) -> Controller:
    """The controller of ``scheme`` under ``config``: the heuristic where ``policy`` is None,
    else the policy of those bytes acting on the scheme's state (:class:`StateOnlyPolicy`)."""
    if policy is None:
        return EnergyPumpingController(scheme, config)
    return StateOnlyPolicy.for_scheme(_loaded(policy), scheme, config)


@functools.lru_cache(maxsize=2)
def _loaded(policy: bytes) -> TrainedPolicy:
    """The policy, loaded once per process. Its config is not checked against the trial's:
    the trial changes the sensing on purpose, under the same controller."""
    return policy_from_bytes(
        policy, scheme=POLICY_SCHEME, name="the perfect-policy controller's policy file"
    )
