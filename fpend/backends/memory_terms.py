"""Hereditary and creep element sets as impulse terms of the integrated equation of motion.

Over one step [t, t+h] an element set contributes the impulse ``-B^T int P dt`` to the momentum
balance. For memory elements that impulse is affine in the new elongation:
``int_t^{t+h} P dt = -(base + coef * x(t+h))``, with ``base`` fixed by the history and ``x(t)``.
:meth:`predict` returns (base, coef); :meth:`commit` advances the history once the step is
accepted. The history itself lives in :mod:`fpend.memory`.
"""

from __future__ import annotations

import numpy as np

from ..model import CreepGroup, ElementSet


class HereditaryTerm:
    """Generalized standard linear solid (docs/MODEL.md §2), ``P = -[ct x + sum_k c_k w_k]``.

    With ``H_k = int_0^t exp(-(t-s)/n_k) x(s) ds`` the arm variable is ``w_k = x - H_k/n_k``,
    so ``H_k' = x - H_k/n_k`` and the step impulse is exact for piecewise-linear x:
    ``int P dt = -ct h (x_old + x_new)/2 - sum_k c_k (H_k(t+h) - H_k(t))`` (the ct part is the
    trapezoidal rule, exact for linear x). Stable for n_k << h and n_k >> t_end alike.
    """

    def __init__(self, elements: ElementSet) -> None:
        self.elements = elements
        params = elements.params
        self.stiffness_long = params["stiffness_long"]
        self.term_stiffness = params["term_stiffness"]
        from ..memory import ExponentialHistory  # models with memory only: not on a memory-free run's start-up

        self.history = ExponentialHistory(1.0 / params["term_relaxation_time"], elements.count)
        self._pending: np.ndarray | None = None

    def predict(self, x_old: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
        base_h, w_new = self.history.predict(x_old, step)
        self._pending = base_h
        delta_base = ((base_h - self.history.state) * self.term_stiffness).sum(axis=1)
        base = 0.5 * step * self.stiffness_long * x_old + delta_base
        coef = 0.5 * step * self.stiffness_long + (self.term_stiffness * w_new).sum(axis=1)
        return base, coef

    def commit(self, x_new: np.ndarray, step: float) -> None:
        assert self._pending is not None
        self.history.commit(self._pending, x_new, step)

    def forces(self, x: np.ndarray) -> np.ndarray:
        """Current axial forces P from the stored history."""
        arms = x[:, None] - self.history.state / self.elements.params["term_relaxation_time"]
        return -(self.stiffness_long * x + (self.term_stiffness * arms).sum(axis=1))


class CreepTerm:
    """Fractional creep elements ``P = -(c0 x + ca D^alpha[x])`` of one order (docs/MODEL.md §2).

    Riemann-Liouville: ``D^alpha = d/dt I^(1-alpha)``, so ``int_t^{t+h} ca D^alpha x dt =
    ca (J(t+h) - J(t))`` with ``J = I^(1-alpha)[x]`` continuous even for x(0) != 0: the weakly
    singular start force is integrated exactly. Caputo applies the same operator to x - x(0).
    The c0 part is the trapezoidal rule.
    """

    def __init__(
        self,
        group: CreepGroup,
        initial_elongation: np.ndarray,
        *,
        history: str,
        delta: float,
        horizon: float,
        tolerance: float,
        compress: bool = True,
    ) -> None:
        self.group = group
        params = group.elements.params
        self.c0 = params["c0"]
        self.c_alpha = params["c_alpha"]
        caputo = group.derivative == "caputo"
        self.offset = np.array(initial_elongation if caputo else np.zeros_like(initial_elongation))
        from ..memory import FractionalIntegral  # creep models only

        self.integral = FractionalIntegral(
            group.alpha,
            group.elements.count,
            mode=history,
            delta=delta,
            horizon=horizon,
            tolerance=tolerance,
            compress=compress,
        )
        self._a_new = 0.0

    def predict(self, x_old: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
        base_j, a_new = self.integral.predict(x_old - self.offset, step)
        self._a_new = a_new
        # J(t+h) - J(t) = base_j - a_new*offset - J(t) + a_new*x_new
        memory = base_j - a_new * self.offset - self.integral.value
        base = 0.5 * step * self.c0 * x_old + self.c_alpha * memory
        coef = 0.5 * step * self.c0 + self.c_alpha * a_new
        return base, coef

    def commit(self, x_new: np.ndarray, step: float) -> None:
        self.integral.commit(x_new - self.offset)
