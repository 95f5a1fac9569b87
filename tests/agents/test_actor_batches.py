"""A policy's action for an observation is the same in whatever batch it is computed."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.agents.policy_file import SHIPPED_POLICIES, load_policy
from reverb_twin.core.row_products import BLOCK_ROWS

SHIPPED = sorted(SHIPPED_POLICIES.rglob("*.zip"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(SHIPPED_POLICIES)))
def test_an_observation_s_action_does_not_depend_on_its_batch(path):
    """Bit for bit, alone, in batches of every size around a block's and in any order: a
    run's actions, so its episode, must not depend on which runs step beside it."""
    policy = load_policy(path)
    rng = np.random.default_rng(len(str(path)))
    std = np.sqrt(policy.obs_var + policy.epsilon)
    obs = policy.obs_mean + std * rng.uniform(-3.0, 3.0, (3 * BLOCK_ROWS + 5, len(std)))
    whole = policy.act(obs)
    for size in (1, 2, BLOCK_ROWS - 1, BLOCK_ROWS, BLOCK_ROWS + 1, 2 * BLOCK_ROWS + 3):
        rows = rng.choice(len(obs), size, replace=False)
        np.testing.assert_array_equal(policy.act(obs[rows]), whole[rows], err_msg=f"{size}")
    np.testing.assert_array_equal(policy.act(obs[7]), whole[7:8])  # one observation (obs_dim,)
