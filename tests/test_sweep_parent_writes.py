"""The sweep parent's per-point work (fpend/hdf5/point_blocks.py, fpend/hdf5/sweep_file.py,
fpend/sweep/transfer.py, fpend/sweep/journal.py): the blocks written past HDF5 hold what h5py's
own writes hold, a sweep file so written reads back as one written through HDF5 alone, the
journal's records and the bodies they keep are the documented bytes, and the shortcuts of the
per-point checks decide as the plain comparisons do."""

from __future__ import annotations

import os
import struct
import zlib

import h5py
import numpy as np
import pytest
from test_sweep import CHAIN, datasets_and_attrs

from fpend.hdf5 import SweepFile, point_blocks
from fpend.hdf5.point_blocks import PointBlock, RawFile, fixed_text
from fpend.hdf5.sweep_file import (
    _plain_bytes,
    _preallocated,
    _same_coordinate,
    _text_dtype,
)
from fpend.sweep import spec, transfer
from fpend.sweep.journal import Journal
from fpend.sweep.worker import PointTask, run_point

# (dtype, dataset shape, swept axes, one point's value)
CASES = [
    ("f8", (3, 2, 4), 1, np.arange(8, dtype=np.int64).reshape(2, 4)),  # ints into doubles
    ("f8", (3, 2, 4), 2, np.array([0.5, -1.0, 2.0, 3.0])),
    ("f8", (4, 3), 1, np.asfortranarray(np.arange(3.0))),
    ("i8", (3, 2), 2, np.float64(7.0)),  # a float scalar into an int64 per-point dataset
    ("i8", (5,), 1, True),
    ("i2", (6,), 1, 5),
    ("f8", (5,), 1, 2.5),  # Python numbers into their own kinds
    ("f8", (5,), 1, float("nan")),
    ("i8", (5,), 1, 12345678901),
    ("i8", (5,), 1, -(2**63)),
    ("f8", (5,), 1, 3),  # an int into doubles
    ("text", (2, 2, 2), 1, np.array([["é" * 40, "b"], ["", "ü" * 3]])),  # cut inside a 2-byte character
    ("text", (4,), 1, "x" * 100),
    ("text", (3, 2), 2, "ab"),
    ("text", (3,), 1, "é" * 32),  # exactly the fixed length
]


def _pair(f: h5py.File, k: int, kind: str, shape: tuple[int, ...]) -> tuple[h5py.Dataset, h5py.Dataset]:
    dtype = _text_dtype(64) if kind == "text" else np.dtype(kind)
    fill = b"" if kind == "text" else 0
    # as the sweep file makes them: contiguous, allocated at creation, not filled
    return (_preallocated(f, f"mine{k}", shape, dtype, fill, filled=False),
            _preallocated(f, f"theirs{k}", shape, dtype, fill, filled=True))


def _h5py_value(kind: str, value):
    """What h5py is given for ``dataset[index] = value`` (text cut as the sweep file cuts it)."""
    if kind != "text":
        return value
    if np.ndim(value) == 0:
        return fixed_text(value, 64)
    return np.array([fixed_text(v, 64) for v in np.ravel(value)], dtype=_text_dtype(64)).reshape(np.shape(value))


@pytest.mark.parametrize("route", ["write", "stage", "run", "fill"])
def test_the_raw_route_stores_what_h5py_stores(tmp_path, route):
    with h5py.File(tmp_path / "p.h5", "w") as f:
        raw = RawFile(tmp_path / "p.h5")
        try:
            for k, (kind, shape, swept, value) in enumerate(CASES):
                mine, theirs = _pair(f, k, kind, shape)
                block = PointBlock(mine, swept)
                assert block.write_raw(raw), kind
                # both start as zeros (``mine`` is never touched through HDF5 before it is read:
                # an open file's sieve buffer could hold a copy of it from before the raw write)
                last = tuple(n - 1 for n in shape[:swept])
                first = (0,) * swept
                if route == "write":
                    block.write(last, value)
                    theirs[last] = _h5py_value(kind, value)
                elif route == "stage":
                    block.write_staged(last, [block.stage(value)])
                    theirs[last] = _h5py_value(kind, value)
                elif route == "run":  # the points along the last swept axis, in one write
                    count = shape[swept - 1]
                    start = first[:-1] + (0,)
                    block.write_staged(start, [block.stage(value) for _ in range(count)])
                    for i in range(count):
                        theirs[start[:-1] + (i,)] = _h5py_value(kind, value)
                else:
                    block.write_fill(last)
                    theirs[last] = _h5py_value(kind, block.fill()) if kind != "text" else b""
                f.flush()
                assert mine[()].tobytes() == theirs[()].tobytes(), (kind, shape, swept)
        finally:
            raw.close()


def test_only_blocks_whose_bytes_are_the_arrays_go_past_hdf5(tmp_path):
    with h5py.File(tmp_path / "q.h5", "w") as f:
        raw = RawFile(tmp_path / "q.h5")
        try:
            dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
            dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
            early = {"dcpl": dcpl}
            refused = {
                "chunked": f.create_dataset("chunked", shape=(4, 8), dtype="f8", chunks=(1, 8)),
                "compressed": f.create_dataset("compressed", shape=(4, 8), dtype="f8", compression="gzip"),
                "big-endian": f.create_dataset("big", shape=(4, 8), dtype=">f8", **early),
                "not allocated": f.create_dataset("late", shape=(4, 8), dtype="f8"),  # allocated on first write
                "variable-length text": f.create_dataset("vlen", shape=(4,), dtype=h5py.string_dtype(), **early),
            }
            for name, ds in refused.items():
                block = PointBlock(ds, 1)
                assert not block.write_raw(raw), name
                if ds.dtype.kind == "f":
                    block.write((1,), np.ones(8))  # through HDF5, as before
            assert refused["chunked"][1].tobytes() == np.ones(8).tobytes()
            assert refused["big-endian"][1].tolist() == [1.0] * 8
            taken = f.create_dataset("plain", shape=(4, 8), dtype="f8", **early)
            assert PointBlock(taken, 1).write_raw(raw)
        finally:
            raw.close()


def _outcomes():
    long = CHAIN.replace("t_end = 0.25", "t_end = 20.0").replace("dt = 0.01", "dt = 1e-3").replace(
        "output_dt = 0.05", "output_dt = 1e-3")  # 20001 rows of 2 pendula: time series of 313 KiB
    found = [run_point(PointTask(p, long, "chain.toml", (f"element.0.stiffness={1.0 + p}",), "simulate"))
             for p in range(3)]
    assert all(o.status == 0 for o in found), [o.message for o in found]
    return found


def _write_sweep(path, outcomes, order) -> None:
    """A 2 x 3 sweep file: the layout from the first outcome, points in ``order`` (point 4 fails,
    point 5 is never written), time series written first where the file has them, with flushes
    between runs."""
    sweep = SweepFile.create(path, CHAIN, [("a", np.array([1.0, 2.0]), "1"), ("b", np.array([1, 2, 3]), "1")], {})
    try:
        sweep.create_layout(outcomes[0].snapshot, 0)
        assert sweep.has_time_series
        for n, point in enumerate(order):
            if point == 4:
                sweep.write_point(point, 3, "diverged", None)
            else:
                outcome = outcomes[point % len(outcomes)]
                written = sweep.write_time_series(point, outcome.snapshot) if point % 2 else ()
                sweep.write_point(point, 0, "", outcome.snapshot, written)
            if n == 2:
                sweep.flush()
    finally:
        sweep.close()


def test_a_sweep_file_written_past_hdf5_reads_back_as_one_written_through_hdf5(tmp_path, monkeypatch):
    outcomes = _outcomes()
    order = [0, 3, 1, 4, 2]  # out of order, a failure, one point never done
    _write_sweep(tmp_path / "raw.h5", outcomes, order)
    with monkeypatch.context() as m:
        m.setattr(PointBlock, "write_raw", lambda self, raw: False)  # every block through HDF5
        _write_sweep(tmp_path / "hdf5.h5", outcomes, order)
    mine, theirs = datasets_and_attrs(tmp_path / "raw.h5"), datasets_and_attrs(tmp_path / "hdf5.h5")
    assert mine.keys() == theirs.keys()
    # the point never done holds undefined values (allocated, not filled): the rest is the same bytes
    undone = {k for k in mine if mine[k] != theirs[k]}
    with h5py.File(tmp_path / "raw.h5", "r") as f:
        assert f["sweep/status"][()].tolist() == [[0, 0, 0], [0, 3, -1]]
        angle = f["trajectory/angle"][()]
        assert angle[0, 1].tobytes() == outcomes[1].snapshot.groups["trajectory"].variables["angle"].values.tobytes()
        assert np.isnan(angle[1, 1]).all()
    with h5py.File(tmp_path / "raw.h5", "r") as a, h5py.File(tmp_path / "hdf5.h5", "r") as b:
        for name in undone:
            assert "@" not in name, name
            x, y = a[name][()], b[name][()]
            assert x.shape[:2] == (2, 3), name
            assert x[:1].tobytes() == y[:1].tobytes() and x[1, :2].tobytes() == y[1, :2].tobytes(), name


def test_space_is_reserved_ahead_without_changing_the_file(tmp_path, monkeypatch):
    monkeypatch.setattr(point_blocks, "_RESERVE_BYTES", 1 << 20)
    path = tmp_path / "r.h5"
    with h5py.File(path, "w") as f:
        _preallocated(f, "series", (16, 65536), "f8", np.nan, filled=False)  # 512 KiB a point
    size = path.stat().st_size
    with h5py.File(path, "r+") as f:
        raw = RawFile(path)
        block = PointBlock(f["series"], 1)
        assert block.write_raw(raw)
        reserved = []
        monkeypatch.setattr(raw, "reserve", lambda offset, length, keep=raw.reserve: (reserved.append((offset, length)),
                                                                                       keep(offset, length)))
        block.write((5,), np.full(65536, 2.5))
        block.write((4,), np.full(65536, 1.5))  # the same run of two points: no second reservation
        raw.close()
        offset = f["series"].id.get_offset()
    assert reserved == [(offset + 4 * 8 * 65536, 2 * 8 * 65536)]  # points 4 and 5: 1 MiB
    assert path.stat().st_size == size
    with h5py.File(path, "r") as f:
        assert (f["series"][4] == 1.5).all() and (f["series"][5] == 2.5).all()
        assert not f["series"][6].any()  # never written: allocated blocks read as zeros, as holes do


def test_a_body_without_its_time_series_is_the_documented_bytes():
    outcome = _outcomes()[0]
    body = b"".join(transfer.encode(outcome)[0])
    whole = transfer.decode(body)
    series = [whole.snapshot.groups["trajectory"].variables[v].values for v in ("angle", "angular_velocity")]
    kept = b"".join(bytes(memoryview(p).cast("B")) for p in transfer.leave_out(body, series))
    # the layout of module fpend/sweep/transfer.py, built here from the body by hand
    meta_length, count = struct.unpack_from("<QI", body, 0)
    lengths = list(struct.unpack_from(f"<{count}Q", body, 12))
    pos = 12 + 8 * count + meta_length
    pos += -pos % 8
    expected = bytearray(body[12 + 8 * count : pos])  # meta and its padding
    addresses = {a.ctypes.data for a in series}
    start = np.frombuffer(body, dtype=np.uint8).ctypes.data
    for k, size in enumerate(lengths):
        padded = size + (-size % 8)
        if start + pos in addresses:
            lengths[k] = size | (1 << 63)
        else:
            expected += body[pos : pos + padded]
        pos += padded
    expected = struct.pack("<QI", meta_length, count) + struct.pack(f"<{count}Q", *lengths) + bytes(expected)
    assert kept == expected
    assert len(kept) == len(body) - sum(a.nbytes + (-a.nbytes % 8) for a in series)


def test_a_journal_record_of_a_point_in_the_file_is_the_documented_bytes(tmp_path):
    outcome = _outcomes()[0]
    body = b"".join(transfer.encode(outcome)[0])
    whole = transfer.decode(body)
    angle = whole.snapshot.groups["trajectory"].variables["angle"].values
    kept = transfer.leave_out(body, [angle])
    journal = Journal(tmp_path / "j", "k" * 8)
    journal.open(fresh=True)
    journal.append(whole, kept, in_file=(("trajectory", "angle"),))
    journal.close()
    data = (tmp_path / "j").read_bytes()
    header = b"FPENDJ1\n" + b"k" * 8 + b"\n"
    names = b"trajectory/angle"
    lead = struct.pack("<I", len(names)) + names
    payload = lead + bytes(-len(lead) % 8) + b"".join(bytes(memoryview(p).cast("B")) for p in kept)
    head = struct.pack("<4sQQI", b"PNT4", 0, len(payload) + 24, zlib.crc32(payload[:4096]))
    assert data == header + head + payload + head
    (back,) = list(journal.records())
    assert back.in_file == (("trajectory", "angle"),)
    assert not back.snapshot.groups["trajectory"].variables["angle"].values.any()


def test_the_coordinate_shortcut_decides_as_array_equal():
    base = np.array([0.0, 0.5, 1.0])
    cases = [base.copy(), base + 1e-16, np.array([-0.0, 0.5, 1.0]), np.array([0, 1, 2]), np.array([0.0, 0.5]),
             np.array([0.0, np.nan, 1.0]), base.astype(np.float32), np.arange(3), base[::-1].copy()]
    for stored in (base, np.array([0.0, np.nan, 1.0]), np.arange(3)):
        for mine in cases:
            expected = mine.shape == stored.shape and np.array_equal(mine, stored)
            assert _same_coordinate(mine, stored, _plain_bytes(stored)) == expected, (stored, mine)
    assert _plain_bytes(np.array([1.0, np.nan])) is None and _plain_bytes(np.array(["a"])) is None


@pytest.mark.parametrize("shape", [(7,), (3, 4), (2, 3, 5)])
def test_a_point_s_index_is_numpy_s(tmp_path, shape):
    dims = [(f"d{k}", np.arange(n, dtype=float), "1") for k, n in enumerate(shape)]
    sweep = SweepFile.create(tmp_path / "i.h5", "", dims, {})
    try:
        for point in range(int(np.prod(shape))):
            assert sweep._index(point) == tuple(int(i) for i in np.unravel_index(point, shape))
        with pytest.raises(ValueError):
            sweep._index(int(np.prod(shape)))
    finally:
        sweep.close()
    os.unlink(tmp_path / "i.h5")


def test_decoded_arrays_are_the_encoded_ones_with_every_dtype():
    data = {name: np.arange(6).astype(dtype).reshape(2, 3) for name, dtype in
            [("f8", "<f8"), ("f4", "<f4"), ("i8", "<i8"), ("u1", "u1"), ("b1", "?"), ("c16", "<c16"), ("be", ">i4")]}
    data["empty"] = np.zeros((0, 4))
    data["zero-d"] = np.array(2.5)
    for _ in range(2):  # the second time, with the dtypes already seen
        back = transfer.decode(b"".join(transfer.encode(data)[0]))
        for name, value in data.items():
            assert back[name].dtype == value.dtype and back[name].shape == value.shape, name
            assert back[name].tobytes() == value.tobytes(), name
            assert not back[name].flags.writeable, name


def test_progress_counts_every_point_once_as_it_is_done(tmp_path):
    from test_sweep import DIVERGENT

    from fpend.sweep.runner import SweepRequest, run_sweep

    (tmp_path / "div.toml").write_text(DIVERGENT)
    seen = []
    dims = [spec.values_dim("element.0.cubic=0.0,-1.0,0.5,0.25")]  # the second one diverges (exit 3)
    summary = run_sweep(SweepRequest(tmp_path / "div.toml", dims, workers=1, output=tmp_path / "d.h5"),
                        progress=lambda done, failed, total: seen.append((done, failed, total)))
    assert summary.failures == {3: 1}
    assert seen[0] == (0, 0, 4) and seen[-1] == (4, 1, 4)
    assert [done for done, _, _ in seen] == list(range(5))  # one worker: one more at each call
    with h5py.File(tmp_path / "d.h5", "r") as f:
        assert (f["sweep/status"][()] >= 0).sum() == 4
