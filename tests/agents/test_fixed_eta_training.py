"""A fixed-eta REVERB trains, saves and runs as any scheme: its policy gives the plant action
alone, and its episodes pay kappa * eta every QI."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import PLAIN_TRAINING
from reverb_twin.agents import load_policy
from reverb_twin.agents.ppo import train
from reverb_twin.core.loading import load_config
from reverb_twin.simulation.montecarlo import run_monte_carlo

TINY_PPO = {"ppo.n_envs": 2, "ppo.n_steps": 64, "ppo.batch_size": 64, "ppo.n_epochs": 1}
TINY_PPO |= PLAIN_TRAINING


@pytest.mark.slow
def test_a_fixed_eta_scheme_trains_and_its_saved_policy_runs(tmp_path):
    scheme = "reverb-eta-max"
    config = load_config(overrides={**TINY_PPO, "plant.max_episode_steps": 40})
    policy = train(scheme, config, seed=0, total_timesteps=256, progress=False)
    path = policy.save(tmp_path / f"{scheme}.zip")
    loaded = load_policy(path, config, scheme)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 4)).astype(np.float32)
    assert loaded.act(obs).shape == (5, 1)  # the force alone: eta is the scheme's
    result = run_monte_carlo(scheme, loaded, config, 3, progress=False)
    for row in result.rows:
        charged = config.agent.kappa * config.agent.eta_max * row["steps"]
        assert row["shaped_return"] == pytest.approx(row["env_return"] - charged, rel=1e-9)
