"""Parameter tracking: an augmented-state EKF that estimates the plant's unknown physical
parameters from the readings (the paper's contribution (i), a DT "tracking dynamic changes of
the system parameters"). Arrays carry a batch axis B; P is the number of tracked parameters.

The state is augmented with the parameters, z = [s, theta] (K + P). Prediction::

    s_pr = f(s, a; theta),   theta_pr = theta,
    Sigma_pr = F Sigma F^T + blkdiag(Q, W),   F = [[F_s, F_theta], [0, I]],

with F_s = d f / d s (``plant.jacobian``), F_theta = d f / d theta (``plant.parameter_jacobian``),
both at (s, theta), Q the twin's process noise (C_u + model error) and W = diag(w) the
parameters' random walk per QI (0: constant parameters). The readings see the state only,
H = [H_m, 0], so the update is the EKF's (:mod:`reverb_twin.core.ekf`) on z::

    Sigma_pos = Joseph fold of Sigma_pr,   z_pos = z_pr + Sigma_pos H^T C_w^-1 (o - H s_pr),

after which theta_pos is projected onto the parameters' physical limits (a model outside them
is no plant). The state marginal, s and Sigma[:K, :K], is what the schedulers plan with and
what the twin shows; a parameter is learned through its covariance with the state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reverb_twin.core import ekf
from reverb_twin.core.plants import Plant, with_parameters
from reverb_twin.core.plants.base import state_dim
from reverb_twin.core.random_streams import symmetrize


@dataclass(frozen=True)
class JointBelief:
    """The augmented belief of a batch: state mean (B, K), parameter mean (B, P) and their joint
    covariance (B, K + P, K + P), the state first."""

    mean: np.ndarray
    parameters: np.ndarray
    cov: np.ndarray

    @property
    def state_cov(self) -> np.ndarray:
        """Sigma[:K, :K] (B, K, K), the state's marginal covariance."""
        k = self.mean.shape[1]
        return np.ascontiguousarray(self.cov[:, :k, :k])


@dataclass(frozen=True)
class ParameterTracking:
    """Which parameters are tracked (``names``), their belief's initial variance and random-walk
    variance per QI (P,) each, and their physical limits (P, 2)."""

    names: tuple[str, ...]
    initial_variance: np.ndarray
    walk_variance: np.ndarray
    limits: np.ndarray

    @classmethod
    def of(cls, plant: Plant, variance: dict[str, tuple[float, float]]) -> ParameterTracking:
        """From the config's twin.parameter_variance {name: (initial, walk)}, in its order."""
        names = tuple(variance)
        initial, walk = (np.array([variance[n][i] for n in names], dtype=float) for i in (0, 1))
        limits = np.array([plant.parameter_limits[n] for n in names], dtype=float).reshape(-1, 2)
        return cls(names, initial, walk, limits)

    def initial(self, plant: Plant, state_cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """An episode's start, for n episodes: the model's parameter values (n, P) and the joint
        covariance blkdiag(state_cov, diag(initial_variance)) (n, K + P, K + P)."""
        n, k = len(state_cov), state_cov.shape[1]
        values = np.array([getattr(plant, name) for name in self.names], dtype=float)
        cov = np.zeros((n, k + len(self.names), k + len(self.names)))
        cov[:, :k, :k] = state_cov
        cov[:, k:, k:] = np.diag(self.initial_variance)
        return np.tile(values, (n, 1)), cov

    def model(self, plant: Plant, parameters: np.ndarray) -> Plant:
        """The twin's plant with each episode's parameter estimate (B, P) in place."""
        return with_parameters(plant, dict(zip(self.names, parameters.T, strict=True)))

    def predict(self, belief: JointBelief, plant: Plant, action: np.ndarray) -> JointBelief:
        """The augmented prior (see the module): s_pr = f(s, a; theta), theta_pr = theta,
        Sigma_pr = F Sigma F^T + blkdiag(Q, W). ``plant`` is the twin's, with its Q."""
        model = self.model(plant, belief.parameters)
        k, p = state_dim(plant), len(self.names)
        F = np.zeros((len(belief.mean), k + p, k + p))
        F[:, :k, :k] = model.jacobian(belief.mean, action)
        F[:, :k, k:] = model.parameter_jacobian(belief.mean, action, self.names)
        F[:, k:, k:] = np.eye(p)
        noise = np.zeros((k + p, k + p))
        noise[:k, :k] = plant.process_noise_cov
        noise[k:, k:] = np.diag(self.walk_variance)
        cov = F @ belief.cov @ F.swapaxes(1, 2) + noise
        mean = model.step(belief.mean, action)
        return JointBelief(mean, belief.parameters.copy(), symmetrize(cov))

    def update(
        self,
        prior: JointBelief,
        H: np.ndarray,
        R: np.ndarray,
        z: np.ndarray,
        mask: np.ndarray,
        wrapped: np.ndarray | None = None,
    ) -> JointBelief:
        """The augmented posterior for readings z (B, M, D) of the SAs in ``mask`` (B, M), with
        the network's H (M, D, K) and C_w (M, D, D): the EKF update (Joseph fold, information-
        form mean) with H = [H_m, 0]; then theta is projected onto its limits. ``wrapped``
        (M, D) marks readings of an angle, whose innovations wrap."""
        k, p = prior.mean.shape[1], len(self.names)
        H_joint = np.concatenate([H, np.zeros((*H.shape[:2], p))], axis=2)
        cov = ekf.update_covariance(prior.cov, H_joint, R, mask)
        joint = np.concatenate([prior.mean, prior.parameters], axis=1)
        joint = ekf.update_mean(joint, cov, H_joint, R, z, mask, wrapped=wrapped)
        parameters = np.clip(joint[:, k:], self.limits[:, 0], self.limits[:, 1])
        return JointBelief(joint[:, :k], parameters, cov)
