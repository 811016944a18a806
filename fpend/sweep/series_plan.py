"""The time series a local pool's worker writes into the sweep file itself (README.md, "Sweeps":
"Cost per point").

Once the sweep file has its layout, the parent publishes where each point's time series go (the
file's path and, for each dataset of ``hdf5.sweep_file._IN_FILE_BYTES`` or more a point that the
file writes past HDF5: its group and name, its offset in the file, the bytes of one point's
block, its dtype and shape, the number of points) in memory shared with its local pool's workers
(:class:`SeriesPlan`, a part of :class:`.transfer.SharedSlots`). A worker whose successful point
has every one of those time series with the plan's dtype and shape writes each of them with one
``os.pwrite`` at its place in the file before it sends its outcome back, and sends the body
without them (:func:`.transfer.leave_out_pieces`), naming them in ``PackedOutcome.in_file``. The
megabyte of a point is then copied once, from the worker's arrays into the file, instead of into
the shared slot and from there into the file. The parent journals the body as it came, which is
the record it would have made itself (the names, then the body without those buffers: the same
bytes), and writes the rest of the point.

What stays as it was: the time series reach the operating system before the outcome leaves the
worker, and so before the journal's record that names them as in the file; the bytes are those
the parent writes (no conversion: the dtype is the dataset's); each point is written by one
process. A point whose output then fails the parent's check against the layout (a coordinate
that differs) is written as the failure it is, every block its fill value, its time series too,
and so it is again when its record is replayed (the check is made on replay as well). Anything
that does not fit the plan goes the parent's way, as do points on other executors.
"""

from __future__ import annotations

import json
import os
import struct
from typing import Any

_PLAN_BYTES = 16 << 10  # the shared plan's room (a few dozen datasets); a larger plan is not published
_HEAD = struct.Struct("<II")  # version, length of the JSON text that follows


class SeriesPlan:
    """The plan in shared memory: the parent :meth:`publish` es it, a worker reads the
    :meth:`current` one (parsed again only when its version changed) and :meth:`write` s."""

    def __init__(self, context: Any) -> None:
        self._data = context.RawArray("c", _PLAN_BYTES)
        self._lock = context.Lock()
        self._local()

    def _local(self) -> None:
        self._seen = 0
        self._plan: dict | None = None
        self._files: dict[str, int] = {}  # path -> this process's descriptor of it

    def __getstate__(self) -> dict:
        return {"_data": self._data, "_lock": self._lock}

    def __setstate__(self, state: dict) -> None:
        self._data, self._lock = state["_data"], state["_lock"]
        self._local()

    def publish(self, path: os.PathLike[str] | str, blocks: list[list[Any]]) -> bool:
        """Publish ``blocks`` ([group, name, offset, bytes a point, dtype string, shape, points]) of
        the file at ``path`` (the parent); False when they do not fit the shared room."""
        text = json.dumps({"path": os.fspath(path), "blocks": blocks}).encode("utf-8")
        if _HEAD.size + len(text) > _PLAN_BYTES:
            return False
        with self._lock:
            view = memoryview(self._data).cast("B")
            version = _HEAD.unpack_from(view, 0)[0] + 1
            view[_HEAD.size : _HEAD.size + len(text)] = text
            _HEAD.pack_into(view, 0, version, len(text))
        return True

    def current(self) -> dict | None:
        """The plan published last (a worker), or None."""
        with self._lock:
            view = memoryview(self._data).cast("B")
            version, length = _HEAD.unpack_from(view, 0)
            if version == self._seen:
                return self._plan
            text = bytes(view[_HEAD.size : _HEAD.size + length])
        self._seen, self._plan = version, (json.loads(text) if length else None)
        return self._plan

    def write(self, path: str, data: Any, offset: int) -> None:
        """All of ``data``'s bytes at ``offset`` of the file at ``path`` (a write cut short goes on;
        one that writes nothing, a full disk, raises)."""
        fd = self._files.get(path)
        if fd is None:
            fd = self._files[path] = os.open(path, os.O_WRONLY | getattr(os, "O_CLOEXEC", 0))
        view = memoryview(data).cast("B")
        while view.nbytes:
            written = os.pwrite(fd, view, offset)
            if written <= 0:
                raise OSError(f"{path}: a write was cut short (disk full?)")
            view, offset = view[written:], offset + written


def write_series(series: SeriesPlan, outcome: Any, pieces: list[Any], length: int
                 ) -> tuple[list[Any], int, tuple[tuple[str, str], ...]]:
    """In a worker: write ``outcome``'s time series into the sweep file when they fit the plan
    (see the notes above); returns the body's pieces and length without them and their (group,
    dataset) names, else ``pieces`` and ``length`` as they are and no names."""
    from .transfer import leave_out_pieces

    plan = series.current() if hasattr(os, "pwrite") else None
    snapshot = getattr(outcome, "snapshot", None)
    if not plan or not plan["blocks"] or outcome.status != 0 or snapshot is None:
        return pieces, length, ()
    arrays, names, places = [], [], []
    for group, name, offset, nbytes, dtype, shape, points in plan["blocks"]:
        found = snapshot.groups.get(group)
        var = None if found is None else found.variables.get(name)
        values = None if var is None else var.values
        if (values is None or type(values).__name__ != "ndarray" or values.dtype.str != dtype
                or list(values.shape) != shape or not values.flags.c_contiguous or values.nbytes != nbytes
                or not 0 <= outcome.point < points):
            return pieces, length, ()
        arrays.append(values)
        names.append((group, name))
        places.append(offset + outcome.point * nbytes)
    reduced = leave_out_pieces(pieces, arrays)
    if reduced is None:
        return pieces, length, ()
    for values, place in zip(arrays, places, strict=True):
        series.write(plan["path"], values, place)
    return reduced[0], reduced[1], tuple(names)
