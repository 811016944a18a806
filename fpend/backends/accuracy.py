"""Accuracy on request (`solve.accuracy`): the step chosen from measured errors, and the a-priori
error of a user's fixed dt (docs/NUMERICS.md, "Accuracy on request"; the scheme is docs/MODEL.md §3).

The output is the Richardson pair at D: ``P = (4 q_{D/2} - q_D)/3`` from runs at D and D/2 on
nested grids (what ``extrapolate = "richardson"`` gives at dt = D, up to the graded start). Its
error is estimated from two more runs, at 2D and 4D, of which the finer runs are exact bisections
(:mod:`.accuracy_levels`; the graded layer is cut anew on every level, so each is a graded layer of
its own step): the pairs ``P_2D``, ``P_4D`` and a two-term error model ``A D^p1 + B D^p2`` fitted
on the rows of the 4D run (:mod:`.accuracy_estimate`). The 4D run hands on every fourth output
after the graded layer, the 2D run every other, so D may be any output_dt / m; they cost 3/4 of a
run at D: 3.75 units of t_end/D against 3 for the bare pair. Without creep the estimate is the
single term |u_1|/15 and the 4D run, which only feeds the two-term fit, is not made: 3.5 units.

The step: a probe at the first guess B runs the four levels over the whole span. If its estimate
meets the accuracy it is the output. Else the error model, fitted on every row of the probe, predicts
the estimate at any step output_dt / M without extrapolating in time (:mod:`.accuracy_probe`). A
rung at B/2 on the probe's plan reuses three of the probe's four levels and runs one, and so on: a
ladder. From each rung that misses the accuracy the ladder climbs while the prediction reaches
beyond TRUST of the rung's step or, with creep, while the rung's coarsest level drifts in phase
by more than DRIFT over the span (until two rungs agree on the step), while climbing to it costs
less than one run that reuses nothing, or when the last rung at or above that step is itself
predicted to meet the accuracy; else that one run, at the M predicted to reach TARGET of the
accuracy, follows. That run, checked every 1/CHECKS of the span, if its estimate passes the
accuracy, is abandoned and repeated, the sink rewound, at most RETRIES times; after that it fails
(exit 3) naming the first time the estimate exceeded the accuracy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import NumericalError
from ..model import Model
from .accuracy_estimate import (  # noqa: F401  (leading_order, error_orders re-exported)
    PairEstimate,
    error_orders,
    leading_order,
    step_scale,
)
from .accuracy_levels import (  # noqa: F401  (re-exported)
    KEEP_FIRST_ROWS,
    LEVELS,
    coarse_runs,
    cost_units,
    needed_levels,
    pair_chunks,
)
from .accuracy_probe import ProbeModel, choose_route, dyadic_refinement
from .timestep import (
    Chunk,
    Progress,
    Sink,
    StepperOptions,
    default_layer_end,
    extra_columns,
)

DEFAULT_ACCURACY = 1e-6  # rad: what a run that sets neither dt nor accuracy is held to
RETRIES = 2  # production runs repeated at most this many times after failing the bound
TARGET = 0.85  # aim the predicted error at this share of the accuracy
INACCURATE_SHARE = 1e-2  # a fixed dt is flagged when its estimate exceeds 1 % of the amplitude
RESOLUTION_LIMIT = 0.5  # ... or when omega_max dt exceeds this (fewer than ~13 steps per period)
ERROR_FLOOR = 4e-11  # rad: an error the differences do not see, past FLOOR_STEPS steps of the run at D/2
FLOOR_STEPS = 1e5  # (measured 1e-11 .. 4e-11 rad on creep and hereditary references; grows up to it)
MAX_STEPS = 5e7  # a production run needing more steps than this is refused (exit 3), not attempted
TRUST = 8.0  # a rung's error model is trusted for steps down to D_k / TRUST; beyond, the ladder climbs ...
AGREE = 0.05  # ... until two rungs in a row predict the same step to within this share
RUNGS = 10  # ... at most this many times (a factor 1024 in step); then the prediction is taken as it is
DRIFT = 1.0  # rad: ... and while its coarsest level's phase drifts by more over the span (coarse_drift)
CHECKS = 16  # the final run's estimate is checked at least this many times over the span


def memory_tolerance(tolerance: float, accuracy: float | None) -> float:
    """The memory-kernel (and exact back ends') tolerance under an accuracy request: at most
    accuracy/100, so that the kernel's share of the error (which the step-size estimate does not
    see) stays well below the step's."""
    return tolerance if accuracy is None else min(tolerance, 1e-2 * accuracy)


def first_guess(model: Model, options: StepperOptions, dt_given: bool, omega: float | None = None) -> float:
    """The first D: a given dt, else one radian of the fastest elastic mode (at most output_dt);
    ``omega`` that mode's frequency when known (else computed)."""
    if dt_given:
        return min(options.dt, options.output_dt)
    if omega is None:
        omega = a_priori_error(model, options.dt, options.t_end)["omega_max"]
    return min(options.output_dt, 1.0 / omega) if omega > 0 else options.output_dt


def coarse_drift(model: Model, omega: float, step: float, t_end: float) -> float:
    """With creep, the plain scheme's phase drift ``omega^3 (4D)^2 t_end / 12`` (rad) of the fastest
    mode over the span on the coarsest level 4D of a run at D, the level the two-term fit leans on
    (docs/NUMERICS.md, "Accuracy on request": beyond DRIFT the fit is not trusted to extrapolate);
    0 without creep, whose single-term estimate does not use that level."""
    if not model.creep or omega <= 0.0:
        return 0.0
    return omega**3 * (4.0 * step) ** 2 * t_end / 12.0


def steps_per_output(dt: float, output_dt: float) -> int:
    """m = ceil(output_dt / dt): the plan's step for dt is output_dt / m."""
    return max(1, math.ceil(output_dt / dt * (1 - 1e-10)))


def _check_budget(units: float, options: StepperOptions, accuracy: float, dt: float, seen: str = "") -> None:
    """Refuse (exit 3) a step whose production runs (``units`` of t_end / dt, :func:`cost_units`)
    would exceed MAX_STEPS."""
    if units * options.t_end / dt <= MAX_STEPS:
        return
    raise NumericalError(
        f"solve.accuracy = {accuracy:.3g} rad cannot be met within {MAX_STEPS:.0e} steps{seen}, which predicts"
        f" dt = {dt:.3g} s; ask for less accuracy or a shorter t_end")


def error_floor(t_end: float, step: float) -> float:
    """The error floor added to the estimate (docs/NUMERICS.md, "Accuracy on request", limits):
    ERROR_FLOOR, reached linearly in the steps of the run at D/2 up to FLOOR_STEPS of them."""
    return ERROR_FLOOR * min(1.0, 2.0 * t_end / step / FLOOR_STEPS)


@dataclass
class Attempt:
    """What one run of the four levels found: the estimate over its rows (``worst``, the largest,
    non-finite rows counted as infinite), where it first passed the accuracy, and how it ended."""

    estimate: PairEstimate
    step: float  # D
    worst: float = 0.0
    kernel: float = 0.0  # the memory kernel's share of the estimate
    floor: float = 0.0
    first_bad: float | None = None
    t_last: float = 0.0
    outcome: str = "done"  # or "abandoned"
    steps: float = 0.0
    min_step: float = 0.0
    units: float = 3.75  # steps of a run of its levels in units of t_end / D (cost_units)
    held: list[Chunk] = field(default_factory=list)  # output rows not yet handed to the sink
    probe: ProbeModel | None = None

    def projected(self, growth: Callable[[float], float] | None) -> float:
        """The estimate so far with its step part carried to t_end by ``growth`` (the factor the
        last rung's largest difference grew by after ``t_last``); the memory kernel's share and
        the error floor do not grow."""
        if growth is None or not math.isfinite(self.worst):
            return self.worst
        fixed = self.kernel + self.floor
        return max(self.worst - fixed, 0.0) * growth(self.t_last) + fixed


def run_levels(model: Model, options: StepperOptions, step: int, probe_m: int, progress: Progress | None,
               compiled: bool, sink: Sink | None, abandon: bool, recorded: dict[int, list[Chunk]],
               rung: bool, reuse: bool = True, chunk_rows: int = 4096) -> Attempt:
    """One run of the four levels at D = output_dt / step (``sink`` None: the rows are held). At
    D = B / 2^j (B = output_dt / probe_m) the levels are those of refinement 2^j (1, 2, 4, 8) of
    the probe's plan, and those in ``recorded`` are handed on instead of run again (``reuse``
    False: run again, on the same plan); at any other D the plan is that of D itself. A rung of
    the ladder (``rung``) also fits the error model on every row (:class:`.accuracy_probe.ProbeModel`)
    and leaves its three finer levels in ``recorded`` for the next rung. An ``abandon``-able run
    stops once its estimate passes the accuracy, checked every ``chunk_rows`` output rows."""
    accuracy = float(options.accuracy)
    output_dt, t_end = options.output_dt, options.t_end
    first = dyadic_refinement(step, probe_m)
    if first is not None:  # the probe's plan, base step 4B
        base_dt = 4.0 * output_dt / probe_m
    else:
        base_dt, first = 4.0 * output_dt / step, 1
        recorded = {}
    levels = needed_levels(model, first)
    following = needed_levels(model, 2 * first)[:-1]  # the levels of the next rung this run computes
    replay = {r: recorded[r] for r in levels if r in recorded} if reuse else {}
    record = {r: [] for r in following if r not in replay} if rung else None
    attempt = Attempt(PairEstimate(model), output_dt / step, units=cost_units(model))
    attempt.floor = error_floor(t_end, attempt.step)
    attempt.probe = ProbeModel(attempt.estimate, t_end) if rung else None
    kernel_share = options.tolerance if model.creep else 0.0
    base = replace(options, dt=base_dt, extrapolate="none", accuracy=None)
    extra = extra_columns(model, base)
    counters: dict = {}
    amplitude = 0.0
    for (t, q, v), tc, difference, first_quarter, fitted, share, terms, t_terms in pair_chunks(
            model, base, counters, progress, compiled, chunk_rows=chunk_rows, first_refine=first,
            replay=replay or None, record=record, coarsest=bool(model.creep)):
        coordinates = q[:, : q.shape[1] - extra]
        # the largest |angle| of the chunk (NaN when any is, as np.max propagates it)
        chunk_amplitude = float(np.max(np.abs(coordinates))) if coordinates.size else 0.0
        amplitude = max(amplitude, chunk_amplitude)
        estimate = attempt.estimate
        estimate.add(difference, first_quarter, fitted, share)
        factor = estimate.factor()
        # the memory kernel's error is common to the four runs, so not in their differences:
        # added as tolerance (its relative accuracy) times the amplitude so far
        attempt.kernel = kernel_share * amplitude
        attempt.worst = factor * estimate.largest + attempt.kernel + attempt.floor
        largest_difference = float(np.max(difference)) if len(difference) else 0.0  # (NaN when any is)
        blown = not (math.isfinite(chunk_amplitude) and math.isfinite(largest_difference))
        if blown or not math.isfinite(attempt.worst):
            attempt.worst = math.inf
        # a row's estimate grows with its difference (factor >= 0): the largest row's passes first
        if attempt.first_bad is None and len(tc) and (
                blown or factor * largest_difference + attempt.kernel + attempt.floor > accuracy):
            row_estimate = factor * difference + attempt.kernel + attempt.floor
            bad = ~(row_estimate <= accuracy)
            attempt.first_bad = float(tc[int(np.argmax(bad))]) if np.any(bad) else float(t[0])
        if attempt.probe is not None:
            attempt.probe.add(tc, difference, terms, t_terms)
        if sink is None:
            attempt.held.append((t, q, v))
        else:
            sink(t, q, v)
        attempt.t_last = float(t[-1])
        # abandon as soon as the bound is certainly missed
        if abandon and attempt.t_last < t_end and attempt.worst > accuracy:
            attempt.outcome = "abandoned"
            break
    if record is not None:  # the next rung reuses this one's finer levels (all but the coarsest)
        kept = {**{r: replay[r] for r in following if r in replay}, **record}
        recorded.clear()
        recorded.update(kept)
    attempt.steps = counters.get("steps", 0.0)
    attempt.min_step = counters.get("min_step", 0.0)
    return attempt


def next_route(rung: Attempt, rung_m: int, options: StepperOptions, accuracy: float, climbs: int,
               previous: int | None = None, drift: float = 0.0) -> tuple[int, bool]:
    """From a rung at D_k = output_dt / rung_m that missed the accuracy: (M, climb). Its error
    model predicts the estimate at D = output_dt / M, memory kernel and error floor included, and M
    is the smallest predicted to reach TARGET of the accuracy. Beyond TRUST in step from D_k, or
    when the phase ``drift`` of the rung's coarsest level (:func:`coarse_drift`) exceeds DRIFT
    (either unless the rung before, ``previous``, predicted the same M to within AGREE), or when the climb
    to a dyadic refinement at or below D costs less than one run at D
    (:func:`.accuracy_probe.choose_route`), or when the last rung of the ladder at or above D
    (:func:`coarser_rung`, D_k / 2^j) is itself predicted to meet the accuracy (a rung is held and
    checked whole, so it needs no TARGET margin: missing costs that rung, not a repeat; and the
    climb to it, 2^j - 1 levels, costs less than the run at M), the ladder climbs one rung and
    decides again on that rung's own model; else one run at M follows.
    After RUNGS climbs the prediction is taken as it is. Refused (exit 3) beyond the step budget."""
    output_dt, t_end = options.output_dt, options.t_end
    largest_m = max(rung_m + 1, int(MAX_STEPS * output_dt / (rung.units * t_end)))
    if not math.isfinite(rung.worst) or rung.probe is None:
        if climbs >= RUNGS:
            raise NumericalError(f"solve.accuracy = {accuracy:.3g} rad not reached: the estimated angle error is not"
                                 f" finite down to dt = {output_dt / rung_m:.3g} s")
        return 0, True  # nothing to fit: one rung finer (no predicted step)

    def predicted(m: int) -> float:
        return rung.probe.step_error(rung_m / m) + rung.kernel + error_floor(t_end, output_dt / m)

    m, rungs = choose_route(rung_m, lambda m: predicted(m) <= TARGET * accuracy, largest_m, rung.units)
    if predicted(m) > TARGET * accuracy:
        _check_budget(rung.units, options, accuracy, output_dt / (2 * largest_m), " (the error model finds none within it)")
    if not rungs and m > 2 * rung_m and predicted(coarser_rung(m, rung_m)) <= accuracy:
        # the last rung of the ladder before the step, held and checked whole, is itself predicted
        # to meet the bound (no TARGET margin): climbing to it costs less than one run at M
        rungs = 1
    agreed = previous is not None and abs(m - previous) <= AGREE * m
    untrusted = m > TRUST * rung_m or drift > DRIFT
    if (rungs or (untrusted and not agreed)) and climbs < RUNGS:
        return m, True
    return m, False


def coarser_rung(steps_per_output: int, rung_steps_per_output: int) -> int:
    """The dyadic refinement of the rung at D_k = output_dt / M_k at or above (coarser than or at)
    D = output_dt / M: M_k 2^j with 2^j <= M / M_k < 2^(j+1)."""
    return rung_steps_per_output << max(0, (steps_per_output // rung_steps_per_output).bit_length() - 1)


def controlled_integrate(
    model: Model,
    options: StepperOptions,
    sink: Sink,
    progress: Progress | None = None,
    restart: Callable[[], None] | None = None,
    compiled: bool = True,
) -> dict[str, float]:
    """Integrate to ``options.accuracy`` (rad); returns counters with ``estimated_error``,
    ``dt_used``, ``accuracy``, the steps of every run (rungs and repeats included),
    ``probe_steps`` (those of the rungs that missed the accuracy) and ``attempts`` (runs of the
    four levels)."""
    accuracy = float(options.accuracy)
    if options.layer_end is None:  # the same for every run and level: set up once, not per run
        options = replace(options, layer_end=default_layer_end(model, options.t_end))
    output_dt = options.output_dt
    omega = (a_priori_error(model, options.dt, options.t_end)["omega_max"]
             if model.creep or not options.dt_given else 0.0)  # the fastest elastic mode (rad/s)
    probe_m = steps_per_output(first_guess(model, options, options.dt_given, omega), output_dt)
    units = cost_units(model)
    recorded: dict[int, list[Chunk]] = {}
    steps = probe_steps = 0.0
    attempts = 0
    m, climb, climbs, predicted = probe_m, True, 0, None
    while climb:  # the ladder: the probe at B, then rungs at B/2, B/4, ... each running one level
        _check_budget(units, options, accuracy, output_dt / m)
        rung = run_levels(model, options, m, probe_m, progress, compiled, None, False, recorded, True)
        steps += rung.steps
        attempts += 1
        if rung.worst <= accuracy:  # the rung is the output
            for chunk in rung.held:
                sink(*chunk)
            return _counters(rung, steps, probe_steps, attempts, accuracy, output_dt / m)
        probe_steps += rung.steps
        rung.held = []
        drift = coarse_drift(model, omega, output_dt / m, options.t_end)
        rung_m = m
        predicted, climb = next_route(rung, m, options, accuracy, climbs, predicted, drift)
        climbs += climb
        m = 2 * m if climb else predicted
    retries = 0
    check_rows = max(16, math.ceil(options.t_end / output_dt / CHECKS))
    while True:
        _check_budget(units, options, accuracy, output_dt / m)
        # checked in chunks of 1/CHECKS of the span: the start layer, where an optimistic model
        # is often first found out, is then not paid for by a whole run
        attempt = run_levels(model, options, m, probe_m, progress, compiled, sink,
                             restart is not None and retries < RETRIES, recorded, False,
                             chunk_rows=min(4096, check_rows))
        steps += attempt.steps
        attempts += 1
        if attempt.outcome == "done" and attempt.worst <= accuracy:
            return _counters(attempt, steps, probe_steps, attempts, accuracy, output_dt / m)
        if retries == RETRIES or restart is None:
            break
        restart()
        retries += 1
        # the estimate so far carried to t_end as the last rung's model predicts the estimate at
        # this step to grow after that time, then the step that brings it to TARGET of the
        # accuracy by the error model
        growth = None
        if attempt.outcome == "abandoned" and rung.probe is not None:
            growth = rung.probe.predicted_growth(rung_m / m) or rung.probe.growth_after
        projected = attempt.projected(growth)
        scale = 0.25 if not math.isfinite(projected) else step_scale(
            max(projected - attempt.kernel - attempt.floor, 0.0),
            TARGET * accuracy - attempt.kernel - attempt.floor, attempt.estimate.share, attempt.estimate.orders)
        m = max(m + 1, steps_per_output(output_dt / m * min(1.0, scale), output_dt))
    first_bad = attempt.first_bad if attempt.first_bad is not None else attempt.t_last
    raise NumericalError(
        f"solve.accuracy = {accuracy:.3g} rad not reached: the estimated angle error exceeds it from t = "
        f"{first_bad:.6g} s (max {attempt.worst:.3g} rad at dt = {output_dt / m:.3g} s); ask for less accuracy or a"
        " shorter t_end"
    )


def _counters(attempt: Attempt, steps: float, probe_steps: float, attempts: int, accuracy: float,
              step: float) -> dict[str, float]:
    return {"steps": steps, "min_step": attempt.min_step, "estimated_error": attempt.worst, "accuracy": accuracy,
            "dt_used": step, "probe_steps": probe_steps, "attempts": float(attempts)}


# ---- fixed dt: a-priori estimate and warning --------------------------------------------------


def _estimate_eigenproblem(model: Model, inertia: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(omega^2, M-orthonormal shapes) of the elastic modes for an estimate: numpy's dense
    eigensolver for small models without nodes (no scipy.linalg to import at start-up), else
    :func:`.modal.elastic_eigenproblem`. ``inertia``: the model's, as a float array, when the
    caller has it."""
    if model.nodes or model.n > SMALL_EIGENPROBLEM:
        from .modal import elastic_eigenproblem

        return elastic_eigenproblem(model)
    if inertia is None:
        inertia = np.asarray(model.inertia, dtype=float)
    stiffness = model.momentary_stiffness_matrix(dense=True)
    key = (inertia.shape, inertia.tobytes(), stiffness.tobytes())
    if _last_eigenproblem[0] != key:
        scale = 1.0 / np.sqrt(inertia)
        standard = stiffness * (scale[:, None] * scale)  # (np.outer's products, without its wrapper)
        values, vectors = np.linalg.eigh(0.5 * (standard + standard.T))
        _last_eigenproblem[:] = [key, (values, scale[:, None] * vectors)]
    values, vectors = _last_eigenproblem[1]
    return values.copy(), vectors.copy()


# the last small eigenproblem solved, with its inputs' bytes (the inertia and the momentary
# stiffness): a sweep over a key that leaves them alone (alpha, c_alpha, dampers, initial state,
# dt, t_end) estimates every point from the same problem, solved once; a few kilobytes
_last_eigenproblem: list = [None, None]


SMALL_EIGENPROBLEM = 64  # pendula: the a-priori estimate takes numpy's dense eigensolver up to here


def a_priori_error(model: Model, dt: float, t_end: float) -> dict[str, float]:
    """The plain scheme's phase error ``omega^3 dt^2 t / 12`` times the amplitude, summed over the
    elastic modes (docs/NUMERICS.md, "Accuracy to expect"), and omega_max dt.

    (A sweep's worker estimates every point: the reductions are the arrays' own methods, the
    same ufunc reductions as numpy's functions without their dispatch, and the inertia, the
    largest rate and each mode's largest angle are formed once; every number is the one the
    functions give.)"""
    m = np.asarray(model.inertia, dtype=float)
    values, vectors = _estimate_eigenproblem(model, m)
    omega = np.sqrt(np.abs(values))  # unstable equilibria: |omega^2| is the growth rate squared
    q0 = np.asarray(model.initial_angle, dtype=float)
    v0 = np.asarray(model.initial_velocity, dtype=float)
    # modal amplitudes in the inertia inner product (vectors are M-orthonormal columns or plain)
    norms = np.sqrt(np.einsum("ik,i,ik->k", vectors, m, vectors))
    shapes = vectors / np.where(norms > 0, norms, 1.0)
    a = shapes.T @ (m * q0)
    b = shapes.T @ (m * v0)
    amplitude_modes = np.sqrt(a**2 + (b / np.where(omega > 0, omega, 1.0)) ** 2)
    shape_max = np.abs(shapes).max(axis=0)
    phase = omega**3 * dt**2 * t_end / 12.0
    reach = amplitude_modes * shape_max  # each mode's largest angle (formed once: the error and the amplitude)
    error = float((reach * np.minimum(phase, 2.0)).sum())
    amplitude = float(max(np.abs(q0).max() if q0.size else 0.0, reach.sum()))
    omega_max = float(omega.max()) if omega.size else 0.0
    return {"error": error, "amplitude": amplitude, "omega_max": omega_max,
            "resolution": float(omega_max * dt) if omega.size else 0.0}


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
