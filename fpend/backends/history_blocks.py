"""The creep histories of the compiled loop in blocks of elements (docs/NUMERICS.md, "Compiled loop").

Each creep element keeps ``M`` exponential histories ``U_m`` (docs/MODEL.md §4, the SOE of the
fractional memory). One step advances every one of them by its exact recurrence and sums them,

    U_m <- decay_m (U_m + w_old_m x_old + w_new_m x_new),    J = sum_m weight_m U_m,

so the step streams the whole ``elements x M`` array once: at n = 10,000 that is several MiB,
beyond the per-core cache. Stored per element (``[element][mode]``), the inner loop runs over the
M modes of one element, too short for the vector units to pay (a reduction per element and a
scalar tail every time). Here the elements of one group are taken ``LANES`` at a time: a full
block holds ``[mode][lane]`` contiguously, so the inner loop runs over the lanes with the mode's
constants held in registers, no reduction, and the block's memory is read and written once, in
order. The elements left over at the end of a group (fewer than ``LANES``) keep the per-element
order ``[mode]``. Both live in one (elements, M) array: a block of ``LANES`` consecutive
elements owns exactly their rows, read as an (M, LANES) tile.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import kernel_cache  # noqa: F401  (before the decorators: cache keys see helper edits)

LANES = 32  # elements per block: a multiple of the vector width; 32 x M doubles is a few KiB

# reassociation lets LLVM vectorize the sums; no-NaN/no-Inf flags are left out so that the
# divergence check of the step loop stays meaningful
FAST = {"reassoc", "contract", "arcp", "nsz"}


def block_layout(groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first element of every full block, the elements in no full block) for elements listed
    group by group (``groups[e]`` is element e's group, equal groups adjacent)."""
    starts: list[int] = []
    tail: list[int] = []
    count = len(groups)
    first = 0
    while first < count:
        last = first
        while last < count and groups[last] == groups[first]:
            last += 1
        full = (last - first) // LANES
        starts.extend(first + LANES * b for b in range(full))
        tail.extend(range(first + LANES * full, last))
        first = last
    return np.array(starts, dtype=np.int64), np.array(tail, dtype=np.int64)


@njit(fastmath=FAST)  # not cached on its own: see kernel_parts (compiled into the cached loop)
def advance_histories(state, c_group, block_start, tail, decay, w_old, w_new, weights, x_old, x_new, total):
    """Advance every history by one step and store ``total[e] = sum_m weights[g, m] U_m`` of each
    element e (g its group): the recurrence of the module docstring with the elongations
    ``x_old[e]``, ``x_new[e]`` and the per-group step weights ``decay``, ``w_old``, ``w_new``
    (rows g, columns m) of memory.exponential_step_weights. ``state`` is (elements, M),
    C-contiguous; the rows of a full block hold its ``[mode][lane]`` tile."""
    n_nodes = state.shape[1]
    lane_old = np.empty(LANES)
    lane_new = np.empty(LANES)
    acc = np.empty(LANES)
    for b in range(block_start.shape[0]):
        first = block_start[b]
        g = c_group[first]
        # indices from range() only below: numba then needs no negative-index fix-up and LLVM
        # vectorizes the lane loop
        tile = state[first:first + LANES].reshape((n_nodes, LANES))
        for lane in range(LANES):
            lane_old[lane] = x_old[first + lane]
            lane_new[lane] = x_new[first + lane]
            acc[lane] = 0.0
        for m in range(n_nodes):
            dm = decay[g, m]
            am = w_old[g, m]
            bm = w_new[g, m]
            wm = weights[g, m]
            for lane in range(LANES):
                d = dm * (tile[m, lane] + am * lane_old[lane] + bm * lane_new[lane])
                tile[m, lane] = d
                acc[lane] += wm * d
        for lane in range(LANES):
            total[first + lane] = acc[lane]
    for t in range(tail.shape[0]):
        e = tail[t]
        g = c_group[e]
        po = x_old[e]
        pn = x_new[e]
        s = 0.0
        for m in range(n_nodes):
            d = decay[g, m] * (state[e, m] + w_old[g, m] * po + w_new[g, m] * pn)
            state[e, m] = d
            s += weights[g, m] * d
        total[e] = s
