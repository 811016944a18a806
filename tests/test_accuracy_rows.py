"""accuracy_rows.chunk_pairs, the compiled pairs and differences of a chunk of the controller's four
levels (docs/NUMERICS.md, "Accuracy on request"), against the numpy expressions they replace
(accuracy_estimate.two_term_error and fitted_rows) to the bit, with NaNs and ties included."""

from __future__ import annotations

import numpy as np
import pytest

from fpend.backends.accuracy_estimate import fitted_rows, two_term_constants, two_term_error
from fpend.backends.accuracy_rows import chunk_pairs


def numpy_pairs(q2, q4, v2, v4, q_half, where, q_quarter, inner, width, orders):
    """The chunk's numbers as accuracy_levels.pair_chunks formed them with numpy."""
    pair = (4.0 * q4 - q2) / 3.0
    rate = (4.0 * v4 - v2) / 3.0
    pair_half = (4.0 * q2[where, :width] - q_half[:, :width]) / 3.0
    first = np.max(np.abs(pair_half - pair[where, :width]), axis=1)
    pair_quarter = (4.0 * q_half[inner, :width] - q_quarter[:, :width]) / 3.0
    signed_first = pair_half[inner] - pair[where[inner], :width]
    signed_second = pair_quarter - pair_half[inner]
    a, b = two_term_error(signed_first, signed_second, orders)
    fitted, share = fitted_rows(signed_first, signed_second, orders)
    return pair, rate, first, a, b, first[inner], fitted, share


def same_bits(x: np.ndarray, y: np.ndarray) -> bool:
    return x.shape == y.shape and np.array_equal(np.asarray(x, float).view(np.int64), np.asarray(y, float).view(np.int64))


@pytest.mark.parametrize("seed", range(8))
def test_chunk_pairs_are_the_numpy_numbers_to_the_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rows, columns = int(rng.integers(4, 300)), int(rng.integers(1, 7))
    width = columns - int(rng.integers(0, min(2, columns)))
    scale = 10.0 ** rng.uniform(-9, 0)
    q4 = rng.normal(size=(rows, columns))
    q2 = q4 + scale * rng.normal(size=(rows, columns))
    v4, v2 = rng.normal(size=(rows, columns)), rng.normal(size=(rows, columns))
    where = np.arange(0, rows, 2)
    q_half = q2[where] + scale * rng.normal(size=(len(where), columns))
    inner = np.arange(0, len(where), 2)
    q_quarter = q_half[inner] + 16 * scale * rng.normal(size=(len(inner), columns))
    if seed % 2:  # ties and NaNs: the first largest wins, a NaN propagates (numpy's max and argmax)
        q_half[1, :] = q_half[1, 0]
        q2[where[1], :] = q2[where[1], 0]
        q_quarter[-1, 0] = np.nan
        q_half[2, min(1, width - 1)] = np.nan
    orders = (float(rng.uniform(1.1, 2.9)), 4.0)
    got = chunk_pairs(q2, q4, v2, v4, q_half, where, q_quarter, inner, width, True, *two_term_constants(orders))
    want = numpy_pairs(q2, q4, v2, v4, q_half, where, q_quarter, inner, width, orders)
    for g, w in zip(got, want, strict=True):
        assert same_bits(g, w)
