"""Compiled (numba) step loop over many sample paths at once: the scheme of :mod:`.kernel`.

Every path is the integrated-step scheme of :func:`fpend.backends.kernel.run_schedule` for a
model without memory elements (gravity, springs, dampers, thermo elements, loads), with its own
values of the time functions per step (random temperatures differ from path to path). Paths run
one after another inside one call, each through the whole batch of steps, so a path's state
stays in cache; the step matrix is factorized per path and step (its thermo stiffness is the
path's). Shares the workspace, banded Cholesky, moment and Newton routines with :mod:`.kernel`
(:mod:`.kernel_parts`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import kernel_cache  # noqa: F401  (before the decorators: cache keys see helper edits)
from .kernel_parts import (
    ERR_NEWTON,
    ERR_NOT_FINITE,
    ERR_NOT_POSITIVE,
    ERR_OK,
    add_link,
    base_matrix,
    cho_solve_banded,
    cholesky_banded,
    conservative,
    excitation,
    is_linear,
    newton,
    scatter,
    step_workspace,
    store_row,
    tangent,
    thermo_tangent,
)


@njit(fastmath={"reassoc", "contract", "arcp", "nsz"})  # a helper: not cached on its own (see kernel_parts)
def _factor_solve(ab, w, b, x, u, inv):
    """Banded Cholesky of ab (upper storage) and the solve of ab x = b, with the reciprocal
    diagonal kept so that each row costs one division (the dependent divisions, not the flops,
    bound a small system). False if ab is not positive definite."""
    n = b.shape[0]
    for j in range(n):
        lo = max(0, j - w)
        for i in range(lo, j + 1):
            s = ab[w + i - j, j]
            for k in range(lo if lo > i - w else i - w, i):
                s -= u[w + k - i, i] * u[w + k - j, j]
            if i < j:
                u[w + i - j, j] = s * inv[i]
            else:
                if s <= 0.0:
                    return False
                d = math.sqrt(s)
                u[w, j] = d
                inv[j] = 1.0 / d
    for i in range(n):
        s = b[i]
        for k in range(max(0, i - w), i):
            s -= u[w + k - i, i] * x[k]
        x[i] = s * inv[i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, min(n, i + w + 1)):
            s -= u[w + i - k, k] * x[k]
        x[i] = s * inv[i]
    return True


@njit(cache=True, fastmath={"reassoc", "contract", "arcp", "nsz"})
def run_paths_linear(
    seg_h, seg_count, seg_output, q_all, v_all, inertia, k_band, c_band, w,
    fn_left, fn_right, th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, out_q, out_v,
):
    """:func:`run_paths` for a linear model, with the moments written out in place: ``k_band`` is
    the constant stiffness (linear gravity, springs, thermo cT) in upper banded storage; the
    thermo elements add ``cT alphaT T`` (stiffness) and ``cT alphaT l0 T`` (load) per path."""
    paths, n = q_all.shape
    n_thermo = th_i.shape[0]
    n_load = ld_p.shape[0]
    qe = np.zeros(n + 1)
    dq = np.zeros(n + 1)
    rhs = np.zeros(n)
    a_band = np.zeros((w + 1, n))
    u_band = np.zeros((w + 1, n))
    const_band = np.zeros((w + 1, n))
    th_scale = np.zeros(n_thermo)
    inv_diag = np.zeros(n)
    for p in range(paths):
        q = q_all[p]
        v = v_all[p]
        k = 0
        rows = 0
        h_prev = -1.0
        for s in range(seg_h.shape[0]):
            h = seg_h[s]
            if h != h_prev:
                for r in range(w + 1):
                    for col in range(n):
                        const_band[r, col] = c_band[r, col] + 0.5 * h * k_band[r, col]
                for col in range(n):
                    const_band[w, col] += 2.0 * inertia[col] / h
                for e in range(n_thermo):
                    th_scale[e] = 0.5 * h * th_arm[e] * th_arm[e] * th_c[e] * th_a[e]
                h_prev = h
            half = 0.5 * h
            two_over_h = 2.0 / h
            for _step in range(seg_count[s]):
                # rhs = 2 M v - h K q + h/2 [g(t0, q) + g(t1, q)]  (f(q) = -K q exactly)
                for i in range(n):
                    qe[i] = q[i]
                qe[n] = 0.0
                for i in range(n):
                    acc = 0.0
                    for j in range(max(0, i - w), min(n, i + w + 1)):
                        lo, hi = (i, j) if i < j else (j, i)
                        acc += k_band[w + lo - hi, hi] * q[j]
                    rhs[i] = 2.0 * inertia[i] * v[i] - h * acc
                for r in range(w + 1):
                    for col in range(n):
                        a_band[r, col] = const_band[r, col]
                for e in range(n_thermo):
                    t_left = fn_left[k, th_f[e], p]
                    t_right = fn_right[k, th_f[e], p]
                    ie, je = th_i[e], th_j[e]
                    x = th_arm[e] * (qe[je] - qe[ie])
                    ca = th_c[e] * th_a[e]
                    force = -ca * ((t_left + t_right) * (x + th_l0[e]))
                    scatter(rhs, n, ie, je, half * th_arm[e] * force)
                    # the step matrix: + h/2 arm^2 cT alphaT T(t1) b b^T
                    add_link(a_band, w, n, ie, je, th_scale[e] * t_right)
                for e in range(n_load):
                    rhs[ld_p[e]] += half * (fn_left[k, ld_f[e], p] + fn_right[k, ld_f[e], p])
                if w == 1:
                    # tridiagonal (every chain): an L D L^T sweep without the generic band loops,
                    # whose bookkeeping costs several times the arithmetic of a small system
                    d = a_band[1, 0]
                    if d <= 0.0:
                        return ERR_NOT_POSITIVE, p, s
                    inv_diag[0] = 1.0 / d
                    dq[0] = rhs[0]
                    for i in range(1, n):
                        multiplier = a_band[0, i] * inv_diag[i - 1]
                        u_band[0, i] = multiplier
                        d = a_band[1, i] - multiplier * a_band[0, i]
                        if d <= 0.0:
                            return ERR_NOT_POSITIVE, p, s
                        inv_diag[i] = 1.0 / d
                        dq[i] = rhs[i] - multiplier * dq[i - 1]
                    dq[n - 1] *= inv_diag[n - 1]
                    for i in range(n - 2, -1, -1):
                        dq[i] = dq[i] * inv_diag[i] - u_band[0, i + 1] * dq[i + 1]
                elif not _factor_solve(a_band, w, rhs, dq, u_band, inv_diag):
                    return ERR_NOT_POSITIVE, p, s
                finite = True
                for i in range(n):
                    v[i] = two_over_h * dq[i] - v[i]
                    q[i] = q[i] + dq[i]
                    finite = finite and math.isfinite(dq[i])
                if not finite:
                    return ERR_NOT_FINITE, p, s
                k += 1
            if seg_output[s]:
                store_row(out_q[rows, p], out_v[rows, p], q, v)
                rows += 1
    return ERR_OK, paths, seg_h.shape[0]


@njit(cache=True)
def run_paths(
    seg_h, seg_count, seg_output,
    q_all, v_all, inertia, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, c_band, w, newton_tol, newton_max,
    fn_left, fn_right, th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f,
    out_q, out_v,
):
    """Advance every path (rows of q_all, v_all) over the segments; ``fn_left[k, :, p]``,
    ``fn_right[k, :, p]`` are the time-function values of path p at the ends of step k. Stores
    q, v of every path after each output segment in ``out_q[row, p]``, ``out_v[row, p]``.
    Returns (error code, failing path, failing segment)."""
    paths, n = q_all.shape
    linear = is_linear(exact_gravity, s_eps)
    qe, q1, dq, rhs, base_band, a_band, j_band, u_band, f_old, f_new, resid, corr = step_workspace(n, w)
    exc_left = np.zeros(n)
    exc_right = np.zeros(n)
    n_functions = fn_left.shape[1]
    left = np.zeros(n_functions)
    right = np.zeros(n_functions)
    factor_state = np.zeros(3, dtype=np.int64)  # modified Newton's frozen factor (kernel.newton)
    const_band = np.zeros((w + 1, n))
    n_thermo = th_i.shape[0]
    th_scale = np.zeros(n_thermo)
    zero_values = np.zeros(fn_left.shape[2])
    for p in range(paths):
        q = q_all[p]
        v = v_all[p]
        conservative(q, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, f_old)
        k = 0
        rows = 0
        h_prev = -1.0
        for s in range(seg_h.shape[0]):
            h = seg_h[s]
            if h != h_prev:
                factor_state[0] = 0  # a new path or step size: factor afresh
                base_matrix(c_band, inertia, h, w, base_band)
                if linear:
                    # the step matrix without the temperature-dependent thermo part: once per h
                    tangent(q, 0.5 * h, base_band, w, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, const_band)
                    thermo_tangent(const_band, w, n, 0.5 * h, zero_values, th_i, th_j, th_arm, th_c, th_a, th_f)
                    for e in range(n_thermo):
                        th_scale[e] = 0.5 * h * th_arm[e] * th_arm[e] * th_c[e] * th_a[e]
                h_prev = h
            for _step in range(seg_count[s]):
                for f in range(n_functions):
                    left[f] = fn_left[k, f, p]
                    right[f] = fn_right[k, f, p]
                for i in range(n):
                    qe[i] = q[i]
                qe[n] = 0.0
                share = h if linear else 0.5 * h
                excitation(qe, n, left, th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, exc_left)
                for i in range(n):
                    rhs[i] = 2.0 * inertia[i] * v[i] + share * f_old[i] + 0.5 * h * exc_left[i]
                if linear:
                    excitation(qe, n, right, th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, exc_right)
                    for i in range(n):
                        rhs[i] += 0.5 * h * exc_right[i]
                    for r in range(w + 1):
                        for col in range(n):
                            a_band[r, col] = const_band[r, col]
                    for e in range(n_thermo):
                        add_link(a_band, w, n, th_i[e], th_j[e], th_scale[e] * right[th_f[e]])
                    if not cholesky_banded(a_band, w, u_band):
                        return ERR_NOT_POSITIVE, p, s
                    cho_solve_banded(u_band, w, rhs, dq)
                else:
                    for i in range(n):
                        dq[i] = h * v[i]
                    if not newton(q, dq, q1, rhs, h, base_band, j_band, u_band, w, g_moment, exact_gravity, s_i,
                                   s_j, s_arm, s_c, s_eps, qe, f_new, resid, corr, newton_tol, newton_max,
                                   factor_state, right, th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, exc_right):
                        return ERR_NEWTON, p, s
                for i in range(n):
                    if not math.isfinite(dq[i]):
                        return ERR_NOT_FINITE, p, s
                for i in range(n):
                    v[i] = 2.0 * dq[i] / h - v[i]
                    q[i] = q[i] + dq[i]
                conservative(q, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, f_old)
                k += 1
            if seg_output[s]:
                store_row(out_q[rows, p], out_v[rows, p], q, v)
                rows += 1
    return ERR_OK, paths, seg_h.shape[0]
