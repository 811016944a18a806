"""Compiled (numba) step loop for models with SOE (or no) memory: the scheme of :mod:`.timestep`.

The same arithmetic as :class:`fpend.backends.timestep.TimeStepper`, fused into one loop over the
steps of a run-length encoded schedule: O(n M) work per step for the creep histories (in the
blocks of :mod:`.history_blocks`), O(n T) for the hereditary arms, an O(n w^2) banded Cholesky
only when the step size changes and an O(n w) banded solve otherwise; Newton (modified, see
:func:`.kernel_parts.newton`) for nonlinear models. Elongations use a ghost entry q[n] = 0 for the
wall, so ``x = arm (q[j] - q[i])`` covers both link kinds. The helpers shared with the ensemble
loop are in :mod:`.kernel_parts`. Threading is left to numba's default of none: the loop is
serial, so no BLAS call runs inside it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import kernel_cache  # noqa: F401  (before the decorators: cache keys see helper edits)
from .history_blocks import FAST, advance_histories

# ERR_* and exp_weights stay importable from here (callers and tests use these names)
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
    exp_weights,
    is_linear,
    newton,
    scatter,
    step_workspace,
    store_row_finite,
    tangent,
    thermo_tangent,
)

_exp_weights = exp_weights  # the name tests and older callers use


@njit(cache=True, fastmath=FAST)
def run_schedule(
    seg_h, seg_count, seg_output,
    q, v, inertia, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, c_band, w, newton_tol, newton_max,
    c_i, c_j, c_arm, c_group, c_c0, c_ca, c_off, g_alpha, g_inv_gamma3, g_rates, g_weights, c_state, c_block, c_tail,
    c_value, c_pend_old, c_pend_new, g_pwold, g_pwnew,
    h_i, h_j, h_arm, h_long, h_term_c, h_term_rate, h_state,
    fn_left, fn_right, varying, th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f,
    out_q, out_v, factor_state,
):
    """Advance (q, v) and the histories; springs (s_*) and gravity give the conservative moments f(q)
    (Newton on them when the model is nonlinear, one solve with a fixed factorization when not).

    Advance (q, v) and the histories over the segments; store q, v after each output segment.

    The creep histories are kept one commit behind: ``c_state`` holds the decayed part and
    ``c_pend_*`` the elongations of the last step, whose weights are ``g_pw*``, so each step
    reads and writes the n x M history once, in the blocks of :mod:`.history_blocks`
    (``c_block``: first element of each full block, ``c_tail``: the others). Nonlinear steps start Newton from the increment
    extrapolated from the last step (``h (v + dv/2)``, exact for constant acceleration) and reuse
    the Jacobian factor across steps (``factor_state``, see :func:`newton`).
    Returns (error code, failing segment, rows written, rows written that hold a NaN or inf).

    Thermo elements (th_*) and loads (ld_*) read the values of the model's time functions at the
    two ends of step k of this call from ``fn_left[k]`` and ``fn_right[k]``; when they vary
    (``varying``) the step matrix of a linear model, which holds the thermo stiffness at the
    step's end, is factorized every step.
    """
    n = q.shape[0]
    n_creep = c_i.shape[0]
    n_hered = h_i.shape[0]
    n_groups = g_alpha.shape[0]
    n_nodes = g_rates.shape[1]
    n_terms = h_term_c.shape[1]
    qe, q1, dq, rhs, base_band, a_band, j_band, u_band, f_old, f_new, resid, corr = step_workspace(n, w)
    linear = is_linear(exact_gravity, s_eps)
    conservative(q, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, f_old)
    g_decay = np.zeros((n_groups, n_nodes))
    g_wold = np.zeros((n_groups, n_nodes))
    g_wnew = np.zeros((n_groups, n_nodes))
    g_aold = np.zeros(n_groups)
    g_anew = np.zeros(n_groups)
    t_decay = np.zeros((n_hered, n_terms))
    t_wold = np.zeros((n_hered, n_terms))
    t_wnew = np.zeros((n_hered, n_terms))
    c_coef = np.zeros(n_creep)
    h_coef = np.zeros(n_hered)
    c_xold = np.zeros(n_creep)
    c_basej = np.zeros(n_creep)
    c_sum = np.zeros(n_creep)
    h_xold = np.zeros(n_hered)
    t_cd = np.zeros((n_hered, n_terms))
    t_cw = np.zeros((n_hered, n_terms))
    dv_last = np.zeros(n)
    rows = 0
    not_finite = 0  # rows stored with a NaN or inf (the angles are checked every step, the rates are not)
    h_prev = -1.0
    fresh = False
    n_thermo = th_i.shape[0]
    excited = n_thermo > 0 or ld_p.shape[0] > 0
    exc_left = np.zeros(n)
    exc_right = np.zeros(n)
    k = 0  # step index within this call: row of fn_left / fn_right
    for s in range(seg_h.shape[0]):
        h = seg_h[s]
        if h != h_prev or (varying and excited):
            # weights for this step size, then the step matrix and its factorization
            for g in range(n_groups):
                base = h ** (1.0 - g_alpha[g]) * g_inv_gamma3[g]
                g_aold[g] = (1.0 - g_alpha[g]) * base
                g_anew[g] = base
                for m in range(n_nodes):
                    g_decay[g, m], g_wold[g, m], g_wnew[g, m] = exp_weights(g_rates[g, m], h)
            for e in range(n_hered):
                coef = 0.5 * h * h_long[e]
                for t in range(n_terms):
                    t_decay[e, t], t_wold[e, t], t_wnew[e, t] = exp_weights(h_term_rate[e, t], h)
                    coef += h_term_c[e, t] * t_wnew[e, t]
                    t_cd[e, t] = h_term_c[e, t] * (t_decay[e, t] - 1.0)
                    t_cw[e, t] = h_term_c[e, t] * t_wold[e, t]
                h_coef[e] = coef
            for e in range(n_creep):
                c_coef[e] = 0.5 * h * c_c0[e] + c_ca[e] * g_anew[c_group[e]]
            base_matrix(c_band, inertia, h, w, base_band)
            for e in range(n_creep):
                add_link(base_band, w, n, c_i[e], c_j[e], c_arm[e] * c_arm[e] * c_coef[e])
            for e in range(n_hered):
                add_link(base_band, w, n, h_i[e], h_j[e], h_arm[e] * h_arm[e] * h_coef[e])
            if linear and not (varying and excited):
                tangent(q, 0.5 * h, base_band, w, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, a_band)
                if n_thermo > 0:
                    thermo_tangent(a_band, w, n, 0.5 * h, fn_right[k], th_i, th_j, th_arm, th_c, th_a, th_f)
                if not cholesky_banded(a_band, w, u_band):
                    return ERR_NOT_POSITIVE, s, rows, not_finite
            if h != h_prev:
                fresh = True
                factor_state[0] = 0
                for i in range(n):
                    dv_last[i] = 0.0
            h_prev = h
        for _step in range(seg_count[s]):
            if linear and varying and excited:
                tangent(q, 0.5 * h, base_band, w, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, a_band)
                thermo_tangent(a_band, w, n, 0.5 * h, fn_right[k], th_i, th_j, th_arm, th_c, th_a, th_f)
                if not cholesky_banded(a_band, w, u_band):
                    return ERR_NOT_POSITIVE, s, rows, not_finite
            for i in range(n):
                qe[i] = q[i]
            # increment form (no cancellation of q1 - q0): rhs = 2 M v + s h f(q) - B^T (base + coef x_old),
            # s = 1 for a linear model (f(q1) = f(q) - K dq), 1/2 with Newton on f(q + dq)
            share = h if linear else 0.5 * h
            for i in range(n):
                rhs[i] = 2.0 * inertia[i] * v[i] + share * f_old[i]
            if excited:
                # time functions at both ends: h/2 [g(t0, q0) + g(t1, q0)] (linear) or h/2 g(t0, q0)
                qe[n] = 0.0
                excitation(qe, n, fn_left[k], th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, exc_left)
                for i in range(n):
                    rhs[i] += 0.5 * h * exc_left[i]
                if linear:
                    excitation(qe, n, fn_right[k], th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, exc_right)
                    for i in range(n):
                        rhs[i] += 0.5 * h * exc_right[i]
            # the last step's commit and this step's decay in one pass (history_blocks)
            advance_histories(c_state, c_group, c_block, c_tail, g_decay, g_pwold, g_pwnew, g_weights,
                              c_pend_old, c_pend_new, c_sum)
            for e in range(n_creep):
                g = c_group[e]
                x_old = c_arm[e] * (qe[c_j[e]] - qe[c_i[e]])
                xt = x_old - c_off[e]
                c_xold[e] = xt
                basej = c_sum[e] + g_aold[g] * xt
                c_basej[e] = basej
                memory = basej - g_anew[g] * c_off[e] - c_value[e]
                force = 0.5 * h * c_c0[e] * x_old + c_ca[e] * memory + c_coef[e] * x_old
                scatter(rhs, n, c_i[e], c_j[e], -c_arm[e] * force)
            for e in range(n_hered):
                x_old = h_arm[e] * (qe[h_j[e]] - qe[h_i[e]])
                h_xold[e] = x_old
                force = (0.5 * h * h_long[e] + h_coef[e]) * x_old
                for t in range(n_terms):
                    # c (H(t+h) - H(t)) without x(t+h): c (decay - 1) H + c w_old x_old
                    force += t_cd[e, t] * h_state[e, t] + t_cw[e, t] * x_old
                scatter(rhs, n, h_i[e], h_j[e], -h_arm[e] * force)
            if linear:
                # (base + h/2 K) dq = rhs, factorized once per step size
                cho_solve_banded(u_band, w, rhs, dq)
            else:
                for i in range(n):
                    dq[i] = h * (v[i] + 0.5 * dv_last[i])
                if not newton(q, dq, q1, rhs, h, base_band, j_band, u_band, w, g_moment, exact_gravity, s_i, s_j,
                               s_arm, s_c, s_eps, qe, f_new, resid, corr, newton_tol, newton_max, factor_state,
                               fn_right[k], th_i, th_j, th_arm, th_c, th_a, th_l0, th_f, ld_p, ld_f, exc_right):
                    return ERR_NEWTON, s, rows, not_finite
            for i in range(n):
                q1[i] = q[i] + dq[i]
            q1[n] = 0.0
            finite = True
            for i in range(n):
                if not math.isfinite(q1[i]):
                    finite = False
            if not finite:
                return ERR_NOT_FINITE, s, rows, not_finite
            for e in range(n_creep):
                g = c_group[e]
                xt = c_arm[e] * (q1[c_j[e]] - q1[c_i[e]]) - c_off[e]
                c_pend_old[e] = c_xold[e]
                c_pend_new[e] = xt
                c_value[e] = c_basej[e] + g_anew[g] * xt
            if fresh:
                for g in range(n_groups):
                    for m in range(n_nodes):
                        g_pwold[g, m] = g_wold[g, m]
                        g_pwnew[g, m] = g_wnew[g, m]
                fresh = False
            for e in range(n_hered):
                x_new = h_arm[e] * (q1[h_j[e]] - q1[h_i[e]])
                for t in range(n_terms):
                    h_state[e, t] = t_decay[e, t] * h_state[e, t] + t_wold[e, t] * h_xold[e] + t_wnew[e, t] * x_new
            for i in range(n):
                v_new = 2.0 * dq[i] / h - v[i]
                dv_last[i] = v_new - v[i]
                v[i] = v_new
                q[i] = q1[i]
            conservative(q, g_moment, exact_gravity, s_i, s_j, s_arm, s_c, s_eps, qe, f_old)
            k += 1
        if seg_output[s]:
            if not store_row_finite(out_q[rows], out_v[rows], q, v):
                not_finite += 1
            rows += 1
    return ERR_OK, seg_h.shape[0], rows, not_finite
