"""A single-run output as plain arrays (read from a file, or from the tree of a
:class:`fpend.hdf5.MemoryOutput`): what a sweep point returns to the process that writes the sweep file."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import h5py
import numpy as np

from .memory import MemoryDataset, MemoryGroup, _stored_attr
from .reading import _dims_of, _read_array
from .values import _SCALE_ATTRS, _attr_value, _decode


@dataclass
class Variable:
    """One dataset of a snapshot: its dims, values and attributes (``units``, ``long_name``, ...)."""

    dims: tuple[str, ...]
    values: np.ndarray
    attrs: dict[str, Any] = field(default_factory=dict)

    def __reduce__(self):  # pickled as its fields (a point's outcome holds a few dozen)
        return Variable, (self.dims, self.values, self.attrs)


@dataclass
class GroupSnapshot:
    """One group: coords (dimension scales), data variables, attributes."""

    coords: dict[str, Variable] = field(default_factory=dict)
    variables: dict[str, Variable] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)

    def __reduce__(self):
        return GroupSnapshot, (self.coords, self.variables, self.attrs)


@dataclass
class Snapshot:
    """Every group and dataset of one single-run file as plain arrays (what a sweep point returns)."""

    attrs: dict[str, Any] = field(default_factory=dict)
    groups: dict[str, GroupSnapshot] = field(default_factory=dict)


def _plain_attrs(obj: Any) -> dict[str, Any]:
    return {k: _decode(obj.attrs[k]) for k in obj.attrs.keys() if k not in _SCALE_ATTRS}


def snapshot_of(root: h5py.Group | MemoryGroup) -> Snapshot:
    """Every group and dataset below ``root`` (an open file, or the tree of a
    :class:`fpend.hdf5.MemoryOutput`) as a :class:`Snapshot`; the same rules for both."""
    if isinstance(root, MemoryGroup):
        return _memory_snapshot(root)
    snap = Snapshot(attrs=_plain_attrs(root))

    def visit(name: str, obj: Any) -> None:
        if not isinstance(obj, h5py.Group):
            return
        group = GroupSnapshot(attrs=_plain_attrs(obj))
        for key, ds in obj.items():
            if isinstance(ds, h5py.Dataset):
                var = Variable(_dims_of(ds), _read_array(ds), _plain_attrs(ds))
                (group.coords if ds.is_scale else group.variables)[key] = var
        snap.groups[name] = group

    root.visititems(visit)
    return snap


def _memory_attrs(attrs: Any) -> dict[str, Any]:
    """:func:`_plain_attrs` of a memory object: its stored values, in the order h5py lists them."""
    values = attrs._values
    keys = values if attrs._track_order else sorted(values)
    return {k: _decode(values[k]) for k in keys if k not in _SCALE_ATTRS}


def _read_attrs(attrs: dict[str, Any]) -> dict[str, Any]:
    """What a memory dataset's attributes set to ``attrs`` (by :func:`.values._set_attrs`) read
    back as: each value stored as h5py stores it, by name (datasets do not track order)."""
    read = {key: value if type(value) is str else _decode(_stored_attr(_attr_value(key, value)))
            for key, value in attrs.items()}  # (a str is stored and read back as it is)
    return {k: read[k] for k in sorted(read) if k not in _SCALE_ATTRS}


def _memory_snapshot(root: MemoryGroup) -> Snapshot:
    """:func:`snapshot_of` of a memory tree, walking its members directly (a sweep point's
    output, some thirty datasets, at every point): the groups in the order of ``visititems``
    (by name, each group before those below it), each read by the rules of the walk of a file."""
    snap = Snapshot(attrs=_memory_attrs(root.attrs))

    def walk(group: MemoryGroup, prefix: str) -> None:
        members = group._members
        for name in sorted(members):
            member = members[name]
            if not isinstance(member, MemoryGroup):
                continue
            if member.prebuilt is not None:  # written whole: kept as what it reads back as
                snap.groups[prefix + name] = member.prebuilt
                continue
            out = GroupSnapshot(attrs=_memory_attrs(member.attrs))
            datasets = member._members
            for key in (datasets if member._track_order else sorted(datasets)):
                ds = datasets[key]
                if isinstance(ds, MemoryDataset):
                    var = Variable(_dims_of(ds), _read_array(ds), _memory_attrs(ds.attrs))
                    (out.coords if ds.is_scale else out.variables)[key] = var
            snap.groups[prefix + name] = out
            walk(member, f"{prefix}{name}/")

    walk(root, "")
    return snap


def read_snapshot(path: str | os.PathLike[str]) -> Snapshot:
    """Read every group and dataset of a single-run file into a :class:`Snapshot`."""
    with h5py.File(path, "r") as f:
        return snapshot_of(f)
