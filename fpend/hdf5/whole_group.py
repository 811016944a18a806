"""A group written whole into a :class:`fpend.hdf5.MemoryOutput` (``/system``, ``/modes``, ...)
on a short route: the :class:`fpend.hdf5.GroupSnapshot` it reads back as, made straight from what
fpend's own writers give (tuples of numpy numbers or text arrays, attributes that are text),
with the values, dtypes, attributes and order of the general route
(:func:`.groups.plan_group` and the conversions of :meth:`fpend.hdf5.MemoryOutput.write_group`),
which takes every other form and raises every error. A sweep point writes its ``/system`` group,
some thirty datasets, at every point."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from . import memory
from .values import _SCALE_ATTRS, _data_array


def _whole_entry(spec: Any, items: int) -> tuple | None:
    """``(values, units, extra attrs or None)`` of a coord (``items`` 2) or ``(dims, values, units,
    extra)`` of a data var (3) given as a plain tuple, None for any other form (the general route
    of :func:`.groups.plan_group` then reads it, and refuses it where it must)."""
    if type(spec) is not tuple:
        return None
    if len(spec) == items:
        return (*spec, None)
    if len(spec) == items + 1 and type(spec[-1]) is dict:
        return spec
    return None


def _numbers(values: Any) -> np.ndarray | None:
    """A copy of ``values`` as a memory dataset stores and reads it back (:func:`_stored_data`,
    :func:`_read_back`) when it is a numpy array or scalar of integers or floats (what
    :func:`.values._data_array` keeps as it is); None for anything else (bools, strings,
    lists, ...: the general route converts them)."""
    if type(values) is np.ndarray:
        if values.dtype.kind not in "iuf":
            return None
        if values.ndim == 0:
            return np.asarray(values[()])
        stored = np.array(values, copy=True)
        stored.flags.writeable = False
        return stored
    if isinstance(values, (np.integer, np.floating)):
        return np.asarray(values)
    return None


_TEXT_ATTRS: dict[tuple, dict[str, str]] = {}  # (units, *extra items) -> what they read back as
_TEXT_ATTRS_KEPT = 1024


def _text(values: np.ndarray) -> np.ndarray | None:
    """What a text array (numpy unicode) reads back as from a memory dataset (stored as UTF-8
    bytes, read back as str: the same strings in an array of the longest one's width), when
    every string is ASCII (UTF-8 gives it back as it is); None otherwise (the general route)."""
    texts = [str(v) for v in values.ravel()]
    if not all(t.isascii() for t in texts):
        return None
    return np.array(texts, dtype=str).reshape(values.shape)


def _dataset_attrs(units: Any, extra: dict | None) -> dict[str, Any]:
    """What a dataset's attributes ``units`` and ``extra`` read back as (:func:`.snapshot._read_attrs`
    of ``{"units": str(units), **extra}``), a dict of its own; when all of them are text, taken
    from a table of those seen (a pure function of the text; at most ``_TEXT_ATTRS_KEPT``
    entries, each a few strings: a group's attributes are the same at every point of a sweep)."""
    key = (units, *extra.items()) if extra else (units,)
    try:
        known = _TEXT_ATTRS.get(key)
    except TypeError:  # an unhashable value (an array): not text
        known = None
    if known is not None:
        return dict(known)
    attrs = {"units": str(units), **extra} if extra else {"units": str(units)}
    if not all(type(v) is str for v in attrs.values()):
        from .snapshot import _read_attrs

        return _read_attrs(attrs)
    read = {k: attrs[k] for k in sorted(attrs) if k not in _SCALE_ATTRS}  # (text reads back as it is)
    if type(units) is str and all(type(k) is str for k in attrs):
        if len(_TEXT_ATTRS) >= _TEXT_ATTRS_KEPT:
            _TEXT_ATTRS.clear()
        _TEXT_ATTRS[key] = read
    return dict(read)


def whole_group(path: str, coords: Mapping[str, tuple], data_vars: Mapping[str, tuple]) -> Any:
    """The :class:`fpend.hdf5.GroupSnapshot` of a group written whole, on a short route for
    what fpend's own writers give (tuples of numpy arrays of numbers, text arrays, attributes
    that are text): the values, dtypes, attributes and order that :func:`.groups.plan_group`
    and the conversions of :meth:`MemoryOutput.write_group` give. None when an entry is of another
    form or fails a check (streamed values, a mismatched shape, non-finite coordinates, a
    time history): the general route then writes it, or raises its error."""
    from .snapshot import GroupSnapshot, Variable

    snap = GroupSnapshot()
    attributes = _dataset_attrs
    lengths: dict[str, int] = {}
    for cname, spec in coords.items():
        entry = _whole_entry(spec, 2)
        if entry is None:
            return None
        values, units, extra = entry
        stored = _numbers(values)
        if stored is None or stored.ndim != 1 or (stored.dtype.kind == "f" and not np.isfinite(stored).all()):
            return None
        snap.coords[cname] = Variable((cname,), stored, attributes(units, extra))
        lengths[cname] = stored.shape[0]
    for vname, spec in data_vars.items():
        entry = _whole_entry(spec, 3)
        if entry is None or vname in lengths:
            return None
        dims, values, units, extra = entry
        dims = (dims,) if isinstance(dims, str) else tuple(dims)
        if "time" in dims:
            return None
        stored = _numbers(values)
        if stored is None:
            if type(values) is not np.ndarray or values.dtype.kind != "U" or not values.size:
                return None
            stored = _text(values)
            if stored is None:
                stored = memory._read_back(memory._stored_data(f"{path}/{vname}", _data_array(vname, values)))
        if stored.ndim != len(dims):
            return None
        for dim, size in zip(dims, stored.shape):
            if lengths.get(dim) != size:
                return None
        snap.variables[vname] = Variable(dims, stored, attributes(units, extra))
    return snap
