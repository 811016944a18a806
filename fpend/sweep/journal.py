"""The journal: an append-only sidecar ``OUT.h5.journal`` of finished points.

Each finished point is appended here *before* it is written into the HDF5 file, as one record
(magic, point, length, CRC-32, payload). A process killed at any instant leaves at worst a torn
last record, which the reader drops by its length or checksum. ``--resume`` replays the records
the HDF5 file lacks, and rebuilds the HDF5 file from the journal should it be unreadable. The
journal is removed when the sweep completes. The payload is the plain outcome (arrays, strings,
numbers) that this same program wrote, encoded as the worker sent it (:func:`.transfer.encode`:
pickle protocol 5 with the arrays' bytes beside the pickle; records of magic ``PNT1``, from
earlier versions, hold a plain pickle); nothing foreign is ever unpickled.
"""

from __future__ import annotations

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
_RECORD_MAGIC = b"PNT2"  # the body as .transfer.encode lays it out
_PICKLE_MAGIC = b"PNT1"  # the body a plain pickle (journals of earlier versions)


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
                known = magic in (_RECORD_MAGIC, _PICKLE_MAGIC)
                body = f.read(length) if known else b""
                if not known or len(body) != length or zlib.crc32(body) != crc:
                    return
                pos += _RECORD.size + length
                yield pos, magic, body

    def records(self) -> Iterator[PointOutcome]:
        """The intact records of this sweep's journal, one at a time (none if absent or foreign)."""
        for _, magic, body in self._scan():
            if body:
                outcome = decode(body) if magic == _RECORD_MAGIC else pickle.loads(body)
                if isinstance(outcome, PointOutcome):
                    yield outcome

    def open(self, fresh: bool) -> None:
        """Open for appending; a journal kept (``fresh=False``) loses its torn tail first, and one
        of another sweep is started anew."""
        header = _MAGIC + self.key + b"\n"
        end = None
        if not fresh:
            for end, _, _ in self._scan():
                pass
            fresh = end is None
        if not fresh and end is not None and end < self.path.stat().st_size:
            with open(self.path, "r+b") as f:
                f.truncate(end)
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | (os.O_TRUNC if fresh else 0)
        self._fd = os.open(self.path, flags, 0o666)
        if fresh:
            os.write(self._fd, header)

    def append(self, outcome: PointOutcome, payload: bytes | memoryview | None = None, crc: int | None = None) -> None:
        """One record; ``payload``: the outcome already encoded (by the worker, :func:`.transfer.encode`),
        written as it is, and ``crc`` its CRC-32 when the worker computed it."""
        body = payload if payload is not None else b"".join(encode(outcome)[0])
        if crc is None:
            crc = zlib.crc32(body)
        head = _RECORD.pack(_RECORD_MAGIC, outcome.point, len(body), crc)
        assert self._fd is not None
        # one system call (no copy of the body to join it to its head): the kernel keeps the
        # record even if this process is killed right after
        os.writev(self._fd, [head, body])

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def remove(self) -> None:
        self.close()
        self.path.unlink(missing_ok=True)
