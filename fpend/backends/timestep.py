"""Time-stepping back end: the equation of motion integrated over each step (MODEL.md §3).

Over [t, t+h], with unknown ``q1`` and ``v1 = 2 (q1 - q0)/h - v0`` (trapezoidal rule for
``q' = v``, i.e. average acceleration):

    M (v1 - v0) = h/2 [f(q0) + f(q1)] - C (q1 - q0) - sum_sets B^T (base + coef * B q1)

``f`` holds gravity and springs (trapezoidal rule: second order, energy-conserving for linear
springs), the damper impulse ``-C (q1 - q0)`` is exact, and the memory impulses of hereditary and
creep elements come from :mod:`fpend.backends.memory_terms` (exact for piecewise-linear
elongations, the history computed once per step outside the Newton loop). Newton's method on
``q1`` uses the banded Jacobian ``2M/h + h/2 K_t(q1) + C + sum B^T diag(coef) B``; linear models
take one solve with a factorization reused while the step size repeats.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import NumericalError
from ..model import Model
from .grid import graded_layer, output_times, step_points
from .linsolve import Factorization
from .memory_terms import CreepTerm, HereditaryTerm

Sink = Callable[[np.ndarray, np.ndarray, np.ndarray], None]
Progress = Callable[[float], None]

NEWTON_MAX_ITERATIONS = 30
NEWTON_TOLERANCE = 1e-13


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


def default_grading(model: Model) -> float:
    """r = 1.25 * 2/(2 - alpha_max): strictly above the 2/(2 - alpha) that order 2 needs."""
    if not model.creep:
        return 1.0
    alpha = max(group.alpha for group in model.creep)
    return 1.25 * 2.0 / (2.0 - alpha)


def default_layer_end(model: Model, t_end: float) -> float:
    """T0: one radian of the fastest elastic motion (at least 1/ w of the creep-free frequency)."""
    if not model.creep:
        return 0.0
    stiffness = model.momentary_stiffness_matrix().diagonal()
    creep = sum(
        group.elements.stiffness_matrix(group.elements.params["c_alpha"]).diagonal() for group in model.creep
    )
    rate = float(np.max(np.sqrt((stiffness + creep) / model.inertia)))
    return min(t_end, 1.0 / max(rate, 1e-300)) if rate > 0 else min(t_end, 1.0)


class TimeStepper:
    """Explicit stepper state ``(t, q, v)`` plus the memory terms; :meth:`step` advances by h."""

    def __init__(self, model: Model, options: StepperOptions, min_step: float) -> None:
        self.model = model
        self.options = options
        self.t = 0.0
        self.q = np.array(model.initial_angle, dtype=float)
        self.v = np.array(model.initial_velocity, dtype=float)
        self.inertia = model.inertia
        self.damping = model.damping_matrix()
        self.bandwidth = max(model.bandwidth(), 0)
        self.hereditary = HereditaryTerm(model.hereditary) if model.hereditary.count else None
        self.creep = [
            CreepTerm(
                group,
                group.elements.elongation(self.q),
                history=options.history,
                delta=min_step,
                horizon=options.t_end,
                tolerance=options.tolerance,
            )
            for group in model.creep
        ]
        self._terms = ([(self.hereditary, model.hereditary)] if self.hereditary else []) + [
            (term, term.group.elements) for term in self.creep
        ]
        self.linear = model.is_linear
        self._f_old = model.conservative_moments(self.q)
        self._constant_tangent = model.conservative_tangent(self.q) if self.linear else None
        self._factor_cache: dict[float, Factorization] = {}

    def _memory_matrix(self, coefs: list[np.ndarray]) -> sp.csr_matrix:
        matrix = sp.csr_matrix((self.model.n, self.model.n))
        for (_, elements), coef in zip(self._terms, coefs):
            matrix = matrix + elements.stiffness_matrix(coef)
        return matrix

    def _base_matrix(self, h: float, coefs: list[np.ndarray]) -> sp.csr_matrix:
        return (sp.diags(2.0 * self.inertia / h) + self.damping + self._memory_matrix(coefs)).tocsr()

    def step(self, h: float) -> None:
        """Advance (t, q, v) and every memory by one step of size h."""
        model = self.model
        q0, v0 = self.q, self.v
        predictions = [term.predict(elements.elongation(q0), h) for term, elements in self._terms]
        memory_force = np.zeros(model.n)
        for (_, elements), (base, _) in zip(self._terms, predictions):
            memory_force += elements.moments(base)
        coefs = [coef for _, coef in predictions]
        # residual R(q1) = M(2(q1-q0)/h - 2 v0) - h/2 (f0 + f(q1)) + C (q1 - q0) + B^T(base + coef B q1)
        constant = (
            self.inertia * (2.0 * q0 / h + 2.0 * v0)
            + 0.5 * h * self._f_old
            + self.damping @ q0
            - memory_force
        )
        if self.linear:
            factor = self._factor_cache.get(h)
            if factor is None:
                matrix = self._base_matrix(h, coefs) + 0.5 * h * self._constant_tangent
                factor = Factorization(matrix, self.bandwidth)
                if len(self._factor_cache) > 8:
                    self._factor_cache.clear()
                self._factor_cache[h] = factor
            # f(q1) = -K q1 exactly, so the residual is linear: one solve
            q1 = factor.solve(constant)
        else:
            q1 = self._newton(q0 + h * v0, h, constant, self._base_matrix(h, coefs))
        if not np.all(np.isfinite(q1)):
            raise NumericalError(f"the solution diverged (non-finite angles) at t = {self.t + h:.6g} s")
        for (term, elements) in self._terms:
            term.commit(elements.elongation(q1), h)
        self.v = 2.0 * (q1 - q0) / h - v0
        self.q = q1
        self._f_old = model.conservative_moments(q1)
        self.t += h

    def _newton(self, guess: np.ndarray, h: float, constant: np.ndarray, base_matrix: sp.csr_matrix) -> np.ndarray:
        model = self.model
        q1 = guess
        scale = 1.0 + np.max(np.abs(guess))
        for _ in range(NEWTON_MAX_ITERATIONS):
            residual = base_matrix @ q1 - 0.5 * h * model.conservative_moments(q1) - constant
            jacobian = base_matrix + 0.5 * h * model.conservative_tangent(q1)
            correction = Factorization(jacobian, self.bandwidth).solve(residual)
            q1 = q1 - correction
            if not np.all(np.isfinite(q1)):
                break
            if np.max(np.abs(correction)) <= NEWTON_TOLERANCE * scale:
                return q1
        raise NumericalError(
            f"Newton's method did not converge at t = {self.t + h:.6g} s (try a smaller solve.dt)"
        )


def plan_steps(model: Model, options: StepperOptions):
    """The output times and the step sequence (with the graded layer when creep is present)."""
    outputs = output_times(options.t_end, options.output_dt)
    layer_end = options.layer_end if options.layer_end is not None else default_layer_end(model, options.t_end)
    grading = options.grading if options.grading is not None else default_grading(model)
    layer = graded_layer(layer_end, options.dt, grading) if (model.creep and layer_end > 0) else None
    min_step = options.dt
    if layer is not None:
        min_step = min(min_step, float(layer[1] - layer[0]))
    return outputs, layer, min_step


def integrate(
    model: Model,
    options: StepperOptions,
    sink: Sink,
    progress: Progress | None = None,
    chunk_rows: int = 4096,
    compiled: bool = True,
) -> dict[str, float]:
    """Step from 0 to t_end; hand the output samples to ``sink`` in chunks of rows.

    Returns counters (steps taken, smallest step) for the run summary. Linear models run through
    the compiled loop of :mod:`.kernel`; the rest (nonlinear Newton, full history) step here.
    """
    if compiled and compiled_applies(model, options):
        counters = integrate_compiled(model, options, sink, progress, chunk_rows)
        if counters is not None:
            return counters
    outputs, layer, min_step = plan_steps(model, options)
    stepper = TimeStepper(model, options, min_step=min_step)
    n = model.n
    times = np.empty(chunk_rows)
    angles = np.empty((chunk_rows, n))
    velocities = np.empty((chunk_rows, n))
    rows = 0

    def store(t: float) -> None:
        nonlocal rows
        times[rows], angles[rows], velocities[rows] = t, stepper.q, stepper.v
        rows += 1
        if rows == chunk_rows:
            flush()

    def flush() -> None:
        nonlocal rows
        if rows:
            sink(times[:rows].copy(), angles[:rows].copy(), velocities[:rows].copy())
            rows = 0

    store(0.0)
    steps = 0
    report_every = max(1, int(2e-2 * options.t_end / options.dt))
    for t_new, h, is_output in step_points(options.t_end, options.dt, outputs, layer):
        stepper.step(h)
        stepper.t = t_new  # exact breakpoints, no drift
        steps += 1
        if is_output:
            store(t_new)
        if progress is not None and steps % report_every == 0:
            progress(t_new)
    flush()
    if progress is not None:
        progress(options.t_end)
    return {"steps": float(steps), "min_step": float(min_step)}


# ---- compiled path for linear models --------------------------------------------------------


def _ghost_indices(n: int, links: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """(i, j) 0-based with the wall as ghost index n, so that x = arm (q[j] - q[i])."""
    i_idx, j_idx = [], []
    for i, j in links:
        if i == 0 or j == 0:
            i_idx.append(n)
            j_idx.append((j or i) - 1)
        else:
            i_idx.append(i - 1)
            j_idx.append(j - 1)
    return np.array(i_idx, dtype=np.int64), np.array(j_idx, dtype=np.int64)


def compiled_applies(model: Model, options: StepperOptions) -> bool:
    """The compiled loop serves models with SOE (or no) memory and a narrow band."""
    from .linsolve import BANDED_LIMIT

    return options.history == "soe" and model.bandwidth() <= BANDED_LIMIT


def integrate_compiled(
    model: Model,
    options: StepperOptions,
    sink: Sink,
    progress: Progress | None = None,
    chunk_rows: int = 4096,
    steps_per_call: int = 50_000,
) -> dict[str, float] | None:
    """:func:`integrate` for linear models through the numba kernel; None if it cannot apply
    (the step matrix is not positive definite), in which case nothing was handed to ``sink``."""
    from scipy.special import gamma as gamma_fn

    from . import kernel
    from .grid import step_segments
    from .linsolve import to_symmetric_banded

    outputs, layer, min_step = plan_steps(model, options)
    stepper = TimeStepper(model, options, min_step=min_step)  # builds the SOE kernels
    n = model.n
    w = max(model.bandwidth(), 0)
    springs = model.springs
    s_i, s_j = _ghost_indices(n, springs.links)
    s_arm = np.asarray(springs.arms, dtype=float)
    s_c = np.asarray(springs.params["stiffness"], dtype=float)
    s_eps = np.asarray(springs.params["cubic"], dtype=float)
    exact_gravity = model.gravity_model == "exact" and model.gravity != 0.0
    c_band = to_symmetric_banded(stepper.damping, w)
    creep = stepper.creep
    nodes = max((len(t.integral.kernel.rates) for t in creep), default=1)
    g_rates = np.zeros((max(len(creep), 1), nodes))
    g_weights = np.zeros_like(g_rates)
    c_i, c_j, c_arm, c_group, c_c0, c_ca, c_off = ([] for _ in range(7))
    for g, term in enumerate(creep):
        kern = term.integral.kernel
        g_rates[g, : len(kern.rates)] = kern.rates
        g_weights[g, : len(kern.weights)] = kern.weights
        elements = term.group.elements
        i_idx, j_idx = _ghost_indices(n, elements.links)
        c_i.append(i_idx), c_j.append(j_idx), c_arm.append(elements.arms)
        c_group.append(np.full(elements.count, g, dtype=np.int64))
        c_c0.append(term.c0), c_ca.append(term.c_alpha), c_off.append(term.offset)

    def cat(parts: list, dtype=float) -> np.ndarray:
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)

    c_i, c_j, c_group = cat(c_i, np.int64), cat(c_j, np.int64), cat(c_group, np.int64)
    c_arm, c_c0, c_ca, c_off = cat(c_arm), cat(c_c0), cat(c_ca), cat(c_off)
    g_alpha = np.array([t.group.alpha for t in creep], dtype=float)
    g_inv_gamma3 = np.array([1.0 / gamma_fn(3.0 - a) for a in g_alpha], dtype=float)
    c_state = np.zeros((len(c_i), nodes))
    c_value = np.zeros(len(c_i))
    c_pend_old, c_pend_new = np.zeros(len(c_i)), np.zeros(len(c_i))
    g_pwold, g_pwnew = np.zeros_like(g_rates), np.zeros_like(g_rates)
    hset = model.hereditary
    h_i, h_j = _ghost_indices(n, hset.links)
    terms = max(hset.params["term_stiffness"].shape[1], 1) if hset.count else 1
    h_term_c = np.zeros((hset.count, terms))
    h_term_rate = np.zeros((hset.count, terms))
    if hset.count and hset.params["term_stiffness"].shape[1]:
        h_term_c[:] = hset.params["term_stiffness"]
        h_term_rate[:] = 1.0 / hset.params["term_relaxation_time"]
    h_state = np.zeros((hset.count, terms))
    h_arm = np.asarray(hset.arms, dtype=float)
    h_long = np.asarray(hset.params["stiffness_long"], dtype=float)
    q = stepper.q.copy()
    v = stepper.v.copy()
    out_q = np.empty((chunk_rows, n))
    out_v = np.empty((chunk_rows, n))

    pending: list[tuple[float, float, int, bool]] = []
    handed: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    steps = 0

    def run(batch: list[tuple[float, float, int, bool]]) -> bool:
        nonlocal steps
        seg_t = np.array([b[0] for b in batch])
        seg_h = np.array([b[1] for b in batch])
        seg_count = np.array([b[2] for b in batch], dtype=np.int64)
        seg_output = np.array([b[3] for b in batch], dtype=np.bool_)
        code, where, rows = kernel.run_schedule(
            seg_h, seg_count, seg_output, q, v, model.inertia, model.gravity_moment, exact_gravity,
            s_i, s_j, s_arm, s_c, s_eps, c_band, w, NEWTON_TOLERANCE, NEWTON_MAX_ITERATIONS,
            c_i, c_j, c_arm, c_group, c_c0, c_ca, c_off, g_alpha, g_inv_gamma3, g_rates, g_weights,
            c_state, c_value, c_pend_old, c_pend_new, g_pwold, g_pwnew, h_i, h_j, h_arm, h_long, h_term_c, h_term_rate, h_state, out_q, out_v,
        )
        if code == kernel.ERR_NOT_FINITE:
            raise NumericalError(f"the solution diverged (non-finite angles) at t = {seg_t[where]:.6g} s")
        if code == kernel.ERR_NEWTON:
            raise NumericalError(
                f"Newton's method did not converge at t = {seg_t[where]:.6g} s (try a smaller solve.dt)"
            )
        if code == kernel.ERR_NOT_POSITIVE:
            return False
        steps += int(seg_count.sum())
        times = seg_t[seg_output]
        handed.append((times, out_q[:rows].copy(), out_v[:rows].copy()))
        return True

    first = (np.array([0.0]), q[None, :].copy(), v[None, :].copy())
    handed.append(first)
    batch_steps = batch_outputs = 0
    t_done = 0.0
    for segment in step_segments(options.t_end, options.dt, outputs, layer):
        pending.append(segment)
        batch_steps += segment[2]
        batch_outputs += segment[3]
        if batch_steps >= steps_per_call or batch_outputs >= chunk_rows:
            if not run(pending):
                return None
            t_done = pending[-1][0]
            pending, batch_steps, batch_outputs = [], 0, 0
            for chunk in handed:
                sink(*chunk)
            handed.clear()
            if progress is not None:
                progress(t_done)
    if pending and not run(pending):
        return None
    for chunk in handed:
        sink(*chunk)
    if progress is not None:
        progress(options.t_end)
    return {"steps": float(steps), "min_step": float(min_step)}
