"""The single Gymnasium env: API conformance (Gymnasium's own checker), spaces, seeding, the
reward shaping and eta map, the info it reports, what each scheme shows the agent (angles as
(cos, sin)), the goal, the step limit from the config, and its ``rgb_array`` frames (through
Gymnasium's own render wrappers)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.classic_control.continuous_mountain_car import Continuous_MountainCarEnv
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import RecordVideo, RenderCollection, TimeLimit

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import OBSERVATION_BOUND
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import PLANTS, MountainCar
from reverb_twin.core.plants.base import Feature
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.schemes import PAPER_SCHEMES as SCHEMES
from reverb_twin.envs import ENV_ID, TwinEngine, TwinEnv
from reverb_twin.envs.render import SCHEDULED, FrameRenderer
from reverb_twin.envs.spaces import action_space, observation_space

INFO_KEYS = ("true_state", "belief_mean", "belief_variance", "mask", "power", "xi2_bar")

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
def test_gymnasium_env_checker_passes_without_a_warning(scheme):
    """Through its spec the checker also makes and renders an rgb_array env."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID, scheme=scheme).unwrapped)
    check_env(TwinEnv(scheme), skip_render_check=True)  # no spec: nothing to make it again from


def zero_force_episode_length(env: gym.Env, cap: int) -> int:
    """Steps until truncation under zero force, which never leaves the valley."""
    env.reset(seed=0)
    for step in range(1, cap + 1):
        _, _, terminated, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        assert not terminated
        if truncated:
            return step
    raise AssertionError(f"no truncation in {cap} steps")


def wrappers_of(env: gym.Env) -> list[type]:
    types = []
    while isinstance(env, gym.Wrapper):
        types.append(type(env))
        env = env.env
    return types


@pytest.mark.parametrize("steps", [None, 1200])
def test_registered_env_truncates_by_itself_at_the_configs_step_limit(steps):
    """No TimeLimit: the config's plant.max_episode_steps (999 by default) is the limit, and an
    override of it is honoured (a registered TimeLimit of 999 would cut 1200 short)."""
    overrides = None if steps is None else {"plant.max_episode_steps": steps}
    env = gym.make(ENV_ID, scheme="perfect", overrides=overrides)
    assert TimeLimit not in wrappers_of(env)
    expected = steps or 999
    assert env.spec.max_episode_steps == env.unwrapped.spec.max_episode_steps == expected
    assert gym.spec(ENV_ID).max_episode_steps is None
    assert zero_force_episode_length(env, 1500) == expected
    # Gymnasium's own max_episode_steps still wraps a TimeLimit, which then cuts first.
    assert (
        zero_force_episode_length(gym.make(ENV_ID, scheme="perfect", max_episode_steps=7), 20) == 7
    )


@pytest.mark.parametrize("scheme", SCHEMES)
def test_spaces_per_scheme(scheme):
    env = TwinEnv(scheme)
    assert env.action_space.shape == ((3,) if scheme == "reverb" else (1,))
    assert env.observation_space.shape == ((2,) if scheme in ("perfect", "traditional") else (4,))
    assert env.action_space.dtype == np.float32 and env.observation_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    obs, _ = env.reset(seed=1)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_same_seed_same_trajectory_different_seed_different(scheme):
    env = TwinEnv(scheme)
    global_state = np.random.get_state()[1].copy()  # noqa: NPY002 (checked untouched)
    first = rollout(env, seed=11, steps=40)
    rollout(env, seed=99, steps=17, action_seed=5)  # leave any hidden state somewhere else
    again = rollout(env, seed=11, steps=40)
    fresh = rollout(TwinEnv(scheme), seed=11, steps=40)
    assert_same_trajectory(first, again)
    assert_same_trajectory(first, fresh)
    other = rollout(TwinEnv(scheme), seed=12, steps=40)
    assert not np.array_equal(first[0][4]["true_state"], other[0][4]["true_state"])
    assert not np.array_equal(first[-1][0], other[-1][0])
    # Nothing draws from NumPy's global generator.
    np.testing.assert_array_equal(np.random.get_state()[1], global_state)  # noqa: NPY002


@pytest.mark.parametrize("scheme", SCHEMES)
def test_all_randomness_is_drawn_from_env_np_random(scheme):
    """Swap the env's generator mid-episode: the rest of the episode follows only it."""
    a, b = TwinEnv(scheme), TwinEnv(scheme)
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
    env = TwinEnv("reverb")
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
    env = TwinEnv("reverb")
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
    env = TwinEnv(scheme)
    m = cfg.network.n_sensors
    obs, _ = env.reset(seed=6)
    rng = np.random.default_rng(0)
    xi2 = np.array(cfg.twin.dt_requirement)
    for _ in range(30):
        obs, _, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        assert set(INFO_KEYS) <= info.keys()
        assert info["true_state"].shape == info["belief_mean"].shape == (2,)
        assert info["belief_variance"].shape == info["xi2_bar"].shape == (2,)
        assert info["mask"].dtype == bool and info["mask"].shape == (m,)
        assert np.all(info["belief_variance"] >= 0.0)
        assert np.isfinite(info["power"]) and info["power"] >= 0.0
        assert (info["power"] > 0) == info["mask"].any()
        expected = np.minimum(xi2, 1.0 / info["eta"]) if scheme == "reverb" else xi2
        np.testing.assert_allclose(info["xi2_bar"], expected, rtol=1e-12)
        assert ("eta" in info) == (scheme == "reverb")
        if scheme in ("reverb", "cost", "error"):
            # The agent sees the belief: its scaled mean, then its scaled log-std.
            np.testing.assert_allclose(obs[:2], scaled(info["belief_mean"]), atol=1e-6)


def test_perfect_sees_the_scaled_true_state_and_queries_nobody():
    env = TwinEnv("perfect")
    obs, info = env.reset(seed=7)
    np.testing.assert_allclose(obs, scaled(info["true_state"]), atol=1e-6)
    for _ in range(50):
        obs, _, _, _, info = env.step(np.ones(1, dtype=np.float32))
        np.testing.assert_allclose(obs, scaled(info["true_state"]), atol=1e-6)
        assert not info["mask"].any() and info["power"] == 0.0
        np.testing.assert_array_equal(info["belief_mean"], info["true_state"])


def test_traditional_sees_the_scaled_raw_reading_of_one_sa_per_feature():
    env = TwinEnv("traditional")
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
            sel = np.flatnonzero(info["mask"])
            assert sorted(H[sel].argmax(axis=1)) == [0, 1]  # one SA per feature
            chosen.update(sel.tolist())
            assert np.isnan(readings[-1][~info["mask"]]).all()  # only they transmitted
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
        TwinEnv("voi")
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
            n.append(int(info["mask"].sum()))
        counts[cap] = n
    assert max(counts[3]) == 3
    assert max(counts[10]) > 3


def test_config_object_is_used():
    cfg = load_config(overrides={"agent.kappa": 0.5})
    env = TwinEnv("reverb", config=cfg)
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


# --- angles: a periodic feature is shown as (cos, sin) -----------------------------------------
class AngleCar(MountainCar):
    """Mountain Car whose position is declared an angle, and which draws its own panel."""

    name = "angle_car"
    features = (Feature("position", "m", periodic=True), Feature("velocity", "m/QI"))
    drawn: list = []  # noqa: RUF012 (the calls of draw, for the test)

    def draw(self, ax, state, belief_mean):
        self.drawn.append((state, belief_mean))
        ax.plot([0, 1], [0, 1], color="tab:green")


@pytest.fixture
def angle_car(monkeypatch) -> Config:
    monkeypatch.setitem(PLANTS, "angle_car", AngleCar)
    AngleCar.drawn.clear()
    return load_config(overrides={"plant.name": "angle_car"})


@pytest.mark.parametrize("scheme", SCHEMES)
def test_an_angle_is_observed_as_cos_and_sin_in_its_place(angle_car, scheme):
    engine = TwinEngine(angle_car, scheme, n_episodes=3)
    k_log = 2 if scheme in ("reverb", "cost", "error") else 0
    assert observation_space(engine).shape == (3 + k_log,)  # cos x, sin x, v (, 2 log-std)
    mc = TwinEngine(load_config(), scheme, n_episodes=3)
    rngs = EpisodeStreams([np.random.default_rng(i) for i in range(3)])
    engine.reset(np.arange(3), rngs)
    mc.reset(np.arange(3), EpisodeStreams([np.random.default_rng(i) for i in range(3)]))
    engine.twin.mean[:] = mc.twin.mean[:] = [[np.pi - 1e-9, 0.01], [-np.pi, 0.01], [0.3, -0.02]]
    obs, ref = engine.observation(), mc.observation()
    x = engine.twin.mean[:, 0]
    np.testing.assert_allclose(obs[:, 0], np.cos(x), atol=1e-7)
    np.testing.assert_allclose(obs[:, 1], np.sin(x), atol=1e-7)
    np.testing.assert_array_equal(obs[:, 2:], ref[:, 1:])  # velocity and log-stds as before
    np.testing.assert_allclose(obs[0, :2], obs[1, :2], atol=1e-7)  # no jump at +-pi
    assert observation_space(engine).contains(obs[0])


def test_state_columns_keep_each_feature_in_its_place():
    from reverb_twin.core.engine import _state_columns

    # K = 4 with angles 1 and 3: [s0 .. s3, cos1, cos3, sin1, sin3] is reordered to
    # [s0, cos1, sin1, s2, cos3, sin3]
    columns = _state_columns(np.array([False, True, False, True]))
    np.testing.assert_array_equal(columns, [0, 4, 6, 2, 5, 7])
    np.testing.assert_array_equal(_state_columns(np.zeros(2, dtype=bool)), [0, 1])


# --- config and plant ----------------------------------------------------------------------------
def test_plant_names_its_default_config_and_must_match_a_given_one(angle_car):
    assert TwinEnv("perfect", plant="mountain_car").config == load_config()
    with pytest.raises(ValueError, match=r"plant\.name = 'nope' is unknown"):
        TwinEnv("perfect", plant="nope")
    with pytest.raises(ConfigError, match=r"plant='mountain_car' but the config's plant\.name is"):
        TwinEnv("perfect", angle_car, plant="mountain_car")


# --- rendering -----------------------------------------------------------------------------------
def distinct_colours(frame: np.ndarray) -> int:
    return len(np.unique(frame.reshape(-1, 3), axis=0))


def colour_pixels(frame: np.ndarray, colour: str) -> int:
    from matplotlib.colors import to_rgb

    target = np.round(np.array(to_rgb(colour)) * 255)
    return int((np.abs(frame.astype(int) - target).max(axis=-1) <= 2).sum())


@pytest.mark.parametrize("scheme", SCHEMES)
def test_rgb_array_frames_through_gymnasiums_render_collection(scheme):
    """RenderCollection renders after reset and every step, as RecordVideo does."""
    env = gym.make(ENV_ID, scheme=scheme, render_mode="rgb_array")
    assert env.metadata["render_modes"] == ["rgb_array"] and env.metadata["render_fps"] > 0
    env = RenderCollection(env)
    env.reset(seed=3)
    scheduled = []
    for _ in range(4):
        *_, info = env.step(np.ones(env.action_space.shape, dtype=np.float32))
        scheduled.append(int(info["mask"].sum()))
    frames = env.render()
    assert len(frames) == 5
    for frame in frames:
        assert frame.shape == frames[0].shape and frame.shape[2] == 3 and frame.dtype == np.uint8
        assert frame.shape[0] >= 240 and frame.shape[1] >= 320
        assert distinct_colours(frame) > 50
    assert not np.array_equal(frames[0], frames[-1])
    # The scheduled SAs are filled orange: more orange after a QI that scheduled some than
    # right after the reset (where only the legend's marker is orange).
    if max(scheduled) > 0:
        last = int(np.flatnonzero(scheduled)[-1]) + 1
        assert colour_pixels(frames[last], SCHEDULED) > colour_pixels(frames[0], SCHEDULED)


def test_frame_names_every_feature_with_its_unit_and_calls_the_plants_hook(angle_car):
    renderer = FrameRenderer()
    plain = TwinEngine(load_config(), "cost", n_episodes=2)
    plain.reset(np.arange(2), EpisodeStreams([np.random.default_rng(i) for i in range(2)]))
    frame = renderer.draw(plain, episode=1, selected=None)
    titles = [ax.get_title(loc="left") for ax in renderer.figure.axes]
    assert titles[:2] == ["position [m]", "velocity [m/QI]"]
    m = plain.twin.network.n_sensors
    assert f"scheduled SAs: 0 of {m}" in renderer.figure.axes[2].get_title()
    engine = TwinEngine(angle_car, "cost", n_episodes=2)
    engine.reset(np.arange(2), EpisodeStreams([np.random.default_rng(i) for i in range(2)]))
    selected = np.zeros(engine.twin.network.n_sensors, dtype=bool)
    selected[:3] = True
    hooked = renderer.draw(engine, episode=1, selected=selected)
    assert hooked.shape == frame.shape  # the same size with the plant's extra panel
    assert len(AngleCar.drawn) == 1
    np.testing.assert_array_equal(AngleCar.drawn[0][0], engine.true_state[1])
    np.testing.assert_array_equal(AngleCar.drawn[0][1], engine.twin.mean[1])
    m = engine.twin.network.n_sensors
    assert f"scheduled SAs: 3 of {m}" in renderer.figure.axes[-1].get_title()
    assert colour_pixels(hooked, "tab:green") > 0


def test_render_modes_other_than_rgb_array_are_a_clear_value_error():
    for mode in ("human", "rgb_array_list", "ansi"):
        with pytest.raises(ValueError, match=f"render_mode='{mode}' is not supported"):
            TwinEnv("reverb", render_mode=mode)
    with (
        pytest.warns(UserWarning, match="not in the possible render_modes"),  # Gymnasium's
        pytest.raises(ValueError, match="render_mode='ansi' is not supported"),
    ):
        gym.make(ENV_ID, scheme="reverb", render_mode="ansi")
    env = TwinEnv("reverb")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without specifying any render mode"):
        assert env.render() is None


def test_record_video_writes_a_video(tmp_path):
    """Gymnasium's RecordVideo (needs moviepy, not a dependency: skipped without it)."""
    pytest.importorskip("moviepy")
    folder = tmp_path / "videos"
    env = RecordVideo(
        gym.make(ENV_ID, scheme="perfect", render_mode="rgb_array"),
        str(folder),
        episode_trigger=lambda episode: True,
    )
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.ones(1, dtype=np.float32))
    env.close()
    (video,) = folder.glob("*.mp4")
    assert video.stat().st_size > 1000


@pytest.mark.parametrize("scheme", ["reverb", "perfect", "cost", "traditional"])
def test_the_engine_gives_sizes_and_the_env_builds_its_spaces_from_them(scheme):
    """The core engine knows its sizes and bound; the Gymnasium boxes come from envs.spaces."""
    engine = TwinEngine(load_config(), scheme, n_episodes=2)
    env = TwinEnv(scheme, load_config())
    assert env.action_space == action_space(engine)
    assert env.observation_space == observation_space(engine)
    assert env.action_space.shape == (engine.action_dim,)
    assert env.observation_space.shape == (engine.observation_dim,)
    np.testing.assert_array_equal(env.observation_space.high, OBSERVATION_BOUND)
    np.testing.assert_array_equal(env.observation_space.low, -OBSERVATION_BOUND)
    engine.reset(np.arange(2), EpisodeStreams([np.random.default_rng(i) for i in range(2)]))
    engine.twin.mean[:] = 1e9  # far outside the plant's bounds: clipped to the bound
    assert np.abs(engine.observation()).max() == OBSERVATION_BOUND
