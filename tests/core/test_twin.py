"""The digital twin: the order of a QI, its QI count and resets, and determinism per scheme."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import qi
from reverb_twin.core import ekf
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import noisy_step
from reverb_twin.core.radio.channel import required_power
from reverb_twin.core.scheduling.voi import voi_schedule
from reverb_twin.core.twin import DigitalTwin

SCHEMES = ("reverb", "cost", "error", "traditional", "perfect")
B = 64


def _eta(rng, b, cfg):
    lo, hi = np.log(cfg.agent.eta_min), np.log(cfg.agent.eta_max)
    return np.exp(rng.uniform(lo, hi, (b, 2)))


def _run(scheme: str, seed: int, steps: int = 50):
    """A closed loop: the real plant, a fixed bang-bang force, random eta; all from one seed."""
    cfg = load_config()
    world, twin_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    twin = DigitalTwin(cfg, scheme, batch_size=B)
    state = twin.plant.initial_state(B, world)
    twin.reset(exact_state=state)
    force = np.zeros(B)
    outs = []
    for _ in range(steps):
        state = noisy_step(twin.plant, state, force, world)
        outs.append(qi(twin, state, force, _eta(world, B, cfg), twin_rng))
        force = np.where(outs[-1].mean[:, 1] >= 0, 1.0, -1.0)
    return outs


def test_one_qi_is_predict_require_schedule_observe_update_power():
    cfg = load_config()
    twin = DigitalTwin(cfg, "reverb", batch_size=B)
    rng = np.random.default_rng(41)
    # A belief some QIs into an episode, so that the prior is not the initial one.
    twin.mean = twin.plant.initial_state(B, rng) + rng.normal(0, [0.02, 0.002], (B, 2))
    twin.cov = np.tile(np.diag([1e-3, 1e-6]), (B, 1, 1))
    mean0, cov0 = twin.mean.copy(), twin.cov.copy()
    state = twin.plant.clip(mean0 + rng.normal(0, [0.03, 0.003], (B, 2)))
    force, eta = rng.uniform(-1, 1, B), _eta(rng, B, cfg)
    out = qi(twin, state, force, eta, np.random.default_rng(42))

    prior_mean, prior_cov = ekf.predict(mean0, cov0, twin.plant, force)
    xi2_bar = np.minimum(np.array(cfg.twin.dt_requirement), 1.0 / eta)
    np.testing.assert_array_equal(out.xi2_bar, xi2_bar)
    net = twin.network
    schedule = voi_schedule(prior_cov, net, xi2_bar, cfg.twin.max_sensors)
    np.testing.assert_array_equal(out.mask, schedule.mask)
    np.testing.assert_array_equal(out.order, schedule.order)
    readings = net.observe(state, schedule.mask, np.random.default_rng(42))
    np.testing.assert_array_equal(out.readings, readings)
    mean, cov = ekf.update(prior_mean, prior_cov, net.H, net.noise_cov, readings, schedule.mask)
    np.testing.assert_allclose(out.mean, mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out.cov, cov, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(out.cov, schedule.posterior, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(
        out.power, schedule.mask @ required_power(net.distance, cfg.channel), rtol=1e-15
    )
    assert 0 < out.mask.sum() and np.all(out.mask.sum(axis=1) <= cfg.twin.max_sensors)
    np.testing.assert_array_equal(twin.mean, out.mean)
    np.testing.assert_array_equal(twin.cov, out.cov)


def test_an_episodes_power_is_the_same_bits_in_a_batch_of_any_size():
    # Chunked Monte Carlo runs must equal one batch bit for bit; a BLAS mask @ power does not
    # (its rounding changes with the batch size: 81 of these sub-batches differed).
    twin = DigitalTwin(load_config(), "reverb")
    mask = np.random.default_rng(0).random((200, twin.network.n_sensors)) < 0.2
    whole = twin.scheduled_power(mask)
    np.testing.assert_allclose(whole, mask @ twin.sensor_power, rtol=1e-14)
    for b in range(1, 200, 3):
        for start in range(0, 200 - b, 17):
            rows = slice(start, start + b)
            np.testing.assert_array_equal(twin.scheduled_power(mask[rows]), whole[rows])


def test_eta_none_keeps_the_dt_requirement():
    twin = DigitalTwin(load_config(), "cost", batch_size=3)
    np.testing.assert_array_equal(twin.xi2_bar(None), np.tile([0.01, 0.001], (3, 1)))
    np.testing.assert_array_equal(
        twin.xi2_bar(np.array([[10.0, 10.0], [1e6, 1.0], [1.0, 1e4]])),
        [[0.01, 0.001], [1e-6, 0.001], [0.01, 1e-4]],
    )
    with pytest.warns(DeprecationWarning, match="use DigitalTwin.xi2_bar"):
        np.testing.assert_array_equal(twin.requirement(None), twin.xi2_bar(None))


def test_qi_counts_and_reset_restarts_only_those_episodes():
    cfg = load_config()
    twin = DigitalTwin(cfg, "reverb", batch_size=8)
    rng = np.random.default_rng(43)
    state = twin.plant.initial_state(8, rng)
    for _ in range(5):
        state = noisy_step(twin.plant, state, np.ones(8), rng)
        qi(twin, state, np.ones(8), _eta(rng, 8, cfg), rng)
    np.testing.assert_array_equal(twin.qi, 5)
    mean_before, cov_before = twin.mean.copy(), twin.cov.copy()
    twin.reset(np.array([1, 5]))
    keep = np.array([0, 2, 3, 4, 6, 7])
    np.testing.assert_array_equal(twin.qi, [5, 0, 5, 5, 5, 0, 5, 5])
    init_mean, init_cov = twin.initial_belief(2)
    np.testing.assert_array_equal(twin.mean[[1, 5]], init_mean)
    np.testing.assert_array_equal(twin.cov[[1, 5]], init_cov)
    np.testing.assert_array_equal(twin.mean[keep], mean_before[keep])
    np.testing.assert_array_equal(twin.cov[keep], cov_before[keep])
    # A boolean mask of the episodes to restart works the same.
    done = np.zeros(8, dtype=bool)
    done[[0, 7]] = True
    twin.reset(done)
    np.testing.assert_array_equal(twin.qi, [0, 0, 5, 5, 5, 0, 5, 0])


def test_initial_belief_is_the_configured_one():
    twin = DigitalTwin(load_config(), "reverb", batch_size=4)
    np.testing.assert_array_equal(twin.mean, np.tile([-0.5, 0.0], (4, 1)))
    np.testing.assert_array_equal(twin.cov, np.tile(np.diag([1 / 300, 1e-8]), (4, 1, 1)))


@pytest.mark.parametrize("scheme", SCHEMES)
def test_same_seed_is_bit_identical_and_another_seed_differs(scheme):
    first, again, other = _run(scheme, 7), _run(scheme, 7), _run(scheme, 8)
    for a, b in zip(first, again, strict=True):
        for field in ("mean", "cov", "mask", "order", "power", "xi2_bar"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        np.testing.assert_array_equal(a.readings, b.readings)  # NaN where unscheduled, both
    assert not np.array_equal(first[-1].mean, other[-1].mean)
    if scheme in ("reverb", "traditional"):
        masks = lambda outs: np.array([o.mask for o in outs])  # noqa: E731
        assert not np.array_equal(masks(first), masks(other))


def test_scheme_specific_beliefs_and_selections():
    cfg = load_config()
    sensor_power = required_power(DigitalTwin(cfg).network.distance, cfg.channel)
    cost, error, perfect, trad = (
        _run(s, 9, 5) for s in ("cost", "error", "perfect", "traditional")
    )
    twin = DigitalTwin(cfg, "traditional", batch_size=B)
    nearest = np.argsort(twin.network.distance)[:10]
    for out in cost:
        assert np.all(out.mask.sum(axis=1) == 10) and out.mask[:, nearest].all()
        np.testing.assert_allclose(out.power, sensor_power[nearest].sum(), rtol=1e-14)
    for out in error:
        assert np.all(out.mask.sum(axis=1) == 10)
    for out in perfect:
        assert not out.mask.any() and np.all(out.power == 0) and np.all(out.cov == 0)
    for out in trad:
        # One position and one velocity SA; the belief is their raw readings, with their noise.
        assert np.all(out.mask.sum(axis=1) == 2)
        pos, vel = out.order[:, 0], out.order[:, 1]
        rows = np.arange(B)
        np.testing.assert_allclose(out.mean[:, 0], out.readings[rows, pos, 0], rtol=1e-14)
        np.testing.assert_allclose(out.mean[:, 1], out.readings[rows, vel, 0], rtol=1e-14)
        np.testing.assert_allclose(out.cov[:, 0, 0], twin.network.noise_cov[pos, 0, 0], rtol=1e-14)
        np.testing.assert_allclose(out.cov[:, 1, 1], twin.network.noise_cov[vel, 0, 0], rtol=1e-14)
        np.testing.assert_allclose(out.cov[:, 0, 1], 0.0, atol=1e-20)


def test_perfect_belief_is_the_true_state():
    cfg = load_config()
    twin = DigitalTwin(cfg, "perfect", batch_size=4)
    rng = np.random.default_rng(44)
    state = twin.plant.initial_state(4, rng)
    twin.reset(exact_state=state)
    np.testing.assert_array_equal(twin.mean, state)
    np.testing.assert_array_equal(twin.cov, 0.0)
    nxt = noisy_step(twin.plant, state, np.ones(4), rng)
    out = qi(twin, nxt, np.ones(4), None, rng)
    np.testing.assert_array_equal(out.mean, nxt)


def test_bad_scheme_is_rejected():
    with pytest.raises(ValueError, match=r"scheme 'greedy' is unknown: allowed reverb, perfect, "):
        DigitalTwin(load_config(), "greedy")


def test_another_scheduler_scored_on_the_same_qi():
    """TwinStep.prior_cov is the problem the scheduler solved: the optimal twin's schedule of
    it costs at most REVERB's wherever both meet the requirement (the gap at the same QI)."""
    cfg = load_config()
    reverb, optimal = DigitalTwin(cfg, "reverb", B), DigitalTwin(cfg, "optimal", B)
    rng = np.random.default_rng(5)
    state = reverb.plant.initial_state(B, rng)
    reverb.reset(exact_state=state)
    force, cheaper = np.zeros(B), 0
    for _ in range(30):
        mean0, cov0 = reverb.mean.copy(), reverb.cov.copy()
        state = noisy_step(reverb.plant, state, force, rng)
        out = qi(reverb, state, force, _eta(rng, B, cfg), rng)
        np.testing.assert_array_equal(
            out.prior_cov, ekf.predict(mean0, cov0, reverb.plant, force[:, None])[1]
        )
        best = optimal.schedule(out.prior_cov, out.xi2_bar, rng)
        best_power = best.mask @ optimal.sensor_power
        best_met = np.all(np.diagonal(best.posterior, axis1=1, axis2=2) <= out.xi2_bar, axis=1)
        assert np.all(best_met[out.requirement_met])  # whatever REVERB meets, optimal meets
        both = out.requirement_met
        assert np.all(best_power[both] <= out.power[both] * (1 + 1e-12))
        cheaper += int(np.sum(best_power[both] < 0.999 * out.power[both]))
        force = np.where(out.mean[:, 1] >= 0, 1.0, -1.0)
    assert cheaper > 0
