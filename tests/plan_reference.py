"""The step plan as fpend computed it before fpend.backends.plan_arrays: a Python loop per output
row and per segment. Kept verbatim (only renamed) as the reference that the vectorized plan must
reproduce bit for bit (tests/test_plan_arrays.py)."""

from __future__ import annotations

import math
from collections.abc import Iterator

from fpend.backends.grid import _breakpoint_chunks, graded_substeps


def split(span: float, dt: float, refine: int = 1) -> tuple[int, float, float]:
    count = refine * max(1, int(math.ceil(span / dt * (1 - 1e-10))))
    h = span / count
    if abs(h - dt / refine) <= 1e-10 * dt / refine:
        h = dt / refine
    last = span - (count - 1) * h
    return count, h, (h if abs(last - h) <= 1e-10 * h else last)


def step_segments(t_end, dt, outputs, layer=None, refine=1, layer_grading=None) -> Iterator[tuple[float, float, int, bool]]:
    t = 0.0
    regraded = layer_grading is not None and layer is not None and len(layer) > 1
    layer_last = float(layer[-1]) if regraded else -1.0
    for breaks, is_output in _breakpoint_chunks(outputs, layer):
        for t_next, out in zip(breaks.tolist(), is_output.tolist()):
            span = t_next - t
            if span <= 0.0:
                continue
            count, h, last = split(span, dt, refine)
            if regraded and t_next <= layer_last * (1 + 1e-12):
                points = graded_substeps(t, float(t_next), count, layer_last, float(layer_grading))
                for k in range(1, count + 1):
                    yield float(points[k]), float(points[k] - points[k - 1]), 1, bool(out) if k == count else False
                t = float(t_next)
                continue
            if last == h:
                yield float(t_next), h, count, bool(out)
            else:
                if count > 1:
                    yield t + (count - 1) * h, h, count - 1, False
                yield float(t_next), last, 1, bool(out)
            t = float(t_next)


def skipped(grid, start: float, end: float, count: int, hand_on: int = 1) -> list[tuple[int, float]]:
    index = round(end / grid.output_dt)
    first = index - grid.stride
    if first < grid.keep_until or index > grid.tail_start or index % grid.stride:
        return []
    tolerance = 1e-9 * grid.output_dt
    if abs(end - grid.output_dt * index) > tolerance or abs(start - grid.output_dt * first) > tolerance:
        return []
    wanted = [j for j in range(1, grid.stride) if j % hand_on == 0]
    if any(count * j % grid.stride for j in wanted):
        return []
    return [(count * j // grid.stride, grid.output_dt * (first + j)) for j in wanted]


def with_skipped_outputs(segments, grid, hand_on: int = 1):
    buffer: list[tuple[float, float, int, bool]] = []
    start = 0.0
    for segment in segments:
        buffer.append(segment)
        if not segment[3]:
            continue
        total = sum(c for _, _, c, _ in buffer)
        cuts = skipped(grid, start, segment[0], total, hand_on)
        if not cuts:
            yield from buffer
        else:
            walked, k = 0, 0
            for t_end, h, count, is_output in buffer:
                done = 0
                while k < len(cuts) and cuts[k][0] <= walked + count:
                    position, middle = cuts[k]
                    yield middle, h, position - walked - done, True
                    done = position - walked
                    k += 1
                if done < count:
                    yield t_end, h, count - done, is_output
                walked += count
        buffer = []
        start = segment[0]
    yield from buffer


def batches(segments, steps_per_call: int, rows: int) -> Iterator[list[tuple[float, float, int, bool]]]:
    """The batching of the compiled loop's driver (fpend.backends.compiled.compiled_chunks)."""
    pending: list[tuple[float, float, int, bool]] = []
    batch_steps = batch_outputs = 0
    for segment in segments:
        pending.append(segment)
        batch_steps += segment[2]
        batch_outputs += segment[3]
        if batch_steps >= steps_per_call or batch_outputs >= rows:
            yield pending
            pending, batch_steps, batch_outputs = [], 0, 0
    if pending:
        yield pending
