"""The probe and the rungs of the accuracy controller: the error model fitted on every row of a
whole-span run, the estimate it predicts at any step, and the route to the step it predicts
(docs/NUMERICS.md, "Accuracy on request"; the scheme is docs/MODEL.md §3).

A rung's (the probe's) four levels at 4B, 2B, B, B/2 give on every row of the 4B level the two terms of the
pair's error, ``A`` and ``B`` per coordinate (:func:`.accuracy_estimate.two_term_error`). At a step
``s B`` the fitted error of a row is ``|A s^p1 + B s^p2|`` and its first difference
``u_1 = A (2^p1 - 1) s^p1 + B (2^p2 - 1) s^p2``; the estimate a run at ``s B`` would report is then
predicted from their largest values over the whole span, as :class:`.accuracy_estimate.PairEstimate`
forms it: no extrapolation in time. Only a few (A, B) per chunk are kept: those largest at one of
the scales of SCALES (every quarter octave from 1 down to 1/4096), so memory does not grow with the
rows and the largest value is exact at those scales.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .accuracy_estimate import MARGIN, SMOOTH_MARGIN, SMOOTH_ORDER, PairEstimate

SCALES = 2.0 ** (-np.arange(0.0, 12.001, 0.25))  # s = step / probe step at which the largest rows are kept
BINS = 64  # time bins of the span over which the fitted error's largest values are also kept per scale


class ProbeModel:
    """The error model of a whole-span probe at B (module docstring): the rows that are largest at
    some scale, and the largest ``|u_1|`` over the rows of the 2B and 4B levels."""

    def __init__(self, estimate: PairEstimate, t_end: float = 0.0) -> None:
        self.estimate = estimate
        self.orders = estimate.orders
        self.t_end = t_end
        self.terms_a = np.zeros(0)
        self.terms_b = np.zeros(0)
        # per scale and time bin: the largest fitted error and |u_1| of the rows in the bin
        self.bin_fitted = np.zeros((len(SCALES), BINS))
        self.bin_first = np.zeros((len(SCALES), BINS))
        self.profile_t: list[np.ndarray] = []  # rows of the 2B level and their |u_1|: the growth in time
        self.profile_u: list[np.ndarray] = []
        self._powers: tuple[np.ndarray, np.ndarray] | None = None

    def add(self, t_half: np.ndarray, first: np.ndarray, terms: tuple[np.ndarray, np.ndarray] | None,
            t_terms: np.ndarray | None = None) -> None:
        """A chunk: |u_1| on the 2B rows, the signed terms (A, B) per coordinate on the 4B rows
        at times ``t_terms``."""
        if len(first):
            self.profile_t.append(np.asarray(t_half, dtype=float))
            self.profile_u.append(np.asarray(first, dtype=float))
        if self.orders is None or terms is None or not np.size(terms[0]):
            return
        if t_terms is not None and len(t_terms) and self.t_end > 0.0:
            self._add_bins(np.asarray(terms[0]), np.asarray(terms[1]), np.asarray(t_terms, dtype=float))
        a = np.concatenate([self.terms_a, np.ravel(terms[0])])
        b = np.concatenate([self.terms_b, np.ravel(terms[1])])
        keep: set[int] = set()
        if len(a) * len(SCALES) <= 1 << 22:
            p1, p2 = self.orders
            s1, s2 = SCALES**p1, SCALES**p2  # (as _fitted and _first form them for all scales at once)
            for term_a, term_b in ((a, b), (a * (2.0**p1 - 1.0), b * (2.0**p2 - 1.0))):
                values = np.multiply.outer(s1, term_a)
                values += np.multiply.outer(s2, term_b)
                np.abs(values, out=values)
                keep.update(np.argmax(values, axis=1).tolist())
        else:
            for s in SCALES:  # large chunks: one scale at a time
                keep.add(int(np.argmax(self._fitted(a, b, s))))
                keep.add(int(np.argmax(self._first(a, b, s))))
        index = np.array(sorted(keep), dtype=int)
        self.terms_a, self.terms_b = a[index], b[index]

    def _add_bins(self, a: np.ndarray, b: np.ndarray, t: np.ndarray) -> None:
        """The largest fitted error and |u_1| over coordinates and the rows of each time bin, at
        every scale at once: the rows are in time order, so each bin's rows are one run of them
        (a maximum, exact in any order; the same numbers as one scale at a time)."""
        where = np.minimum((t / self.t_end * BINS).astype(int), BINS - 1)
        starts = np.flatnonzero(np.concatenate(([True], where[1:] != where[:-1])))
        if np.any(np.diff(where) < 0):  # rows out of time order: bin by bin
            for k, s in enumerate(SCALES):
                np.maximum.at(self.bin_fitted[k], where, np.max(self._fitted(a, b, s), axis=1))
                np.maximum.at(self.bin_first[k], where, np.max(self._first(a, b, s), axis=1))
            return
        bins = where[starts]
        p1, p2 = self.orders
        s1, s2 = self._scalar_powers()
        # |u_1| is formed as (A (2^p1 - 1)) s^p1 + (B (2^p2 - 1)) s^p2, as _first forms it
        terms = ((a, b, self.bin_fitted), (a * (2.0**p1 - 1.0), b * (2.0**p2 - 1.0), self.bin_first))
        for term_a, term_b, table in terms:
            # (scales, rows) per coordinate, the largest over the coordinates kept in place
            largest = None
            for column_a, column_b in zip(term_a.T, term_b.T, strict=True):
                values = np.multiply.outer(s1, column_a)
                values += np.multiply.outer(s2, column_b)
                np.abs(values, out=values)
                largest = values if largest is None else np.maximum(largest, values, out=largest)
            binned = np.maximum.reduceat(largest, starts, axis=1)
            table[:, bins] = np.maximum(table[:, bins], binned)

    def _scalar_powers(self) -> tuple[np.ndarray, np.ndarray]:
        """``s^p1`` and ``s^p2`` at each of SCALES, formed as :meth:`_first` and :meth:`_fitted`
        form them for one scale (once per model)."""
        if self._powers is None:
            p1, p2 = self.orders
            self._powers = np.array([s**p1 for s in SCALES]), np.array([s**p2 for s in SCALES])
        return self._powers

    def predicted_growth(self, scale: float) -> Callable[[float], float] | None:
        """How much the estimate this model predicts for a run at ``scale`` times its step grows
        from the rows up to a time to the whole span (>= 1), the scale taken at the nearest of
        SCALES: carries a production run's running estimate to t_end as its own step's error
        grows, not as the rung's (at a finer step a lower-order term localized in time, such as
        the graded start's, weighs more). None without the two-term model (then the rung's own
        growth, :meth:`growth_after`, is that of the single term)."""
        if self.orders is None or not np.any(self.bin_first):
            return None
        k = int(np.argmin(np.abs(np.log(SCALES) - math.log(scale))))
        fitted = np.maximum.accumulate(self.bin_fitted[k])
        first = np.maximum.accumulate(self.bin_first[k])
        estimate = self.estimate
        kappa = np.clip(fitted / np.where(first > 0.0, first, 1.0), estimate.lower, estimate.upper)
        running = kappa * first
        total = float(running[-1])

        def growth(t: float) -> float:
            so_far = float(running[min(int(t / self.t_end * BINS), BINS - 1)])
            return max(1.0, total / so_far) if so_far > 0.0 else 1.0

        return growth

    def _fitted(self, a: np.ndarray, b: np.ndarray, s) -> np.ndarray:
        p1, p2 = self.orders
        return np.abs(a * s**p1 + b * s**p2)

    def _first(self, a: np.ndarray, b: np.ndarray, s) -> np.ndarray:
        p1, p2 = self.orders
        return np.abs(a * (2.0**p1 - 1.0) * s**p1 + b * (2.0**p2 - 1.0) * s**p2)

    def step_error(self, scale: float) -> float:
        """The step part of the estimate a run at ``scale`` times the probe's step would report:
        MARGIN kappa(s) max|u_1(s)| over the 2D rows (the 4D rows' value times the ratio the probe
        measured between the two), kappa(s) the fitted error over |u_1| held to the factor's bounds."""
        estimate = self.estimate
        if self.orders is None:
            return SMOOTH_MARGIN * estimate.lower * estimate.largest * scale**SMOOTH_ORDER
        if not len(self.terms_a) or estimate.largest_quarter <= 0.0:
            return estimate.factor() * estimate.largest * scale ** self.orders[0]
        fitted = float(np.max(self._fitted(self.terms_a, self.terms_b, scale)))
        first = float(np.max(self._first(self.terms_a, self.terms_b, scale)))
        if first <= 0.0:
            return 0.0
        kappa = min(max(fitted / first, estimate.lower), estimate.upper)
        return MARGIN * kappa * first * max(1.0, estimate.largest / estimate.largest_quarter)

    def growth_after(self, t: float) -> float:
        """How much the probe's largest |u_1| grew from the rows up to t to the whole span (>= 1):
        carries a production run's estimate at t to t_end without extrapolating in time."""
        if not self.profile_t:
            return 1.0
        times, values = np.concatenate(self.profile_t), np.concatenate(self.profile_u)
        total = float(np.max(values))
        early = values[times <= t]
        if not len(early) or float(np.max(early)) <= 0.0:
            return 1.0
        return max(1.0, total / float(np.max(early)))


def dyadic_refinement(steps_per_output: int, probe_steps_per_output: int) -> int | None:
    """2^j when D = output_dt / M is the probe's B = output_dt / m0 over 2^j (j >= 0), else None."""
    if steps_per_output % probe_steps_per_output:
        return None
    ratio = steps_per_output // probe_steps_per_output
    return ratio if ratio & (ratio - 1) == 0 else None


def fresh_cost(steps_per_output: int, rung_steps_per_output: int, units: float = 3.75) -> float:
    """A run at D = output_dt / M that reuses nothing, in units of the level the next rung of the
    ladder adds to the current one at D_k = output_dt / M_k (a run at D_k / 4): ``units`` D_k / D / 4
    (``units`` the steps of a run of the levels in units of t_end / D: 3.75, 3.5 without creep)."""
    return units / 4.0 * steps_per_output / rung_steps_per_output


def climb_cost(rungs: int) -> float:
    """``rungs`` more rungs of the ladder in the same units: each adds one level, twice the last."""
    return float(2**rungs - 1)


def choose_route(rung_m: int, passes: Callable[[int], bool], largest_m: int, units: float = 3.75) -> tuple[int, int]:
    """(M, rungs) from the rung at D_k = output_dt / rung_m: M the smallest step count predicted to
    pass (doubling, then bisection; largest_m when none up to it), rungs the climbs to the first
    dyadic refinement of D_k at or below output_dt / M, 0 when one run at M (of ``units``,
    :func:`fresh_cost`) costs less."""
    low, m = rung_m, rung_m + 1
    while not passes(m):
        if m >= largest_m:
            return largest_m, 0
        low, m = m, min(largest_m, max(m + 1, 2 * m - rung_m))
    high = m
    while high - low > 1:
        middle = (low + high) // 2
        if passes(middle):
            high = middle
        else:
            low = middle
    rungs = max(1, math.ceil(math.log2(high / rung_m) - 1e-12))
    return high, (rungs if climb_cost(rungs) <= fresh_cost(high, rung_m, units) else 0)

