"""The shipped Pendulum-v1 policies (issue 8): they load under the pendulum config, act on the
envs' observations with the right action shape, and the oracle's policy balances the pendulum:
over a short evaluation it beats random torques, on the same episodes, by a clear margin."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.agents import load_policy, shipped_policy_path
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.schemes import PAPER_SCHEMES as SCHEMES
from reverb_twin.studies.evaluation import evaluate_controller

EPISODES = 20  # of Pendulum-v1's 200 QIs each
SEED = 7  # not the evaluation seed of the training runs (1000) nor reproduce's (0)


@pytest.fixture(scope="module")
def pendulum() -> Config:
    return load_config(overrides={"plant.name": "pendulum"})


class RandomTorque:
    """Uniform random actions in [-1, 1] (the policy's output range), from a seeded stream."""

    def __init__(self, scheme: str, action_dim: int, seed: int) -> None:
        self.scheme = scheme
        self.action_dim = action_dim
        self.rng = np.random.default_rng(seed)

    def act(self, observation: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=(len(observation), self.action_dim))


@pytest.mark.parametrize("scheme", SCHEMES)
def test_shipped_pendulum_policies_load_and_act(scheme, pendulum):
    path = shipped_policy_path(scheme, "pendulum")
    assert path.is_file(), f"no shipped pendulum policy for {scheme} at {path}"
    assert (path.parent.parent.name, path.parent.name, path.name) == (
        "pendulum",
        scheme,
        "seed0.zip",
    )
    policy = load_policy(path, pendulum, scheme)
    assert policy.scheme == scheme
    assert policy.config.plant.name == "pendulum"
    engine = TwinEngine(pendulum, scheme, n_episodes=6)
    rngs = EpisodeStreams([np.random.default_rng(i) for i in range(6)])
    obs = engine.reset(np.arange(6), rngs)
    assert (policy.actor.obs_dim,) == obs.shape[1:]
    action = policy.act(obs)
    # One torque, plus eta per feature (theta, theta_dot) for REVERB.
    assert action.shape == (6, engine.action_dim) == (6, 3 if scheme == "reverb" else 1)
    assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
    engine.step(action, rngs)  # the env accepts what the policy gives


def test_perfect_policy_beats_random_torques(pendulum):
    path = shipped_policy_path("perfect", "pendulum")
    policy = load_policy(path, pendulum, "perfect")
    trained = evaluate_controller("perfect", policy, pendulum, EPISODES, seed=SEED, progress=False)
    random = RandomTorque("perfect", TwinEngine(pendulum, "perfect", 1).action_dim, seed=SEED)
    baseline = evaluate_controller("perfect", random, pendulum, EPISODES, seed=SEED, progress=False)
    # The same seed gives the same initial states under both controllers.
    ours, theirs = trained["env_return"]["mean"], baseline["env_return"]["mean"]
    assert theirs < 0 and ours < 0  # Pendulum's reward is a cost, never positive
    # A clear margin: the trained policy's cost is at most half the random one's, and its
    # interval lies wholly above the random one's.
    assert -ours < 0.5 * -theirs, (ours, theirs)
    assert trained["env_return"]["low"] > baseline["env_return"]["high"]
    # It balances: most of the last 100 QIs upright, far more than random torques manage.
    assert trained["goal_share"]["mean"] > baseline["goal_share"]["mean"] + 0.5
