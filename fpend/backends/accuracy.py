"""Accuracy on request (`solve.accuracy`): the step chosen from measured errors, and the a-priori
error of a user's fixed dt (docs/NUMERICS.md, "Accuracy on request"; the scheme is docs/MODEL.md §3).

The production run is a Romberg triple: runs at D, D/2, D/4 on nested grids, their Richardson
extrapolants ``R1 = (4 q_{D/2} - q_D)/3`` and ``R2 = (4 q_{D/4} - q_{D/2})/3``; the output is R2 and
its error estimate, per output row, ``c |R2 - R1|`` (:func:`romberg_factor`): the run's own
difference, no model of it. The step D comes from pilots: the same triple over the first tenth of
the span, its estimate carried to t_end (the start as measured, the rest growing like t) and the
order observed between successive pilots predicting the D whose estimate is 0.6 of the accuracy.
Pilots are repeated at the predicted step until the prediction is within a factor 2 of the
pilot's step. A production run whose estimate exceeds the accuracy (or, part way, exceeds
``accuracy * 2 t / t_end``) is abandoned and repeated, the sink rewound, at a step predicted with
the weakest order 2, at most ``RETRIES`` times; after that the run fails (exit 3) naming the first
time the estimate exceeded the accuracy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..errors import NumericalError
from ..model import Model
from .timestep import Progress, Sink, StepperOptions, _take, default_layer_end, run_chunks

DEFAULT_ACCURACY = 1e-6  # rad: what a run that sets neither dt nor accuracy is held to
PILOT_FRACTION = 0.1  # the pilots integrate this share of the span
PILOTS = 4  # at most this many pilot triples
RETRIES = 2  # production runs repeated at most this many times
TARGET = 0.6  # aim the predicted error at this share of the accuracy
BOUND_FACTOR = 4.0 / 3.0  # error of R1 <= |R2 - R1| * 2^p/(2^p - 1), p >= 2
ORDER_RANGE = (2.0, 5.0)  # observed orders of the extrapolant are clipped to this range
INACCURATE_SHARE = 1e-2  # a fixed dt is flagged when its estimate exceeds 1 % of the amplitude
RESOLUTION_LIMIT = 0.5  # ... or when omega_max dt exceeds this (fewer than ~13 steps per period)
ABANDON = 2.0  # a production run is abandoned once its estimate exceeds accuracy * 2 t / t_end
MAX_STEPS = 5e7  # a production pair needing more steps than this is refused (exit 3), not attempted


def memory_tolerance(tolerance: float, accuracy: float | None) -> float:
    """The memory-kernel (and exact back ends') tolerance under an accuracy request: at most
    accuracy/100, so that the kernel's share of the error (which the step-size estimate does not
    see) stays well below the step's."""
    return tolerance if accuracy is None else min(tolerance, 1e-2 * accuracy)


def _collect(model: Model, options: StepperOptions, compiled: bool) -> tuple[np.ndarray, np.ndarray, float]:
    counters: dict = {}
    chunks = list(run_chunks(model, options, counters, None, 4096, compiled))
    t = np.concatenate([c[0] for c in chunks])
    q = np.concatenate([c[1] for c in chunks])
    return t, q, float(counters.get("steps", 0.0))


def pilot(model: Model, options: StepperOptions, dt: float, compiled: bool = True) -> dict[str, float]:
    """Three nested runs at dt, dt/2, dt/4 over the pilot span: ``4/3 max |R2 - R1|`` (a bound on the
    error of R1 for extrapolant orders >= 2) on the first and second half of the span."""
    layer_end = options.layer_end if options.layer_end is not None else default_layer_end(model, options.t_end)
    span = min(options.t_end, max(PILOT_FRACTION * options.t_end, 2.0 * options.output_dt))
    # the same graded layer and memory kernel as the full run: only the span is shorter
    base = replace(options, t_end=span, dt=dt, layer_end=layer_end, accuracy=None, extrapolate="none",
                   memory_horizon=options.t_end)
    runs = [_collect(model, replace(base, refine=k), compiled) for k in (1, 2, 4)]
    (t, q1, s1), (_, q2, s2), (_, q4, s4) = runs
    bound = BOUND_FACTOR * np.max(np.abs((4.0 * q4 - q2) / 3.0 - (4.0 * q2 - q1) / 3.0), axis=1)
    # the start (creep transient, graded layer) and the rest have different ratios: measured apart
    early = t <= 0.5 * span
    late = ~early if np.any(~early) else early
    return {"dt": dt, "span": span, "steps": s1 + s2 + s4, "bound": float(np.max(bound)),
            "bound_early": float(np.max(bound[early])), "bound_late": float(np.max(bound[late]))}


def romberg_factor(model: Model) -> float:
    """c in the estimate ``c |R2 - R1|`` of the error of R2: without creep 1.5/(2^4 - 1) (even error
    expansion, order 4: measured ratio 1/15 on the hereditary cases); with creep 1 (the extrapolant's
    order is irregular, 1 .. 3.7: measured ratios up to 0.82)."""
    return 1.0 if model.creep else 1.5 / 15.0


def predicted_error(measured: dict, t_end: float, factor: float) -> float:
    """The pilot's estimate carried to t_end: the start as measured, the rest growing like t."""
    difference = max(measured["bound_early"], measured["bound_late"] * t_end / measured["span"]) / BOUND_FACTOR
    return factor * difference


def first_guess(model: Model, options: StepperOptions, dt_given: bool) -> float:
    """The first pilot's step: a given dt, else one radian of the fastest elastic mode (at most output_dt)."""
    if dt_given:
        return min(options.dt, options.output_dt)
    omega = a_priori_error(model, options.dt, options.t_end)["omega_max"]
    return min(options.output_dt, 1.0 / omega) if omega > 0 else options.output_dt


def choose_step(model: Model, options: StepperOptions, accuracy: float, first: float,
                compiled: bool = True) -> tuple[float, dict]:
    """The production step D and the last pilot (repeated while its prediction moves by > 2x)."""
    dt = first
    order = 3.0
    previous = None
    spent = 0.0
    for _ in range(PILOTS):
        _check_budget(options, accuracy, dt, previous)
        measured = pilot(model, options, dt, compiled)
        spent += measured["steps"]
        if previous is not None and measured["bound"] > 0 and previous["bound"] > 0:
            observed = math.log(previous["bound"] / measured["bound"]) / math.log(previous["dt"] / dt)
            order = min(max(observed, ORDER_RANGE[0]), ORDER_RANGE[1])
        full = predicted_error(measured, options.t_end, romberg_factor(model))
        predicted = 8.0 * dt if full <= 0.0 else dt * (TARGET * accuracy / full) ** (1.0 / order)
        predicted = min(predicted, 8.0 * dt, options.output_dt)
        previous = measured
        measured["order"] = order
        measured["pilot_steps"] = spent
        if 0.5 * dt <= predicted <= 2.0 * dt or (predicted > dt and dt >= options.output_dt / 2):
            return predicted, measured
        dt = predicted
    return min(dt, 2.0 * previous["dt"]), previous


def _check_budget(options: StepperOptions, accuracy: float, dt: float, measured: dict | None) -> None:
    """Refuse (exit 3) a step whose production triple would exceed MAX_STEPS."""
    if 7.0 * options.t_end / dt <= MAX_STEPS:
        return
    seen = "" if measured is None else (
        f": the pilot on [0, {measured['span']:.6g}] s estimates an angle error of {measured['bound']:.3g} rad"
        f" at dt = {measured['dt']:.3g} s")
    raise NumericalError(
        f"solve.accuracy = {accuracy:.3g} rad cannot be met within {MAX_STEPS:.0e} steps{seen}, which predicts"
        f" dt = {dt:.3g} s; ask for less accuracy or a shorter t_end")


def romberg_chunks(model: Model, options: StepperOptions, counters: dict, progress: Progress | None,
                   compiled: bool = True):
    """Runs at D, D/2, D/4 on nested grids: yields ``(t, R2, v_R2)`` with ``R2 = (4 q_{D/4} - q_{D/2})/3``
    and the Romberg difference ``max |R2 - R1|`` per row (``R1 = (4 q_{D/2} - q_D)/3``)."""
    level_counters: list[dict] = [{}, {}, {}]
    sources = [run_chunks(model, replace(options, refine=k), level_counters[i], progress if k == 4 else None,
                          4096, compiled) for i, k in enumerate((1, 2, 4))]
    buffers: list[list] = [[], [], []]
    done = [False, False, False]

    def rows(which: int) -> int:
        return sum(len(c[0]) for c in buffers[which])

    while True:
        target = max(1, max(rows(k) for k in range(3)))
        for which in range(3):
            while not done[which] and rows(which) < target:
                try:
                    buffers[which].append(next(sources[which]))
                except StopIteration:
                    done[which] = True
        count = min(rows(k) for k in range(3))
        if count == 0:
            break
        (t1, q1, v1), (t2, q2, v2), (t4, q4, v4) = (_take(buffers[k], count) for k in range(3))
        if np.any(np.abs(t1 - t4) > 1e-9 * max(1.0, options.t_end)):
            raise RuntimeError("Romberg runs are not on common output times")
        r1 = (4.0 * q2 - q1) / 3.0
        r2 = (4.0 * q4 - q2) / 3.0
        yield (t4, r2, (4.0 * v4 - v2) / 3.0), np.max(np.abs(r2 - r1), axis=1)
    counters.update(steps=sum(c.get("steps", 0.0) for c in level_counters),
                    min_step=level_counters[2].get("min_step", 0.0))


def controlled_integrate(
    model: Model,
    options: StepperOptions,
    sink: Sink,
    progress: Progress | None = None,
    restart: Callable[[], None] | None = None,
    compiled: bool = True,
) -> dict[str, float]:
    """Integrate to ``options.accuracy`` (rad): pilots, then Romberg triple(s); returns counters
    with ``estimated_error``, ``dt_used``, ``accuracy`` and steps (pilots included)."""
    accuracy = float(options.accuracy)
    dt, measured = choose_step(model, options, accuracy, first_guess(model, options, options.dt_given), compiled)
    steps = measured["pilot_steps"]
    factor = romberg_factor(model)
    kernel_share = options.tolerance if model.creep else 0.0
    amplitude = 0.0
    for attempt in range(RETRIES + 1):
        _check_budget(options, accuracy, dt, measured)
        counters: dict = {}
        worst, first_bad, projected = 0.0, None, 0.0
        base = replace(options, dt=dt, extrapolate="none", accuracy=None)
        for (t, q, v), difference in romberg_chunks(model, base, counters, progress, compiled):
            # the memory kernel's error is common to the three runs, so not in their difference:
            # added as tolerance (its relative accuracy) times the amplitude so far
            amplitude = max(amplitude, float(np.max(np.abs(q))))
            row_estimate = factor * difference + kernel_share * amplitude
            worst = max(worst, float(np.max(row_estimate)))
            if first_bad is None and np.any(row_estimate > accuracy):
                first_bad = float(t[int(np.argmax(row_estimate > accuracy))])
            sink(t, q, v)
            t_now = float(t[-1])
            # abandon early when the error so far, grown linearly, would end far above the bound
            if restart is not None and attempt < RETRIES and t_now >= 2.0 * measured["span"] and t_now < options.t_end:
                projected = worst * options.t_end / t_now
                if worst > accuracy * min(1.0, ABANDON * t_now / options.t_end):
                    break
        else:
            projected = worst
        steps += counters.get("steps", 0.0)
        if worst <= accuracy and projected == worst:
            return {"steps": steps, "min_step": counters.get("min_step", 0.0), "estimated_error": worst,
                    "accuracy": accuracy, "dt_used": dt,
                    "pilot_steps": measured["pilot_steps"], "attempts": float(attempt + 1)}
        if attempt == RETRIES or restart is None:
            break
        restart()
        # the weakest order 2: a retry must not fall short again
        dt = dt * (TARGET * accuracy / max(projected, worst)) ** 0.5
    raise NumericalError(
        f"solve.accuracy = {accuracy:.3g} rad not reached: the estimated angle error exceeds it from t = "
        f"{first_bad:.6g} s (max {worst:.3g} rad at dt = {dt:.3g} s); ask for less accuracy or a shorter t_end"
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
    standard = model.momentary_stiffness_matrix().toarray() * np.outer(scale, scale)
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
