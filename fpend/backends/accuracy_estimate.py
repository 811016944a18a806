"""The error estimate of the accuracy controller's output (docs/NUMERICS.md, "Accuracy on request";
the scheme is docs/MODEL.md §3).

The output is the Richardson pair ``P = (4 q_{D/2} - q_D)/3``; the runs at 2D and 4D give the pairs
``P_2D`` and ``P_4D`` on every other and every fourth output, so that on the rows of the 4D run
there are two differences ``u_1 = P_2D - P`` and ``u_2 = P_4D - P_2D``. If the pair's error is
``a D^p1 + b D^p2`` with known exponents, they fix both terms, coordinate by coordinate:

    u_1 = A (2^p1 - 1) + B (2^p2 - 1),   u_2 = A 2^p1 (2^p1 - 1) + B 2^p2 (2^p2 - 1),

``A = a D^p1``, ``B = b D^p2``, and ``err(P) = A + B`` (:func:`two_term_error`). The exponents
(:func:`error_orders`) were measured on the shipped creep references as the pair's order against the
reference at D = output_dt / m, m = 1 .. 32: without creep the expansion is in even powers and the
single term p = 4 is kept (``err(P) = |u_1| / 15``); with creep ``p2 = 4`` and ``p1`` the smaller of
``3 - alpha`` (the memory quadrature) and ``r (2 - alpha)`` (the graded start of exponent r, whose
first step is ``T0 K^-r``; 2.5 with the default r). The estimate on every row of the 2D run is
``MARGIN * kappa * |u_1|`` where ``kappa`` is the ratio of the largest fitted error to the largest
``|u_1|`` over the rows of the 4D run so far, held between the pure-p2 value ``1/(2^p2 - 1)`` and
the asymptotic bound ``1/(2^p_low - 1)`` (:func:`leading_order`).
"""

from __future__ import annotations

import math

import numpy as np

from ..model import Model
from .step_plan import default_grading

MARGIN = 1.1  # safety factor on the fitted error with creep (measured: fitted / true error >= 0.97)
SMOOTH_MARGIN = 1.07  # ... on |u_1| / 15 without creep (measured ratios up to 1.065 of 1/15)
SMOOTH_ORDER = 4.0  # the pair's order without creep (even expansion of the trapezoidal scheme)


def leading_order(model: Model) -> float:
    """The smallest exponent p the pair's error can have as D -> 0 (docs/NUMERICS.md, "Accuracy on
    request"): 4 without creep; with creep the smallest over the groups of 3 - alpha (Caputo) and
    2 - alpha (Riemann-Liouville, whose singular start leaves an h^(2 - alpha) term on a grid that
    is not graded). The estimate's factor never exceeds the value of this order."""
    orders = [SMOOTH_ORDER]
    for group in model.creep:
        orders.append((3.0 if group.derivative == "caputo" else 2.0) - float(group.alpha))
    return min(orders)


def error_orders(model: Model, grading: float | None = None) -> tuple[float, float] | None:
    """(p1, p2) of the two-term error model of the pair with creep, None without (module
    docstring): p1 = min(3 - alpha, r (2 - alpha)) at the largest alpha, p2 = 4."""
    if not model.creep:
        return None
    alpha = max(float(group.alpha) for group in model.creep)
    r = grading if grading is not None else default_grading(model)
    return min(3.0 - alpha, r * (2.0 - alpha)), SMOOTH_ORDER


def two_term_error(first: np.ndarray, second: np.ndarray, orders: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The two terms (A, B) per entry from ``u_1 = first`` and ``u_2 = second`` (module
    docstring): the pair's error is ``A + B``, and at a step ``s D`` it is ``A s^p1 + B s^p2``."""
    g1, g2, c1, c2, det = two_term_constants(orders)
    return (first * g2 - second) * c2 / det, (second - first * g1) * c1 / det


def two_term_constants(orders: tuple[float, float]) -> tuple[float, float, float, float, float]:
    """``(2^p1, 2^p2, 2^p1 - 1, 2^p2 - 1, det)`` of :func:`two_term_error`."""
    p1, p2 = orders
    g1, g2 = 2.0**p1, 2.0**p2
    c1, c2 = g1 - 1.0, g2 - 1.0
    return g1, g2, c1, c2, c1 * c2 * (g2 - g1)


def fitted_rows(first: np.ndarray, second: np.ndarray, orders: tuple[float, float],
                terms: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per row (largest over the coordinates): the fitted error |A + B| and the share
    |A| / (|A| + |B|) of the first term in it; ``terms`` (A, B) when already formed by
    :func:`two_term_error` from the same differences."""
    a, b = two_term_error(first, second, orders) if terms is None else terms
    error = np.abs(a + b)
    where = np.argmax(error, axis=1)
    rows = np.arange(len(error))
    size_a, size_b = np.abs(a[rows, where]), np.abs(b[rows, where])
    share = size_a / np.where(size_a + size_b > 0.0, size_a + size_b, 1.0)
    return error[rows, where], share


def scaled_error(error: float, share: float, orders: tuple[float, float] | None, scale: float) -> float:
    """The error at a step ``scale`` times the current one: ``error (w s^p1 + (1 - w) s^p2)``."""
    if orders is None:
        return error * scale**SMOOTH_ORDER
    return error * (share * scale ** orders[0] + (1.0 - share) * scale ** orders[1])


def step_scale(error: float, wanted: float, share: float, orders: tuple[float, float] | None) -> float:
    """The s with ``scaled_error(error, share, orders, s) = wanted`` (bisection in log s)."""
    if error <= 0.0:
        return math.inf
    if wanted <= 0.0:
        return 1e-6
    low, high = math.log(1e-6), math.log(1e6)
    for _ in range(100):
        middle = 0.5 * (low + high)
        if scaled_error(error, share, orders, math.exp(middle)) > wanted:
            high = middle
        else:
            low = middle
    return math.exp(low)


class PairEstimate:
    """The running estimate of the pair's error over the rows seen so far (module docstring)."""

    def __init__(self, model: Model) -> None:
        self.orders = error_orders(model)
        low = leading_order(model)
        self.upper = 1.0 / (2.0**low - 1.0)
        self.lower = 1.0 / (2.0**SMOOTH_ORDER - 1.0)
        self.largest = 0.0  # largest |u_1| over the rows of the 2D run
        self.largest_quarter = 0.0  # ... over the rows of the 4D run
        self.largest_fitted = 0.0  # largest fitted error over the rows of the 4D run
        self.share = 1.0  # the first term's share in the fitted error at that row

    def add(self, first: np.ndarray, first_quarter: np.ndarray, fitted: np.ndarray, share: np.ndarray) -> None:
        """Rows of a chunk: |u_1| on the 2D rows, |u_1|, the fitted error and its first term's
        share on the 4D rows."""
        if len(first):
            self.largest = max(self.largest, float(np.max(first)))
        if len(first_quarter):
            self.largest_quarter = max(self.largest_quarter, float(np.max(first_quarter)))
            k = int(np.argmax(fitted))
            if fitted[k] > self.largest_fitted:
                self.largest_fitted, self.share = float(fitted[k]), float(share[k])

    def factor(self) -> float:
        """c in ``err(P) ~ c |u_1|``: MARGIN times kappa (module docstring)."""
        if self.orders is None:
            return SMOOTH_MARGIN * self.lower
        if self.largest_quarter <= 0.0:
            return MARGIN * self.upper  # nothing fitted yet: the asymptotic bound
        kappa = self.largest_fitted / self.largest_quarter
        return MARGIN * min(max(kappa, self.lower), self.upper)
