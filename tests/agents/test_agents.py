"""The controllers: the energy-pumping heuristic solves every scheme, its eta rule, and PPO
training through Stable-Baselines3 (a smoke run, reproducibility per seed, checkpoints, logs,
and a diverged training named as such)."""

from __future__ import annotations

import csv
import re
import subprocess
import sys

import numpy as np
import pytest
import torch

from conftest import PLAIN_TRAINING
from reverb_twin.agents import (
    EnergyPumpingController,
    TrainedPolicy,
    TrainingDivergedError,
    load_policy,
    ppo,
)
from reverb_twin.agents.ppo import train
from reverb_twin.core.loading import load_config
from reverb_twin.core.schemes import PAPER_SCHEMES as SCHEMES
from reverb_twin.envs import TwinEnv, TwinVecEnv, TwinVectorEnv

SMALL_PPO = {"ppo.n_envs": 4, "ppo.n_steps": 128, "ppo.batch_size": 128, "ppo.n_epochs": 2}
SMALL_PPO |= PLAIN_TRAINING
TIMESTEPS = 2048


# --- the heuristic ---------------------------------------------------------------------------
@pytest.mark.parametrize("scheme", SCHEMES)
def test_heuristic_reaches_the_goal_in_every_scheme(scheme):
    seeds = [0, 1, 2, 3, 1000, 2024]
    venv = TwinVectorEnv(len(seeds), scheme)
    controller = EnergyPumpingController(scheme, venv.config)
    obs, _ = venv.reset(seed=seeds)
    first_end = np.zeros(len(seeds), dtype=np.int64)
    goal = np.zeros(len(seeds), dtype=bool)
    for t in range(1, 1000):
        obs, _, terminated, truncated, _ = venv.step(controller.act(obs))
        new = (terminated | truncated) & (first_end == 0)
        first_end[new] = t
        goal |= new & terminated
        if first_end.all():
            break
    assert goal.all(), f"{scheme}: episodes ended at {first_end}, goal {goal}"
    assert first_end.max() < 999


def test_heuristic_pushes_with_the_believed_velocity():
    cfg = load_config()
    for scheme in ("perfect", "reverb"):
        env = TwinEnv(scheme)
        controller = EnergyPumpingController(scheme, cfg)
        obs, _ = env.reset(seed=0)
        for _ in range(60):
            action = controller.act(obs[None])
            assert action.shape == (1, env.action_space.shape[0]) and action.dtype == np.float32
            obs, _, _, _, info = env.step(action[0])
            believed = info["belief_mean"][1]
            next_action = controller.act(obs[None])[0]
            assert next_action[0] == (1.0 if believed >= 0 else -1.0)


def test_heuristic_eta_rule_through_the_envs_map():
    cfg = load_config()
    env = TwinEnv("reverb")
    for eta_near_goal, near_goal in ((1e4, 0.2), (300.0, -0.3)):
        controller = EnergyPumpingController("reverb", cfg, eta_near_goal, near_goal)
        obs, _ = env.reset(seed=1)
        far = near = 0
        for _ in range(130):
            action = controller.act(obs[None])[0]
            believed = env.engine.twin.mean[0, 0]  # the belief the agent's obs shows
            obs, _, terminated, _, info = env.step(action)
            want = eta_near_goal if believed > near_goal else cfg.agent.eta_min
            # The action is float32 (the env's action space), so eta comes back to ~1e-7.
            np.testing.assert_allclose(info["eta"], [want, want], rtol=1e-6)
            far += believed <= near_goal
            near += believed > near_goal
            if terminated:
                break
        assert far > 0 and near > 0  # both sides of the rule were exercised


def test_heuristic_bad_arguments():
    cfg = load_config()
    with pytest.raises(ValueError, match=r"eta_near_goal = 0.5 is out of range: allowed \[eta_min"):
        EnergyPumpingController("reverb", cfg, eta_near_goal=0.5)
    with pytest.raises(ValueError, match=r"eta_near_goal = 10000000.0 is out of range"):
        EnergyPumpingController("reverb", cfg, eta_near_goal=1e7)
    with pytest.raises(ValueError, match="scheme 'best' is unknown"):
        EnergyPumpingController("best", cfg)


# --- PPO -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_config():
    return load_config(overrides=SMALL_PPO)


@pytest.fixture(scope="module")
def trained(small_config, tmp_path_factory):
    """Three tiny runs: seed 0, seed 0 again with checkpoints and CSV logs, seed 1."""
    out = tmp_path_factory.mktemp("ppo")
    plain = train("reverb", small_config, seed=0, total_timesteps=TIMESTEPS, progress=False)
    logged = train(
        "reverb",
        small_config,
        seed=0,
        total_timesteps=TIMESTEPS,
        progress=False,
        out_dir=out,
        checkpoint_every=1024,
        csv_log=True,
    )
    other = train("reverb", small_config, seed=1, total_timesteps=TIMESTEPS, progress=False)
    return {"plain": plain, "logged": logged, "other": other, "out": out}


def test_make_model_passes_the_ppo_block_through():
    """Every name of SB3_HYPERPARAMETERS is a [ppo] field that reaches PPO as it is."""
    config = load_config(
        overrides={
            **SMALL_PPO,
            "ppo.learning_rate": 1e-3,
            "ppo.gae_lambda": 0.8,
            "ppo.ent_coef": 0.01,
        }
    )
    _, model = ppo.make_model(TwinVecEnv(4, "reverb", config), config)
    for name in ppo.SB3_HYPERPARAMETERS:
        value = getattr(model, name)
        passed = value(1.0) if callable(value) else value  # clip_range becomes a schedule
        assert passed == getattr(config.ppo, name), name
    assert model.policy.log_std.detach().eq(config.ppo.log_std_init).all()


def parameters(policy: TrainedPolicy) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(v) for k, v in policy.weights.items()}


@pytest.mark.slow
def test_training_smoke_run_gives_a_policy_that_acts(trained, small_config):
    policy = trained["plain"]
    assert isinstance(policy, TrainedPolicy) and policy.scheme == "reverb"
    assert policy.meta["total_timesteps"] == TIMESTEPS and policy.meta["seed"] == 0
    venv = TwinVectorEnv(16, "reverb", small_config)
    obs, _ = venv.reset(seed=5)
    for _ in range(20):
        action = policy.act(obs)
        assert action.shape == (16, 3)
        assert np.all(action >= -1.0) and np.all(action <= 1.0)
        np.testing.assert_array_equal(policy.act(obs), action)  # deterministic
        obs, *_ = venv.step(action)
    assert policy.act(obs[0]).shape == (1, 3)  # one observation is a batch of one
    # The normalization statistics are VecNormalize's, learned from what the env showed.
    assert policy.obs_mean.shape == policy.obs_var.shape == (4,)
    assert np.all(policy.obs_var > 0) and not np.allclose(policy.obs_mean, 0.0)


@pytest.mark.slow
def test_same_scheme_and_seed_train_the_same_policy(trained):
    a, b = parameters(trained["plain"]), parameters(trained["logged"])
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name
    np.testing.assert_array_equal(trained["plain"].obs_mean, trained["logged"].obs_mean)
    np.testing.assert_array_equal(trained["plain"].obs_var, trained["logged"].obs_var)


@pytest.mark.slow
def test_another_seed_trains_another_policy(trained):
    a, c = parameters(trained["plain"]), parameters(trained["other"])
    assert any(not torch.equal(a[name], c[name]) for name in a)
    assert not np.array_equal(trained["plain"].obs_mean, trained["other"].obs_mean)


@pytest.mark.slow
def test_checkpoints_and_csv_logs(trained, small_config):
    out = trained["out"]
    checkpoint = out / "reverb-checkpoint.zip"
    assert checkpoint.is_file()
    policy = load_policy(checkpoint, small_config, "reverb")
    assert policy.meta["total_timesteps"] == TIMESTEPS  # the last one, at 2 x 1024
    assert policy.meta["seed"] == 0
    obs = np.random.default_rng(0).uniform(-1, 1, (8, 4)).astype(np.float32)
    assert policy.act(obs).shape == (8, 3)
    progress = out / "logs" / "reverb" / "progress.csv"
    with progress.open() as handle:
        rows = list(csv.DictReader(handle))
    assert rows and "time/total_timesteps" in rows[0]
    assert int(rows[-1]["time/total_timesteps"]) == TIMESTEPS
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temp files


def test_train_bad_arguments(small_config, tmp_path):
    with pytest.raises(ValueError, match="total_timesteps = 0 is out of range"):
        train("reverb", small_config, total_timesteps=0, progress=False)
    with pytest.raises(ValueError, match="unknown"):
        train("ppo", small_config, total_timesteps=10, progress=False)
    with pytest.raises(ValueError, match="need out_dir"):
        train("reverb", small_config, total_timesteps=10, progress=False, csv_log=True)


# --- a diverged training -----------------------------------------------------------------------
TINY_PPO = {"ppo.n_envs": 2, "ppo.n_steps": 64, "ppo.batch_size": 64, "ppo.n_epochs": 1}


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["cost", "reverb"])
def test_a_diverged_training_is_named_in_one_line(scheme):
    # A huge step diverges after an update. (A huge initial std, ppo.log_std_init = 700, once
    # caught before the first rollout, is now refused by the config: tests/core/test_config.py.)
    config = load_config(overrides=TINY_PPO | {"ppo.learning_rate": 1e10})
    with pytest.raises(TrainingDivergedError) as err:
        train(scheme, config, seed=3, total_timesteps=512, progress=False)
    message = str(err.value)
    assert "\n" not in message and len(message) < 300
    found = re.search(rf"scheme '{scheme}' \(seed 3\) diverged at timestep (\d+): ", message)
    assert found, message
    at = int(found[1])
    assert 0 < at <= 512 and at % 128 == 0
    assert "smaller ppo.learning_rate" in message and "ppo.log_std_init" in message
    assert isinstance(err.value, ValueError)


@pytest.mark.slow
def test_a_diverged_training_clears_its_progress_bar(capsys):
    """On a terminal, the one-line error that follows then stands alone."""
    config = load_config(overrides=TINY_PPO | {"ppo.learning_rate": 1e10})
    with pytest.raises(TrainingDivergedError):
        train("perfect", config, total_timesteps=512, progress=True)
    err = capsys.readouterr().err
    assert "train perfect (seed 0)" in err  # the bar was drawn
    assert err.rsplit("\r", 1)[-1] == ""  # and then erased: the line ends blank


@pytest.mark.slow
def test_a_divergence_inside_an_update_is_named_too(monkeypatch):
    """Without the check before each rollout, torch's Normal fails mid-update on NaN weights."""
    monkeypatch.setattr(ppo._DivergenceGuard, "_on_rollout_start", lambda self: None)
    config = load_config(overrides=TINY_PPO | {"ppo.learning_rate": 1e10})
    with pytest.raises(TrainingDivergedError, match=r"diverged at timestep \d+: "):
        train("reverb", config, seed=0, total_timesteps=512, progress=False)


@pytest.mark.slow
def test_other_value_errors_in_training_are_not_called_divergence(monkeypatch):
    def fail(*args, **kwargs):
        raise ValueError("not a divergence")

    monkeypatch.setattr(ppo.PPO, "train", fail)
    config = load_config(overrides=TINY_PPO)
    with pytest.raises(ValueError, match="not a divergence") as err:
        train("reverb", config, seed=0, total_timesteps=512, progress=False)
    assert not isinstance(err.value, TrainingDivergedError)


@pytest.mark.slow
def test_cli_train_exits_2_with_one_line_for_a_diverged_training(tmp_path):
    argv = [
        sys.executable, "-m", "reverb_twin.cli", "train", "--scheme", "perfect",
        "--timesteps", "512", "--out", str(tmp_path), "--quiet", "--set", "ppo.n_envs=2",
        "--set", "ppo.n_steps=64", "--set", "ppo.batch_size=64", "--set", "ppo.n_epochs=1",
        "--set", "ppo.learning_rate=1e10",
    ]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("reverb-twin: error: PPO training of scheme 'perfect' (seed 0)")
    assert "diverged at timestep" in lines[0]
    assert not (tmp_path / "perfect.zip").exists()


@pytest.mark.slow
def test_train_passes_user_callbacks_through(small_config):
    """An SB3 callback of the user's sees every step and the end of training."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Counter(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.steps, self.ended = 0, False

        def _on_step(self) -> bool:
            self.steps += 1
            return True

        def _on_training_end(self) -> None:
            self.ended = True

    one, two = Counter(), Counter()
    policy = train("perfect", small_config, total_timesteps=256, progress=False, callback=one)
    train("perfect", small_config, total_timesteps=256, progress=False, callback=[two])
    n_envs = small_config.ppo.n_envs
    assert one.steps * n_envs == policy.meta["total_timesteps"] == two.steps * n_envs
    assert one.ended and two.ended
