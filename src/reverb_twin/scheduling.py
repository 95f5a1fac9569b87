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


Scheduler = Callable[..., Schedule]


def _check_inputs(
    prior_cov: np.ndarray, network: SensorNetwork, xi2_bar: np.ndarray, max_sensors: int
) -> None:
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
    _check_inputs(prior_cov, network, xi2_bar, max_sensors)
    b, m = len(prior_cov), network.n_sensors
    k = network.state_dim
    measures = network.measures  # (M, K)
    # Per feature, the SAs that measure it by error variance, flat: feature k's list starts at
    # k * (M + 1), padded so that a stopped episode's pointer never runs off the end.
    stride = m + 1
    preference = np.pad(network.feature_preference, ((0, 0), (0, 1)), constant_values=-1).ravel()
    first = np.arange(k) * stride
    end = first + measures.sum(axis=0)  # one past feature k's last SA
    # When an SA measures several features, it may already be chosen when another reaches it;
    # otherwise feature k still has an available SA exactly while its pointer is before the end.
    shared = bool(np.any(measures.sum(axis=1) > 1))
    H_t, R_t = ekf.batch_last(network.H), ekf.batch_last(network.noise_cov)
    eye = np.eye(network.H.shape[1])[..., None]
    # (K, K, B), the ekf kernels hold the batch last; a copy, as it is written into below.
    posterior = np.moveaxis(prior_cov, 0, -1).copy()
    # One spare row at the end takes the writes of the episodes that have stopped.
    mask_rows = np.zeros((b + 1, m), dtype=bool)
    order_rows = np.full((b + 1, max_sensors), -1, dtype=np.int64)
    mask, order = mask_rows[:b], order_rows[:b]
    flat_mask, flat_order = mask_rows.reshape(-1), order_rows.reshape(-1)
    ratio = np.diagonal(prior_cov, axis1=1, axis2=2) / xi2_bar
    # Only the episodes still choosing are carried through the loop: once a quarter of them
    # have stopped, the rest are compacted, so a QI costs what its busiest episodes need. The
    # stopped ones left in between fold in a padding SA (H = 0), which leaves them unchanged.
    rows = np.flatnonzero(_any_feature(ratio > 1.0))
    # take() along the last axis keeps the batch-last arrays contiguous; [..., rows] does not.
    cov, xi2, ratio = posterior.take(rows, axis=-1), xi2_bar[rows], ratio[rows]
    n = len(rows)
    pointer = np.tile(first, (n, 1))  # (n, K): each feature's next SA, into preference
    available = np.tile(measures.sum(axis=0), (n, 1)) if shared else None  # |{m in P: m -> k}|
    live = np.ones(n, dtype=bool)
    base, at_mask, at_order = np.arange(0, n * k, k), rows * m, rows * max_sensors
    for i in range(max_sensors):
        measurable = available > 0 if shared else pointer < end  # (n, K)
        live &= _any_feature(measurable)
        n_live = int(np.count_nonzero(live))
        if n_live == 0:
            break
        if n_live < 0.75 * n:
            posterior[..., rows] = cov
            kept = np.flatnonzero(live)
            rows, cov, xi2, ratio = rows[kept], cov.take(kept, axis=-1), xi2[kept], ratio[kept]
            pointer, measurable = pointer[kept], measurable[kept]
            available = available[kept] if shared else None
            n, live = n_live, np.ones(n_live, dtype=bool)
            base, at_mask, at_order = np.arange(0, n * k, k), rows * m, rows * max_sensors
        k_star = _first_argmax(np.where(measurable, ratio, -np.inf))
        pick = base + k_star  # flat index into pointer
        flat_pointer = pointer.reshape(-1)
        m_star = preference[flat_pointer[pick]]
        if shared:
            taken = flat_mask[at_mask + m_star] & live  # chosen already, for another feature
            while taken.any():
                flat_pointer[pick[taken]] += 1
                m_star = np.where(taken, preference[flat_pointer[pick]], m_star)
                taken = flat_mask[at_mask + m_star] & live
            available -= measures[m_star]  # a stopped episode's counts no longer matter
        H_i, R_i = H_t.take(m_star, axis=-1), R_t.take(m_star, axis=-1)
        if n_live == n:
            flat_pointer[pick] += 1
            flat_mask[at_mask + m_star] = True
            flat_order[at_order + i] = m_star
        else:  # the stopped episodes write to the spare row and fold in H = 0
            flat_pointer[pick] += live
            flat_mask[np.where(live, at_mask + m_star, b * m)] = True
            flat_order[np.where(live, at_order + i, b * max_sensors)] = m_star
            H_i, R_i = np.where(live, H_i, 0.0), np.where(live, R_i, eye)
        cov = ekf.joseph_step(None, cov, H_i, R_i, None)[1]
        ratio = np.diagonal(cov, axis1=0, axis2=1) / xi2
        live &= _any_feature(ratio > 1.0)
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
    _check_inputs(prior_cov, network, xi2_bar, max_sensors)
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
    _check_inputs(prior_cov, network, xi2_bar, max_sensors)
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
    _check_inputs(prior_cov, network, xi2_bar, max_sensors)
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
    _check_inputs(prior_cov, network, xi2_bar, max_sensors)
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
    _check_inputs(prior_cov, network, xi2_bar, max_sensors)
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


SCHEDULERS: dict[str, Scheduler] = {
    "reverb": voi_schedule,
    "cost": cost_schedule,
    "error": error_schedule,
    "traditional": traditional_schedule,
    "perfect": perfect_schedule,
    "all": all_schedule,
}
"""Every scheduler by scheme name."""


def get_scheduler(name: str) -> Scheduler:
    """Look a scheduler up by name, with a clear error for an unknown one."""
    if name not in SCHEDULERS:
        raise ValueError(f"scheduler {name!r} is unknown: allowed {sorted(SCHEDULERS)}")
    return SCHEDULERS[name]
