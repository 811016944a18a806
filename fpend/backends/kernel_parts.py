"""Numba helpers shared by the compiled step loops (:mod:`.kernel`, :mod:`.ensemble_kernel`).

Banded Cholesky storage is LAPACK's upper form (``ab[w + i - j, j] = A[i, j]``, half band w);
links carry the wall as the ghost index n, so ``x = arm (q[j] - q[i])`` covers both link kinds
(docs/MODEL.md §3: ``B`` the elongation matrix, ``B^T P`` the moments of link forces P). The
step equations are those of docs/NUMERICS.md, "Time stepping": base matrix
``2M/h + C (+ memory coefficients)``, conservative moments ``f(q)`` (gravity, springs), their
tangent, the thermo and load excitation, and modified Newton on the increment.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import kernel_cache  # noqa: F401  (before the decorators: cache keys see helper edits)

# The helpers are not cached on disk (no cache=True): the loops that call them are, with the
# helpers compiled into them. A helper loaded from numba's disk cache is machine code that the
# loop can only link, not inline; compiled in the process it is inlined and takes the loop's
# fastmath flags. So a loop compiled after another loop had cached the helpers gave other last
# bits (1e-12 relative after 4e4 steps) than one compiled first: results depended on the cache's
# history. Now a loop's code is the same whatever was compiled before it.

ERR_OK = 0
ERR_NOT_FINITE = 1
ERR_NOT_POSITIVE = 2
ERR_NEWTON = 3

REFACTOR_RATIO = 0.125  # modified Newton refactors when a correction shrinks less than this
UNDERFLOW_EXPONENT = 460.0  # exp(-460) ~ 1e-200: a smaller decay is taken as 0 (see exp_weights)


@njit
def step_workspace(n, w):
    """Scratch arrays of one step: (qe, q1, dq, rhs, base_band, a_band, j_band, u_band, f_old, f_new,
    resid, corr); the vectors with a ghost entry (qe, q1, dq, corr) have n + 1 entries, bands w + 1
    rows, the factor u_band w + 2 (its last row the reciprocal diagonal, see :func:`cholesky_banded`)."""
    return (np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1), np.zeros(n),
            np.zeros((w + 1, n)), np.zeros((w + 1, n)), np.zeros((w + 1, n)), np.zeros((w + 2, n)),
            np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n + 1))


@njit
def is_linear(exact_gravity, s_eps):
    """Whether f(q) is linear: linear gravity and no cubic spring (then one solve per step)."""
    linear = not exact_gravity
    for e in range(s_eps.shape[0]):
        if s_eps[e] != 0.0:
            linear = False
    return linear


@njit
def base_matrix(c_band, inertia, h, w, out):
    """out = C + 2 M / h in banded storage: the step matrix before stiffness and memory terms."""
    n = inertia.shape[0]
    for r in range(w + 1):
        for col in range(n):
            out[r, col] = c_band[r, col]
    for col in range(n):
        out[w, col] += 2.0 * inertia[col] / h


@njit
def store_row_finite(out_q, out_v, q, v):
    """:func:`store_row`, and whether every value stored is finite (checked as it is stored, while
    it is at hand: no pass over the rows afterwards)."""
    finite = True
    for i in range(q.shape[0]):
        out_q[i] = q[i]
        out_v[i] = v[i]
        if not (math.isfinite(q[i]) and math.isfinite(v[i])):
            finite = False
    return finite


@njit
def store_row(out_q, out_v, q, v):
    """One output row: out_q[:] = q, out_v[:] = v (rows of the caller's output arrays)."""
    for i in range(q.shape[0]):
        out_q[i] = q[i]
        out_v[i] = v[i]


@njit
def cholesky_banded(ab, w, out):
    """Upper banded Cholesky (LAPACK 'U' storage) of ab into rows 0..w of out, and the reciprocals
    of its diagonal into row w + 1 (``out`` has w + 2 rows, see :func:`step_workspace`), for
    :func:`cho_solve_banded`; False if ab is not positive definite."""
    n = ab.shape[1]
    for j in range(n):
        for i in range(max(0, j - w), j + 1):
            s = ab[w + i - j, j]
            for k in range(max(0, j - w), i):
                s -= out[w + k - i, i] * out[w + k - j, j]
            if i < j:
                out[w + i - j, j] = s / out[w, i]
            else:
                if s <= 0.0:
                    return False
                out[w, j] = math.sqrt(s)
                out[w + 1, j] = 1.0 / out[w, j]
    return True


@njit
def cho_solve_banded(u, w, b, x):
    """x = A^-1 b from the factor of :func:`cholesky_banded`: two triangular sweeps, multiplying by
    the stored reciprocal diagonal (a solve per step is a chain of dependent operations, and a
    division is several times the latency of a multiplication)."""
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(max(0, i - w), i):
            s -= u[w + k - i, i] * x[k]
        x[i] = s * u[w + 1, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, min(n, i + w + 1)):
            s -= u[w + i - k, k] * x[k]
        x[i] = s * u[w + 1, i]


@njit
def sym_band_matvec(ab, w, x, y):
    """y = A x for symmetric A in upper banded storage; the terms of row i summed in column order
    (the lower part from column j's entry of row i, ``ab[w + j - i, i]``, the rest from row i's)."""
    n = x.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(max(0, i - w), i):
            s += ab[w + j - i, i] * x[j]
        for j in range(i, min(n, i + w + 1)):
            s += ab[w + i - j, j] * x[j]
        y[i] = s


@njit
def exp_weights(rate, h):
    """(decay, w_old, w_new) of memory.exponential_step_weights for one rate."""
    z = rate * h
    # below e^-UNDERFLOW_EXPONENT the decay is flushed to 0: the decayed history (decay times a
    # small elongation) would otherwise become a subnormal number, and the history loop runs many
    # times slower on subnormals
    decay = math.exp(-z) if z < UNDERFLOW_EXPONENT else 0.0
    if z < 1e-3:
        e1 = 1 - z / 2 + z * z / 6 - z * z * z / 24
        e2 = 0.5 - z / 6 + z * z / 24 - z * z * z / 120
    else:
        em1 = math.expm1(-z)
        e1 = -em1 / z
        e2 = (z + em1) / (z * z)
    w_new = h * e2
    return decay, h * e1 - w_new, w_new


@njit
def add_link(a_band, w, n, i, j, value):
    """A += value * b b^T for the link row b (+1 at j, -1 at i; the ghost index n is the wall)."""
    if i < n:
        a_band[w, i] += value
    if j < n:
        a_band[w, j] += value
    if i < n and j < n:
        lo, hi = (i, j) if i < j else (j, i)
        a_band[w + lo - hi, hi] -= value


@njit
def scatter(rhs, n, i, j, value):
    """rhs += value * b for the link row b (+1 at j, -1 at i)."""
    if j < n:
        rhs[j] += value
    if i < n:
        rhs[i] -= value


@njit
def conservative(q, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, out):
    """f(q): gravity -m g l sin(phi) (or phi) plus spring moments B^T P, P = -c (x + eps x^3)."""
    n = q.shape[0]
    for i in range(n):
        qe[i] = q[i]
        out[i] = -g_moment[i] * (math.sin(q[i]) if exact_gravity else q[i])
    qe[n] = 0.0
    for e in range(s_i.shape[0]):
        x = s_arm[e] * (qe[s_j[e]] - qe[s_i[e]])
        scatter(out, n, s_i[e], s_j[e], -s_arm[e] * s_c[e] * (x + s_eps[e] * x * x * x))


@njit
def tangent(q, scale, base_band, w, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, out):
    """out = base + scale * (-df/dq): the step Jacobian at q."""
    n = q.shape[0]
    for r in range(w + 1):
        for col in range(n):
            out[r, col] = base_band[r, col]
    for i in range(n):
        qe[i] = q[i]
        out[w, i] += scale * g_moment[i] * (math.cos(q[i]) if exact_gravity else 1.0)
    qe[n] = 0.0
    for e in range(s_i.shape[0]):
        x = s_arm[e] * (qe[s_j[e]] - qe[s_i[e]])
        k = s_c[e] * (1.0 + 3.0 * s_eps[e] * x * x)
        add_link(out, w, n, s_i[e], s_j[e], scale * s_arm[e] * s_arm[e] * k)


@njit
def excitation(qe, n, values, th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, out):
    """out = thermo moments B^T P, P = -cT [x (1 + aT) + a l0 T], plus the loads (qe[n] = 0: wall)."""
    for i in range(n):
        out[i] = 0.0
    for e in range(th_i.shape[0]):
        temp = values[th_f[e]]
        x = th_arm[e] * (qe[th_j[e]] - qe[th_i[e]])
        force = -th_c[e] * (x * (1.0 + th_a[e] * temp) + th_a[e] * th_l0[e] * temp)
        scatter(out, n, th_i[e], th_j[e], th_arm[e] * force)
    for e in range(ld_p.shape[0]):
        out[ld_p[e]] += values[ld_f[e]]


@njit
def thermo_tangent(a_band, w, n, scale, values, th_i, th_j, th_arm, th_c, th_a, th_f):
    """a_band += scale * B^T diag(cT (1 + a T)) B."""
    for e in range(th_i.shape[0]):
        k = th_c[e] * (1.0 + th_a[e] * values[th_f[e]])
        add_link(a_band, w, n, th_i[e], th_j[e], scale * th_arm[e] * th_arm[e] * k)


@njit
def newton(q, dq, trial, const, h, base_band, j_band, u_band, w, g_moment, exact_gravity, s_i, s_j, s_arm, s_c,
            s_eps, qe, f_new, resid, corr, tol, max_iter, factor_state,
            values, th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, exc):
    """Solve base dq - h/2 [f(q + dq) + g(t1, q + dq)] = const for the increment dq (in place) by
    modified Newton (g: thermo elements and loads at the step's end).

    ``u_band`` keeps the Cholesky factor of the step Jacobian from earlier steps while
    ``factor_state[0] == 1``: the Jacobian changes by O(h) per step (the thermo stiffness too), so
    the frozen factor still contracts strongly and the banded refactorization (and the tangent's
    cos terms) is skipped. It is refactored at the current iterate when a correction shrinks by
    less than ``REFACTOR_RATIO`` (or grows). ``factor_state[1]`` counts iterations,
    ``factor_state[2]`` factorizations (reported by the driver).
    """
    n = const.shape[0]
    excited = th_i.shape[0] > 0 or ld_p.shape[0] > 0
    scale = 1.0
    for i in range(n):
        scale = max(scale, 1.0 + abs(q[i]))
    previous = math.inf
    for _ in range(max_iter):
        for i in range(n):
            trial[i] = q[i] + dq[i]
        conservative(trial[:n], g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, f_new)
        if excited:
            excitation(qe, n, values, th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, exc)
            for i in range(n):
                f_new[i] += exc[i]
        sym_band_matvec(base_band, w, dq[:n], resid)
        for i in range(n):
            resid[i] = resid[i] - 0.5 * h * f_new[i] - const[i]
        if factor_state[0] == 0:
            tangent(trial[:n], 0.5 * h, base_band, w, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe,
                     j_band)
            thermo_tangent(j_band, w, n, 0.5 * h, values, th_i, th_j, th_arm, th_c, th_a, th_f)
            if not cholesky_banded(j_band, w, u_band):
                return False
            factor_state[0] = 1
            factor_state[2] += 1
            previous = math.inf
        cho_solve_banded(u_band, w, resid, corr)
        factor_state[1] += 1
        biggest = 0.0
        for i in range(n):
            dq[i] -= corr[i]
            biggest = max(biggest, abs(corr[i]))
        if not math.isfinite(biggest):
            return False
        if biggest <= tol * scale:
            return True
        if biggest > REFACTOR_RATIO * previous:
            factor_state[0] = 0
        previous = biggest
    return False
