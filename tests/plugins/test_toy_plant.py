"""The K = 3 toy plant end to end: twin, env, a training smoke run, the Monte Carlo runner,
figures and report. Its metrics and figures name its three features."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import toy_plant  # noqa: F401  (registers the plant "toy3")
from conftest import qi
from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.loading import load_config
from reverb_twin.core.twin import DigitalTwin
from reverb_twin.envs import TwinEnv, TwinVectorEnv
from reverb_twin.results.tables import read_table
from reverb_twin.studies.reproduce import reproduce

FEATURES = ("place", "speed", "push")


@pytest.fixture(scope="module")
def config():
    return load_config(overrides={"plant.name": "toy3"})


def test_the_default_config_comes_from_the_plant(config):
    assert config.plant.name == "toy3" and len(config.twin.dt_requirement) == 3
    assert config.network.n_sensors == 9


def test_twin_and_env_with_three_features(config):
    twin = DigitalTwin(config, "reverb", batch_size=4)
    rng = np.random.default_rng(0)
    state = twin.plant.initial_state(4, rng)
    out = qi(twin, state, np.ones(4), np.full((4, 3), 1e3), rng)
    assert out.mean.shape == (4, 3) and out.cov.shape == (4, 3, 3)
    for scheme in ("reverb", "perfect", "traditional"):
        env = TwinEnv(scheme, config)
        check_env(env, skip_render_check=True)
    assert TwinEnv("reverb", config).action_space.shape == (1 + 3,)
    vector = TwinVectorEnv(3, "error", config)
    obs, _ = vector.reset(seed=1)
    assert obs.shape == (3, 2 * 3)


@pytest.mark.slow
def test_reproduce_trains_runs_and_reports_every_feature(config, tmp_path):
    out = reproduce(
        tmp_path / "toy",
        runs=4,
        schemes=["reverb", "perfect", "error"],
        controller="train",
        train_seeds=(0, 1),
        config=config,
        progress=False,
        log=lambda _: None,
    )
    summary = json.loads((out / "summary.json").read_text())["schemes"]
    assert list(summary) == ["reverb", "perfect", "error"]
    for feature in FEATURES:
        assert all(f"mrmse_{feature}" in entry for entry in summary.values())
    header = list(read_table(out / "episodes" / "reverb.parquet"))
    assert [c for c in header if c.startswith("rmse_")] == [f"rmse_{f}" for f in FEATURES]
    report = (out / "report.md").read_text()
    for feature in FEATURES:
        assert f"MRMSE {feature}" in report
    assert "## Checks" not in report  # the paper's checks are for the paper's plant
    figures = {p.name for p in out.glob("*.png")}
    assert {"fig3_trajectories.png", "fig3_state_space.png", "fig4_power_mrmse.png"} <= figures
    assert "fig5_uncertainty_evolution.png" in figures
    with np.load(out / "state_space.npz") as grid:
        assert grid["feature_names"].tolist() == ["place", "speed"]


def test_the_mountain_car_heuristic_refuses_another_plant(config):
    with pytest.raises(ValueError, match="mountain_car"):
        EnergyPumpingController("reverb", config)


def test_the_state_space_grid_bins_any_two_chosen_features(config):
    from reverb_twin.agents.ppo import train
    from reverb_twin.simulation.montecarlo import run_monte_carlo

    policy = train("reverb", config, total_timesteps=128, progress=False)
    result = run_monte_carlo("reverb", policy, config, 3, progress=False, state_space=(2, 0))
    assert result.state_space.feature_names == ("push", "place")
    assert result.state_space.count.sum() == result.columns["steps"].sum()
