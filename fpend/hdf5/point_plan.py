"""A sweep file's writes of points whose outcome has one layout, planned once (README.md,
"Sweeps"; the file's rules are in :mod:`.sweep_file`).

A sweep's points come as bodies whose structure is the same from point to point and whose
values lie at fixed places in their buffers (fpend/sweep/planned.py). :class:`PointPlan` is
made once per such layout from a *template*: the :class:`.snapshot.Snapshot` of the layout with
each value replaced by its place (:class:`InBuffer`), checked once against the file
(:meth:`.SweepFile.mismatch`: the coords and shapes it checks are structure). It then writes a
point from the buffers alone as :meth:`.SweepFile.write_time_series` and
:meth:`.SweepFile.write_point` write the snapshot the body decodes to: the same blocks in the
same order, each staged as :meth:`.point_blocks.PointBlock.stage` stages it. A block that
stages the value's own bytes (a number of the block's dtype and shape, a Python float into
``<f8``, an int into ``<i8``) is staged as those bytes of the buffer; what the layout fixes
(texts, a missing dataset's fill value) is staged once; anything else is made from its place
and staged as ever.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from .snapshot import Snapshot

_PYTHON_FLOAT = struct.Struct("<d")
_PYTHON_INT = struct.Struct("<q")

# how a block gets a point's value (the second item of a plan's entry)
_BYTES, _STAGE, _FIXED, _WRITE, _WRITE_FIXED, _FILL = range(6)


class InBuffer:
    """Where a value lies: ``nbytes`` from ``offset`` into buffer ``buffer`` of a body.
    ``kind``: ``"array"`` (of ``dtype`` and ``shape``, C order), ``"float"``/``"int"`` (a Python
    number packed as ``<d``/``<q``), ``"scalar"`` (a numpy scalar of ``dtype``), ``"text"``
    (UTF-8)."""

    __slots__ = ("buffer", "dtype", "kind", "nbytes", "offset", "shape")

    def __init__(self, buffer: int, offset: int, nbytes: int, kind: str, dtype: Any = None,
                 shape: tuple[int, ...] = ()) -> None:
        self.buffer, self.offset, self.nbytes, self.kind = buffer, offset, nbytes, kind
        self.dtype = None if dtype is None else np.dtype(dtype)
        self.shape = tuple(shape)

    def value(self, buffers: list[Any]) -> Any:
        """The value in ``buffers`` (an array: a view into its buffer)."""
        data = buffers[self.buffer]
        if self.kind == "array":
            return np.ndarray(self.shape, self.dtype, data, self.offset)
        if self.kind == "float":
            return _PYTHON_FLOAT.unpack_from(data, self.offset)[0]
        if self.kind == "int":
            return _PYTHON_INT.unpack_from(data, self.offset)[0]
        if self.kind == "scalar":
            return np.ndarray((), self.dtype, data, self.offset)[()]
        return bytes(data[self.offset : self.offset + self.nbytes]).decode("utf-8")

    def _own_bytes(self, block: Any) -> bool:
        """:meth:`.point_blocks.PointBlock.stage` of this value is the value's own bytes."""
        if block._raw is None or block.text_bytes is not None:
            return False
        if self.kind == "array":
            return self.shape == block.shape and self.dtype == block.dtype
        if self.kind in ("float", "int") and not block.shape:
            packer = block._scalars.get(float if self.kind == "float" else int)
            return packer is not None and packer.format == (_PYTHON_FLOAT if self.kind == "float" else _PYTHON_INT).format
        return False


class PointPlan:
    """The writes of one point of ``template``'s layout into ``sweep_file`` (see the notes above)."""

    def __init__(self, sweep_file: Any, template: Snapshot, message: str) -> None:
        self.file = sweep_file
        self.message = message
        self.entries: list[tuple] = []  # (key, how, block, what), in the file's order of write_point
        for gname, entries in sweep_file._plan:
            group = template.groups.get(gname)
            variables, attrs = (group.variables, group.attrs) if group is not None else ({}, {})
            for key, vname, source, kind, block, waits in entries:
                if kind == "root_attr":
                    value = template.attrs.get(source)
                elif kind == "attr":
                    value = attrs.get(source)
                else:
                    var = variables.get(vname)
                    value = None if var is None else var.values
                self.entries.append((key, *self._how(block, waits, value)))
        self.series: list[tuple] = []  # (key, block, value) of the time series, as write_time_series finds them
        for key, block in sweep_file._large:
            group = template.groups.get(key[0])
            var = None if group is None else group.variables.get(key[1])
            if var is not None:
                self.series.append((key, block, var.values))
        self.in_file = tuple(key for key, _, _ in self.series)
        # the small blocks that stage their value's own bytes: the buffers they lie in, and for
        # each (block, which of those buffers, start, stop); the rest in the order of the file
        self._own_buffers = sorted({what[0] for _, how, _, what in self.entries if how == _BYTES})
        where = {buffer: k for k, buffer in enumerate(self._own_buffers)}
        self._own = [(block, where[what[0]], what[1], what[2]) for _, how, block, what in self.entries if how == _BYTES]
        self._order = [block for _, how, block, _ in self.entries if how in (_BYTES, _FIXED, _STAGE)]
        self._fixed = {block: what for _, how, block, what in self.entries if how == _FIXED}
        self._staged = [(block, what) for _, how, block, what in self.entries if how == _STAGE]
        self._writes = [(key, how, block, what) for key, how, block, what in self.entries
                        if how in (_WRITE, _WRITE_FIXED, _FILL)]
        # the buffers of the time series (None: one is not a buffer of its own, or empty)
        places = [value for _, _, value in self.series]
        whole = all(type(v) is InBuffer and v.kind == "array" and v.offset == 0 and v.nbytes for v in places)
        self.series_buffers = {v.buffer for v in places} if whole and len({v.buffer for v in places}) == len(places) else None

    @staticmethod
    def _how(block: Any, waits: bool, value: Any) -> tuple:
        if waits:
            if value is None:  # not in the layout's output: the fill value
                value = block.fill()
            if type(value) is InBuffer:
                if value._own_bytes(block):
                    return _BYTES, block, (value.buffer, value.offset, value.offset + value.nbytes)
                return _STAGE, block, value
            staged = block.stage(value)
            return (_FIXED, block, staged) if type(staged) is bytes else (_STAGE, block, value)
        if value is None:
            return _FILL, block, None
        return (_WRITE, block, value) if type(value) is InBuffer else (_WRITE_FIXED, block, value)

    def write_time_series(self, point: int, buffers: list[Any]) -> tuple[tuple[str, str], ...]:
        """:meth:`.SweepFile.write_time_series` of the point whose values are ``buffers``."""
        index = self.file._index(point)
        for _, block, value in self.series:
            block.write(index, value.value(buffers) if type(value) is InBuffer else value)
        return self.in_file

    def write_point(self, point: int, buffers: list[Any], written: tuple[tuple[str, str], ...] = ()) -> None:
        """:meth:`.SweepFile.write_point` of the successful point whose values are ``buffers``
        (its small blocks staged in the same order)."""
        sweep_file = self.file
        index = sweep_file._index(point)
        data = [bytes(buffers[buffer]) for buffer in self._own_buffers]  # (a copy: the slot is reused)
        parts = {block: data[k][start:stop] for block, k, start, stop in self._own}
        parts.update(self._fixed)
        for block, what in self._staged:
            parts[block] = block.stage(what.value(buffers) if type(what) is InBuffer else what)
        small = {block: parts[block] for block in self._order}
        skip = set(written)
        for key, how, block, what in self._writes:
            if key in skip:
                continue
            if how == _WRITE:
                block.write(index, what.value(buffers))
            elif how == _WRITE_FIXED:
                block.write(index, what)
            else:
                block.write_fill(index)
        sweep_file._wait(index, small, self.message, 0)


def plan_point(sweep_file: Any, template: Snapshot, message: str = "") -> PointPlan | None:
    """The plan of ``template``'s layout (see the notes above), or None when it does not fit
    the file's layout (such points are written as ever, and fail there)."""
    if not sweep_file.has_layout or sweep_file.mismatch(template) is not None:
        return None
    return PointPlan(sweep_file, template, message)
