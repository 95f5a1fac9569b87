"""What every scheduler returns and checks: the :class:`Schedule` of a QI, the requirement test."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from reverb_twin.core import ekf
from reverb_twin.core.config.checks import check_covariances
from reverb_twin.core.radio.sensors import SensorNetwork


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
        """The posterior covariance (B, K, K) of the scheduled SAs (eq. pos_variance), cached."""
        if self._posterior is None:
            net = self._network
            self._posterior = ekf.update_covariance(
                self._prior_cov, net.H, net.noise_cov, self.mask
            )
        return self._posterior

    @property
    def has_posterior(self) -> bool:
        """Whether the posterior is given, or can be computed (prior_cov and network known)."""
        return self._posterior is not None or not (self._prior_cov is None or self._network is None)

    @property
    def given_posterior(self) -> np.ndarray | None:
        """The posterior the scheduler gave, None where it is left to the EKF (the twin checks
        the scheduler's own)."""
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
    """Raise ValueError for inputs a scheduler cannot take, naming the argument: shapes, an
    empty batch, a prior that is not finite, symmetric PSD, a requirement not in (0, inf)."""
    if np.ndim(xi2_bar) != 2 or not len(xi2_bar):
        raise ValueError(f"xi2_bar must have shape (B, K) with B >= 1, got {np.shape(xi2_bar)}")
    b, k = xi2_bar.shape
    if np.shape(prior_cov) != (b, k, k):
        raise ValueError(f"prior_cov must have shape {(b, k, k)}, got {np.shape(prior_cov)}")
    check_covariances("prior_cov", np.asarray(prior_cov, dtype=np.float64))
    if network.state_dim != k:
        raise ValueError(f"the network measures K = {network.state_dim} features, not {k}")
    if (
        isinstance(max_sensors, bool)
        or not isinstance(max_sensors, int | np.integer)
        or max_sensors < 1
    ):
        raise ValueError(f"max_sensors (C) = {max_sensors!r} is out of range: allowed [1, inf)")
    if not np.all((xi2_bar > 0) & (xi2_bar < np.inf)):
        raise ValueError("xi2_bar must be positive finite variances: allowed (0, inf)")
