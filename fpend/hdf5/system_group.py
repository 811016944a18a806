"""``/system`` of a :class:`fpend.hdf5.MemoryOutput` from the layout of the point before.

A sweep's worker writes ``/system`` at every point (some thirty datasets), and at every point
of a sweep its layout is the same: the names, dims, dtypes, shapes and attributes, the coords
(1..n, ...) and the text arrays (element kinds and labels); only numbers change, and a sweep key
such as ``element.0.stiffness`` changes one of them. :func:`kept_system` makes the group's
:class:`fpend.hdf5.GroupSnapshot` from the last layout :func:`keep_system` kept and the table's
numbers, with the checks and copies of the short route (:func:`.whole_group.whole_group`) that
decide each number's stored form, and none of the rest (the group's specification, the
attributes' conversions, the coords). It is a pure function of the table: the layout is used
only when everything but the numbers is what it was made from, and a layout is kept only when
the short route took the whole group; else the group is written as ever. One layout is kept
(one sweep at a time in a worker), a few kilobytes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fpend.result import SystemTable

from .groups import system_values
from .whole_group import _numbers


class _Layout:
    """What ``/system`` is at every point of one layout: per data variable (in the group's
    order) its name, dims, attributes, and for a number its dtype and shape, for text its
    strings and stored array; the coords as stored; the table's keys besides the numbers."""

    def __init__(self, key: tuple, coords: dict[str, Any], entries: list[tuple]) -> None:
        self.key = key
        self.coords = coords  # name -> Variable of the group written whole
        self.entries = entries  # (name, dims, attrs, dtype, shape, None, None) or (name, dims, attrs, None, None, strings, stored)


_kept: list[_Layout] = []  # the last layout kept (at most one)


def _key(table: SystemTable) -> tuple:
    """What besides the numbers the group is made of: the attributes' values and the units of
    the element keys (the names, dims and text are checked entry by entry)."""
    return (len(table.mass), table.gravity_model, table.ends,
            tuple((name, units) for name, (_, units) in table.element_parameters.items()))


def keep_system(table: SystemTable, data_vars: dict[str, tuple], snapshot: Any) -> None:
    """Keep the layout of ``snapshot``, the :class:`fpend.hdf5.GroupSnapshot` that the short
    route made of ``table``'s group (``data_vars``: the specification it was made from), when
    :func:`.groups.system_values` gives each data variable's values as the specification does."""
    from .snapshot import Variable

    values = system_values(table)
    if list(values) != list(data_vars) or list(snapshot.variables) != list(data_vars):
        return
    entries = []
    for name, spec in data_vars.items():
        variable = snapshot.variables[name]
        given = values[name]
        if type(given) is list:  # text: the specification's array of the table's strings
            if spec[1].dtype.kind != "U" or spec[1].tolist() != given:
                return
            entries.append((name, variable.dims, dict(variable.attrs), None, None, list(given), variable.values.copy()))
        else:
            if given is not spec[1] and not (type(given) is type(spec[1]) and np.array_equal(given, spec[1])
                                               and np.shape(given) == np.shape(spec[1])):
                return
            entries.append((name, variable.dims, dict(variable.attrs), variable.values.dtype, variable.values.shape,
                            None, None))
    coords = {name: Variable(coord.dims, coord.values.copy(), dict(coord.attrs)) for name, coord in snapshot.coords.items()}
    for name, coord in coords.items():
        coord.values.flags.writeable = snapshot.coords[name].values.flags.writeable
    _kept[:] = [_Layout(_key(table), coords, entries)]


def kept_system(table: SystemTable) -> Any:
    """``table``'s ``/system`` as a :class:`fpend.hdf5.GroupSnapshot` (without its group
    attributes) from the kept layout, the same as the short route gives it; None when there is
    none or ``table`` does not fit it (then the group is written as ever, and its layout kept)."""
    from .snapshot import GroupSnapshot, Variable

    if not _kept:
        return None
    layout = _kept[0]
    if layout.key != _key(table):
        return None
    values = system_values(table)
    if len(values) != len(layout.entries):
        return None
    snap = GroupSnapshot()
    for cname, coord in layout.coords.items():
        stored = coord.values.copy()
        stored.flags.writeable = coord.values.flags.writeable
        snap.coords[cname] = Variable(coord.dims, stored, dict(coord.attrs))
    variables = snap.variables
    for (name, dims, attrs, dtype, shape, strings, text), given in zip(layout.entries, values.items()):
        if given[0] != name:
            return None
        if strings is not None:
            if type(given[1]) is not list or given[1] != strings:
                return None
            stored = text.copy()
        else:
            stored = _numbers(given[1])
            if stored is None or stored.dtype != dtype or stored.shape != shape:
                return None
        variables[name] = Variable(dims, stored, dict(attrs))
    return snap


def forget_system() -> None:
    """Drop the kept layout (tests: the next ``/system`` is written as ever)."""
    _kept.clear()
