"""Algorithm 1: value-of-information scheduling (paper, Sec. IV)."""

from __future__ import annotations

import numpy as np

from reverb_twin.core import ekf
from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.scheduling.base import Schedule, check_inputs


# numpy reduces slowly along a short last axis (K = 2 features): over (1000, 2) an any(axis=1)
# costs ~17 us, combining the K columns ~1 us. These helpers do the latter, with equal results.
def _any_feature(a: np.ndarray) -> np.ndarray:
    """a.any(axis=1) for a boolean (n, K)."""
    out = a[:, 0]
    for j in range(1, a.shape[1]):
        out = out | a[:, j]
    return out


def _first_argmax(a: np.ndarray) -> np.ndarray:
    """np.argmax(a, axis=1) for a float (n, K) without NaN: ties go to the lowest k."""
    best, index = a[:, 0], np.zeros(len(a), dtype=np.intp)
    for j in range(1, a.shape[1]):
        better = a[:, j] > best
        best, index = np.where(better, a[:, j], best), np.where(better, j, index)
    return index


def _least_variance_available(
    ranked: np.ndarray,
    k_star: np.ndarray,
    next_rank: np.ndarray,
    mask: np.ndarray,
    rows: np.ndarray,
    live: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """For each live episode, the SA of least error variance for its k* among those not chosen
    (``mask``), ties to the lower index, and the pointers moved past it. A live episode's k* has
    an available SA, so its walk ends within ranked[k*]'s SAs that measure k*; stopped episodes
    do not move. A pointer never passes more SAs than its episode has chosen, fewer than M in
    any round that runs, so every rank indexes ranked."""
    at = np.arange(len(rows))
    rank = next_rank[at, k_star]
    sa = ranked[k_star, rank]
    taken = mask[rows, sa] & live
    while taken.any():  # chosen earlier for another feature that it measures too
        rank = rank + taken
        sa = ranked[k_star, rank]
        taken = mask[rows, sa] & live
    next_rank[at, k_star] = rank + live  # past the SA chosen; a stopped episode's stays
    return sa, next_rank


def voi_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
) -> Schedule:
    """Algorithm 1, read literally (docs/design.md, 'Algorithm 1'), for a batch of episodes.

    If diag(Psi_pr) <= xi_bar^2 for every feature, nobody is scheduled. Otherwise, repeat:
    among the features that some available SA measures, take k* = argmax_k [Psi]_kk / xi_bar_k^2
    over the current posterior (eq. finding_state); among the available SAs measuring k*, take the
    one with the least error variance for k* (ties to the lower index); add it to Q, remove it
    from P (eq. update_set) and recompute the posterior (eq. pos_variance). Stop when ``|Q| = C``,
    every feature is satisfied, or no available SA measures any feature (eq. checking3_conditions).
    ``rng`` is unused: the algorithm is deterministic.
    """
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    b, m = len(prior_cov), network.n_sensors
    measures = network.measures.astype(np.int64)  # (M, K)
    # ranked[k]: the SAs by error variance for feature k, ties to the lower index, those that
    # miss k (variance inf) last. The least-variance available SA for k* is then the first not
    # yet chosen at or after a per-episode pointer, which a gather finds without scoring all M.
    ranked = np.argsort(network.feature_variance.T, axis=1, kind="stable")  # (K, M)
    H_t, R_t = ekf.batch_last(network.H), ekf.batch_last(network.noise_cov)
    no_H, no_R = np.zeros_like(H_t[..., :1]), np.eye(network.H.shape[1])[..., None]
    mask = np.zeros((b, m), dtype=bool)
    order = np.full((b, max_sensors), -1, dtype=np.int64)
    # (K, K, B): the ekf kernels hold the batch last. A copy, since it is written into below
    # (batch_last may return a view of the caller's prior).
    posterior = np.moveaxis(prior_cov, 0, -1).copy()
    ratio = np.diagonal(prior_cov, axis1=1, axis2=2) / xi2_bar
    # Only the episodes still choosing go through the loop; take() keeps them contiguous.
    rows = np.flatnonzero(_any_feature(ratio > 1.0))
    cov, ratio, xi2_bar = posterior.take(rows, axis=-1), ratio[rows], xi2_bar[rows]
    available = np.tile(measures.sum(axis=0), (len(rows), 1))  # |{m in P : m -> k}|
    # Every SA before next_rank[e, k] in ranked[k] is chosen already, in episode e.
    next_rank = np.zeros((len(rows), len(ranked)), dtype=np.intp)
    live = np.ones(len(rows), dtype=bool)
    for i in range(max_sensors):
        measurable = available > 0
        live &= _any_feature(measurable)  # stop: no available SA measures any feature
        if not live.any():
            break
        if live.mean() < 0.75:  # drop the stopped episodes once a quarter have stopped
            posterior[..., rows] = cov
            rows, cov, ratio, xi2_bar = rows[live], cov[..., live], ratio[live], xi2_bar[live]
            available, measurable, next_rank = available[live], measurable[live], next_rank[live]
            live = live[live]
        k_star = _first_argmax(np.where(measurable, ratio, -np.inf))
        m_star, next_rank = _least_variance_available(ranked, k_star, next_rank, mask, rows, live)
        chosen = rows[live]
        mask[chosen, m_star[live]] = True
        order[chosen, i] = m_star[live]
        available -= measures[m_star] * live[:, None]
        # Stopped episodes not yet dropped fold in a padding SA (H = 0), which changes nothing.
        H_i = np.where(live, H_t.take(m_star, axis=-1), no_H)
        R_i = np.where(live, R_t.take(m_star, axis=-1), no_R)
        cov = ekf.joseph_step(None, cov, H_i, R_i, None)[1]
        ratio = np.diagonal(cov, axis1=0, axis2=1) / xi2_bar
        live &= _any_feature(ratio > 1.0)  # stop: every feature satisfied
    posterior[..., rows] = cov
    return Schedule(mask=mask, order=order, posterior=ekf.batch_first(posterior))
