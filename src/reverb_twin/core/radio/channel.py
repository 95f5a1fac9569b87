"""The uplink: Rician fading, the transmit power of Lemma 1, and outage by sampling (Sec. IV-C).

The instantaneous SNR of SA m is gamma = Gamma p G_m / (d_m^alpha W N0) (eq. SNR), with G_m the
normalized Rician power gain (E[G_m] = 1, Rician factor G). A packet of D bits meets the latency
tau_max when W log2(1 + gamma) >= D / tau_max, i.e. gamma >= theta = 2^{D / (tau_max W)} - 1.
Since 2 (G + 1) G_m is non-central chi-square with 2 degrees of freedom and non-centrality 2G,

    P[latency > tau_max] = 1 - Q1(sqrt(2G), y),   y^2 = 2 (G + 1) theta d^alpha W N0 / (Gamma p),

and Lemma 1 (eq. power_require) is this solved for p at outage eps:

    p* = 2 W N0 (1 + G) (2^{D / (tau_max W)} - 1) / (y_Q^2 d^{-alpha} Gamma).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from reverb_twin.core.config.checks import (
    COUNT,
    NON_NEGATIVE,
    POSITIVE,
    Range,
    check_all_finite,
    check_integer,
    check_number,
)
from reverb_twin.core.config.schema import ChannelConfig

PowerMethod = Literal["exact", "azari"]
# An outage probability strictly inside (0, 1): y_Q is 0 at eps = 0 (infinite power) and
# undefined beyond 1.
PROBABILITY = Range(0, 1, True, True, "an outage probability: y_Q is 0 at 0, undefined past 1")


def _non_negative(name: str, value: np.ndarray | float) -> np.ndarray:
    """``value`` as a finite float64 array >= 0, or a ValueError naming ``name``."""
    array = check_all_finite(name, np.asarray(value, dtype=np.float64))
    if np.any(array < 0):
        raise ValueError(f"{name} must be in [0, inf), got {array[array < 0].flat[0]:g}")
    return array


def snr_threshold(channel: ChannelConfig) -> float:
    """theta = 2^{D / (tau_max W)} - 1, the SNR that carries D bits within tau_max."""
    return 2.0 ** (channel.packet_bits / (channel.max_latency_s * channel.bandwidth_hz)) - 1.0


def marcum_q1(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Marcum Q1(a, b) = ncx2.sf(b^2, 2, a^2), exact (docs/design.md, 'Reading the paper'), for
    finite a, b >= 0 (a ValueError names the other)."""
    # Lazy: scipy.stats takes longer to import than a small run takes, and only this helper
    # (no run calls it) needs it; scipy.special has no upper tail of the non-central chi-square.
    from scipy import stats

    a, b = _non_negative("a", a), _non_negative("b", b)
    return stats.ncx2.sf(np.square(b), 2, np.square(a))


def y_q_exact(rician_factor: float, eps: float) -> float:
    """y_Q with 1 - Q1(sqrt(2G), y_Q) = eps, by inverting the non-central chi-square exactly,
    for G in [0, inf) and eps in (0, 1) (a ValueError names the other)."""
    rician_factor = check_number("rician_factor", rician_factor, NON_NEGATIVE)
    eps = check_number("eps", eps, PROBABILITY)
    # Lazy, as in marcum_q1: scipy.special (scipy.stats' own ppf here) takes longer to import
    # than `reverb-twin --help` has, and every command imports this module through the schemes.
    from scipy import special

    return float(np.sqrt(special.chndtrix(eps, 2, 2.0 * rician_factor)))  # = ncx2.ppf


def y_q_azari(rician_factor: float, eps: float) -> float:
    """Azari's approximation of y_Q used by Lemma 1 (ref. [8017572], Lemma 1):

        y_Q = sqrt(2G) + log(sqrt(2G) / (sqrt(2G) - q)) / (2 q) - q,   q = Q^{-1}(eps).

    It holds for a strong line of sight, sqrt(2G) > q > 0; outside that, and for G outside
    [0, inf) or eps outside (0, 1), it raises ValueError.
    """
    from scipy import special  # lazy, as in y_q_exact

    rician_factor = check_number("rician_factor", rician_factor, NON_NEGATIVE)
    eps = check_number("eps", eps, PROBABILITY)
    x = np.sqrt(2.0 * rician_factor)
    q = float(-special.ndtri(eps))  # = norm.isf(eps)
    if not (q > 0 and x > q):
        raise ValueError(
            f"Azari's approximation needs a strong line of sight, sqrt(2G) > Q^-1(eps) > 0; "
            f"here sqrt(2G) = {x:.4g} and Q^-1(eps) = {q:.4g} (G = {rician_factor:.4g}, "
            f"eps = {eps:.3g}). Use power_method='exact', a larger Rician factor or a smaller eps."
        )
    return float(x + np.log(x / (x - q)) / (2.0 * q) - q)


def required_power(
    distance: np.ndarray | float, channel: ChannelConfig, method: PowerMethod | None = None
) -> np.ndarray:
    """Lemma 1 (eq. power_require): the least transmit power [W] at which P[latency > tau_max]
    <= eps, for SAs at ``distance`` [m]. ``method`` is 'exact' (default from the config) or 'azari'.

    Raises ValueError for a distance that is not finite and positive, and where the power is not a
    finite positive number (:func:`reverb_twin.core.validation.check_power` refuses such a config).
    """
    method = method or channel.power_method
    if method not in ("exact", "azari"):
        raise ValueError(f"method = {method!r} is unknown: allowed 'exact', 'azari'")
    distance = np.asarray(distance, dtype=np.float64)
    if not np.all(np.isfinite(distance) & (distance > 0)):
        raise ValueError(f"distance must be in (0, inf) metres and finite, got {distance}")
    g, eps = channel.rician_factor, channel.outage_probability
    y_q = y_q_exact(g, eps) if method == "exact" else y_q_azari(g, eps)
    with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
        power = (
            2.0
            * channel.noise_power_w
            * (1.0 + g)
            * snr_threshold(channel)
            / (y_q**2 * distance ** (-channel.path_loss_exponent) * channel.system_gain)
        )
    if not np.all(np.isfinite(power) & (power > 0)):
        raise ValueError(
            f"the Lemma 1 power ({method}) at distance {distance} m is {power} W, not a finite "
            f"positive float64 (y_Q = {y_q:.6g})"
        )
    return power


def sample_rician_gain(
    rician_factor: float, size: int | tuple[int, ...], rng: np.random.Generator
) -> np.ndarray:
    """Normalized Rician power gains ``G_m = |h|^2``, E[G_m] = 1: a line-of-sight part of power
    G / (G + 1) plus circular Gaussian scatter of power 1 / (G + 1), for G in [0, inf), of
    shape ``size`` (non-negative integers; a ValueError names the other).
    """
    rician_factor = check_number("rician_factor", rician_factor, NON_NEGATIVE)
    size = (size,) if np.ndim(size) == 0 else tuple(size)
    size = tuple(check_integer(f"size[{i}]", n, NON_NEGATIVE) for i, n in enumerate(size))
    los = np.sqrt(rician_factor / (rician_factor + 1.0))
    scatter = rng.standard_normal((2, *size)) * np.sqrt(0.5 / (rician_factor + 1.0))
    return (los + scatter[0]) ** 2 + scatter[1] ** 2


def outage_probability(
    power: np.ndarray | float,
    distance: np.ndarray | float,
    channel: ChannelConfig,
    n_samples: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Estimate P[latency > tau_max] at ``power`` [W] in [0, inf) and ``distance`` [m] in
    (0, inf) from ``n_samples`` >= 1 sampled fadings (a ValueError names a value out of range)."""
    power = _non_negative("power", power)
    distance = _non_negative("distance", distance)
    if np.any(distance == 0):
        raise ValueError(f"distance must be in {POSITIVE} metres, got 0")
    n_samples = check_integer("n_samples", n_samples, COUNT)
    power, distance = np.broadcast_arrays(power, distance)
    gains = sample_rician_gain(channel.rician_factor, (n_samples, *power.shape), rng)
    snr = (
        channel.system_gain
        * power
        * gains
        / (distance**channel.path_loss_exponent * channel.noise_power_w)
    )
    latency = channel.packet_bits / (channel.bandwidth_hz * np.log2(1.0 + snr))
    return np.mean(latency > channel.max_latency_s, axis=0)
