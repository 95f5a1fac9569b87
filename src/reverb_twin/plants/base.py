"""The plant protocol: what the twin needs to know about a physical process.

The paper writes the process as s_t = f(s_{t-1}) + B a_{t-1} + u_t, u_t ~ N(0, C_u)
(eq. dynamic_model). A plant supplies the deterministic part, its Jacobian for the EKF, the state
bounds and the goal test; the process noise is added by :func:`noisy_step`.
"""

from __future__ import annotations

from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from reverb_twin.gaussian import RandomSource, psd_factor, standard_normal


@runtime_checkable
class Plant(Protocol):
    """A batched, deterministic plant model. Arrays carry a leading batch axis B."""

    state_dim: ClassVar[int]
    feature_names: ClassVar[tuple[str, ...]]
    process_noise_cov: np.ndarray
    """C_u (K, K), the covariance of the additive process noise u_t."""

    def step(self, state: np.ndarray, force: np.ndarray) -> np.ndarray:
        """f(s) + B a: next state (B, K) from state (B, K) and force (B,)."""
        ...

    def jacobian(self, state: np.ndarray, force: np.ndarray) -> np.ndarray:
        """d step / d state, shape (B, K, K): the matrix P of eq. prior_error."""
        ...

    def clip(self, state: np.ndarray) -> np.ndarray:
        """Project a state onto the plant's bounds."""
        ...

    def reached_goal(self, state: np.ndarray) -> np.ndarray:
        """Boolean (B,): whether each episode has terminated successfully."""
        ...

    def initial_state(self, n: int, rng: RandomSource) -> np.ndarray:
        """Draw n initial states (n, K)."""
        ...

    def reward(self, state: np.ndarray, force: np.ndarray) -> np.ndarray:
        """The plant's own per-step reward r_t for arriving in ``state`` under ``force``."""
        ...

    @property
    def low(self) -> np.ndarray:
        """Lower state bounds (K,)."""
        ...

    @property
    def high(self) -> np.ndarray:
        """Upper state bounds (K,)."""
        ...


def noisy_step(plant: Plant, state: np.ndarray, force: np.ndarray, rng: RandomSource) -> np.ndarray:
    """The physical world: s_t = clip(f(s_{t-1}) + B a_{t-1} + u_t), u_t ~ N(0, C_u).

    The clip keeps the noisy state inside the plant's bounds, as the real process would.
    """
    mean = plant.step(state, force)
    noise = standard_normal(rng, len(mean), mean.shape[1:]) @ psd_factor(plant.process_noise_cov).T
    return plant.clip(mean + noise)
