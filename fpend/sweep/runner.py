"""`fpend sweep`: validate every point, run them on an executor, stream them into one file.

Order of work (README.md, "Sweeps"): the grid is formed and every point is validated as
``--set`` would validate it, with the command's own checks, before anything runs; the output size
is estimated and refused above the limit; then points run on the executor and each finished one
is journalled (:mod:`.journal`) and written into the file (:class:`fpend.hdf5.SweepFile`).
Ctrl-C and SIGTERM stop the sweep with the file readable and the done points kept; ``--resume``
runs only what is left (after SIGKILL too, from the file and the journal).
"""

from __future__ import annotations

import copy
import os
import re
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fpend.errors import ConfigError, Interrupted, UsageError

from . import spec
from .commands import POINT_COMMANDS
from .executors import points_per_task, tapered
from .journal import Journal, fingerprint, journal_path
from .planned import Plans
from .signals import Signals as _Signals
from .transfer import decode_laid_out, leave_out, leave_out_buffers
from .worker import (
    CheckTask,
    PackedOutcome,
    PointOutcome,
    PointTask,
    check_points,
    run_points_packed,
)

DEFAULT_MAX_OUTPUT = 4 << 30  # bytes: a sweep estimated larger is refused unless --max-output says more
_WARNINGS_KEPT = 20  # warnings listed in the summary (all are in /sweep/warnings)
_FLUSH_SECONDS = 0.5  # the file is flushed at least this often while points stream in
_UNITS = {"": 1, "b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12,
          "kib": 1 << 10, "mib": 1 << 20, "gib": 1 << 30, "tib": 1 << 40}


def parse_size(text: str, where: str = "--max-output") -> int:
    """``"4 GiB"``, ``"500MB"``, ``"1e9"`` -> bytes."""
    m = re.fullmatch(r"\s*([0-9.eE+]+)\s*([A-Za-z]*)\s*", str(text))
    unit = m.group(2).lower() if m else ""
    try:
        value = float(m.group(1)) if m else -1.0
    except ValueError:
        value = -1.0
    if not m or unit not in _UNITS or value <= 0:
        raise UsageError(f"{where}: expected a size like 4GiB, 500MB or 1e9 (bytes), got {text!r}")
    return int(value * _UNITS[unit])


def human_size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} TiB"


@dataclass
class SweepSummary:
    """What a sweep did, for the closing line and ``--json``."""

    output: str
    command: str
    points: int
    already_done: int
    ran: int
    failures: dict[int, int]
    wall_seconds: float
    executor: str
    workers: int
    dims: list[str] = field(default_factory=list)
    replayed: int = 0  # points finished before an interruption, taken from the journal on --resume
    timing: dict[str, float] = field(default_factory=dict)  # where the time went (see _Collector.timing)
    warnings: list[str] = field(default_factory=list)  # "sweep point K of N (overrides): text", first ones
    warned_points: int = 0  # points of this run whose result came with a warning
    warnings_dropped: int = 0  # warnings past the first _WARNINGS_KEPT (in /sweep/warnings only)

    def as_dict(self) -> dict:
        return {
            "command": "sweep", "point_command": self.command, "output": self.output, "points": self.points,
            "dims": self.dims, "already_done": self.already_done, "replayed": self.replayed, "ran": self.ran,
            "failed": sum(self.failures.values()),
            "failures_by_status": {str(k): v for k, v in sorted(self.failures.items())},
            "wall_seconds": self.wall_seconds,
            "points_per_second": self.ran / self.wall_seconds if self.wall_seconds > 0 else 0.0,
            "executor": self.executor, "workers": self.workers, "timing": self.timing,
            "warned_points": self.warned_points, "warnings": list(self.warnings),
        }


@dataclass
class SweepRequest:
    """Everything `fpend sweep` was asked (CLI flags; None means: from [sweep], else the default)."""

    config: Path
    dims: Sequence[spec.Dim] = ()
    command: str | None = None
    executor: str = "local"
    workers: int | None = None
    scheduler: str | None = None
    resume: bool = False
    output: str | os.PathLike | None = None  # the raw text: "out/" must stay a folder name (refused)
    overrides: Sequence[str] = ()
    reduce: bool | None = None
    max_output: str | None = None
    progress: Callable[[int, int, int], None] | None = None  # (done, failed, total) as points finish


Progress = Callable[[int, int, int], None]  # (done, failed, total)


def _file_text(path: Path) -> str:
    try:
        return path.read_bytes().decode("utf-8-sig")
    except OSError as err:
        raise ConfigError(f"cannot read: {err.strerror or err}", file=str(path)) from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"not UTF-8 text (byte {err.start})", file=str(path)) from None


def default_output(config: Path, output_file: str | None) -> Path:
    """``[output].file`` next to the config when given, else ``CONFIG.sweep.h5``."""
    if output_file:
        return config.parent / output_file
    return config.with_suffix(".sweep.h5")


_IN_PROCESS_CHECKS = 256  # points: a sweep this small is validated here, without starting workers


def _check_tasks(text: str, source: str, overrides: Sequence[str], grid: spec.Grid, command: str, reduce: bool,
                 chunk: int):
    keys = tuple(d.key for d in grid.dims)
    literals = tuple(d.literals for d in grid.dims)
    for start in range(0, grid.size, chunk):
        yield CheckTask(text, source, tuple(overrides), keys, literals, command, reduce, start,
                        min(start + chunk, grid.size))


def validate_points(text: str, source: str, overrides: Sequence[str], grid: spec.Grid, command: str,
                    reduce: bool, executor=None, timing: dict[str, float] | None = None) -> int:
    """Validate every point (raises the lowest bad point's ConfigError); returns the estimated
    output bytes. Large sweeps are validated in chunks on the executor's workers. ``timing``
    receives ``validate_seconds`` (the checks' wall time, wherever they ran) and
    ``validate_first_seconds`` (of which each process's first check, which carries its imports),
    and the same two as CPU time (``validate_cpu_seconds``, ``validate_first_cpu_seconds``)."""
    if executor is None or grid.size <= _IN_PROCESS_CHECKS:
        outcomes = [check_points(t) for t in _check_tasks(text, source, overrides, grid, command, reduce, grid.size)]
    else:
        chunk = max(64, -(-grid.size // (8 * executor.workers)))
        tasks = _check_tasks(text, source, overrides, grid, command, reduce, chunk)
        outcomes = list(executor.run(tasks, window=2 * executor.workers, function=check_points))
    if timing is not None:
        timing["validate_seconds"] = sum(o.seconds for o in outcomes)
        timing["validate_first_seconds"] = sum(o.first_seconds for o in outcomes)
        timing["validate_cpu_seconds"] = sum(o.cpu_seconds for o in outcomes)
        timing["validate_first_cpu_seconds"] = sum(o.first_cpu_seconds for o in outcomes)
    errors = sorted(o.error for o in outcomes if o.error is not None)
    if errors:  # every chunk before the lowest bad point was checked whole: the same point every time
        point, message, file, line, key = errors[0]
        raise spec.point_error(ConfigError(message, file=file, line=line, key=key), grid, point)
    return sum(o.estimate for o in outcomes)


class _Collector:
    """Writes outcomes into the file; holds them back until the layout is fixed, so that the
    layout comes from the lowest-numbered successful point whatever order points finish in."""

    def __init__(self, sweep_file, journal: Journal, grid: spec.Grid, signals: _Signals) -> None:
        self.signals = signals
        self.file = sweep_file
        self.journal = journal
        self.grid = grid
        status = sweep_file.status()
        self.done = status >= 0
        self.done_count = int(self.done.sum())  # kept as points are done (progress asks at every point)
        self.failures: dict[int, int] = _failures(status)  # by exit status, earlier runs included
        self.held: dict[int, PointOutcome] = {}
        self.plans = Plans(sweep_file)  # the layouts of the bodies read, planned (.planned)
        self.scan = 0
        self._flushed = time.monotonic()
        # seconds: in workers (first points apart: they carry start-up; pickling the outcome
        # included), and here unpickling, journalling and writing (layout_seconds: the file's
        # layout, made once per sweep, is a part of write_seconds; the *_cpu_seconds: the same
        # as CPU time of this thread, which a loaded machine does not inflate)
        # worker_between_seconds: CPU of a worker between two of its points (sending the result,
        # taking the next task), over worker_between_points such gaps; worker_overhead_cpu_seconds:
        # the workers' CPU in their points (first points apart) besides the solves' CPU, which is
        # worker_solve_cpu_seconds; planned_points: points written by the plan of their layout (.planned)
        self.timing = {"worker_seconds": 0.0, "worker_first_seconds": 0.0, "first_points": 0.0, "write_seconds": 0.0,
                       "layout_seconds": 0.0, "worker_cpu_seconds": 0.0, "worker_between_seconds": 0.0,
                       "worker_between_points": 0.0, "shared_points": 0.0, "write_cpu_seconds": 0.0,
                       "layout_cpu_seconds": 0.0, "worker_overhead_cpu_seconds": 0.0,
                       "worker_solve_cpu_seconds": 0.0, "planned_points": 0.0}
        self._worker_cpu: dict[int, float] = {}  # worker process -> its CPU clock when it packed its last point
        self.warnings: list[str] = []  # the first _WARNINGS_KEPT, in the order points finished
        self.warned_points = 0
        self.warnings_dropped = 0

    def add(self, outcome: PointOutcome, journalled: bool = False, packed: PackedOutcome | None = None,
            slots=None) -> None:
        """Journal (unless ``journalled``: replayed from the journal) and write one outcome;
        ``packed``: the worker's encoding of it, journalled as it is (its body in ``slots``, the
        local pool's shared slots, when it came in one: then nothing of it is kept after this call)."""
        start, cpu = time.perf_counter(), time.thread_time()
        if not journalled:
            self._account(outcome, packed)
        with self.signals.critical():
            self._add(outcome, journalled, packed, slots)
        self.timing["write_seconds"] += time.perf_counter() - start
        self.timing["write_cpu_seconds"] += time.thread_time() - cpu

    def add_task(self, batch: Sequence[PackedOutcome], slots=None) -> None:
        """Decode, journal and write the outcomes of one executor task (a few points, in the order
        they came): as :meth:`add` of each one after the other, but step by step over all of
        them once the file has its layout (every point's time series first, then all of their
        records in one journal write, then each point into the file), so that each step's code
        runs a few times in a row. The journal's guarantee is the same: a point's record is
        written after its time series, and before its status. A body of a layout already read
        and checked against the file goes by its plan (:mod:`.planned`): its values read where
        they lie, not decoded."""
        start, cpu = time.perf_counter(), time.thread_time()
        if not self.file.has_layout:
            outcomes = [decode_laid_out(packed.body(slots))[0] for packed in batch]
            self.timing["write_seconds"] += time.perf_counter() - start
            self.timing["write_cpu_seconds"] += time.thread_time() - cpu
            for outcome, packed in zip(outcomes, batch, strict=True):
                self.add(outcome, packed=packed, slots=slots)
            return
        read = [self.plans.read(packed.body(slots)) for packed in batch]
        for (outcome, _, _, _), packed in zip(read, batch, strict=True):
            self._account(outcome, packed)
        with self.signals.critical():
            records, written = [], []
            for (outcome, laid_out, plan, buffers), packed in zip(read, batch, strict=True):
                if self.done[outcome.point]:
                    written.append(None)
                    continue
                body = packed.body(slots)
                in_file: tuple[tuple[str, str], ...] = ()
                left_out = None
                if plan is not None:
                    in_file = plan.file.write_time_series(outcome.point, buffers)
                    drop = plan.file.series_buffers
                    left_out = leave_out_buffers(body, drop, laid_out) if in_file and drop is not None else None
                elif outcome.status == 0 and self.file.mismatch(outcome.snapshot) is None:
                    in_file = self.file.write_time_series(outcome.point, outcome.snapshot)
                    groups = outcome.snapshot.groups
                    left_out = (leave_out(body, [groups[g].variables[v].values for g, v in in_file], laid_out)
                                if in_file else None)
                records.append((outcome, left_out, in_file) if left_out is not None else (outcome, body, ()))
                written.append(in_file)
            self.journal.append_many(records)
            for (outcome, _, plan, buffers), in_file in zip(read, written, strict=True):
                if in_file is None:
                    continue
                if plan is None:
                    self._write(outcome, in_file)
                    continue
                plan.file.write_point(outcome.point, buffers, in_file)
                self._mark_done(outcome.point)
                self.timing["planned_points"] += 1
                if time.monotonic() - self._flushed > _FLUSH_SECONDS:
                    self.flush()
        self.timing["write_seconds"] += time.perf_counter() - start
        self.timing["write_cpu_seconds"] += time.thread_time() - cpu

    def _account(self, outcome: PointOutcome, packed: PackedOutcome | None) -> None:
        """The worker's timers and the point's warnings into the sweep's totals (a point that ran)."""
        kind = "worker_first_seconds" if outcome.first_in_worker else "worker_seconds"
        packing = packed.pack_seconds if packed is not None else 0.0
        self.timing[kind] += outcome.seconds + packing
        self.timing["worker_cpu_seconds"] += getattr(outcome, "cpu_seconds", 0.0) + packing
        if not outcome.first_in_worker:  # its CPU besides the solve's: worker_seconds' part as CPU time
            point_cpu = (packed.cpu_end - packed.cpu_start if packed is not None and packed.process
                         else getattr(outcome, "cpu_seconds", 0.0) + packing)
            self.timing["worker_overhead_cpu_seconds"] += point_cpu - getattr(outcome, "solve_cpu_seconds", 0.0)
            self.timing["worker_solve_cpu_seconds"] += getattr(outcome, "solve_cpu_seconds", 0.0)
        self.timing["first_points"] += outcome.first_in_worker
        if packed is not None and packed.process:
            last = self._worker_cpu.get(packed.process)
            if last is not None and packed.cpu_start >= last:
                self.timing["worker_between_seconds"] += packed.cpu_start - last
                self.timing["worker_between_points"] += 1
            self._worker_cpu[packed.process] = packed.cpu_end
        if outcome.status == 0 and outcome.warnings and not self.done[outcome.point]:
            self.warned_points += 1
            where = f"sweep point {outcome.point + 1} of {self.grid.size} ({self.grid.describe(outcome.point)})"
            for text in outcome.warnings:
                if len(self.warnings) < _WARNINGS_KEPT:
                    self.warnings.append(f"{where}: {text}")
                else:
                    self.warnings_dropped += 1

    def _add(self, outcome: PointOutcome, journalled: bool, packed: PackedOutcome | None, slots) -> None:
        if self.done[outcome.point]:
            return
        in_file = outcome.in_file
        if not journalled:
            body = packed.body(slots) if packed is not None else None
            left_out = None
            if (body is not None and self.file.has_layout and self.file.has_time_series and outcome.status == 0
                    and self.file.mismatch(outcome.snapshot) is None):
                # its time series go into the file first, and the journal keeps the rest of the
                # worker's bytes: the megabytes are written once (fpend/sweep/journal.py)
                in_file = self.file.write_time_series(outcome.point, outcome.snapshot)
                groups = outcome.snapshot.groups
                left_out = leave_out(body, [groups[g].variables[v].values for g, v in in_file]) if in_file else None
            if left_out is not None:
                self.journal.append(outcome, left_out, in_file=in_file)
            elif body is not None:  # (written already or not: the whole body, replayed as it is)
                self.journal.append(outcome, body)
            else:
                self.journal.append(outcome)
        if not self.file.has_layout:
            # held until the layout is made: its own copy of the arrays (they may view a slot)
            self.held[outcome.point] = copy.deepcopy(outcome) if packed is not None and packed.slot >= 0 else outcome
            self._mark_done(outcome.point)
            self._try_layout()
            return
        self._write(outcome, in_file)

    def _try_layout(self) -> None:
        while self.scan < self.done.size and self.done[self.scan]:
            outcome = self.held.get(self.scan)
            if outcome is not None and outcome.status == 0:
                began, cpu = time.perf_counter(), time.thread_time()
                # the failures written before it (done, not held) get their blocks' fill values
                early = [int(p) for p in np.flatnonzero(self.done) if int(p) not in self.held]
                self.file.create_layout(outcome.snapshot, outcome.point, early)
                self.timing["layout_seconds"] += time.perf_counter() - began
                self.timing["layout_cpu_seconds"] += time.thread_time() - cpu
                for held in sorted(self.held.values(), key=lambda o: o.point):
                    self._write(held)
                self.held.clear()
                return
            self.scan += 1
        # no success yet: failures need no layout
        for point in [p for p, o in self.held.items() if o.status != 0]:
            self._write(self.held.pop(point))

    def _write(self, outcome: PointOutcome, in_file: tuple[tuple[str, str], ...] = ()) -> None:
        """Write one outcome (``in_file``: its datasets already in the file, checked against the layout)."""
        status, message, snapshot = outcome.status, outcome.message, outcome.snapshot
        if status == 0 and not in_file:
            reason = self.file.mismatch(snapshot)
            if reason is not None:
                status, message, snapshot = 2, f"sweep point {outcome.point + 1} ({self.grid.describe(outcome.point)}): {reason}", None
        self.file.write_point(outcome.point, status, message, snapshot, in_file)
        self._mark_done(outcome.point)
        if status != 0:
            self.failures[status] = self.failures.get(status, 0) + 1
        if time.monotonic() - self._flushed > _FLUSH_SECONDS:
            self.flush()

    def _mark_done(self, point: int) -> None:
        if not self.done[point]:
            self.done[point] = True
            self.done_count += 1

    def flush(self) -> None:
        with self.signals.critical():
            self.file.flush()
        self._flushed = time.monotonic()


def run_sweep(request: SweepRequest, progress: Progress | None = None) -> SweepSummary:
    """Run a sweep (see the module docstring); raises ConfigError/UsageError before any run."""
    if progress is not None:
        request = replace(request, progress=progress)
    from fpend.config import load_config

    from .executors import make_executor

    start, cpu, main_cpu = time.perf_counter(), time.process_time(), time.thread_time()
    config_path = Path(request.config)
    base = load_config(config_path, request.overrides)
    table = base.config.sweep
    text, source = _file_text(config_path), str(config_path)
    dims = list(request.dims) or spec.table_dims(table, base)
    command = request.command or (table.command if table and table.command else "simulate")
    if command not in POINT_COMMANDS:
        raise UsageError(f"--command {command!r}: expected one of {', '.join(POINT_COMMANDS)}")
    reduce = bool(request.reduce if request.reduce is not None else (table.reduce if table else False))
    limit_text = request.max_output or (table.max_output if table else None)
    limit = parse_size(limit_text) if limit_text else DEFAULT_MAX_OUTPUT
    grid = spec.make_grid(dims)
    path = _output_path(request, config_path, base)
    executor = make_executor(request.executor, request.workers, request.scheduler)
    with ExitStack() as stack:
        # workers are needed to validate a large sweep; a local pool is started at once anyway, so
        # that its workers start (spawn, imports) while this process validates the points
        started = grid.size > _IN_PROCESS_CHECKS or executor.name == "local"
        if started:
            stack.enter_context(executor)
        checks: dict[str, float] = {}
        estimate = validate_points(text, source, request.overrides, grid, command, reduce,
                                   executor if started else None, checks)
        if estimate > limit:
            raise UsageError(f"the sweep's output would take about {human_size(estimate)} ({grid.size} points),"
                             f" over the limit of {human_size(limit)}: raise it with --max-output SIZE,"
                             " keep scalar summaries with --reduce, or sweep fewer points")
        summary = _run(request, stack, executor, started, grid, text, source, command, reduce, base, path, start,
                       estimate // max(grid.size, 1))
    summary.timing.update(checks)
    summary.timing["parent_cpu_seconds"] = time.process_time() - cpu  # this process, all its threads
    # of which its main thread; the rest is the executor's threads (sending tasks, receiving results)
    summary.timing["parent_main_cpu_seconds"] = time.thread_time() - main_cpu
    return summary


def _output_path(request: SweepRequest, config_path: Path, base) -> Path:
    """The sweep file, checked against the output policy (:func:`fpend.outputs.check_target`:
    no folder, no trailing slash, not the config) before any point is validated or run."""
    from fpend.outputs import check_target

    raw = os.fspath(request.output) if request.output is not None else default_output(config_path, base.config.output.file)
    return check_target(raw, [("the config", config_path)])


def _run(request: SweepRequest, stack: ExitStack, executor, started: bool, grid: spec.Grid, text: str, source: str,
         command: str, reduce: bool, base, path: Path, start: float, point_bytes: int) -> SweepSummary:
    """The run phase of :func:`run_sweep`, once every point is valid (``point_bytes``: the
    estimated output of one point)."""
    key = fingerprint(text, *request.overrides, command, str(int(reduce)),
                      *(f"{d.key}={','.join(d.literals)}" for d in grid.dims))
    journal = Journal(journal_path(path), key)
    sweep_file, replay, kept = _open_output(path, request.resume, base, grid, command, reduce, key, journal,
                                            request.overrides)
    signals = _Signals()
    try:
        with signals:
            collector = _Collector(sweep_file, journal, grid, signals)
            already = int(collector.done.sum())
            replayed = 0
            for outcome in replay:  # lazily: one journalled point in memory at a time
                if outcome.in_file and not kept:  # its time series were in the file that is gone: run it again
                    continue
                replayed += int(not collector.done[outcome.point])
                collector.add(outcome, journalled=True)
            collector.flush()
            journal.open(fresh=not request.resume)
            tasks = (PointTask(p, text, source, tuple(request.overrides) + grid.overrides(p), command, reduce)
                     for p in range(grid.size) if not collector.done[p])
            todo = grid.size - int(collector.done.sum())
            ran = 0
            if progress := request.progress:
                progress(int(collector.done.sum()), sum(collector.failures.values()), grid.size)
            try:
                if todo:
                    if not started:
                        stack.enter_context(executor)
                    per_task = points_per_task(todo, executor.workers)
                    window = max(2, 4 // per_task)  # tasks in flight per worker: 4 points, at least 2 tasks
                    if hasattr(executor, "offer_slots"):  # a point's bytes come back through shared memory
                        # (LocalExecutor.run keeps up to 2 x window - 1 tasks a worker out)
                        executor.offer_slots(point_bytes, min(todo, ((2 * window - 1) * per_task + 1) * executor.workers))
                    slots = getattr(executor, "slots", None)
                    results = executor.run(tapered(tasks, todo, executor.workers), window=window * executor.workers,
                                           function=run_points_packed)
                    for batch in results:
                        collector.add_task(batch, slots)
                        for packed in batch:
                            if packed.slot >= 0:  # the point is in the journal and the file: its slot is free again
                                slots.release(packed.slot)
                                collector.timing["shared_points"] += 1
                            ran += 1
                            if progress:
                                progress(collector.done_count, sum(collector.failures.values()), grid.size)
                collector.flush()
            except KeyboardInterrupt as err:
                signals.depth += 1  # a second signal must not cut the closing flush
                sweep_file.flush()
                left = grid.size - int((sweep_file.status() >= 0).sum())
                what = "SIGTERM" if str(err) == "SIGTERM" else "Ctrl-C"
                raise Interrupted(f"interrupted ({what}) with {left} of {grid.size} points left; {path} holds the"
                                  " done ones; finish with --resume") from None
        failures = _failures(sweep_file.status())
    finally:
        sweep_file.close()
        journal.close()
    journal.remove()
    return SweepSummary(str(path), command, grid.size, already, ran, failures, time.perf_counter() - start,
                        executor.name, executor.workers, [d.key for d in grid.dims], replayed, collector.timing,
                        collector.warnings, collector.warned_points, collector.warnings_dropped)


def _failures(status: np.ndarray) -> dict[int, int]:
    values, counts = np.unique(status[status > 0], return_counts=True)
    return {int(v): int(c) for v, c in zip(values, counts, strict=True)}


def _open_output(path: Path, resume: bool, base, grid: spec.Grid, command: str, reduce: bool,
                 key: str, journal: Journal, overrides: Sequence[str]):
    """The sweep file to write (fresh, or the one to resume), the journalled outcomes to replay,
    and whether the file is the one those outcomes were written into (not made afresh).
    ``base``: the config with ``--set`` applied (its text and its resolved text go into the root
    once: the points' runs keep neither, README.md "Sweep file layout")."""
    from fpend.hdf5 import SweepFile
    from fpend.provenance import resolved_text

    config_text, resolved = base.text, resolved_text(base.config)

    def fresh():
        return SweepFile.create(path, config_text, [(d.key, d.coordinate(), d.units) for d in grid.dims],
                                {"config_resolved": resolved, "sweep_command": command, "sweep_reduce": int(reduce),
                                 "sweep_fingerprint": key, "sweep_overrides": " ".join(overrides)})

    if not resume:
        journal.path.unlink(missing_ok=True)
        return fresh(), [], False
    records = journal.records()
    if not path.exists():
        return fresh(), records, False
    try:
        sweep_file = SweepFile.open(path)
        stored = str(sweep_file.root_attrs.get("sweep_fingerprint", ""))
    except UsageError:
        if not journal.path.exists():
            raise
        return fresh(), records, False  # unreadable: rebuilt from the journal
    if stored == key and not sweep_file.has_layout:
        # no point had succeeded (or the layout was being written when the process was killed):
        # everything the file may hold is in the journal too
        sweep_file.close()
        return fresh(), records, False
    if stored != key:
        sweep_file.close()
        raise UsageError(f"--resume: {path} holds a different sweep (config, --set, dims, command or --reduce"
                         " differ); run without --resume to start afresh")
    return sweep_file, records, True
