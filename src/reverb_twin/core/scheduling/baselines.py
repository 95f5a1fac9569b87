"""The paper's baseline schedulers (Sec. V): cost, error, traditional, perfect, and all."""

from __future__ import annotations

import numpy as np

from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.random_streams import uniform
from reverb_twin.core.scheduling.base import Schedule, check_inputs


def _ranked_schedule(
    prior_cov: np.ndarray, network: SensorNetwork, score: np.ndarray, max_sensors: int
) -> Schedule:
    """Schedule the min(C, M) SAs of lowest score (B, M) in each episode, ties to lower index."""
    b, m = score.shape
    n = min(max_sensors, m)
    chosen = np.argsort(score, axis=1, kind="stable")[:, :n]
    mask = np.zeros((b, m), dtype=bool)
    np.put_along_axis(mask, chosen, True, axis=1)
    order = np.full((b, max_sensors), -1, dtype=np.int64)
    order[:, :n] = chosen
    return Schedule(mask=mask, order=order, prior_cov=prior_cov, network=network)


def cost_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
) -> Schedule:
    """Cost-based greedy: the C SAs nearest the AP, every QI (``|Q| = C``)."""
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    score = np.broadcast_to(network.distance, (len(prior_cov), network.n_sensors))
    return _ranked_schedule(prior_cov, network, score, max_sensors)


def error_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
) -> Schedule:
    """Error-based greedy (ref. [10092861]): the C SAs of least error variance relative to the
    requirement of the feature they measure, min_k var_mk / xi_bar_k^2, every QI (``|Q| = C``).
    """
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    variance = network.feature_variance
    score = variance[None, :, 0] / xi2_bar[:, None, 0]  # min over k, one feature at a time:
    for j in range(1, network.state_dim):  # np.min(axis=2) over K = 2 is ~10x slower
        score = np.minimum(score, variance[None, :, j] / xi2_bar[:, None, j])
    return _ranked_schedule(prior_cov, network, score, max_sensors)


def all_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
) -> Schedule:
    """Every SA, capped at C (the first C by index when M > C)."""
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    score = np.broadcast_to(np.arange(network.n_sensors), (len(prior_cov), network.n_sensors))
    return _ranked_schedule(prior_cov, network, score, max_sensors)


def perfect_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
) -> Schedule:
    """Perfect: nobody is queried (the DT is an oracle of the true state; power 0)."""
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    b, m = len(prior_cov), network.n_sensors
    return Schedule(
        mask=np.zeros((b, m), dtype=bool),
        order=np.full((b, max_sensors), -1, dtype=np.int64),
        posterior=prior_cov.copy(),
    )


def traditional_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
) -> Schedule:
    """Traditional: for each feature, one SA drawn uniformly among those measuring it (the first
    C features when K > C): how docs/design.md, 'Reading the paper', reads its 'one SA' / '2 SAs'.
    """
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    if rng is None:
        raise ValueError("traditional_schedule draws its SAs at random: pass rng")
    b, m = len(prior_cov), network.n_sensors
    keys = uniform(rng, b, (m,))
    mask = np.zeros((b, m), dtype=bool)
    order = np.full((b, max_sensors), -1, dtype=np.int64)
    for k in range(min(network.state_dim, max_sensors)):
        pick = np.argmax(np.where(network.measures[:, k], keys, -1.0), axis=1)
        pick = np.where(network.measures[pick, k], pick, -1)  # -1: nobody measures feature k
        order[:, k] = pick
        mask[np.flatnonzero(pick >= 0), pick[pick >= 0]] = True
    return Schedule(mask=mask, order=order, prior_cov=prior_cov, network=network)
