"""Accuracy on request (`solve.accuracy`): the step chosen from measured errors, and the a-priori
error of a user's fixed dt (docs/NUMERICS.md, "Accuracy on request"; the scheme is docs/MODEL.md §3).

The output is the Richardson pair at D: ``P = (4 q_{D/2} - q_D)/3`` from runs at D and D/2 on
nested grids (what ``extrapolate = "richardson"`` gives at dt = D, up to the graded start). Its
error is estimated from two more runs, at 2D and 4D, of which the finer runs are exact bisections
(:func:`coarse_runs`; the graded layer is cut anew on every level, so each is a graded layer of its
own step): the pairs ``P_2D``, ``P_4D`` and a two-term error model ``A D^p1 + B D^p2`` fitted on
the rows of the 4D run (:mod:`.accuracy_estimate`). The 4D run hands on every fourth output after
the graded layer, the 2D run every other, so D may be any output_dt / m; they cost 3/4 of a run at
D: 3.75 units of t_end/D against 3 for the bare pair.

The step: the runs start at a first guess; at PILOT_FRACTION of the span the estimate so far,
carried to t_end by the growth seen between the two halves of that span, predicts by the fitted
model the D whose error is TARGET of the accuracy. If the running D is predicted to pass and not to
be wastefully small the runs go on (the pilot is the start of the production run); a near miss
runs on and is looked at again at twice the span; else the runs restart at the predicted D, at
most PILOTS times. A run whose estimate passes the accuracy is abandoned and repeated, the sink
rewound, at most RETRIES times; after that it fails (exit 3) naming the first time the estimate
exceeded the accuracy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np

from ..errors import NumericalError
from ..model import Model
from .accuracy_estimate import (
    PairEstimate,
    error_orders,
    fitted_rows,
    leading_order,  # noqa: F401  (re-exported: the order the estimate's factor is bounded by)
    step_scale,
)
from .timestep import (
    Progress,
    Sink,
    StepperOptions,
    _take,
    default_layer_end,
    extra_columns,
    run_chunks,
)

DEFAULT_ACCURACY = 1e-6  # rad: what a run that sets neither dt nor accuracy is held to
PILOT_FRACTION = 0.3  # the step is predicted after this share of the span
PILOTS = 4  # the runs restart at a predicted step at most this many times
PILOT_FALL = 4.0  # ... each time at most this many times smaller
RETRIES = 2  # full runs repeated at most this many times after failing the bound
TARGET = 0.85  # aim the predicted error at this share of the accuracy
EXTEND = 4.0  # a pilot predicting at most this many times the accuracy runs on to twice its span ...
EXTEND_WORST = 0.7  # ... if its estimate so far is at most this share of the accuracy
ACCEPT = 0.9  # go on at the running D only if its predicted error is below this share of the accuracy
# exponent of t by which the pilot's estimate is carried to t_end: up to 2, the pair's error of an
# undamped oscillation (the square of the plain scheme's phase drift, h^4 t^2: docs/NUMERICS.md)
GROWTH_RANGE = (0.0, 2.0)
EARLY_GROWTH = 0.5  # ... and that of a pilot over the bound before its span
RETRY_GROWTH_MAX = 2.0  # ... and at most that of an abandoned run's (at least linear)
STEP_SLACK = 1.5  # go on at the running D unless the predicted D is larger by more than this
INACCURATE_SHARE = 1e-2  # a fixed dt is flagged when its estimate exceeds 1 % of the amplitude
RESOLUTION_LIMIT = 0.5  # ... or when omega_max dt exceeds this (fewer than ~13 steps per period)
ERROR_FLOOR = 4e-11  # rad: an error the differences do not see, past FLOOR_STEPS steps of the run at D/2
FLOOR_STEPS = 1e5  # (measured 1e-11 .. 4e-11 rad on creep and hereditary references; grows up to it)
MAX_STEPS = 5e7  # a production run needing more steps than this is refused (exit 3), not attempted
DEBUG = False
COST_UNITS = 3.75  # runs at D, D/2, 2D and 4D: 1 + 2 + 1/2 + 1/4 runs at D


def memory_tolerance(tolerance: float, accuracy: float | None) -> float:
    """The memory-kernel (and exact back ends') tolerance under an accuracy request: at most
    accuracy/100, so that the kernel's share of the error (which the step-size estimate does not
    see) stays well below the step's."""
    return tolerance if accuracy is None else min(tolerance, 1e-2 * accuracy)


def first_guess(model: Model, options: StepperOptions, dt_given: bool) -> float:
    """The first D: a given dt, else one radian of the fastest elastic mode (at most output_dt)."""
    if dt_given:
        return min(options.dt, options.output_dt)
    omega = a_priori_error(model, options.dt, options.t_end)["omega_max"]
    return min(options.output_dt, 1.0 / omega) if omega > 0 else options.output_dt


def effective_step(dt: float, output_dt: float) -> float:
    """The step the plan takes for dt: output_dt split into ceil(output_dt/dt) equal steps."""
    return output_dt / max(1, math.ceil(output_dt / dt * (1 - 1e-10)))


def _check_budget(options: StepperOptions, accuracy: float, dt: float, seen: str = "") -> None:
    """Refuse (exit 3) a step whose production runs would exceed MAX_STEPS."""
    if COST_UNITS * options.t_end / dt <= MAX_STEPS:
        return
    raise NumericalError(
        f"solve.accuracy = {accuracy:.3g} rad cannot be met within {MAX_STEPS:.0e} steps{seen}, which predicts"
        f" dt = {dt:.3g} s; ask for less accuracy or a shorter t_end")


LEVELS = 4  # runs at 4D, 2D, D, D/2: refinements 1, 2, 4, 8 of one plan
KEEP_FIRST_ROWS = 8  # with massless nodes every level keeps the first outputs (their start transient)


def pair_chunks(model: Model, options: StepperOptions, counters: dict, progress: Progress | None,
                compiled: bool = True, chunk_rows: int = 4096
                ) -> Iterator[tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray, np.ndarray,
                                    np.ndarray, np.ndarray]]:
    """Runs at 4D (= options.dt), 2D, D and D/2 on nested grids (every step of the 4D plan bisected
    again and again, so the grids are similar, graded layer included): yields per chunk
    ``((t, P, v_P), t_2, d_1, d_1', e)``: P the pair of D and D/2 on every output row; on the rows
    t_2 of the 2D run ``d_1 = |P_2D - P|``, on the rows of the 4D run ``d_1'`` (d_1 there) and the
    pair's error fitted from ``P_2D - P`` and ``P_4D - P_2D``
    (:func:`.accuracy_estimate.two_term_error`; largest over the coordinates), ``P_2D = (4 q_D - q_2D)/3``, ``P_4D = (4 q_2D - q_4D)/3``.
    The 4D run outputs every fourth row after the graded layer, the 2D run every other one
    (:func:`coarse_runs`). ``counters['steps']`` stays current, so an abandoned run is counted."""
    # the estimate is of the coordinates, not the energy or element columns after them
    extra = extra_columns(model, options)
    orders = error_orders(model, options.grading)
    level_counters: list[dict] = [{} for _ in range(LEVELS)]
    sources = [run_chunks(model, run_options, level_counters[i], progress if i == LEVELS - 1 else None,
                          chunk_rows, compiled)
               for i, run_options in enumerate(coarse_runs(model, options))]
    buffers: list[list] = [[] for _ in range(LEVELS)]
    done = [False] * LEVELS
    tolerance = 1e-9 * max(1.0, options.t_end)

    def rows(which: int) -> int:
        return sum(len(c[0]) for c in buffers[which])

    def pull(which: int) -> None:
        try:
            buffers[which].append(next(sources[which]))
        except StopIteration:
            done[which] = True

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
        pair = (4.0 * q4 - q2) / 3.0
        width = q2.shape[1] - extra
        t_half, q_half = take_until(1, float(t4[-1]))  # the 2D run
        t_quarter, q_quarter = take_until(0, float(t4[-1]))  # the 4D run
        first = np.zeros(0)
        first_quarter = np.zeros(0)
        fitted = share = np.zeros(0)
        if len(t_half):
            where = rows_of(t4, t_half)
            pair_half = (4.0 * q2[where, :width] - q_half[:, :width]) / 3.0
            first = np.max(np.abs(pair_half - pair[where, :width]), axis=1)
            if len(t_quarter):
                inner = rows_of(t_half, t_quarter)
                pair_quarter = (4.0 * q_half[inner, :width] - q_quarter[:, :width]) / 3.0
                signed_first = pair_half[inner] - pair[where[inner], :width]
                signed_second = pair_quarter - pair_half[inner]
                first_quarter = first[inner]
                if orders is None:
                    fitted, share = first_quarter / (2.0**4 - 1.0), np.ones(len(first_quarter))
                else:
                    fitted, share = fitted_rows(signed_first, signed_second, orders)
        counters["steps"] = sum(c.get("steps", 0.0) for c in level_counters)
        yield (t4, pair, (4.0 * v4 - v2) / 3.0), t_half, first, first_quarter, fitted, share
    counters.update(steps=sum(c.get("steps", 0.0) for c in level_counters),
                    min_step=level_counters[-1].get("min_step", 0.0))


def coarse_runs(model: Model, options: StepperOptions) -> tuple[StepperOptions, ...]:
    """The options of the runs at 4D (= options.dt), 2D, D and D/2: refinements 1, 2, 4, 8 of one
    plan on a :class:`.grid.ThinnedOutputGrid` of stride 4 (every output up to the end of the graded
    layer, and with massless nodes the first KEEP_FIRST_ROWS, then every fourth one), the 2D run
    also stopping at every other output, the two finer runs at every output. With
    4D = 4 output_dt / m every D = output_dt / m is reachable, D = output_dt included."""
    stride = 1 << (LEVELS - 2)
    keep = KEEP_FIRST_ROWS if model.nodes else 0
    return tuple(replace(options, refine=1 << k, thinned=stride, hand_on=max(1, stride >> k), keep_first=keep)
                 for k in range(LEVELS))


def base_step(dt: float, output_dt: float) -> float:
    """The base step 4D the plan takes for dt: 4 output_dt / m, m = ceil(4 output_dt / dt)."""
    return effective_step(dt, 4.0 * output_dt)


def error_floor(t_end: float, step: float) -> float:
    """The error floor added to the estimate (docs/NUMERICS.md, "Accuracy on request", limits):
    ERROR_FLOOR, reached linearly in the steps of the run at D/2 up to FLOOR_STEPS of them."""
    return ERROR_FLOOR * min(1.0, 2.0 * t_end / step / FLOOR_STEPS)


def predicted_error(times: np.ndarray, estimates: np.ndarray, span: float, t_end: float) -> float:
    """The estimate at t_end from the rows up to ``span``: the largest so far, grown by the ratio of
    the second half's largest to the first half's (an exponent of t clipped to GROWTH_RANGE)."""
    if not len(estimates):
        return 0.0
    worst = float(np.max(estimates))
    early = estimates[times <= 0.5 * span]
    late = estimates[times > 0.5 * span]
    if not len(early) or not len(late) or worst <= 0.0:
        return worst
    first, second = float(np.max(early)), float(np.max(late))
    growth = 1.0 if first <= 0.0 else math.log(max(second, 1e-300) / first) / math.log(2.0)
    growth = min(max(growth, GROWTH_RANGE[0]), GROWTH_RANGE[1])
    return max(worst, second * (t_end / span) ** growth)


def predicted_step(dt: float, error: float, accuracy: float, estimate: PairEstimate, largest: float) -> float:
    """The step whose error ``error`` scaled by the fitted error model is TARGET * accuracy (at
    most 8 dt and ``largest``; :func:`.accuracy_estimate.step_scale`)."""
    scale = step_scale(error, TARGET * accuracy, estimate.share, estimate.orders)
    return min(dt * scale, 8.0 * dt, largest)


def controlled_integrate(
    model: Model,
    options: StepperOptions,
    sink: Sink,
    progress: Progress | None = None,
    restart: Callable[[], None] | None = None,
    compiled: bool = True,
) -> dict[str, float]:
    """Integrate to ``options.accuracy`` (rad); returns counters with ``estimated_error``,
    ``dt_used``, ``accuracy``, the steps of every run (pilot starts and repeats included),
    ``pilot_steps`` (those of the restarted starts) and ``attempts``."""
    accuracy = float(options.accuracy)
    if options.layer_end is None:  # the same for every run and level: set up once, not per run
        options = replace(options, layer_end=default_layer_end(model, options.t_end))
    kernel_share = options.tolerance if model.creep else 0.0
    span = min(options.t_end, max(PILOT_FRACTION * options.t_end, 2.0 * options.output_dt))
    # dt is the base step 4D of the four runs; D = dt/4 is the pair's coarse step (reported)
    largest = 4.0 * options.output_dt
    dt = base_step(4.0 * first_guess(model, options, options.dt_given), options.output_dt)
    steps = pilot_steps = 0.0
    pilots = retries = runs = 0
    while True:
        _check_budget(options, accuracy, 0.25 * dt)
        piloting = pilots < PILOTS
        counters: dict = {}
        held: list = []  # rows of the pilot span, handed on once the step is kept
        holding = True
        check_at = span
        times: list[np.ndarray] = []
        estimates: list[np.ndarray] = []
        estimate = PairEstimate(model)
        kernel = 0.0
        floor = error_floor(options.t_end, 0.25 * dt)
        worst, first_bad, amplitude, outcome = 0.0, None, 0.0, "done"
        seen = (0.0, 0.0)  # (t, worst) when the step was kept: the growth after it sets a retry's step
        base = replace(options, dt=dt, extrapolate="none", accuracy=None)
        extra = extra_columns(model, base)
        # chunks small enough that the pilot span ends near a chunk's end
        rows = max(16, math.ceil(span / options.output_dt / 4)) if piloting else 4096
        for (t, q, v), tc, difference, first_quarter, fitted, share in pair_chunks(model, base, counters, progress,
                                                                             compiled, rows):
            amplitude = max(amplitude, float(np.max(np.abs(q[:, : q.shape[1] - extra]))))
            estimate.add(difference, first_quarter, fitted, share)
            factor = estimate.factor()
            # the memory kernel's error is common to the four runs, so not in their differences:
            # added as tolerance (its relative accuracy) times the amplitude so far
            kernel = kernel_share * amplitude
            worst = factor * estimate.largest + kernel + floor
            row_estimate = factor * difference + kernel + floor
            if len(row_estimate) and first_bad is None and np.any(row_estimate > accuracy):
                first_bad = float(tc[int(np.argmax(row_estimate > accuracy))])
            t_now = float(t[-1])
            if holding:
                held.append((t, q, v))
            else:
                sink(t, q, v)
            if piloting:
                times.append(tc)
                estimates.append(difference)
                if t_now < check_at - 1e-12 * options.t_end and t_now < options.t_end and worst <= accuracy:
                    continue
                if t_now < check_at - 1e-12 * options.t_end and t_now < options.t_end:
                    # over the bound before the pilot span: at least that, grown like t^EARLY_GROWTH
                    predicted = worst * (options.t_end / max(t_now, options.output_dt)) ** EARLY_GROWTH
                else:
                    predicted = factor * predicted_error(np.concatenate(times), np.concatenate(estimates), t_now,
                                                         options.t_end) + kernel + floor
                first_check = check_at == span
                # a pilot's step falls at most PILOT_FALL times: the next pilot, on more of the span, goes on
                proposal = base_step(max(predicted_step(dt, max(predicted - kernel - floor, 0.0),
                                                        accuracy - (kernel + floor) / TARGET, estimate, largest),
                                         dt / PILOT_FALL), options.output_dt)
                if DEBUG:
                    print(f"check dt={dt:.4g} t={t_now:.3g} predicted={predicted:.3g} share={estimate.share:.2f}"
                          f" factor={factor:.3g} -> {proposal:.4g}")
                # at a later look the prediction rests on more of the run: go on if it passes at all
                fits = predicted <= (ACCEPT if first_check else 1.0) * accuracy
                if fits and (proposal <= STEP_SLACK * dt or not first_check):
                    piloting = False  # the step is kept: the pilot is the start of the run
                    seen = (t_now, worst)
                elif (predicted <= EXTEND * accuracy and worst <= EXTEND_WORST * accuracy and restart is not None
                      and proposal < dt):
                    # a near miss: run on and look again at twice the span (errors often saturate)
                    check_at *= 2.0
                    piloting = check_at < options.t_end
                else:
                    outcome = "pilot"
                    pilots += 1
                    dt = proposal
                    break
                if holding and (not piloting or check_at > span):
                    for chunk in held:
                        sink(*chunk)
                    held, holding = [], False
                continue
            # abandon as soon as the bound is certainly missed
            if restart is not None and retries < RETRIES and t_now < options.t_end and worst > accuracy:
                outcome = "abandoned"
                break
        steps += counters.get("steps", 0.0)
        runs += 1
        if DEBUG:
            print(f"run dt={dt:.4g} outcome={outcome} worst={worst:.3g} steps={counters.get('steps', 0.0):.0f}")
        if outcome == "pilot":
            pilot_steps += counters.get("steps", 0.0)
            if not holding:
                restart()
            continue
        if held:  # the whole run fitted in the pilot span
            for chunk in held:
                sink(*chunk)
        if outcome == "done" and worst <= accuracy:
            return {"steps": steps, "min_step": counters.get("min_step", 0.0), "estimated_error": worst,
                    "accuracy": accuracy, "dt_used": 0.25 * dt, "pilot_steps": pilot_steps,
                    "attempts": float(runs)}
        if retries == RETRIES or restart is None:
            break
        restart()
        retries += 1
        # the estimate so far grown to t_end as it grew since the step was kept (at least linearly)
        projected = worst
        if outcome == "abandoned":
            growth = 1.0
            if 0.0 < seen[0] < t_now and 0.0 < seen[1] < worst:
                growth = max(1.0, math.log(worst / seen[1]) / math.log(t_now / seen[0]))
            projected = worst * (options.t_end / max(float(t_now), span)) ** min(growth, RETRY_GROWTH_MAX)
        dt = base_step(dt * min(1.0, predicted_step(1.0, max(projected - kernel - floor, 0.0),
                                                    accuracy - (kernel + floor) / TARGET, estimate, 1.0)),
                       options.output_dt)
        pilots = PILOTS  # no more pilots: the step is now set from a full run
    raise NumericalError(
        f"solve.accuracy = {accuracy:.3g} rad not reached: the estimated angle error exceeds it from t = "
        f"{first_bad:.6g} s (max {worst:.3g} rad at dt = {0.25 * dt:.3g} s); ask for less accuracy or a shorter t_end"
    )


# ---- fixed dt: a-priori estimate and warning --------------------------------------------------


def _estimate_eigenproblem(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """(omega^2, M-orthonormal shapes) of the elastic modes for an estimate: numpy's dense
    eigensolver for small models without nodes (no scipy.linalg to import at start-up), else
    :func:`.modal.elastic_eigenproblem`."""
    if model.nodes or model.n > SMALL_EIGENPROBLEM:
        from .modal import elastic_eigenproblem

        return elastic_eigenproblem(model)
    scale = 1.0 / np.sqrt(model.inertia)
    standard = model.momentary_stiffness_matrix(dense=True) * np.outer(scale, scale)
    values, vectors = np.linalg.eigh(0.5 * (standard + standard.T))
    return values, scale[:, None] * vectors


SMALL_EIGENPROBLEM = 64  # pendula: the a-priori estimate takes numpy's dense eigensolver up to here


def a_priori_error(model: Model, dt: float, t_end: float) -> dict[str, float]:
    """The plain scheme's phase error ``omega^3 dt^2 t / 12`` times the amplitude, summed over the
    elastic modes (docs/NUMERICS.md, "Accuracy to expect"), and omega_max dt."""
    values, vectors = _estimate_eigenproblem(model)
    omega = np.sqrt(np.abs(values))  # unstable equilibria: |omega^2| is the growth rate squared
    q0 = np.asarray(model.initial_angle, dtype=float)
    v0 = np.asarray(model.initial_velocity, dtype=float)
    # modal amplitudes in the inertia inner product (vectors are M-orthonormal columns or plain)
    m = np.asarray(model.inertia, dtype=float)
    norms = np.sqrt(np.einsum("ik,i,ik->k", vectors, m, vectors))
    shapes = vectors / np.where(norms > 0, norms, 1.0)
    a = shapes.T @ (m * q0)
    b = shapes.T @ (m * v0)
    amplitude_modes = np.sqrt(a**2 + (b / np.where(omega > 0, omega, 1.0)) ** 2)
    shape_max = np.max(np.abs(shapes), axis=0)
    phase = omega**3 * dt**2 * t_end / 12.0
    error = float(np.sum(amplitude_modes * shape_max * np.minimum(phase, 2.0)))
    amplitude = float(max(np.max(np.abs(q0)) if q0.size else 0.0, np.sum(amplitude_modes * shape_max)))
    return {"error": error, "amplitude": amplitude, "omega_max": float(np.max(omega)) if omega.size else 0.0,
            "resolution": float(np.max(omega) * dt) if omega.size else 0.0}


def fixed_dt_warning(model: Model, dt: float, t_end: float) -> tuple[str | None, dict[str, float]]:
    """One line when a user's dt is inaccurate (estimate > 1 % of the amplitude) or beyond the
    resolution limit of the fastest mode (omega_max dt > 0.5); None otherwise."""
    info = a_priori_error(model, dt, t_end)
    reasons = []
    if info["amplitude"] > 0 and info["error"] > INACCURATE_SHARE * info["amplitude"]:
        reasons.append(f"estimated angle error {info['error']:.2g} rad (> 1 % of the amplitude "
                       f"{info['amplitude']:.3g} rad)")
    if info["resolution"] > RESOLUTION_LIMIT:
        reasons.append(f"omega_max dt = {info['resolution']:.2g} > {RESOLUTION_LIMIT:g} (fastest mode "
                       f"{info['omega_max']:.3g} rad/s resolved by {2 * math.pi / info['resolution']:.3g} steps per period)")
    if not reasons:
        return None, info
    if len(reasons) == 1 and info["resolution"] > RESOLUTION_LIMIT:
        reasons.append(f"estimated angle error {info['error']:.2g} rad")
    return f"solve.dt = {dt:g} s is probably inaccurate: " + "; ".join(reasons) + "; set solve.accuracy instead", info
