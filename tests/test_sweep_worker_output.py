"""A sweep worker's output path, cut in cost (README.md, "Sweeps", "Cost per point"), and what
must not change with it: a task's points run stage by stage give each point the outcome it gets
alone, failures included, and their times add up to the task's; rows built in place in a shared
slot travel as the same bits as rows copied there; the a-priori estimate kept for the next point
is the one a fresh process computes; rows with a NaN are refused in memory as in a file; the
/system group's short route gives what the general route gives."""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
import pytest
from chain_texts import SPRING_AND_CREEP
from test_sweep import DIVERGENT

from fpend import api
from fpend.errors import NumericalError
from fpend.hdf5 import MemoryOutput, OutputFile
from fpend.hdf5.arena import RowArena
from fpend.sweep import stages, transfer, worker
from fpend.sweep.worker import PointTask

# a 12-pendulum creep chain: 401 output rows, some 38 KB of angles and as many of velocities,
# so that a point's rows take a shared slot
CREEP = """\
[system]
pendula = 12
gravity = 9.81
gravity_model = "linear"
ends = "fixed"
""" + SPRING_AND_CREEP + """\
[initial]
angle = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.1]
[solve]
backend = "timestep"
t_end = 4.0
dt = 1e-3
output_dt = 1e-2
"""


def _tasks(*overrides: tuple[str, ...], reduce: bool = False) -> tuple[PointTask, ...]:
    return tuple(PointTask(p, CREEP, "creep.toml", o, "simulate", reduce) for p, o in enumerate(overrides))


def _same_snapshot(mine, theirs) -> None:
    assert mine.groups.keys() == theirs.groups.keys()
    assert {k: v for k, v in mine.attrs.items() if k not in ("created", "solve_seconds")} == \
           {k: v for k, v in theirs.attrs.items() if k not in ("created", "solve_seconds")}
    for gname, group in theirs.groups.items():
        other = mine.groups[gname]
        assert other.attrs == group.attrs, gname
        for kind in ("coords", "variables"):
            assert list(getattr(other, kind)) == list(getattr(group, kind)), (gname, kind)
            for vname, var in getattr(group, kind).items():
                got = getattr(other, kind)[vname]
                assert got.dims == var.dims and got.attrs == var.attrs, (gname, vname)
                assert got.values.dtype == var.values.dtype and got.values.shape == var.values.shape, (gname, vname)
                assert got.values.tobytes() == var.values.tobytes(), (gname, vname)


def _alone(tasks):
    """Each task's outcome run on its own, into no slot."""
    saved, worker._slots = worker._slots, None
    try:
        return [worker.run_point(task) for task in tasks]
    finally:
        worker._slots = saved


def test_a_tasks_points_run_stage_by_stage_are_each_the_point_run_alone_failures_included(slots):
    tasks = _tasks(("element.0.stiffness=1.5",), ("element.0.stiffness=-1.0",),  # refused by validation: 2
                   ("element.0.stiffness=2.5", "solve.t_end=1.0"), ("solve.backend=\"series\"",))
    # a point that fails in its solve (exit 3), between two that do not
    tasks = (*tasks[:3], PointTask(3, DIVERGENT, "divergent.toml", ("element.0.cubic=-1.0",), "simulate"), dataclasses.replace(tasks[3], point=4),
             PointTask(5, CREEP, "creep.toml", ("element.0.stiffness=1.75",), "simulate"))
    began = time.perf_counter()
    packed = worker.run_points_packed(tasks)
    wall = time.perf_counter() - began
    alone = _alone(tasks)
    assert [p.point for p in packed] == [0, 1, 2, 3, 4, 5]
    for pack, single in zip(packed, alone, strict=True):
        outcome = pack.unpack(slots)
        assert (outcome.status, outcome.message) == (single.status, single.message)
        if single.status == 0:
            _same_snapshot(outcome.snapshot, single.snapshot)
        else:
            assert outcome.snapshot is None and pack.slot == -1  # its slot, if it took one, given back
        if pack.slot >= 0:
            slots.release(pack.slot)
    assert [o.status for o in alone] == [0, 2, 0, 3, 2, 0]
    # the times: each point's own, the task's in all; the CPU spans end to end in point order
    outcomes = [p.unpack(slots) for p in packed]
    total = sum(o.seconds for o in outcomes) + sum(p.pack_seconds for p in packed)
    assert 0 < total <= wall + 1e-6 and total > 0.9 * wall
    for before, after in itertools.pairwise(packed):
        assert before.cpu_start <= before.cpu_end == after.cpu_start <= after.cpu_end
    assert all(o.seconds > 0 and o.cpu_seconds >= 0 for o in outcomes)


def test_rows_built_in_their_slot_travel_as_the_rows_copied_there(slots):
    tasks = _tasks(("element.0.stiffness=1.5",), ("element.0.stiffness=2.5",))
    packed = worker.run_points_packed(tasks)
    for pack, single in zip(packed, _alone(tasks), strict=True):
        assert pack.slot >= 0 and pack.offset > 0  # only what comes before the rows was written
        body = pack.body(slots)
        outcome = transfer.decode(body)
        _same_snapshot(outcome.snapshot, single.snapshot)
        angle = outcome.snapshot.groups["trajectory"].variables["angle"].values
        assert np.shares_memory(angle, np.frombuffer(body, dtype=np.uint8))  # a view into the slot
        again = transfer.decode(bytes(body))  # the body alone (the journal's copy) decodes the same
        _same_snapshot(again.snapshot, single.snapshot)
        slots.release(pack.slot)


def test_rows_that_do_not_fill_their_arena_are_written_whole_with_the_same_bits(slots, monkeypatch):
    """More rows expected than written (an estimate that misses): the body is written from the
    slot's start as before, its rows copied out of the arena first, and nothing changes."""
    real = MemoryOutput.expect_rows
    monkeypatch.setattr(MemoryOutput, "expect_rows", lambda self, rows, width: real(self, rows + 7, width))
    tasks = _tasks(("element.0.stiffness=1.5",), ("element.0.stiffness=2.0",), reduce=False)
    packed = worker.run_points_packed(tasks)
    monkeypatch.setattr(MemoryOutput, "expect_rows", real)
    for pack, single in zip(packed, _alone(tasks), strict=True):
        assert pack.offset == 0
        _same_snapshot(pack.unpack(slots).snapshot, single.snapshot)
        if pack.slot >= 0:
            slots.release(pack.slot)
    reduced = _tasks(("element.0.stiffness=1.5",), reduce=True)
    pack = worker.run_points_packed(reduced)[0]
    _same_snapshot(pack.unpack(slots).snapshot, _alone(reduced)[0].snapshot)


def test_only_rows_at_the_end_of_the_body_and_all_of_the_arena_are_left_in_place():
    buffer = bytearray(4096)
    arena = RowArena(memoryview(buffer), rows=8, width=4)
    first, second = arena.allocate((8, 2), np.float64), arena.allocate((8, 2), np.float64)
    assert arena.allocate((8, 1), np.float64) is None and arena.allocate((7, 2), np.float64) is None
    assert arena.stop == len(buffer) and arena.used == 256
    def view(a):
        return memoryview(a).cast("B")

    head = [b"h" * 16, view(np.zeros(3))]
    assert stages._in_place([*head, view(first), view(second)], arena) == (2, arena.start - 40)
    assert stages._in_place([*head, view(second), view(first)], arena) is None  # not in the body's order
    assert stages._in_place([*head, view(first)], arena) is None  # the arena holds rows not in the body
    assert stages._in_place([*head, view(first), view(second), b"\0" * 8], arena) is None
    small = RowArena(memoryview(bytearray(64)), rows=8, width=4)
    assert not small.fits and small.allocate((8, 4), np.float64) is None


def test_the_a_priori_estimate_kept_for_the_next_point_is_a_fresh_ones():
    from fpend.backends import accuracy

    runs = {k: api.load(CREEP, [f"element.0.stiffness={k}"]) for k in (1.5, 2.5)}
    alpha = api.load(CREEP, ["element.1.alpha=0.7"])  # the same inertia and momentary stiffness as 2.0
    accuracy._last_eigenproblem[:] = [None, None]
    fresh = {k: accuracy.a_priori_error(r.model, 1e-3, 3.0) for k, r in runs.items()}
    base = api.load(CREEP)
    for order in ([1.5, 2.5, 1.5], [2.5, 2.5, 1.5]):
        for k in order:
            assert accuracy.a_priori_error(runs[k].model, 1e-3, 3.0) == fresh[k]
    first = accuracy.a_priori_error(base.model, 1e-3, 3.0)
    assert accuracy._last_eigenproblem[0] is not None
    kept = accuracy._last_eigenproblem[1]
    assert accuracy.a_priori_error(alpha.model, 1e-3, 3.0) == first  # solved once, the same numbers
    assert accuracy._last_eigenproblem[1] is kept
    accuracy._last_eigenproblem[:] = [None, None]
    assert accuracy.a_priori_error(alpha.model, 1e-3, 3.0) == first
    values, _ = accuracy._estimate_eigenproblem(alpha.model)
    values[:] = 0.0  # a caller's copy: what is kept stays
    assert accuracy.a_priori_error(alpha.model, 1e-3, 3.0) == first


@pytest.mark.parametrize("numba_loaded", [True, False])
def test_rows_with_a_nan_are_refused_in_memory_as_in_a_file(tmp_path, monkeypatch, numba_loaded):
    import sys

    from fpend.hdf5 import memory

    if numba_loaded:
        import numba  # noqa: F401
    else:
        monkeypatch.setattr(memory, "sys", type("NoNumba", (), {"modules": {}})())
    t = np.linspace(0.0, 1.0, 50)
    angle = np.tile(np.linspace(0.0, 1.0, 50)[:, None], (1, 3))
    bad = angle.copy()
    bad[31, 2] = np.nan
    messages = []
    for make in (lambda: MemoryOutput(), lambda: OutputFile(tmp_path / "x.h5", "")):
        with pytest.raises(NumericalError) as caught, make() as out:
            writer = out.trajectory_writer(3)
            writer.append(t[:10], angle[:10], angle[:10])
            assert writer.rows == 10
            try:
                writer.append(t[10:], bad[10:], angle[10:])
            finally:
                assert writer.rows == 10  # nothing of the refused rows stays
        messages.append(str(caught.value))
    assert messages[0] == messages[1] and "t = 0.632653" in messages[0]
    assert "numba" in sys.modules or not numba_loaded


def test_a_group_written_whole_takes_the_short_route_only_where_it_gives_the_general_routes_values():
    from fpend.hdf5 import whole_group as route
    from fpend.hdf5.system_group import forget_system
    from fpend.provenance import system_table

    for text, overrides in ((CREEP, []), (CREEP, ["element.1.alpha=0.3"])):
        run = api.load(text, overrides)
        forget_system()  # each route from scratch: not from the layout the run before kept
        short = MemoryOutput(False, False).provenance(None, None, system_table(run.config))
        with short:
            pass
        forget_system()
        general = MemoryOutput(False, False).provenance(None, None, system_table(run.config))
        saved = route.whole_group
        route.whole_group = lambda *a: None
        try:
            with general:
                pass
        finally:
            route.whole_group = saved
            forget_system()
        _same_snapshot(short.snapshot(), general.snapshot())
    ints = np.arange(3, dtype=np.int64)
    assert route.whole_group("/g", {"x": (ints, "1")}, {"v": (("x",), np.ones(3), "m")}) is not None
    # text: the strings of the general route (stored as UTF-8, read back as str), in its width
    texts = {"kind": (("x",), np.array(["spring", "creep", ""]), "1", {"long_name": "k"}),
             "wide": (("x",), np.array(["a", "b", "c"], dtype="<U20"), "1"),
             "nul": (("x",), np.array(["a\x00b", "c", "d"]), "1"),
             "grid": (("x", "y"), np.array([["ab", "c"], ["", "dddd"], ["e", "f"]]), "1"),
             "accent": (("x",), np.array(["é", "b", "c"]), "1")}
    coords = {"x": (ints, "1"), "y": (np.arange(2, dtype=np.int64), "1")}
    short = route.whole_group("/g", coords, texts)
    out = MemoryOutput()
    with out:
        saved = route.whole_group
        route.whole_group = lambda *a: None
        try:
            out.write_group("g", coords, texts)
        finally:
            route.whole_group = saved
    general = out.snapshot().groups["g"]
    for name, var in general.variables.items():
        got = short.variables[name]
        assert got.values.dtype == var.values.dtype and got.values.tolist() == var.values.tolist(), name
        assert got.attrs == var.attrs and got.dims == var.dims, name
    for coords, data_vars in (
        ({"x": (ints, "1")}, {"v": (("x",), np.array([True, False, True]), "1")}),  # bools: int8 on the general route
        ({"x": (ints, "1")}, {"v": (("x",), [1.0, 2.0, 3.0], "1")}),  # a list
        ({"x": (ints, "1")}, {"v": (("x",), np.ones(2), "1")}),  # a mismatched shape (the general route's error)
        ({"x": (np.array([0.0, np.nan]), "s")}, {}),  # a non-finite coordinate
        ({"time": (np.arange(3.0), "s")}, {"v": (("time",), np.ones(3), "1")}),  # a time history
        ({"x": (ints, "1")}, {"v": (("x",), np.ones(3), "1", [("long_name", "no dict")])}),
    ):
        assert route.whole_group("/g", coords, data_vars) is None
