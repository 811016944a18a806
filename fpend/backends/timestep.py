"""Time-stepping back end: the equation of motion integrated over each step (docs/MODEL.md §3).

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

from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ..errors import NumericalError
from ..model import Model
from .excitation import Excitation
from .grid import expand_segments
from .linsolve import Factorization
from .memory_terms import HereditaryTerm
from .step_plan import (  # re-exported: the names this module has always offered
    CHUNK_BYTES,
    MAX_NODE_GRADING,
    NEWTON_MAX_ITERATIONS,
    NEWTON_TOLERANCE,
    Chunk,
    Progress,
    Sink,
    StepperOptions,
    compiled_applies,
    compress_memory,
    creep_terms,
    default_grading,
    default_layer_end,
    extra_columns,
    plan_segments,
    plan_steps,
)
from .propagator import propagator_applies, propagator_chunks
from .row_target import RowTarget

if TYPE_CHECKING:
    import scipy.sparse as sp  # imported by the stepper that builds sparse matrices: ~0.2 s of start-up

__all__ = [
    "CHUNK_BYTES",
    "MAX_NODE_GRADING",
    "NEWTON_MAX_ITERATIONS",
    "NEWTON_TOLERANCE",
    "Chunk",
    "Excitation",
    "Progress",
    "Sink",
    "StepperOptions",
    "TimeStepper",
    "compiled_applies",
    "compress_memory",
    "creep_terms",
    "default_grading",
    "default_layer_end",
    "extra_columns",
    "integrate",
    "plan_segments",
    "plan_steps",
    "python_chunks",
    "richardson_chunks",
    "run_chunks",
]


class TimeStepper:
    """Explicit stepper state ``(t, q, v)`` plus the memory terms; :meth:`step` advances by h."""

    def __init__(self, model: Model, options: StepperOptions, min_step: float) -> None:
        self.model = model
        self.options = options
        self.t = 0.0
        # angles then massless-node displacements (docs/MODEL.md §5): a node row has no inertia, so
        # its step equation is the force balance integrated over the step
        self.q = np.array(model.initial_coordinates, dtype=float)
        self.v = np.array(model.initial_rates, dtype=float)
        self.inertia = model.coordinate_inertia
        self.damping = model.damping_matrix()
        self._dense = all(group.dense for group in model.element_sets())
        self._dense_damping = self.damping.toarray() if self._dense else None
        self.bandwidth = max(model.bandwidth(), 0)
        self.hereditary = HereditaryTerm(model.hereditary) if model.hereditary.count else None
        self.creep = creep_terms(model, options, self.q, min_step)
        self._terms = ([(self.hereditary, model.hereditary)] if self.hereditary else []) + [
            (term, term.group.elements) for term in self.creep
        ]
        self.linear = model.is_linear
        self._f_old = model.conservative_moments(self.q)
        self._constant_tangent = self._tangent(self.q) if self.linear else None
        self._factor_cache: dict[float, Factorization] = {}
        self.absorbed = 0.0  # work absorbed so far by dampers and memory elements (fpend.energy)
        # [output] elements: the last three step ends (t, q, creep J) for backward-difference rates
        self.recent = _RecentStates(self, options.elements)
        # thermo elements and loads: time functions evaluated at both ends of every step
        self.excitation = Excitation(model, options.seed) if model.has_excitation else None
        self._varying = model.is_time_varying or model.is_random

    def _tangent(self, q: np.ndarray):
        """K_t = -df/dq: sparse, or dense for small systems (DENSE_LIMIT)."""
        if not self._dense:
            return self.model.conservative_tangent(q)
        model = self.model
        gravity = model.gravity_moment * np.cos(q[: model.n]) if model.gravity_model == "exact" else model.gravity_moment
        tangent = np.diag(np.concatenate((gravity, np.zeros(model.dof - model.n))))
        springs = model.springs
        if springs.count:
            p = springs.params
            slope = p["stiffness"] * (1.0 + 3.0 * p["cubic"] * springs.elongation(q) ** 2)
            tangent += springs.transposed @ (slope[:, None] * springs.elongation_matrix)
        return tangent

    def _factor(self, matrix):
        if self._dense:
            return _DenseFactorization(matrix)
        return Factorization(matrix, self.bandwidth)

    def _memory_matrix(self, coefs: list[np.ndarray]) -> sp.csr_matrix:
        import scipy.sparse as sp

        matrix = sp.csr_matrix((self.model.dof, self.model.dof))
        for (_, elements), coef in zip(self._terms, coefs, strict=True):
            matrix = matrix + elements.stiffness_matrix(coef)
        return matrix

    def _base_matrix(self, h: float, coefs: list[np.ndarray]) -> sp.csr_matrix:
        if self._dense:
            # small systems: dense arrays throughout (the graded start changes h every
            # step, and sparse assembly costs more than the whole dense solve)
            matrix = np.diag(2.0 * self.inertia / h) + self._dense_damping
            for (_, elements), coef in zip(self._terms, coefs, strict=True):
                matrix += elements.transposed @ (coef[:, None] * elements.elongation_matrix)
            return matrix
        import scipy.sparse as sp

        return (sp.diags(2.0 * self.inertia / h) + self.damping + self._memory_matrix(coefs)).tocsr()

    def step(self, h: float) -> None:
        """Advance (t, q, v) and every memory by one step of size h.

        Solved for the increment dq = q1 - q0 (forming q1 - q0 from q1 would lose eps |q| / h of
        the velocity per step): with the memory impulses ``B^T (base + coef B q1)``,
        ``(2M/h + C + sum B^T coef B) dq - h/2 [f(q0 + dq) - f(q0)] = 2 M v0 + h f(q0) - B^T (base + coef x0)``.
        """
        model = self.model
        q0, v0 = self.q, self.v
        memory_force = np.zeros(model.dof)
        coefs, predicted = [], []
        for term, elements in self._terms:
            x0 = elements.elongation(q0)
            base, coef = term.predict(x0, h)
            memory_force += elements.moments(base + coef * x0)
            coefs.append(coef)
            predicted.append((x0, base, coef))
        if self.excitation is not None:
            # time functions at the step's two ends: f(t0, q0) and f(t1, .) (trapezoidal rule)
            left, right = self.excitation.step(self.t, h)
            f_left = self._f_old + model.excitation_moments(q0, left)
            f_right_q0 = self._f_old + model.excitation_moments(q0, right)
            thermo_right = model.thermo_tangent(right) if model.thermo.count else None
        else:
            f_left = f_right_q0 = self._f_old
            thermo_right = right = None
        if self.linear:
            factor = None if self._varying else self._factor_cache.get(h)
            if factor is None:
                tangent = self._constant_tangent if thermo_right is None else self._constant_tangent + thermo_right
                factor = self._factor(self._base_matrix(h, coefs) + 0.5 * h * tangent)
                if not self._varying:
                    if len(self._factor_cache) > 8:
                        self._factor_cache.clear()
                    self._factor_cache[h] = factor
            # f(t1, q0 + dq) = f(t1, q0) - K(t1) dq exactly: one solve
            dq = factor.solve(2.0 * self.inertia * v0 + 0.5 * h * (f_left + f_right_q0) - memory_force)
        else:
            constant = 2.0 * self.inertia * v0 + 0.5 * h * f_left - memory_force
            dq = self._newton(h * v0, h, constant, self._base_matrix(h, coefs), right, thermo_right)
        if not np.all(np.isfinite(dq)):
            raise NumericalError(f"the solution diverged (non-finite angles) at t = {self.t + h:.6g} s")
        q1 = q0 + dq
        absorbed = float(dq @ (self.damping @ dq)) / h if self.damping.nnz else 0.0
        for (term, elements), (x0, base, coef) in zip(self._terms, predicted, strict=True):
            x1 = elements.elongation(q1)
            term.commit(x1, h)
            # the work the scheme's impulse -(base + coef x1) does along the step's elongation
            absorbed += float((x1 - x0) @ (base + coef * x1)) / h
        self.absorbed += absorbed
        self.v = 2.0 * dq / h - v0
        self.q = q1
        self._f_old = model.conservative_moments(q1)
        self.t += h
        self.recent.push(self.t)

    def element_columns(self) -> np.ndarray:
        """Elongations then tensions of every element instance at the current step end, in set
        order (:mod:`fpend.element_output`): springs and thermo from their laws, hereditary
        elements from the exact history, creep elements ``c0 x + ca J'`` and dampers ``b x'``
        with ``J = I^(1-alpha)[x]`` and node displacements differentiated backward over the last
        three step ends (second order; the pendula's rates are the scheme's)."""
        from ..element_output import spring_tension, thermo_tension

        model, q = self.model, self.q
        xs, fs = [], []
        if model.springs.count:
            x = model.springs.elongation(q)
            xs.append(x)
            fs.append(spring_tension(model, x))
        if model.dampers.count:
            xs.append(model.dampers.elongation(q))
            fs.append(model.dampers.params["coefficient"] * model.dampers.elongation(self.recent.rates()))
        if self.hereditary is not None:
            x = model.hereditary.elongation(q)
            xs.append(x)
            fs.append(-self.hereditary.forces(x))
        for k, term in enumerate(self.creep):
            x = term.group.elements.elongation(q)
            xs.append(x)
            fs.append(term.c0 * x + term.c_alpha * self.recent.creep_rate(k, term))
        if model.thermo.count:
            x = model.thermo.elongation(q[: model.n])
            xs.append(x)
            fs.append(thermo_tension(model, self.t, x))
        return np.concatenate(xs + fs) if xs else np.zeros(0)

    def _newton(
        self, guess: np.ndarray, h: float, constant: np.ndarray, base_matrix: sp.csr_matrix,
        values: np.ndarray | None = None, thermo_tangent: sp.csr_matrix | None = None,
    ) -> np.ndarray:
        """Newton's method on the increment: base dq - h/2 f(t1, q0 + dq) = constant."""
        model = self.model
        dq = guess
        scale = 1.0 + np.max(np.abs(self.q))
        jacobian_base = base_matrix if thermo_tangent is None else base_matrix + 0.5 * h * thermo_tangent
        for _ in range(NEWTON_MAX_ITERATIONS):
            trial = self.q + dq
            moments = model.conservative_moments(trial)
            if values is not None:
                moments = moments + model.excitation_moments(trial, values)
            residual = base_matrix @ dq - 0.5 * h * moments - constant
            jacobian = jacobian_base + 0.5 * h * self._tangent(trial)
            correction = self._factor(jacobian).solve(residual)
            dq = dq - correction
            if not np.all(np.isfinite(dq)):
                break
            if np.max(np.abs(correction)) <= NEWTON_TOLERANCE * scale:
                return dq
        raise NumericalError(
            f"Newton's method did not converge at t = {self.t + h:.6g} s (try a smaller solve.dt)"
        )

class _RecentStates:
    """The last three step ends (t, q, creep J values) of a stepper, kept for the backward
    differences of :meth:`TimeStepper.element_columns` (only with ``[output] elements``)."""

    def __init__(self, stepper, active: bool) -> None:
        self.stepper = stepper
        self.active = active
        self.times: list[float] = []
        self.states: list[np.ndarray] = []
        self.creep: list[list[np.ndarray]] = []
        if active:
            self.push(0.0)

    def push(self, t: float) -> None:
        if not self.active:
            return
        self.times = (self.times + [t])[-3:]
        self.states = (self.states + [self.stepper.q.copy()])[-3:]
        self.creep = (self.creep + [[term.integral.value.copy() for term in self.stepper.creep]])[-3:]

    def rates(self) -> np.ndarray:
        """Rates of the coordinates: the scheme's for the pendula, backward differences for the
        massless nodes (their rates are not state)."""
        from ..element_output import backward_rate

        n = self.stepper.model.n
        rate = np.array(self.stepper.v, dtype=float)
        if rate.size > n:
            if len(self.states) < 2:
                rate[n:] = np.nan  # a node's rate at t = 0+ follows from no state
            else:
                rate[n:] = backward_rate(self.times, [s[n:] for s in self.states])
        return rate

    def creep_rate(self, k: int, term) -> np.ndarray:
        """J' of creep group k (D^alpha of the elongation); at t = 0 NaN for Riemann-Liouville,
        whose force at 0+ is singular or set by a node's balance, 0 for Caputo."""
        from ..element_output import backward_rate

        if len(self.creep) < 2:
            value = np.zeros(term.group.elements.count)
            return value if term.group.derivative == "caputo" else np.full_like(value, np.nan)
        return backward_rate(self.times, [c[k] for c in self.creep])


class _DenseFactorization:
    """LU of a small dense step matrix (models of at most DENSE_LIMIT coordinates): LAPACK's getrf
    and getrs called directly, what scipy.linalg.lu_factor / lu_solve call, without their argument
    handling (for a 2 x 2 system that handling cost more than the solve, every step)."""

    def __init__(self, matrix: np.ndarray) -> None:
        from scipy.linalg import lapack

        self._getrs = lapack.dgetrs
        self._lu, self._pivots, info = lapack.dgetrf(np.array(matrix, dtype=float))
        if info < 0:
            raise ValueError(f"illegal value in argument {-info} of getrf")

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        solution, info = self._getrs(self._lu, self._pivots, rhs)
        if info != 0:
            raise ValueError(f"illegal value in argument {-info} of getrs")
        return solution

def python_chunks(
    model: Model, options: StepperOptions, counters: dict, progress: Progress | None, chunk_rows: int
) -> Iterator[Chunk]:
    """Output rows of the Python stepper (any model; the reference for the compiled loop)."""
    outputs, layer, min_step = plan_steps(model, options)
    if model.spherical is not None:
        from .spherical_step import SphericalStepper

        stepper = SphericalStepper(model.spherical)
    elif model.geometry == "exact":
        from .exact_step import ExactGeometryStepper

        stepper = ExactGeometryStepper(model, options, min_step=min_step)
    else:
        stepper = TimeStepper(model, options, min_step=min_step)
    table = None
    if options.elements:
        from ..element_output import element_table

        table = element_table(model)

    def state() -> np.ndarray:
        columns = [stepper.q]
        if options.energy:
            columns.append([stepper.absorbed])
        if table is not None:  # elongations then tensions, in config order
            values = stepper.element_columns()
            k = table.count
            columns += [values[:k][table.order], values[k:][table.order]]
        return np.concatenate(columns) if len(columns) > 1 else stepper.q.copy()

    rows: list[tuple[float, np.ndarray, np.ndarray]] = [(0.0, state(), stepper.v.copy())]
    steps = 0
    report_every = max(1, int(2e-2 * options.t_end / options.dt))
    for t_new, h, is_output in expand_segments(plan_segments(options, outputs, layer, model)):
        stepper.step(h)
        stepper.t = t_new  # exact breakpoints, no drift
        steps += 1
        if is_output:
            rows.append((t_new, state(), stepper.v.copy()))
            if len(rows) == chunk_rows:
                counters["steps"] = float(steps)  # kept current: an abandoned run's steps are still counted
                yield _stack(rows)
                rows = []
        if progress is not None and steps % report_every == 0:
            progress(t_new)
    if rows:
        yield _stack(rows)
    counters.update(steps=float(steps), min_step=float(min_step))

def _stack(rows: list[tuple[float, np.ndarray, np.ndarray]]) -> Chunk:
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows])

def run_chunks(
    model: Model, options: StepperOptions, counters: dict, progress: Progress | None = None,
    chunk_rows: int = 4096, compiled: bool = True, row_target: RowTarget | None = None,
) -> Iterator[Chunk]:
    """Output rows of one run at options.dt: the step as a matrix for small linear memory-free
    models (:mod:`.propagator`), else the compiled loop where it applies, else Python.

    Chunks hold at most ``chunk_rows`` rows and about 4 MiB per array, so memory stays flat
    however many rows a run writes. ``row_target`` (:mod:`.row_target`): where the compiled
    loop may write its rows in place (the other routes ignore it).
    """
    chunk_rows = max(16, min(chunk_rows, CHUNK_BYTES // (8 * max(model.n, 1))))
    if compiled and propagator_applies(model, options):  # small linear memory-free: no numba to load
        return propagator_chunks(model, options, counters, progress, chunk_rows)
    if compiled and compiled_applies(model, options):
        from .compiled import compiled_chunks

        return compiled_chunks(model, options, counters, progress, chunk_rows, row_target=row_target)
    return python_chunks(model, options, counters, progress, chunk_rows)

def richardson_chunks(
    model: Model, options: StepperOptions, counters: dict, progress: Progress | None = None,
    chunk_rows: int = 4096, compiled: bool = True,
) -> Iterator[tuple[Chunk, np.ndarray]]:
    """Richardson extrapolation of runs at dt and dt/2 on nested grids: ``(4 q_fine - q_coarse)/3``.

    The trapezoidal scheme is symmetric, so its error expands in even powers of h for smooth
    solutions and one extrapolation removes the h^2 term. Yields each combined chunk with the
    error estimate ``max |q_fine - q_coarse| / 3`` per row (the fine run's own error).
    """
    coarse_counters: dict = {}
    fine_counters: dict = {}
    coarse = run_chunks(model, replace(options, refine=options.refine), coarse_counters, None, chunk_rows, compiled)
    fine = run_chunks(model, replace(options, refine=2 * options.refine), fine_counters, progress, chunk_rows, compiled)
    buffers: list[list[Chunk]] = [[], []]
    sources = [coarse, fine]
    done = [False, False]

    def rows(which: int) -> int:
        return sum(len(c[0]) for c in buffers[which])

    while True:
        for which in (0, 1):
            while not done[which] and rows(which) < max(1, rows(1 - which)):
                try:
                    buffers[which].append(next(sources[which]))
                except StopIteration:
                    done[which] = True
        count = min(rows(0), rows(1))
        if count == 0:
            if all(done) or (done[0] and rows(0) == 0) or (done[1] and rows(1) == 0):
                break
            continue
        (tc, qc, vc), (tf, qf, vf) = (_take(buffers[k], count) for k in (0, 1))
        if np.any(np.abs(tc - tf) > 1e-9 * max(1.0, options.t_end)):
            raise RuntimeError("Richardson runs are not on common output times")
        q = (4.0 * qf - qc) / 3.0
        v = (4.0 * vf - vc) / 3.0
        yield (tf, q, v), np.max(np.abs(qf - qc), axis=1) / 3.0
    counters.update(
        steps=coarse_counters.get("steps", 0.0) + fine_counters.get("steps", 0.0),
        min_step=fine_counters.get("min_step", 0.0),
    )

def _take(buffer: list[Chunk], count: int) -> Chunk:
    """Pop the first ``count`` rows from a list of chunks."""
    parts: list[Chunk] = []
    need = count
    while need:
        t, q, v = buffer[0]
        if len(t) <= need:
            parts.append(buffer.pop(0))
            need -= len(t)
        else:
            parts.append((t[:need], q[:need], v[:need]))
            buffer[0] = (t[need:], q[need:], v[need:])
            need = 0
    if len(parts) == 1:  # rows of one chunk: its arrays (or views of them), read by the callers only
        return parts[0]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))  # type: ignore[return-value]

def integrate(
    model: Model,
    options: StepperOptions,
    sink: Sink,
    progress: Progress | None = None,
    chunk_rows: int = 4096,
    compiled: bool = True,
    restart: Callable[[], None] | None = None,
    row_target: RowTarget | None = None,
) -> dict[str, float]:
    """Step from 0 to t_end; hand the output samples to ``sink`` in chunks of rows.

    With ``options.accuracy`` the step is chosen by :func:`.accuracy.controlled_integrate`
    (``restart`` rewinds the sink when a production run has to be repeated).
    ``row_target``: where a plain run's rows may be written in place (:mod:`.row_target`; not
    with accuracy control or Richardson extrapolation, whose rows are repeated or combined).

    Returns counters (steps taken, smallest step; with Richardson extrapolation also the largest
    error estimate ``estimated_error``) for the run summary. Models with SOE (or no) memory and a
    narrow band run through the compiled loop of :mod:`.compiled`; the rest steps in Python.
    """
    if options.accuracy is not None:
        from .accuracy import controlled_integrate

        counters = controlled_integrate(model, options, sink, progress, restart, compiled)
        if progress is not None:
            progress(options.t_end)
        return counters
    counters: dict[str, float] = {}
    if options.extrapolate == "richardson":
        worst = 0.0
        for chunk, estimate in richardson_chunks(model, options, counters, progress, chunk_rows, compiled):
            worst = max(worst, float(np.max(estimate)))
            sink(*chunk)
        counters["estimated_error"] = worst
    else:
        for chunk in run_chunks(model, options, counters, progress, chunk_rows, compiled, row_target):
            sink(*chunk)
    if progress is not None:
        progress(options.t_end)
    return counters
