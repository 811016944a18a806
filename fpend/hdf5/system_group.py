"""``/system`` of a :class:`fpend.hdf5.MemoryOutput` from the layout of the point before.

A sweep's worker writes ``/system`` at every point (some thirty datasets), and at every point
of a sweep its layout is the same: the names, dims, dtypes, shapes and attributes, the coords
(1..n, ...) and the text arrays (element kinds and labels); only numbers change, and a sweep key
such as ``element.0.stiffness`` changes one of them. :func:`kept_system` makes the group from
the last layout :func:`keep_system` kept and the table's numbers, checked as the short route
(:func:`.whole_group.whole_group`) checks them, as a :class:`KeptGroup`: the layout and one
buffer of every array's bytes. It reads as the :class:`fpend.hdf5.GroupSnapshot` the short route
gives (its variables are made when first asked for), and it pickles as the layout's bytes and
that one buffer (:func:`group_of` makes the plain group of them where it is read: the sweep's
parent), instead of some sixty objects. It is a pure function of the table: the layout is used
only when everything but the numbers is what it was made from, and a layout is kept only when
the short route took the whole group; else the group is written as ever. One layout is kept
(one sweep at a time in a worker); the reader keeps the layouts it has read (a few, a few
kilobytes each).
"""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np

from fpend.result import SystemTable

from .groups import system_values
from .snapshot import GroupSnapshot, Variable
from .values import SYSTEM

_ALIGN = 8  # each array's bytes start at a multiple of this in the buffer


class _Layout:
    """One layout of ``/system``: ``arrays`` (coords, then data variables in the group's order)
    as (coord?, name, dims, attrs, dtype, shape, offset, writeable); ``checks``, per data
    variable, (name, the type of its given values, dtype, shape) for a number or (name, its
    strings) for text; ``parts``: the buffer's pieces, the constant ones (coords, text, padding)
    filled in, and ``slots`` the places of the numbers; ``encoded``: the arrays as bytes, for
    the reader."""

    def __init__(self, key: tuple, arrays: list[tuple], checks: list[tuple], parts: list, slots: list[int]) -> None:
        self.key = key
        self.arrays = arrays
        self.checks = checks
        self.parts = parts
        self.slots = slots
        self.encoded = pickle.dumps([entry[:7] for entry in arrays], protocol=5)
        self._fixed: list[tuple[int, int]] | None = None

    def fixed_spans(self) -> list[tuple[int, int]]:
        """(offset, bytes) in the buffer of each array that is not a number of the table: the
        coords and the text, which the layout fixes."""
        if self._fixed is None:
            self._fixed = [(offset, int(np.prod(shape, dtype=np.int64)) * dtype.itemsize)
                           for coord, _, _, _, dtype, shape, offset, _ in self.arrays
                           if coord or dtype.kind not in "biufc"]
        return self._fixed


_kept: list[_Layout] = []  # the last layout kept (at most one)


def _key(table: SystemTable) -> tuple:
    """What besides the numbers the group is made of: the attributes' values and the units of
    the element keys (the names, dims and text are checked entry by entry)."""
    return (len(table.mass), table.gravity_model, table.ends,
            tuple((name, units) for name, (_, units) in table.element_parameters.items()))


def _padding(size: int) -> bytes:
    return bytes(-size % _ALIGN)


def keep_system(table: SystemTable, data_vars: dict[str, tuple], snapshot: GroupSnapshot) -> None:
    """Keep the layout of ``snapshot``, the group that the short route made of ``table``'s
    (``data_vars``: the specification it was made from), when :func:`.groups.system_values`
    gives each data variable's values as the specification does."""
    values = system_values(table)
    if list(values) != list(data_vars) or list(snapshot.variables) != list(data_vars):
        return
    arrays: list[tuple] = []
    checks: list[tuple] = []
    parts: list = []
    slots: list[int] = []
    offset = 0

    def place(coord: bool, name: str, variable: Variable, constant: bool) -> None:
        nonlocal offset
        stored = variable.values
        if not stored.flags.c_contiguous:
            raise _NotKept
        size = stored.nbytes
        arrays.append((coord, name, variable.dims, dict(variable.attrs), stored.dtype, stored.shape, offset,
                       bool(stored.flags.writeable)))
        if not constant:
            slots.append(len(parts))
        parts.append(stored.tobytes() if constant else None)
        if -size % _ALIGN:
            parts.append(_padding(size))
        offset += size + (-size % _ALIGN)

    try:
        for name, coord in snapshot.coords.items():
            place(True, name, coord, True)
        for name, spec in data_vars.items():
            variable = snapshot.variables[name]
            given = values[name]
            if type(given) is list:  # text: the specification's array of the table's strings
                if spec[1].dtype.kind != "U" or spec[1].tolist() != given:
                    return
                checks.append((name, list(given)))
                place(False, name, variable, True)
                continue
            if given is not spec[1] and not (type(given) is type(spec[1]) and np.shape(given) == np.shape(spec[1])
                                               and np.array_equal(given, spec[1])):
                return
            if not isinstance(given, (np.ndarray, np.integer, np.floating)) or given.dtype != variable.values.dtype \
                    or given.shape != variable.values.shape:
                return
            checks.append((name, type(given), given.dtype, given.shape))
            place(False, name, variable, False)
    except _NotKept:
        return
    _kept[:] = [_Layout(_key(table), arrays, checks, parts, slots)]


class _NotKept(Exception):
    """A group whose arrays are not laid out as a kept layout holds them."""


def kept_system(table: SystemTable) -> KeptGroup | None:
    """``table``'s ``/system`` (without its group attributes) from the kept layout, the same
    as the short route gives it; None when there is none or ``table`` does not fit it (then
    the group is written as ever, and its layout kept)."""
    if not _kept:
        return None
    layout = _kept[0]
    if layout.key != _key(table):
        return None
    values = system_values(table)
    checks = layout.checks
    if len(values) != len(checks):
        return None
    parts = list(layout.parts)
    slots = iter(layout.slots)
    for check, (name, given) in zip(checks, values.items()):
        if name != check[0]:
            return None
        if len(check) == 2:  # text
            if type(given) is not list or given != check[1]:
                return None
            continue
        if type(given) is not check[1] or given.dtype != check[2] or given.shape != check[3]:
            return None
        parts[next(slots)] = given.tobytes()  # (C order: the copy the short route stores, in a row)
    return KeptGroup(layout, b"".join(parts))


class KeptGroup(GroupSnapshot):
    """A :class:`fpend.hdf5.GroupSnapshot` of ``/system`` held as its layout and one buffer of
    its arrays' bytes: its coords and variables are made when first asked for (the arrays of the
    short route: numbers read-only, text and 0-d numbers of their own), and it pickles as the
    layout's bytes and the buffer, read back as a plain group by :func:`group_of` (or as the
    plain group itself once its variables are made: whatever was done to them is kept)."""

    def __init__(self, layout: _Layout, data: bytes, attrs: dict[str, Any] | None = None) -> None:
        self._layout = layout
        self._data = data
        self.attrs = {} if attrs is None else attrs
        self._plain: GroupSnapshot | None = None

    def _made(self) -> GroupSnapshot:
        if self._plain is None:
            plain = GroupSnapshot()
            buffer = np.frombuffer(self._data, dtype=np.uint8)
            for coord, name, dims, attrs, dtype, shape, offset, writeable in self._layout.arrays:
                values = np.ndarray(shape, dtype, buffer, offset)  # (read-only: a view of bytes)
                if writeable:
                    values = values.copy()
                (plain.coords if coord else plain.variables)[name] = Variable(dims, values, dict(attrs))
            self._plain = plain
        return self._plain

    @property
    def coords(self) -> dict[str, Variable]:  # type: ignore[override]
        return self._made().coords

    @property
    def variables(self) -> dict[str, Variable]:  # type: ignore[override]
        return self._made().variables

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GroupSnapshot):
            return NotImplemented
        return (self.coords, self.variables, self.attrs) == (other.coords, other.variables, other.attrs)

    __hash__ = None  # type: ignore[assignment]

    def __reduce_ex__(self, protocol: int):
        if self._plain is not None:
            return GroupSnapshot, (self.coords, self.variables, self.attrs)
        data = pickle.PickleBuffer(self._data) if protocol >= 5 else self._data
        return group_of, (self._layout.encoded, data, self.attrs)

    def __reduce__(self):
        return self.__reduce_ex__(2)


_read: dict[bytes, list[tuple]] = {}  # encoded layouts read -> their arrays (at most _READ_KEPT)
_READ_KEPT = 16


def group_of(encoded: bytes, data: Any, attrs: dict[str, Any]) -> GroupSnapshot:
    """The plain :class:`fpend.hdf5.GroupSnapshot` of a pickled :class:`KeptGroup`: its arrays
    views into ``data`` (as every array of a decoded body is a view into it), its attributes'
    dicts its own."""
    arrays = _read.get(encoded)
    if arrays is None:
        arrays = pickle.loads(encoded)
        if len(_read) >= _READ_KEPT:
            _read.clear()
        _read[encoded] = arrays
    snap = GroupSnapshot(attrs=attrs)
    coords, variables = snap.coords, snap.variables
    for coord, name, dims, vattrs, dtype, shape, offset in arrays:
        (coords if coord else variables)[name] = Variable(dims, np.ndarray(shape, dtype, data, offset), dict(vattrs))
    return snap


def write_system(output: Any, table: SystemTable) -> None:
    """``/system`` of ``table`` into ``output`` (a :class:`fpend.hdf5.MemoryOutput`): made from
    the kept layout when ``table`` fits it; else on the short route, its layout kept for the
    next point; else (an entry the short route does not take) on the general route."""
    from . import whole_group as route
    from .groups import system_attrs, system_group
    from .memory import MemoryGroup

    if SYSTEM in output.h5:
        raise ValueError(f"the file already holds /{SYSTEM}")
    group = MemoryGroup(output.h5._path(SYSTEM), track_order=True)
    snap = kept_system(table)
    if snap is not None:
        output._add_whole(group, snap, system_attrs(table))
        return
    coords, data_vars, attrs = system_group(table)
    snap = route.whole_group(group.name, coords, data_vars)
    if snap is None:  # the general route
        output.write_group(SYSTEM, coords, data_vars, attrs)
        return
    keep_system(table, data_vars, snap)
    output._add_whole(group, snap, attrs)


def forget_system() -> None:
    """Drop the kept layout (tests: the next ``/system`` is written as ever)."""
    _kept.clear()
