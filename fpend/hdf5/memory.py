"""An HDF5-like tree held in memory, for a single run whose output is wanted as plain arrays.

A sweep point runs the command's API function into :class:`MemoryOutput` instead of a file: the
same group writers (:class:`.groups.GroupWriters`, :class:`.trajectory.TrajectoryWriter`,
:class:`.streamed.StreamedGroup`) write into this tree, and :func:`.snapshot.snapshot_of` reads it
with the same rules as a file (:func:`.snapshot.read_snapshot`). Only the part of h5py that those
writers use is mimicked, and it behaves as h5py does on what it stores and gives back:

* datasets: ``create_dataset(name, data=...)`` copies; vlen strings (``h5py.string_dtype()``) read
  back as an object array of UTF-8 bytes, a 0-d one as bytes; a 0-d number reads back as a numpy
  scalar; resizable datasets grow along their first axis and fill new rows with 0;
* attributes: a Python number reads back as a numpy scalar, a str as str, a string array as an
  object array of str; on an object created with ``track_order`` the keys come in creation order
  (a key set again moves to the end), elsewhere in name order, as HDF5 lists them;
* iteration: members of a group in creation order when it tracks order, else by name; ``visititems``
  walks the tree lexicographically, as h5py's does.

Nothing touches the disk. The layout itself stays in the writers: this module knows none of it.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Mapping
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from fpend.result import SystemTable

from .finite_rows import all_finite, copy_finite, same_memory
from .groups import GroupWriters, plan_group
from .output_file import root_attrs
from .streamed import StreamedGroup
from .values import _decode, _set_attrs


def _stored_attr(value: Any) -> Any:
    """What h5py gives back for an attribute set to ``value`` (after fpend's own conversion)."""
    if isinstance(value, str):
        return value
    if type(value) is float:  # read back as a numpy scalar of its own value
        return np.float64(value)
    if isinstance(value, bytes):
        return np.bytes_(value)
    arr = np.asarray(value)
    if arr.dtype.kind in "OU":  # vlen strings: read back as str
        texts = np.empty(arr.shape, dtype=object)
        texts.ravel()[:] = [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in arr.ravel()]
        return texts[()] if arr.ndim == 0 else texts
    if arr.ndim == 0:
        return arr[()]
    return arr.copy()


class MemoryAttributes:
    """The ``attrs`` of a memory object (see the module docstring for the key order)."""

    def __init__(self, track_order: bool) -> None:
        self._values: dict[str, Any] = {}
        self._track_order = track_order

    def __setitem__(self, key: str, value: Any) -> None:
        self._values.pop(key, None)  # HDF5 replaces an attribute: with creation order it becomes the newest
        self._values[key] = _stored_attr(value)

    def __getitem__(self, key: str) -> Any:
        return self._values[key]

    def __contains__(self, key: object) -> bool:
        return key in self._values

    def get(self, key: str, default: Any = None) -> Any:
        return self._values.get(key, default)

    def keys(self) -> list[str]:
        return list(self._values) if self._track_order else sorted(self._values)


class MemoryDimension:
    """One axis of a memory dataset: the dimension scales attached to it."""

    label = ""

    def __init__(self) -> None:
        self._scales: list[MemoryDataset] = []

    def attach_scale(self, scale: MemoryDataset) -> None:
        self._scales.append(scale)

    def __len__(self) -> int:
        return len(self._scales)

    def __getitem__(self, index: int) -> MemoryDataset:
        return self._scales[index]


class MemoryDataset:
    """A dataset held as a numpy array; a resizable one keeps spare rows (amortized growth), from
    the start as many as ``reserve`` (the rows of one HDF5 chunk: a run whose rows fit in one
    chunk then never grows, never copies its rows).

    The rows a resize adds read back as 0, as in h5py; a numeric dataset's new rows are made 0
    only when they are first read or written in part: the writers resize and then write the
    new rows whole at once (``ds[start:] = rows``), which then costs one copy and no zeros."""

    def __init__(self, name: str, array: np.ndarray, resizable: bool, reserve: int = 0, arena: Any = None) -> None:
        self.name = name
        self.attrs = MemoryAttributes(track_order=False)
        self.is_scale = False
        self._rows = array.shape[0] if array.ndim else 0
        if resizable and array.ndim and reserve > self._rows and array.dtype.kind != "O":
            shape = (reserve, *array.shape[1:])
            spare = arena.allocate(shape, array.dtype) if arena is not None else None  # (.arena.RowArena)
            if spare is None:
                spare = np.empty(shape, dtype=array.dtype)
            spare[: self._rows] = array
            array = spare
        self._buffer = array
        self._unset: tuple[int, int] | None = None  # rows [start, stop) added by a resize, not yet made 0
        self._resizable = resizable
        self._final = False  # the run is over: whole reads give a read-only view, not a copy
        self._handed: tuple | None = None  # (rows, buffer, start) last handed out by spare_rows
        self.dims = [MemoryDimension() for _ in range(array.ndim)]

    @property
    def shape(self) -> tuple[int, ...]:
        return (self._rows, *self._buffer.shape[1:]) if self._buffer.ndim else ()

    @property
    def ndim(self) -> int:
        return self._buffer.ndim

    @property
    def dtype(self) -> np.dtype:
        return self._buffer.dtype

    def _settle(self) -> None:
        """Make the rows added by the last resize 0 (they read back as 0), if still pending."""
        if self._unset is not None:
            start, stop = self._unset
            self._buffer[start:stop] = 0
            self._unset = None

    def _view(self) -> np.ndarray:
        self._settle()
        return self._buffer[: self._rows] if self._buffer.ndim else self._buffer

    def make_scale(self, name: str = "") -> None:
        self.is_scale = True

    def resize(self, shape: tuple[int, ...]) -> None:
        """Grow or shrink along the first axis (the only resize the writers do); new rows are 0."""
        shape = tuple(int(s) for s in shape)
        if not self._resizable or len(shape) != self._buffer.ndim or shape[1:] != self._buffer.shape[1:]:
            raise TypeError(f"{self.name}: only the first axis of a resizable dataset can change")
        self._settle()
        rows = shape[0]
        if rows > self._buffer.shape[0]:
            grown = np.empty((max(rows, 2 * self._buffer.shape[0]), *shape[1:]), dtype=self._buffer.dtype)
            grown[: self._rows] = self._buffer[: self._rows]
            self._buffer = grown
        if rows > self._rows:
            self._unset = (self._rows, rows)
            if self._buffer.dtype.kind == "O":  # (no spare rows: no numbers to hold back)
                self._settle()
        self._rows = rows

    def _covers_unset(self, key: Any) -> bool:
        """``key`` selects whole rows from the first row a resize added to the last one."""
        first, rest = (key[0], key[1:]) if isinstance(key, tuple) and key else (key, ())
        if not isinstance(first, slice) or any(r != slice(None) for r in rest):
            return False
        start, stop, step = first.indices(self._rows)
        return step == 1 and start <= self._unset[0] and stop >= self._unset[1]

    def finish(self) -> None:
        """No more writes: a whole read (``[()]``) then gives the values as a read-only view."""
        self._settle()
        self._final = True

    def __getitem__(self, key: Any) -> Any:
        """As h5py reads: a copy (after :meth:`finish`, a whole numeric read is a read-only
        view instead); vlen strings as UTF-8 bytes; a 0-d dataset as a scalar."""
        if self._final and key == () and self._buffer.dtype.kind != "O" and self._buffer.ndim:
            view = self._view()
            view.flags.writeable = False
            return view
        values = self._view()[key]
        if self._buffer.dtype.kind == "O":
            if isinstance(values, np.ndarray):
                out = np.empty(values.shape, dtype=object)
                out.ravel()[:] = list(values.ravel())
                return out
            return values
        if not isinstance(values, np.ndarray):
            return values  # one element: a numpy scalar
        return values[()] if values.ndim == 0 else values.copy()

    def spare_rows(self, start: int, count: int) -> np.ndarray | None:
        """The rows ``[start, start + count)`` of the dataset's own storage, writable, for rows
        that are to be appended next (``start`` is its row count) and fit in the rows it holds
        already (no growth would move them); None otherwise. Rows written there and then passed
        to :meth:`write_rows` as they lie are taken where they are, checked and not copied."""
        buffer = self._buffer
        if (self._final or not self._resizable or start != self._rows or count <= 0
                or buffer.ndim < 2 or start + count > buffer.shape[0] or buffer.dtype.kind == "O"):
            return None
        rows = buffer[start : start + count]
        self._handed = (rows, buffer, start)
        return rows

    def write_rows(self, start: int, values: np.ndarray, checked: bool = False) -> bool:
        """``self[start:] = values`` for the rows the last resize added, written whole (what the
        row writers do), and whether every value is finite: numbers in one pass that copies and
        checks them (:func:`copy_finite`, once numba is loaded in this process: a sweep's worker),
        else a copy and a check. ``values`` that are those very rows (written in place, through
        :meth:`spare_rows`) are not copied: only checked (:func:`all_finite`), unless ``checked``
        (the caller vouches that they are finite)."""
        if self._final:
            raise RuntimeError(f"{self.name}: the run is over, nothing more is written")
        if self._unset != (start, self._rows) or values.shape != (self._rows - start, *self._buffer.shape[1:]):
            self[start:] = values
            return values.dtype.kind not in "fc" or bool(np.all(np.isfinite(values)))
        target = self._buffer[start : self._rows]
        self._unset = None
        handed, self._handed = self._handed, None
        # written in place: the very rows spare_rows handed out (of this buffer, at this start), or
        # any view of the same memory
        if ((handed is not None and values is handed[0] and handed[1] is self._buffer and handed[2] == start)
                or (values.dtype == target.dtype and same_memory(values, target))):
            if checked or target.dtype.kind not in "fc":
                return True
            if target.dtype == np.float64 and target.flags.c_contiguous and "numba" in sys.modules:
                return bool(all_finite(target.reshape(-1)))
            return bool(np.all(np.isfinite(target)))
        if (values.dtype == np.float64 and target.dtype == np.float64 and values.flags.c_contiguous
                and "numba" in sys.modules):
            return bool(copy_finite(values.reshape(-1), target.reshape(-1)))
        target[...] = values
        return target.dtype.kind not in "fc" or bool(np.all(np.isfinite(target)))

    def __setitem__(self, key: Any, value: Any) -> None:
        if self._final:
            raise RuntimeError(f"{self.name}: the run is over, nothing more is written")
        if self._unset is not None and self._covers_unset(key):
            self._buffer[: self._rows][key] = value  # the new rows written whole: no zeros first
            self._unset = None
            return
        self._view()[key] = value


def _stored_data(name: str, data: Any) -> np.ndarray:
    """The array h5py would store for ``create_dataset(name, data=data)``: a copy, vlen strings as
    UTF-8 bytes; refused where h5py refuses (unicode arrays, objects that are not vlen strings)."""
    arr = np.asarray(data)
    if arr.dtype.kind == "U":
        raise TypeError(f"{name}: no conversion path for dtype {arr.dtype} (store h5py.string_dtype())")
    if arr.dtype.kind == "O":
        if h5py.check_string_dtype(arr.dtype) is None:
            raise TypeError(f"{name}: object dtype {arr.dtype} has no native HDF5 equivalent")
        stored = np.empty(arr.shape, dtype=object)
        stored.ravel()[:] = [v if isinstance(v, bytes) else str(v).encode("utf-8") for v in arr.ravel()]
        return stored
    return np.array(arr, copy=True)


def _read_back(stored: np.ndarray) -> np.ndarray:
    """What :func:`.reading._read_array` gives for a memory dataset holding ``stored`` once the run
    is over: numbers as a read-only array (a 0-d one as a fresh 0-d array), vlen strings as str."""
    if stored.dtype.kind == "O":
        return np.array(_decode(stored), dtype=str) if stored.size else stored.astype(str)
    if stored.ndim == 0:
        return np.asarray(stored[()])
    stored.flags.writeable = False
    return stored


class MemoryGroup:
    """A group: named members (groups and datasets) and attributes. ``prebuilt``: the snapshot of
    a group written whole (:meth:`MemoryOutput.write_group`), which then holds no members."""

    prebuilt: Any = None
    arena: Any = None  # the output's .arena.RowArena for its row datasets (None: the heap)

    def __init__(self, name: str, track_order: bool = False) -> None:
        self.name = name
        self.attrs = MemoryAttributes(track_order)
        self._track_order = track_order
        self._members: dict[str, MemoryGroup | MemoryDataset] = {}

    def _path(self, name: str) -> str:
        return f"{self.name}/{name}" if self.name != "/" else f"/{name}"

    def _add(self, name: str, member: MemoryGroup | MemoryDataset) -> None:
        if not name or "/" in name:
            raise ValueError(f"{self.name}: member names are plain names, got {name!r}")
        if name in self._members:
            raise ValueError(f"unable to create {self._path(name)}: name already exists")
        self._members[name] = member

    def create_group(self, name: str, track_order: bool | None = None) -> MemoryGroup:
        group = MemoryGroup(self._path(name), bool(track_order))
        group.arena = self.arena
        self._add(name, group)
        return group

    def require_group(self, name: str) -> MemoryGroup:
        member = self._members.get(name)
        if isinstance(member, MemoryGroup):
            return member
        return self.create_group(name)

    def create_dataset(self, name: str, shape: tuple[int, ...] | None = None, dtype: Any = None, data: Any = None,
                       maxshape: tuple[int | None, ...] | None = None, **storage: Any) -> MemoryDataset:
        """``data`` (copied), or ``shape`` and ``dtype`` (zeros); ``maxshape`` with None first: resizable.
        Storage options (``chunks``, ``dcpl``, ...) do not change what is stored; of a resizable
        dataset's ``chunks``, the rows of one chunk are reserved (:class:`MemoryDataset`)."""
        path = self._path(name)
        if data is not None:
            array = _stored_data(path, data)
            if dtype is not None and np.dtype(dtype) != array.dtype and array.dtype.kind != "O":
                array = array.astype(dtype)
        else:
            if shape is None or dtype is None:
                raise TypeError(f"{path}: give data, or shape and dtype")
            array = np.zeros(tuple(shape), dtype=dtype)
        resizable = maxshape is not None and len(maxshape) > 0 and maxshape[0] is None
        chunks = storage.get("chunks")
        reserve = int(chunks[0]) if resizable and isinstance(chunks, (tuple, list)) and chunks else 0
        arena = self.arena if resizable and array.ndim >= 2 else None
        if arena is not None:  # the run's rows, known in advance (MemoryOutput.expect_rows), in the arena
            reserve = arena.rows
        dataset = MemoryDataset(path, array, resizable, reserve, arena)
        self._add(name, dataset)
        return dataset

    def __contains__(self, name: object) -> bool:
        return name in self._members

    def __getitem__(self, name: str) -> MemoryGroup | MemoryDataset:
        return self._members[name]

    def get(self, name: str, default: Any = None) -> Any:
        return self._members.get(name, default)

    def keys(self) -> list[str]:
        return list(self._members) if self._track_order else sorted(self._members)

    def items(self) -> Iterator[tuple[str, MemoryGroup | MemoryDataset]]:
        for name in self.keys():
            yield name, self._members[name]

    def finish(self) -> None:
        """Mark every dataset below as written (:meth:`MemoryDataset.finish`)."""
        for member in self._members.values():
            member.finish()

    def visititems(self, func: Callable[[str, Any], Any]) -> Any:
        """Call ``func(relative name, member)`` on every member below, lexicographically (as h5py)."""

        def walk(group: MemoryGroup, prefix: str) -> Any:
            for name in sorted(group._members):
                member = group._members[name]
                result = func(prefix + name, member)
                if result is not None:
                    return result
                if isinstance(member, MemoryGroup):
                    result = walk(member, f"{prefix}{name}/")
                    if result is not None:
                        return result
            return None

        return walk(self, "")


class MemoryOutput(GroupWriters):
    """A single-run output collected in memory: what :class:`fpend.hdf5.OutputFile` would write,
    the same groups, datasets, attributes and dtypes, and no file. Pass an instance as the
    ``output`` of a command's API function (:func:`fpend.api.simulate`, ``modes``, ...), then take
    the result with :meth:`snapshot`. One instance holds one run."""

    in_memory = True  # how fpend.api tells it from a path without importing this package

    def __init__(self, keep_config_text: bool = True, keep_config_resolved: bool = True,
                 arena: Callable[[int, int], Any] | None = None) -> None:
        """``keep_config_text=False``: the root attribute ``config`` (the config as run) is left
        out, and fpend.api does not write it (a sweep point: the sweep file keeps the config once,
        in its own root, and each point's overrides as its coordinates).
        ``keep_config_resolved=False``: the same for ``config_resolved`` (a sweep point: the
        sweep file keeps the resolved config once, of the config before the points' overrides).
        ``arena``: called as ``arena(rows, width)`` by :meth:`expect_rows`, it gives the
        :class:`.arena.RowArena` the row datasets are to be laid out in, or None (the heap)."""
        self._arena_source = arena
        self.arena = None
        self._root: MemoryGroup | None = None
        self._done = False
        self.keep_config_text = keep_config_text
        self.keep_config_resolved = keep_config_resolved
        self.config_text: str | None = ""
        self.config_resolved: str | None = None
        self.system: SystemTable | None = None

    def __str__(self) -> str:
        return "<memory>"

    def provenance(self, config_text: str | None, config_resolved: str | None = None,
                   system: SystemTable | None = None) -> MemoryOutput:
        """Set what :class:`OutputFile` takes as arguments (the root attributes and ``/system``);
        ``config_text`` None: no root attribute ``config``."""
        self.config_text = None if config_text is None else str(config_text)
        self.config_resolved, self.system = config_resolved, system
        return self

    def expect_rows(self, rows: int, width: int) -> None:
        """The run will write ``rows`` rows into row datasets (resizable, 2-D) of ``width`` values
        a row in all (call before they are created): with an ``arena`` source, they are laid
        out in the arena it gives, else nothing changes. What they hold is the same either way."""
        if self._arena_source is not None and self.arena is None:
            self.arena = self._arena_source(int(rows), int(width))
            if self._root is not None:
                self._root.arena = self.arena

    def __enter__(self) -> MemoryOutput:
        if self._root is not None or self._done:
            raise RuntimeError("a MemoryOutput holds one run")
        root = MemoryGroup("/", track_order=True)
        root.arena = self.arena
        attrs = root_attrs(self.config_text or "", self.config_resolved)
        if self.config_text is None:
            del attrs["config"]
        _set_attrs(root, attrs)
        self._root = root
        if self.system is not None:
            self.write_system(self.system)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> bool:
        if exc_type is not None:
            self._root = None  # as a failed file: nothing is kept
        else:
            self._root.finish()
        self._done = True
        return False

    @property
    def h5(self) -> MemoryGroup:
        """The root of the tree (only inside the ``with`` block)."""
        if self._root is None or self._done:
            raise RuntimeError("MemoryOutput is not open; use it as a context manager")
        return self._root

    def write_group(self, name: str, coords: Mapping[str, tuple], data_vars: Mapping[str, tuple],
                    attrs: Mapping[str, Any] | None = None) -> StreamedGroup:
        """:meth:`GroupWriters.write_group`; a group written whole (nothing streamed: ``/system``,
        ``/modes``, ...) is kept as the :class:`fpend.hdf5.GroupSnapshot` its tree would read back
        as, made at once from the checked values (the same checks, conversions and order as the
        tree and its walk, :func:`.snapshot.snapshot_of`), with no dataset objects in between;
        its group in the tree stays empty (``prebuilt``)."""
        if name in self.h5:
            raise ValueError(f"the file already holds /{name}")
        from .snapshot import GroupSnapshot, Variable, _read_attrs
        from .whole_group import whole_group

        group = MemoryGroup(self.h5._path(name), track_order=True)
        snap = whole_group(group.name, coords, data_vars)
        if snap is None:  # streamed, or an entry the short route does not take: the general one
            plan = plan_group(name, coords, data_vars)
            if plan.streamed:
                return self._write_planned(name, plan, attrs)
            snap = GroupSnapshot()
            for entries, out in ((plan.coords, snap.coords), (plan.variables, snap.variables)):
                for entry in entries:
                    stored = _read_back(_stored_data(f"{group.name}/{entry.name}", entry.array))
                    out[entry.name] = Variable(entry.dims, stored, _read_attrs(entry.attrs))
        return self._add_whole(group, snap, attrs)

    def _add_whole(self, group: MemoryGroup, snap: Any, attrs: Mapping[str, Any] | None) -> StreamedGroup:
        """Add ``group`` (empty) with ``snap``, the snapshot of it written whole, and its ``attrs``."""
        from .snapshot import _memory_attrs

        if attrs:
            _set_attrs(group, attrs)
        snap.attrs = _memory_attrs(group.attrs)
        group.prebuilt = snap
        name = group.name.rsplit("/", 1)[-1]
        self.h5._add(name, group)
        return StreamedGroup(name, {})

    def write_system(self, table: SystemTable) -> None:
        """:meth:`GroupWriters.write_system`, on the short route of a group written whole from the
        layout of the last ``/system`` when ``table`` fits it (:func:`.system_group.write_system`)."""
        from .system_group import write_system

        write_system(self, table)

    def snapshot(self) -> Any:
        """The run's output as a :class:`fpend.hdf5.Snapshot` (after a clean ``with`` block)."""
        if self._root is None or not self._done:
            raise RuntimeError("MemoryOutput holds no finished run")
        from .snapshot import snapshot_of

        return snapshot_of(self._root)

