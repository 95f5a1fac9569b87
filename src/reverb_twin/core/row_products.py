"""Matrix products whose rows do not depend on the batch they are computed in.

BLAS picks its kernel by a product's shape, and with the kernel the order in which each entry's
terms are summed: ``a[rows] @ b`` need not equal ``(a @ b)[rows]`` in the last bits. A run's
numbers must depend on its index alone, not on which runs step beside it (an episode is a
closed loop, which can magnify one bit into another action). So the batched products of the
twin and the policy run on blocks of exactly :data:`BLOCK_ROWS` rows, the last padded with
zeros, as one stacked product: every block has the same shape, so every row is summed alike.
"""

from __future__ import annotations

import numpy as np

BLOCK_ROWS = 64
"""Rows per block. A lone row pays for 64 (a few microseconds); a batch of 1000 runs about as
fast as one product of all its rows, or faster."""


def to_blocks(a: np.ndarray) -> np.ndarray:
    """(n, p) -> (ceil(n / BLOCK_ROWS), BLOCK_ROWS, p): the rows in blocks, zero-padded."""
    n, p = a.shape
    blocks = -(-n // BLOCK_ROWS)
    padded = np.zeros((blocks * BLOCK_ROWS, p), dtype=a.dtype)
    padded[:n] = a
    return padded.reshape(blocks, BLOCK_ROWS, p)


def from_blocks(blocks: np.ndarray, n: int) -> np.ndarray:
    """(blocks, BLOCK_ROWS, q) -> its first ``n`` rows (n, q)."""
    return blocks.reshape(-1, blocks.shape[-1])[:n]


def row_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for ``a`` (n, p) and ``b`` (p, q), each row the same in any batch."""
    return from_blocks(to_blocks(a) @ b, len(a))
