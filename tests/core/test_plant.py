"""The plant against Gymnasium's own MountainCarContinuous-v0, its Jacobian, and its noise."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from reverb_twin.core.plants import MountainCar, make_plant, noisy_step
from reverb_twin.core.random_streams import EpisodeStreams, psd_factor

N = 10_000


def _random_cases(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """States within bounds (a fifth of them at the left wall, moving left) and forces in
    [-2, 2], so that the force clip, both speed clips and the wall rule all fire."""
    car = MountainCar()
    state = rng.uniform(car.low, car.high, (n, 2))
    wall = rng.random(n) < 0.2
    state[wall, 0] = rng.uniform(car.min_position, car.min_position + 0.05, wall.sum())
    state[wall, 1] = rng.uniform(-car.max_speed, 0.0, wall.sum())
    goal = rng.random(n) < 0.1  # near the goal, so that some episodes terminate
    state[goal, 0] = rng.uniform(0.4, 0.6, goal.sum())
    return state, rng.uniform(-2.0, 2.0, n)


def test_step_reward_and_goal_match_gymnasium():
    env = gymnasium.make("MountainCarContinuous-v0").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(11)
    state, force = _random_cases(rng, N)
    car = MountainCar()
    ours = car.step(state, force)
    reward, done = car.reward(ours, force), car.at_goal(ours)
    theirs = np.empty((N, 2), dtype=np.float32)
    their_reward, their_done = np.empty(N), np.empty(N, dtype=bool)
    for i in range(N):
        env.state = np.array(state[i], dtype=np.float64)
        theirs[i], their_reward[i], their_done[i], truncated, _ = env.step(np.array([force[i]]))
        assert not truncated
    # Gymnasium steps in float64, stores float32 (docs/design.md, 'Conventions'): compare as float32
    np.testing.assert_array_equal(ours.astype(np.float32), theirs)
    assert np.max(np.abs(ours - theirs)) <= 1e-7
    # Gymnasium squares with math.pow, which is off by one ulp now and then: compare to 1e-15.
    np.testing.assert_allclose(reward, their_reward, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(done, their_done)
    # Every branch was exercised, so a wrong branch could not have passed unseen.
    assert np.sum(np.abs(force) > 1) > 1000
    assert np.sum(np.abs(ours[:, 1]) == car.max_speed) > 50
    assert np.sum((ours[:, 0] == car.min_position) & (ours[:, 1] == 0)) > 200
    assert np.sum(ours[:, 0] == car.max_position) > 20
    assert 50 < done.sum() < N


def _clip_margin(state: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Distance of each case from the nearest clip edge (a kink of the step), recomputed here."""
    car = MountainCar()
    raw_v = state[:, 1] + np.clip(force, -1, 1) * car.power - car.gravity * np.cos(3 * state[:, 0])
    v = np.clip(raw_v, -car.max_speed, car.max_speed)
    raw_x = state[:, 0] + v
    return np.min(
        np.abs(
            [
                raw_v - car.max_speed,
                raw_v + car.max_speed,
                raw_x - car.min_position,
                raw_x - car.max_position,
                v,  # the wall rule switches on the sign of v
            ]
        ),
        axis=0,
    )


def test_jacobian_matches_central_differences():
    rng = np.random.default_rng(12)
    state, force = _random_cases(rng, N)
    car = MountainCar()
    h = 1e-7
    keep = _clip_margin(state, force) > 10 * h
    state, force = state[keep], force[keep]
    assert len(state) > 0.9 * N
    jac = car.jacobian(state, force)
    numeric = np.empty_like(jac)
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        numeric[:, :, j] = (car.step(state + step, force) - car.step(state - step, force)) / (2 * h)
    np.testing.assert_allclose(jac, numeric, rtol=1e-6, atol=1e-8)
    assert np.any(np.abs(jac[:, 1, 0]) > 1e-3)  # the hill term is really there


def test_jacobian_rows_are_zero_where_a_clip_is_active():
    rng = np.random.default_rng(13)
    state, force = _random_cases(rng, N)
    car = MountainCar()
    nxt, jac = car.step(state, force), car.jacobian(state, force)
    v_clipped = np.abs(nxt[:, 1]) == car.max_speed
    x_clipped = (nxt[:, 0] == car.min_position) | (nxt[:, 0] == car.max_position)
    wall = (nxt[:, 0] == car.min_position) & (nxt[:, 1] == 0)
    free = ~(v_clipped | x_clipped | wall)
    assert v_clipped.sum() > 50 and x_clipped.sum() > 200 and wall.sum() > 200
    np.testing.assert_array_equal(jac[v_clipped | wall, 1, :], 0.0)
    np.testing.assert_array_equal(jac[x_clipped, 0, :], 0.0)
    # Where the speed is clipped but the position is not, x' = x + v_max moves one for one with x.
    only_v = v_clipped & ~x_clipped
    np.testing.assert_array_equal(jac[only_v, 0], np.tile([1.0, 0.0], (only_v.sum(), 1)))
    np.testing.assert_array_equal(jac[free, 1, 1], 1.0)
    np.testing.assert_array_equal(jac[free, 0, 1], 1.0)


def test_noisy_step_stays_within_bounds():
    car = MountainCar(np.array([[1e-2, 1e-4], [1e-4, 1e-3]]))  # noise large enough to clip
    rng = np.random.default_rng(14)
    state, force = _random_cases(rng, N)
    nxt = noisy_step(car, state, force, rng)
    assert np.all((nxt >= car.low) & (nxt <= car.high))
    assert np.any(nxt == car.low) and np.any(nxt == car.high)


def test_noisy_step_noise_has_covariance_c_u():
    car = MountainCar()  # C_u of docs/design.md, 'Parameters': std (1e-3, 1e-4), correlation 0.5
    cov = car.process_noise_cov
    n = 200_000
    state = np.tile([-0.5, 0.01], (n, 1))  # far from every bound, so no clip touches the noise
    force = np.full(n, 0.3)
    noise = noisy_step(car, state, force, np.random.default_rng(15)) - car.step(state, force)
    sample = np.cov(noise.T)
    # Standard error of a sample covariance entry: sqrt((C_ii C_jj + C_ij^2) / n).
    se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / n)
    assert np.all(np.abs(sample - cov) < 5 * se)
    assert np.all(np.abs(noise.mean(axis=0)) < 5 * np.sqrt(np.diag(cov) / n))
    assert abs(np.corrcoef(noise.T)[0, 1] - 0.5) < 0.01


def test_per_episode_streams_match_running_each_episode_alone():
    car = MountainCar()
    state = car.initial_state(4, EpisodeStreams([np.random.default_rng(s) for s in range(4)]))
    alone = [car.initial_state(1, EpisodeStreams([np.random.default_rng(s)])) for s in range(4)]
    np.testing.assert_array_equal(state, np.concatenate(alone))
    streams = EpisodeStreams([np.random.default_rng(100 + s) for s in range(4)])
    batch = noisy_step(car, state, np.zeros(4), streams)
    for s in range(4):
        one = noisy_step(
            car, state[s : s + 1], np.zeros(1), EpisodeStreams([np.random.default_rng(100 + s)])
        )
        np.testing.assert_array_equal(batch[s], one[0])
    with pytest.raises(ValueError, match="3 random streams for a batch of 4"):
        noisy_step(car, state, np.zeros(4), streams[:3])


def test_initial_state_bounds_and_helpers():
    car = MountainCar()
    state = car.initial_state(5000, np.random.default_rng(16))
    assert np.all((state[:, 0] >= -0.6) & (state[:, 0] < -0.4)) and np.all(state[:, 1] == 0)
    assert abs(state[:, 0].mean() + 0.5) < 0.005
    np.testing.assert_array_equal(
        car.clip(np.array([[-5.0, 1.0], [5.0, -1.0]])),
        [
            [car.min_position, car.max_speed],
            [car.max_position, -car.max_speed],
        ],
    )
    factor = psd_factor(car.process_noise_cov)
    np.testing.assert_allclose(factor @ factor.T, car.process_noise_cov, rtol=1e-12)
    assert isinstance(make_plant("mountain_car"), MountainCar)
    with pytest.raises(ValueError, match="unknown: allowed"):
        make_plant("cart_pole")
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        MountainCar(np.eye(3))
