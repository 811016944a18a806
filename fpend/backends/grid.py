"""Step-size sequences: uniform steps that land on every output time, with a graded start.

Under Riemann-Liouville a stretched creep element gives an acceleration ~ t^-alpha near 0
(docs/MODEL.md §2), so the solution is only C^(2-alpha) there and a uniform grid caps the order of a
second-order scheme at 2 - alpha. A graded layer ``t_i = T0 (i/K)^r`` on ``[0, T0]`` with
``r > 2/(2-alpha)`` and ``K ~ r T0/dt`` (its last step matching dt) restores order 2; T0 is fixed
by the model's time scale, not by dt, so the grading refines with dt.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import numpy as np

from .plan_arrays import segment_blocks


def output_times(t_end: float, output_dt: float) -> np.ndarray:
    """0, output_dt, 2 output_dt, ... and t_end itself as the last sample; 0 and t_end are both
    present however small t_end is against output_dt."""
    count = int(math.floor(t_end / output_dt * (1 + 1e-12)))
    times = output_dt * np.arange(count + 1)
    if count == 0 or t_end - times[-1] > 1e-9 * output_dt:
        times = np.append(times, t_end)
    else:
        times[-1] = t_end
    return times


def output_count(t_end: float, output_dt: float) -> int:
    """len(output_times(t_end, output_dt)), without building the array."""
    count = int(math.floor(t_end / output_dt * (1 + 1e-12)))
    appended = count == 0 or t_end - output_dt * count > 1e-9 * output_dt
    return count + 1 + int(appended)


def output_time_chunks(t_end: float, output_dt: float, rows: int = 65536) -> Iterator[np.ndarray]:
    """:func:`output_times` in consecutive pieces of at most ``rows`` (the same values, bit for
    bit), so that a long run never holds every output time at once."""
    total = output_count(t_end, output_dt)
    for start in range(0, total, rows):
        stop = min(start + rows, total)
        times = output_dt * np.arange(start, stop)
        if stop == total:
            times[-1] = t_end
        yield times


def sample_output_times(t_end: float, output_dt: float, limit: int = 1_000_000) -> np.ndarray:
    """The output times when there are at most ``limit``, else about 2,000 of them spread evenly
    and geometrically (first, last included): what a solver plans its quadrature from."""
    total = output_count(t_end, output_dt)
    if total <= limit:
        return output_times(t_end, output_dt)
    index = np.unique(np.concatenate([[0, 1, total - 1], np.geomspace(1, total - 1, 1000).astype(np.int64),
                                      np.linspace(1, total - 1, 1000).astype(np.int64)]))
    times = output_dt * index.astype(float)
    times[-1] = t_end
    return times


def graded_layer(layer_end: float, dt: float, grading: float) -> np.ndarray:
    """Points ``T0 (i/K)^r``, i = 0..K, ``K = ceil(r T0/dt)``: the last step close to (at most) dt."""
    count = max(1, int(math.ceil(grading * layer_end / dt)))
    return layer_end * (np.arange(count + 1) / count) ** grading


def _split(span: float, dt: float, refine: int = 1) -> tuple[int, float, float]:
    """``refine * ceil(span/dt)`` equal steps over span: (count, h, size of the last step).

    A step within 1e-10 relative of dt/refine is taken as exactly that (and the last as h), so a
    constant-step run reuses its factorizations; refine = 2 nests the grid of dt in that of dt/2.
    """
    count = refine * max(1, int(math.ceil(span / dt * (1 - 1e-10))))
    h = span / count
    if abs(h - dt / refine) <= 1e-10 * dt / refine:
        h = dt / refine
    last = span - (count - 1) * h
    return count, h, (h if abs(last - h) <= 1e-10 * h else last)


def step_points(
    t_end: float, dt: float, outputs: np.ndarray, layer: np.ndarray | None = None, refine: int = 1
) -> Iterator[tuple[float, float, bool]]:
    """Yield ``(t_new, h, is_output)`` for every step from 0 to t_end: :func:`step_segments`
    expanded, each segment's last step landing exactly on its end."""
    return expand_segments(step_segments(t_end, dt, outputs, layer, refine))


def expand_segments(
    segments: Iterable[tuple[float, float, int, bool]],
) -> Iterator[tuple[float, float, bool]]:
    """``(t_new, h, is_output)`` for every step of a run-length encoded plan (``segments`` as
    :func:`step_segments` yields them, or a plan derived from it)."""
    t = 0.0
    for t_segment_end, h, count, is_output in segments:
        for k in range(1, count):
            yield t + k * h, h, False
        yield t_segment_end, h, is_output
        t = t_segment_end


def graded_substeps(start: float, end: float, count: int, layer_end: float, grading: float) -> np.ndarray:
    """``count + 1`` points from start to end (both exact), equally spaced in ``s = (t/T0)^(1/r)``."""
    s_start, s_end = (start / layer_end) ** (1.0 / grading), (end / layer_end) ** (1.0 / grading)
    points = layer_end * np.linspace(s_start, s_end, count + 1) ** grading
    points[0], points[-1] = start, end
    return points


def step_segments(
    t_end: float, dt: float, outputs: np.ndarray, layer: np.ndarray | None = None, refine: int = 1,
    layer_grading: float | None = None,
) -> Iterator[tuple[float, float, int, bool]]:
    """The steps of :func:`step_points` run-length encoded: ``(t_segment_end, h, count, is_output)``.

    Each segment is ``count`` equal steps of size h, the last landing exactly on
    ``t_segment_end``; a compiled kernel walks them without a Python call per step. Every span
    between two breakpoints (outputs and layer points) is cut by :func:`_split`: ``count`` steps
    h, or ``count - 1`` of them and a last one of its own size. With ``layer_grading`` r (the
    accuracy controller's levels) a span inside the layer is not cut into equal steps but equally
    in ``s = (t/T0)^(1/r)``, the variable in which the layer is uniform: the refined layers are
    then graded layers themselves, nested in one another (:func:`graded_substeps`). Computed
    chunk by chunk of outputs with numpy (:func:`.plan_arrays.segment_blocks`, the same bits).
    """
    for block in segment_blocks(t_end, dt, outputs, layer, refine, layer_grading):
        yield from block.tuples()


class OutputGrid:
    """:func:`output_times` without holding it: handed out in chunks of ``rows`` (same values), so
    a stepper's plan does not grow with the number of output rows."""

    def __init__(self, t_end: float, output_dt: float, rows: int = 65536) -> None:
        self.t_end, self.output_dt, self.rows = t_end, output_dt, rows

    def __len__(self) -> int:
        return output_count(self.t_end, self.output_dt)

    def chunks(self) -> Iterator[np.ndarray]:
        return output_time_chunks(self.t_end, self.output_dt, self.rows)

    @property
    def last(self) -> float:
        """The last output time: t_end itself."""
        return float(self.t_end)

    def last_at_most(self, bound: float) -> float | None:
        """The largest output time <= ``bound`` (None when there is none), without the array."""
        total = len(self)
        if self.t_end <= bound:
            return float(self.t_end)
        if bound < 0.0:
            return None
        k = min(math.floor(bound / self.output_dt), total - 2)
        while k >= 0 and self.output_dt * k > bound:
            k -= 1
        while k + 1 <= total - 2 and self.output_dt * (k + 1) <= bound:
            k += 1
        return float(self.output_dt * k) if k >= 0 else None


def _breakpoint_chunks(outputs: np.ndarray | OutputGrid, layer: np.ndarray | None) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """:func:`_breakpoints` chunk by chunk of the outputs: each chunk merged with the layer points
    after the previous chunk (the last chunk takes every remaining one)."""
    chunks = outputs.chunks() if isinstance(outputs, OutputGrid) else iter([np.asarray(outputs)])
    points = layer[1:] if layer is not None and len(layer) > 1 else np.zeros(0)
    spacing = np.diff(layer) if layer is not None and len(layer) > 1 else np.zeros(0)
    previous = -math.inf
    chunk = next(chunks, None)
    while chunk is not None:
        following = next(chunks, None)
        upper = math.inf if following is None else float(chunk[-1])
        inside = (points > previous) & (points <= upper)
        mine, mine_spacing = points[inside], spacing[inside]
        if mine.size:
            # a layer point closer to an output time than half its own step would leave a sliver
            # of a step there (shorter than the memory's smallest resolved lag): the output takes its place
            after = np.searchsorted(chunk, mine).clip(1, max(len(chunk) - 1, 1))
            near = np.minimum(np.abs(chunk[np.minimum(after, len(chunk) - 1)] - mine), np.abs(mine - chunk[after - 1]))
            mine = mine[near >= 0.5 * mine_spacing]
        if mine.size:
            breaks = np.union1d(chunk, mine)
            yield breaks, np.isin(breaks, chunk)
        else:
            yield chunk, np.ones(chunk.shape, dtype=bool)
        previous = float(chunk[-1])
        chunk = following


class ThinnedOutputGrid(OutputGrid):
    """The output times up to index ``keep_until``, then those of index a multiple of ``stride``,
    then every one from the last multiple of ``stride`` to t_end: the plan of the accuracy
    controller's runs at 4D, 2D, D, D/2 (docs/NUMERICS.md, "Accuracy on request"). The graded layer
    lies before ``keep_until``, so all the runs merge it alike; between two kept outputs in the
    thinned part lie exactly ``stride`` output intervals."""

    def __init__(self, t_end: float, output_dt: float, keep_until: int, rows: int = 65536, stride: int = 2) -> None:
        super().__init__(t_end, output_dt, rows)
        self.stride = stride
        self.keep_until = keep_until + (-keep_until) % stride
        self.total = output_count(t_end, output_dt)
        self.tail_start = (self.total - 1) - (self.total - 1) % stride

    def _kept(self, index: np.ndarray) -> np.ndarray:
        return (index <= self.keep_until) | (index % self.stride == 0) | (index >= self.tail_start)

    def __len__(self) -> int:
        return int(np.count_nonzero(self._kept(np.arange(self.total))))

    def chunks(self) -> Iterator[np.ndarray]:
        start = 0
        for chunk in output_time_chunks(self.t_end, self.output_dt, self.rows):
            index = np.arange(start, start + len(chunk))
            start += len(chunk)
            kept = chunk[self._kept(index)]
            if len(kept):
                yield kept
