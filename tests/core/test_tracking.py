"""Parameter tracking (reverb_twin.core.tracking): the plants' parameter Jacobians against finite
differences, one QI of the augmented EKF against a literal per-episode reference, the drag
estimate converging on a synthetic run, the config's errors, and nothing changed without it."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import qi
from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import MountainCar, Pendulum, with_parameters
from reverb_twin.core.plants.base import wrap_residual
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.core.twin import DigitalTwin

PRIOR = 0.02**2 / 12  # Var(c) of the default world's c ~ U[0, 0.02]
TRACK_DRAG = {
    "twin.tracked_parameters": ["drag"],
    "twin.parameter_variance": {"drag": [PRIOR, 1e-9]},
}


def _central_difference(plant, state, action, name, h):
    """d step / d theta_name (B, K) by central differences, angles' differences wrapped."""
    value = getattr(plant, name)
    up = with_parameters(plant, {name: value + h}).step(state, action)
    down = with_parameters(plant, {name: value - h}).step(state, action)
    angles = np.array([f.periodic for f in plant.features])
    return wrap_residual(up - down, angles) / (2 * h)


@pytest.mark.parametrize(
    ("plant", "low", "high"),
    [
        (MountainCar(parameters={"drag": 0.01}), [-1.1, -0.05], [0.5, 0.05]),
        (Pendulum(parameters={"damping": 0.1}), [-3.0, -6.0], [3.0, 6.0]),
    ],
)
def test_parameter_jacobian_equals_finite_differences(plant, low, high):
    rng = np.random.default_rng(3)
    state = rng.uniform(low, high, (400, 2))
    action = rng.uniform(plant.action_low[0], plant.action_high[0], (400, 1))
    names = tuple(plant.nominal)
    jac = plant.parameter_jacobian(state, action, names)
    assert jac.shape == (400, 2, len(names))
    for j, name in enumerate(names):
        h = 1e-5 * max(abs(getattr(plant, name)), 1e-2)
        numeric = _central_difference(plant, state, action, name, h)
        # Near a clip the difference straddles it; elsewhere the two agree closely.
        away = np.abs(numeric - jac[:, :, j]).max(axis=1) < 1e-3 * (1 + np.abs(numeric).max())
        assert away.mean() > 0.97, name
        np.testing.assert_allclose(jac[away, :, j], numeric[away], rtol=1e-5, atol=1e-8)
        assert np.abs(jac[:, :, j]).max() > 0, name  # a parameter that matters somewhere


def test_parameter_jacobian_is_zero_where_the_velocity_clips():
    car = MountainCar()
    state = np.array([[-0.5, 0.0699], [-1.0, 0.0699]])  # v + power - gravity cos 3x > 0.07
    jac = car.parameter_jacobian(state, np.ones((2, 1)), ("power", "drag"))
    assert np.all(jac[:, 1] == 0.0)


def _reference_qi(plant, mean, theta, cov, action, walk, net, readings, mask):
    """One QI of the augmented EKF, literally: per episode, F = [[F_s, F_theta], [0, 1]] at the
    episode's own drag, Sigma_pr = F Sigma F^T + blkdiag(Q, w), then the textbook update with
    the stacked H = [H_m, 0] and block-diagonal C_w of its scheduled SAs."""
    k = mean.shape[1]
    out_mean, out_theta, out_cov = [], [], []
    for b in range(len(mean)):
        model = with_parameters(plant, {"drag": float(theta[b, 0])})
        s, a = mean[b : b + 1], action[b : b + 1]
        F = np.eye(k + 1)
        F[:k, :k] = model.jacobian(s, a)[0]
        F[:k, k:] = model.parameter_jacobian(s, a, ("drag",))[0]
        Q = np.zeros((k + 1, k + 1))
        Q[:k, :k], Q[k, k] = plant.process_noise_cov, walk
        z = np.concatenate([model.step(s, a)[0], theta[b]])
        P = F @ cov[b] @ F.T + Q
        chosen = np.flatnonzero(mask[b])
        if len(chosen):
            d = net.H.shape[1]
            H = np.zeros((len(chosen) * d, k + 1))
            R = np.zeros((len(chosen) * d, len(chosen) * d))
            for i, m in enumerate(chosen):
                H[i * d : (i + 1) * d, :k] = net.H[m]
                R[i * d : (i + 1) * d, i * d : (i + 1) * d] = net.noise_cov[m]
            gain = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
            z = z + gain @ (readings[b, chosen].reshape(-1) - H @ z)
            P = (np.eye(k + 1) - gain @ H) @ P
        out_mean.append(z[:k])
        out_theta.append(z[k:])
        out_cov.append(P)
    return np.array(out_mean), np.array(out_theta), np.array(out_cov)


@pytest.mark.parametrize("scheme", ["error", "reverb", "all"])
def test_one_qi_equals_a_literal_reference(scheme):
    config = load_config(overrides=TRACK_DRAG)
    twin = DigitalTwin(config, scheme, batch_size=16)
    rng = np.random.default_rng(11)
    # Start from a mid-episode joint belief: drag estimates apart, state and drag correlated.
    twin.mean = np.column_stack([rng.uniform(-1.0, 0.3, 16), rng.uniform(-0.04, 0.04, 16)])
    twin.parameter_mean = rng.uniform(0.002, 0.018, (16, 1))
    root = rng.standard_normal((16, 3, 3)) * np.array([3e-2, 3e-3, 3e-3])[:, None]
    twin.joint_cov = root @ root.swapaxes(1, 2) + np.diag([1e-6, 1e-8, 1e-7])
    twin.cov = twin.joint_cov[:, :2, :2].copy()
    before = (twin.mean.copy(), twin.parameter_mean.copy(), twin.joint_cov.copy())
    action = rng.uniform(-1, 1, (16, 1))
    eta = np.full((16, 2), 1e3) if scheme == "reverb" else None
    true_state = twin.mean + rng.standard_normal((16, 2)) * [1e-2, 1e-3]
    out = qi(twin, true_state, action, eta, rng)
    mean, theta, cov = _reference_qi(
        twin.plant, *before[:2], before[2], action, 1e-9, twin.network, out.readings, out.mask
    )
    assert out.mask.any(axis=1).mean() > 0.5  # most episodes read, some perhaps not (REVERB)
    np.testing.assert_allclose(twin.mean, mean, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(twin.parameter_mean, np.clip(theta, 0.0, 0.5), rtol=1e-7)
    np.testing.assert_allclose(twin.joint_cov, cov, rtol=1e-6, atol=1e-15)
    np.testing.assert_array_equal(twin.cov, twin.joint_cov[:, :2, :2])
    np.testing.assert_array_equal(out.parameter_mean, twin.parameter_mean)
    # The scheduler planned with the state's marginal of the augmented prior.
    prior = _reference_qi(
        twin.plant,
        *before[:2],
        before[2],
        action,
        1e-9,
        twin.network,
        None,
        np.zeros_like(out.mask),
    )[2]
    np.testing.assert_allclose(out.prior_cov, prior[:, :2, :2], rtol=1e-10)


def test_reset_starts_at_the_model_parameters_and_variance():
    config = load_config(overrides=TRACK_DRAG)
    twin = DigitalTwin(config, "error", batch_size=3)
    twin.parameter_mean[:] = 0.3
    twin.joint_cov[:] = 1.0
    twin.reset(np.array([1]))
    assert twin.parameter_mean[:, 0].tolist() == [0.3, 0.01, 0.3]  # the model's c = 0.01
    expected = np.zeros((3, 3))
    expected[:2, :2] = np.diag(config.twin.initial_variance)
    expected[2, 2] = PRIOR
    np.testing.assert_array_equal(twin.joint_cov[1], expected)
    np.testing.assert_array_equal(twin.cov[1], expected[:2, :2])


def _drag_run(overrides, drag, runs=24, scheme="error"):
    """Episodes of a car whose drag is ``drag`` (every episode), driven by the energy-pumping
    heuristic: each run's last drag estimate and its variance."""
    config = load_config(overrides={**overrides, "plant.parameter_ranges": {"drag": [drag, drag]}})
    engine = TwinEngine(config, scheme, runs)
    controller = EnergyPumpingController(scheme, config)
    streams = EpisodeStreams([np.random.default_rng([5, r]) for r in range(runs)])
    observation = engine.reset(np.arange(runs), streams)
    active = np.arange(runs)
    while active.size:
        out = engine.step(controller.act(observation), streams[active], index=active)
        done = out.terminated | out.truncated
        observation, active = out.observation[~done], active[~done]
    return engine.twin.parameter_mean[:, 0], engine.twin.joint_cov[:, 2, 2]


@pytest.mark.parametrize("drag", [0.002, 0.018])
def test_the_drag_estimate_converges_to_the_true_drag(drag):
    estimate, variance = _drag_run({**TRACK_DRAG, "twin.model_error_cov": None}, drag)
    error = np.abs(estimate - drag)
    assert error.mean() < 0.3 * abs(0.01 - drag)  # well on its way from the model's 0.01
    assert np.median(variance) < 0.1 * PRIOR  # and it knows it learned
    # Mostly consistent: the typical error is what its variance says (chi-square(1)'s median is
    # 0.45). Not every episode: one that hits the left wall, where v' = 0 is not in the
    # linearization, may blame the drag for it, confidently (docs/tracking.md).
    assert np.median(error**2 / variance) < 2.0


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"twin.tracked_parameters": ["drg"]}, "twin.tracked_parameters.drg"),
        ({"twin.tracked_parameters": "drag"}, "twin.tracked_parameters"),
        ({"twin.tracked_parameters": ["drag", "drag"]}, "twin.tracked_parameters"),
        ({"twin.tracked_parameters": ["drag"]}, "twin.parameter_variance.drag is missing"),
        ({"twin.parameter_variance": {"drag": 1e-5}}, "twin.parameter_variance.drag"),
        ({**TRACK_DRAG, "twin.parameter_variance": {"drag": 0.0}}, "twin.parameter_variance.drag"),
        ({**TRACK_DRAG, "twin.parameter_variance": {"drag": 0.3}}, "twin.parameter_variance.drag"),
        (
            {**TRACK_DRAG, "twin.parameter_variance": {"drag": [1e-5, -1.0]}},
            r"twin.parameter_variance.drag \(walk\)",
        ),
        (
            {**TRACK_DRAG, "twin.parameter_variance": {"drag": [1e-5, 0, 0]}},
            "twin.parameter_variance.drag",
        ),
        ({**TRACK_DRAG, "twin.parameter_variance": "drag"}, "twin.parameter_variance"),
    ],
)
def test_config_errors_name_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field) as caught:
        load_config(overrides=overrides)
    assert "\n" not in str(caught.value)


def test_config_normalizes_the_variance():
    plain = load_config(overrides={**TRACK_DRAG, "twin.parameter_variance": {"drag": 1e-5}})
    paired = load_config(overrides={**TRACK_DRAG, "twin.parameter_variance": {"drag": [1e-5, 0]}})
    assert plain == paired
    assert plain.twin.parameter_variance == {"drag": (1e-5, 0.0)}
    pendulum = load_config(
        overrides={
            "plant.name": "pendulum",
            "twin.tracked_parameters": ["m", "damping"],
            "twin.parameter_variance": {"damping": 0.01, "m": 0.04},
        },
    )
    assert pendulum.twin.tracked_parameters == ("m", "damping")


def _episode_bytes(config, scheme, runs=4):
    """Every array of a seeded episode batch, as bytes, QI by QI."""
    engine = TwinEngine(config, scheme, runs)
    controller = EnergyPumpingController(scheme, config)
    streams = EpisodeStreams([np.random.default_rng([9, r]) for r in range(runs)])
    observation = engine.reset(np.arange(runs), streams)
    active, chunks = np.arange(runs), []
    while active.size:
        out = engine.step(controller.act(observation), streams[active], index=active)
        chunks += [np.ascontiguousarray(out.info[key]).tobytes() for key in sorted(out.info)]
        chunks += [out.observation.tobytes(), out.reward.tobytes(), engine.twin.cov.tobytes()]
        done = out.terminated | out.truncated
        observation, active = out.observation[~done], active[~done]
    return b"".join(chunks)


@pytest.mark.parametrize("scheme", ["reverb", "error", "perfect", "traditional"])
def test_without_tracked_parameters_nothing_changes(scheme):
    default = load_config()
    spelled = default.with_overrides({"twin.tracked_parameters": [], "twin.parameter_variance": {}})
    assert spelled == default
    assert _episode_bytes(spelled, scheme) == _episode_bytes(default, scheme)
    tracked = load_config(overrides=TRACK_DRAG)
    if scheme in ("perfect", "traditional"):  # no filter: nothing to track, nothing changes
        assert DigitalTwin(tracked, scheme).tracker is None
        assert _episode_bytes(tracked, scheme) == _episode_bytes(default, scheme)
    else:  # and the check can fail: tracking does change the numbers
        assert _episode_bytes(tracked, scheme) != _episode_bytes(default, scheme)
