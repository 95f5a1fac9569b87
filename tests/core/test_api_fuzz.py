"""A fuzz of the public core API (issue 18): shapes, NaN and infinity, non-PSD covariances and
empty batches into ekf.predict / update / update_covariance / update_mean, the schedulers, every
public channel function and SensorNetwork.observe. Each call either returns finite, sane output
for valid input or raises ValueError: never another exception, never a finite answer for invalid
input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from reverb_twin.core import ekf
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import make_plant
from reverb_twin.core.plants.base import action_dim, state_dim
from reverb_twin.core.radio import channel
from reverb_twin.core.radio.sensors import network_from_config
from reverb_twin.core.scheduling import (
    all_schedule,
    cost_schedule,
    error_schedule,
    traditional_schedule,
    voi_schedule,
)

FUZZ = dict(
    deadline=None,
    derandomize=True,  # a fixed seed: CI runs the same examples every time
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
CONFIG = load_config()
PLANTS = {name: make_plant(name) for name in ("mountain_car", "pendulum")}
NETWORK = network_from_config(CONFIG)
M, D, K = NETWORK.H.shape
SCHEDULERS = [voi_schedule, cost_schedule, error_schedule, all_schedule, traditional_schedule]
# What breaks an otherwise valid input: nothing, a NaN or an infinity, a negative variance, an
# asymmetric covariance, a wrong shape, an empty batch.
ODD = st.sampled_from([np.nan, np.inf, -np.inf, -0.0, 0.0, -1.0, 1.0])
FLAWS = ["none", "nan", "inf", "negative", "asymmetric", "shape", "empty"]


def _covariances(rng: np.random.Generator, b: int, k: int) -> np.ndarray:
    """B random symmetric positive definite (K, K) matrices of varied scale."""
    root = rng.normal(size=(b, k, k)) * 10.0 ** rng.uniform(-3, 1, (b, 1, 1))
    return root @ root.swapaxes(1, 2) + 1e-6 * np.eye(k)


def _flawed_cov(cov: np.ndarray, flaw: str, rng: np.random.Generator) -> np.ndarray:
    cov = cov.copy()
    if flaw in ("nan", "inf"):
        cov[rng.integers(len(cov)), 0, 0] = np.nan if flaw == "nan" else np.inf
    elif flaw == "negative":
        cov[rng.integers(len(cov)), -1, -1] = -1.0 - np.abs(cov).max()
    elif flaw == "asymmetric":
        cov[rng.integers(len(cov)), 0, -1] += 1.0 + np.abs(cov).max()
    elif flaw == "shape":
        cov = np.zeros((2 * len(cov), cov.shape[1] + 1, cov.shape[2] + 1))
    elif flaw == "empty":
        cov = cov[:0]
    return cov


def _flawed(array: np.ndarray, flaw: str, rng: np.random.Generator) -> np.ndarray:
    """An array (B, ...) with one NaN or infinity, a wrong shape or no rows."""
    array = array.copy()
    if flaw in ("nan", "inf"):
        array.reshape(-1)[rng.integers(array.size)] = np.nan if flaw == "nan" else np.inf
    elif flaw == "shape":
        array = np.zeros((*array.shape[:-1], array.shape[-1] + 1))
    elif flaw == "empty":
        array = array[:0]
    return array


def _expect(call, valid: bool):
    """The output of ``call`` if ``valid`` (it must be finite), else assert a ValueError."""
    if valid:
        out = call()
        for value in out if isinstance(out, tuple) else (out,):
            assert np.isfinite(value).all()
        return out
    with pytest.raises(ValueError):
        call()
    return None


cases = st.tuples(
    st.integers(1, 6),  # B
    st.sampled_from(FLAWS),
    st.sampled_from(["mean", "cov", "action"]),  # which argument is broken
    st.integers(0, 2**32 - 1),
)


@settings(max_examples=120, **FUZZ)
@given(cases, st.sampled_from(sorted(PLANTS)))
def test_predict(case, plant_name):
    b, flaw, where, seed = case
    plant, rng = PLANTS[plant_name], np.random.default_rng(seed)
    k, a = state_dim(plant), action_dim(plant)
    mean = rng.normal(size=(b, k)) * 0.1
    cov = _covariances(rng, b, k)
    action = rng.uniform(-1, 1, (b, a))
    if where == "cov":
        cov = _flawed_cov(cov, flaw, rng)
    elif flaw not in ("negative", "asymmetric"):
        mean, action = (
            (_flawed(mean, flaw, rng), action)
            if where == "mean"
            else (mean, _flawed(action, flaw, rng))
        )
    else:
        flaw = "none"
    out = _expect(lambda: ekf.predict(mean, cov, plant, action), flaw == "none")
    if out is not None:
        prior_mean, prior_cov = out
        assert prior_mean.shape == (b, k) and prior_cov.shape == (b, k, k)
        assert np.linalg.eigvalsh(prior_cov).min() >= -1e-9 * np.abs(prior_cov).max()


def _update_arguments(case, other):
    """A valid update's arguments (mean, cov, R, z, mask), and which of them ``case`` broke
    (None: none)."""
    b, flaw, where, seed = case
    rng = np.random.default_rng(seed)
    mean, cov = rng.normal(size=(b, K)), _covariances(rng, b, K)
    R = NETWORK.noise_cov.copy()
    mask = rng.random((b, M)) < 0.3
    z = np.where(mask[..., None], rng.normal(size=(b, M, D)), np.nan)
    broken = None if flaw == "none" else where
    if where == "cov":
        cov = _flawed_cov(cov, flaw, rng)
    elif where == "mean" and flaw not in ("negative", "asymmetric"):
        mean = _flawed(mean, flaw, rng)
    elif other == "R" and flaw in ("nan", "inf", "negative"):  # D = 1: R is never asymmetric
        R, broken = _flawed_cov(R, flaw, rng), "R"
    elif other == "mask" and flaw in ("shape", "empty"):
        mask, broken = (np.ones((b, M + 1), dtype=bool) if flaw == "shape" else mask[:0]), "mask"
    elif other == "z" and flaw in ("nan", "inf", "shape"):
        broken = "z"
        mask[0, 0] = True
        z = z.copy()
        z[0, 0] = rng.normal(size=D)
        z = _flawed(z[:, :1], flaw, rng) if flaw == "shape" else z
        if flaw != "shape":
            z[0, 0, 0] = np.nan if flaw == "nan" else np.inf
    else:
        broken = None
    return (mean, cov, R, z, mask), broken


@settings(max_examples=120, **FUZZ)
@given(cases, st.sampled_from(["z", "R", "mask"]))
def test_update(case, other):
    (mean, cov, R, z, mask), broken = _update_arguments(case, other)
    out = _expect(lambda: ekf.update(mean, cov, NETWORK.H, R, z, mask), broken is None)
    if out is not None:
        post_mean, post_cov = out
        assert post_mean.shape == mean.shape and post_cov.shape == cov.shape
        # A reading never raises the variance of a feature.
        assert np.all(np.diagonal(post_cov, 0, 1, 2) <= np.diagonal(cov, 0, 1, 2) * (1 + 1e-9))


@settings(max_examples=120, **FUZZ)
@given(cases, st.sampled_from(["R", "mask"]))
def test_update_covariance(case, other):
    (_, cov, R, _, mask), broken = _update_arguments(case, other)
    valid = broken in (None, "mean")  # the mean is no argument
    post = _expect(lambda: ekf.update_covariance(cov, NETWORK.H, R, mask), valid)
    if post is not None:
        assert post.shape == cov.shape
        np.testing.assert_allclose(
            post,
            ekf.update(
                np.zeros(cov.shape[:2]), cov, NETWORK.H, R, np.zeros((len(cov), M, D)), mask
            )[1],
        )


@settings(max_examples=120, **FUZZ)
@given(cases, st.sampled_from(["z", "R", "mask"]))
def test_update_mean(case, other):
    """update_mean with a posterior (here cov itself, PSD, standing for the scheduler's)."""
    (mean, cov, R, z, mask), broken = _update_arguments(case, other)
    out = _expect(lambda: ekf.update_mean(mean, cov, NETWORK.H, R, z, mask), broken is None)
    if out is not None:
        assert out.shape == mean.shape


@settings(max_examples=80, **FUZZ)
@given(cases, st.sampled_from(range(len(SCHEDULERS))))
def test_schedulers(case, which):
    b, flaw, where, seed = case
    rng = np.random.default_rng(seed)
    prior = _covariances(rng, b, K)
    xi2_bar = np.full((b, K), 10.0 ** rng.uniform(-4, 0))
    if where == "cov" or flaw in ("negative", "asymmetric"):
        prior = _flawed_cov(prior, flaw, rng)
    else:
        xi2_bar = _flawed(xi2_bar, flaw, rng)
    c = CONFIG.twin.max_sensors
    out = _expect(lambda: SCHEDULERS[which](prior, NETWORK, xi2_bar, c, rng).mask, flaw == "none")
    if out is not None:
        assert out.shape == (b, M) and out.sum(axis=1).max() <= c


@settings(max_examples=60, **FUZZ)
@given(st.one_of(st.floats(-5, 100), ODD), st.one_of(st.floats(-0.5, 1.5), ODD))
def test_channel_inverse_and_marcum(rician, eps):
    valid = np.isfinite(rician) and rician >= 0 and 0 < eps < 1
    y = _expect(lambda: channel.y_q_exact(rician, eps), valid)
    if y is not None:
        assert y >= 0
    q = _expect(
        lambda: channel.marcum_q1(rician, eps),
        np.isfinite([rician, eps]).all() and min(rician, eps) >= 0,
    )
    if q is not None:
        assert 0 <= q <= 1


@settings(max_examples=60, **FUZZ)
@given(st.one_of(st.floats(-5, 1e6), ODD), st.one_of(st.floats(-0.5, 1.5), ODD))
def test_channel_azari(rician, eps):
    """Azari's y_Q: invalid input is refused; valid input gives a finite y_Q > 0 or, without a
    strong line of sight, a ValueError that says so."""
    valid = np.isfinite(rician) and rician >= 0 and 0 < eps < 1
    if not valid:
        with pytest.raises(ValueError):
            channel.y_q_azari(rician, eps)
        return
    try:
        y = channel.y_q_azari(rician, eps)
    except ValueError as err:
        assert "line of sight" in str(err)
    else:
        assert np.isfinite(y) and y > 0


@settings(max_examples=40, **FUZZ)
@given(st.one_of(st.floats(-5, 1e6), ODD), st.sampled_from([3, (2, 3), 0, -1, 2.5, (2, -1)]))
def test_sample_rician_gain(rician, size):
    valid = np.isfinite(rician) and rician >= 0
    valid &= all(isinstance(n, int) and n >= 0 for n in np.atleast_1d(size).tolist())
    rng = np.random.default_rng(0)
    out = _expect(lambda: channel.sample_rician_gain(rician, size, rng), valid)
    if out is not None:
        assert out.shape == tuple(np.atleast_1d(size))
        assert (out >= 0).all()


@settings(max_examples=40, **FUZZ)
@given(st.one_of(st.floats(-1, 10), ODD), st.one_of(st.floats(-10, 1000), ODD), st.integers(-2, 50))
def test_outage_probability(power, distance, n):
    valid = np.isfinite([power, distance]).all() and power >= 0 and distance > 0 and n >= 1
    rng = np.random.default_rng(0)
    out = _expect(
        lambda: channel.outage_probability(power, distance, CONFIG.channel, n, rng), valid
    )
    if out is not None:
        assert 0 <= out <= 1


@settings(max_examples=60, **FUZZ)
@given(cases)
def test_observe(case):
    b, flaw, where, seed = case
    rng = np.random.default_rng(seed)
    state, mask = rng.normal(size=(b, K)), rng.random((b, M)) < 0.5
    if where == "mean" and flaw not in ("negative", "asymmetric"):
        state = _flawed(state, flaw, rng)
    elif flaw == "shape":
        mask = mask[:, 1:]
    else:
        flaw = "none"
    out = _expect(lambda: np.nan_to_num(NETWORK.observe(state, mask, rng)), flaw == "none")
    if out is not None:
        assert out.shape == (b, M, D)
