"""Memory for the row datasets of a :class:`fpend.hdf5.MemoryOutput` in a buffer the caller owns.

A sweep point's time series are about a megabyte; its worker encodes them for the parent into a
slot of shared memory (:mod:`fpend.sweep.transfer`). When they are built in that slot in the
first place, at the place the encoded body will put them, the body needs no copy of them
(:func:`fpend.sweep.stages.pack_outcome`). A :class:`RowArena` is that place: the end of the
buffer, where the row datasets of a run whose row count is known in advance
(:meth:`fpend.hdf5.MemoryOutput.expect_rows`) are laid end to end, in the order the writer
creates them, with nothing between them; the values stored are the same wherever they lie.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

_FLOAT64 = np.dtype(np.float64)


class RowArena:
    """The last ``rows * width`` float64 of ``buffer`` (a writable buffer), handed out as the
    spare rows of the row datasets: each takes ``rows`` rows of its own width, the next one right
    after it; ``used`` bytes are handed out so far."""

    def __init__(self, buffer: Any, rows: int, width: int) -> None:
        self._bytes = np.frombuffer(buffer, dtype=np.uint8)
        self.rows = int(rows)
        total = 8 * self.rows * int(width)
        self.start = (self._bytes.size - total) // 8 * 8  # offset of its first byte in the buffer
        self.stop = self.start + total
        self.used = 0
        self.base = self._bytes.ctypes.data  # address of the buffer's first byte

    @property
    def fits(self) -> bool:
        """The buffer is large enough for it (else nothing is handed out)."""
        return self.start >= 0

    def allocate(self, shape: tuple[int, ...], dtype: Any) -> np.ndarray | None:
        """An uninitialised array of ``shape`` (``rows`` rows) and float64, the next one in the
        arena; None when it does not fit or is not of that form (the caller allocates it itself)."""
        if not self.fits or dtype != _FLOAT64 or not shape or shape[0] != self.rows:
            return None
        size = 8 * math.prod(shape)
        at = self.start + self.used
        if size == 0 or at + size > self.stop:
            return None
        self.used += size
        return self._bytes[at : at + size].view(np.float64).reshape(shape)

    def offset_of(self, address: int) -> int:
        """Offset in the buffer of the byte at ``address`` (any address: outside it, out of range)."""
        return address - self.base

    def holds(self, address: int, size: int) -> bool:
        """``size`` bytes from ``address`` lie in what the arena has handed out."""
        at = address - self.base
        return self.start <= at and at + size <= self.start + self.used
