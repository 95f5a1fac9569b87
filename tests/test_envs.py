"""The single Gymnasium env: API conformance (Gymnasium's own checker), spaces, seeding, the
reward shaping and eta map, the info it reports, what each scheme shows the agent, and the goal."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.classic_control.continuous_mountain_car import Continuous_MountainCarEnv
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.config import SCHEMES, load_config
from reverb_twin.envs import ENV_ID, MountainCarTwinEnv

INFO_KEYS = ("true_state", "belief_mean", "belief_variance", "selected", "power", "xi2_bar")

# The reference bounds of the agent's scaled state: Gymnasium's own observation box.
_GYM = Continuous_MountainCarEnv()
LOW, HIGH = _GYM.observation_space.low.astype(np.float64), _GYM.observation_space.high
HIGH = HIGH.astype(np.float64)
GOAL_POSITION = _GYM.goal_position


def scaled(state: np.ndarray) -> np.ndarray:
    return (2.0 * (state - LOW) / (HIGH - LOW) - 1.0).astype(np.float32)


def rollout(env: gym.Env, seed: int, steps: int, action_seed: int = 0) -> list[tuple]:
    """(obs, reward, terminated, truncated, info) of ``steps`` random-action steps."""
    actions = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for _ in range(steps):
        action = actions.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        out.append(env.step(action))
    return out


def assert_same_trajectory(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for (oa, ra, ta, ua, ia), (ob, rb, tb, ub, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert (ra, ta, ua) == (rb, tb, ub)
        assert ia.keys() == ib.keys()
        for key in ia:
            np.testing.assert_array_equal(ia[key], ib[key], err_msg=key)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_gymnasium_env_checker_passes(scheme):
    check_env(gym.make(ENV_ID, scheme=scheme).unwrapped, skip_render_check=True)
    check_env(MountainCarTwinEnv(scheme), skip_render_check=True)


def test_registered_env_has_gymnasiums_999_step_time_limit():
    env = gym.make(ENV_ID, scheme="perfect")
    assert env.spec.max_episode_steps == 999
    wrapper = env
    while not isinstance(wrapper, TimeLimit):  # it sits under the checker wrappers
        assert isinstance(wrapper, gym.Wrapper), "no TimeLimit around the registered env"
        wrapper = wrapper.env
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated and steps < 1500:  # zero force never leaves the valley
        _, _, terminated, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        steps += 1
        assert not terminated
    assert steps == 999 and truncated


@pytest.mark.parametrize("scheme", SCHEMES)
def test_spaces_per_scheme(scheme):
    env = MountainCarTwinEnv(scheme)
    assert env.action_space.shape == ((3,) if scheme == "reverb" else (1,))
    assert env.observation_space.shape == ((2,) if scheme in ("perfect", "traditional") else (4,))
    assert env.action_space.dtype == np.float32 and env.observation_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    obs, _ = env.reset(seed=1)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_same_seed_same_trajectory_different_seed_different(scheme):
    env = MountainCarTwinEnv(scheme)
    global_state = np.random.get_state()[1].copy()  # noqa: NPY002 (checked untouched)
    first = rollout(env, seed=11, steps=40)
    rollout(env, seed=99, steps=17, action_seed=5)  # leave any hidden state somewhere else
    again = rollout(env, seed=11, steps=40)
    fresh = rollout(MountainCarTwinEnv(scheme), seed=11, steps=40)
    assert_same_trajectory(first, again)
    assert_same_trajectory(first, fresh)
    other = rollout(MountainCarTwinEnv(scheme), seed=12, steps=40)
    assert not np.array_equal(first[0][4]["true_state"], other[0][4]["true_state"])
    assert not np.array_equal(first[-1][0], other[-1][0])
    # Nothing draws from NumPy's global generator.
    np.testing.assert_array_equal(np.random.get_state()[1], global_state)  # noqa: NPY002


@pytest.mark.parametrize("scheme", SCHEMES)
def test_all_randomness_is_drawn_from_env_np_random(scheme):
    """Swap the env's generator mid-episode: the rest of the episode follows only it."""
    a, b = MountainCarTwinEnv(scheme), MountainCarTwinEnv(scheme)
    a.reset(seed=3)
    b.reset(seed=3)
    for env in (a, b):
        env.np_random = np.random.default_rng(77)
    ra = [a.step(a.action_space.low * 0.5) for _ in range(20)]
    rb = [b.step(b.action_space.low * 0.5) for _ in range(20)]
    assert_same_trajectory(ra, rb)
    b.np_random = np.random.default_rng(78)  # from here on b must differ
    ra = [a.step(a.action_space.low * 0.5)[4]["true_state"] for _ in range(5)]
    rb = [b.step(b.action_space.low * 0.5)[4]["true_state"] for _ in range(5)]
    assert not np.array_equal(ra, rb)


def test_reward_is_plant_reward_minus_kappa_mean_eta():
    cfg = load_config()
    env = MountainCarTwinEnv("reverb")
    env.reset(seed=4)
    lo, hi = np.log(cfg.agent.eta_min), np.log(cfg.agent.eta_max)
    rng = np.random.default_rng(8)
    seen_cost = False
    for _ in range(60):
        action = rng.uniform(-1, 1, 3).astype(np.float32)
        _, reward, terminated, _, info = env.step(action)
        u = action[1:].astype(np.float64)
        eta = np.exp(lo + (u + 1.0) / 2.0 * (hi - lo))
        np.testing.assert_allclose(info["eta"], eta, rtol=1e-12)
        # Gymnasium's MountainCarContinuous reward: +100 at the goal, -0.1 a^2 every step.
        plant = (100.0 if terminated else 0.0) - 0.1 * float(action[0]) ** 2
        assert info["env_reward"] == pytest.approx(plant, rel=1e-12, abs=1e-15)
        assert reward == pytest.approx(plant - cfg.agent.kappa * eta.mean(), rel=1e-12, abs=1e-15)
        seen_cost |= cfg.agent.kappa * eta.mean() > 1e-3
    assert seen_cost  # some steps asked for enough accuracy that the cost shows


def test_eta_map_endpoints_and_requirement():
    cfg = load_config()
    env = MountainCarTwinEnv("reverb")
    env.reset(seed=5)
    xi2 = np.array(cfg.twin.dt_requirement)
    for u, eta in ((-1.0, cfg.agent.eta_min), (1.0, cfg.agent.eta_max)):
        _, reward, _, _, info = env.step(np.array([0.0, u, u], dtype=np.float32))
        np.testing.assert_allclose(info["eta"], [eta, eta], rtol=1e-12)
        np.testing.assert_allclose(info["xi2_bar"], np.minimum(xi2, 1.0 / eta), rtol=1e-12)
        assert reward == pytest.approx(-cfg.agent.kappa * eta, rel=1e-12)
    # eta = 1e6 asks for more than the DT requirement, so xi2_bar is 1/eta, not xi^2.
    assert np.all(info["xi2_bar"] < xi2)
    # One feature at each end: the map is per feature.
    _, _, _, _, info = env.step(np.array([0.0, -1.0, 1.0], dtype=np.float32))
    np.testing.assert_allclose(info["eta"], [cfg.agent.eta_min, cfg.agent.eta_max], rtol=1e-12)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_info_fields(scheme):
    cfg = load_config()
    env = MountainCarTwinEnv(scheme)
    m = cfg.network.n_sensors
    obs, _ = env.reset(seed=6)
    rng = np.random.default_rng(0)
    xi2 = np.array(cfg.twin.dt_requirement)
    for _ in range(30):
        obs, _, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        assert set(INFO_KEYS) <= info.keys()
        assert info["true_state"].shape == info["belief_mean"].shape == (2,)
        assert info["belief_variance"].shape == info["xi2_bar"].shape == (2,)
        assert info["selected"].dtype == bool and info["selected"].shape == (m,)
        assert np.all(info["belief_variance"] >= 0.0)
        assert np.isfinite(info["power"]) and info["power"] >= 0.0
        assert (info["power"] > 0) == info["selected"].any()
        expected = np.minimum(xi2, 1.0 / info["eta"]) if scheme == "reverb" else xi2
        np.testing.assert_allclose(info["xi2_bar"], expected, rtol=1e-12)
        assert ("eta" in info) == (scheme == "reverb")
        if scheme in ("reverb", "cost", "error"):
            # The agent sees the belief: its scaled mean, then its scaled log-std.
            np.testing.assert_allclose(obs[:2], scaled(info["belief_mean"]), atol=1e-6)


def test_perfect_sees_the_scaled_true_state_and_queries_nobody():
    env = MountainCarTwinEnv("perfect")
    obs, info = env.reset(seed=7)
    np.testing.assert_allclose(obs, scaled(info["true_state"]), atol=1e-6)
    for _ in range(50):
        obs, _, _, _, info = env.step(np.ones(1, dtype=np.float32))
        np.testing.assert_allclose(obs, scaled(info["true_state"]), atol=1e-6)
        assert not info["selected"].any() and info["power"] == 0.0
        np.testing.assert_array_equal(info["belief_mean"], info["true_state"])


def test_traditional_sees_the_scaled_raw_reading_of_one_sa_per_feature():
    env = MountainCarTwinEnv("traditional")
    net = env.engine.twin.network
    H = np.asarray(net.H)[:, 0, :]  # (M, K): each SA reads one feature (D = 1)
    noise_var = np.asarray(net.noise_cov)[:, 0, 0]
    twin_step = env.engine.twin.step
    readings = []

    def spy(*args, **kwargs):  # keep each QI's raw readings (B, M, D), NaN where not sent
        out = twin_step(*args, **kwargs)
        readings.append(out.readings[0, :, 0].copy())
        return out

    env.engine.twin.step = spy
    z = []
    chosen = set()
    for seed in range(4):
        env.reset(seed=seed)
        for _ in range(100):
            obs, _, _, _, info = env.step(np.ones(1, dtype=np.float32))
            sel = np.flatnonzero(info["selected"])
            assert sorted(H[sel].argmax(axis=1)) == [0, 1]  # one SA per feature
            chosen.update(sel.tolist())
            assert np.isnan(readings[-1][~info["selected"]]).all()  # only they transmitted
            np.testing.assert_allclose(obs, scaled(info["belief_mean"]), atol=1e-6)
            for m in sel:
                k = int(H[m].argmax())
                # The belief is that SA's reading, with that SA's noise variance.
                assert info["belief_mean"][k] == pytest.approx(readings[-1][m], rel=1e-12)
                assert info["belief_variance"][k] == pytest.approx(noise_var[m], rel=1e-9)
                z.append((info["belief_mean"][k] - info["true_state"][k]) / np.sqrt(noise_var[m]))
    z = np.asarray(z)
    # A raw reading o = s + w: standardized errors are N(0, 1) (800 samples).
    assert abs(z.mean()) < 0.15 and 0.85 < z.std() < 1.15
    assert len(chosen) > 10  # drawn at random, not a fixed SA per feature


def test_unknown_scheme_is_a_clear_value_error():
    with pytest.raises(ValueError, match=r"scheme 'voi' is unknown: allowed reverb, perfect"):
        MountainCarTwinEnv("voi")
    with pytest.raises(ValueError, match="unknown"):
        gym.make(ENV_ID, scheme="Reverb")


@pytest.mark.parametrize("scheme", ["reverb", "cost", "error"])
def test_config_overrides_cap_the_selected_sas(scheme):
    counts = {}
    for cap in (3, 10):
        env = gym.make(ENV_ID, scheme=scheme, overrides={"twin.max_sensors": cap})
        assert env.unwrapped.config.twin.max_sensors == cap
        env.reset(seed=2)
        n = []
        for _ in range(40):  # reverb: the strictest eta, so Algorithm 1 wants many SAs
            *_, info = env.step(np.ones(env.action_space.shape, dtype=np.float32))
            n.append(int(info["selected"].sum()))
        counts[cap] = n
    assert max(counts[3]) == 3
    assert max(counts[10]) > 3


def test_config_object_is_used():
    cfg = load_config(overrides={"agent.kappa": 0.5})
    env = MountainCarTwinEnv("reverb", config=cfg)
    env.reset(seed=0)
    _, reward, _, _, _ = env.step(np.array([0.0, -1.0, -1.0], dtype=np.float32))
    assert reward == pytest.approx(-0.5 * cfg.agent.eta_min)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_heuristic_episode_terminates_at_the_goal(scheme):
    cfg = load_config()
    env = gym.make(ENV_ID, scheme=scheme)
    controller = EnergyPumpingController(scheme, cfg)
    obs, _ = env.reset(seed=21)
    for _ in range(999):
        obs, _, terminated, truncated, info = env.step(controller.act(obs[None])[0])
        position, velocity = info["true_state"]
        assert terminated == (position >= GOAL_POSITION and velocity >= 0.0)
        assert not truncated
        if terminated:
            break
    assert terminated and info["true_state"][0] >= GOAL_POSITION
    assert info["env_reward"] == pytest.approx(100.0 - 0.1)  # goal bonus minus the last push
