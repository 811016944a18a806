"""Writing one point's block of a sweep file's dataset (README.md, "Sweeps"; the file's rules are
in :mod:`.sweep_file`).

Every dataset of a sweep file is contiguous and allocated at the layout, so a point's block lies
at a fixed place in the file. :class:`PointBlock` writes it with one HDF5 write whose dataspaces
are made once. A point's time series (its blocks of ``sweep_file._IN_FILE_BYTES`` or more, some
1 MB a point) are written past HDF5 altogether when they can be: a block whose bytes in the file
are the bytes of the numpy array (a number type whose file type is the in-memory type: no
conversion) goes by ``os.pwrite`` of the array at its offset in the file, through a descriptor
of the sweep file's own (:class:`RawFile`). HDF5 then never touches those datasets' raw data (no
write of them goes through its sieve buffer, which could hold a stale copy), and writes the same
bytes it would have written; what HDF5 added on top of the system call (the selection, the
type path, the vector of its I/O) is gone. The sweep file writes every per-point dataset but
``/sweep/status`` and ``/sweep/message`` this way and reads none of them back: a dataset written
past HDF5 must not be read or written through the same open file (nor through a second
``h5py.File`` of it in the same process, which shares HDF5's state), whose sieve buffer could
hold a copy of it from before; other processes read the operating system's pages, up to date.

Before the first block of a run of points is written, :class:`RawFile` asks the file system to
allocate that run's extent of the dataset (``fallocate`` with ``FALLOC_FL_KEEP_SIZE``, Linux
only; refused or unknown: nothing happens): writing into allocated blocks then costs the
writer less than filling holes of a sparse file, where the file system reserves each block as
the page cache takes it (some 0.08 ms a megabyte here). The allocation neither changes the
file's size nor a byte of it (allocated blocks read as zeros, as holes do); the disk space of at
most ``_RESERVE_BYTES`` of each time series beyond what is written is taken early.
"""

from __future__ import annotations

import os
import struct
import sys
from typing import Any

import h5py
import numpy as np

from .values import _decode

TEXT_BYTES = 64  # length of a text dataset whose dtype gives none
_RESERVE_BYTES = 16 << 20  # of each dataset written raw: the run of points allocated at once
_RESERVE_MIN_BYTES = 64 << 10  # a point's block at least this large: its dataset is allocated ahead
_KEEP_SIZE = 0x01  # FALLOC_FL_KEEP_SIZE (linux/falloc.h)


# (Python type, dtype string) -> the struct that packs such a value as numpy casts it to that dtype
_SCALARS = {(float, "<f8"): struct.Struct("<d"), (int, "<i8"): struct.Struct("<q"), (bool, "<i8"): struct.Struct("<q")}


def fixed_text(value: Any, length: int) -> bytes:
    """UTF-8 bytes of ``value`` cut to ``length`` bytes at a character boundary."""
    text = str(value).encode("utf-8")
    return text if len(text) <= length else text[:length].decode("utf-8", "ignore").encode("utf-8")


class RawFile:
    """A descriptor of the sweep file of its own, for the raw writes of large blocks."""

    def __init__(self, path: os.PathLike[str] | str) -> None:
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | getattr(os, "O_CLOEXEC", 0))
        self._fallocate = _fallocate_function()

    def write(self, data: np.ndarray, offset: int) -> None:
        """All of ``data`` (C-contiguous) at ``offset``; it has reached the operating system when
        this returns (a write cut short goes on from where it stopped; one that writes nothing,
        a full disk, raises)."""
        view = memoryview(data).cast("B")
        while view.nbytes:
            written = os.pwrite(self.fd, view, offset)
            if written <= 0:
                raise OSError(f"{self.path}: a write was cut short (disk full?)")
            view, offset = view[written:], offset + written

    def reserve(self, offset: int, length: int) -> None:
        """Allocate the file's blocks of ``length`` bytes from ``offset`` (sizes and bytes stay)."""
        if self._fallocate is not None and length > 0:
            self._fallocate(self.fd, _KEEP_SIZE, offset, length)  # its errors: nothing reserved, nothing lost

    def close(self) -> None:
        os.close(self.fd)


def _fallocate_function():
    """libc's ``fallocate`` (Linux), or None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        function = getattr(libc, "fallocate64", None) or libc.fallocate
    except (OSError, AttributeError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    function.restype = ctypes.c_int
    return function


class PointBlock:
    """Writes one point's block (``dataset[index]``, the swept axes first) of a contiguous
    dataset with one raw HDF5 write: the file dataspace and the memory dataspace of a block are
    made once, and each point only moves the selection. Values are converted as h5py converts
    them on ``dataset[index] = value`` (numpy's cast to the dataset's dtype); text is cut to the
    dataset's fixed length at a character boundary. After :meth:`write_raw` the block's writes
    go past HDF5 (see the notes above)."""

    def __init__(self, dataset: h5py.Dataset, swept: int) -> None:
        self.dataset = dataset
        self.shape = tuple(dataset.shape[swept:])  # one point's block
        self.dtype = dataset.dtype
        self.nbytes = int(np.prod(self.shape, dtype=np.int64)) * dataset.dtype.itemsize
        text = dataset.dtype.kind in "SOU" or h5py.check_string_dtype(dataset.dtype) is not None
        self.text_bytes = (dataset.dtype.itemsize or TEXT_BYTES) if text else None
        self._count = (1,) * swept + self.shape
        self._tail = (0,) * len(self.shape)
        self._id = dataset.id
        self._file_space = self._id.get_space()
        self._memory_space = h5py.h5s.create_simple(self._count)
        # text goes with the file's own string type (the bytes are stored as they are), numbers
        # with the type of the dataset's dtype (no conversion)
        self._memory_type = self._id.get_type() if self.text_bytes is not None else h5py.h5t.py_create(self.dtype)
        self._fill = dataset.fillvalue
        self._raw: RawFile | None = None
        self._offset = 0  # of the dataset in the file (raw writes)
        self._strides = tuple(int(np.prod(dataset.shape[k + 1 : swept], dtype=np.int64)) for k in range(swept))
        self._points = int(np.prod(dataset.shape[:swept], dtype=np.int64))
        self._reserved: set[int] = set()  # runs of _RESERVE_BYTES allocated
        # Python number type -> its packing into this dtype (:data:`_SCALARS`), looked up once
        self._scalars = {kind: packer for (kind, dtype), packer in _SCALARS.items() if dtype == self.dtype.str}

    def write_raw(self, raw: RawFile) -> bool:
        """Write this block past HDF5 from now on, through ``raw``, when its bytes in the file are
        those of the array (see the notes above); returns whether it does."""
        offset = self._id.get_offset()
        plist = self._id.get_create_plist()
        if self.text_bytes is not None:  # fixed-length text goes with the file's own type: as it is
            same_bytes = self.dtype.kind == "S" and self.dtype.itemsize == self.text_bytes
        else:  # numbers: when the file's type is the array's (no conversion)
            same_bytes = (self.dtype.kind in "iuf" and self.dtype.isnative
                          and self._id.get_type().equal(self._memory_type))
        if (not same_bytes or offset is None or plist.get_layout() != h5py.h5d.CONTIGUOUS or plist.get_nfilters()
                or not hasattr(os, "pwrite")):
            return False
        self._raw, self._offset = raw, int(offset)
        return True

    def fill(self) -> Any:
        """The block written where a point has no value: the dataset's fill value (text: empty)."""
        if self.text_bytes is not None:
            empty = str(_decode(self._fill))
            return empty if not self.shape else np.full(self.shape, empty, dtype=object)
        return np.full(self.shape, self._fill, dtype=self.dtype)

    def _block(self, value: Any) -> np.ndarray:
        """One point's value as the block that is written (the conversions of ``dataset[index] = value``)."""
        if self.text_bytes is not None:
            size = self.text_bytes
            if np.ndim(value) == 0:
                value = fixed_text(value, size)
            else:
                value = [fixed_text(v, size) for v in np.ravel(value)]
            return np.array(value, dtype=f"S{size}").reshape(self.shape)
        return np.asarray(value, dtype=self.dtype).reshape(self.shape)

    def _text(self, value: Any) -> bytes:
        """The bytes of :meth:`_block` of a text value (each item cut, then padded with NULs to
        the fixed length, as numpy's ``S`` arrays hold them), without the array."""
        size = self.text_bytes
        items = [value] if np.ndim(value) == 0 else np.ravel(value)
        if len(items) != self.nbytes // size:
            raise ValueError(f"{len(items)} text values for a block of shape {self.shape}")
        return b"".join(fixed_text(v, size).ljust(size, b"\0") for v in items)

    def write(self, index: tuple[int, ...], value: Any) -> None:
        if self._raw is not None:
            self._write_raw(index, self._text(value) if self.text_bytes is not None
                            else np.ascontiguousarray(self._block(value)))
            return
        block = np.ascontiguousarray(self._block(value).reshape(self._count))
        self._file_space.select_hyperslab(index + self._tail, self._count)
        self._id.write(self._memory_space, self._file_space, block, mtype=self._memory_type)

    def _write_raw(self, index: tuple[int, ...], blocks: np.ndarray | bytes) -> None:
        """``blocks``: the bytes of consecutive points' blocks from ``index`` on (C order)."""
        point = sum(i * s for i, s in zip(index, self._strides, strict=True))
        if self.nbytes >= _RESERVE_MIN_BYTES:
            per_run = max(1, _RESERVE_BYTES // self.nbytes)
            for run in range(point // per_run, (point + len(memoryview(blocks).cast("B")) // self.nbytes - 1) // per_run + 1):
                if run not in self._reserved:
                    self._reserved.add(run)
                    first = run * per_run
                    self._raw.reserve(self._offset + first * self.nbytes,
                                      (min(first + per_run, self._points) - first) * self.nbytes)
        self._raw.write(blocks, self._offset + point * self.nbytes)

    def write_fill(self, index: tuple[int, ...]) -> None:
        """The fill value over one point's block."""
        self.write(index, self.fill())

    def stage(self, value: Any) -> Any:
        """``value`` kept for a later :meth:`write_staged`, in a form of its own (an array may view
        memory that its owner reuses): on the raw route the bytes of its block (converted now, as
        :meth:`write` converts), else a copy of it."""
        if self._raw is None:
            return value.copy() if isinstance(value, np.ndarray) else value
        if self.text_bytes is not None:
            if type(value) is str and not self.shape:  # (the common case, without numpy)
                return fixed_text(value, self.text_bytes).ljust(self.text_bytes, b"\0")
            return self._text(value)
        if type(value) is np.ndarray and value.shape == self.shape and value.dtype == self.dtype:
            return value.tobytes()  # (nothing to convert: its bytes in C order)
        scalar = self._scalars.get(type(value)) if not self.shape else None
        if scalar is not None:  # a Python number into its own kind (numpy's cast of it is its bytes)
            try:
                return scalar.pack(value)
            except struct.error:  # out of range: numpy says what it says
                pass
        return np.ascontiguousarray(self._block(value)).tobytes()

    def write_staged(self, index: tuple[int, ...], staged: list[Any]) -> None:
        """The staged values (:meth:`stage`) of consecutive points from ``index`` on along the
        last swept axis, in one write (none for a block of no bytes: a dataset of an empty
        axis, which HDF5 stores no data of, and which cannot be written past it)."""
        if not self.nbytes:
            return
        if self._raw is not None:
            self._write_raw(index, staged[0] if len(staged) == 1 else b"".join(staged))
        else:
            self.write_run(index, staged)

    def write_run(self, index: tuple[int, ...], values: list[Any]) -> None:
        """The blocks of consecutive points from ``index`` on along the last swept axis, in one write."""
        if len(values) == 1:
            self.write(index, values[0])
            return
        if self._raw is not None and self.text_bytes is not None:
            self._write_raw(index, b"".join(self._text(v) for v in values))
            return
        count = self._count[: len(index) - 1] + (len(values),) + self.shape
        if self.text_bytes is None:  # numbers: one conversion of them all, as of each one
            blocks = np.asarray(values, dtype=self.dtype)
        else:
            blocks = np.stack([self._block(v) for v in values])
        blocks = np.ascontiguousarray(blocks.reshape(count))
        if self._raw is not None:  # consecutive points along the last swept axis: consecutive in the file
            self._write_raw(index, blocks)
            return
        self._file_space.select_hyperslab(index + self._tail, count)
        self._id.write(h5py.h5s.create_simple(count), self._file_space, blocks, mtype=self._memory_type)
