"""Series back end: [H1]'s series of the creep oscillator, summed exactly (docs/MODEL.md §4).

One decoupled mode obeys ``phi'' + b phi + a D^alpha[phi] = 0`` with ``0 < alpha < 1``. Its
Laplace transform is ``(p phi0 + v0 [+ a phi0 p^(alpha-1) for Caputo]) / Delta(p)``,
``Delta = p^2 + a p^alpha + b``, and [H1] expands ``1/Delta`` term by term:

    T1(t)  = sum_k (-1)^k sum_j C(k,j) a^j b^(k-j) t^(2k - alpha j)     / Gamma(2k + 1 - alpha j)
    T1~(t) = sum_k (-1)^k sum_j C(k,j) a^j b^(k-j) t^(2k + 1 - alpha j) / Gamma(2k + 2 - alpha j)

Everything here comes from ONE function, ``G = L^-1{1/(p Delta)}`` (the same double sum with
``t^(2k+2-alpha j)/Gamma(2k+3-alpha j)``), and its first three derivatives:

    T1~ = G',  T1~' = G''            (both definitions: the v0 part is the same)
    Riemann-Liouville:  T1 = G'',  T1' = G'''
    Caputo:             T1 = 1 - b G,  T1' = -b G'
        (``(p + a p^(alpha-1))/Delta = 1/p - b/(p Delta)``; the term-by-term form of the same
        identity is ``C(k,j) - C(k-1,j-1) = C(k-1,j)``: the Caputo T1 series keeps j <= k-1.)

The series converges for every t but cancels catastrophically: its terms reach about e^(r t)
(``r`` the positive root of ``r^2 = a r^alpha + b``) while the sum stays O(1). How it is summed:

* Coefficients ``g_kj = (-1)^k C(k,j) a^j b^(k-j) / Gamma(2k + 3 - alpha j)`` are computed once per
  mode in exact-integer floating point (mantissa, exponent) at the precision of the largest term:
  one mpmath ``rgamma`` per column j, then the exact rational recurrence in k
  (``g_(k+1,j) / g_(k,j) = -b (k+1) / ((k+1-j)(e+3)(e+4))``, e = 2k - alpha j; alpha and b are
  float64, i.e. exact dyadic rationals).
* Only terms that matter are kept: log-magnitudes of all (k, j) are screened in float64 first.
* Small t (where e^(r t) is harmless) are summed directly in float64.
* Elsewhere the sum is expanded in Taylor series about a few anchor times t0: the n-th Taylor
  coefficient is ``t0^-n sum_kj v_kj (e_kj + 2)_n`` with ``v_kj = g_kj t0^(e_kj+2)`` (a falling
  factorial: each step multiplies by a small exact integer), summed in fixed-point big integers
  whose size is chosen at each anchor from its largest term, the tolerance and the bits the
  Taylor coefficients lose to cancellation. One anchor serves every output time within H of it:
  ``H <= t0/3`` (the branch point t = 0), and H is limited by the oscillating part, sized from the
  principal-sheet roots p of Delta: ``|p| H`` of order 7 while that part is alive, up to t0/3 once
  it has decayed. So the work grows with ``r t_end``, not with the number of output times, and
  velocities come from the same expansion. The coefficients' own decay is checked at every
  anchor (the covered interval shrinks and the anchor is redone if they decay too slowly).

Cost: the terms needed at time t number about 1e5 (r t / 375)^1.7 and need about
``r t / ln 10 + 25`` digits; :func:`estimate_cost` predicts the run time from the actual term
counts and precisions (fitted on the development machine) and :func:`solve` refuses runs
estimated above ``max_seconds``.

``alpha -> 0`` is the oscillator of stiffness ``a + b``; ``alpha -> 1`` the damped oscillator
``phi'' + a phi' + b phi = 0``; under Riemann-Liouville its phi0 part is the limit of
``p/(p^2 + a p + b)``, i.e. the damped oscillator started with ``phi(0) = 1, phi'(0+) = -a`` (the
weakly singular RL push ``a phi0 t^-alpha / Gamma(1-alpha)`` becomes the impulse ``a phi0 delta``);
under Caputo the phi0 part starts at rest. :func:`creep_mode_surface` uses these closed forms at
the two ends.

Homogeneous chains are decoupled by the eigenvectors of the path Laplacian L (docs/MODEL.md §3-4):
:func:`decompose` checks that every link matrix is a multiple of L (one pendulum: any wall links)
and refuses anything else with a :class:`SeriesRefusal` that names the back end to use instead.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_attributes
from .common import CAPUTO, DEFINITIONS, MAX_SECONDS, RIEMANN_LIOUVILLE, SeriesRefusal
from .plan import SeriesPlan, decompose, laplacian_modes, path_laplacian, refusal
from .poles import growth_rate, principal_poles

if TYPE_CHECKING:
    from .modes import creep_mode_surface, creep_mode_surface_rows, creep_modes
    from .solve import estimate_cost, solve, solve_chunks

# the summation (scipy.special, mpmath) is imported when first used: `fpend validate` and
# back-end choice ask only `refusal` (the mode decomposition), which needs numpy alone
_LAZY = {
    **{name: "modes" for name in ("creep_mode_surface", "creep_mode_surface_rows", "creep_modes")},
    **{name: "solve" for name in ("estimate_cost", "solve", "solve_chunks")},
}


__getattr__ = lazy_attributes(__name__, globals(), _LAZY)

__all__ = [
    "CAPUTO",
    "DEFINITIONS",
    "MAX_SECONDS",
    "RIEMANN_LIOUVILLE",
    "SeriesPlan",
    "SeriesRefusal",
    "creep_mode_surface",
    "creep_mode_surface_rows",
    "creep_modes",
    "decompose",
    "estimate_cost",
    "growth_rate",
    "laplacian_modes",
    "path_laplacian",
    "principal_poles",
    "refusal",
    "solve",
    "solve_chunks",
]
