"""The channel: Marcum Q, Lemma 1's power (exact and Azari) against sampled Rician fading."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import integrate, special, stats

from reverb_twin.core.config.schema import ChannelConfig
from reverb_twin.core.radio.channel import (
    marcum_q1,
    outage_probability,
    required_power,
    sample_rician_gain,
    snr_threshold,
    y_q_azari,
    y_q_exact,
)

DISTANCES = np.array([1.0, 10.0, 20.0])


def _q1_by_integration(a: float, b: float) -> float:
    """Q1(a, b) = int_b^inf x exp(-(x^2 + a^2) / 2) I0(a x) dx, with i0e for stability."""
    pdf = lambda x: x * np.exp(-0.5 * (x - a) ** 2) * special.i0e(a * x)  # noqa: E731
    return integrate.quad(pdf, b, np.inf, epsabs=0, epsrel=1e-12, limit=200)[0]


@pytest.mark.parametrize("a", [0.0, 0.5, 2.0, 5.6])
@pytest.mark.parametrize("b", [0.1, 1.0, 3.0, 6.0, 9.0])
def test_marcum_q1_against_the_rician_pdf(a, b):
    ours = float(marcum_q1(a, b))
    np.testing.assert_allclose(ours, _q1_by_integration(a, b), rtol=1e-7, atol=1e-300)
    # scipy's rice.sf loses accuracy in the far tail, so it is a looser second reference.
    np.testing.assert_allclose(ours, stats.rice.sf(b, a), rtol=1e-5, atol=1e-15)


def test_marcum_q1_broadcasts():
    a, b = np.array([[0.5], [2.0]]), np.array([1.0, 3.0, 6.0])
    expected = [[_q1_by_integration(x, y) for y in b] for x in a[:, 0]]
    np.testing.assert_allclose(marcum_q1(a, b), expected, rtol=1e-7)


def test_y_q_exact_inverts_the_outage():
    for g in (1.0, 10**1.5, 100.0):
        for eps in (1e-2, 1e-5):
            y = y_q_exact(g, eps)
            np.testing.assert_allclose(1.0 - marcum_q1(np.sqrt(2 * g), y), eps, rtol=1e-6)


@pytest.mark.parametrize("eps", [1e-2, 1e-3])
@pytest.mark.parametrize("g_db", [5.0, 10.0, 15.0])
def test_exact_power_meets_the_outage_target_under_sampled_fading(eps, g_db):
    channel = dataclasses.replace(
        ChannelConfig(), rician_factor_db=g_db, outage_probability=eps, power_method="exact"
    )
    n = 1_000_000
    power = required_power(DISTANCES, channel)
    rng = np.random.default_rng(int(g_db * 1000 + 1 / eps))
    measured = outage_probability(power, DISTANCES, channel, n, rng)
    sigma = np.sqrt(eps * (1 - eps) / n)
    assert np.all(np.abs(measured - eps) <= 3 * sigma), (measured, eps, sigma)
    # Half of Lemma 1's power (3 dB short) misses the target by far more than the sampling error.
    short = outage_probability(0.5 * power, DISTANCES, channel, n, rng)
    assert np.all(short > eps + 10 * sigma)


def test_power_scales_with_distance_to_the_path_loss_exponent():
    channel = ChannelConfig()
    power = required_power(DISTANCES, channel)
    np.testing.assert_allclose(power / power[0], DISTANCES**channel.path_loss_exponent, rtol=1e-12)
    assert required_power(10.0, channel).shape == ()
    np.testing.assert_allclose(required_power(10.0, channel), power[1], rtol=1e-15)


def test_azari_agrees_with_exact_at_the_paper_setting():
    channel = dataclasses.replace(ChannelConfig(), rician_factor_db=15.0, outage_probability=1e-5)
    exact = required_power(DISTANCES, channel, method="exact")
    azari = required_power(DISTANCES, channel, method="azari")
    np.testing.assert_allclose(azari, exact, rtol=5e-3)
    azari_cfg = dataclasses.replace(channel, power_method="azari")
    np.testing.assert_array_equal(required_power(DISTANCES, azari_cfg), azari)


@pytest.mark.parametrize(("g_db", "eps"), [(0.0, 1e-5), (5.0, 1e-5), (15.0, 0.5), (15.0, 0.7)])
def test_azari_refuses_outside_its_validity(g_db, eps):
    channel = dataclasses.replace(ChannelConfig(), rician_factor_db=g_db, outage_probability=eps)
    with pytest.raises(ValueError, match=r"sqrt\(2G\) > Q\^-1\(eps\) > 0.*power_method='exact'"):
        required_power(DISTANCES, channel, method="azari")
    with pytest.raises(ValueError, match=r"sqrt\(2G\) > Q\^-1\(eps\) > 0"):
        y_q_azari(channel.rician_factor, eps)
    assert np.all(np.isfinite(required_power(DISTANCES, channel, method="exact")))


def test_bad_power_arguments():
    with pytest.raises(ValueError, match="method = 'newton' is unknown"):
        required_power(DISTANCES, ChannelConfig(), method="newton")
    with pytest.raises(ValueError, match=r"distance must be in \(0, inf\)"):
        required_power(np.array([1.0, 0.0]), ChannelConfig())


@pytest.mark.parametrize("distance", [np.nan, np.inf, -np.inf, 0.0, -1.0])
def test_required_power_refuses_non_finite_or_non_positive_distances(distance):
    with pytest.raises(ValueError, match=r"distance must be in \(0, inf\) metres and finite"):
        required_power(np.array([10.0, distance]), ChannelConfig())


@pytest.mark.parametrize(
    ("distance", "alpha"),
    [(1e-300, 2.5), (1e40, 8.0)],  # d^-alpha overflows (power 0) or underflows (power inf)
)
def test_required_power_refuses_a_power_float64_cannot_hold(distance, alpha):
    channel = dataclasses.replace(ChannelConfig(), path_loss_exponent=alpha)
    for method in ("exact", "azari"):
        with pytest.raises(ValueError, match=r"Lemma 1 power \(\w+\) .* not a finite positive"):
            required_power(distance, channel, method=method)


def test_snr_threshold_carries_the_packet_within_tau_max():
    channel = ChannelConfig()
    rate = channel.bandwidth_hz * np.log2(1.0 + snr_threshold(channel))
    np.testing.assert_allclose(channel.packet_bits / rate, channel.max_latency_s, rtol=1e-12)


def test_rician_gain_is_the_scaled_noncentral_chi_square():
    g = 10**1.5
    gains = sample_rician_gain(g, 200_000, np.random.default_rng(3))
    assert abs(gains.mean() - 1.0) < 5 * gains.std() / np.sqrt(len(gains))
    scaled = 2.0 * (g + 1.0) * gains  # ~ ncx2(2 dof, non-centrality 2G)
    assert stats.kstest(scaled, stats.ncx2(2, 2 * g).cdf).pvalue > 1e-3
    assert sample_rician_gain(g, (3, 4), np.random.default_rng(0)).shape == (3, 4)
