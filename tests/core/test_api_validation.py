"""The Python API checks its inputs (issue 7, item 8), stops at the first non-finite quantity of
a QI (item 5, the twin's half) and treats C > M as C = M (item 6). Each test replays a probe of
the issue as written there."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from conftest import qi
from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import MountainCar, noisy_step
from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.schemes import PAPER_SCHEMES as SCHEMES
from reverb_twin.core.twin import DigitalTwin
from reverb_twin.core.world import Readings
from reverb_twin.envs import (
    NonFiniteError,
    TwinEngine,
    TwinEnv,
    TwinVecEnv,
    TwinVectorEnv,
)

B = 4
M = load_config().network.n_sensors  # the default network's SAs
# A poisoned quantity spreads NaN through numpy before the twin's check stops the QI.
POISONED = pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")


@pytest.fixture
def twin() -> DigitalTwin:
    return DigitalTwin(load_config(), "reverb", batch_size=B)


def _state(n: int = B) -> np.ndarray:
    return MountainCar().initial_state(n, np.random.default_rng(0))


def _snapshot(twin: DigitalTwin) -> dict[str, np.ndarray]:
    return {"mean": twin.mean.copy(), "cov": twin.cov.copy(), "qi": twin.qi.copy()}


def _assert_unchanged(twin: DigitalTwin, before: dict[str, np.ndarray]) -> None:
    for name, value in _snapshot(twin).items():
        np.testing.assert_array_equal(value, before[name], err_msg=name)


# --------------------------------------------------------------------------------------------
# DigitalTwin: batch size, shapes, indices, masks
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("batch_size", [0, -1, 2.5, True, "8", None])
def test_batch_size_must_be_an_integer_of_at_least_one(batch_size):
    with pytest.raises(ValueError, match=r"^batch_size must be an integer in \[1, inf\), got "):
        DigitalTwin(load_config(), batch_size=batch_size)


def test_numpy_integer_batch_size_is_fine():
    assert DigitalTwin(load_config(), batch_size=np.int64(3)).mean.shape == (3, 2)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            (_state(), np.zeros(3), None),
            r"action must have shape \(B, A\) = \(4, 1\), got \(3, 1\)",
        ),
        (
            (_state(), np.zeros((B, 2)), None),
            r"action must have shape \(B, A\) = \(4, 1\), got \(4, 2\)",
        ),
        (
            (_state(), np.zeros(B), np.ones((B, 3))),
            r"eta must have shape \(B, K\) = \(4, 2\), got \(4, 3\)",
        ),
        (
            (_state(), np.zeros(B), np.ones(2)),
            r"eta must have shape \(B, K\) = \(4, 2\), got \(2,\)",
        ),
    ],
)
def test_step_names_the_argument_and_its_expected_shape(twin, args, message):
    before = _snapshot(twin)
    with pytest.raises(ValueError, match=f"^{message}$"):
        qi(twin, *args, np.random.default_rng(1))
    _assert_unchanged(twin, before)


def _observer(values, exact=None):
    """A world that answers with ``values`` (and ``exact``) whatever is scheduled."""
    return lambda mask, want_exact: Readings(values, exact)


@pytest.mark.parametrize(
    ("values", "index", "message"),
    [
        (
            np.zeros((B, M - 1, 1)),
            None,
            rf"readings must have shape \(B, M, D\) = \(4, {M}, 1\), got \(4, {M - 1}, 1\)",
        ),
        (
            np.zeros((B, M, 1)),
            [0, 2],
            rf"readings must have shape \(len\(index\), M, D\) = \(2, {M}, 1\), got \(4, {M}, 1\)",
        ),
        ("abc", None, rf"readings must be a numeric array of shape \(B, M, D\) = \(4, {M}, 1\)"),
    ],
)
def test_step_checks_what_the_world_returns(twin, values, index, message):
    before = _snapshot(twin)
    with pytest.raises(ValueError, match=message):
        twin.step(np.zeros(B if index is None else 2), None, _observer(values), None, index)
    _assert_unchanged(twin, before)


def test_the_oracle_needs_the_exact_state_from_its_perfect_sensor():
    twin = DigitalTwin(load_config(), "perfect", batch_size=B)
    readings = np.full((B, M, 1), np.nan)
    with pytest.raises(
        ValueError, match=r"exact_state must have shape \(B, K\) = \(4, 2\), got \(\)"
    ):
        twin.step(np.zeros(B), None, _observer(readings), None)
    with pytest.raises(ValueError, match=r"exact_state must have shape \(B, K\) = \(4, 2\)"):
        twin.step(np.zeros(B), None, _observer(readings, _state(3)), None)
    out = twin.step(np.zeros(B), None, _observer(readings, _state()), None)
    np.testing.assert_array_equal(out.mean, _state())


@pytest.mark.parametrize("eta", [0.0, -1.0])
def test_eta_must_be_positive(twin, eta):
    with pytest.raises(ValueError, match=r"eta must be positive and finite: allowed \(0, inf\)"):
        qi(twin, _state(), np.zeros(B), np.full((B, 2), eta), np.random.default_rng(1))


@pytest.mark.parametrize(
    ("index", "message"),
    [
        ([0, 4], r"index must hold episodes in \[0, 4\), got 4"),
        ([-1, 0], r"index must hold episodes in \[0, 4\), got -1"),
        ([1, 1], r"index must not repeat an episode, got 1 more than once"),
        (
            [0.0, 1.0],
            r"index must be 1-D episode indices or a boolean mask of shape \(B,\) = \(4,\)",
        ),
        ([[0, 1]], r"index must be 1-D episode indices or a boolean mask of shape \(B,\) = \(4,\)"),
        ([True, False, True], r"a boolean index must have shape \(B,\) = \(4,\), got \(3,\)"),
    ],
)
def test_step_and_reset_check_the_index(twin, index, message):
    before = _snapshot(twin)
    with pytest.raises(ValueError, match=message):
        qi(twin, _state(2), np.zeros(2), None, np.random.default_rng(1), index=index)
    with pytest.raises(ValueError, match=message):
        twin.reset(index)
    _assert_unchanged(twin, before)


def test_a_wrong_length_mask_passed_to_reset_is_refused(twin):
    rng = np.random.default_rng(2)
    qi(twin, _state(), np.ones(B), np.full((B, 2), 10.0), rng)
    before = _snapshot(twin)
    for mask in (np.array([True, False]), np.ones(B + 1, dtype=bool)):
        with pytest.raises(ValueError, match=r"a boolean index must have shape \(B,\) = \(4,\)"):
            twin.reset(mask)
    _assert_unchanged(twin, before)
    twin.reset(np.array([False, True, False, True]))  # the right length still works
    np.testing.assert_array_equal(twin.qi, [1, 0, 1, 0])


def test_reset_checks_the_exact_state():
    twin = DigitalTwin(load_config(), "perfect", batch_size=B)
    with pytest.raises(
        ValueError, match=r"exact_state must have shape \(len\(index\), K\) = \(2, 2\)"
    ):
        twin.reset([0, 1], _state())
    bad = _state(2)
    bad[1, 1] = np.inf
    with pytest.raises(NonFiniteError, match=r"^non-finite exact state in episode 3 at QI 0$"):
        twin.reset([2, 3], bad)
    np.testing.assert_array_equal(twin.mean, np.tile([-0.5, 0.0], (B, 1)))  # unchanged


# --------------------------------------------------------------------------------------------
# DigitalTwin: non-finite inputs
# --------------------------------------------------------------------------------------------
def test_a_nan_force_is_refused_and_the_belief_stays_finite(twin):
    rng = np.random.default_rng(3)
    qi(twin, _state(), np.ones(B), np.full((B, 2), 10.0), rng)
    before = _snapshot(twin)
    force = np.array([1.0, 1.0, np.nan, 1.0])
    with pytest.raises(ValueError, match=r"^non-finite action in episode 2 at QI 2$") as caught:
        qi(twin, _state(), force, np.full((B, 2), 10.0), rng)
    assert isinstance(caught.value, NonFiniteError)
    assert (caught.value.episode, caught.value.qi, caught.value.quantity) == (2, 2, "action")
    _assert_unchanged(twin, before)
    assert np.isfinite(twin.mean).all() and np.isfinite(twin.cov).all()


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_a_non_finite_reading_or_eta_is_refused(value):
    twin = DigitalTwin(load_config(), "error", batch_size=B)  # schedules C SAs every QI
    rng = np.random.default_rng(4)
    state = _state()
    state[1, 0] = value  # the world's SAs refuse to read a broken state (SensorNetwork.observe)
    with pytest.raises(
        ValueError, match=r"^true_state must be finite, got NaN or inf.* \(row 1\)$"
    ):
        qi(twin, state, np.zeros(B), None, rng)
    eta = np.full((B, 2), 10.0)
    eta[3, 1] = value
    with pytest.raises(ValueError, match=r"^non-finite eta in episode 3 at QI 1$"):
        qi(twin, _state(), np.zeros(B), eta, rng)
    # A non-finite reading of a finite state (the poisoned tests below) names the twin's episode.
    with pytest.raises(
        ValueError, match=r"^true_state must be finite, got NaN or inf.* \(row 1\)$"
    ):
        qi(twin, state[:2], np.zeros(2), None, rng, index=[0, 3])
    assert np.isfinite(twin.mean).all() and np.all(twin.qi == 0)


def test_the_engine_refuses_a_non_finite_true_state():
    engine = TwinEngine(load_config(), "reverb", n_episodes=2)
    rngs = EpisodeStreams([np.random.default_rng(i) for i in range(2)])
    engine.reset(np.arange(2), rngs)
    engine.true_state[1, 1] = np.nan
    with pytest.raises(NonFiniteError, match=r"^non-finite true_state in episode 1 at QI 1$"):
        engine.step(np.zeros((2, 3)), rngs)


# --------------------------------------------------------------------------------------------
# Finiteness every QI: what the twin computes
# --------------------------------------------------------------------------------------------
def _drive(twin: DigitalTwin, qis: int, seed: int = 5) -> None:
    """``qis`` QIs of every episode, the real plant under a bang-bang force."""
    world = np.random.default_rng(seed)
    plant, state, force = MountainCar(), _state(twin.batch_size), np.ones(twin.batch_size)
    eta = np.full((twin.batch_size, 2), 100.0) if twin.scheme == "reverb" else None
    for _ in range(qis):
        state = noisy_step(plant, state, force, world)
        out = qi(twin, state, force, eta, world)
        force = np.where(out.mean[:, 1] >= 0, 1.0, -1.0)


def _nth_call_poisons(original, n: int, row: int, value=np.inf):
    """A wrapper of ``original`` whose n-th call returns ``value`` in batch row ``row``."""
    calls = []

    def wrapper(*args, **kwargs):
        out = original(*args, **kwargs)
        calls.append(1)
        if len(calls) == n:
            out = out.copy()
            out[row] = value
        return out

    return wrapper


def _assert_stops_at(twin, qis, episode, qi, quantity):
    with pytest.raises(NonFiniteError) as caught:
        _drive(twin, qis)
    err = caught.value
    assert (err.episode, err.qi, err.quantity) == (episode, qi, quantity)
    assert str(err) == f"non-finite {quantity} in episode {episode} at QI {qi}"
    # Nothing of that QI was kept: every episode has completed qi - 1 QIs, with a finite belief.
    np.testing.assert_array_equal(twin.qi, qi - 1)
    assert np.isfinite(twin.mean).all() and np.isfinite(twin.cov).all()


@POISONED
def test_an_infinite_reading_at_qi_5_names_the_episode_qi_and_observations(monkeypatch):
    twin = DigitalTwin(load_config(), "cost", batch_size=8)  # cost: every QI schedules C SAs
    monkeypatch.setattr(SensorNetwork, "observe", _nth_call_poisons(SensorNetwork.observe, 5, 3))
    _assert_stops_at(twin, 10, episode=3, qi=5, quantity="observations")


@POISONED
def test_a_nan_model_step_at_qi_5_names_the_belief_mean(monkeypatch):
    twin = DigitalTwin(load_config(), "reverb", batch_size=8)
    monkeypatch.setattr(twin.plant, "step", _nth_call_poisons(twin.plant.step, 5, 6, np.nan))
    _assert_stops_at(twin, 10, episode=6, qi=5, quantity="belief mean")


@POISONED
def test_an_infinite_jacobian_at_qi_5_names_the_belief_covariance(monkeypatch):
    twin = DigitalTwin(load_config(), "error", batch_size=8)
    monkeypatch.setattr(twin.plant, "jacobian", _nth_call_poisons(twin.plant.jacobian, 5, 0))
    _assert_stops_at(twin, 10, episode=0, qi=5, quantity="belief covariance")


def test_an_infinite_power_names_the_episode_of_the_index():
    twin = DigitalTwin(load_config(), "cost", batch_size=8)
    _drive(twin, 4)
    nearest = np.arange(M) == np.argmin(twin.network.distance)
    twin.sensor_power = np.where(nearest, np.inf, 1.0)
    state = _state(2)
    with pytest.raises(NonFiniteError, match=r"^non-finite power in episode 5 at QI 5$"):
        qi(twin, state, np.zeros(2), None, np.random.default_rng(6), index=[5, 2])


@POISONED
def test_the_engine_names_its_episode_and_that_episodes_qi(monkeypatch):
    engine = TwinEngine(load_config(), "cost", n_episodes=4)
    rngs = EpisodeStreams([np.random.default_rng(i) for i in range(4)])
    engine.reset(np.arange(4), rngs)
    for _ in range(4):
        engine.step(np.ones((4, 1)), rngs)
    engine.reset([1], rngs[[1]])  # episode 1 starts over: its next QI is its first
    monkeypatch.setattr(SensorNetwork, "observe", _nth_call_poisons(SensorNetwork.observe, 1, 1))
    true_state = engine.true_state.copy()
    with pytest.raises(NonFiniteError, match=r"^non-finite observations in episode 1 at QI 1$"):
        engine.step(np.ones((2, 1)), rngs[[3, 1]], index=[3, 1])
    np.testing.assert_array_equal(engine.steps, [4, 0, 4, 4])  # the failed QI was not counted
    np.testing.assert_array_equal(engine.true_state, true_state)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_a_clean_run_never_raises(scheme):
    """Every episode of the batch to its end under the heuristic controller, all QIs checked."""
    cfg, n = load_config(), 16
    engine = TwinEngine(cfg, scheme, n_episodes=n)
    controller = EnergyPumpingController(scheme, cfg)
    rngs = EpisodeStreams([np.random.default_rng(100 + i) for i in range(n)])
    obs, active = engine.reset(np.arange(n), rngs), np.arange(n)
    while active.size:
        out = engine.step(controller.act(obs[active]), rngs[active], active)
        obs[active] = out.observation
        active = active[~(out.terminated | out.truncated)]
    assert engine.twin.qi.min() > 0 and np.isfinite(engine.twin.mean).all()


# --------------------------------------------------------------------------------------------
# max_sensors > M behaves as M
# --------------------------------------------------------------------------------------------
def _peak_bytes_of_steps(twin: DigitalTwin, qis: int) -> int:
    tracemalloc.start()
    try:
        _drive(twin, qis)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("scheme", SCHEMES)
def test_max_sensors_beyond_m_behaves_as_m(scheme):
    m = DigitalTwin(load_config()).network.n_sensors
    huge = load_config().with_overrides({"twin.max_sensors": 10**9})
    exact = load_config().with_overrides({"twin.max_sensors": m})
    peaks = {}
    for name, cfg in (("huge", huge), ("exact", exact)):
        peaks[name] = _peak_bytes_of_steps(DigitalTwin(cfg, scheme, batch_size=64), 3)
    assert peaks["huge"] <= 1.2 * peaks["exact"] + 65536, peaks
    outs = {}
    for name, cfg in (("huge", huge), ("exact", exact)):
        twin = DigitalTwin(cfg, scheme, batch_size=64)
        _drive(twin, 5)
        rng = np.random.default_rng(7)
        eta = np.full((64, 2), 1e6) if scheme == "reverb" else None  # as many SAs as it takes
        outs[name] = qi(twin, _state(64), np.ones(64), eta, rng)
    for field in ("mask", "order", "mean", "cov", "power"):
        np.testing.assert_array_equal(
            getattr(outs["huge"], field), getattr(outs["exact"], field), err_msg=field
        )


# --------------------------------------------------------------------------------------------
# The engine and the envs
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [0, -1, 2.5, True, None])
def test_engine_and_vector_env_sizes_must_be_integers_of_at_least_one(n):
    with pytest.raises(ValueError, match=r"^n_episodes must be an integer in \[1, inf\), got "):
        TwinEngine(load_config(), "perfect", n_episodes=n)
    for cls in (TwinVectorEnv, TwinVecEnv):
        with pytest.raises(ValueError, match=r"^num_envs must be an integer in \[1, inf\), got "):
            cls(n, "perfect")


def test_engine_checks_actions_and_indices():
    engine = TwinEngine(load_config(), "reverb", n_episodes=3)
    rngs = EpisodeStreams([np.random.default_rng(i) for i in range(3)])
    engine.reset(np.arange(3), rngs)
    with pytest.raises(ValueError, match=r"^action must have shape \(N, action_dim\) = \(3, 3\)"):
        engine.step(np.zeros((3, 1)), rngs)
    with pytest.raises(ValueError, match=r"action must have shape \(len\(index\), action_dim\) = "):
        engine.step(np.zeros((3, 3)), rngs[:2], index=[0, 1])
    with pytest.raises(ValueError, match=r"^index must hold episodes in \[0, 3\), got 3$"):
        engine.step(np.zeros((1, 3)), rngs[:1], index=[3])
    with pytest.raises(ValueError, match=r"^index must hold episodes in \[0, 3\), got 5$"):
        engine.reset([5], rngs[:1])
    with pytest.raises(ValueError, match=r"^a boolean index must have shape \(B,\) = \(3,\)"):
        engine.reset(np.array([True, False]), rngs[:1])
    action = np.zeros((3, 3))
    action[2, 1] = np.nan
    with pytest.raises(NonFiniteError, match=r"^non-finite action in episode 2 at QI 1$"):
        engine.step(action, rngs)
    np.testing.assert_array_equal(engine.steps, 0)


@pytest.mark.parametrize(
    ("scheme", "action", "shape"),
    [
        ("reverb", np.zeros(1), r"\(3,\), got \(1,\)"),
        ("reverb", np.zeros((1, 3)), r"\(3,\), got \(1, 3\)"),
        ("perfect", np.zeros(3), r"\(1,\), got \(3,\)"),
        ("perfect", 0.5, r"\(1,\), got \(\)"),
    ],
)
def test_single_env_action_of_the_wrong_shape(scheme, action, shape):
    env = TwinEnv(scheme)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=rf"^action must have shape \(action_dim,\) = {shape}$"):
        env.step(action)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_single_env_non_finite_action(value):
    env = TwinEnv("reverb")
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match=r"^non-finite action in episode 0 at QI 2$"):
        env.step(np.array([0.0, value, 0.0], dtype=np.float32))


def test_single_env_clips_finite_actions_out_of_range_as_gymnasium_does():
    a, b = TwinEnv("reverb"), TwinEnv("reverb")
    a.reset(seed=3), b.reset(seed=3)
    for _ in range(5):
        oa, _, _, _, ia = a.step(np.array([7.0, -50.0, 2.0], dtype=np.float32))
        ob, _, _, _, ib = b.step(np.array([1.0, -1.0, 1.0], dtype=np.float32))
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ia["true_state"], ib["true_state"])
        assert ia["action"][0] == 1.0


def test_vector_envs_check_the_batch_of_actions():
    venv = TwinVectorEnv(3, "perfect")
    venv.reset(seed=0)
    for actions, got in ((np.zeros((2, 1)), r"\(2, 1\)"), (np.zeros(3), r"\(3,\)")):
        with pytest.raises(
            ValueError,
            match=rf"^actions must have shape \(num_envs, action_dim\) = \(3, 1\), got {got}$",
        ):
            venv.step(actions)
    actions = np.zeros((3, 1))
    actions[1, 0] = np.nan
    with pytest.raises(NonFiniteError, match=r"^non-finite action in episode 1 at QI 1$"):
        venv.step(actions)
    sb3 = TwinVecEnv(2, "reverb")
    sb3.reset()
    with pytest.raises(ValueError, match=r"^action must have shape \(N, action_dim\) = \(2, 3\)"):
        sb3.step(np.zeros((2, 1)))
