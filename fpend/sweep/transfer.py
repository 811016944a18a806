"""How a point's outcome travels from its worker to the parent and into the journal.

A :class:`.worker.PointOutcome` holds about 1 MB of numpy arrays for a typical point. It is
pickled once, in the worker, with pickle protocol 5 and its arrays *out of band*: a small pickle
of everything else (``meta``) and the arrays' raw bytes beside it, never copied into the pickle
(:func:`encode`). The record body that the journal stores is exactly those pieces laid end to end:

    u64 len(meta) | u32 k | k x u64 len(buffer i) | meta | pad | buffer 0 | pad | ... | buffer k-1 | pad

(pads to 8 bytes, so that the arrays read back from a body are aligned). :func:`decode` reads the
arrays back as views into the body, with no copy.

On the local pool the bytes do not go through the pool's pipe either: the parent shares a memory
file (``memfd``) cut into slots with its workers (:class:`SharedSlots`); a worker takes a free slot,
writes the body there, and sends back only the slot's number (:class:`.worker.PackedOutcome`); the
parent journals and writes the point from the slot and hands the slot back. A body that does not
fit, or finds no free slot, or runs on another executor (dask, in-process), travels inline as
bytes, the same body.
"""

from __future__ import annotations

import io
import mmap
import os
import pickle
import struct
import tempfile
from typing import Any

_ALIGN = 8
_HEAD = struct.Struct("<QI")
_MIN_SLOT_BYTES = 64 << 10  # smaller bodies travel inline: a slot's round trip would cost more
_MAX_SLOTS_BYTES = 256 << 20  # the shared file never grows past this (fewer slots instead)


def _padding(length: int) -> int:
    return -length % _ALIGN


_DTYPES: dict[str, Any] = {}  # dtype strings of the bodies read -> numpy dtypes (a few: at most _DTYPES_KEPT)
_DTYPES_KEPT = 64


def _array(data: Any, dtype: str, shape: tuple[int, ...]) -> Any:
    """A numeric array of ``dtype`` and ``shape``: a view into ``data`` (its out-of-band buffer
    in the body), no copy. (The array over the buffer is made in one call, its dtype parsed once
    per dtype string: a point's two dozen arrays are read at every point.)"""
    kind = _DTYPES.get(dtype)
    if kind is None:
        kind = _dtype(dtype)
    return _NDARRAY(shape, kind, data)


_NDARRAY: Any = None  # numpy.ndarray, once the first dtype is made (numpy is not imported with this module)


def _dtype(text: str) -> Any:
    """The numpy dtype of ``text``, kept in ``_DTYPES`` while there is room."""
    global _NDARRAY
    import numpy as np

    _NDARRAY = np.ndarray
    kind = np.dtype(text)
    if len(_DTYPES) < _DTYPES_KEPT:
        _DTYPES[text] = kind
    return kind


class _Pickler(pickle.Pickler):
    """Pickle protocol 5 with each numeric array as (out-of-band buffer, dtype string, shape),
    rebuilt by :func:`_array`: numpy's own reduction pickles each array's dtype as an object
    and rebuilds it through more calls, which for the few dozen small arrays of a point cost more
    than their bytes; a text array (fixed-width unicode, such as ``/system/kind``) goes the same
    way, its characters as its bytes. Arrays it does not take (objects, records, not
    C-contiguous) are numpy's, as before (in band when not contiguous). A snapshot's :class:`fpend.hdf5.Variable`
    is reduced here too, as its own ``__reduce__`` does (the same pickle), in one call instead of
    two (this hook is asked first for every object that is not a plain container or atom)."""

    def reducer_override(self, obj: Any) -> Any:
        kind = type(obj)
        if kind is _ndarray:
            dtype = obj.dtype
            if dtype.kind not in "biufcU" or dtype.names is not None or not obj.flags.c_contiguous:
                return NotImplemented
            return _array, (pickle.PickleBuffer(obj), dtype.str, obj.shape)
        if kind is _Variable:
            return _Variable, (obj.dims, obj.values, obj.attrs)
        return NotImplemented


_ndarray: Any = None  # numpy.ndarray and fpend.hdf5.Variable, set by the first encode (imported lazily)
_Variable: Any = None


def encode(obj: Any) -> tuple[list[Any], int]:
    """The record body of ``obj`` as pieces (bytes and memoryviews of its arrays) and its length."""
    global _ndarray, _Variable
    if _Variable is None:
        import numpy as np

        from fpend.hdf5.snapshot import Variable

        _ndarray, _Variable = np.ndarray, Variable
    buffers: list[pickle.PickleBuffer] = []
    sink = io.BytesIO()
    _Pickler(sink, protocol=5, buffer_callback=buffers.append).dump(obj)
    return body_pieces(sink.getvalue(), [b.raw() for b in buffers])


def body_pieces(meta: bytes, raws: list[Any]) -> tuple[list[Any], int]:
    """The record body of a meta pickle and its out-of-band buffers (``raws``, memoryviews of
    bytes) as pieces, and its length (the layout in the notes above)."""
    sizes = [r.nbytes for r in raws]
    head = _HEAD.pack(len(meta), len(raws)) + struct.pack(f"<{len(raws)}Q", *sizes)
    pieces: list[Any] = [head, meta]
    length = len(head) + len(meta)
    pad = -length % _ALIGN
    if pad:
        pieces.append(_ZEROS[:pad])
        length += pad
    for raw, size in zip(raws, sizes):
        pieces.append(raw)
        length += size
        pad = -length % _ALIGN
        if pad:
            pieces.append(_ZEROS[:pad])
            length += pad
    return pieces, length


_ZEROS = bytes(_ALIGN)  # the padding's bytes


_LEFT_OUT = 1 << 63  # a buffer's length with this bit: the buffer is left out of the body (:func:`leave_out`)


def _spans(view: memoryview) -> tuple[memoryview, list[tuple[int, int, bool]]]:
    """The meta pickle of a body and (offset, length, left out) of each of its buffers."""
    meta, spans, _ = _layout(view)
    return meta, spans


def _layout(view: memoryview) -> tuple[memoryview, list[tuple[int, int, bool]], int]:
    """:func:`_spans` and the end of the body (past its last buffer's padding)."""
    meta_length, count = _HEAD.unpack_from(view, 0)
    lengths = struct.unpack_from(f"<{count}Q", view, _HEAD.size)
    pos = _HEAD.size + 8 * count
    meta = view[pos : pos + meta_length]
    pos += meta_length
    pos += -pos % _ALIGN
    spans = []
    for length in lengths:
        if length & _LEFT_OUT:
            spans.append((pos, length & ~_LEFT_OUT, True))
        else:
            spans.append((pos, length, False))
            pos += length + (-length % _ALIGN)  # (pos is aligned)
    return meta, spans, pos


def body_layout(body: bytes | memoryview) -> tuple[memoryview, list[tuple[int, int, bool]], int]:
    """The layout of a record body (its meta pickle, the (offset, length, left out) of each
    buffer, its end), as :func:`decode_laid_out` reads it."""
    return _layout(memoryview(body).cast("B"))


def decode(body: bytes | memoryview) -> Any:
    """The object of a record body (:func:`encode`); its arrays are views into ``body`` (those
    left out of it, :func:`leave_out`, are zeros of their size)."""
    return decode_laid_out(body)[0]


def decode_laid_out(body: bytes | memoryview, laid_out: tuple | None = None) -> tuple[Any, tuple]:
    """:func:`decode`, and the body's layout as read on the way (its meta pickle, the (offset,
    length, left out) of each buffer, its end), for :func:`leave_out` of the same body
    (``laid_out``: that layout, read already by :func:`body_layout`)."""
    view = memoryview(body)
    if laid_out is None:
        laid_out = _layout(view)
    buffers = [bytearray(length) if left_out else view[pos : pos + length] for pos, length, left_out in laid_out[1]]
    return pickle.loads(laid_out[0], buffers=buffers), laid_out


def leave_out(body: bytes | memoryview, arrays: list[Any], laid_out: tuple | None = None) -> list[Any] | None:
    """The pieces of ``body`` without the buffers of ``arrays`` (arrays :func:`decode` gave as
    views into it), each marked as left out: its length stays in the header, with the bit
    ``_LEFT_OUT``, and :func:`decode` gives zeros in its place. None when an array is not one of
    the body's buffers. ``laid_out``: the body's layout as :func:`decode_laid_out` read it
    (else it is read again)."""
    view = memoryview(body).cast("B")
    meta, spans, end = laid_out if laid_out is not None else _layout(view)
    start = _address(view)
    offsets = {pos: index for index, (pos, _, left_out) in enumerate(spans) if not left_out}
    drop = set()
    for array in arrays:
        index = offsets.get(array.ctypes.data - start) if array.nbytes else None
        if index is None or spans[index][1] != array.nbytes:
            return None
        drop.add(index)
    return leave_out_buffers(view, drop, (meta, spans, end))


def leave_out_buffers(body: bytes | memoryview, drop: set[int], laid_out: tuple) -> list[Any]:
    """:func:`leave_out` of the buffers numbered ``drop`` (counted from 0) of ``body``, whose
    layout is ``laid_out`` (as :func:`decode_laid_out` read it)."""
    view = memoryview(body).cast("B")
    meta, spans, end = laid_out
    lengths = [length | _LEFT_OUT if left_out or index in drop else length
               for index, (_, length, left_out) in enumerate(spans)]
    head = _HEAD.pack(len(meta), len(spans)) + struct.pack(f"<{len(spans)}Q", *lengths)
    # the rest of the body as it lies, in the runs between the buffers left out: every buffer
    # starts aligned and is padded with zeros to the alignment, so without one (and its padding)
    # the next one is as aligned as before, and its padding the same
    pieces: list[Any] = [head]
    cursor = len(head)
    for index in sorted(drop):
        pos, size, _ = spans[index]
        if pos > cursor:
            pieces.append(view[cursor:pos])
        cursor = pos + size + (-size % _ALIGN)
    if end > cursor:
        pieces.append(view[cursor:end])
    return pieces


def _address(view: memoryview) -> int:
    import numpy as np

    return np.frombuffer(view, dtype=np.uint8).ctypes.data if view.nbytes else 0


class SharedSlots:
    """A memory file shared by the parent and its local pool's workers, cut into equal slots.

    The parent creates it before the pool (the workers get its descriptor as they are spawned),
    and sizes it once the points are validated (:meth:`offer`): it then puts every slot's
    number on ``free``. A worker :meth:`take` s a free slot (never waiting: without one its
    outcome goes inline), writes a body there (:meth:`write`); the parent reads it
    (:meth:`view`) and :meth:`release` s the slot when the point is in the journal and the file.
    The slot's number goes to the parent through the pool's result pipe and back through the
    free list (:class:`_FreeSlots`, under a lock), which order one process's writes into the slot before the
    other's reads.
    """

    def __init__(self, context: Any) -> None:
        if hasattr(os, "memfd_create"):
            self.fd = os.memfd_create("fpend-sweep-slots", os.MFD_CLOEXEC)
        else:  # an unlinked temporary file: nothing to clean up, whatever kills the processes
            self._file = tempfile.TemporaryFile()  # noqa: SIM115  (open as long as the slots)
            self.fd = self._file.fileno()
        self.free = _FreeSlots(context)
        self.slot_bytes = 0
        self.count = 0
        self._map: mmap.mmap | None = None

    # -- both sides

    def __reduce__(self):
        from multiprocessing.reduction import DupFd

        return _rebuild_slots, (DupFd(self.fd), self.free)

    def _mapped(self) -> mmap.mmap:
        size = os.fstat(self.fd).st_size
        if self._map is None or len(self._map) < size:
            self._map = mmap.mmap(self.fd, size)
        return self._map

    # -- the parent

    def offer(self, body_bytes: int, count: int) -> None:
        """Size the file for ``count`` slots of bodies up to ``body_bytes`` (with a margin) and
        make them free; nothing when bodies are small (they go inline)."""
        if body_bytes < _MIN_SLOT_BYTES or self.count:
            return
        slot = -(-int(1.25 * body_bytes + (64 << 10)) // mmap.PAGESIZE) * mmap.PAGESIZE
        count = min(count, _MAX_SLOTS_BYTES // slot, _FreeSlots.CAPACITY)
        if count < 1:
            return
        os.ftruncate(self.fd, slot * count)
        self.slot_bytes, self.count = slot, count
        for index in range(count):
            self.free.put((index, slot))

    def view(self, index: int, length: int, offset: int = 0) -> memoryview:
        """The body in slot ``index``, ``offset`` bytes from its start (valid until the slot is released)."""
        start = index * self.slot_bytes + offset
        return memoryview(self._mapped())[start : start + length]

    def release(self, index: int) -> None:
        self.free.put((index, self.slot_bytes))

    def close(self) -> None:
        """Close the parent's descriptor (the mapping goes when no view is left)."""
        self.free.close()
        if getattr(self, "_file", None) is not None:
            self._file.close()
        else:
            os.close(self.fd)

    # -- a worker

    def take(self, length: int) -> int | None:
        """A free slot for a body of ``length`` bytes, or None (then the body goes inline)."""
        if length < _MIN_SLOT_BYTES:
            return None
        item = self.free.get_nowait()
        if item is None:
            return None
        index, slot = item
        if length > slot:
            self.free.put((index, slot))
            return None
        self.slot_bytes = slot
        return index

    def region(self, index: int) -> memoryview:
        """The whole of slot ``index`` (taken by :meth:`take`), writable: a worker may build a body's
        arrays in place there (:func:`.stages.pack_outcome`)."""
        start = index * self.slot_bytes
        return memoryview(self._mapped())[start : start + self.slot_bytes]

    def write(self, index: int, pieces: list[Any], offset: int = 0) -> None:
        """Lay ``pieces`` end to end from ``offset`` bytes into slot ``index`` (taken by :meth:`take`)."""
        target = memoryview(self._mapped())
        pos = index * self.slot_bytes + offset
        for piece in pieces:
            size = len(piece) if isinstance(piece, bytes) else piece.nbytes
            target[pos : pos + size] = piece
            pos += size
        target.release()


class _FreeSlots:
    """The free slots: for each slot number its size when it is free, else 0, in memory shared
    by the parent and the workers, under a lock; a worker takes the lowest free number, never
    waiting.

    Lowest first, so that a sweep keeps reusing the same few slots (as many as are in use at
    once), whose pages stay mapped in the worker and the parent: a slot used for the first time
    costs its writer a page fault on each of its 4 KiB pages, and its reader again (some 1 ms a
    point on a virtual machine), which slots handed out in turn met at each of a sweep's first
    points. The lock orders one process's writes into a slot before the other's reads, as the
    result pipe does the other way."""

    CAPACITY = 4096  # slot numbers (the shared file's size limit allows fewer: 256 MiB / 144 KiB)

    def __init__(self, context: Any) -> None:
        self._sizes = context.RawArray("q", self.CAPACITY)
        self._lock = context.Lock()
        self._view = None

    def __getstate__(self) -> dict:
        return {"_sizes": self._sizes, "_lock": self._lock}

    def __setstate__(self, state: dict) -> None:
        self._sizes, self._lock, self._view = state["_sizes"], state["_lock"], None

    def _array(self) -> Any:
        if self._view is None:
            import numpy as np

            self._view = np.frombuffer(self._sizes, dtype=np.int64)
        return self._view

    def put(self, item: tuple[int, int]) -> None:
        index, size = item
        with self._lock:
            self._array()[index] = size

    def get_nowait(self) -> tuple[int, int] | None:
        if not self._lock.acquire(False):  # another process is at the list: go inline this time
            return None
        try:
            sizes = self._array()
            index = int((sizes > 0).argmax())  # the lowest free number (0 when none is free)
            size = int(sizes[index])
            if size <= 0:
                return None
            sizes[index] = 0
            return index, size
        finally:
            self._lock.release()

    def close(self) -> None:
        self._view = None


def _rebuild_slots(duplicated: Any, free: Any) -> SharedSlots:
    slots = SharedSlots.__new__(SharedSlots)
    slots.fd = duplicated.detach()
    slots.free = free
    slots.slot_bytes = slots.count = 0
    slots._map = None
    return slots
