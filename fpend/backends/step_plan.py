"""The step plan shared by the Python stepper (:mod:`.timestep`) and the compiled loop (:mod:`.compiled`):
numerical settings, the output grid, the graded start (docs/NUMERICS.md), the smallest step the
memory must resolve, the memory terms built for it, and which loop serves a model."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from ..model import Model
from .grid import (
    OutputGrid,
    ThinnedOutputGrid,
    _split,
    graded_layer,
    graded_substeps,
)
from .memory_terms import CreepTerm
from .plan_arrays import Segments, first_steps_min, segment_blocks, with_skipped

Sink = Callable[[np.ndarray, np.ndarray, np.ndarray], None]
Progress = Callable[[float], None]
Chunk = tuple[np.ndarray, np.ndarray, np.ndarray]

NEWTON_MAX_ITERATIONS = 30
CHUNK_BYTES = 1 << 22  # output rows are handed on in chunks of about this many bytes per array
NEWTON_TOLERANCE = 1e-13
MAX_NODE_GRADING = 6.0


@dataclass
class StepperOptions:
    """Numerical settings of the stepper (from `[solve]`)."""

    t_end: float
    dt: float
    output_dt: float
    tolerance: float = 1e-8
    history: str = "soe"
    layer_end: float | None = None  # length T0 of the graded start; None: chosen from the model
    grading: float | None = None  # exponent r of the graded start; None: 2/(2 - alpha) * 1.25
    extrapolate: str = "none"  # "richardson": combine runs at dt and dt/2 on nested grids
    refine: int = 1  # internal: every step of the dt grid split into this many
    thinned: int = 0  # internal (accuracy controller): plan on every thinned-th output after the graded
    # layer (grid.ThinnedOutputGrid); 0: on every output
    hand_on: int = 1  # internal, with thinned: hand on the outputs of index a multiple of this too
    keep_first: int = 0  # internal, with thinned: the first outputs kept on every level
    accuracy: float | None = None  # rad: choose the step for this bound (backends/accuracy.py); dt is the first guess
    memory_horizon: float | None = None  # span the SOE kernel is built for (None: t_end); pilots use the run's
    memory_delta: float | None = None  # internal: smallest lag the SOE kernel is built for (None: the run's
    # smallest step; never more than that); the accuracy controller's levels share one per group of refinements
    memory_refine: int = 0  # internal, with memory_delta: the refinement whose steps decide compress_memory
    dt_given: bool = True  # with accuracy: whether dt was given (then it is the first guess)
    energy: bool = False  # also hand on the absorbed work W as a last column of q (fpend.energy)
    elements: bool = False  # also hand on per-element elongations and tensions (fpend.element_output)
    seed: int = 0  # random temperatures and loads draw from it


def compress_memory(alpha: float, elements: int, options: StepperOptions, delta: float) -> bool:
    """Whether a creep group of order ``alpha`` takes the compressed SOE for lags from ``delta``
    (docs/NUMERICS.md, "Fractional memory"): when the time its fit is predicted to take is less
    than the time it is predicted to save over the run's steps (:func:`.kernel_choice.compress_pays`).
    Decided from the config alone (same bits every run); the accuracy controller's levels sharing a
    kernel decide by the steps of its finest level (``memory_refine``)."""
    from .kernel_choice import compress_pays

    horizon = options.memory_horizon or options.t_end
    steps = horizon / options.dt * max(options.refine, options.memory_refine)
    return compress_pays(alpha, elements, steps, max(horizon / delta, 1.0), options.tolerance)


def kernel_delta(options: StepperOptions, min_step: float) -> float:
    """The smallest lag the run's SOE kernels are built for: its smallest step, or the smaller
    ``memory_delta`` its options share with other runs (docs/NUMERICS.md, "Accuracy on request")."""
    return min_step if options.memory_delta is None else min(min_step, options.memory_delta)


def creep_terms(model: Model, options: StepperOptions, q: np.ndarray, min_step: float) -> list[CreepTerm]:
    """One memory term per creep group, starting from the coordinates ``q``; the SOE kernels are
    built for lags down to ``min_step`` (or the options' shared ``memory_delta``, :func:`kernel_delta`)
    over the memory horizon (docs/NUMERICS.md, "Fractional memory")."""
    delta = kernel_delta(options, min_step)
    return [
        CreepTerm(
            group,
            group.elements.elongation(q),
            history=options.history,
            delta=delta,
            horizon=options.memory_horizon or options.t_end,
            tolerance=options.tolerance,
            compress=compress_memory(group.alpha, group.elements.count, options, delta),
        )
        for group in model.creep
    ]


def default_grading(model: Model) -> float:
    """r = 1.25 * 2/(2 - alpha_max): strictly above the 2/(2 - alpha) that order 2 needs.

    A creep element at a massless node that carries a force from t = 0+ creeps like t^alpha
    (docs/MODEL.md §5), and the piecewise-linear elongation then errs by t_1^alpha =
    O(K^(-r alpha)) in the first step: such models take r = 2/alpha_min over those elements, at
    most MAX_NODE_GRADING (the first step T0 K^-r must stay well above underflow and the SOE's
    range finite; below alpha = 1/3 the start is then of order 6 alpha locally).
    """
    if not model.creep:
        return 1.0
    return model.derived("default_grading", lambda: _creep_grading(model))


def _creep_grading(model: Model) -> float:
    """:func:`default_grading` of a creep model, computed once per model (:meth:`Model.derived`)."""
    alpha = max(group.alpha for group in model.creep)
    grading = 1.25 * 2.0 / (2.0 - alpha)
    from ..network import creep_orders_loaded_at_start  # creep models only: not on a memory-free run's start-up

    loaded = creep_orders_loaded_at_start(model)
    if loaded:
        grading = max(grading, min(2.0 / min(loaded), MAX_NODE_GRADING))
    return grading


def default_layer_end(model: Model, t_end: float) -> float:
    """T0: one radian of the fastest elastic motion (at least 1/ w of the creep-free frequency)."""
    if not model.creep:
        return 0.0
    rate = model.derived("fastest_elastic_rate", lambda: _fastest_elastic_rate(model))
    return min(t_end, 1.0 / max(rate, 1e-300)) if rate > 0 else min(t_end, 1.0)


def _fastest_elastic_rate(model: Model) -> float:
    """max over the pendula of sqrt((momentary + creep c_alpha stiffness) / inertia), from the
    diagonals; a small model's from the dense matrices (the same numbers as the sparse ones,
    :meth:`fpend.incidence.Incidence.gram`; the a-priori estimate assembles the same dense one)."""
    from ..model import DENSE_LIMIT

    n = model.n  # the pendula set the time scale; massless nodes add no inertia
    dense = model.dof <= DENSE_LIMIT
    stiffness = model.momentary_stiffness_matrix(dense).diagonal()[:n]
    creep = sum(
        group.elements.stiffness_matrix(group.elements.params["c_alpha"], dense).diagonal()[:n]
        for group in model.creep
    )
    return float(np.max(np.sqrt((stiffness + creep) / model.inertia)))


def extra_columns(model: Model, options: StepperOptions) -> int:
    """Columns a stepper's output rows carry after the coordinates: the absorbed work
    (``energy``) and two per element instance (``elements``: elongations, tensions)."""
    count = 1 if options.energy else 0
    if options.elements:
        from ..element_output import element_table

        count += 2 * element_table(model).count
    return count


def plan_steps(model: Model, options: StepperOptions):
    """The output times, the graded layer (creep models only) and the smallest step."""
    outputs, layer, regrading, bound = _grid(model, options)
    layer_last = None if layer is None else float(layer[-1])
    taken = min(bound, first_steps_min(
        segment_blocks(options.t_end, options.dt, _head(outputs, layer_last), layer, options.refine, regrading),
        layer_last))
    return outputs, layer, min(taken, _tail_step(outputs, options))


def plan_run(model: Model, options: StepperOptions) -> tuple[OutputGrid, np.ndarray | None, float, Iterator[Segments]]:
    """:func:`plan_steps` and :func:`plan_blocks` at once: (outputs, layer, smallest step, blocks).
    The short steps of the start are read off the leading blocks of the run's own plan instead
    of a plan of the head made for them alone: the head's segments are those of the whole plan
    (:func:`_head`), and a thinned plan cuts no segment there (its cuts lie past ``keep_until``,
    after the layer), so the smallest step is the same number."""
    outputs, layer, _, bound = _grid(model, options)
    layer_last = None if layer is None else float(layer[-1])
    blocks = iter(plan_blocks(options, outputs, layer, model))
    leading: list[Segments] = []
    for block in blocks:
        leading.append(block)
        if _reaches_past(block, layer_last):
            break
    taken = min(bound, first_steps_min(leading, layer_last))
    return outputs, layer, min(taken, _tail_step(outputs, options)), itertools.chain(leading, blocks)


def _reaches_past(block: Segments, layer_end: float | None) -> bool:
    """Whether :func:`.plan_arrays.first_steps_min` stops in this block."""
    return layer_end is None or bool(np.any(block.end > layer_end))


def _grid(model: Model, options: StepperOptions):
    """(outputs, layer, the layer's regrading exponent or None, the smallest step of the layer's
    first span and of dt / refine) of a run (:func:`plan_steps`)."""
    layer_end = options.layer_end if options.layer_end is not None else default_layer_end(model, options.t_end)
    if options.thinned:
        layer_outputs = math.ceil(layer_end / options.output_dt) + 1 if model.creep and layer_end > 0 else 0
        outputs: OutputGrid = ThinnedOutputGrid(options.t_end, options.output_dt,
                                                max(layer_outputs, options.keep_first), stride=options.thinned)
    else:
        outputs = OutputGrid(options.t_end, options.output_dt)  # chunked: the plan does not grow with rows
    grading = options.grading if options.grading is not None else default_grading(model)
    layer = None
    if model.creep and layer_end > 0:
        # the layer of dt; refinement bisects every step of it (nested grids for Richardson)
        layer = graded_layer(layer_end, options.dt, grading)
    min_step = options.dt / options.refine
    regrading = layer_grading(model, options)
    if layer is not None and regrading is not None:
        # the controller's levels: each graded as finely as its step (nested, docs/NUMERICS.md)
        min_step = min(min_step, float(graded_substeps(0.0, float(layer[1]), options.refine, float(layer[-1]),
                                                       regrading)[1]))
    elif layer is not None:
        min_step = min(min_step, float(layer[1] - layer[0]) / options.refine)
    # the SOE must resolve every lag the run takes: short steps can only arise in the graded layer
    # and in a last output interval shorter than dt (walking those, not every segment of the run)
    return outputs, layer, regrading, min_step


def _tail_step(outputs: OutputGrid, options: StepperOptions) -> float:
    """The smaller of the steps of the last output interval (inf with a single output)."""
    tail = np.zeros(0)
    for chunk in outputs.chunks():
        tail = np.concatenate([tail, chunk])[-2:]
    if len(tail) == 2:
        _, h, last = _split(float(tail[1] - tail[0]), options.dt, options.refine)
        return min(h, last)
    return math.inf


def _head(outputs: OutputGrid, bound: float | None) -> OutputGrid | np.ndarray:
    """The first output times up to the first one past ``bound`` (past 0 without a layer): the
    plan there is that of the whole grid (a span's steps depend on its two ends alone, and the
    layer points near them on the outputs around them, all inside the head), so the short steps of
    the start are found without planning the whole first chunk. The grid itself when its first
    chunk does not reach past ``bound``."""
    first = next(iter(outputs.chunks()), None)
    if first is None:
        return outputs
    stop = int(np.searchsorted(first, 0.0 if bound is None else bound, side="right")) + 1
    return first[:stop] if stop < len(first) else outputs


def layer_grading(model: Model, options: StepperOptions) -> float | None:
    """The exponent r with which the accuracy controller's levels cut the spans of the layer
    (:func:`.grid.graded_substeps`: each level a graded layer, nested in the next), or None: every
    span of the layer cut into equal steps (a refined run bisecting those of dt)."""
    if not options.thinned or not model.creep:
        return None
    return options.grading if options.grading is not None else default_grading(model)


def plan_segments(options: StepperOptions, outputs: OutputGrid, layer: np.ndarray | None, model: Model | None = None):
    """The run-length encoded steps of a run (:func:`.grid.step_segments`) as tuples
    ``(end, h, count, is_output)``: :func:`plan_blocks`, segment by segment."""
    for block in plan_blocks(options, outputs, layer, model):
        yield from block.tuples()


def plan_blocks(options: StepperOptions, outputs: OutputGrid, layer: np.ndarray | None,
                model: Model | None = None) -> Iterator[Segments]:
    """The run-length encoded steps of a run as arrays, a block per chunk of output rows
    (:func:`.plan_arrays.segment_blocks`); a thinned plan handing on more than its grid also
    stops at the output times its grid skipped (:func:`.plan_arrays.with_skipped`), and with
    ``model`` a refined one grades its layer anew."""
    blocks = segment_blocks(options.t_end, options.dt, outputs, layer, options.refine,
                            layer_grading(model, options) if model is not None else None)
    if isinstance(outputs, ThinnedOutputGrid) and options.hand_on < outputs.stride:
        return with_skipped(blocks, outputs, options.hand_on)
    return blocks


def compiled_applies(model: Model, options: StepperOptions) -> bool:
    """The compiled loop serves models with SOE (or no) memory, a band of at most 64, no
    massless nodes (its elongations use one arm at both ends) and the small-angle geometry."""
    from .linsolve import BANDED_LIMIT

    return (
        options.history == "soe" and model.bandwidth() <= BANDED_LIMIT and not model.nodes and model.geometry == "small"
        and model.motion == "planar" and not options.energy and not options.elements
    )
