"""The step plan as arrays: :func:`.grid.step_segments`, the cuts of a thinned plan at the output
times its grid skipped (:func:`with_skipped`) and the batching of the compiled loop, computed with
numpy over whole chunks of output rows.

A plan is run-length encoded (docs/NUMERICS.md, "The step plan"): segments of ``count`` equal
steps ``h``, the last landing exactly on ``end``, with ``output`` set where ``end`` is an output
time. The functions here give the same segments as the per-row generators did, bit for bit
(the same floating-point operations in the same order, element by element): every float is
formed by the same IEEE operations from the same operands, so vectorizing changes no bit.
tests/test_plan_arrays.py holds the former generators and compares both on many grids.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from typing import NamedTuple

import numpy as np


class Segments(NamedTuple):
    """Consecutive segments of a plan: ``end`` (s), ``h`` (s), ``count`` (int64), ``output`` (bool)."""

    end: np.ndarray
    h: np.ndarray
    count: np.ndarray
    output: np.ndarray

    def __len__(self) -> int:  # type: ignore[override]
        return len(self.end)

    def tuples(self) -> Iterator[tuple[float, float, int, bool]]:
        """The segments as ``(end, h, count, output)`` of Python floats, ints and bools."""
        return zip(self.end.tolist(), self.h.tolist(), self.count.tolist(), self.output.tolist(), strict=True)

    def take(self, where: slice | np.ndarray) -> Segments:
        return Segments(self.end[where], self.h[where], self.count[where], self.output[where])


EMPTY = Segments(np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool))


def concatenate(parts: list[Segments]) -> Segments:
    """The segments of ``parts`` one after the other."""
    parts = [p for p in parts if len(p)]
    if not parts:
        return EMPTY
    if len(parts) == 1:
        return parts[0]
    return Segments(*(np.concatenate([p[i] for p in parts]) for i in range(4)))


def split_spans(spans: np.ndarray, dt: float, refine: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`.grid._split` of every span: ``refine * ceil(span/dt)`` equal steps, as (count, h, last)."""
    count = refine * np.maximum(1, np.ceil(spans / dt * (1 - 1e-10)).astype(np.int64))
    h = spans / count
    unit, unit_tolerance = dt / refine, 1e-10 * dt / refine
    h = np.where(np.abs(h - unit) <= unit_tolerance, unit, h)
    last = spans - (count - 1) * h
    last = np.where(np.abs(last - h) <= 1e-10 * h, h, last)
    return count, h, last


def _linspace_rows(start: np.ndarray, stop: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``np.linspace(start[i], stop[i], count[i] + 1)`` for every i, concatenated, computed as
    numpy's linspace computes each (``k * step + start``, or ``k / count * delta + start`` where
    the step underflows to 0, the last point ``stop``)."""
    row = np.repeat(np.arange(len(count)), count + 1)
    first = np.cumsum(count + 1) - (count + 1)
    k = (np.arange(len(row)) - first[row]).astype(float)
    delta = stop - start
    step = delta / count
    values = k * step[row]
    flat = step[row] == 0
    if np.any(flat):
        values[flat] = k[flat] / count[row][flat] * delta[row][flat]
    values += start[row]
    values[first + count] = stop
    return values


def graded_spans(starts: np.ndarray, ends: np.ndarray, count: np.ndarray, outputs: np.ndarray,
                 layer_end: float, grading: float) -> Segments:
    """:func:`.grid.graded_substeps` of every span (``count`` steps equally spaced in
    ``s = (t/T0)^(1/r)``) as single steps, the last of a span carrying its ``output`` flag."""
    inverse = 1.0 / grading
    # the span ends' s in Python floats, as graded_substeps forms them (one pow per point)
    s_start = np.array([(t / layer_end) ** inverse for t in starts.tolist()], dtype=float)
    s_end = np.array([(t / layer_end) ** inverse for t in ends.tolist()], dtype=float)
    s = _linspace_rows(s_start, s_end, count)
    points = layer_end * s ** grading
    first = np.cumsum(count + 1) - (count + 1)
    points[first] = starts
    points[first + count] = ends
    inner = np.ones(len(points), dtype=bool)
    inner[first] = False
    steps = np.diff(points)[inner[1:]]
    flags = np.zeros(len(points), dtype=bool)
    flags[first + count] = outputs
    total = len(steps)
    return Segments(points[inner], steps, np.ones(total, dtype=np.int64), flags[inner])


def block_segments(t: float, breaks: np.ndarray, is_output: np.ndarray, dt: float, refine: int,
                   regrade: tuple[float, float] | None) -> tuple[Segments, float]:
    """The segments from ``t`` over the breakpoints of one chunk (:func:`.grid.step_segments`'s
    loop over one chunk) and the time reached. ``regrade`` (T0, r): the spans inside the layer
    graded anew (:func:`graded_spans`)."""
    breaks = np.asarray(breaks, dtype=float)
    if not len(breaks):
        return EMPTY, t
    # a breakpoint not past the time reached so far (0 itself, a layer point equal to an output)
    # is skipped: the time reached is the running maximum
    reached = np.maximum.accumulate(np.concatenate(([t], breaks)))
    previous = reached[:-1]
    kept = breaks > previous
    starts, ends, flags = previous[kept], breaks[kept], np.asarray(is_output, dtype=bool)[kept]
    t_new = float(reached[-1])
    if not len(ends):
        return EMPTY, t_new
    count, h, last = split_spans(ends - starts, dt, refine)
    if regrade is not None:
        layer_end, grading = regrade
        inside = ends <= layer_end * (1 + 1e-12)
        if np.any(inside):
            # the ends ascend, so the spans inside the layer are the first ``cut``: graded, then uniform
            cut = int(np.count_nonzero(inside))
            graded = graded_spans(starts[:cut], ends[:cut], count[:cut], flags[:cut], layer_end, grading)
            rest = _uniform(starts[cut:], ends[cut:], flags[cut:], count[cut:], h[cut:], last[cut:])
            return concatenate([graded, rest]), t_new
    return _uniform(starts, ends, flags, count, h, last), t_new


def _uniform(starts, ends, flags, count, h, last) -> Segments:
    """Each span as ``count`` steps h, or ``count - 1`` steps h and a last one of its own size."""
    if not len(ends):
        return EMPTY
    odd = last != h
    lead = odd & (count > 1)
    size = 1 + lead.astype(np.int64)
    position = np.cumsum(size) - 1  # of each span's final segment
    total = int(position[-1]) + 1
    end = np.empty(total)
    step = np.empty(total)
    steps = np.empty(total, dtype=np.int64)
    output = np.zeros(total, dtype=bool)
    end[position] = ends
    step[position] = np.where(odd, last, h)
    steps[position] = np.where(odd, 1, count)
    output[position] = flags
    before = position[lead] - 1
    end[before] = starts[lead] + (count[lead] - 1) * h[lead]
    step[before] = h[lead]
    steps[before] = count[lead] - 1
    return Segments(end, step, steps, output)


def segment_blocks(t_end: float, dt: float, outputs, layer: np.ndarray | None = None, refine: int = 1,
                   layer_grading: float | None = None) -> Iterator[Segments]:
    """:func:`.grid.step_segments` as one :class:`Segments` per chunk of output rows."""
    from .grid import _breakpoint_chunks

    regraded = layer_grading is not None and layer is not None and len(layer) > 1
    regrade = (float(layer[-1]), float(layer_grading)) if regraded else None
    t = 0.0
    for breaks, is_output in _breakpoint_chunks(outputs, layer):
        block, t = block_segments(t, breaks, is_output, dt, refine, regrade)
        if len(block):
            yield block


def skipped_cuts(grid, starts: np.ndarray, ends: np.ndarray, counts: np.ndarray, hand_on: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The output times a :class:`.grid.ThinnedOutputGrid` skipped between kept pairs (``starts[i]``,
    ``ends[i]``, ``counts[i]`` steps between) that a level handing on every ``hand_on``-th output
    must stop at: (pair, step position among its steps, time) of every cut. A pair has cuts when it
    lies in the thinned part (past ``keep_until``, before the tail), both its ends are on output
    times ``stride`` intervals apart, and each wanted skipped output falls on a step point (its
    ``j/stride`` of the pair's steps is whole)."""
    stride, output_dt = grid.stride, grid.output_dt
    index = np.rint(ends / output_dt)
    first = index - stride
    tolerance = 1e-9 * output_dt
    wanted = [j for j in range(1, stride) if j % hand_on == 0]
    ok = (first >= grid.keep_until) & (index <= grid.tail_start) & (np.fmod(index, stride) == 0)
    ok &= ~(np.abs(ends - output_dt * index) > tolerance) & ~(np.abs(starts - output_dt * first) > tolerance)
    for j in wanted:
        ok &= counts * j % stride == 0
    pairs = np.flatnonzero(ok)
    if not wanted or not len(pairs):
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    j = np.array(wanted, dtype=np.int64)
    pair = np.repeat(pairs, len(j))
    offsets = np.tile(j, len(pairs))
    position = counts[pair] * offsets // stride
    time = output_dt * (first[pair].astype(np.int64) + offsets).astype(float)
    return pair, position, time


def with_skipped(blocks: Iterable[Segments], grid, hand_on: int = 1) -> Iterator[Segments]:
    """A plan on a :class:`.grid.ThinnedOutputGrid`, refined so that its step points include the
    skipped output times of index a multiple of ``hand_on`` too: the segment holding each is split
    there (the cut taking the place of a segment end it meets)."""
    pending = EMPTY
    start = 0.0  # the end of the last output segment handed on
    for block in blocks:
        block = concatenate([pending, block])
        outputs = np.flatnonzero(block.output)
        if not len(outputs):
            pending = block
            continue
        done = int(outputs[-1]) + 1
        yield _cut(block.take(slice(0, done)), start, grid, hand_on)
        start = float(block.end[done - 1])
        pending = block.take(slice(done, None))
    if len(pending):
        yield pending


def _cut(block: Segments, start: float, grid, hand_on: int) -> Segments:
    """Segments ending in an output, each group (up to and including an output segment) cut at
    the skipped outputs between its start and its end."""
    position = np.cumsum(block.count)  # of each segment's end, in steps from the block's start
    ends = np.flatnonzero(block.output)
    group_end = position[ends]
    group_begin = np.concatenate(([0], group_end[:-1]))
    starts = np.concatenate(([start], block.end[ends[:-1]]))
    pair, offset, time = skipped_cuts(grid, starts, block.end[ends], group_end - group_begin, hand_on)
    if not len(pair):
        return block
    cut_at = group_begin[pair] + offset
    # every boundary: the segment ends and the cuts; a cut on a segment end takes its place
    boundary = np.concatenate((cut_at, position))
    is_cut = np.concatenate((np.ones(len(cut_at), dtype=bool), np.zeros(len(position), dtype=bool)))
    order = np.lexsort((~is_cut, boundary))  # by position, a cut first
    boundary, is_cut = boundary[order], is_cut[order]
    first_at = np.concatenate(([True], boundary[1:] != boundary[:-1]))
    boundary, is_cut, order = boundary[first_at], is_cut[first_at], order[first_at]
    holder = np.searchsorted(position, boundary, side="left")  # the segment each boundary lies in
    end = np.where(is_cut, 0.0, block.end[holder])
    end[is_cut] = time[order[is_cut]]
    output = np.where(is_cut, True, block.output[holder])
    count = np.diff(np.concatenate(([0], boundary)))
    return Segments(end, block.h[holder], count.astype(np.int64), output)


def batches(blocks: Iterable[Segments], steps_per_call: int, rows: int) -> Iterator[Segments]:
    """The segments in batches, each closed at the first segment that brings it to
    ``steps_per_call`` steps or ``rows`` outputs (the last batch takes what is left)."""
    pending = EMPTY
    for block in blocks:
        pending = concatenate([pending, block])
        steps = np.cumsum(pending.count)
        outputs = np.cumsum(pending.output)
        begin, steps_before, outputs_before = 0, 0, 0
        while True:
            # the first segment at which the batch from ``begin`` is full
            close = min(int(np.searchsorted(steps, steps_before + steps_per_call, side="left")),
                        int(np.searchsorted(outputs, outputs_before + rows, side="left"))) + 1
            if close > len(pending):
                break
            yield pending.take(slice(begin, close))
            begin, steps_before, outputs_before = close, int(steps[close - 1]), int(outputs[close - 1])
        pending = pending.take(slice(begin, None))
    if len(pending):
        yield pending


def first_steps_min(blocks: Iterable[Segments], layer_end: float | None) -> float:
    """The smallest step among the segments up to the first one ending past ``layer_end`` (that
    one included; with no layer, the first segment alone): where the graded layer takes its short
    steps (:func:`.step_plan.plan_steps`)."""
    smallest = math.inf
    for block in blocks:
        past = np.flatnonzero(block.end > layer_end) if layer_end is not None else np.zeros(1, dtype=np.int64)
        stop = int(past[0]) + 1 if len(past) else len(block)
        smallest = min(smallest, float(np.min(block.h[:stop])))
        if len(past):
            break
    return smallest
