"""The Pendulum plant against Gymnasium's own Pendulum-v1: step, reward, reset, Jacobian, config."""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from importlib import resources

import gymnasium
import numpy as np
import pytest
from gymnasium.envs.classic_control.pendulum import angle_normalize
from scipy import stats

from reverb_twin.core.config.schema import Config
from reverb_twin.core.plants import PLANTS, Pendulum, Plant, make_plant, noisy_step
from reverb_twin.core.plants.base import action_dim, periodic, state_dim, wrap_residual
from reverb_twin.core.random_streams import EpisodeStreams

N = 10_000


def _gym_env():
    """Gymnasium's PendulumEnv, without wrappers, so that its state can be set directly."""
    env = gymnasium.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    return env


def _random_cases(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """States over the whole box (theta in [-pi, pi), theta_dot in [-8, 8]) and torques in
    [-3, 3], so that the torque clip, both speed clips and the angle wrap all fire."""
    plant = Pendulum()
    state = rng.uniform(plant.low, plant.high, (n, 2))
    return state, rng.uniform(-3.0, 3.0, (n, 1))


def test_step_and_reward_match_gymnasium():
    env = _gym_env()
    rng = np.random.default_rng(21)
    state, torque = _random_cases(rng, N)
    plant = Pendulum()
    ours = plant.step(state, torque)
    reward = plant.reward(ours, torque, state)
    theirs, their_obs, their_reward = np.empty((N, 2)), np.empty((N, 3), np.float32), np.empty(N)
    for i in range(N):
        env.state = state[i].copy()
        their_obs[i], their_reward[i], terminated, truncated, _ = env.step(torque[i].copy())
        assert not terminated and not truncated
        theirs[i] = env.state
    # Our theta is wrapped, Gymnasium's runs freely: compare modulo 2 pi.
    assert np.all((ours[:, 0] >= -np.pi) & (ours[:, 0] < np.pi))
    assert np.max(np.abs(angle_normalize(ours[:, 0] - theirs[:, 0]))) <= 1e-12
    np.testing.assert_allclose(ours[:, 1], theirs[:, 1], rtol=0, atol=1e-12)
    # What Gymnasium hands out is float32 (cos, sin, theta_dot): ours agrees to its precision.
    our_obs = np.stack([np.cos(ours[:, 0]), np.sin(ours[:, 0]), ours[:, 1]], axis=1)
    assert np.max(np.abs(our_obs.astype(np.float32) - their_obs)) <= 1e-7
    np.testing.assert_allclose(reward, their_reward, rtol=1e-14, atol=1e-15)
    # Every branch was exercised, so a wrong branch could not have passed unseen.
    assert np.sum(np.abs(torque) > env.max_torque) > 2000
    assert np.sum(theirs[:, 1] == env.max_speed) > 100
    assert np.sum(theirs[:, 1] == -env.max_speed) > 100
    assert np.sum((theirs[:, 0] < -np.pi) | (theirs[:, 0] >= np.pi)) > 100  # the wrap
    assert 500 < plant.at_goal(state).sum() < N


def _kink_margin(env, state: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """Distance of each case from the nearest kink of the step (the speed clip, the wrap of
    theta'), recomputed here from Gymnasium's constants."""
    u = np.clip(torque[:, 0], -env.max_torque, env.max_torque)
    accel = 3 * env.g / (2 * env.l) * np.sin(state[:, 0]) + 3.0 / (env.m * env.l**2) * u
    raw_speed = state[:, 1] + accel * env.dt
    raw_theta = state[:, 0] + np.clip(raw_speed, -env.max_speed, env.max_speed) * env.dt
    return np.min(
        np.abs([raw_speed - env.max_speed, raw_speed + env.max_speed, np.abs(raw_theta) - np.pi]),
        axis=0,
    )


def test_jacobian_matches_central_differences():
    env = _gym_env()
    rng = np.random.default_rng(22)
    state, torque = _random_cases(rng, N)
    plant = Pendulum()
    h = 1e-6
    # Both the state and its neighbours +-h must lie on one side of every kink.
    keep = _kink_margin(env, state, torque) > 10 * h
    state, torque = state[keep], torque[keep]
    assert len(state) > 0.9 * N
    jac = plant.jacobian(state, torque)
    numeric = np.empty_like(jac)
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        diff = plant.step(state + step, torque) - plant.step(state - step, torque)
        numeric[:, :, j] = diff / (2 * h)
    np.testing.assert_allclose(jac, numeric, rtol=1e-6, atol=1e-8)
    assert np.any(np.abs(jac[:, 1, 0]) > 0.5)  # gravity's term is really there
    assert np.sum(np.abs(plant.step(state, torque)[:, 1]) == env.max_speed) > 100  # clipped rows


def test_jacobian_rows_are_zero_where_the_speed_clip_is_active():
    env = _gym_env()
    rng = np.random.default_rng(23)
    state, torque = _random_cases(rng, N)
    plant = Pendulum()
    nxt, jac = plant.step(state, torque), plant.jacobian(state, torque)
    clipped = np.abs(nxt[:, 1]) == env.max_speed
    assert clipped.sum() > 200
    np.testing.assert_array_equal(jac[clipped, 1, :], 0.0)
    # theta' = theta + 8 dt then moves one for one with theta and not at all with theta_dot.
    np.testing.assert_array_equal(jac[clipped, 0], np.tile([1.0, 0.0], (clipped.sum(), 1)))
    np.testing.assert_array_equal(jac[~clipped, 1, 1], 1.0)
    np.testing.assert_array_equal(jac[~clipped, 0, 1], env.dt)


def test_initial_state_is_gymnasiums_reset_distribution():
    plant = Pendulum()
    n = 20_000
    state = plant.initial_state(n, np.random.default_rng(24))
    theta, speed = state[:, 0], state[:, 1]
    assert stats.kstest(theta, "uniform", args=(-np.pi, 2 * np.pi)).pvalue > 0.01
    assert stats.kstest(speed, "uniform", args=(-1.0, 2.0)).pvalue > 0.01
    # The test has the power to see a range 10% too narrow.
    assert stats.kstest(speed, "uniform", args=(-0.9, 1.8)).pvalue < 1e-6
    assert abs(np.corrcoef(theta, speed)[0, 1]) < 4 / np.sqrt(n)


def test_initial_state_draws_gymnasiums_numbers_for_the_same_generator():
    env = _gym_env()
    plant = Pendulum()
    # One Generator per episode: episode s is Gymnasium's reset(seed=s), bit for bit.
    ours = plant.initial_state(20, EpisodeStreams([np.random.default_rng(s) for s in range(20)]))
    for s in range(20):
        env.reset(seed=s)
        np.testing.assert_array_equal(ours[s], env.state)
    # One Generator for the batch: Gymnasium's successive resets from one seed.
    ours = plant.initial_state(20, np.random.default_rng(7))
    env.reset(seed=7)
    for i in range(20):
        np.testing.assert_array_equal(ours[i], env.state)
        env.reset()


def test_initial_state_is_reproducible_per_generator():
    plant = Pendulum()
    a = plant.initial_state(50, np.random.default_rng(25))
    np.testing.assert_array_equal(a, plant.initial_state(50, np.random.default_rng(25)))
    assert not np.array_equal(a, plant.initial_state(50, np.random.default_rng(26)))
    batch = plant.initial_state(
        4, EpisodeStreams([np.random.default_rng(100 + s) for s in range(4)])
    )
    alone = [
        plant.initial_state(1, EpisodeStreams([np.random.default_rng(100 + s)])) for s in range(4)
    ]
    np.testing.assert_array_equal(batch, np.concatenate(alone))
    with pytest.raises(ValueError, match="3 random streams for a batch of 4"):
        plant.initial_state(4, EpisodeStreams([np.random.default_rng(s) for s in range(3)]))


def test_at_goal_is_upright_within_0_3_rad():
    plant = Pendulum()
    rng = np.random.default_rng(27)
    theta = rng.uniform(-3 * np.pi, 3 * np.pi, N)  # unwrapped too, as a belief mean may be
    state = np.stack([theta, rng.uniform(-8, 8, N)], axis=1)
    expected = np.abs(angle_normalize(theta)) < 0.3
    np.testing.assert_array_equal(plant.at_goal(state), expected)
    assert 200 < expected.sum() < N - 200
    edges = np.array([[0.29, 0.0], [-0.29, 5.0], [0.31, 0.0], [2 * np.pi + 0.1, 0.0], [np.pi, 0]])
    np.testing.assert_array_equal(plant.at_goal(edges), [True, True, False, True, False])


def test_clip_wraps_theta_and_clips_theta_dot():
    plant = Pendulum()
    rng = np.random.default_rng(28)
    state = np.stack([rng.uniform(-20, 20, N), rng.uniform(-20, 20, N)], axis=1)
    out = plant.clip(state)
    assert np.all((out[:, 0] >= -np.pi) & (out[:, 0] < np.pi))
    # The same angle: its sine and cosine are unchanged.
    np.testing.assert_allclose(np.cos(out[:, 0]), np.cos(state[:, 0]), atol=1e-12)
    np.testing.assert_allclose(np.sin(out[:, 0]), np.sin(state[:, 0]), atol=1e-12)
    np.testing.assert_array_equal(out[:, 1], np.clip(state[:, 1], -8.0, 8.0))
    assert np.all((out >= plant.low) & (out <= plant.high))
    inside = plant.clip(out)
    np.testing.assert_allclose(inside, out, rtol=0, atol=1e-15)


def test_wrap_residual_wraps_only_the_angle():
    angles = periodic(Pendulum)
    np.testing.assert_array_equal(angles, [True, False])
    residual = wrap_residual(np.array([[3.1 - (-3.1), 3.1 - (-3.1)]]), angles)
    np.testing.assert_allclose(residual[0, 0], 6.2 - 2 * np.pi, rtol=1e-12)  # about -0.083
    assert abs(residual[0, 0]) < 0.09
    assert residual[0, 1] == pytest.approx(6.2)


def test_noisy_step_wraps_and_stays_within_bounds():
    plant = Pendulum(np.diag([1e-2, 1.0]))  # noise large enough to wrap and to clip
    rng = np.random.default_rng(29)
    state, torque = _random_cases(rng, N)
    nxt = noisy_step(plant, state, torque, rng)
    assert np.all((nxt[:, 0] >= -np.pi) & (nxt[:, 0] < np.pi))
    assert np.all(np.abs(nxt[:, 1]) <= 8.0)
    assert np.any(nxt[:, 1] == 8.0) and np.any(nxt[:, 1] == -8.0)


def test_protocol_conformance_and_registration():
    env = _gym_env()
    plant = Pendulum()
    assert isinstance(plant, Plant)
    assert state_dim(plant) == 2 and action_dim(plant) == 1
    assert [(f.name, f.unit, f.periodic) for f in plant.features] == [
        ("theta", "rad", True),
        ("theta_dot", "rad/s", False),
    ]
    np.testing.assert_array_equal(plant.action_low, env.action_space.low)
    np.testing.assert_array_equal(plant.action_high, env.action_space.high)
    assert plant.max_episode_steps == gymnasium.spec("Pendulum-v1").max_episode_steps
    np.testing.assert_array_equal(plant.high, [np.pi, env.max_speed])
    np.testing.assert_array_equal(plant.low, -plant.high)
    assert not plant.terminates_at_goal and plant.success_window == 100
    assert PLANTS["pendulum"] is Pendulum and make_plant("pendulum").name == "pendulum"
    np.testing.assert_array_equal(make_plant("pendulum").process_noise_cov, np.diag([1e-6, 1e-4]))
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        Pendulum(np.eye(3))


def test_default_config_matches_the_plant():
    plant = Pendulum()
    path = resources.files("reverb_twin") / "configs" / plant.default_config
    data = tomllib.loads(path.read_text())
    sections = typing.get_type_hints(Config)
    assert set(data) == set(sections)
    for name, values in data.items():
        assert set(values) <= {f.name for f in dataclasses.fields(sections[name])}, name
    assert data["plant"]["name"] == plant.name
    assert data["plant"]["max_episode_steps"] == plant.max_episode_steps
    np.testing.assert_array_equal(data["plant"]["process_noise_cov"], plant.process_noise_cov)
    k = state_dim(plant)
    assert len(data["network"]["sensors_per_feature"]) == len(data["network"]["noise_std_range"])
    assert len(data["network"]["sensors_per_feature"]) == k
    # The initial belief is the reset distribution's mean and variance.
    sample = plant.initial_state(200_000, np.random.default_rng(30))
    np.testing.assert_allclose(data["twin"]["initial_mean"], sample.mean(axis=0), atol=0.02)
    np.testing.assert_allclose(data["twin"]["initial_variance"], sample.var(axis=0), rtol=0.01)
    assert len(data["twin"]["dt_requirement"]) == k
