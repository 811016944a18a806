"""One sweep point, run inside a worker process (a process-pool or a dask.distributed worker).

A task carries the config text and the point's overrides, never a model: the worker parses,
validates and assembles the model itself, runs the command's API function into an in-memory output
(:class:`fpend.hdf5.MemoryOutput`: what the single-run file would hold, no file) and returns it as
plain numpy arrays (:class:`fpend.hdf5.Snapshot`).
A worker process is started once and runs many points: imports and the compiled kernels (numba,
cached on disk) are loaded by its first point only.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, replace
from typing import Any

# One thread per worker for BLAS/OpenMP: the workers are the parallelism, and a fixed thread count
# keeps the sums (so the bits) independent of the worker count.
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


@dataclass(frozen=True)
class PointTask:
    """What is sent to a worker: the point's number, the config text and its overrides."""

    point: int
    config_text: str
    source: str
    overrides: tuple[str, ...]
    command: str
    reduce: bool = False


@dataclass
class PointOutcome:
    """What comes back: exit status (0, 2, 3; 1 a bug), one-line message, the output as arrays."""

    point: int
    status: int
    message: str
    snapshot: Any = None  # fpend.hdf5.Snapshot on success
    seconds: float = 0.0  # wall time of the point inside the worker
    first_in_worker: bool = False  # the worker's first point: its seconds include the imports and kernel load
    warnings: tuple[str, ...] = ()  # the run's warnings (Summary.warnings): the result may be inaccurate
    cpu_seconds: float = 0.0  # CPU time of the point inside the worker (beside its wall time: a loaded machine)
    cpu_start: float = 0.0  # the worker's CPU clock (time.process_time) when the point started
    # (group, dataset) of the snapshot's time series written into the sweep file before this outcome
    # was journalled, and left out of its record (zeros when read back: fpend/sweep/journal.py)
    in_file: tuple[tuple[str, str], ...] = ()
    solve_cpu_seconds: float = 0.0  # of cpu_seconds, the solve's (fpend.api.Summary.solve_cpu_seconds)


_points_run = 0
_templates: dict = {}  # (config text, source) -> fpend.config.loading.ConfigTemplate: the last one parsed
_slots = None  # the local pool's shared slots (.transfer.SharedSlots); None: outcomes go inline
_freeze_after_first = False  # a local pool's worker: freeze what its first point leaves alive (initialize)


def initialize(slots=None) -> None:
    """Process-pool initializer: single-threaded numerics; called before numpy is imported.
    ``slots``: the :class:`.transfer.SharedSlots` the outcomes are handed back in."""
    global _slots, _freeze_after_first
    for name in _THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    _slots = slots
    _freeze_after_first = True
    keep_large_blocks()
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    _watch_parent()


_MMAP_THRESHOLD = 32 << 20  # bytes: blocks up to this size come from the heap, not from fresh mappings
_TRIM_THRESHOLD = 256 << 20  # bytes: free memory kept at the top of the heap before it is given back


def keep_large_blocks() -> None:
    """Let the C allocator (glibc's malloc) reuse freed megabyte blocks instead of mapping fresh
    pages for each: a point's output arrays, their pickle and the pipe's buffers are about 1 MB
    apiece, and by default every block of more than 128 KiB is a new mapping whose first touch
    costs a page fault per 4 KiB (on a virtual machine some 1 ms a MB, several times a point). A
    process that runs many points, or receives them, keeps its freed blocks for the next one
    instead. Only in processes fpend owns: its local pool's workers and the `fpend sweep` command
    line's process, which receives, journals and writes every point (the CLI calls it; a Python
    program that calls :func:`.runner.run_sweep` keeps its allocator's settings), never in a Dask
    worker, whose memory Dask manages; nothing happens where the C library has no ``mallopt``
    (not glibc)."""
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt(-3, _MMAP_THRESHOLD)  # M_MMAP_THRESHOLD (this also stops its dynamic adjustment)
    mallopt(-1, _TRIM_THRESHOLD)  # M_TRIM_THRESHOLD


def warm_up() -> None:
    """Import what every point needs (fpend's API, the HDF5 layer, numba's compiled-loop module),
    so that a worker's first point does not pay it; submitted once per worker as the pool starts."""
    import fpend.api  # noqa: F401
    import fpend.backends.compiled  # noqa: F401  (numba and the kernel's dispatchers)
    import fpend.hdf5  # noqa: F401
    import fpend.hdf5.memory  # noqa: F401  (imported lazily by fpend.hdf5: every point writes into one)
    import fpend.hdf5.snapshot  # noqa: F401


def _watch_parent() -> None:
    """Exit when the parent dies (SIGKILL gives it no chance to stop the pool): a pool worker
    would otherwise wait on its task queue forever."""
    import threading

    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="fpend-parent-watch", daemon=True).start()


def config_template(text: str, source: str):
    """The sweep's config text parsed once per process (:class:`fpend.config.loading.ConfigTemplate`):
    every point then only applies its overrides and validates, as ``--set`` would. A text that
    does not parse raises its ConfigError at every point alike."""
    key = (text, source)
    template = _templates.get(key)
    if template is None:
        from fpend.config.loading import parse_config_template

        template = parse_config_template(text, source)
        _templates.clear()  # one sweep at a time: keep only the last text
        _templates[key] = template
    return template


def _freeze_start_up() -> None:
    """Move every object alive after a pool worker's first point (the imports, numba's and
    LLVM's objects, the compiled kernels: some 130,000) into the permanent generation of the
    garbage collector, which its later collections skip: each point allocates enough to start a
    young collection or two, and these objects, alive to the end of the process, would be walked
    again whenever an older generation is collected (the command line's own process does the
    same after its imports: fpend/collector.py). Only in processes fpend owns (the local pool's
    workers), never in a Dask worker."""
    import gc

    gc.freeze()


def run_point(task: PointTask) -> PointOutcome:
    """Run one point; every failure becomes a status and a message, never an exception.

    The command's API function writes into a :class:`fpend.hdf5.MemoryOutput` (the groups a
    single-run file would hold, as arrays, no file), which comes back as the outcome's snapshot."""
    return _run_points((task,), pack=False)[0][0]


class _PointRun:
    """One point run in stages (:func:`fpend.api.simulate_stages` for ``simulate``; other
    commands in one stage), so that a task of several points runs each stage for all of its
    points one after the other (:func:`_run_points`). Every failure becomes the outcome's status
    and message. ``seconds`` and ``cpu``: the point's own wall and CPU time, summed over its
    stages."""

    def __init__(self, task: PointTask, first: bool, slots: Any = None) -> None:
        self.task = task
        self.first = first
        self.seconds = self.cpu = 0.0
        self.stages = None  # the command's stages (a generator), while some are left
        self.output = None
        self.summary = None
        self.outcome: PointOutcome | None = None
        self.slots = slots  # the local pool's shared slots, when the outcome is to be packed into one
        self.slot: int | None = None  # the slot taken for its rows (MemoryOutput's arena), if any
        self.arena = None

    def _arena(self, rows: int, width: int) -> Any:
        """A shared slot's end for the run's rows (:class:`fpend.hdf5.arena.RowArena`), where the
        encoded body will hold them (:func:`pack_outcome`); None when there is no slot to take."""
        from fpend.hdf5.arena import RowArena

        from .transfer import _MIN_SLOT_BYTES

        size = 8 * rows * width
        if size < _MIN_SLOT_BYTES:  # a small body goes inline
            return None
        slot = self.slots.take(size)
        if slot is None:
            return None
        arena = RowArena(self.slots.region(slot), rows, width)
        if not arena.fits:
            self.slots.release(slot)
            return None
        self.slot, self.arena = slot, arena
        return arena

    def step(self) -> None:
        """Run the point's next stage (nothing when it is done)."""
        if self.outcome is not None:
            return
        start, cpu = time.perf_counter(), time.process_time()
        try:
            self._step()
        except Exception as err:  # a bug in one point must not stop the sweep
            self._fail(err)
        finally:
            self.seconds += time.perf_counter() - start
            self.cpu += time.process_time() - cpu

    def _step(self) -> None:
        from fpend import api

        if self.stages is None:
            from fpend.hdf5 import MemoryOutput
            from fpend.model import build_model

            from .commands import POINT_COMMANDS

            task = self.task
            loaded = config_template(task.config_text, task.source).load(task.overrides)
            run = api.Run(loaded, build_model(loaded.config))
            # the sweep file keeps the config and its resolved text once, not per point
            in_place = self.slots is not None and not task.reduce
            self.output = MemoryOutput(keep_config_text=False, keep_config_resolved=False,
                                       arena=self._arena if in_place else None)
            name = POINT_COMMANDS[task.command].api_function
            if name == "simulate":
                self.stages = api.simulate_stages(run, self.output)
            else:  # in one stage
                self.summary = getattr(api, name)(run, self.output)
                self._done()
                return
        try:
            next(self.stages)
        except StopIteration as done:
            self.summary = done.value
            self._done()

    def _done(self) -> None:
        snapshot = self.output.snapshot()
        # every point carries the attribute, so that /sweep/warnings exists whichever point lays out the file
        snapshot.attrs.setdefault("warnings", "")
        if self.task.reduce:
            from .reduce import reduce_snapshot

            snapshot = reduce_snapshot(snapshot)
        summary = self.summary
        warnings = tuple(getattr(summary, "warnings", ()) or ())
        self.outcome = PointOutcome(self.task.point, 0, "", snapshot, 0.0, self.first, warnings,
                                    solve_cpu_seconds=getattr(summary, "solve_cpu_seconds", 0.0))
        self.stages = self.output = None

    def _fail(self, err: Exception) -> None:
        from fpend.errors import EXIT_INTERNAL, FpendError

        if isinstance(err, FpendError):
            self.outcome = PointOutcome(self.task.point, err.exit_code, str(err), None, 0.0, self.first)
        else:
            self.outcome = PointOutcome(self.task.point, EXIT_INTERNAL, f"internal error ({type(err).__name__}: {err})",
                                        None, 0.0, self.first)
        if self.stages is not None:
            self.stages.close()  # its output is discarded
        self.stages = self.output = None
        self.release()

    def release(self) -> None:
        """Give back the slot taken for the rows (a failed point: its outcome holds no rows)."""
        if self.slot is not None:
            self.slots.release(self.slot)
            self.slot = self.arena = None


_STAGES = 3  # stages of the longest command (fpend.api.simulate_stages: open, solve, finish)


def _run_points(tasks: tuple[PointTask, ...], pack: bool) -> list[tuple[PointOutcome, PackedOutcome | None]]:
    """Run ``tasks`` stage by stage: each stage of every point, then the next stage of every point
    (the same code runs a few times in a row and finds the processor's caches warm; each point's
    result stays the same: its stages run in their order on its own data); then each outcome,
    encoded (``pack``, :func:`pack_outcome`) or not.

    The time of the whole run is shared out: each point's ``seconds`` and ``cpu_seconds`` are its
    own stages', and the last point takes the rest (the loop between stages); its CPU clock span
    (``cpu_start`` to the packed ``cpu_end``) is laid end to end with the others', so that the
    spans cover the run once, in point order, without overlapping."""
    global _points_run
    began, began_cpu = time.perf_counter(), time.process_time()
    runs = []
    for task in tasks:
        runs.append(_PointRun(task, _points_run == 0, _slots if pack else None))
        _points_run += 1
    try:
        for _ in range(_STAGES):
            for point_run in runs:
                point_run.step()
        for point_run in runs:  # (a command with more stages: the rest one point at a time)
            while point_run.outcome is None:
                point_run.step()
        results = []
        clock = began_cpu
        for index, point_run in enumerate(runs):
            outcome = point_run.outcome
            outcome.seconds, outcome.cpu_seconds, outcome.cpu_start = point_run.seconds, point_run.cpu, clock
            last = index == len(runs) - 1
            if last:  # the rest of the run's time: between the stages
                outcome.seconds = time.perf_counter() - began - sum(r.seconds for r in runs[:-1])
                if pack:
                    outcome.seconds -= sum(packed.pack_seconds for _, packed in results)
                outcome.cpu_seconds = time.process_time() - clock
            packed = pack_outcome(outcome, point_run.slot, point_run.arena) if pack else None  # (cpu_start: this span's start)
            point_run.slot = point_run.arena = None  # (the slot is the parent's now, or given back)
            if packed is not None:
                if not last:  # its span ends where its own CPU does (the last one's: at its packing's end)
                    packed = replace(packed, cpu_end=clock + outcome.cpu_seconds + packed.pack_cpu)
                clock = packed.cpu_end
            else:
                clock += outcome.cpu_seconds
            results.append((outcome, packed))
        return results
    finally:
        if runs[0].first and _freeze_after_first:
            _freeze_start_up()


@dataclass(frozen=True)
class PackedOutcome:
    """A :class:`PointOutcome` encoded once, in the worker (:func:`.transfer.encode`: protocol 5,
    the arrays out of band): the parent journals this very body and decodes it once, its arrays
    as views, to write the file. The body is ``payload`` (inline) or lies in slot ``slot`` of the
    local pool's shared memory (:class:`.transfer.SharedSlots`, ``length`` bytes);
    ``pack_seconds`` the worker's time to encode it.

    ``process``, ``cpu_start`` and ``cpu_end`` (the worker's process id and its CPU clock when the
    point started and when its outcome was packed) let the parent count the CPU a worker spends
    between two of its points: sending a result back and taking the next task (the executor's
    share of a point, which no timer inside a point sees)."""

    point: int
    payload: bytes | None
    pack_seconds: float
    process: int = 0
    cpu_start: float = 0.0
    cpu_end: float = 0.0
    slot: int = -1
    length: int = 0
    pack_cpu: float = 0.0  # the worker's CPU time to encode it
    offset: int = 0  # where the body starts in its slot

    def body(self, slots=None) -> bytes | memoryview:
        """The encoded outcome (a view into ``slots`` when it came in a slot)."""
        return self.payload if self.slot < 0 else slots.view(self.slot, self.length, self.offset)

    def unpack(self, slots=None) -> PointOutcome:
        from .transfer import decode

        return decode(self.body(slots))


def run_point_packed(task: PointTask) -> PackedOutcome:
    """:func:`run_point`, its outcome encoded here (what a sweep's executor returns to the parent)."""
    return run_points_packed((task,))[0]


def pack_outcome(outcome: PointOutcome, slot: int | None = None, arena: Any = None) -> PackedOutcome:
    """``outcome`` encoded (:func:`.transfer.encode`), into a shared slot when there is one.

    ``slot``: the slot already taken for the run's rows, whose end is ``arena``
    (:class:`fpend.hdf5.arena.RowArena`). When the body's last arrays are those rows, laid end
    to end there as the body lays them out, the body is put so that they fall where they are:
    only what comes before them is written (``offset`` into the slot); else the body is written
    whole (joined first when it holds rows of the arena, which the writing could overwrite)."""
    from .transfer import encode

    start, cpu = time.perf_counter(), time.process_time()
    pieces, length = encode(outcome)
    offset = 0
    if slot is None:
        slot = _slots.take(length) if _slots is not None else None
        if slot is not None:
            _slots.write(slot, pieces)
    else:
        head = _in_place(pieces, arena)
        if head is not None:
            count, offset = head
            _slots.write(slot, pieces[:count], offset)
        elif length <= _slots.slot_bytes:
            _slots.write(slot, [b"".join(pieces)] if arena.used else pieces)
        else:
            _slots.release(slot)
            slot = None
    if slot is None:
        payload, slot = b"".join(pieces), -1
    else:
        payload = None
    end_cpu = time.process_time()
    return PackedOutcome(outcome.point, payload, time.perf_counter() - start, os.getpid(), outcome.cpu_start,
                         end_cpu, slot, length, end_cpu - cpu, offset)


def _in_place(pieces: list[Any], arena: Any) -> tuple[int, int] | None:
    """(pieces to write, offset into the slot) when the last of ``pieces`` are all that ``arena``
    handed out, end to end in the order of the body (then the body starts where those before
    them reach to them); None otherwise."""
    import numpy as np

    if arena is None or not arena.used:
        return None
    reach = None  # address the next piece (going back from the end) must end at
    covered = 0
    count = len(pieces)
    while count and covered < arena.used:
        piece = pieces[count - 1]
        if isinstance(piece, bytes):
            return None  # (padding between rows: they were not laid out as the body lays them)
        size = piece.nbytes
        address = np.frombuffer(piece, dtype=np.uint8).ctypes.data if size else 0
        if not arena.holds(address, size) or (reach is not None and address + size != reach):
            return None
        reach, covered, count = address, covered + size, count - 1
    if covered != arena.used:
        return None
    before = sum(len(p) if isinstance(p, bytes) else p.nbytes for p in pieces[:count])
    offset = arena.offset_of(reach) - before
    return (count, offset) if offset >= 0 and offset % 8 == 0 else None


def run_points_packed(tasks: tuple[PointTask, ...]) -> list[PackedOutcome]:
    """:func:`run_point_packed` for a few points given as one task (one round trip through the
    executor for all of them; :func:`.runner.points_per_task`), run stage by stage (:func:`_run_points`)."""
    return [packed for _, packed in _run_points(tuple(tasks), pack=True)]


@dataclass(frozen=True)
class CheckTask:
    """Validate points ``start`` to ``stop - 1`` of a grid (given by its dims' keys and TOML values)."""

    config_text: str
    source: str
    overrides: tuple[str, ...]
    keys: tuple[str, ...]
    literals: tuple[tuple[str, ...], ...]
    command: str
    reduce: bool
    start: int
    stop: int


@dataclass
class CheckOutcome:
    """The estimated output bytes of the points checked, and the first bad point's error, if any:
    (point, message, file, line, key) of its ConfigError."""

    start: int
    estimate: int
    error: tuple | None = None
    seconds: float = 0.0  # wall time of the checks
    first_seconds: float = 0.0  # of which the first check in this process (it carries the imports)
    cpu_seconds: float = 0.0  # the same two as CPU time of the thread that checked
    first_cpu_seconds: float = 0.0


_checks_run = 0


def check_points(task: CheckTask) -> CheckOutcome:
    """Every point as the run would validate it: config and overrides, the model, the command's
    own checks; stops at the first bad point."""
    global _checks_run
    began, began_cpu = time.perf_counter(), time.thread_time()
    first = _checks_run == 0
    _checks_run += 1
    from fpend.api import Run
    from fpend.errors import ConfigError
    from fpend.model import build_model

    from .commands import POINT_COMMANDS

    entry = POINT_COMMANDS[task.command]
    shape = tuple(len(v) for v in task.literals)
    total = 0
    first_seconds = first_cpu = 0.0
    for point in range(task.start, task.stop):
        if first and point == task.start + 1:
            first_seconds, first_cpu = time.perf_counter() - began, time.thread_time() - began_cpu
        index, rest = [], point
        for size in reversed(shape):  # C order: the last dim fastest
            index.append(rest % size)
            rest //= size
        index.reverse()
        point_overrides = tuple(f"{k}={lit[i]}" for k, lit, i in zip(task.keys, task.literals, index, strict=True))
        try:
            loaded = config_template(task.config_text, task.source).load(task.overrides + point_overrides)
            run = Run(loaded, build_model(loaded.config))
            if entry.check is not None:
                entry.check(run)
        except ConfigError as err:
            seconds, cpu = time.perf_counter() - began, time.thread_time() - began_cpu
            return CheckOutcome(task.start, total, (point, err.message, err.file, err.line, err.key), seconds,
                                first_seconds or (seconds if first else 0.0), cpu, first_cpu or (cpu if first else 0.0))
        if task.reduce:
            total += 64 * run.model.n + 512
        elif entry.estimate_bytes is not None:
            total += entry.estimate_bytes(run)
    seconds, cpu = time.perf_counter() - began, time.thread_time() - began_cpu
    return CheckOutcome(task.start, total + 256 * (task.stop - task.start), None, seconds,
                        first_seconds or (seconds if first else 0.0), cpu, first_cpu or (cpu if first else 0.0))
