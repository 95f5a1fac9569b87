"""Small helpers for Gaussian noise, shared by the plant's process noise and the SAs' noise."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def psd_factor(cov: np.ndarray) -> np.ndarray:
    """A matrix L with L L^T = cov, for any symmetric PSD cov (..., n, n), singular ones too."""
    values, vectors = np.linalg.eigh(cov)
    return vectors * np.sqrt(np.clip(values, 0.0, None))[..., None, :]


def symmetrize(matrix: np.ndarray) -> np.ndarray:
    """(A + A^T) / 2 over the last two axes: removes the round-off asymmetry of a covariance."""
    return 0.5 * (matrix + np.swapaxes(matrix, -1, -2))


RandomSource = np.random.Generator | Sequence[np.random.Generator]
"""One Generator for the whole batch, or one per episode. Per-episode streams make an episode's
numbers independent of the batch it runs in: a Monte Carlo run is reproducible by its index, and
a vector env gives the same transitions as its sub-envs run one at a time."""


def standard_normal(rng: RandomSource, batch: int, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normal draws of shape (batch, *shape)."""
    if isinstance(rng, np.random.Generator):
        return rng.standard_normal((batch, *shape))
    _check_streams(rng, batch)
    return np.stack([r.standard_normal(shape) for r in rng])


def uniform(
    rng: RandomSource, batch: int, shape: tuple[int, ...], low: float = 0.0, high: float = 1.0
) -> np.ndarray:
    """Uniform draws on [low, high) of shape (batch, *shape)."""
    if isinstance(rng, np.random.Generator):
        return rng.uniform(low, high, (batch, *shape))
    _check_streams(rng, batch)
    return np.stack([r.uniform(low, high, shape) for r in rng])


def _check_streams(rng: Sequence[np.random.Generator], batch: int) -> None:
    if len(rng) != batch:
        raise ValueError(f"got {len(rng)} random streams for a batch of {batch} episodes")
