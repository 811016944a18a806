"""A task's points run stage by stage in a sweep worker (:func:`run_points`), and each outcome
encoded for the parent (:func:`pack_outcome`), its rows left where the point built them when
they lie in its shared slot as the encoded body lays them out (:func:`_in_place`)."""

from __future__ import annotations

import os
import time
from dataclasses import replace
from typing import Any

from . import worker
from .worker import PackedOutcome, PointOutcome, PointTask


class _PointRun:
    """One point run in stages (:func:`fpend.api.simulate_stages` for ``simulate``; other
    commands in one stage), so that a task of several points runs each stage for all of its
    points one after the other (:func:`run_points`). Every failure becomes the outcome's status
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
        except Exception as err:  # noqa: BLE001 - a bug in one point must not stop the sweep (its status says so)
            self._fail(err)
        finally:
            self.seconds += time.perf_counter() - start
            self.cpu += time.process_time() - cpu

    def _step(self) -> None:
        from fpend import api

        if self.stages is None:
            from fpend.hdf5 import MemoryOutput

            from .commands import POINT_COMMANDS

            task = self.task
            loaded = worker.config_template(task.config_text, task.source).load(task.overrides)
            run = api.Run(loaded, api.assemble_model(loaded))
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


def run_points(tasks: tuple[PointTask, ...], pack: bool) -> list[tuple[PointOutcome, PackedOutcome | None]]:
    """Run ``tasks`` stage by stage: each stage of every point, then the next stage of every point
    (the same code runs a few times in a row and finds the processor's caches warm; each point's
    result stays the same: its stages run in their order on its own data); then each outcome,
    encoded (``pack``, :func:`pack_outcome`) or not.

    The time of the whole run is shared out: each point's ``seconds`` and ``cpu_seconds`` are its
    own stages', and the last point takes the rest (the loop between stages); its CPU clock span
    (``cpu_start`` to the packed ``cpu_end``) is laid end to end with the others', so that the
    spans cover the run once, in point order, without overlapping."""
    began, began_cpu = time.perf_counter(), time.process_time()
    runs = []
    for task in tasks:
        runs.append(_PointRun(task, worker._points_run == 0, worker._slots if pack else None))
        worker._points_run += 1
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
        if runs[0].first and worker._freeze_after_first:
            worker._freeze_start_up()


def pack_outcome(outcome: PointOutcome, slot: int | None = None, arena: Any = None) -> PackedOutcome:
    """``outcome`` encoded (:func:`.planned.encode_outcome`: a success as its layout and values,
    else :func:`.transfer.encode`), into a shared slot when there is one.

    ``slot``: the slot already taken for the run's rows, whose end is ``arena``
    (:class:`fpend.hdf5.arena.RowArena`). When the body's last arrays are those rows, laid end
    to end there as the body lays them out, the body is put so that they fall where they are:
    only what comes before them is written (``offset`` into the slot); else the body is written
    whole (joined first when it holds rows of the arena, which the writing could overwrite)."""
    from .planned import encode_outcome

    slots = worker._slots
    start, cpu = time.perf_counter(), time.process_time()
    pieces, length = encode_outcome(outcome)
    offset = 0
    if slot is None:
        slot = slots.take(length) if slots is not None else None
        if slot is not None:
            slots.write(slot, pieces)
    else:
        head = _in_place(pieces, arena)
        if head is not None:
            count, offset = head
            slots.write(slot, pieces[:count], offset)
        elif length <= slots.slot_bytes:
            slots.write(slot, [b"".join(pieces)] if arena.used else pieces)
        else:
            slots.release(slot)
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
