"""The local pool's shared slots (fpend/sweep/transfer.py, SharedSlots and its free list): a worker
takes the lowest free slot, so that a sweep keeps reusing the same few slots, whose pages stay
mapped in the worker and the parent, instead of meeting a slot never used before (a page fault on
each of its 4 KiB pages) at each of its first points; the bodies they carry, and the sweep file,
are unchanged."""

from __future__ import annotations

import multiprocessing

import numpy as np

from fpend.sweep import transfer
from fpend.sweep.transfer import SharedSlots, decode, encode


def _slots(count: int) -> SharedSlots:
    slots = SharedSlots(multiprocessing.get_context("spawn"))
    slots.offer(1 << 20, count)
    return slots


def test_a_worker_takes_the_lowest_free_slot_and_none_when_all_are_taken():
    slots = _slots(9)
    try:
        assert slots.count == 9 and slots.slot_bytes * 9 <= transfer._MAX_SLOTS_BYTES
        length = 1 << 20
        assert [slots.take(length) for _ in range(3)] == [0, 1, 2]
        slots.release(1)
        slots.release(0)
        assert slots.take(length) == 0 and slots.take(length) == 1 and slots.take(length) == 3
        assert slots.take(slots.slot_bytes + 1) is None  # too large: inline, and the slot stays free
        assert [slots.take(length) for _ in range(5)] == [4, 5, 6, 7, 8]
        assert slots.take(length) is None  # none free: inline
        assert slots.take(100) is None  # small bodies go inline
    finally:
        slots.close()


def test_points_in_turn_reuse_the_first_slots_and_their_bodies_come_back_unchanged():
    slots = _slots(9)
    used = set()
    rng = np.random.default_rng(3)
    try:
        held = []
        for point in range(12):  # the worker writes a point while the parent holds the one before
            values = rng.standard_normal((3001, 20))
            pieces, length = encode({"point": point, "angle": values})
            index = slots.take(length)
            assert index is not None
            used.add(index)
            slots.write(index, pieces)
            held.append((index, length, values))
            if len(held) == 2:
                index, length, values = held.pop(0)
                back = decode(slots.view(index, length))
                assert back["angle"].tobytes() == values.tobytes()
                del back
                slots.release(index)
        assert used == {0, 1}  # the two in use at once, never a fresh one
    finally:
        slots.close()


def test_a_fast_sweep_that_reuses_its_slots_writes_each_point_its_own_small_datasets(tmp_path, monkeypatch):
    """A point's small datasets (``/system``, a few bytes each) wait in the parent for the next
    flush while its slot is already free again and rewritten by the next points: they must be the
    point's own values, not what the slot holds by the time of the flush (same bits as a sweep
    whose bodies all come inline)."""
    import h5py
    from test_sweep import assert_same_bits, datasets
    from test_sweep_transfer import LONG_CHAIN

    from fpend.sweep import spec
    from fpend.sweep.runner import SweepRequest, run_sweep

    config = tmp_path / "long.toml"
    config.write_text(LONG_CHAIN)
    dims = [spec.grid_dim("element.0.stiffness=1:4:13")]
    shared = run_sweep(SweepRequest(config, dims, workers=1, output=tmp_path / "shared.h5"))
    assert shared.timing["shared_points"] == 13  # every body came in a slot
    with h5py.File(tmp_path / "shared.h5", "r") as f:
        assert (f["sweep/status"][()] == 0).all()
        swept = f["sweep/element.0.stiffness"][()]
        assert f["system/stiffness"][()][:, 0].tobytes() == swept.tobytes()
    monkeypatch.setattr(transfer, "_MIN_SLOT_BYTES", 1 << 40)  # no slots: every body inline
    run_sweep(SweepRequest(config, dims, workers=1, output=tmp_path / "inline.h5"))
    assert_same_bits(datasets(tmp_path / "shared.h5"), datasets(tmp_path / "inline.h5"))
