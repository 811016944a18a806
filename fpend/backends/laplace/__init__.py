"""Exact solution of linear time-invariant models in the Laplace domain (docs/MODEL.md §2-4).

With zero history before t = 0 (every element unstressed), the Laplace transform ``Q(p)`` of the
angles solves ``Z(p) Q(p) = b(p)`` with

    Z(p) = p^2 M + p C + K_inf + sum_g p^(alpha_g) A_g + sum_k (n_k p / (n_k p + 1)) H_k
    b(p) = M (p q0 + v0) + C q0 + sum_{g Caputo} p^(alpha_g - 1) A_g q0

``M = diag(m l^2)``, ``C`` the damper matrix, ``K_inf`` the long-time stiffness (linear gravity
``m g l``, springs ``c``, creep ``c0``, hereditary ``stiffness_long``), ``A_g`` the creep group
of order ``alpha_g`` (``c_alpha``), ``H_k`` the Prony arm of relaxation time ``n_k`` (its term
stiffness ``c - ct``): all are ``B^T diag(.) B``. The Riemann-Liouville derivative brings no initial
term, Caputo ``-p^(alpha-1) x(0)``, a damper ``-b x(0)``; the hereditary law has none
(``L{P} = -(n c p + ct)/(n p + 1) L{x}`` for the three forms of docs/MODEL.md §2).

``q(t)`` is the inverse transform, evaluated without time stepping:

* The system is split into independent *blocks*: connected components of the link graph, then,
  where all matrices share M-orthogonal eigenvectors (homogeneous chains, docs/MODEL.md §4), scalar
  modes ``z_s(p) = p^2 + c_s p + k_s + sum_g a_gs p^alpha_g + sum_k h_ks n_k p/(n_k p + 1)``.
  Rigid motions (a common null vector of every stiffness-like matrix) are ``q0 + v0 t`` exactly.
* Poles: the roots of ``det Z_b(p) = 0`` on the principal sheet ``|arg p| < pi``. Blocks without
  creep have a rational ``Z_b``: its roots (oscillating pairs, the real relaxation roots of the
  hereditary elements, overdamped roots) are the eigenvalues of a linearization with the Prony
  forces as extra states, polished by Newton's method on ``Z_b``. With creep, roots are followed
  by Newton continuation (nonlinear inverse iteration, tangent predictor) from the elastic
  eigenvalues ``p = i omega`` of ``p^2 M + K_inf + sum H_k + sum A_g`` along the homotopy that
  switches the memory terms on. Their number is checked by the argument principle on the
  boundary of the upper half of the slit plane (samples refined until the phase steps are small
  and the spacing is below 1/|d log det/dp|, so roots next to the contour cannot be skipped);
  tracks that collide are re-followed with small steps and missing roots (for instance
  relaxation roots just above the cut) are found by Newton on the deflated determinant.
  Each pole contributes ``e^{p t} U (U^T Z_b'(p) U)^{-1} U^T b(p)`` (U: its null vectors;
  ``Z_b`` is complex symmetric), conjugate pairs together as twice the real part. Roots closer
  than 1e-3 (relative) to one another, whose single residues are ill-conditioned (and a
  defective double root, e.g. critical damping), are summed together by the trapezoidal rule on
  a circle about the cluster instead.
* Creep blocks add the branch-cut integral along the negative real axis,
  ``-(1/pi) int_0^inf e^{-r t} Im F(r e^{i pi}) dr`` with ``F = Z_b^{-1} b``. The integrand is smooth
  in ``x = ln r``; the trapezoidal rule in a variable ``s`` with ``x = s - exp(-(s - s0))`` (uniform
  where the integrand has structure, double-exponentially compressed towards r -> 0) converges
  exponentially, and the step is halved until two levels agree to the tolerance at probe times
  spanning the requested ones. Poles of F continued across the cut that lie next to it (the
  relaxation roots of hereditary elements sit beside the Prony poles -1/n_k, on either sheet)
  make narrow peaks: their pole parts are subtracted from the integrand and integrated exactly,
  ``int_0^inf e^{-r t}/(r + p_j) dr = e^{p_j t} E1(p_j t)``. One node set serves all times, so the
  cost does not grow with t.
* Velocities: ``L{q'} = p Q - q0``; the poles contribute ``p e^{p t} ...`` and the cut integrand is
  multiplied by ``p = -r``. At t = 0 the initial values are returned exactly (``q`` is continuous,
  ``v`` too; under Riemann-Liouville with a stretched start ``v - v0 ~ t^(1-alpha)``).

Limits (NumericalError): a creep block with a static mode held by no stiffness or creep element
(a pole at the branch point), creep orders so small that the cut integrand does not decay within
r > e^-700, and root sets the count and the searches cannot reconcile.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_attributes
from .spectrum import BlockInfo, Root, Spectrum
from .system import CAPUTO, RIEMANN_LIOUVILLE, LinearSystem, linear_system, refusal, static_load

if TYPE_CHECKING:
    from .evaluate import _analyse, _solve, _spectrum, principal_roots, solve, solve_chunks

# the solver (scipy.linalg, scipy.special, scipy.sparse.csgraph) is imported when first used:
# `fpend validate` and back-end choice ask only `refusal`, which needs numpy alone
_LAZY = {name: "evaluate" for name in ("_analyse", "_solve", "_spectrum", "principal_roots", "solve", "solve_chunks")}


__getattr__ = lazy_attributes(__name__, globals(), _LAZY)

__all__ = [
    "BlockInfo",
    "CAPUTO",
    "LinearSystem",
    "RIEMANN_LIOUVILLE",
    "Root",
    "Spectrum",
    "linear_system",
    "principal_roots",
    "refusal",
    "solve",
    "static_load",
    "solve_chunks",
    "_analyse",
    "_solve",
    "_spectrum",
]
