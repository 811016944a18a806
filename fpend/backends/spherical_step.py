"""RATTLE for spherical pendula (docs/MODEL.md §5, docs/NUMERICS.md "Pendula in space").

The state is each pendulum's unit direction u and its rate u' (:mod:`fpend.spherical`): no angle
enters the integration, so the pole theta = 0 (hanging straight down, the common state) is an
ordinary point. One step of size h, with J = m l^2 and f = -dV/du:

    w      = u0 + h u0' + h^2/(2J) f(u0)
    u1     = w - c u0                       c from |u1| = 1 (the root nearest 0 of a quadratic)
    y      = (u1 - u0)/h + h/(2J) f(u1)
    u1'    = y - (u1 . y) u1                the rate tangent to the sphere

This is RATTLE (Andersen 1983; Leimkuhler & Skeel 1994): second order, symmetric (so Richardson
extrapolation on nested grids removes the h^2 term), symplectic, and it conserves exactly the
angular momentum of a symmetry of the forces (L_z for pendula on a common pivot); the energy error
stays bounded, O(h^2), without drift. Every step is explicit: one force evaluation.

Dampers (forces g(u, u') linear in the rates) enter both halves as f does: g(u0, u0') in w
(explicit), g(u1, u1') in y, which makes the rate update implicit in u1'; it is solved by
fixed-point iteration (contraction h b h_arm^2/(2J) per step). With the first half explicit and
the second implicit the step is its own adjoint, so symmetric and second order still (no longer
symplectic: the dampers dissipate). Their absorbed work is the trapezoidal sum of b x'^2.
"""

from __future__ import annotations

import numpy as np

from ..errors import NumericalError
from ..spherical import SphericalSystem


FIXED_POINT_ITERATIONS = 60


class SphericalStepper:
    """State ``(t, u, u')`` of n spherical pendula; ``q``/``v`` are u and u' flattened (3n)."""

    def __init__(self, system: SphericalSystem) -> None:
        self.system = system
        self.t = 0.0
        self.u = np.array(system.initial_direction, dtype=float)
        self.du = np.array(system.initial_direction_rate, dtype=float)
        self.half_over_inertia = 0.5 / system.inertia[:, None]
        self._f = self._forces(self.u)
        self.absorbed = 0.0  # work absorbed so far by the dampers (fpend.energy)
        self._g, self._power = self._damping(self.u, self.du)

    def _forces(self, u: np.ndarray) -> np.ndarray:
        try:
            return self.system.forces(u)
        except ZeroDivisionError:
            raise NumericalError(f"two attachment points of a spring met at t = {self.t:.6g} s") from None

    def _damping(self, u: np.ndarray, du: np.ndarray) -> tuple[np.ndarray, float]:
        """Damper forces on u and the power they absorb, sum b x'^2 (zeros without dampers)."""
        dampers = self.system.dampers
        if dampers is None or not dampers.count:
            return np.zeros_like(u), 0.0
        try:
            force, rate = dampers.damping_forces(self.system.pivots, u, du)
        except ZeroDivisionError:
            raise NumericalError(f"two attachment points of a damper met at t = {self.t:.6g} s") from None
        return force, float(np.sum(dampers.stiffness * rate * rate))

    @property
    def q(self) -> np.ndarray:
        return self.u.ravel()

    @property
    def v(self) -> np.ndarray:
        return self.du.ravel()

    def step(self, h: float) -> None:
        u0 = self.u
        w = u0 + h * self.du + h * h * self.half_over_inertia * (self._f + self._g)
        # |w - c u0|^2 = 1 with |u0| = 1: c^2 - 2 c (w.u0) + |w|^2 - 1 = 0, root nearest 0
        wu = np.einsum("kc,kc->k", w, u0)
        excess = np.einsum("kc,kc->k", w, w) - 1.0
        discriminant = wu * wu - excess
        if np.any(discriminant < 0) or not np.all(np.isfinite(w)):
            raise NumericalError(f"the constraint |u| = 1 cannot be met at t = {self.t + h:.6g} s (try a smaller solve.dt)")
        root = np.sqrt(discriminant)
        c = excess / (wu + np.where(wu >= 0, root, -root))  # = wu - sqrt(...) without cancellation
        u1 = w - c[:, None] * u0
        u1 /= np.linalg.norm(u1, axis=1)[:, None]  # rounding only: |u1| = 1 holds to ~1e-16 already
        self.t += h
        f1 = self._forces(u1)
        y = (u1 - u0) / h + h * self.half_over_inertia * f1
        du1 = y - np.einsum("kc,kc->k", u1, y)[:, None] * u1
        g1, power = self._damping(u1, du1)
        if self.system.dampers is not None and self.system.dampers.count:
            for _ in range(FIXED_POINT_ITERATIONS):
                y = (u1 - u0) / h + h * self.half_over_inertia * (f1 + g1)
                new = y - np.einsum("kc,kc->k", u1, y)[:, None] * u1
                change = float(np.max(np.abs(new - du1)))
                du1 = new
                g1, power = self._damping(u1, du1)
                if change <= 1e-15 * (1.0 + float(np.max(np.abs(du1)))):
                    break
            else:
                raise NumericalError(f"the damper rate update did not converge at t = {self.t:.6g} s (try a smaller solve.dt)")
            self.absorbed += 0.5 * h * (self._power + power)
        self.du = du1
        self.u = u1
        self._f = f1
        self._g, self._power = g1, power
