"""The batched EKF against filterpy, episode by episode, and its numerical health over 10^6 QIs."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter
from hypothesis import given
from hypothesis import strategies as st

from conftest import correlated_network, qi, random_psd
from reverb_twin.core import ekf
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import MountainCar, noisy_step
from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.twin import DigitalTwin


def _filterpy_update(mean, cov, H, R, z, mask):
    """One filterpy KalmanFilter per episode, with the stacked H and block-diagonal R of Q."""
    k, d = H.shape[2], H.shape[1]
    means, covs = mean.copy(), cov.copy()
    for b in range(len(mean)):
        chosen = np.flatnonzero(mask[b])
        if len(chosen) == 0:
            continue  # nobody scheduled: the belief is the prior
        n = len(chosen)
        kf = KalmanFilter(dim_x=k, dim_z=n * d)
        kf.x, kf.P = mean[b][:, None].copy(), cov[b].copy()
        kf.H = H[chosen].reshape(n * d, k)
        kf.R = np.zeros((n * d, n * d))
        for i, m in enumerate(chosen):
            kf.R[i * d : (i + 1) * d, i * d : (i + 1) * d] = R[m]
        kf.update(z[b, chosen].reshape(n * d, 1))
        means[b], covs[b] = kf.x[:, 0], kf.P
    return means, covs


def _random_case(rng, net: SensorNetwork, b: int, p_schedule: float, scale: float = 1.0):
    """Prior (scaled by ``scale``), readings and a random schedule; ``scale`` keeps the prior
    within a few decades of the SA noise, so that the stacked reference stays well conditioned."""
    k = net.state_dim
    mean = rng.standard_normal((b, k))
    cov = random_psd(rng, b, k) * scale
    mask = rng.random((b, net.n_sensors)) < p_schedule
    truth = mean + rng.standard_normal((b, k)) * np.sqrt(scale)
    z = net.observe(truth, mask, rng)
    return mean, cov, z, mask


def _assert_close(ours, theirs, tol=1e-10):
    scale = np.max(np.abs(theirs), axis=tuple(range(1, theirs.ndim)), keepdims=True)
    assert np.all(np.abs(ours - theirs) <= tol * np.maximum(scale, 1e-300))


def test_update_equals_filterpy_on_the_default_network(network):
    rng = np.random.default_rng(21)
    for p in (0.05, 0.3, 1.0):
        mean, cov, z, mask = _random_case(rng, network, 300, p, scale=1e-3)
        got_mean, got_cov = ekf.update(mean, cov, network.H, network.noise_cov, z, mask)
        want_mean, want_cov = _filterpy_update(mean, cov, network.H, network.noise_cov, z, mask)
        _assert_close(got_mean, want_mean)
        _assert_close(got_cov, want_cov)
        np.testing.assert_array_equal(got_cov, got_cov.swapaxes(1, 2))
        # A reading never increases a variance.
        diag_prior = np.diagonal(cov, axis1=1, axis2=2)
        diag_post = np.diagonal(got_cov, axis1=1, axis2=2)
        assert np.all(diag_post <= diag_prior * (1 + 1e-12))
        empty = ~mask.any(axis=1)
        np.testing.assert_array_equal(got_cov[empty], cov[empty])
        np.testing.assert_array_equal(got_mean[empty], mean[empty])


def test_update_equals_filterpy_with_correlated_two_row_readings():
    rng = np.random.default_rng(22)
    for k in (1, 2, 3):
        net = correlated_network(rng, 6, k=k, d=2)
        mean, cov, z, mask = _random_case(rng, net, 200, 0.4)
        got = ekf.update(mean, cov, net.H, net.noise_cov, z, mask)
        want = _filterpy_update(mean, cov, net.H, net.noise_cov, z, mask)
        _assert_close(got[0], want[0])
        _assert_close(got[1], want[1])
        assert np.all(
            np.diagonal(got[1], axis1=1, axis2=2)
            <= np.diagonal(cov, axis1=1, axis2=2) * (1 + 1e-12)
        )


@given(
    seed=st.integers(0, 2**32 - 1),
    batch=st.integers(1, 64),
    k=st.integers(1, 4),
    d=st.integers(1, 3),
    m=st.integers(1, 8),
    p_schedule=st.sampled_from([0.0, 0.2, 0.6, 1.0]),
)
def test_update_property_random_psd_and_subsets(seed, batch, k, d, m, p_schedule):
    rng = np.random.default_rng(seed)
    net = correlated_network(rng, m, k=k, d=d)
    mean, cov, z, mask = _random_case(rng, net, batch, p_schedule)
    got_mean, got_cov = ekf.update(mean, cov, net.H, net.noise_cov, z, mask)
    want_mean, want_cov = _filterpy_update(mean, cov, net.H, net.noise_cov, z, mask)
    _assert_close(got_mean, want_mean, 1e-9)
    _assert_close(got_cov, want_cov, 1e-9)
    np.testing.assert_array_equal(got_cov, got_cov.swapaxes(1, 2))
    cov_only = ekf.update_covariance(cov, net.H, net.noise_cov, mask)
    np.testing.assert_array_equal(cov_only, got_cov)
    # The twin's path: the mean from the posterior covariance (information-form gain).
    info_mean = ekf.update_mean(mean, got_cov, net.H, net.noise_cov, z, mask)
    _assert_close(info_mean, want_mean, 1e-9)
    np.testing.assert_array_equal(
        ekf.update_mean(mean, got_cov, net.H, net.noise_cov, z, mask, net.weight), info_mean
    )


def test_predict_equals_filterpy_with_the_jacobian_and_c_u(plant):
    rng = np.random.default_rng(23)
    b = 500
    mean = rng.uniform(plant.low, plant.high, (b, 2))
    cov = random_psd(rng, b, 2) * 1e-3
    force = rng.uniform(-1.5, 1.5, b)
    got_mean, got_cov = ekf.predict(mean, cov, plant, force)
    jac = plant.jacobian(mean, force)
    np.testing.assert_array_equal(got_mean, plant.step(mean, force))
    for i in range(b):
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.x, kf.P = mean[i][:, None].copy(), cov[i].copy()
        kf.F, kf.Q = jac[i], plant.process_noise_cov
        kf.predict()
        np.testing.assert_allclose(got_cov[i], kf.P, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(got_cov, got_cov.swapaxes(1, 2))


def test_a_million_qis_stay_finite_symmetric_and_psd():
    cfg = load_config()
    b, steps = 1000, 1000
    twin = DigitalTwin(cfg, "reverb", batch_size=b)
    car: MountainCar = twin.plant
    rng = np.random.default_rng(24)
    state = car.initial_state(b, rng)
    twin.reset()
    force = np.zeros(b)
    scheduled = 0
    lo, hi = np.log(cfg.agent.eta_min), np.log(cfg.agent.eta_max)
    for _ in range(steps):
        state = noisy_step(car, state, force, rng)
        eta = np.exp(rng.uniform(lo, hi, (b, 2)))
        out = qi(twin, state, force, eta, rng)
        cov = out.cov
        assert np.isfinite(out.mean).all() and np.isfinite(cov).all()
        assert np.array_equal(cov, cov.swapaxes(1, 2))
        # Closed-form eigenvalues of a symmetric 2x2: the smaller one must not be negative.
        a, c, d = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
        smallest = 0.5 * (a + d) - np.hypot(0.5 * (a - d), c)
        assert np.all(smallest >= -1e-15 * np.maximum(a, d))
        scheduled += out.mask.sum()
        # Pump energy: push along the believed velocity; restart the episodes at the goal.
        force = np.where(out.mean[:, 1] >= 0, 1.0, -1.0)
        done = car.at_goal(state)
        if done.any():
            state[done] = car.initial_state(int(done.sum()), rng)
            twin.reset(np.flatnonzero(done))
    assert scheduled > b * steps  # the filter really was updated, not just predicted
    assert twin.qi.max() < steps  # and episodes did reach the goal and restart
