"""The journal: an append-only sidecar ``OUT.h5.journal`` of finished points.

Each finished point is appended here *before* it is done in the HDF5 file (before its status
is written there), as one record (magic, point, length, check, payload), in one system call.
Once the file has its layout, a successful point's time series (its blocks of 256 KiB or more,
some 1 MB a point) are written into the file first, each in one raw write that reaches the
operating system at once (:meth:`fpend.hdf5.SweepFile.write_time_series`), and its record
(``PNT4``) is the worker's body with their buffers left out (:func:`.transfer.leave_out`) after
the names of those datasets (``PointOutcome.in_file``): a point's megabytes are written once, not
twice, and nothing is encoded again. ``--resume`` replays such a record into the same file only;
should the file be gone or unreadable, those points run again. ``--resume`` replays the records the
HDF5 file lacks, and rebuilds the HDF5 file from the journal should it be unreadable. The journal
is removed when the sweep completes. The payload is the plain outcome (arrays, strings, numbers)
that this same program wrote, encoded as the worker sent it (:func:`.transfer.encode`: pickle
protocol 5 with the arrays' bytes beside the pickle); nothing foreign is ever unpickled.

What a record must survive, and how it is checked (README.md, "Sweeps": "Interrupts and
``--resume``"): the process is killed at any instant (Ctrl-C, SIGTERM, SIGKILL, the OOM killer, a
job's time limit). What was written is then in the operating system, which writes it out whatever
becomes of the process, so the only damage is a *torn last record*: a prefix of the record that
was being written (a write to a file is cut short by a fatal signal, never reordered). A record
``PNT3`` (this version) therefore carries its head a second time at its end, and its head holds
the CRC-32 of the body's first ``_CHECKED_BYTES`` (the encoding's header and the pickle of
everything but the arrays, or its first part when it is longer, as the layout of
:mod:`.planned` is with its coords): a torn record lacks its end (or its length runs past the end of the
file) and is dropped, with nothing after it; a foreign or misplaced one fails the CRC. A write
cut short by a full disk raises (nothing is appended after a torn record). The arrays' bytes are
not checksummed: no kill can change bytes that were written, and computing a CRC of each point's
megabyte cost more than any other step of the journal (README.md, "Cost per point"). Nothing is
fsynced, here or in the HDF5 file: a power loss or an operating-system crash may lose or damage
what the system had not yet written to disk, in the journal and in the file alike; after one,
run the sweep afresh. Journals of earlier versions are read as they were written: records
``PNT2`` (the same encoding, a CRC-32 of the whole body) and ``PNT1`` (a plain pickle).
"""

from __future__ import annotations

import errno
import hashlib
import os
import pickle
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

from .transfer import decode, encode
from .worker import PointOutcome

_MAGIC = b"FPENDJ1\n"
_RECORD = struct.Struct("<4sQQI")
_RECORD_MAGIC = b"PNT3"  # the body as .transfer.encode lays it out, then the record's head again
# u32 n, n bytes of names "group/dataset" (one a line), padding to 8, a body without their
# buffers (.transfer.leave_out), the head again
_IN_FILE_MAGIC = b"PNT4"
_CRC_MAGIC = b"PNT2"  # the same body with a CRC-32 of all of it (journals of earlier versions)
_PICKLE_MAGIC = b"PNT1"  # the body a plain pickle (journals of earlier versions)
_CHECKED_BYTES = 4096  # of a PNT3 or PNT4 payload, the CRC-32 covers this many first bytes


def _starts(pieces: list[memoryview]) -> Iterator[tuple[memoryview, int]]:
    """Each piece with its offset in the record's payload."""
    offset = 0
    for piece in pieces:
        yield piece, offset
        offset += piece.nbytes


def journal_path(output: Path) -> Path:
    return output.with_name(output.name + ".journal")


def fingerprint(*parts: str) -> str:
    """A digest of what defines a sweep (config text, overrides, dims, command): resume checks it."""
    digest = hashlib.sha256()
    for part in parts:
        digest.update(part.encode("utf-8") + b"\0")
    return digest.hexdigest()


class Journal:
    """Append finished points; read back the intact ones."""

    def __init__(self, path: Path, key: str) -> None:
        self.path = path
        self.key = key.encode("ascii")
        self._fd: int | None = None

    def _scan(self) -> Iterator[tuple[int, bytes, bytes]]:
        """(end offset, magic, payload) of every intact record, in order (first the header's end,
        with no magic); stops at a torn or foreign one."""
        header = _MAGIC + self.key + b"\n"
        try:
            f = open(self.path, "rb")
        except FileNotFoundError:
            return
        with f:
            if f.read(len(header)) != header:
                return
            pos = len(header)
            yield pos, b"", b""
            while True:
                head = f.read(_RECORD.size)
                if len(head) < _RECORD.size:
                    return
                magic, _, length, crc = _RECORD.unpack(head)
                known = magic in (_RECORD_MAGIC, _IN_FILE_MAGIC, _CRC_MAGIC, _PICKLE_MAGIC)
                payload = f.read(length) if known else b""
                if not known or len(payload) != length:
                    return
                if magic in (_RECORD_MAGIC, _IN_FILE_MAGIC):
                    body = memoryview(payload)[: length - _RECORD.size]
                    if (length < _RECORD.size or payload[length - _RECORD.size :] != head
                            or zlib.crc32(body[:_CHECKED_BYTES]) != crc):
                        return
                else:
                    body = payload
                    if zlib.crc32(body) != crc:
                        return
                pos += _RECORD.size + length
                yield pos, magic, body

    def records(self) -> Iterator[PointOutcome]:
        """The intact records of this sweep's journal, one at a time (none if absent or foreign)."""
        for _, magic, body in self._scan():
            if not body:
                continue
            in_file: tuple[tuple[str, str], ...] = ()
            if magic == _IN_FILE_MAGIC:
                size = struct.unpack_from("<I", body)[0]
                names = bytes(body[4 : 4 + size]).decode("utf-8").splitlines()
                in_file = tuple(tuple(name.rsplit("/", 1)) for name in names)  # a dataset's name has no "/"
                body = body[4 + size + (-(4 + size) % 8) :]
            outcome = pickle.loads(body) if magic == _PICKLE_MAGIC else decode(body)
            if isinstance(outcome, PointOutcome):
                if in_file:
                    outcome.in_file = in_file
                yield outcome

    def open(self, fresh: bool) -> None:
        """Open for appending; a journal kept (``fresh=False``) loses its torn tail first, and one
        of another sweep is started anew."""
        header = _MAGIC + self.key + b"\n"
        end = None
        if not fresh:
            for end, _, _ in self._scan():  # noqa: B007 (the last record's end is what is wanted)
                pass
            fresh = end is None
        if not fresh and end is not None and end < self.path.stat().st_size:
            with open(self.path, "r+b") as f:
                f.truncate(end)
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | (os.O_TRUNC if fresh else 0)
        self._fd = os.open(self.path, flags, 0o666)
        if fresh:
            os.write(self._fd, header)

    def append(self, outcome: PointOutcome, payload: bytes | memoryview | list | None = None,
               in_file: tuple[tuple[str, str], ...] = ()) -> None:
        """One record; ``payload``: the outcome already encoded (by the worker, :func:`.transfer.encode`),
        written as it is, or as pieces; ``in_file``: the datasets whose buffers the payload left out
        (:func:`.transfer.leave_out`: they are in the sweep file)."""
        self.append_many([(outcome, payload, in_file)])

    def append_many(self, items: list[tuple[PointOutcome, bytes | memoryview | list | None,
                                            tuple[tuple[str, str], ...]]]) -> None:
        """The records of several points (each ``(outcome, payload, in_file)`` as :meth:`append`
        takes them), laid end to end in one system call: the same bytes as one :meth:`append`
        after the other. A write cut short by a kill leaves a prefix of them: the records before
        the torn one are intact, the torn one is dropped on reading (see the notes above)."""
        record: list = []
        total = 0
        for outcome, payload, in_file in items:
            pieces, length = _record(outcome, payload, in_file)
            record += pieces
            total += length
        if not record:
            return
        assert self._fd is not None
        # one system call (no copy of the bodies to join them to their heads): the kernel keeps
        # the records even if this process is killed right after
        written = os.writev(self._fd, record) if len(record) <= _IOV_MAX else os.write(self._fd, b"".join(record))
        if written != total:  # a full disk: nothing may follow a torn record
            os.close(self._fd)
            self._fd = None
            raise OSError(errno.ENOSPC, f"{self.path}: the journal's record was cut short (disk full?)")

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def remove(self) -> None:
        self.close()
        self.path.unlink(missing_ok=True)


_IOV_MAX = 1024  # pieces one writev takes (Linux's IOV_MAX); more are joined first


def _record(outcome: PointOutcome, payload: bytes | memoryview | list | None,
            in_file: tuple[tuple[str, str], ...]) -> tuple[list, int]:
    """The pieces of one point's record (head, payload, head again) and its length in bytes."""
    pieces = payload if isinstance(payload, list) else [payload if payload is not None else b"".join(encode(outcome)[0])]
    pieces = [memoryview(piece).cast("B") for piece in pieces]
    magic = _RECORD_MAGIC
    if in_file:
        names = "\n".join(f"{g}/{v}" for g, v in in_file).encode("utf-8")
        lead = struct.pack("<I", len(names)) + names
        pieces = [memoryview(lead + bytes(-len(lead) % 8)), *pieces]  # the body stays aligned to 8
        magic = _IN_FILE_MAGIC
    length = sum(p.nbytes for p in pieces)
    if pieces and pieces[0].nbytes >= _CHECKED_BYTES:
        check = zlib.crc32(pieces[0][:_CHECKED_BYTES])
    else:  # the checked bytes run on into the next pieces
        check = zlib.crc32(b"".join(p[: _CHECKED_BYTES - i] for p, i in _starts(pieces) if i < _CHECKED_BYTES))
    head = _RECORD.pack(magic, outcome.point, length + _RECORD.size, check)
    return [head, *pieces, head], length + 2 * _RECORD.size
