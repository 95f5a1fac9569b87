"""Row products: a @ b whose rows are the same in any batch, against numpy's own product."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.core.row_products import BLOCK_ROWS, from_blocks, row_matmul, to_blocks


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize(("p", "q"), [(2, 29), (29, 2), (64, 64), (1, 1)])
def test_every_row_is_the_same_in_any_batch_and_the_product_is_a_at_b(dtype, p, q):
    rng = np.random.default_rng(p * 100 + q)
    a = rng.normal(size=(3 * BLOCK_ROWS + 7, p)).astype(dtype)
    b = rng.normal(size=(p, q)).astype(dtype)
    whole = row_matmul(a, b)
    assert whole.dtype == dtype and whole.shape == (len(a), q)
    np.testing.assert_allclose(whole, a @ b, rtol=0, atol=64 * np.finfo(dtype).eps * p)
    for size in (1, 2, 3, BLOCK_ROWS - 1, BLOCK_ROWS, BLOCK_ROWS + 1, 2 * BLOCK_ROWS + 5):
        rows = rng.choice(len(a), size, replace=False)
        np.testing.assert_array_equal(row_matmul(a[rows], b), whole[rows], err_msg=str(size))


def test_blocks_pad_with_zeros_and_give_back_the_rows():
    a = np.arange(10.0).reshape(5, 2)
    blocks = to_blocks(a)
    assert blocks.shape == (1, BLOCK_ROWS, 2)
    assert np.array_equal(blocks[0, :5], a) and not blocks[0, 5:].any()
    assert np.array_equal(from_blocks(blocks, 5), a)
    assert row_matmul(np.zeros((0, 3)), np.ones((3, 4))).shape == (0, 4)
