"""The one output file of a sweep.

A sweep file holds every group and dataset of the single-run output with the swept dims first
(README.md, "Sweeps"). It is written in place, point by point, and must stay readable when
the process is killed at any instant. HDF5 corrupts a file when it dies while metadata is
being written, so every dataset is created once, before any point is written, as a contiguous
dataset allocated (and filled) at creation, and strings are fixed-length: after that, writing a
point touches raw data only, never metadata. Status is written last, after the point's data, and
the file is flushed after every batch; a point whose status is still -1 is not done.

The datasets of the layout are allocated at creation but not filled: writing a fill value into
each point's block first and its data over it later would write every byte of the file twice
(for a sweep of time series, some 1 MB a point). Instead every point that is done has every block
written: its values, or the dataset's fill value (NaN for numbers) where it has none (a failed
point, a dataset its output lacks). The values of a point not yet done (status -1) are undefined
(zeros as a rule); ``status`` and ``message`` are filled at creation (-1 and empty).

A point's large blocks (its time series) are written as it comes; its small ones (the scalars
and short arrays of ``/system`` and ``/sweep``, a few dozen of some bytes each), its message
and its status wait in memory for the next :meth:`SweepFile.flush` (or at most
``_BATCH_POINTS`` points), which writes each of them for a run of consecutive points at once:
one raw write per dataset and run instead of one per dataset and point. The points waiting are
not done in the file until then (status -1), as a point not yet flushed never was; the journal
holds them. A small block waits as the bytes it will be written as (converted when the point is
written, so no array of the caller's is kept).

Every per-point dataset but ``/sweep/status`` and ``/sweep/message`` is written past HDF5, by
``os.pwrite`` of the block's bytes at its place in the file (:mod:`.point_blocks`: the same
bytes HDF5 writes, none of its per-call work), and this object reads none of them back; status
and message go through HDF5 as before (``status()`` reads them).
"""

from __future__ import annotations

import datetime as _dt
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

import fpend
from fpend import outputs
from fpend.errors import UsageError

from .point_blocks import TEXT_BYTES as _TEXT_BYTES
from .point_blocks import PointBlock as _PointBlock
from .point_blocks import RawFile
from .point_blocks import fixed_text as _fixed_text  # noqa: F401 (the name tests use)
from .snapshot import Snapshot, _plain_attrs
from .values import SWEEP, _attr_value, _data_array, _decode, _set_attrs

_STATUS_UNDONE = -1
_SMALL_BLOCK_BYTES = 4096  # a point's block of at most this size waits for the next flush, batched
# a point's block of at least this size is written by one raw write that HDF5 hands to the
# operating system at once (its sieve buffer, which could keep a copy, holds 64 KiB)
_IN_FILE_BYTES = 256 << 10
_BATCH_POINTS = 256  # points whose small blocks may wait
_MESSAGE_BYTES = 240
_LONG_TEXT_ATTRS = {"warnings": 4 * _MESSAGE_BYTES}  # root attributes kept longer per point
_PROVENANCE = ("fpend_version", "config", "config_resolved", "created")  # kept once, in the root
_SWEEP_LIBVER = ("v108", "v108")  # superblock v2: no write-in-progress flag to clear after a crash
# units of root and group attributes that become per-point datasets
_ATTR_UNITS = {
    "solve_seconds": "s", "steps": "1", "estimated_error": "rad", "backend": "1", "period": "s",
    "growth_rate": "1/s", "stable": "1", "top_lyapunov": "1/s", "top_lyapunov_stderr": "1/s",
    "mean_square_growth_rate": "1/s", "mean_square_growth_rate_stderr": "1/s", "a": "s^-2", "b": "s^-2",
    "kinetic_ratio": "1", "mode": "1", "alpha": "1", "paths": "1", "seed": "1",
}



def _text_dtype(length: int) -> np.dtype:
    return h5py.string_dtype("utf-8", length)


def _preallocated(group: h5py.Group, name: str, shape: tuple[int, ...], dtype: Any, fill: Any,
                  filled: bool = True) -> h5py.Dataset:
    """A contiguous dataset whose storage is allocated now, so later writes touch no metadata;
    filled with ``fill`` now unless ``filled`` is False (then every point's block is written when
    the point is: see the notes above)."""
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
    if not filled:
        dcpl.set_fill_time(h5py.h5d.FILL_TIME_NEVER)
    return group.create_dataset(name, shape=shape, dtype=dtype, fillvalue=fill, dcpl=dcpl)


def _per_point_kind(value: Any) -> tuple[Any, Any] | None:
    """(dtype, fill) of a scalar attribute stored per point, or None when it is not a scalar."""
    if isinstance(value, (bool, np.bool_, int, np.integer)):
        return np.int64, 0
    if isinstance(value, (float, np.floating)):
        return np.float64, np.nan
    if isinstance(value, str):
        return _text_dtype(_TEXT_BYTES), b""
    return None


def _fill_for(dtype: np.dtype) -> tuple[Any, Any]:
    if dtype.kind == "f":
        return np.float64, np.nan
    if dtype.kind in "iub":
        return np.int64, 0
    return _text_dtype(_TEXT_BYTES), b""


class SweepFile:
    """The one output file of a sweep, written in place point by point (see the notes above).

    ``/sweep`` holds the swept coords, ``status`` (-1 until the point is done, then its exit
    status) and ``message``; every other group is the single-run group with the swept dims first.
    Scalar attributes of the single-run root (``backend``, ``solve_seconds``, ...) become datasets
    of ``/sweep``, scalar attributes of a group become datasets of that group (``NAME_attr`` where
    a dataset already has the name).
    """

    def __init__(self, path: Path, h5: h5py.File) -> None:
        self.path = path
        self.h5 = h5
        group = h5[SWEEP]
        self.dims = tuple(_decode(group.attrs["dims"]))
        self.shape = tuple(group["status"].shape)
        self._points = int(np.prod(self.shape, dtype=np.int64))
        self._coords = {name: group[name][()] for name in self.dims}
        self._layout: dict[str, dict[str, tuple[str, str]]] = {}  # group -> dataset -> (source, kind)
        self._own_coords: dict[str, dict[str, np.ndarray]] = {}
        # open datasets of the layout, each with its writer of one point's block: a point's
        # writes then cost one raw write per dataset, no lookup, no selection built anew
        self._open: dict[tuple[str, str], _PointBlock] = {}
        self._large: list[tuple[tuple[str, str], _PointBlock]] = []  # data blocks of at least _IN_FILE_BYTES
        # points written but for their small blocks, message and status: (index, {block: value}, message, status)
        self._waiting: list[tuple[tuple[int, ...], dict, str, int]] = []
        self._has_layout = "layout_point" in group.attrs  # asked at every point: kept, not read from the file
        self._raw = RawFile(path)  # the time series' writes past HDF5 (.point_blocks)
        try:
            self._read_layout()
        except BaseException:
            self._raw.close()
            raise

    # -- creating and opening

    @classmethod
    def create(cls, path: str | os.PathLike[str], config_text: str, dims: Sequence[tuple[str, np.ndarray, str]],
               attrs: Mapping[str, Any]) -> SweepFile:
        """Create the file with ``/sweep`` (status all -1), built in a temporary file and renamed into place."""
        path = Path(path)
        folder = path.parent if str(path.parent) else Path(".")
        if path.is_dir():
            raise UsageError(f"{path}: is a folder, not an output file name")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=folder)
        except OSError as err:
            raise UsageError(f"cannot write in {folder}: {err.strerror or err}") from None
        os.close(fd)
        try:
            with h5py.File(tmp, "w", libver=_SWEEP_LIBVER, track_order=True) as f:
                _set_attrs(f, {"fpend_version": fpend.__version__, "config": config_text,
                               "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), **attrs})
                group = f.create_group(SWEEP, track_order=True)
                group.attrs["dims"] = np.array([name for name, _, _ in dims], dtype=h5py.string_dtype())
                shape = tuple(len(values) for _, values, _ in dims)
                scales = _swept_coords(group, dims)
                status = _preallocated(group, "status", shape, np.int16, _STATUS_UNDONE)
                _set_attrs(status, {"units": "1", "long_name": "exit status of the point (0, 2, 3; 1 a bug; -1 not done yet)"})
                message = _preallocated(group, "message", shape, _text_dtype(_MESSAGE_BYTES), b"")
                _set_attrs(message, {"units": "1", "long_name": "one-line message of a failed point (empty on success)"})
                for ds in (status, message):
                    _attach(ds, scales, [name for name, _, _ in dims])
            outputs.apply_default_mode(Path(tmp))
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return cls.open(path)

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> SweepFile:
        """Open an existing sweep file to go on writing (raises UsageError if it is not one or unreadable)."""
        p = Path(path)
        try:
            # no lock: others may read the file while the sweep writes it (metadata never changes
            # after the layout, and a point's status is written after its data)
            f = h5py.File(p, "r+", libver=_SWEEP_LIBVER, locking=False)
        except OSError as err:
            raise UsageError(f"{p}: cannot open as HDF5: {err}") from None
        try:
            if not isinstance(f.get(SWEEP), h5py.Group) or "dims" not in f[SWEEP].attrs:
                raise UsageError(f"{p}: not an fpend sweep file (no /sweep group)")
            return cls(p, f)
        except BaseException:
            f.close()
            raise

    def close(self) -> None:
        if self.h5.id.valid:
            try:
                self._write_waiting()
            finally:
                self.h5.close()
                self._raw.close()

    def flush(self) -> None:
        """Write the points' waiting blocks, messages and statuses, and flush the file."""
        self._write_waiting()
        self.h5.flush()

    @property
    def root_attrs(self) -> dict[str, Any]:
        return _plain_attrs(self.h5)

    def coordinate(self, name: str) -> np.ndarray:
        return self._coords[name]

    def status(self) -> np.ndarray:
        """Exit status of every point (flat, C order), -1 where not done."""
        self._write_waiting()
        return np.asarray(self.h5[SWEEP]["status"][()]).reshape(-1)

    @property
    def has_layout(self) -> bool:
        return self._has_layout

    @property
    def has_time_series(self) -> bool:
        """The layout holds blocks that :meth:`write_time_series` writes."""
        return bool(self._large)

    # -- layout

    def _read_layout(self) -> None:
        for gname, group in self.h5.items():
            if not isinstance(group, h5py.Group):
                continue
            entries = {}
            for key, ds in group.items():
                if key in self.dims or not isinstance(ds, h5py.Dataset):
                    continue
                if ds.is_scale:
                    # a text coordinate (the nodes' names) comes back as bytes objects: as str, it
                    # compares equal with a point's own (numpy str) coordinate
                    values = ds.asstr()[()].astype(str) if h5py.check_string_dtype(ds.dtype) is not None else ds[()]
                    self._own_coords.setdefault(gname, {})[key] = values
                elif gname != SWEEP or key not in ("status", "message"):
                    entries[key] = (str(_decode(ds.attrs.get("fpend_source", key))),
                                    str(_decode(ds.attrs.get("fpend_kind", "data"))))
                    block = self._open[(gname, key)] = _PointBlock(ds, len(self.shape))
                    # written past HDF5 (.point_blocks): never read back through HDF5 by this process
                    block.write_raw(self._raw)
                    if entries[key][1] == "data" and block.nbytes >= _IN_FILE_BYTES:
                        self._large.append(((gname, key), block))
            self._layout[gname] = entries
        # what each point's writes and checks go through, in the layout's order (write_point, mismatch)
        self._plan = [(gname, [((gname, vname), vname, source, kind, self._open[(gname, vname)],
                                self._open[(gname, vname)].nbytes <= _SMALL_BLOCK_BYTES)
                               for vname, (source, kind) in entries.items()])
                      for gname, entries in self._layout.items()]
        self._data_shapes = {gname: [(vname, self._open[(gname, vname)].shape) for vname, (_, kind) in entries.items()
                                     if kind == "data"] for gname, entries in self._layout.items()}
        self._coord_bytes = {(gname, cname): _plain_bytes(values) for gname, coords in self._own_coords.items()
                             for cname, values in coords.items()}
        sweep = self.h5[SWEEP]
        self._status, self._message = _PointBlock(sweep["status"], len(self.shape)), _PointBlock(sweep["message"], len(self.shape))

    def create_layout(self, snapshot: Snapshot, point: int, filled: Sequence[int] = ()) -> None:
        """Create every dataset of the single-run output of ``snapshot`` with the swept dims first;
        ``filled``: points written before the layout existed (failures), whose blocks get the
        fill values (every done point has every block written: see the notes above)."""
        dims_meta = [(name, self._coords[name], str(_decode(self.h5[SWEEP][name].attrs.get("units", "1"))))
                     for name in self.dims]
        for gname, group in snapshot.groups.items():
            target = self.h5.require_group(gname)
            if gname == SWEEP:
                raise ValueError("a single-run output holds a /sweep group")
            scales = _swept_coords(target, dims_meta)
            for cname, coord in group.coords.items():
                if cname in self.dims:
                    raise UsageError(f"swept key {cname} clashes with the dim {cname!r} of /{gname}")
                ds = target.create_dataset(cname, data=_data_array(cname, coord.values))
                _set_attrs(ds, {k: v for k, v in coord.attrs.items()})
                ds.make_scale(cname)
                scales[cname] = ds
            for vname, var in group.variables.items():
                for dim, size in zip(var.dims, var.values.shape, strict=True):
                    if dim not in scales:  # an axis without a scale gets an index coordinate
                        ds = target.create_dataset(dim, data=np.arange(size, dtype=np.int64))
                        _set_attrs(ds, {"units": "1"})
                        ds.make_scale(dim)
                        scales[dim] = ds
                dtype, fill = _fill_for(var.values.dtype)
                ds = _preallocated(target, vname, self.shape + var.values.shape, dtype, fill, filled=False)
                _set_attrs(ds, {**var.attrs, "fpend_kind": "data"})
                _attach(ds, scales, list(self.dims) + list(var.dims))
            for aname, value in group.attrs.items():
                kind = _per_point_kind(value)
                if kind is None:  # arrays: kept as the layout point's attribute
                    target.attrs[aname] = _attr_value(aname, value)
                    continue
                name = aname if aname not in group.variables and aname not in scales else f"{aname}_attr"
                self._per_point_dataset(target, name, aname, kind, scales)
        sweep = self.h5[SWEEP]
        sweep_scales = {name: sweep[name] for name in self.dims}
        for aname, value in snapshot.attrs.items():
            kind = _per_point_kind(value)
            if aname in _PROVENANCE or kind is None or aname in ("status", "message"):
                continue
            if aname in _LONG_TEXT_ATTRS and isinstance(value, str):
                kind = (_text_dtype(_LONG_TEXT_ATTRS[aname]), b"")
            self._per_point_dataset(sweep, aname, aname, kind, sweep_scales, source_root=True)
        self._layout.clear()
        self._own_coords.clear()
        self._open.clear()
        self._large.clear()
        self._read_layout()
        # points done before there was a layout (failures: they need none) get their fill values
        # now, before the layout counts as made: a kill before then makes the file anew on --resume
        for done in filled:
            index = self._index(done)
            for _, entries in self._plan:
                for _, _, _, _, block, _ in entries:
                    block.write_fill(index)
        sweep.attrs["layout_point"] = int(point)
        self._has_layout = True
        self.h5.flush()

    def _per_point_dataset(self, group: h5py.Group, name: str, attr: str, kind: tuple, scales: dict,
                           source_root: bool = False) -> None:
        ds = _preallocated(group, name, self.shape, *kind, filled=False)
        where = "the root" if source_root else f"/{group.name.strip('/')}"
        _set_attrs(ds, {"units": _ATTR_UNITS.get(attr, "unknown"), "long_name": f"attribute {attr} of {where} of each point's run",
                        "fpend_source": attr, "fpend_kind": "root_attr" if source_root else "attr"})
        _attach(ds, scales, list(self.dims))

    # -- points

    def mismatch(self, snapshot: Snapshot) -> str | None:
        """Why a successful point's output does not fit the layout (None when it fits)."""
        for gname, coords in self._own_coords.items():
            group = snapshot.groups.get(gname)
            if group is None:
                continue
            for cname, values in coords.items():
                mine = group.coords.get(cname)
                if mine is not None and not _same_coordinate(mine.values, values, self._coord_bytes[(gname, cname)]):
                    return (f"its /{gname}/{cname} ({mine.values.size} values) differs from the sweep's"
                            f" ({values.size} values, from the first successful point): a key that changes the"
                            " output grid cannot be swept into one file")
            variables = group.variables
            for vname, shape in self._data_shapes.get(gname, ()):
                var = variables.get(vname)
                if var is not None and var.values.shape != shape:
                    return f"its /{gname}/{vname} has shape {var.values.shape}, unlike the sweep's"
        return None

    def _index(self, point: int) -> tuple[int, ...]:
        """The swept index of flat point ``point`` (C order)."""
        if not 0 <= point < self._points:
            raise ValueError(f"point {point} is not one of the sweep's {self._points}")
        index = []
        for size in reversed(self.shape):
            point, i = divmod(point, size)
            index.append(i)
        return tuple(reversed(index))

    def write_time_series(self, point: int, snapshot: Snapshot) -> tuple[tuple[str, str], ...]:
        """Write a successful point's blocks of at least ``_IN_FILE_BYTES`` (its time series) now,
        each in one raw write that reaches the operating system before this returns, so that a
        process killed afterwards leaves them in the file; returns their (group, dataset), for
        :meth:`write_point`'s ``written``. The point is not done until its status is written."""
        index = self._index(point)
        written = []
        for key, block in self._large:
            group = snapshot.groups.get(key[0])
            var = None if group is None else group.variables.get(key[1])
            if var is not None:
                block.write(index, var.values)
                written.append(key)
        return tuple(written)

    def write_point(self, point: int, status: int, message: str, snapshot: Snapshot | None,
                    written: tuple[tuple[str, str], ...] = ()) -> None:
        """Write one point's large datasets; its small ones, then its message and status, go with
        the next :meth:`flush` (see the notes above). Every dataset of the layout gets the point's
        block: its value, or the fill value where the point has none (a failure: all of them),
        except those ``written`` already (:meth:`write_time_series`)."""
        index = self._index(point)
        small: dict[_PointBlock, Any] = {}
        success = snapshot is not None and status == 0
        root = snapshot.attrs if success else {}
        skip = set(written)
        for gname, entries in self._plan:
            group = snapshot.groups.get(gname) if success else None
            variables, attrs = (group.variables, group.attrs) if group is not None else ({}, {})
            for key, vname, source, kind, block, waits in entries:
                if key in skip:
                    continue
                if kind == "root_attr":
                    value = root.get(source)
                elif kind == "attr":
                    value = attrs.get(source)
                else:
                    var = variables.get(vname)
                    value = None if var is None else var.values
                if waits:
                    # it waits for the next flush: its bytes of its own, for an array may view a
                    # body that the caller reuses once this returns (a shared slot of the local pool)
                    small[block] = block.stage(block.fill() if value is None else value)
                elif value is None:  # not in this point's output: the fill value
                    block.write_fill(index)
                else:
                    block.write(index, value)
        self._wait(index, small, message, status)

    def _wait(self, index: tuple[int, ...], small: dict, message: str, status: int) -> None:
        """A point written but for its small blocks (staged), message and status: they wait."""
        self._waiting.append((index, small, message, int(status)))
        if len(self._waiting) >= _BATCH_POINTS:
            self._write_waiting()

    def _write_waiting(self) -> None:
        """The waiting points' small blocks, one write per dataset and run of consecutive points
        (along the last swept dim), then their messages, then their statuses."""
        waiting, self._waiting = sorted(self._waiting, key=lambda w: w[0]), []
        if not waiting:
            return
        runs, start = [], 0
        for k in range(1, len(waiting) + 1):
            if k == len(waiting) or waiting[k][0][:-1] != waiting[k - 1][0][:-1] or waiting[k][0][-1] != waiting[k - 1][0][-1] + 1:
                runs.append(waiting[start:k])
                start = k
        for run in runs:
            first = run[0][1].keys()
            if all(small.keys() == first for _, small, _, _ in run):  # (the rule: every point the same blocks)
                for block in first:
                    block.write_staged(run[0][0], [small[block] for _, small, _, _ in run])
                continue
            for block in dict.fromkeys(block for _, small, _, _ in run for block in small):
                if all(block in small for _, small, _, _ in run):
                    block.write_staged(run[0][0], [small[block] for _, small, _, _ in run])
                else:  # some points lack it (their fill value stays): the others one by one
                    for index, small, _, _ in run:
                        if block in small:
                            block.write_staged(index, [small[block]])
        for run in runs:
            self._message.write_run(run[0][0], [message for _, _, message, _ in run])
        for run in runs:
            self._status.write_run(run[0][0], [status for _, _, _, status in run])


def _plain_bytes(values: np.ndarray) -> bytes | None:
    """The bytes of a numeric coordinate without NaN (equal bytes then mean equal values), else None."""
    values = np.asarray(values)
    if values.dtype.kind not in "biuf" or (values.dtype.kind == "f" and np.isnan(values).any()):
        return None
    return np.ascontiguousarray(values).tobytes()


def _same_coordinate(mine: np.ndarray, values: np.ndarray, stored: bytes | None) -> bool:
    """``mine`` has the shape and values of the layout's coordinate ``values`` (``np.array_equal``;
    ``stored``: its bytes, :func:`_plain_bytes`, which settle the common case of the same bytes)."""
    if mine.shape != values.shape:
        return False
    if stored is not None and mine.dtype == values.dtype and mine.tobytes() == stored:
        return True
    return bool(np.array_equal(mine, values))


def _swept_coords(group: h5py.Group, dims: Sequence[tuple[str, np.ndarray, str]]) -> dict[str, h5py.Dataset]:
    scales = {}
    for name, values, units in dims:
        arr = np.asarray(values)
        data = arr.astype(h5py.string_dtype()) if arr.dtype.kind in "US" else arr
        ds = group.create_dataset(name, data=data)
        _set_attrs(ds, {"units": units, "long_name": f"swept key {name}"})
        ds.make_scale(name)
        scales[name] = ds
    return scales


def _attach(ds: h5py.Dataset, scales: Mapping[str, h5py.Dataset], dims: Sequence[str]) -> None:
    for axis, dim in enumerate(dims):
        ds.dims[axis].attach_scale(scales[dim])
