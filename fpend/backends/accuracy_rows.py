"""The pairs and differences of one chunk of the accuracy controller's four levels, compiled
(docs/NUMERICS.md, "Accuracy on request"; the estimate is :mod:`.accuracy_estimate`'s).

:func:`.accuracy_levels.pair_chunks` matches the rows of the levels (which row of the D and D/2
runs each row of the 2D run lies on, and which row of the 2D run each row of the 4D run); this
module forms, row by row, what numpy formed array by array: the pair ``P = (4 q_{D/2} - q_D)/3``,
``P_2D = (4 q_D - q_2D)/3`` and ``P_4D = (4 q_2D - q_4D)/3`` on the matched rows, the first
difference ``u_1 = P_2D - P`` and its largest size per row, the second ``u_2 = P_4D - P_2D``, and
with the two-term model the terms (A, B) and the fitted error of each 4D row
(:func:`.accuracy_estimate.two_term_error`, :func:`.accuracy_estimate.fitted_rows`). Every
number comes from the same IEEE operations on the same operands in the same order (no fast-math,
no fused multiply-add), and the largest values and their positions follow numpy's rules (a NaN
propagates, the first of equal values wins), so the results are numpy's to the bit: one call per
chunk instead of some forty array operations, each with its own overhead.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import lazy_njit


@lazy_njit(cache=True)
def chunk_pairs(q2, q4, v2, v4, q_half, where, q_quarter, inner, width, two_term, g1, g2, c1, c2, det):
    """``(P, v_P, d_1, A, B, d_1', e, w)`` of a chunk (module docstring): ``q2``, ``q4`` the D and
    D/2 rows, ``q_half`` the 2D rows on rows ``where`` of those, ``q_quarter`` the 4D rows on rows
    ``inner`` of the 2D rows, ``width`` the coordinates (the columns after them are not
    estimated); with ``two_term`` the terms from ``g = 2^p``, ``c = 2^p - 1`` and ``det``."""
    rows, columns = q4.shape
    pair = np.empty((rows, columns))
    rate = np.empty((rows, columns))
    for i in range(rows):
        for j in range(columns):
            pair[i, j] = (4.0 * q4[i, j] - q2[i, j]) / 3.0
            rate[i, j] = (4.0 * v4[i, j] - v2[i, j]) / 3.0
    halves = q_half.shape[0]
    pair_half = np.empty((halves, width))
    signed_half = np.empty((halves, width))
    first = np.empty(halves)
    for k in range(halves):
        r = where[k]
        largest = 0.0
        for j in range(width):
            value = (4.0 * q2[r, j] - q_half[k, j]) / 3.0
            difference = value - pair[r, j]
            pair_half[k, j] = value
            signed_half[k, j] = difference
            size = abs(difference)
            # numpy's max: a NaN, once met, stays
            if j == 0 or (not math.isnan(largest) and (size > largest or math.isnan(size))):
                largest = size
        first[k] = largest
    quarters = q_quarter.shape[0]
    terms_a = np.empty((quarters, width))
    terms_b = np.empty((quarters, width))
    first_quarter = np.empty(quarters)
    fitted = np.empty(quarters)
    share = np.empty(quarters)
    for k in range(quarters):
        r = inner[k]
        first_quarter[k] = first[r]
        best = 0
        best_error = 0.0
        for j in range(width):
            value = (4.0 * q_half[r, j] - q_quarter[k, j]) / 3.0
            signed_first = signed_half[r, j]
            signed_second = value - pair_half[r, j]
            if two_term:
                a = (signed_first * g2 - signed_second) * c2 / det
                b = (signed_second - signed_first * g1) * c1 / det
            else:
                a = b = 0.0
            terms_a[k, j] = a
            terms_b[k, j] = b
            error = abs(a + b)
            # numpy's argmax: the first largest, or the first NaN
            if j == 0 or (not math.isnan(best_error) and (error > best_error or math.isnan(error))):
                best, best_error = j, error
        size_a, size_b = abs(terms_a[k, best]), abs(terms_b[k, best])
        total = size_a + size_b
        fitted[k] = best_error
        share[k] = size_a / (total if total > 0.0 else 1.0)
    return pair, rate, first, terms_a, terms_b, first_quarter, fitted, share
