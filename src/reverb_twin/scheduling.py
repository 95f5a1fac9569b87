"""Sensor schedulers: Algorithm 1 (VoI scheduling) and the paper's baselines (Sec. IV-B, V).

Every scheduler has one signature. Given the prior covariance Psi_pr (B, K, K), the SA network,
the requirement xi_bar^2 (B, K) of eq. glob_qos and the capacity C, it returns a
:class:`Schedule`: the selection mask (B, M), the order of choice (B, C) padded with -1, and the
posterior covariance (B, K, K) that the selection yields. Schedulers plan with covariances only:
they never see a reading, so they stay apart from the filter and from the reward that scores them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from reverb_twin import ekf
from reverb_twin.gaussian import uniform
from reverb_twin.sensors import SensorNetwork


class Schedule:
    """Which SAs report in each episode (mask, B x M), in which order they were chosen (order,
    B x C, -1 padded), and the posterior covariance that selection yields (posterior, B x K x K).

    A scheduler that did not need the posterior to choose leaves it to be computed on first use,
    so the twin, which runs the full EKF update anyway, does not pay for it twice.
    """

    def __init__(
        self,
        mask: np.ndarray,
        order: np.ndarray,
        posterior: np.ndarray | None = None,
        prior_cov: np.ndarray | None = None,
        network: SensorNetwork | None = None,
    ) -> None:
        self.mask, self.order = mask, order
        self._posterior, self._prior_cov, self._network = posterior, prior_cov, network

    @property
    def posterior(self) -> np.ndarray:
        if self._posterior is None:
            net = self._network
            self._posterior = ekf.update_covariance(
                self._prior_cov, net.H, net.noise_cov, self.mask
            )
        return self._posterior

    def embedded(self, index: np.ndarray, network: SensorNetwork, max_sensors: int) -> Schedule:
        """This schedule, chosen among the SAs ``index`` of ``network`` only, in that network's
        SA indices: mask (B, M), order (B, max_sensors) -1 padded, the same posterior."""
        mask = np.zeros((len(self.mask), network.n_sensors), dtype=bool)
        mask[:, index] = self.mask
        order = np.full((len(self.mask), max_sensors), -1, dtype=np.int64)
        chosen = self.order[:, :max_sensors]
        order[:, : chosen.shape[1]] = np.where(chosen >= 0, index[chosen], -1)
        return Schedule(mask, order, self._posterior, self._prior_cov, network)


Scheduler = Callable[..., Schedule]


def meets_requirement(cov: np.ndarray, xi2_bar: np.ndarray) -> np.ndarray:
    """(B,) bool: [Psi]_kk <= xi_bar_k^2 for every feature k (eq. glob_qos), for covariances
    (B, K, K) and requirements (B, K)."""
    return np.all(np.diagonal(cov, axis1=1, axis2=2) <= xi2_bar, axis=1)


def check_inputs(
    prior_cov: np.ndarray, network: SensorNetwork, xi2_bar: np.ndarray, max_sensors: int
) -> None:
    """Raise ValueError for inputs a scheduler cannot take, naming the argument."""
    b, k = xi2_bar.shape
    if prior_cov.shape != (b, k, k):
        raise ValueError(f"prior_cov must have shape {(b, k, k)}, got {prior_cov.shape}")
    if network.state_dim != k:
        raise ValueError(f"the network measures K = {network.state_dim} features, not {k}")
    if (
        isinstance(max_sensors, bool)
        or not isinstance(max_sensors, int | np.integer)
        or max_sensors < 1
    ):
        raise ValueError(f"max_sensors (C) = {max_sensors!r} is out of range: allowed [1, inf)")
    if not np.all(xi2_bar > 0):
        raise ValueError("xi2_bar must be positive variances: allowed (0, inf)")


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


def voi_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
) -> Schedule:
    """Algorithm 1, read literally (DESIGN.md), for a batch of episodes.

    If diag(Psi_pr) <= xi_bar^2 for every feature, nobody is scheduled. Otherwise, repeat:
    among the features that some available SA measures, take k* = argmax_k [Psi]_kk / xi_bar_k^2
    over the current posterior (eq. finding_state); among the available SAs measuring k*, take the
    one with the least error variance for k* (ties to the lower index); add it to Q, remove it
    from P (eq. update_set) and recompute the posterior (eq. pos_variance). Stop when |Q| = C,
    every feature is satisfied, or no available SA measures any feature (eq. checking3_conditions).
    ``rng`` is unused: the algorithm is deterministic.
    """
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    b, m = len(prior_cov), network.n_sensors
    measures = network.measures.astype(np.int64)  # (M, K)
    variance_by_feature = network.feature_variance.T  # (K, M); inf where SA m misses feature k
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
    cov, ratio, xi2 = posterior.take(rows, axis=-1), ratio[rows], xi2_bar[rows]
    available = np.tile(measures.sum(axis=0), (len(rows), 1))  # |{m in P : m -> k}|
    live = np.ones(len(rows), dtype=bool)
    for i in range(max_sensors):
        measurable = available > 0
        live &= _any_feature(measurable)  # stop: no available SA measures any feature
        if not live.any():
            break
        if live.mean() < 0.75:  # drop the stopped episodes once a quarter have stopped
            posterior[..., rows] = cov
            rows, cov, ratio, xi2 = rows[live], cov[..., live], ratio[live], xi2[live]
            available, measurable, live = available[live], measurable[live], live[live]
        k_star = _first_argmax(np.where(measurable, ratio, -np.inf))
        score = np.where(mask[rows], np.inf, variance_by_feature[k_star])
        m_star = np.argmin(score, axis=1)  # least error variance for k*, ties to lower index
        chosen = rows[live]
        mask[chosen, m_star[live]] = True
        order[chosen, i] = m_star[live]
        available -= measures[m_star] * live[:, None]
        # Stopped episodes not yet dropped fold in a padding SA (H = 0), which changes nothing.
        H_i = np.where(live, H_t.take(m_star, axis=-1), no_H)
        R_i = np.where(live, R_t.take(m_star, axis=-1), no_R)
        cov = ekf.joseph_step(None, cov, H_i, R_i, None)[1]
        ratio = np.diagonal(cov, axis1=0, axis2=1) / xi2
        live &= _any_feature(ratio > 1.0)  # stop: every feature satisfied
    posterior[..., rows] = cov
    return Schedule(mask=mask, order=order, posterior=ekf.batch_first(posterior))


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
    """Cost-based greedy: the C SAs nearest the AP, every QI (|Q| = C)."""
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
    requirement of the feature they measure, min_k var_mk / xi_bar_k^2, every QI (|Q| = C).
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
    C features when K > C). DESIGN.md reads the paper's 'one SA' / '2 SAs per QI' this way.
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
