"""The numpy actor acts as Stable-Baselines3's ``predict(deterministic=True)`` does, for every
shipped policy file, and as a literal per-sample loop of the equations in its module doc."""

from __future__ import annotations

import math

import numpy as np
import pytest

from reverb_twin.agents.numpy_actor import state_dict_shapes
from reverb_twin.agents.policy_file import SHIPPED_POLICIES, load_policy

torch = pytest.importorskip("torch")  # the reference is SB3, of the train extra
ppo = pytest.importorskip("reverb_twin.agents.ppo")

SHIPPED = sorted(SHIPPED_POLICIES.rglob("*.zip"))
SAMPLES = 100_000
FLOAT32_ROUNDING = 4e-6
"""How far SB3's float32 forward pass lies from the exact one: measured up to 1.5e-6 on the
shipped policies (two 64-wide tanh layers), an actor in float32 numpy up to 2.1e-6."""


def test_every_shipped_policy_is_checked():
    assert len(SHIPPED) >= 65 and any(p.parent.parent.name == "pendulum" for p in SHIPPED)


def _observations(policy, n: int, seed: int) -> np.ndarray:
    """Raw observations spread over and past the training distribution (to +-8 std), so that
    normalization clips some and actions saturate at +-1 for some."""
    rng = np.random.default_rng(seed)
    std = np.sqrt(policy.obs_var + policy.epsilon)
    return policy.obs_mean + std * rng.uniform(-8.0, 8.0, (n, policy.actor.obs_dim))


def _sb3(policy):
    actor_critic = ppo.actor_critic_of(policy)
    actor_critic.set_training_mode(False)
    return actor_critic


@pytest.mark.slow  # 65 files x 1e5 observations x 3 forward passes: about 3 min on 2 cores
@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(SHIPPED_POLICIES)))
def test_matches_sb3_deterministic_predict(path):
    policy = load_policy(path)
    actor_critic = _sb3(policy)
    obs = _observations(policy, SAMPLES, seed=len(str(path)))
    ours = policy.act(obs)
    # Float32, as SB3 predicts: within float32's rounding.
    theirs, _ = actor_critic.predict(policy.normalize(obs), deterministic=True)
    assert ours.shape == theirs.shape == (SAMPLES, policy.actor.action_dim)
    assert np.ptp(ours, axis=0).min() > 0.5  # the actions vary, so the comparison can fail
    np.testing.assert_allclose(ours, np.clip(theirs, -1.0, 1.0), rtol=0, atol=FLOAT32_ROUNDING)
    # The very same modules in float64, the exact function: within float32's rounding too.
    net = actor_critic.double()
    with torch.no_grad():
        x = torch.from_numpy(policy.normalize(obs).astype(np.float64))
        mean = net.action_net(net.mlp_extractor.forward_actor(x))  # Flatten: identity
    np.testing.assert_allclose(
        ours, np.clip(mean.numpy(), -1.0, 1.0), rtol=0, atol=FLOAT32_ROUNDING
    )


def _literal_action(policy, o: list[float]) -> list[float]:
    """One observation's action, scalar by scalar, from the weights by key (module doc)."""
    w = policy.weights
    clip = policy.clip_obs
    x = [
        (o[i] - policy.obs_mean[i]) / math.sqrt(policy.obs_var[i] + policy.epsilon)
        for i in range(len(o))
    ]
    x = [float(np.float32(min(max(v, -clip), clip))) for v in x]  # SB3's float32 observation
    layer = 0
    while f"mlp_extractor.policy_net.{layer}.weight" in w:
        weight = w[f"mlp_extractor.policy_net.{layer}.weight"]
        bias = w[f"mlp_extractor.policy_net.{layer}.bias"]
        x = [
            math.tanh(sum(float(weight[j, i]) * x[i] for i in range(len(x))) + float(bias[j]))
            for j in range(len(bias))
        ]
        layer += 2
    weight, bias = w["action_net.weight"], w["action_net.bias"]
    mu = [
        sum(float(weight[j, i]) * x[i] for i in range(len(x))) + float(bias[j])
        for j in range(len(bias))
    ]
    return [min(max(m, -1.0), 1.0) for m in mu]


@pytest.mark.parametrize(
    "name", ["reverb/seed0.zip", "perfect/seed1.zip", "pendulum/reverb/seed0.zip"]
)
def test_matches_a_literal_per_sample_loop(name):
    policy = load_policy(SHIPPED_POLICIES / name)
    obs = _observations(policy, 12, seed=5)
    expected = np.array([_literal_action(policy, list(o)) for o in obs])
    # The loop sums in float64, the actor in float32 as SB3 does: within float32's rounding.
    np.testing.assert_allclose(policy.act(obs), expected, rtol=0, atol=FLOAT32_ROUNDING)


def test_state_dict_shapes_are_those_sb3_builds():
    """For list and dict net_arch, with and without gSDE, and with no hidden layer at all."""
    policy = load_policy(SHIPPED_POLICIES / "reverb" / "seed0.zip")
    for net_arch, use_sde in [
        ([64, 64], True),
        ([32], False),
        ({"pi": [16, 8], "vf": [24]}, True),
        ({"pi": [], "vf": [8]}, False),
    ]:
        architecture = {"net_arch": net_arch, "use_sde": use_sde, "log_std_init": 0.0}
        built = ppo.build_actor_critic("reverb", policy.config, architecture)
        expected = [(k, tuple(v.shape)) for k, v in built.state_dict().items()]
        obs_dim, action_dim = policy.actor.obs_dim, policy.actor.action_dim
        ours = state_dict_shapes(obs_dim, action_dim, architecture)
        assert list(ours.items()) == expected, net_arch
