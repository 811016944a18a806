"""Accuracy on request (`solve.accuracy`): the step chosen from measured errors, and the a-priori
error of a user's fixed dt (docs/NUMERICS.md, "Accuracy on request"; the scheme is docs/MODEL.md §3).

The output is the Richardson pair at D: ``P = (4 q_{D/2} - q_D)/3`` from runs at D and D/2 on
nested grids (what ``extrapolate = "richardson"`` gives at dt = D). Its error is estimated from one
more run at 2D, of which the D and D/2 runs are exact bisections (:func:`coarse_runs`): the coarse
pair ``P_c = (4 q_D - q_2D)/3`` and, if the pair's error is ``e D^p``, ``err(P) = |P_c - P| / (2^p - 1)``
(:func:`leading_order`: p = 4 for smooth models, 3 - alpha for Caputo creep, 2 - alpha for
Riemann-Liouville creep, the largest alpha of the model), times a margin. The 2D run hands on every
other output after the graded layer, so D may be any output_dt / m; it costs half a run at D:
3.5 units of t_end/D against 3 for the bare pair.

The step: the runs start at a first guess; at PILOT_FRACTION of the span the estimate so far,
carried to t_end by the growth seen between the two halves of that span, predicts the D whose
error is TARGET of the accuracy. If the running D is predicted to pass and not to be wastefully
small the runs go on (the pilot is the start of the production run); a near miss runs on and is
looked at again at twice the span; else the runs restart at the predicted D, at most PILOTS times.
A run whose estimate passes the accuracy is abandoned and repeated, the sink rewound, at most
RETRIES times; after that it fails (exit 3) naming the first time the estimate exceeded the
accuracy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np

from ..errors import NumericalError
from ..model import Model
from .timestep import Progress, Sink, StepperOptions, _take, extra_columns, run_chunks

DEFAULT_ACCURACY = 1e-6  # rad: what a run that sets neither dt nor accuracy is held to
PILOT_FRACTION = 0.2  # the step is predicted after this share of the span
PILOTS = 4  # the runs restart at a predicted step at most this many times
RETRIES = 2  # full runs repeated at most this many times after failing the bound
TARGET = 0.8  # aim the predicted error at this share of the accuracy
EXTEND = 4.0  # a pilot predicting at most this many times the accuracy runs on to twice its span ...
EXTEND_WORST = 0.7  # ... if its estimate so far is at most this share of the accuracy
ACCEPT = 0.9  # go on at the running D only if its predicted error is below this share of the accuracy
GROWTH_RANGE = (0.25, 2.0)  # exponent of t by which the pilot's estimate is carried to t_end
STEP_SLACK = 1.5  # go on at the running D unless the predicted D is larger by more than this
MARGIN = 1.2  # safety factor on |P_c - P| / (2^p - 1) (measured ratios up to 1.07 of 1/(2^p - 1))
FIRST_JUMP_ORDER = 4.0  # order assumed for the first prediction (too coarse a step costs least)
ORDER_RANGE = (1.0, 5.0)  # orders observed between pilots are clipped to [leading order, 5]
INACCURATE_SHARE = 1e-2  # a fixed dt is flagged when its estimate exceeds 1 % of the amplitude
RESOLUTION_LIMIT = 0.5  # ... or when omega_max dt exceeds this (fewer than ~13 steps per period)
MAX_STEPS = 5e7  # a production run needing more steps than this is refused (exit 3), not attempted
DEBUG = False
COST_UNITS = 3.5  # runs at D, D/2 and 2D: 1 + 2 + 1/2 runs at D


def memory_tolerance(tolerance: float, accuracy: float | None) -> float:
    """The memory-kernel (and exact back ends') tolerance under an accuracy request: at most
    accuracy/100, so that the kernel's share of the error (which the step-size estimate does not
    see) stays well below the step's."""
    return tolerance if accuracy is None else min(tolerance, 1e-2 * accuracy)


def leading_order(model: Model) -> float:
    """The exponent p of the leading error term of the Richardson pair (docs/NUMERICS.md,
    "Accuracy on request"): 4 without creep (the trapezoidal scheme's error expands in even
    powers); with creep the smallest over the groups of 3 - alpha (Caputo) and 2 - alpha
    (Riemann-Liouville: the singular start leaves an h^(2 - alpha) term), measured on the
    reference cases as the pair's observed order at dt = 0.025 / 2^k."""
    orders = [4.0]
    for group in model.creep:
        orders.append((3.0 if group.derivative == "caputo" else 2.0) - float(group.alpha))
    return min(orders)


def estimate_factor(model: Model) -> float:
    """c in ``err(P) <= c |P_c - P|``: MARGIN / (2^p - 1), p = :func:`leading_order`."""
    return MARGIN / (2.0 ** leading_order(model) - 1.0)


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


def pair_chunks(model: Model, options: StepperOptions, counters: dict, progress: Progress | None,
                compiled: bool = True, chunk_rows: int = 4096
                ) -> Iterator[tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray, np.ndarray]]:
    """Runs at 2D (= options.dt), D and D/2 on nested grids (every step of the 2D plan bisected, so
    the three grids are similar, graded layer included): yields ``((t, P, v_P), t_c, |P_c - P|)``
    per chunk, P the pair of D and D/2 on every output row, P_c that of 2D and D on the rows t_c.
    The 2D run outputs every other row after the graded layer (:func:`coarse_runs`).
    ``counters['steps']`` stays current, so an abandoned run is counted."""
    # the estimate is of the coordinates, not the energy or element columns after them
    extra = extra_columns(model, options)
    level_counters: list[dict] = [{}, {}, {}]
    sources = [run_chunks(model, run_options, level_counters[i], progress if i == 2 else None, chunk_rows, compiled)
               for i, run_options in enumerate(coarse_runs(options))]
    buffers: list[list] = [[], [], []]
    done = [False, False, False]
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

    while True:
        target = max(1, rows(1), rows(2))
        for which in (1, 2):
            while not done[which] and rows(which) < target:
                pull(which)
        count = min(rows(1), rows(2))
        if count == 0:
            break
        (t2, q2, v2), (t4, q4, v4) = (_take(buffers[k], count) for k in (1, 2))
        if np.any(np.abs(t2 - t4) > tolerance):
            raise RuntimeError("the runs of the accuracy controller are not on common output times")
        while not done[0] and last_time(0) < t4[-1] - tolerance:
            pull(0)
        coarse_count = 0  # the coarse rows up to this chunk's last time
        for chunk in buffers[0]:
            inside = int(np.searchsorted(chunk[0], t4[-1] + tolerance))
            coarse_count += inside
            if inside < len(chunk[0]):
                break
        pair = (4.0 * q4 - q2) / 3.0
        tc, difference = np.zeros(0), np.zeros(0)
        if coarse_count:
            tc, q1, _ = _take(buffers[0], coarse_count)
            where = np.minimum(np.searchsorted(t4, tc - tolerance), len(t4) - 1)
            if np.any(np.abs(t4[where] - tc) > tolerance):
                raise RuntimeError("the coarse run is not on the output times of the pair")
            width = q1.shape[1] - extra
            difference = np.max(np.abs((4.0 * q2[where, :width] - q1[:, :width]) / 3.0 - pair[where, :width]), axis=1)
        counters["steps"] = sum(c.get("steps", 0.0) for c in level_counters)
        yield (t4, pair, (4.0 * v4 - v2) / 3.0), tc, difference
    counters.update(steps=sum(c.get("steps", 0.0) for c in level_counters),
                    min_step=level_counters[2].get("min_step", 0.0))


def coarse_runs(options: StepperOptions) -> tuple[StepperOptions, StepperOptions, StepperOptions]:
    """The options of the runs at 2D (= options.dt), D and D/2: refinements 1, 2, 4 of one plan on
    a :class:`.grid.ThinnedOutputGrid` (every output up to the end of the graded layer, then every
    other one), the two finer runs also stopping at the skipped outputs. With 2D = 2 output_dt / m
    every D = output_dt / m is reachable, D = output_dt included."""
    return (replace(options, refine=1, thinned="coarse"), replace(options, refine=2, thinned="refined"),
            replace(options, refine=4, thinned="refined"))


def base_step(dt: float, output_dt: float) -> float:
    """The base step 2D the plan takes for dt: 2 output_dt / m, m = ceil(2 output_dt / dt)."""
    return effective_step(dt, 2.0 * output_dt)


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


def predicted_step(dt: float, error: float, accuracy: float, order: float, largest: float) -> float:
    """The step whose error is TARGET * accuracy if the error scales like dt^order (at most 8 dt
    and ``largest``)."""
    if error <= 0.0:
        return min(8.0 * dt, largest)
    return min(dt * (TARGET * accuracy / error) ** (1.0 / order), 8.0 * dt, largest)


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
    factor = estimate_factor(model)
    order_low = leading_order(model)
    kernel_share = options.tolerance if model.creep else 0.0
    span = min(options.t_end, max(PILOT_FRACTION * options.t_end, 2.0 * options.output_dt))
    # dt is the base step 2D of the three runs; D = dt/2 is the pair's coarse step (reported)
    largest = 2.0 * options.output_dt
    dt = base_step(2.0 * first_guess(model, options, options.dt_given), options.output_dt)
    steps = pilot_steps = 0.0
    pilots = retries = runs = 0
    probes: list[tuple[float, float]] = []  # (dt, predicted error at t_end) of each pilot
    while True:
        _check_budget(options, accuracy, 0.5 * dt)
        piloting = pilots < PILOTS
        counters: dict = {}
        held: list = []  # rows of the pilot span, handed on once the step is kept
        holding = True
        check_at = span
        times: list[np.ndarray] = []
        estimates: list[np.ndarray] = []
        worst, first_bad, amplitude, outcome = 0.0, None, 0.0, "done"
        seen = (0.0, 0.0)  # (t, worst) when the step was kept: the growth after it sets a retry's step
        base = replace(options, dt=dt, extrapolate="none", accuracy=None)
        extra = extra_columns(model, base)
        # chunks small enough that the pilot span ends near a chunk's end
        rows = max(16, math.ceil(span / options.output_dt / 4)) if piloting else 4096
        for (t, q, v), tc, difference in pair_chunks(model, base, counters, progress, compiled, rows):
            amplitude = max(amplitude, float(np.max(np.abs(q[:, : q.shape[1] - extra]))))
            # the memory kernel's error is common to the three runs, so not in their difference:
            # added as tolerance (its relative accuracy) times the amplitude so far
            row_estimate = factor * difference + kernel_share * amplitude
            if len(row_estimate):
                worst = max(worst, float(np.max(row_estimate)))
                if first_bad is None and np.any(row_estimate > accuracy):
                    first_bad = float(tc[int(np.argmax(row_estimate > accuracy))])
            t_now = float(t[-1])
            if holding:
                held.append((t, q, v))
            else:
                sink(t, q, v)
            if piloting:
                times.append(tc)
                estimates.append(row_estimate)
                if t_now < check_at - 1e-12 * options.t_end and t_now < options.t_end and worst <= accuracy:
                    continue
                if t_now < check_at - 1e-12 * options.t_end and t_now < options.t_end:
                    predicted = worst  # over the bound before the pilot span: the least it will be
                else:
                    predicted = predicted_error(np.concatenate(times), np.concatenate(estimates), t_now, options.t_end)
                first_check = check_at == span
                if first_check:
                    probes.append((dt, predicted))
                order = FIRST_JUMP_ORDER
                if len(probes) > 1 and probes[-2][1] > 0.0 and predicted > 0.0 and probes[-2][0] != dt:
                    observed = math.log(probes[-2][1] / predicted) / math.log(probes[-2][0] / dt)
                    order = min(max(observed, order_low, ORDER_RANGE[0]), ORDER_RANGE[1])
                proposal = base_step(predicted_step(dt, predicted, accuracy, order, largest), options.output_dt)
                if DEBUG:
                    print(f"check dt={dt:.4g} t={t_now:.3g} predicted={predicted:.3g} order={order:.2f} -> {proposal:.4g}")
                fits = predicted <= ACCEPT * accuracy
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
                    "accuracy": accuracy, "dt_used": 0.5 * dt, "pilot_steps": pilot_steps,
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
            projected = worst * (options.t_end / max(float(t_now), span)) ** min(growth, GROWTH_RANGE[1])
        dt = base_step(dt * (TARGET * accuracy / projected) ** (1.0 / order_low), options.output_dt)
        pilots = PILOTS  # no more pilots: the step is now set from a full run
    raise NumericalError(
        f"solve.accuracy = {accuracy:.3g} rad not reached: the estimated angle error exceeds it from t = "
        f"{first_bad:.6g} s (max {worst:.3g} rad at dt = {0.5 * dt:.3g} s); ask for less accuracy or a shorter t_end"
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
