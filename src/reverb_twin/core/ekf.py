"""The batched extended Kalman filter of the twin (paper Sec. IV-B). Arrays carry a batch axis B.

Prediction (eq. prior_error, mu_prior)::

    s_pr = f(s_{t-1}) + B a_{t-1},        Psi_pr = P Psi_{t-1} P^T + C_u,   P = J_f(s_{t-1}).

Update with the scheduled set Q (eq. H_compute, Cw_compute, pos_variance, pos_update)::

    H_t = [H_m; m in Q],  C_w = blkdiag(C_w_m; m in Q),
    K_t = Psi_pr H_t^T (C_w + H_t Psi_pr H_t^T)^{-1},
    s_pos = s_pr + K_t (o_t - H_t s_pr),
    Psi_pos = (I - K_t H_t) Psi_pr (I - K_t H_t)^T + K_t C_w K_t^T    (Joseph form).

The Joseph form equals eq. pos_variance in exact arithmetic and stays symmetric PSD in floating
point. An episode with nobody scheduled keeps its prior. Since C_w is block-diagonal, the SAs of
Q are folded in one at a time, which is the same update (the sequential form of the Kalman filter).
"""

from __future__ import annotations

import numpy as np

from reverb_twin.core.config.checks import (
    check_all_finite,
    check_batch,
    check_covariances,
    check_shape,
)
from reverb_twin.core.plants import Plant
from reverb_twin.core.plants.base import action_dim, state_dim, wrap_residual
from reverb_twin.core.random_streams import symmetrize
from reverb_twin.core.row_products import row_matmul


def predict(
    mean: np.ndarray, cov: np.ndarray, plant: Plant, action: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """EKF prior (eq. mu_prior, prior_error): (B, K) mean and (B, K, K) covariance, after the
    plant's ``action`` (B, A) ((B,) for one action component). A ValueError names a belief or
    action of the wrong shape, an empty batch, a non-finite value or a covariance that is not
    symmetric PSD."""
    k, a = state_dim(plant), action_dim(plant)
    mean = check_batch("mean", mean, (k,), f"(B, K) = (B, {k})")
    b = len(mean)
    cov = check_covariances("cov", check_shape(cov, "cov", (b, k, k), "(B, K, K)"))
    shape, symbols = ((b,), "(B,)") if a == 1 and np.ndim(action) == 1 else ((b, a), "(B, A)")
    action = check_all_finite("action", check_shape(action, "action", shape, symbols))
    jac = batch_last(plant.jacobian(mean, action))
    # Batch last (see below): numpy's matmul over B tiny matrices is several times slower.
    prior_cov = _mm(_mm(jac, batch_last(cov)), _t(jac)) + plant.process_noise_cov[..., None]
    return plant.step(mean, action), symmetrize(batch_first(prior_cov))


# The kernels below hold the batch on the LAST axis: a covariance is (K, K, B). For the tiny
# matrices of a twin, numpy's matmul loops over the batch one small matrix at a time; contracting
# over the small axis instead makes every term one vector operation over the whole batch
# (3-5x faster at B = 1000, benchmarks/bench_twin.py). Public functions take and return (B, ...).
def batch_last(array: np.ndarray) -> np.ndarray:
    """(B, ...) -> (..., B), contiguous."""
    return np.ascontiguousarray(np.moveaxis(array, 0, -1))


def batch_first(array: np.ndarray) -> np.ndarray:
    """(..., B) -> (B, ...), contiguous."""
    return np.ascontiguousarray(np.moveaxis(array, -1, 0))


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batch-last matrix product: (I, L, B) x (L, J, B) -> (I, J, B)."""
    out = a[:, 0, None] * b[None, 0]
    for j in range(1, a.shape[1]):
        out = out + a[:, j, None] * b[None, j]
    return out


def _t(a: np.ndarray) -> np.ndarray:
    """Batch-last transpose."""
    return a.swapaxes(0, 1)


def joseph_step(
    mean: np.ndarray | None, cov: np.ndarray, H: np.ndarray, R: np.ndarray, z: np.ndarray | None
) -> tuple[np.ndarray | None, np.ndarray]:
    """Fold one reading per episode into the belief, batch last: mean (K, B), cov (K, K, B),
    H (D, K, B), R (D, D, B), z (D, B). Joseph form of eq. pos_variance, eq. pos_update.

    A padding entry with H = 0 leaves mean and covariance exactly as they were (zero gain).
    """
    HP = _mm(H, cov)
    S = _mm(HP, _t(H)) + R
    if S.shape[0] == 1:  # K = P H^T S^{-1}; for D = 1 the inverse is a division
        gain = _t(HP / S)
    else:
        gain = _t(
            np.moveaxis(np.linalg.solve(np.moveaxis(S, -1, 0), np.moveaxis(HP, -1, 0)), 0, -1)
        )
    I_KH = np.eye(cov.shape[0])[..., None] - _mm(gain, H)
    post = _mm(_mm(I_KH, cov), _t(I_KH)) + _mm(_mm(gain, R), _t(gain))
    if mean is not None:
        innovation = z - _mm(H, mean[:, None])[:, 0]
        mean = mean + _mm(gain, innovation[:, None])[:, 0]
    return mean, 0.5 * (post + _t(post))


def _fold_selected(
    mean: np.ndarray | None,
    cov: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    z: np.ndarray | None,
    mask: np.ndarray,
):
    """Fold in each episode's scheduled SAs one at a time, in index order.

    Because C_w is block-diagonal (eq. Cw_compute), this sequential form gives the same posterior
    as one update with the stacked H_t and C_w, without solving a (|Q| D)-sized system.
    Episodes with fewer SAs than the largest |Q| are padded with H = 0, R = I (no-op steps).
    """
    mask = np.asarray(mask, dtype=bool)
    n = int(mask.sum(axis=1).max(initial=0))
    index = np.argsort(~mask, axis=1, kind="stable")[:, :n]  # scheduled first, in index order
    valid = np.take_along_axis(mask, index, axis=1)
    rows = np.arange(len(mask))
    H_t, R_t = batch_last(H), batch_last(R)  # (D, K, M), (D, D, M)
    eye = np.eye(H.shape[1])[..., None]
    mean = None if mean is None else batch_last(mean)
    cov = batch_last(cov)
    for j in range(n):
        ok, m = valid[:, j], index[:, j]
        # take() keeps the batch-last layout contiguous, which [..., m] does not.
        H_j, R_j = H_t.take(m, axis=-1), R_t.take(m, axis=-1)
        z_j = None if z is None else z[rows, m].T
        if not ok.all():  # padding where an episode has fewer SAs
            H_j, R_j = np.where(ok, H_j, 0.0), np.where(ok, R_j, eye)
            z_j = None if z is None else np.where(ok, z_j, 0.0)
        mean, cov = joseph_step(mean, cov, H_j, R_j, z_j)
    return (None if mean is None else batch_first(mean)), batch_first(cov)


def _network(H: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The SA network's H (M, D, K), finite, and R (M, D, D), symmetric PSD, or a ValueError."""
    if np.ndim(H) != 3:
        raise ValueError(f"H must have shape (M, D, K), got {np.shape(H)}")
    m, d, k = np.shape(H)
    H = check_all_finite("H", check_shape(H, "H", (m, d, k), "(M, D, K)"))
    return H, check_covariances("R", check_shape(R, "R", (m, d, d), "(M, D, D)"))


def _mask(mask: np.ndarray, b: int, m: int) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.dtype != bool or mask.shape != (b, m):
        raise ValueError(f"mask must be booleans of shape (B, M) = {(b, m)}, got {mask.shape}")
    return mask


def _readings(z: np.ndarray, mask: np.ndarray, d: int) -> np.ndarray:
    """z (B, M, D), finite where ``mask`` (B, M) schedules an SA."""
    z = check_shape(z, "z", (*mask.shape, d), "(B, M, D)")
    if (mask & ~np.isfinite(z).all(axis=2)).any():  # no gather: one pass over (B, M, D)
        raise ValueError("z must be finite where mask schedules an SA: it holds NaN or infinity")
    return z


def _belief(
    mean: np.ndarray, cov: np.ndarray, k: int, cov_name: str = "cov"
) -> tuple[np.ndarray, np.ndarray]:
    """A finite mean (B, K), B >= 1, and a symmetric PSD covariance (B, K, K)."""
    mean = check_batch("mean", mean, (k,), f"(B, K) = (B, {k})")
    cov = check_shape(cov, cov_name, (len(mean), k, k), "(B, K, K)")
    return mean, check_covariances(cov_name, cov)


def update(
    mean: np.ndarray, cov: np.ndarray, H: np.ndarray, R: np.ndarray, z: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """EKF posterior (eq. pos_update, Joseph form of eq. pos_variance) for any subset per episode.

    mean (B, K), cov (B, K, K); H (M, D, K) and R (M, D, D) of the SA network; readings z
    (B, M, D) (unscheduled entries are ignored, NaN allowed); mask (B, M) of the scheduled SAs.
    A ValueError names an argument of the wrong shape, an empty batch, a non-finite value, or a
    covariance (cov, R) that is not symmetric PSD.
    """
    H, R = _network(H, R)
    m, d, k = H.shape
    mean, cov = _belief(mean, cov, k)
    mask = _mask(mask, len(mean), m)
    return _fold_selected(mean, cov, H, R, _readings(z, mask, d), mask)


def update_covariance(
    cov: np.ndarray, H: np.ndarray, R: np.ndarray, mask: np.ndarray
) -> np.ndarray:
    """The posterior covariance alone (eq. pos_variance), which a scheduler needs to plan.
    A ValueError names an argument as :func:`update` does."""
    H, R = _network(H, R)
    m, _, k = H.shape
    cov = check_covariances("cov", check_batch("cov", cov, (k, k), f"(B, K, K) = (B, {k}, {k})"))
    return _fold_selected(None, cov, H, R, None, _mask(mask, len(cov), m))[1]


def update_mean(
    mean: np.ndarray,
    posterior_cov: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    z: np.ndarray,
    mask: np.ndarray,
    weight: np.ndarray | None = None,
    wrapped: np.ndarray | None = None,
) -> np.ndarray:
    """The posterior mean (eq. pos_update) when the posterior covariance is already known.

    The Kalman gain is K_t = Psi_pos H_t^T C_w^{-1} (information form), and since C_w is
    block-diagonal, K_t (o_t - H_t s_pr) = Psi_pos sum_{m in Q} H_m^T C_w_m^{-1} (o_m - H_m s_pr).
    The twin uses this with the posterior that the scheduler computed while choosing, so the
    covariance is not folded a second time. ``weight`` is H_m^T C_w_m^{-1} (M, K, D) if cached.
    ``wrapped`` (M, D) marks the readings of an angle, whose innovations wrap to [-pi, pi).
    A ValueError names an argument as :func:`update` does.
    """
    H, R = _network(H, R)
    m, d, k = H.shape
    mean, posterior_cov = _belief(mean, posterior_cov, k, "posterior_cov")
    mask = _mask(mask, len(mean), m)
    z = _readings(z, mask, d)
    if weight is None:
        weight = np.linalg.solve(R, H).swapaxes(1, 2)
    weight = check_all_finite("weight", check_shape(weight, "weight", (m, k, d), "(M, K, D)"))
    # The M readings of D values side by side: (B, M D) innovations against (M D, K) matrices.
    innovation = z.reshape(len(z), m * d) - row_matmul(mean, H.reshape(m * d, k).T)
    if wrapped is not None:
        if np.shape(wrapped) != (m, d):
            raise ValueError(f"wrapped must have shape (M, D) = {(m, d)}, got {np.shape(wrapped)}")
        innovation = wrap_residual(innovation, np.asarray(wrapped).reshape(m * d))
    innovation = np.where(np.repeat(mask, d, axis=1), innovation, 0.0)
    info = row_matmul(innovation, weight.swapaxes(1, 2).reshape(m * d, k))
    return mean + (posterior_cov @ info[:, :, None])[:, :, 0]
