"""The local pool's shared slots are mapped with their pages already in place (fpend/sweep/transfer.py,
SharedSlots._mapped): the first points of a sweep, each handed a slot never used before, must not
fault on every 4 KiB page of it in the worker and again in the parent."""

from __future__ import annotations

import ctypes
import multiprocessing
import sys

import numpy as np
import pytest

from fpend.sweep.transfer import SharedSlots, decode, encode

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/smaps (Linux)")


def _resident_bytes(address: int) -> int:
    """Rss of the mapping of this process that holds ``address`` (from /proc/self/smaps)."""
    inside = False
    with open("/proc/self/smaps") as smaps:
        for line in smaps:
            head = line.split()[0]
            if "-" in head and all(c in "0123456789abcdef-" for c in head):
                start, stop = (int(x, 16) for x in head.split("-"))
                inside = start <= address < stop
            elif inside and head == "Rss:":
                return int(line.split()[1]) * 1024
    raise AssertionError("no mapping holds the slots")


def test_the_slots_are_resident_as_soon_as_they_are_mapped_and_carry_bodies_unchanged():
    slots = SharedSlots(multiprocessing.get_context("spawn"))
    try:
        slots.offer(1 << 20, 4)
        assert slots.count == 4
        mapping = slots._mapped()
        address = ctypes.addressof(ctypes.c_char.from_buffer(mapping))
        # every page of every slot is in place before anything is written into it
        assert _resident_bytes(address) >= slots.count * slots.slot_bytes
        # and a body written into each slot in turn reads back the same (bits and all)
        rng = np.random.default_rng(7)
        for _ in range(slots.count):
            values = rng.standard_normal((3001, 20))
            pieces, length = encode({"angle": values, "label": "x"})
            index = slots.take(length)
            assert index is not None
            slots.write(index, pieces)
            back = decode(slots.view(index, length))
            assert back["label"] == "x" and back["angle"].tobytes() == values.tobytes()
            del back
    finally:
        slots.close()
