"""The four levels of the accuracy controller and the pairs and differences formed from them
(docs/NUMERICS.md, "Accuracy on request"; the scheme is docs/MODEL.md §3).

A plan is a base step H on a :class:`.grid.ThinnedOutputGrid` of stride 4 (every output up to the
end of the graded layer, and with massless nodes the first KEEP_FIRST_ROWS, then every fourth one);
a level is that plan refined R times (every step bisected again and again, the layer cut equally in
``s = (t/T0)^(1/r)``), handing on every ``max(1, 4/R)``-th output as well. A run at
D = H / (4 R0) takes the levels R0, 2 R0, 4 R0, 8 R0 (steps 4D, 2D, D, D/2). The options of a
level depend only on H and R, not on the role it plays in a run, so a level of one run (the
probe's, R0 = 1) is bit for bit the level of the same R in another run on the same plan (a
production run at R0 = 2, 4, 8): its recorded rows can be handed on instead of running it again.
Each role takes the rows it needs: the 4D level those of the thinned grid, the 2D level every other
output, the finer two every output.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from ..model import Model
from .accuracy_estimate import error_orders, two_term_constants
from .accuracy_rows import chunk_pairs
from .grid import ThinnedOutputGrid
from .step_plan import plan_steps
from .timestep import Chunk, Progress, StepperOptions, _take, extra_columns, run_chunks

LEVELS = 4  # runs at 4D, 2D, D, D/2
STRIDE = 1 << (LEVELS - 2)  # the base plan lands on every fourth output after the graded layer
KEEP_FIRST_ROWS = 8  # with massless nodes every level keeps the first outputs (their start transient)


KERNEL_GROUP = 8  # the levels of refinement 1 .. KERNEL_GROUP of a plan share one memory kernel


def kernel_refinement(refine: int) -> int:
    """The refinement whose smallest step the memory kernels of level ``refine`` are built for:
    KERNEL_GROUP for the levels up to it, so that the four levels of the probe, and of a run on
    its own plan, share one kernel; a finer level (the one a rung adds) its own, as a rung that
    is not followed by another would pay for a finer kernel's nodes in vain (docs/NUMERICS.md,
    "Fractional memory")."""
    return max(KERNEL_GROUP, refine)


def level_options(model: Model, options: StepperOptions, refine: int,
                  deltas: dict[int, float] | None = None) -> StepperOptions:
    """The level of refinement ``refine`` of the plan of base step ``options.dt`` (module docstring),
    its memory kernels those of the finest level of its group (:func:`kernel_refinement`: lags
    down to that level's smallest step, compressed or not as that level would be); ``deltas``
    keeps the smallest steps found, per refinement, for the other levels of the same plan."""
    keep = KEEP_FIRST_ROWS if model.nodes else 0
    level = replace(options, refine=refine, thinned=STRIDE, hand_on=max(1, STRIDE // refine), keep_first=keep)
    if not model.creep:
        return level
    finest = kernel_refinement(refine)
    deltas = {} if deltas is None else deltas
    if finest not in deltas:
        top = replace(level, refine=finest, hand_on=max(1, STRIDE // finest))
        # kept with the model: the probe and the rungs after it share the plan, hence this step
        key = ("controller_kernel_delta", top.t_end, top.dt, top.output_dt, top.refine, top.thinned,
               top.keep_first, top.layer_end, top.grading)
        deltas[finest] = model.derived(key, lambda: float(plan_steps(model, top)[2]))
    return replace(level, memory_delta=deltas[finest], memory_refine=finest)


def coarse_runs(model: Model, options: StepperOptions, first_refine: int = 1) -> tuple[StepperOptions, ...]:
    """The options of the runs at 4D, 2D, D and D/2: refinements ``first_refine`` (1, 2, 4, 8) of the
    plan of base step ``options.dt``. With 4D = 4 output_dt / m every D = output_dt / m is
    reachable, D = output_dt included."""
    deltas: dict[int, float] = {}
    return tuple(level_options(model, options, first_refine << k, deltas) for k in range(LEVELS))


def needed_levels(model: Model, first_refine: int) -> list[int]:
    """The refinements a run of the levels ``first_refine`` (1, 2, 4, 8) computes: all four with
    creep; without creep not the coarsest (4D), whose only use is the second difference of the
    two-term fit, while the estimate without creep is the single term ``|u_1| / 15`` of the 2D run
    (docs/NUMERICS.md, "Accuracy on request")."""
    levels = [first_refine << k for k in range(LEVELS)]
    return levels if model.creep else levels[1:]


def cost_units(model: Model) -> float:
    """The steps of a run of the levels at D in units of ``t_end / D``: 1/4 + 1/2 + 1 + 2 = 3.75 with
    creep, 3.5 without (the 4D level not run, :func:`needed_levels`)."""
    return sum(2.0 ** (k - 2) for k in range(LEVELS)) - (0.0 if model.creep else 0.25)


def thinned_grid(model: Model, options: StepperOptions) -> ThinnedOutputGrid:
    """The output grid of the plan (as :func:`.step_plan.plan_steps` builds it for a level)."""
    layer_end = float(options.layer_end or 0.0)
    layer_outputs = math.ceil(layer_end / options.output_dt) + 1 if model.creep and layer_end > 0 else 0
    keep = KEEP_FIRST_ROWS if model.nodes else 0
    return ThinnedOutputGrid(options.t_end, options.output_dt, max(layer_outputs, keep), stride=STRIDE)


def role_rows(t: np.ndarray, grid: ThinnedOutputGrid, hand_on: int) -> np.ndarray:
    """Which rows at times t a level handing on every ``hand_on``-th output has: the grid's own
    and those of index a multiple of hand_on."""
    index = np.rint(t / grid.output_dt).astype(np.int64)
    index[t >= grid.t_end * (1 - 1e-12)] = grid.total - 1
    return grid._kept(index) | (index % hand_on == 0)


def pair_chunks(model: Model, options: StepperOptions, counters: dict, progress: Progress | None,
                compiled: bool = True, chunk_rows: int = 4096, first_refine: int = 1,
                replay: dict[int, list[Chunk]] | None = None, record: dict[int, list[Chunk]] | None = None,
                coarsest: bool = True) -> Iterator[tuple]:
    """Runs at 4D, 2D, D and D/2, the levels ``first_refine`` (1, 2, 4, 8) of the plan of base step
    ``options.dt`` (:func:`coarse_runs`): yields per chunk ``((t, P, v_P), t_2, d_1, d_1', e, w,
    terms)``: P the pair of D and D/2 on every output row; on the rows t_2 of the 2D run
    ``d_1 = |P_2D - P|``, on the rows of the 4D run ``d_1'`` (d_1 there), the pair's error ``e``
    fitted from ``P_2D - P`` and ``P_4D - P_2D`` and the share ``w`` of its first term
    (:func:`.accuracy_estimate.fitted_rows`; largest over the coordinates), ``terms`` the two
    fitted terms (A, B) per row and coordinate (None without creep) and ``t_terms`` their times. ``P_2D = (4 q_D - q_2D)/3``,
    ``P_4D = (4 q_2D - q_4D)/3``. A level whose refinement is a key of ``replay`` is not run: its
    recorded chunks are handed on; the chunks of a level whose refinement is a key of ``record``
    are appended there. ``coarsest`` False: the 4D level is not run (its rows, ``d_1'``, ``e``,
    ``w`` and the terms are then empty), for a model without creep, whose estimate does not use it
    (:func:`needed_levels`). ``counters['steps']`` stays current, so an abandoned run is counted."""
    # the estimate is of the coordinates, not the energy or element columns after them
    extra = extra_columns(model, options)
    orders = error_orders(model, options.grading)
    fit_constants = two_term_constants(orders) if orders is not None else (1.0, 1.0, 1.0, 1.0, 1.0)
    level_counters: list[dict] = [{} for _ in range(LEVELS)]
    grid = thinned_grid(model, options)
    refines = [first_refine << k for k in range(LEVELS)]
    sources: list[Iterator[Chunk]] = []
    for i, run_options in enumerate(coarse_runs(model, options, first_refine)):
        if i == 0 and not coarsest:
            sources.append(iter(()))
        elif replay is not None and refines[i] in replay:
            sources.append(iter(replay[refines[i]]))
        else:
            source = run_chunks(model, run_options, level_counters[i], progress if i == LEVELS - 1 else None,
                                chunk_rows, compiled)
            sources.append(_recorded(source, record[refines[i]]) if record is not None and refines[i] in record
                           else source)
    # the rows each role needs, where the level hands on more (a level of a finer run's plan)
    role_hand_on = [STRIDE >> k if k < LEVELS - 2 else 1 for k in range(LEVELS)]
    filtered = [max(1, STRIDE // refines[k]) != role_hand_on[k] for k in range(LEVELS)]
    buffers: list[list] = [[] for _ in range(LEVELS)]
    done = [False] * LEVELS
    tolerance = 1e-9 * max(1.0, options.t_end)

    def rows(which: int) -> int:
        return sum(len(c[0]) for c in buffers[which])

    def pull(which: int) -> None:
        try:
            chunk = next(sources[which])
        except StopIteration:
            done[which] = True
            return
        if filtered[which]:
            keep = role_rows(chunk[0], grid, role_hand_on[which])
            chunk = (chunk[0][keep], chunk[1][keep], chunk[2][keep])
        if len(chunk[0]):
            buffers[which].append(chunk)

    def last_time(which: int) -> float:
        return float(buffers[which][-1][0][-1]) if buffers[which] else -math.inf

    def take_until(which: int, t_last: float) -> tuple[np.ndarray, np.ndarray]:
        """The rows of a coarse level up to t_last: (t, q)."""
        while not done[which] and last_time(which) < t_last - tolerance:
            pull(which)
        count = 0
        for chunk in buffers[which]:
            inside = int(np.searchsorted(chunk[0], t_last + tolerance))
            count += inside
            if inside < len(chunk[0]):
                break
        if not count:
            return np.zeros(0), np.zeros((0, 0))
        t, q, _ = _take(buffers[which], count)
        return t, q

    def rows_of(t_fine: np.ndarray, t_coarse: np.ndarray) -> np.ndarray:
        where = np.minimum(np.searchsorted(t_fine, t_coarse - tolerance), len(t_fine) - 1)
        if np.any(np.abs(t_fine[where] - t_coarse) > tolerance):
            raise RuntimeError("a coarse run of the accuracy controller is not on the output times of the pair")
        return where

    while True:
        target = max(1, rows(LEVELS - 2), rows(LEVELS - 1))
        for which in (LEVELS - 2, LEVELS - 1):
            while not done[which] and rows(which) < target:
                pull(which)
        count = min(rows(LEVELS - 2), rows(LEVELS - 1))
        if count == 0:
            break
        (t2, q2, v2), (t4, q4, v4) = (_take(buffers[k], count) for k in (LEVELS - 2, LEVELS - 1))
        if np.any(np.abs(t2 - t4) > tolerance):
            raise RuntimeError("the runs of the accuracy controller are not on common output times")
        width = q2.shape[1] - extra
        t_half, q_half = take_until(1, float(t4[-1]))  # the 2D run
        t_quarter, q_quarter = take_until(0, float(t4[-1]))  # the 4D run
        where = rows_of(t4, t_half) if len(t_half) else np.zeros(0, dtype=np.int64)
        inner = rows_of(t_half, t_quarter) if len(t_half) and len(t_quarter) else np.zeros(0, dtype=np.int64)
        if not len(t_half):
            q_half = np.zeros((0, q2.shape[1]))
        if not len(inner):
            t_quarter, q_quarter = np.zeros(0), np.zeros((0, q2.shape[1]))
        # the pairs, differences and fitted terms, row by row (the numbers numpy forms: accuracy_rows)
        pair, rate, first, terms_a, terms_b, first_quarter, fitted, share = chunk_pairs(
            q2, q4, v2, v4, q_half, where, q_quarter, inner, width, orders is not None, *fit_constants)
        terms = None
        t_terms = np.zeros(0)
        if len(inner):
            if orders is None:
                fitted, share = first_quarter / (2.0**4 - 1.0), np.ones(len(first_quarter))
            else:
                terms = (terms_a, terms_b)
                t_terms = t_quarter
        counters["steps"] = sum(c.get("steps", 0.0) for c in level_counters)
        yield (t4, pair, rate), t_half, first, first_quarter, fitted, share, terms, t_terms
    counters.update(steps=sum(c.get("steps", 0.0) for c in level_counters),
                    min_step=level_counters[-1].get("min_step", 0.0))


def _recorded(source: Iterator[Chunk], into: list[Chunk]) -> Iterator[Chunk]:
    """The chunks of ``source``, each also appended to ``into``."""
    for chunk in source:
        into.append(chunk)
        yield chunk
