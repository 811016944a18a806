"""The compiled loop's rows written in place (docs/NUMERICS.md, "Rows written in place"): where
the in-memory output holds the storage of a run's rows in advance (a sweep point's arena), the
kernel writes its rows of angles and rates straight into it, with no chunk buffer and no copy by
the sink; everything stored is the same bits as on the copying path, a run that diverges fails
with the same error, nothing non-finite is stored, and a run with more rows than the storage holds
falls back to the copying path instead of writing past it."""

from __future__ import annotations

import numpy as np
import pytest
from test_memory_output import CONFIGS, assert_same_snapshot
from test_sweep import DIVERGENT
from test_sweep_worker_output import CREEP
from test_thermo import LOADED

from fpend import api
from fpend.backends import compiled
from fpend.backends.row_target import target_rows
from fpend.errors import NumericalError
from fpend.hdf5 import MemoryOutput, read_snapshot
from fpend.hdf5.arena import RowArena
from fpend.hdf5.trajectory import TrajectoryWriter
from fpend.sweep import stages
from fpend.sweep.worker import PointTask

# (config file or text, overrides): the creep chain of the sweep tests, hereditary elements, thermo
# elements under a harmonic temperature, a harmonic load, exact gravity with cubic springs (Newton)
CASES = {
    "creep chain": (CREEP, []),
    "hereditary": ("hereditary_chain.toml", ["solve.t_end=3", "solve.backend=timestep"]),
    "thermo, harmonic temperature": ("thermo_half_resonance.toml", ["solve.t_end=6", "solve.backend=timestep"]),
    "harmonic load": (LOADED, ["solve.t_end=4", "solve.extrapolate=none"]),
    "exact gravity, cubic springs (Newton)": ("nonlinear_chain.toml", ["solve.t_end=2", "solve.backend=timestep"]),
}


def _run(config: str, overrides: list[str]) -> api.Run:
    return api.load(config if "\n" in config else CONFIGS / config, overrides)


class _Kernel:
    """Records the output arrays of every kernel call that steps (warm-up calls step nothing)."""

    def __init__(self, monkeypatch) -> None:
        self.outputs: list[tuple[np.ndarray, np.ndarray]] = []
        real = compiled.KernelState.run

        def run(state, seg_h, seg_count, seg_output, out_q, out_v, *rest):
            if len(seg_h):
                self.outputs.append((out_q, out_v))
            return real(state, seg_h, seg_count, seg_output, out_q, out_v, *rest)

        monkeypatch.setattr(compiled.KernelState, "run", run)


class _Arenas:
    """An arena source for MemoryOutput over a buffer of this process (as a sweep worker's slot)."""

    def __init__(self) -> None:
        self.arenas: list[RowArena] = []
        self.buffers: list[bytearray] = []

    def __call__(self, rows: int, width: int) -> RowArena:
        self.buffers.append(bytearray(8 * rows * width + 4096))
        self.arenas.append(RowArena(self.buffers[-1], rows, width))
        return self.arenas[-1]


def _simulate(config: str, overrides: list[str], in_place: bool, monkeypatch) -> tuple[MemoryOutput, _Arenas]:
    """The run into a MemoryOutput with an arena; ``in_place=False``: the copying path (the
    writer gives no spare rows, as before the rows were written in place)."""
    arenas = _Arenas()
    out = MemoryOutput(keep_config_text=False, keep_config_resolved=False, arena=arenas)
    with monkeypatch.context() as patch:
        if not in_place:
            patch.setattr(TrajectoryWriter, "spare_rows", lambda self, start, count: None)
        api.simulate(_run(config, overrides), out)
    return out, arenas


def test_the_kernel_writes_its_rows_into_the_arena_and_the_output_holds_them_there(monkeypatch):
    """... and the sink takes them as they lie, with no pass over them: the kernel checked them."""
    from fpend.hdf5 import memory

    kernel = _Kernel(monkeypatch)
    passes = []
    monkeypatch.setattr(memory, "all_finite", lambda values: passes.append(values.size) or True)
    out, arenas = _simulate(CREEP, [], True, monkeypatch)
    assert passes == []
    (arena,) = arenas.arenas
    assert kernel.outputs  # the compiled loop ran
    for out_q, out_v in kernel.outputs:  # no chunk buffer of its own: every row written into the arena
        for rows in (out_q, out_v):
            assert arena.holds(rows.__array_interface__["data"][0], rows.nbytes)
    trajectory = out.snapshot().groups["trajectory"].variables
    buffer = np.frombuffer(arenas.buffers[0], dtype=np.uint8)
    for name in ("angle", "angular_velocity"):
        assert np.shares_memory(trajectory[name].values, buffer)
    # rows 1.. are the kernel's, in place; row 0 (the initial state) was written there by the driver
    assert np.shares_memory(kernel.outputs[0][0], trajectory["angle"].values[1:])
    assert trajectory["angle"].values[0].tolist() == [0.1] + [0.0] * 10 + [-0.1]


def test_without_an_arena_or_in_a_file_the_kernel_writes_into_its_own_buffer(monkeypatch, tmp_path):
    kernel = _Kernel(monkeypatch)
    api.simulate(_run(CREEP, []), tmp_path / "out.h5")
    out = MemoryOutput()
    api.simulate(_run(CREEP, []), out)  # no arena: the heap, rows still in the dataset's spare rows
    file_rows, memory_rows = kernel.outputs
    assert file_rows[0].shape[0] == 4096  # the loop's chunk buffer (chunk_rows)
    assert np.shares_memory(memory_rows[0], out.snapshot().groups["trajectory"].variables["angle"].values)
    assert_same_snapshot(out.snapshot(), read_snapshot(tmp_path / "out.h5"))


@pytest.mark.parametrize("case", list(CASES))
def test_rows_written_in_place_are_the_bits_of_the_copying_path_and_of_a_file(case, monkeypatch, tmp_path):
    config, overrides = CASES[case]
    kernel = _Kernel(monkeypatch)
    direct, arenas = _simulate(config, overrides, True, monkeypatch)
    assert kernel.outputs and all(arenas.arenas[0].holds(q.__array_interface__["data"][0], q.nbytes)
                                  for q, _ in kernel.outputs)
    copied, _ = _simulate(config, overrides, False, monkeypatch)
    assert_same_snapshot(direct.snapshot(), copied.snapshot())
    api.simulate(_run(config, overrides), tmp_path / "out.h5")
    from_file = read_snapshot(tmp_path / "out.h5")
    mine = direct.snapshot()
    # the file keeps the config text and its resolved form, the point does not
    for key in ("config", "config_resolved"):
        from_file.attrs.pop(key, None)
    assert_same_snapshot(mine, from_file)


@pytest.mark.parametrize("shift", [-1, 1])
def test_an_estimate_one_row_off_writes_in_bounds_and_stores_the_same_bits(shift, monkeypatch):
    """Storage for one row fewer than the run writes: the kernel's call does not fit, so it
    writes into its own buffer and the rows are copied (the dataset grows); one row more: in
    place, a row spare. Either way the bits of the copying path."""
    real = MemoryOutput.expect_rows
    monkeypatch.setattr(MemoryOutput, "expect_rows", lambda self, rows, width: real(self, rows + shift, width))
    kernel = _Kernel(monkeypatch)
    direct, arenas = _simulate(CREEP, [], True, monkeypatch)
    (arena,) = arenas.arenas
    in_arena = [arena.holds(q.__array_interface__["data"][0], q.nbytes) for q, _ in kernel.outputs]
    assert in_arena == [shift > 0]
    copied, _ = _simulate(CREEP, [], False, monkeypatch)
    assert_same_snapshot(direct.snapshot(), copied.snapshot())
    assert direct.snapshot().groups["trajectory"].variables["angle"].values.shape == (401, 12)


# runs that fail in the kernel: angles that overflow (a thermo spring softened by a temperature far
# below its reference: unstable, growing exponentially), and Newton failing on a softening spring
DIVERGING = {
    "non-finite angles": ("thermo_principal_tongue.toml",
                          ["temperature.heating.mean=-300", "temperature.heating.amplitude=0", "solve.t_end=200",
                           "solve.dt=0.01", "solve.output_dt=0.5", "solve.backend=timestep"],
                          "the solution diverged (non-finite angles) at t = 96.5 s"),
    "Newton": (DIVERGENT, ["element.0.cubic=-1.0", "solve.output_dt=1e-3"],
               "Newton's method did not converge at t = 0.321 s"),
}


@pytest.mark.parametrize("case", list(DIVERGING))
def test_a_diverging_run_fails_with_the_same_error_on_both_paths(case, monkeypatch):
    config, overrides, expected = DIVERGING[case]
    messages = []
    for in_place in (True, False):
        kernel = _Kernel(monkeypatch)
        arenas = _Arenas()
        with pytest.raises(NumericalError) as caught, monkeypatch.context() as patch:
            if not in_place:
                patch.setattr(TrajectoryWriter, "spare_rows", lambda self, start, count: None)
            api.simulate(_run(config, overrides), MemoryOutput(arena=arenas))
        (arena,) = arenas.arenas
        assert [arena.holds(q.__array_interface__["data"][0], q.nbytes) for q, _ in kernel.outputs] == [in_place]
        messages.append(str(caught.value))
    assert messages[0] == messages[1] and messages[0].startswith(expected)


def test_the_kernel_counts_the_rows_it_stores_with_a_nan_or_inf():
    """The kernel checks the angles of every step, not the rates; the rows it stores it checks
    whole as it stores them. An output segment of no steps stores the state as it is: here one
    with a NaN rate, then one with an infinite angle."""
    run = _run(CREEP, [])
    state = compiled.KernelState(run.model, api.stepper_options(run), 1e-3)
    out_q, out_v = np.zeros((3, 12)), np.zeros((3, 12))
    one = (np.array([1e-3]), np.array([0], dtype=np.int64), np.array([True]))
    assert state.run(*one, out_q, out_v) == (0, 1, 1, 0)
    state.v[4] = np.nan
    assert state.run(*one, out_q[1:], out_v[1:]) == (0, 1, 1, 1)
    state.v[4], state.q[7] = 0.0, -np.inf
    assert state.run(*one, out_q[2:], out_v[2:]) == (0, 1, 1, 1)
    assert np.isnan(out_v[1, 4]) and out_q[2, 7] == -np.inf and np.isfinite(out_q[:2]).all()


def test_rates_that_are_not_finite_are_refused_as_on_the_copying_path(monkeypatch):
    """A rate that overflowed to inf (put into the kernel's output here, and counted as the
    kernel counts it) is handed on as a copy and refused by the sink, with the copying path's
    message; nothing of the run is kept."""
    real = compiled.KernelState.run

    def overflowing(state, seg_h, seg_count, seg_output, out_q, out_v, *rest):
        code, where, rows, not_finite = real(state, seg_h, seg_count, seg_output, out_q, out_v, *rest)
        if rows > 250:
            out_v[250, 3] = np.inf
            not_finite += 1
        return code, where, rows, not_finite

    monkeypatch.setattr(compiled.KernelState, "run", overflowing)
    messages = []
    for in_place in (True, False):
        with pytest.raises(NumericalError) as caught:
            _simulate(CREEP, [], in_place, monkeypatch)
        messages.append(str(caught.value))
    assert messages[0] == messages[1] and "t = 2.51 s; nothing was written" in messages[0]


@pytest.mark.parametrize("numba_loaded", [True, False])
def test_rows_appended_where_they_lie_are_checked_not_copied(monkeypatch, numba_loaded):
    from fpend.hdf5 import memory

    if numba_loaded:
        import numba  # noqa: F401
    else:
        monkeypatch.setattr(memory, "sys", type("NoNumba", (), {"modules": {}})())
    t = np.linspace(0.0, 1.0, 9)
    with pytest.raises(NumericalError) as caught, MemoryOutput() as out:
        writer = out.trajectory_writer(3, chunk_rows=16)
        writer.append(t[:1], np.zeros((1, 3)), np.zeros((1, 3)))
        assert writer.spare_rows(0, 4) is None and writer.spare_rows(1, 16) is None  # another start; past the rows held
        q, v = writer.spare_rows(1, 4)
        q[:], v[:] = 1.0, 2.0
        writer.append(t[1:5], q, v)  # taken where they are
        stored = out.h5["trajectory"]["angle"]
        assert np.shares_memory(stored._buffer, q) and stored[()].tolist() == [[0.0] * 3] + [[1.0] * 3] * 4
        bad = np.full((4, 3), np.nan)
        with pytest.raises(NumericalError):  # rows not in place are checked, whatever the caller says
            writer.append(t[5:], bad, bad, checked=True)
        assert writer.rows == 5
        q, v = writer.spare_rows(5, 4)
        q[:], v[:] = 3.0, 4.0
        v[2, 1] = np.nan
        try:
            writer.append(t[5:], q, v)
        finally:
            assert writer.rows == 5  # nothing of the refused rows stays
    assert str(caught.value) == f"the solution is not finite (NaN or inf) at t = {t[7]:.6g} s; nothing was written"


def test_a_target_that_stops_giving_rows_or_gives_another_form_is_not_written_past():
    """Several kernel calls (a small steps_per_call): the rows go into the target's arrays while
    it gives them, then into the loop's own buffer; rows of another form are refused. The chunks
    are the same bits as without a target."""
    run = _run(CREEP, [])
    options = api.stepper_options(run)
    seen: dict[bool, list[float]] = {False: [], True: []}
    plain = list(compiled.compiled_chunks(run.model, options, {}, seen[False].append, 256, 700))
    total = sum(len(t) for t, _, _ in plain)
    storage = np.full((total, 12), np.nan), np.full((total, 12), np.nan)
    given = []

    def target(start, count):
        if start + count > 250:
            return None
        given.append((start, count))
        return storage[0][start:start + count], storage[1][start:start + count]

    chunks = list(compiled.compiled_chunks(run.model, options, {}, seen[True].append, 256, 700, row_target=target))
    assert seen[True] == seen[False] and len(seen[True]) >= 3  # progress (and Ctrl-C) after each call, as before
    assert len(plain[0][0]) == 1 and len(plain) >= 4  # without a target: the initial state alone first
    assert len(given) >= 2 and given[0][0] == 0 and len(chunks) == len(plain) - 1  # with one: it leads the first rows
    assert np.shares_memory(chunks[0][1], storage[0])
    for i in range(3):
        assert np.concatenate([c[i] for c in chunks]).tobytes() == np.concatenate([c[i] for c in plain]).tobytes()
    assert [len(c[0]) for c in chunks[: len(given)]] == [c for _, c in given]  # the target's rows, as given
    start, count = given[-1]
    assert np.isfinite(storage[0][: start + count]).all() and np.isnan(storage[0][start + count :]).all()
    rows = np.zeros((8, 12))
    assert target_rows(lambda s, c: (rows[:c], rows[:c]), 0, 4, 12) is None  # one memory for both
    assert target_rows(lambda s, c: (rows[:c, :6], rows[:c, 6:]), 0, 4, 6) is None  # not contiguous
    assert target_rows(lambda s, c: (rows[:c], np.zeros((c + 1, 12))), 0, 4, 12) is None  # other shape
    assert target_rows(lambda s, c: (rows[:c].astype(np.float32), rows[4:4 + c]), 0, 4, 12) is None
    read_only = np.zeros((4, 12))
    read_only.flags.writeable = False
    assert target_rows(lambda s, c: (read_only, rows[:c]), 0, 4, 12) is None
    assert target_rows(lambda s, c: (rows[:c], rows[4:4 + c]), 0, 4, 12) is not None


def test_an_initial_state_that_is_not_finite_is_handed_on_alone_as_a_copy(monkeypatch):
    """(The config refuses such a state; the driver does not rely on it.) The first row goes
    alone, as a copy the sink checks, and the rows after it are asked for from row 1."""
    real = compiled.KernelState.__init__

    def nan_rate(state, *args):
        real(state, *args)
        state.v[2] = np.nan

    monkeypatch.setattr(compiled.KernelState, "__init__", nan_rate)
    run = _run(CREEP, [])
    storage = np.zeros((401, 12)), np.zeros((401, 12))
    given = []

    def target(start, count):
        given.append((start, count))
        return storage[0][start:start + count], storage[1][start:start + count]

    chunks = compiled.compiled_chunks(run.model, api.stepper_options(run), {}, row_target=target)
    t, _, v = next(chunks)
    assert t.tolist() == [0.0] and np.isnan(v[0, 2]) and not np.shares_memory(v, storage[1])
    with pytest.raises(NumericalError, match="diverged"):
        next(chunks)
    assert [start for start, _ in given] == [0, 1]


def test_a_sweep_points_rows_written_into_its_slot_travel_as_the_copying_paths(slots, monkeypatch):
    tasks = (PointTask(0, CREEP, "creep.toml", ("element.0.stiffness=1.5",), "simulate", False),
             PointTask(1, DIVERGENT, "divergent.toml", ("element.0.cubic=-1.0",), "simulate", False),
             PointTask(2, CREEP, "creep.toml", (), "simulate", False))
    kernel = _Kernel(monkeypatch)
    direct = stages.run_points(tasks, True)
    assert kernel.outputs[0][0].shape == (400, 12)  # the point's rows, not the loop's chunk buffer
    monkeypatch.setattr(TrajectoryWriter, "spare_rows", lambda self, start, count: None)
    copied = stages.run_points(tasks, True)
    for (mine, pack), (theirs, theirs_pack) in zip(direct, copied, strict=True):
        assert (mine.status, mine.message) == (theirs.status, theirs.message)
        if pack.slot >= 0:
            assert pack.offset > 0  # the body put around the rows where they lie
        for packed, outcome in ((pack, mine), (theirs_pack, theirs)):
            outcome.snapshot = packed.unpack(slots).snapshot if outcome.status == 0 else None
            if packed.slot >= 0:
                slots.release(packed.slot)
        if theirs.status == 0:
            assert_same_snapshot(mine.snapshot, theirs.snapshot)
    assert [o.status for o, _ in direct] == [0, 3, 0]
