"""The rows a memory dataset hands out (``spare_rows``) and gets back as the very same arrays are
known to lie in place without reading their addresses (docs/NUMERICS.md, "Rows written in
place"); a sweep point's sink hands the kernel's rows back as they came. What is stored is the
same bits as on the copying path and in a file, and rows that are not those very arrays (another
start, storage that has grown since, a copy) are still told apart and copied or checked."""

from __future__ import annotations

import numpy as np
import pytest
from test_memory_output import assert_same_snapshot
from test_rows_in_place import CASES, _run, _simulate

from fpend import api
from fpend.errors import NumericalError
from fpend.hdf5 import MemoryOutput, memory, read_snapshot


@pytest.fixture
def address_reads(monkeypatch) -> list[tuple[int, ...]]:
    """The shapes of the arrays whose addresses memory.write_rows compares (same_memory)."""
    reads: list[tuple[int, ...]] = []
    real = memory.same_memory

    def same_memory(values, target):
        reads.append(values.shape)
        return real(values, target)

    monkeypatch.setattr(memory, "same_memory", same_memory)
    return reads


@pytest.mark.parametrize("case", ["creep chain", "hereditary", "harmonic load"])
def test_a_points_rows_handed_back_are_stored_as_the_copying_path_and_a_file_store_them(
        case, address_reads, monkeypatch, tmp_path):
    config, overrides = CASES[case]
    direct, arenas = _simulate(config, overrides, True, monkeypatch)
    assert not [shape for shape in address_reads if len(shape) == 2]  # angle, rates: known by identity
    trajectory = direct.snapshot().groups["trajectory"].variables
    buffer = np.frombuffer(arenas.buffers[0], dtype=np.uint8)
    assert all(np.shares_memory(trajectory[name].values, buffer) for name in ("angle", "angular_velocity"))
    copied, _ = _simulate(config, overrides, False, monkeypatch)
    assert_same_snapshot(direct.snapshot(), copied.snapshot())
    api.simulate(_run(config, overrides), tmp_path / "out.h5")
    from_file = read_snapshot(tmp_path / "out.h5")
    for key in ("config", "config_resolved"):  # the file keeps them, a point does not
        from_file.attrs.pop(key, None)
    assert_same_snapshot(direct.snapshot(), from_file)


def _writer(out: MemoryOutput, rows: int = 8):
    writer = out.trajectory_writer(2, chunk_rows=rows)
    writer.append(np.zeros(1), np.zeros((1, 2)), np.zeros((1, 2)))
    return writer


def test_rows_handed_out_and_given_back_are_taken_where_they_lie(address_reads):
    with MemoryOutput() as out:
        writer = _writer(out)
        address_reads.clear()
        q, v = writer.spare_rows(1, 3)
        q[:], v[:] = 1.0, 2.0
        writer.append(np.arange(1.0, 4.0), q, v)
        assert address_reads == [(3,)]  # the time only (a copy of the caller's)
        stored = out.h5["trajectory"]["angle"]
        assert np.shares_memory(stored._buffer, q)
    angle = out.snapshot().groups["trajectory"].variables["angle"].values
    assert angle.tolist() == [[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]


def test_a_view_of_the_rows_handed_out_is_still_known_by_its_address(address_reads):
    with MemoryOutput() as out:
        writer = _writer(out)
        address_reads.clear()
        q, v = writer.spare_rows(1, 3)
        q[:], v[:] = 1.0, 2.0
        writer.append(np.arange(1.0, 4.0), q[:, :2], v[:, :2])  # other objects, the same memory
        assert [shape for shape in address_reads if len(shape) == 2] == [(3, 2), (3, 2)]
        assert np.shares_memory(out.h5["trajectory"]["angle"]._buffer, q)
    assert out.snapshot().groups["trajectory"].variables["angular_velocity"].values[1:].tolist() == [[2.0, 2.0]] * 3


def test_rows_handed_out_before_the_storage_grew_are_copied_from_where_they_are():
    with MemoryOutput() as out:
        writer = _writer(out, rows=4)
        q, v = writer.spare_rows(1, 3)
        q[:], v[:] = 1.0, 2.0
        old = out.h5["trajectory"]["angle"]._buffer
        # the storage grows (rows past those held) and the handed-out rows stay in the old buffer
        writer.append(np.arange(1.0, 6.0), np.full((5, 2), 5.0), np.full((5, 2), 6.0))
        assert out.h5["trajectory"]["angle"]._buffer is not old
        q[:] = 7.0  # as though written now: they no longer lie where the rows go
        writer.append(np.arange(6.0, 9.0), q, v)
        assert not np.shares_memory(out.h5["trajectory"]["angle"]._buffer, q)
    angle = out.snapshot().groups["trajectory"].variables["angle"].values
    assert angle.tolist() == [[0.0, 0.0]] + [[5.0, 5.0]] * 5 + [[7.0, 7.0]] * 3


def test_rows_handed_out_for_another_start_are_copied():
    with MemoryOutput() as out:
        writer = _writer(out)
        rest_q, rest_v = writer.spare_rows(1, 7)
        rest_q[:], rest_v[:] = -1.0, -1.0  # what rows 1.. hold unless written
        q, v = writer.spare_rows(1, 1)
        writer.append(np.array([1.0]), np.full((1, 2), 3.0), np.full((1, 2), 4.0))  # row 1 given otherwise (into q)
        writer.append(np.array([2.0]), q, v)  # the row handed out for start 1, appended at 2: copied there
    angle = out.snapshot().groups["trajectory"].variables["angle"].values
    assert angle.tolist() == [[0.0, 0.0], [3.0, 3.0], [3.0, 3.0]]


def test_rows_handed_back_that_are_not_finite_are_refused_unless_vouched_for():
    with pytest.raises(NumericalError), MemoryOutput() as out:
        writer = _writer(out)
        q, v = writer.spare_rows(1, 2)
        q[:], v[:] = 1.0, np.inf
        try:
            writer.append(np.array([1.0, 2.0]), q, v)
        finally:
            assert writer.rows == 1
