"""The vectorized step plan (fpend.backends.plan_arrays) against the per-row generators it
replaced (tests/plan_reference.py): the same segments to the bit on many grids."""

from __future__ import annotations

import itertools

import numpy as np
import plan_reference as reference
import pytest

from fpend.backends import plan_arrays
from fpend.backends.grid import (
    OutputGrid,
    ThinnedOutputGrid,
    graded_layer,
    graded_substeps,
    output_times,
    step_segments,
)


def as_arrays(segments) -> tuple[np.ndarray, ...]:
    rows = list(segments)
    if not rows:
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    end, h, count, output = zip(*rows)
    return (np.array(end, dtype=float), np.array(h, dtype=float), np.array(count, dtype=np.int64),
            np.array(output, dtype=bool))


def assert_same_plan(expected, actual) -> None:
    """t, h, counts and flags equal, the floats to the bit (a -0.0 for 0.0 would count)."""
    expected, actual = as_arrays(expected), as_arrays(actual)
    assert len(expected[0]) == len(actual[0])
    for e, a in zip(expected, actual):
        assert e.dtype == a.dtype
        assert np.array_equal(e, a)
    assert np.array_equal(expected[0].view(np.int64), actual[0].view(np.int64))
    assert np.array_equal(expected[1].view(np.int64), actual[1].view(np.int64))


# (t_end, output_dt, dt): odd ratios, output_dt not a multiple of dt, dt above output_dt, t_end
# shorter than output_dt
SPANS = [
    (1.0, 0.3, 0.01), (10.0, 0.07, 1e-3), (7.3, 0.1, 0.013), (3.0, 0.01, 1e-3), (0.05, 0.1, 1e-3),
    (2.0, 0.1, 0.1), (2.0, 0.1, 0.25), (3.7, 0.11, 0.0371), (1e-3, 1e-2, 1e-4), (5.0, 0.5, 0.5 / 3),
]
# (T0, r): none, graded, uniform (r = 1: layer points on the outputs), T0 on an output, T0 = t_end
LAYERS = [None, (0.3, 1.6667), (0.2, 1.0), (0.35, 2.5), (0.1, 6.0), ("t_end", 1.25)]


def layer_of(spec, t_end: float, dt: float):
    if spec is None:
        return None
    end, grading = spec
    end = t_end if end == "t_end" else min(end, t_end)
    return graded_layer(end, dt, grading)


@pytest.mark.parametrize("t_end,output_dt,dt", SPANS)
@pytest.mark.parametrize("refine", [1, 2, 4])
def test_step_segments_match_the_per_row_generator(t_end, output_dt, dt, refine):
    for spec, rows in itertools.product(LAYERS, [65536, 7]):
        layer = layer_of(spec, t_end, dt)
        grids = [OutputGrid(t_end, output_dt, rows), output_times(t_end, output_dt)]
        for outputs in grids:
            assert_same_plan(reference.step_segments(t_end, dt, outputs, layer, refine),
                             step_segments(t_end, dt, outputs, layer, refine))
            if layer is not None:  # the accuracy controller's levels: the layer cut anew
                grading = spec[1]
                assert_same_plan(reference.step_segments(t_end, dt, outputs, layer, refine, grading),
                                 step_segments(t_end, dt, outputs, layer, refine, grading))


@pytest.mark.parametrize("t_end,output_dt,dt", SPANS)
@pytest.mark.parametrize("stride,keep", [(4, 0), (4, 9), (2, 3), (4, 40)])
def test_thinned_plans_with_skipped_outputs_match(t_end, output_dt, dt, stride, keep):
    for spec, refine, rows in itertools.product(LAYERS[:4], [1, 2, 4, 8], [65536, 5]):
        if rows == 5 and refine in (2, 4):
            continue  # chunk boundaries: checked at the coarsest and finest levels
        layer = layer_of(spec, t_end, 4 * dt)
        grid = ThinnedOutputGrid(t_end, output_dt, keep, rows=rows, stride=stride)
        grading = spec[1] if spec is not None else None
        for hand_on in sorted({1, 2, stride, max(1, stride // refine)}):
            expected = list(reference.with_skipped_outputs(
                reference.step_segments(t_end, 4 * dt, grid, layer, refine, grading), grid, hand_on))
            blocks = plan_arrays.with_skipped(
                plan_arrays.segment_blocks(t_end, 4 * dt, grid, layer, refine, grading), grid, hand_on)
            assert_same_plan(expected, itertools.chain.from_iterable(b.tuples() for b in blocks))


def test_skipped_cuts_match_the_scalar_method():
    grid = ThinnedOutputGrid(10.0, 0.1, 6, stride=4)
    rng = np.random.default_rng(3)
    index = rng.integers(0, 110, 400)
    ends = 0.1 * index.astype(float) + rng.choice([0.0, 1e-12, 1e-9, 3e-3], 400)
    starts = ends - 0.4 + rng.choice([0.0, 1e-12, 2e-3], 400)
    counts = rng.integers(1, 40, 400)
    for hand_on in (1, 2, 4):
        pair, position, time = plan_arrays.skipped_cuts(grid, starts, ends, counts, hand_on)
        expected = [(i, p, t) for i in range(400)
                    for p, t in reference.skipped(grid, float(starts[i]), float(ends[i]), int(counts[i]), hand_on)]
        assert [(int(i), int(p), float(t)) for i, p, t in zip(pair, position, time)] == expected


def test_one_row_grids():
    for outputs in (np.array([1.0]), np.array([0.0]), np.array([0.0, 0.4])):
        for layer in (None, graded_layer(0.5, 0.01, 2.0)):
            assert_same_plan(reference.step_segments(1.0, 0.01, outputs, layer),
                             step_segments(1.0, 0.01, outputs, layer))


@pytest.mark.parametrize("t_end", [1e3, pytest.param(1e4, marks=pytest.mark.slow)])
def test_a_million_rows(t_end):
    output_dt, dt = 1e-2, 1e-2 / 3
    grid = OutputGrid(t_end, output_dt)
    assert len(grid) > 100 * t_end
    layer = graded_layer(0.3, dt, 1.6)
    assert_same_plan(reference.step_segments(t_end, dt, grid, layer, 2), step_segments(t_end, dt, grid, layer, 2))


def test_graded_spans_are_graded_substeps():
    rng = np.random.default_rng(1)
    layer_end, grading = 0.37, 1.7
    points = np.sort(rng.uniform(0, layer_end, 60))
    starts, ends = np.concatenate(([0.0], points[:-1])), points
    count = rng.integers(1, 9, 60)
    block = plan_arrays.graded_spans(starts, ends, count, np.ones(60, dtype=bool), layer_end, grading)
    expected = []
    for a, b, c in zip(starts.tolist(), ends.tolist(), count.tolist()):
        p = graded_substeps(a, b, c, layer_end, grading)
        expected += [(float(p[k]), float(p[k] - p[k - 1]), 1, k == c) for k in range(1, c + 1)]
    assert_same_plan(expected, block.tuples())


@pytest.mark.parametrize("steps_per_call,rows", [(50_000, 4096), (7, 3), (1, 1), (100, 16), (10**9, 10**9)])
def test_batches_match_the_compiled_drivers(steps_per_call, rows):
    t_end, output_dt, dt = 3.7, 0.011, 0.0013
    layer = graded_layer(0.2, dt, 2.0)
    grid = OutputGrid(t_end, output_dt, rows=50)
    expected = list(reference.batches(reference.step_segments(t_end, dt, grid, layer, 2), steps_per_call, rows))
    actual = list(plan_arrays.batches(plan_arrays.segment_blocks(t_end, dt, grid, layer, 2), steps_per_call, rows))
    assert len(expected) == len(actual)
    for e, a in zip(expected, actual):
        assert_same_plan(e, a.tuples())


def test_first_steps_min():
    t_end, output_dt, dt = 3.0, 0.1, 0.01
    grid = OutputGrid(t_end, output_dt, rows=4)
    for layer in (None, graded_layer(0.3, dt, 2.0), graded_layer(3.0, dt, 2.0)):
        expected = float("inf")
        for t, h, _, _ in reference.step_segments(t_end, dt, grid, layer, 2):
            expected = min(expected, h)
            if layer is None or t > layer[-1]:
                break
        blocks = plan_arrays.segment_blocks(t_end, dt, grid, layer, 2)
        assert plan_arrays.first_steps_min(blocks, None if layer is None else float(layer[-1])) == expected


def test_thinned_levels_do_stop_at_skipped_outputs():
    """The cuts are exercised: a level handing on every other output stops at the skipped ones."""
    t_end, output_dt = 3.0, 0.01
    grid = ThinnedOutputGrid(t_end, output_dt, 9, stride=4)
    index = np.arange(1, grid.total)  # every output after t = 0
    for refine, hand_on in ((2, 2), (4, 1), (8, 1)):
        blocks = plan_arrays.with_skipped(plan_arrays.segment_blocks(t_end, 0.04, grid, None, refine), grid, hand_on)
        plan = as_arrays(itertools.chain.from_iterable(b.tuples() for b in blocks))
        handed_on = np.count_nonzero(grid._kept(index) | (index % hand_on == 0))
        assert np.count_nonzero(plan[3]) == handed_on > len(grid)
