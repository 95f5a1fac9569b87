"""Beliefs: how the DT turns this QI's scheduled readings into its belief (Stone Soup's
"updater" component). A scheme pairs a scheduler with one of these.

- :class:`KalmanBelief`, the EKF posterior (eq. pos_update, pos_variance): every filtering
  scheme, REVERB included.
- :class:`TrackingBelief`, the EKF posterior of the state augmented with the tracked physical
  parameters (:mod:`reverb_twin.core.tracking`): a filtering scheme under twin.tracked_parameters.
- :class:`OracleBelief`, the exact state with zero covariance: Perfect, whose DT is told the
  true state by a perfect sensor.
- :class:`LeastSquaresBelief`, this QI's readings alone with no filter: Traditional.

Angles (features marked periodic by the plant) are wrapped: in the innovation of an SA that
reads one angle, and in the belief mean.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from reverb_twin.core import ekf
from reverb_twin.core.plants.base import wrap_residual
from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.scheduling.base import Schedule
from reverb_twin.core.tracking import JointBelief, ParameterTracking


def angle_readings(network: SensorNetwork, angles: np.ndarray) -> np.ndarray:
    """Boolean (M, D): the readings that measure one angle with unit gain, whose innovations
    wrap to [-pi, pi). A reading that mixes an angle with other features does not wrap."""
    H = network.H
    on_angles = (H[..., angles] != 0).sum(axis=-1) == 1
    elsewhere = (H[..., ~angles] != 0).any(axis=-1)
    unit = np.isclose(np.abs(H[..., angles]).sum(axis=-1), 1.0)
    return on_angles & ~elsewhere & unit


@dataclass(frozen=True)
class Evidence:
    """What one QI gives a belief to update on, per episode (B rows)."""

    prior_mean: np.ndarray  # (B, K)
    prior_cov: np.ndarray  # (B, K, K)
    schedule: Schedule  # the scheduler's choice and the posterior covariance of it
    readings: np.ndarray  # (B, M, D), NaN where not scheduled
    exact_state: np.ndarray | None  # (B, K), from a perfect sensor: only the oracle asks
    joint_prior: JointBelief | None = None  # the augmented prior, under parameter tracking


class Belief(Protocol):
    """A DT belief rule."""

    shows_uncertainty: ClassVar[bool]
    """Whether the agent sees the belief's uncertainty (a filter's variance means something)."""
    starts_exact: ClassVar[bool]
    """Whether the belief starts at the exact initial state (the oracle)."""

    def check(self, network: SensorNetwork) -> None:
        """Refuse a network this belief cannot work with (ValueError)."""
        ...

    def update(self, evidence: Evidence) -> tuple[np.ndarray, np.ndarray]:
        """The posterior mean (B, K) and covariance (B, K, K)."""
        ...


class KalmanBelief:
    """The EKF posterior. The scheduler has already computed the posterior covariance of its
    selection (Algorithm 1 does so while choosing); the mean comes from the information-form
    gain, so the readings are folded once (:func:`reverb_twin.core.ekf.update_mean`)."""

    shows_uncertainty: ClassVar[bool] = True
    starts_exact: ClassVar[bool] = False

    def __init__(self, network: SensorNetwork, angles: np.ndarray) -> None:
        self.network, self.angles = network, angles
        self.wrapped = angle_readings(network, angles) if angles.any() else None

    def check(self, network: SensorNetwork) -> None:
        """Any network suits the EKF; nothing to refuse."""
        return None

    def update(self, evidence: Evidence) -> tuple[np.ndarray, np.ndarray]:
        """The EKF update (eq. pos_update, pos_variance): (mean (B, K), covariance (B, K, K))."""
        net, cov = self.network, evidence.schedule.posterior
        mean = ekf.update_mean(
            evidence.prior_mean,
            cov,
            net.H,
            net.noise_cov,
            evidence.readings,
            evidence.schedule.mask,
            net.weight,
            wrapped=self.wrapped,
        )
        return wrap_residual(mean, self.angles), cov


class TrackingBelief(KalmanBelief):
    """The augmented-state EKF posterior of state and tracked parameters (the equations are
    :mod:`reverb_twin.core.tracking`'s). The schedulers planned with the prior's state marginal;
    readings see the state only, so the joint posterior's state block is the posterior
    covariance the scheduler computed, up to rounding. The twin keeps the joint belief."""

    def __init__(
        self, network: SensorNetwork, angles: np.ndarray, tracking: ParameterTracking
    ) -> None:
        super().__init__(network, angles)
        self.tracking = tracking

    def update_joint(self, evidence: Evidence) -> JointBelief:
        """The joint posterior, from ``evidence.joint_prior``; angles of the state wrapped."""
        if evidence.joint_prior is None:
            raise ValueError("a tracking belief needs the joint prior (Evidence.joint_prior)")
        net = self.network
        post = self.tracking.update(
            evidence.joint_prior,
            net.H,
            net.noise_cov,
            evidence.readings,
            evidence.schedule.mask,
            wrapped=self.wrapped,
        )
        return JointBelief(wrap_residual(post.mean, self.angles), post.parameters, post.cov)

    def update(self, evidence: Evidence) -> tuple[np.ndarray, np.ndarray]:
        """The state's marginal of :meth:`update_joint`."""
        post = self.update_joint(evidence)
        return post.mean, post.state_cov


class OracleBelief:
    """Perfect's DT: the exact state, with zero covariance (power 0: nothing is transmitted)."""

    shows_uncertainty: ClassVar[bool] = False
    starts_exact: ClassVar[bool] = True

    def __init__(self, network: SensorNetwork, angles: np.ndarray) -> None:
        del network, angles  # the exact state needs neither

    def check(self, network: SensorNetwork) -> None:
        """Any network suits the oracle; nothing to refuse."""
        return None

    def update(self, evidence: Evidence) -> tuple[np.ndarray, np.ndarray]:
        """The true state with zero covariance: (mean (B, K), covariance (B, K, K))."""
        exact = np.array(evidence.exact_state, dtype=np.float64)
        return exact, np.zeros_like(evidence.prior_cov)


class LeastSquaresBelief:
    """Traditional's filter-free belief: the weighted least-squares estimate from this QI's
    readings alone, (sum H^T R^-1 H)^-1 sum H^T R^-1 o, with that inverse as its covariance."""

    shows_uncertainty: ClassVar[bool] = False
    starts_exact: ClassVar[bool] = False

    def __init__(self, network: SensorNetwork, angles: np.ndarray) -> None:
        self.network, self.angles = network, angles
        self.weight = np.linalg.solve(network.noise_cov, network.H).swapaxes(1, 2)  # H^T R^-1

    def check(self, network: SensorNetwork) -> None:
        """Refuse a network in which some feature is measured by no SA."""
        if not network.measures.any(axis=0).all():
            raise ValueError("a least-squares belief needs every feature measured by some SA")

    def update(self, evidence: Evidence) -> tuple[np.ndarray, np.ndarray]:
        """The weighted least-squares estimate of the readings alone, no prior: (mean (B, K),
        covariance (B, K, K)).
        """
        mask = evidence.schedule.mask.astype(float)
        info = np.einsum("bm,mkl->bkl", mask, self.network.information)
        readings = np.nan_to_num(evidence.readings)
        vector = np.einsum("bm,mkd,bmd->bk", mask, self.weight, readings)
        cov = np.linalg.inv(info)
        mean = (cov @ vector[..., None])[..., 0]
        return wrap_residual(mean, self.angles), cov
