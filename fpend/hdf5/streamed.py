"""Groups whose long axis is written in pieces (README.md, "Limits": every route streams its
output, so no array of the whole axis is held in memory)."""

from __future__ import annotations

from collections.abc import Mapping

import h5py
import numpy as np

from fpend.errors import NumericalError

from .values import _refuse_non_finite

STREAM_ROWS = 8192  # entries along the streamed axis per HDF5 chunk (64 KiB: fits the chunk cache)


class StreamedGroup:
    """The streamed datasets of a group made by :meth:`GroupWriters.write_group`: each piece is
    written in place, so no array of the whole axis is ever held (README.md, "Limits")."""

    def __init__(self, name: str, datasets: Mapping[str, h5py.Dataset],
                 leading: Mapping[str, bool] | None = None) -> None:
        self.name = name
        self._datasets = dict(datasets)
        self._leading = dict(leading or {})  # variables streamed along their first axis

    def write(self, name: str, start: int, values: np.ndarray, at: tuple[int, ...] = (),
              time: str = "time") -> None:
        """Entries ``start:start + k`` of the streamed axis of ``name`` (``at`` fixes the leading
        axes; without it ``values`` spans them all). For a variable streamed along its first axis
        (dims ``(time, ...)``), ``values`` holds k whole rows. A time history must be finite (else
        NumericalError, exit 3, naming the time from the coord ``time``, written first)."""
        arr = np.asarray(values, dtype=float)
        ds = self._datasets[name]
        if self._leading.get(name):
            k = arr.shape[0]
            if not np.all(np.isfinite(arr)):
                _refuse_non_finite(f"/{self.name}/{name}", self._datasets[time][start:start + k], [arr])
            ds[start:start + k] = arr
            return
        k = arr.shape[-1] if arr.ndim else 1
        if ds.ndim > 1 and not np.all(np.isfinite(arr)):
            times = self._datasets[time][start:start + k]
            _refuse_non_finite(f"/{self.name}/{name}", times, [np.moveaxis(arr.reshape(-1, k), -1, 0)])
        elif ds.ndim == 1 and not np.all(np.isfinite(arr)):
            raise NumericalError(f"/{self.name}/{name}: coordinate values are not finite; nothing was written")
        ds[(*at, slice(start, start + k)) if at else (Ellipsis, slice(start, start + k))] = arr
