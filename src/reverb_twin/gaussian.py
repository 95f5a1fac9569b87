"""Small helpers for Gaussian noise, shared by the plant's process noise and the SAs' noise."""

from __future__ import annotations

import numpy as np


def psd_factor(cov: np.ndarray) -> np.ndarray:
    """A matrix L with L L^T = cov, for any symmetric PSD cov (..., n, n), singular ones too."""
    values, vectors = np.linalg.eigh(cov)
    return vectors * np.sqrt(np.clip(values, 0.0, None))[..., None, :]


def symmetrize(matrix: np.ndarray) -> np.ndarray:
    """(A + A^T) / 2 over the last two axes: removes the round-off asymmetry of a covariance."""
    return 0.5 * (matrix + np.swapaxes(matrix, -1, -2))
