"""The `energy` scheme's scheduler: the paper's alpha-weighted objective, eq. scheduling_problema.

Algorithm 1 meets the requirement with the least-noisy SAs, whatever their power. This scheduler
minimizes the paper's weighted objective instead,

    f(Q) = (1 - alpha) sum_k max([Psi(Q)]_kk / xi_bar_k^2 - 1, 0) + alpha sum_{m in Q} p_m / p_ref,

with Psi(Q) the posterior of eq. pos_variance, p_m the Lemma 1 power of SA m and alpha the
config's ``twin.energy_weight`` (not the path-loss exponent). How it reads the equation:

- The paper's power sum runs over "m in P(n)"; we read it as the scheduled set Q, the SAs that
  transmit (P is the set still available in Algorithm 1, whose power nobody spends).
- Watts and a relative variance excess are not on one scale, so the power is divided by p_ref,
  the mean Lemma 1 power of the SAs the scheduler may choose: alpha then weighs two quantities of
  order one, and it keeps its meaning when the path loss scales every power alike.
- The problem is a knapsack (the paper says so); it is solved greedily. Each step adds the
  available SA that lowers f most (ties to the lower index), and it stops when no SA lowers f or
  ``|Q| = C``. f therefore falls at every step. alpha = 0 adds SAs while the excess falls, i.e.
  until the requirement is met or nothing helps; alpha = 1 schedules nobody.
"""

from __future__ import annotations

import numpy as np

from reverb_twin.core import ekf
from reverb_twin.core.config.schema import DEFAULT_ENERGY_WEIGHT
from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.scheduling.base import Schedule, check_inputs


def excess(variance: np.ndarray, xi2_bar: np.ndarray) -> np.ndarray:
    """sum_k max(variance_k / xi_bar_k^2 - 1, 0) over the last axis: f's accuracy term."""
    return np.sum(np.maximum(variance / xi2_bar - 1.0, 0.0), axis=-1)


def variances_with_each(cov: np.ndarray, network: SensorNetwork) -> np.ndarray:
    """(B, M, K): diag of the posterior of ``cov`` (B, K, K) with each SA m alone folded in,
    diag(Psi - Psi H_m^T (H_m Psi H_m^T + C_w_m)^-1 H_m Psi)."""
    H, R = network.H, network.noise_cov  # (M, D, K), (M, D, D)
    PH = np.einsum("bkl,mdl->bmkd", cov, H)  # Psi H_m^T
    S = np.einsum("mdk,bmke->bmde", H, PH) + R  # H_m Psi H_m^T + C_w_m
    if S.shape[-1] == 1:  # scalar readings: S^-1 is a division (solve costs 10x more)
        gain = PH.swapaxes(-1, -2) / S  # (B, M, D, K): S^-1 H_m Psi
    else:
        gain = np.linalg.solve(S, PH.swapaxes(-1, -2))
    reduction = np.einsum("bmkd,bmdk->bmk", PH, gain)
    return np.diagonal(cov, axis1=1, axis2=2)[:, None, :] - reduction


def energy_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
    weight: float = DEFAULT_ENERGY_WEIGHT,
) -> Schedule:
    """The greedy minimizer of f (module docstring) with alpha = ``weight`` in [0, 1], for a
    batch of episodes. ``network.power_w`` holds the SAs' Lemma 1 powers; ``rng`` is unused."""
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"weight (alpha, twin.energy_weight) = {weight!r}: allowed [0, 1]")
    if network.power_w is None:
        raise ValueError(
            "energy_schedule needs each SA's Lemma 1 power in network.power_w (a config's "
            "network and the twin's have it; SensorNetwork.with_power sets it)"
        )
    b, m = len(prior_cov), network.n_sensors
    cost = weight * network.power_w / network.power_w.mean()  # alpha p_m / p_ref
    H_t, R_t = ekf.batch_last(network.H), ekf.batch_last(network.noise_cov)
    mask = np.zeros((b, m), dtype=bool)
    order = np.full((b, max_sensors), -1, dtype=np.int64)
    posterior = prior_cov.copy()
    rows = np.arange(b)  # the episodes still choosing
    for i in range(min(max_sensors, m)):
        cov, rows_xi2_bar = posterior[rows], xi2_bar[rows]
        now = excess(np.diagonal(cov, axis1=1, axis2=2), rows_xi2_bar)
        after = excess(variances_with_each(cov, network), rows_xi2_bar[:, None])
        gain = np.where(mask[rows], -np.inf, (1.0 - weight) * (now[:, None] - after) - cost)
        best = np.argmax(gain, axis=1)  # ties to the lower index
        go = gain[np.arange(len(rows)), best] > 0.0
        rows, best = rows[go], best[go]
        if not len(rows):
            break
        mask[rows, best] = True
        order[rows, i] = best
        step = ekf.joseph_step(
            None, ekf.batch_last(posterior[rows]), H_t.take(best, -1), R_t.take(best, -1), None
        )[1]
        posterior[rows] = ekf.batch_first(step)
    return Schedule(mask=mask, order=order, posterior=posterior)
