"""One sweep point, run inside a worker process (a process-pool or a dask.distributed worker).

A task carries the config text and the point's overrides, never a model: the worker parses,
validates and assembles the model itself, runs the command's API function into an in-memory output
(:class:`fpend.hdf5.MemoryOutput`: what the single-run file would hold, no file) and returns it as
plain numpy arrays (:class:`fpend.hdf5.Snapshot`).
A worker process is started once and runs many points: imports and the compiled kernels (numba,
cached on disk) are loaded by its first point only.
"""

from __future__ import annotations

import functools
import os
import time
from dataclasses import dataclass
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
    every point then only applies its overrides and validates, as ``--set`` would (the tables
    its overrides leave alone validated once per template and kept: config.tablewise.KeptTables).
    A text that does not parse raises its ConfigError at every point alike."""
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
    from .stages import run_points

    return run_points((task,), pack=False)[0][0]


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


def run_points_packed(tasks: tuple[PointTask, ...]) -> list[PackedOutcome]:
    """:func:`run_point_packed` for a few points given as one task (one round trip through the
    executor for all of them; :func:`.runner.points_per_task`), run stage by stage (:func:`.stages.run_points`)."""
    from .stages import run_points

    return [packed for _, packed in run_points(tuple(tasks), pack=True)]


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


class PointChecks:
    """A point's run as its validation sees it: what a command's check and output estimate read
    of :class:`fpend.api.Run` (``loaded``, ``config``, ``model``), the model assembled on first
    use (:func:`fpend.api.assemble_model`: a ModelError refused at its key, as ``--set`` refuses
    it). A point whose assembly cannot fail (:func:`fpend.model.assembly_can_refuse`) and whose
    checks need no model is validated without one: the worker that runs it assembles it."""

    def __init__(self, loaded) -> None:
        self.loaded = loaded

    @property
    def config(self):
        return self.loaded.config

    @functools.cached_property
    def model(self):
        from fpend.api import assemble_model

        return assemble_model(self.loaded)


def check_points(task: CheckTask) -> CheckOutcome:
    """Every point as the run would validate it: config and overrides, the model (assembled when
    its assembly can refuse the config or a check needs it: :class:`PointChecks`), the command's
    own checks; stops at the first bad point."""
    global _checks_run
    began, began_cpu = time.perf_counter(), time.thread_time()
    first = _checks_run == 0
    _checks_run += 1
    from fpend.errors import ConfigError
    from fpend.model import assembly_can_refuse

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
            run = PointChecks(loaded)
            if assembly_can_refuse(loaded.config):
                run.model  # noqa: B018 (assembled now: its refusal is the point's)
            if entry.check is not None:
                entry.check(run)
        except ConfigError as err:
            seconds, cpu = time.perf_counter() - began, time.thread_time() - began_cpu
            return CheckOutcome(task.start, total, (point, err.message, err.file, err.line, err.key), seconds,
                                first_seconds or (seconds if first else 0.0), cpu, first_cpu or (cpu if first else 0.0))
        if task.reduce:
            total += 64 * loaded.config.system.pendula + 512
        elif entry.estimate_bytes is not None:
            total += entry.estimate_bytes(run)
    seconds, cpu = time.perf_counter() - began, time.thread_time() - began_cpu
    return CheckOutcome(task.start, total + 256 * (task.stop - task.start), None, seconds,
                        first_seconds or (seconds if first else 0.0), cpu, first_cpu or (cpu if first else 0.0))
