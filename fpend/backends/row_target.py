"""Where a back end may write its output rows of angles and rates in place (docs/NUMERICS.md,
"Rows written in place"): a row target.

A consumer that already holds the storage its rows will end up in (the in-memory trajectory of a
sweep point, laid out in a shared slot) hands the back end a :data:`RowTarget`: called as
``target(start, count)``, it gives two writable float64 arrays of ``count`` rows each, the rows
``[start, start + count)`` of the coordinates and of the rates, or None when it has no such rows
(then the back end writes into its own buffer, as without a target). The back end writes the rows
there and hands the consumer those very arrays as its chunk, and only when every value in them is
finite: rows holding a NaN or inf it hands on as copies, which the consumer checks (and refuses)
as any rows. So a consumer that gets back the arrays its target gave may take them as stored and
finite, with no pass over them (after a long solve they are no longer in the processor's caches:
reading them again costs about as much as a copy). The rows are the same numbers wherever they
were written; a back end knows nothing of where the memory lies.

Only the compiled step loop (:func:`fpend.backends.compiled.compiled_chunks`) takes a target; the
other routes, and runs whose rows are combined or repeated (Richardson extrapolation, accuracy
control), ignore it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# target(start, count) -> (coordinate rows, rate rows), each (count, width), or None
RowTarget = Callable[[int, int], "tuple[np.ndarray, np.ndarray] | None"]

_FLOAT64 = np.dtype(np.float64)


def target_rows(target: RowTarget | None, start: int, count: int, width: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The rows ``[start, start + count)`` of ``target`` when it gives them in the form the
    compiled loop writes (float64, C-contiguous, aligned, writable, exactly ``(count, width)``:
    the loop writes without bounds checks, so anything else is refused); None otherwise."""
    if target is None or count <= 0:
        return None
    rows = target(start, count)
    if rows is None:
        return None
    for array in rows:
        if not (isinstance(array, np.ndarray) and array.dtype == _FLOAT64 and array.shape == (count, width)):
            return None
        flags = array.flags
        if not (flags.c_contiguous and flags.aligned and flags.writeable):
            return None
    q_rows, v_rows = rows
    if np.may_share_memory(q_rows, v_rows):
        return None
    return q_rows, v_rows
