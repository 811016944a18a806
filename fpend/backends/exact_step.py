"""The integrated-step scheme with exact element geometry (docs/MODEL.md §5, docs/NUMERICS.md).

The scheme of :mod:`.timestep` with elongations ``x(q)`` and ``b(q) = dx/dq`` that vary with the
angles. Over ``[t, t+h]``, with ``v1 = 2 (q1 - q0)/h - v0``:

    M (v1 - v0) = h/2 [f(q0) + f(q1)] - b_avg^T c_d (x1 - x0) - sum_memory b_avg^T (base + coef x1)

``f`` holds gravity and springs, ``f = -dV/dq`` with the exact spring elongations (trapezoidal
rule, as in the small-angle scheme); dampers and memory elements give their step impulse
``int P dt`` exactly for a piecewise-linear elongation (the same :mod:`.memory_terms`) times the
mean ``b_avg = (b(q0) + b(q1))/2`` of the lever vectors, which keeps second order. With constant
``b`` (the small-angle model) this is the scheme of :class:`.timestep.TimeStepper` term by term.
Newton's method runs on the increment with the Jacobian ``2M/h + h/2 K_t(q1) + b1^T diag(c) b1 +
1/2 sum_e w_e d^2x_e/dq^2`` (symmetric: ``b_avg`` taken as ``b1`` in it, which only slows
convergence by O(h)).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la

from ..errors import NumericalError
from ..geometry import add_to_band, add_transposed
from ..model import Model
from .memory_terms import CreepTerm, HereditaryTerm
from .step_plan import compress_memory, kernel_delta

NEWTON_MAX_ITERATIONS = 40
NEWTON_TOLERANCE = 1e-13


def _geometry_failed(t: float) -> NumericalError:
    return NumericalError(f"two attachment points of an element met at t = {t:.6g} s (its direction is undefined)")


class ExactGeometryStepper:
    """State ``(t, q, v)`` and the memory terms of a model with ``geometry = "exact"``."""

    def __init__(self, model: Model, options, min_step: float) -> None:
        self.model = model
        self.options = options
        self.t = 0.0
        self.q = np.array(model.initial_angle, dtype=float)
        self.v = np.array(model.initial_velocity, dtype=float)
        self.inertia = model.inertia
        self.bandwidth = max(model.bandwidth(), 0)
        self.hereditary = HereditaryTerm(model.hereditary) if model.hereditary.count else None
        delta = kernel_delta(options, min_step)
        # the kernel chosen by the steppers' one cost rule (step_plan.compress_memory): a short run
        # does not pay a compressed fit that costs more than it saves
        self.creep = [
            CreepTerm(
                group,
                group.elements.geometry.elongation(self.q),
                history=options.history,
                delta=delta,
                horizon=options.t_end,
                tolerance=options.tolerance,
                compress=compress_memory(group.alpha, group.elements.count, options, delta),
            )
            for group in model.creep
        ]
        self._memory = ([(self.hereditary, model.hereditary)] if self.hereditary else []) + [
            (term, term.group.elements) for term in self.creep
        ]
        self.absorbed = 0.0  # work absorbed so far by dampers and memory elements (fpend.energy)
        self._f_old = self.conservative(self.q)
        from .timestep import _RecentStates

        self.recent = _RecentStates(self, getattr(options, "elements", False))  # [output] elements

    # ---- forces ------------------------------------------------------------------------------
    def conservative(self, q: np.ndarray, band: np.ndarray | None = None, factor: float = 0.0) -> np.ndarray:
        """f(q) = gravity + springs along the true line; with ``band``, adds ``factor K_t`` to it
        (K_t = -df/dq, upper banded storage)."""
        model = self.model
        if model.gravity_model == "exact":
            f = -model.gravity_moment * np.sin(q)
            kt_diag = model.gravity_moment * np.cos(q)
        else:
            f = -model.gravity_moment * q
            kt_diag = model.gravity_moment
        if band is not None:
            band[-1] += factor * kt_diag
        springs = model.springs
        if springs.count:
            geometry = springs.geometry
            x, pairs, (second, _, _) = geometry.evaluate(q)
            p = springs.params
            force = -p["stiffness"] * (x + p["cubic"] * x**3)
            f = f.copy()
            add_transposed(f, geometry.i, geometry.j, pairs, force, 1.0)
            if band is not None:
                slope = p["stiffness"] * (1.0 + 3.0 * p["cubic"] * x**2)
                add_to_band(band, geometry.i, geometry.j, pairs, second, slope, -force, factor)
        return f

    # ---- one step ----------------------------------------------------------------------------
    def step(self, h: float) -> None:
        q0, v0 = self.q, self.v
        try:
            self._step(h, q0, v0)
        except ZeroDivisionError:
            raise _geometry_failed(self.t + h) from None

    def _step(self, h: float, q0: np.ndarray, v0: np.ndarray) -> None:
        model = self.model
        sets = []  # (geometry, x0, b0 pairs, slope or None, prediction)
        if model.dampers.count:
            x0, pairs, _ = model.dampers.geometry.evaluate(q0)
            sets.append((model.dampers.geometry, x0, pairs, model.dampers.params["coefficient"], None))
        for term, elements in self._memory:
            x0, pairs, _ = elements.geometry.evaluate(q0)
            sets.append((elements.geometry, x0, pairs, None, term.predict(x0, h)))
        constant = 2.0 * self.inertia * v0 + 0.5 * h * self._f_old
        dq = h * v0
        scale = 1.0 + np.max(np.abs(q0))
        w = self.bandwidth
        for _ in range(NEWTON_MAX_ITERATIONS):
            q1 = q0 + dq
            band = np.zeros((w + 1, model.n))
            band[w] = 2.0 * self.inertia / h
            f1 = self.conservative(q1, band, 0.5 * h)
            residual = 2.0 * self.inertia / h * dq - 0.5 * h * f1 - constant
            work = 0.0
            for geometry, x0, pairs0, damper_slope, prediction in sets:
                x1, pairs1, (second, _, _) = geometry.evaluate(q1)
                if prediction is None:
                    slope = damper_slope
                    impulse = slope * (x1 - x0)  # -int P dt of P = -c x'
                else:
                    base, slope = prediction
                    impulse = base + slope * x1  # -int P dt
                add_transposed(residual, geometry.i, geometry.j, pairs0, impulse, 0.5)
                add_transposed(residual, geometry.i, geometry.j, pairs1, impulse, 0.5)
                add_to_band(band, geometry.i, geometry.j, pairs1, second, np.asarray(slope, dtype=float), impulse, 1.0)
                work += float((x1 - x0) @ impulse) / h  # -int P x' dt for x linear on the step
            correction = _solve_band(band, residual)
            dq = dq - correction
            if not np.all(np.isfinite(dq)):
                break
            if np.max(np.abs(correction)) <= NEWTON_TOLERANCE * scale:
                break
        else:
            raise NumericalError(
                f"Newton's method did not converge at t = {self.t + h:.6g} s (try a smaller solve.dt)"
            )
        if not np.all(np.isfinite(dq)):
            raise NumericalError(f"the solution diverged (non-finite angles) at t = {self.t + h:.6g} s")
        q1 = q0 + dq
        self.absorbed += work  # from the last iterate (its correction is below the tolerance)
        for term, elements in self._memory:
            term.commit(elements.geometry.elongation(q1), h)
        self.v = 2.0 * dq / h - v0
        self.q = q1
        self._f_old = self.conservative(q1)
        self.t += h
        self.recent.push(self.t)

    def element_columns(self) -> np.ndarray:
        """Elongations along the true lines, then tensions, in set order (as
        :meth:`.timestep.TimeStepper.element_columns`; damper rates ``b(q) v``)."""
        from ..element_output import spring_tension, thermo_tension

        model, q = self.model, self.q
        xs, fs = [], []
        if model.springs.count:
            x = model.springs.geometry.elongation(q)
            xs.append(x)
            fs.append(spring_tension(model, x))
        if model.dampers.count:
            geometry = model.dampers.geometry
            x, pairs, _ = geometry.evaluate(q)
            xs.append(x)
            fs.append(model.dampers.params["coefficient"] * (geometry.jacobian(pairs, dense=True) @ self.v))
        if self.hereditary is not None:
            x = model.hereditary.geometry.elongation(q)
            xs.append(x)
            fs.append(-self.hereditary.forces(x))
        for k, term in enumerate(self.creep):
            x = term.group.elements.geometry.elongation(q)
            xs.append(x)
            fs.append(term.c0 * x + term.c_alpha * self.recent.creep_rate(k, term))
        if model.thermo.count:
            x = model.thermo.elongation(q)
            xs.append(x)
            fs.append(thermo_tension(model, self.t, x))
        return np.concatenate(xs + fs) if xs else np.zeros(0)


def _solve_band(band: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve with the symmetric banded Jacobian: Cholesky, or banded LU where it is indefinite
    (swings past pi/2 with a large step)."""
    try:
        return la.solveh_banded(band, rhs, check_finite=False)
    except la.LinAlgError:
        w = band.shape[0] - 1
        full = np.zeros((2 * w + 1, band.shape[1]))
        full[: w + 1] = band
        for k in range(1, w + 1):  # the lower diagonals mirror the upper ones
            full[w + k, : band.shape[1] - k] = band[w - k, k:]
        return la.solve_banded((w, w), full, rhs, check_finite=False)
