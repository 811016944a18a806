"""Rows of numbers checked for NaN and inf as they are stored in memory (:mod:`.memory`): copied
and checked in one pass, or checked where they lie when they were written in place."""

from __future__ import annotations

import numpy as np

from fpend.jit import lazy_njit


@lazy_njit(cache=True)
def copy_finite(source: np.ndarray, target: np.ndarray) -> bool:
    """Copy ``source`` into ``target`` (1-D float64 of one size); True when no value is NaN or inf
    (``x - x`` is 0 exactly for a finite x, NaN otherwise)."""
    finite = True
    for i in range(source.size):
        value = source[i]
        target[i] = value
        finite &= (value - value) == 0.0
    return finite


@lazy_njit(cache=True)
def all_finite(values: np.ndarray) -> bool:
    """True when no value of ``values`` (1-D float64) is NaN or inf (the test of :func:`copy_finite`)."""
    finite = True
    for i in range(values.size):
        value = values[i]
        finite &= (value - value) == 0.0
    return finite


def same_memory(values: np.ndarray, target: np.ndarray) -> bool:
    """``values`` is ``target``'s memory itself: the same first byte, shape and strides (the
    addresses, some microseconds to read, only of arrays whose bounds overlap)."""
    return (values.shape == target.shape and values.strides == target.strides and np.may_share_memory(values, target)
            and values.__array_interface__["data"][0] == target.__array_interface__["data"][0])
