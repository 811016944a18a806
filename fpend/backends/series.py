"""Series back end: the papers' series of the creep oscillator, summed exactly (MODEL.md §4).

One decoupled mode obeys ``phi'' + b phi + a D^alpha[phi] = 0`` with ``0 < alpha < 1``. Its
Laplace transform is ``(p phi0 + v0 [+ a phi0 p^(alpha-1) for Caputo]) / Delta(p)``,
``Delta = p^2 + a p^alpha + b``, and the papers expand ``1/Delta`` term by term:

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

Homogeneous chains are decoupled by the eigenvectors of the path Laplacian L (MODEL.md §3-4):
:func:`decompose` checks that every link matrix is a multiple of L (one pendulum: any wall links)
and refuses anything else with a :class:`SeriesRefusal` that names the back end to use instead.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np
from scipy.special import gammaln

from ..errors import EXIT_USAGE, FpendError, NumericalError
from ..model import Model

__all__ = [
    "SeriesPlan",
    "SeriesRefusal",
    "creep_mode_surface",
    "creep_modes",
    "decompose",
    "estimate_cost",
    "growth_rate",
    "principal_poles",
    "refusal",
    "solve",
]

RIEMANN_LIOUVILLE = "riemann-liouville"
CAPUTO = "caputo"
DEFINITIONS = (RIEMANN_LIOUVILLE, CAPUTO)
MAX_SECONDS = 60.0  # solve refuses above this estimated cost
_EPS_FLOOR = 2e-15  # float64 output: no mode function is asked for below this absolute error
_LN2 = math.log(2.0)


class SeriesRefusal(FpendError):
    """The series back end cannot (or should not) solve this model; ``alternative`` names the back end to use."""

    exit_code = EXIT_USAGE

    def __init__(self, message: str, alternative: str = "timestep") -> None:
        super().__init__(message)
        self.message = message
        self.alternative = alternative


def _refuse(reason: str, alternative: str) -> SeriesRefusal:
    if alternative == "modal":
        hint = 'use backend = "modal" (exact linear solution) or backend = "timestep"'
    else:
        hint = 'use backend = "timestep"'
    return SeriesRefusal(f"series back end: {reason}; {hint}", alternative)


# ============================================================================ one mode


def principal_poles(alpha: float, a: float, b: float) -> list[tuple[complex, float]] | None:
    """Roots p (Im p > 0) of ``p^2 + a p^alpha + b`` on the principal sheet, each with the size
    ``A = 2 max_m |p|^(m-1) / |Delta'(p)|`` (m = 0..3) of its part of G^(m) (with the conjugate).

    Newton's method from several starts; None when it fails (the caller then falls back to the
    growth rate).
    """
    try:
        r = growth_rate(alpha, a, b)
        if r <= 0.0:
            return None
        starts = [1j * math.sqrt(b), 1j * math.sqrt(a + b), 1j * r]
        disc = complex(a * a - 4 * b) ** 0.5
        starts += [(-a + disc) / 2, (-a - disc) / 2]
        starts += [r * complex(math.cos(f * math.pi), math.sin(f * math.pi)) for f in (0.55, 0.7, 0.85, 0.95, 0.99)]
        found: list[complex] = []
        for p in starts:
            p = complex(p)
            if p == 0:
                continue
            if p.imag <= 0:
                p = complex(p.real, abs(p.imag) + 1e-3)
            for _ in range(200):
                f = p * p + a * p**alpha + b
                df = 2 * p + a * alpha * p ** (alpha - 1)
                step = f / df
                p = p - step
                if p == 0:
                    break
                if abs(step) <= 1e-15 * abs(p):
                    break
            f = p * p + a * p**alpha + b
            if p.imag > 0 and abs(f) <= 1e-10 * (abs(p) ** 2 + a * abs(p) ** alpha + b):
                if all(abs(p - q) > 1e-8 * abs(p) for q in found):
                    found.append(p)
        out = []
        for p in found:
            df = abs(2 * p + a * alpha * p ** (alpha - 1))
            mod = abs(p)
            out.append((p, 2.0 * max(mod ** (m - 1) for m in range(4)) / df))
        return out
    except (ArithmeticError, ValueError):
        return None


def growth_rate(alpha: float, a: float, b: float) -> float:
    """The positive root r of ``r^2 = a r^alpha + b``: the series' terms grow like e^(r t)."""
    if a <= 0.0 and b <= 0.0:
        return 0.0
    r = math.sqrt(a + b) + 1.0
    for _ in range(500):  # contraction: derivative alpha a r^alpha / (2 r^2) <= alpha / 2 at the root
        new = math.sqrt(a * r**alpha + b)
        if abs(new - r) <= 1e-15 * new:
            return new
        r = new
    return r


def _taylor_plan(eps: float) -> tuple[int, float]:
    """(Taylor terms N, c): without pole data an anchor covers |h| <= min(t0/3, c/r).

    c keeps the float64 Taylor sum (terms up to ~e^c) well below eps; N makes both truncation
    bounds, ``c^N/N!`` (the oscillation) and ``3^-N`` (the branch point at t = 0), negligible with
    room for three derivatives.
    """
    c = min(8.0, max(1.0, math.log(eps / 2.2e-16) - 1.5))
    target = math.log(eps * 1e-3)
    n = 8
    while n < 90:
        log_osc = n * math.log(c) - math.lgamma(n + 1)
        log_cut = -n * math.log(3.0)
        if max(log_osc, log_cut) + 3 * math.log(n) < target:
            break
        n += 1
    return n, c


@dataclass
class _Terms:
    """The screened (k, j) terms of the G series, in columns of equal j (k ascending)."""

    k: np.ndarray  # int64
    j: np.ndarray  # int64
    e: np.ndarray  # float64 exponent 2k - alpha j (G's power of t is e + 2)
    logg: np.ndarray  # ln |g_kj|
    mant: np.ndarray | None = None  # object: signed integer mantissas of g_kj
    expo: np.ndarray | None = None  # object: binary exponents (g = mant * 2^expo)
    prec: int = 0

    @property
    def count(self) -> int:
        return int(self.k.size)


def _screen(alpha: float, a: float, b: float, t_big: float, log_thr: float) -> _Terms:
    """Every (k, j) whose term of G exceeds e^log_thr at t_big, columns made contiguous in k."""
    la = math.log(a) if a > 0 else -np.inf
    lb = math.log(b) if b > 0 else -np.inf
    lt = math.log(t_big)
    ks, js = [], []
    k0, block, previous = 0, 48, np.inf
    while True:
        k = np.arange(k0, k0 + block)[:, None]
        j = np.arange(0, k0 + block)[None, :]
        kk, jj = np.broadcast_arrays(k, j)
        valid = jj <= kk
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            e = 2.0 * kk - alpha * jj
            logc = gammaln(kk + 1.0) - gammaln(jj + 1.0) - gammaln(np.maximum(kk - jj, 0) + 1.0)
            pa = np.where(jj > 0, jj * la, 0.0)
            pb = np.where(kk - jj > 0, (kk - jj) * lb, 0.0)
            logg = logc + pa + pb - gammaln(e + 3.0)
            logv = logg + (e + 2.0) * lt
        logv = np.where(valid & np.isfinite(logv), logv, -np.inf)
        sel = logv > log_thr
        ks.append(kk[sel])
        js.append(jj[sel])
        block_max = float(np.max(logv))
        if block_max < log_thr and block_max < previous and k0 > 0:
            break
        previous = block_max
        k0 += block
        if k0 > 200000:
            raise _refuse("the series needs more than 200000 orders at this time span", "modal")
    k = np.concatenate(ks).astype(np.int64)
    j = np.concatenate(js).astype(np.int64)
    # contiguous k-range per column (the recurrence runs along k)
    cols_k, cols_j = [], []
    for jv in np.unique(j):
        kc = k[j == jv]
        rng = np.arange(kc.min(), kc.max() + 1, dtype=np.int64)
        cols_k.append(rng)
        cols_j.append(np.full(rng.size, jv, dtype=np.int64))
    k = np.concatenate(cols_k) if cols_k else np.zeros(0, np.int64)
    j = np.concatenate(cols_j) if cols_j else np.zeros(0, np.int64)
    e = 2.0 * k - alpha * j
    logc = gammaln(k + 1.0) - gammaln(j + 1.0) - gammaln(k - j + 1.0)
    with np.errstate(invalid="ignore"):
        pa = np.where(j > 0, j * la, 0.0)
        pb = np.where(k - j > 0, (k - j) * lb, 0.0)
    logg = logc + pa + pb - gammaln(e + 3.0)
    return _Terms(k, j, e, logg)


def _signed_man_exp(x) -> tuple[int, int]:
    """(m, e) with x = m 2^e, m a signed Python int (mpmath's ``man_exp`` drops the sign)."""
    sign, man, exp, _ = x._mpf_
    if not man:
        return 0, 0
    return (-int(man) if sign else int(man)), int(exp)


def _coefficients(terms: _Terms, alpha: float, a: float, b: float, prec: int) -> None:
    """Fill mantissas/exponents of g_kj at ``prec`` bits: one rgamma per column, then the exact
    rational recurrence along k."""
    import mpmath

    A, den = float(alpha).as_integer_ratio()
    s = den.bit_length() - 1  # alpha = A / 2^s
    Bn, Bd = float(b).as_integer_ratio()
    one_s = 1 << s
    work = prec + 16 + int(terms.k.max() if terms.count else 0).bit_length()
    mant = np.empty(terms.count, dtype=object)
    expo = np.empty(terms.count, dtype=object)
    k_all, j_all = terms.k, terms.j
    starts = np.flatnonzero(np.r_[True, j_all[1:] != j_all[:-1]])
    ends = np.r_[starts[1:], terms.count]
    with mpmath.workprec(work + 20):
        ma, mb, mal = mpmath.mpf(a), mpmath.mpf(b), mpmath.mpf(alpha)
        for lo, hi in zip(starts, ends):
            jv = int(j_all[lo])
            k = int(k_all[lo])
            start = mpmath.mpf(math.comb(k, jv)) * mpmath.rgamma(2 * k + 3 - mal * jv)
            if jv:
                start *= ma**jv
            if k - jv:
                start *= mb ** (k - jv)
            if k % 2:
                start = -start
            m, x = _signed_man_exp(start)
            shift = m.bit_length() - work
            if shift > 0:
                m >>= shift
                x += shift
            elif shift < 0 and m:
                m <<= -shift
                x += shift
            mant[lo], expo[lo] = m, x
            base_j = A * jv
            for idx in range(lo + 1, hi):
                # g(k+1) = g(k) * -b (k+1) / ((k+1-j)(e+3)(e+4)),  e + 3 = Z / 2^s
                z = (2 * k + 3) * one_s - base_j
                num = Bn * (k + 1)
                dnm = Bd * (k + 1 - jv) * z * (z + one_s)
                sh = dnm.bit_length()
                m = -((m * num) << sh) // dnm
                x = x + 2 * s - sh
                extra = m.bit_length() - work
                if extra > 0:
                    m >>= extra
                    x += extra
                mant[idx], expo[idx] = m, x
                k += 1
    terms.mant, terms.expo, terms.prec = mant, expo, prec


def _to_float(m: int, x: int) -> float:
    """m 2^x as a float (m a Python int of any size)."""
    bl = abs(m).bit_length()
    if bl > 60:
        return math.ldexp(float(m >> (bl - 60)), x + bl - 60)
    return math.ldexp(float(m), x)


def _direct_float(values: np.ndarray, p: np.ndarray, t_ref: float, times: np.ndarray) -> np.ndarray:
    """G and its first three derivatives at small times by the float64 sum of terms: (4, nt).

    ``values`` are the terms at ``t_ref`` (>= every time), ``p`` their powers e + 2: a term at t
    is ``values (t/t_ref)^p``, so nothing overflows.
    """
    out = np.zeros((4, times.size))
    x = (times / t_ref)[:, None]
    fall = np.ones_like(p)
    for m in range(4):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            values_m = np.where(fall != 0.0, values * fall * np.power(x, p - m), 0.0)
        out[m] = values_m.sum(axis=1) / t_ref**m
        fall = fall * (p - m)
    return out


class _ModeSeries:
    """G = L^-1{1/(p (p^2 + a p^alpha + b))} and G', G'', G''' at any times >= 0."""

    def __init__(self, alpha: float, a: float, b: float) -> None:
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
        if a < 0 or b < 0 or a == 0.0:
            raise ValueError("the series needs a > 0 and b >= 0")
        self.alpha, self.a, self.b = float(alpha), float(a), float(b)
        self.r = growth_rate(alpha, a, b)
        self.poles = principal_poles(alpha, a, b)
        self.counters: dict[str, float] = {}

    # ---- the plan --------------------------------------------------------------------------
    def _setup(self, eps: float):
        n_taylor, c = _taylor_plan(eps)
        t_direct = max(0.25, math.log(eps / 1e-14) - 3.0 * math.log(max(1.0, self.r))) / self.r
        return n_taylor, c, t_direct

    def _h_nominal(self, start: float, eps: float, n_taylor: int, c: float) -> float:
        """Largest H for an anchor whose interval begins at ``start``, from the oscillating part.

        The branch-cut part of G is smooth with radius t0 (H <= t0/3 is imposed elsewhere). A
        principal-sheet pole p adds ``A e^(p t)``, of size ``S = A e^(Re p start)`` on the interval;
        its Taylor remainder after N terms is about ``S (|p| H)^N / N!`` (valid for |p| H <= N/2)
        and at most ``S e^(|p| H)`` for any H, and the float64 Taylor sum carries ``S e^(|p| H)``
        worth of rounding. A decayed pole still limits H until ``S e^(|p| H)`` is below the
        tolerance. Without pole data (the root search failed) H = c / r.
        """
        if self.poles is None:
            return c / self.r
        h = np.inf
        target = math.log(eps * 1e-3) - 3.0 * math.log(n_taylor) + math.lgamma(n_taylor + 1)
        for p, amp in self.poles:
            size = math.log(amp) + p.real * start
            mod = abs(p)
            x_trunc = min(math.exp((target - size) / n_taylor), 0.5 * n_taylor)
            x_round = max(math.log(eps / 2.2e-15) - size, 1.0)
            x_gone = math.log(eps * 1e-3) - size  # S e^(|p| H) below the tolerance: no limit left
            h = min(h, min(max(x_trunc, x_gone), x_round) / mod)
        return h

    @staticmethod
    def _log_thr(eps: float, count: int) -> float:
        return math.log(eps) - math.log(max(count, 1)) - 9.0

    def _select(self, terms: _Terms, t0: float, h: float, eps: float) -> np.ndarray:
        t_hi = t0 + h
        t_lo = max(t0 - h, 1e-300)
        logv = terms.logg + (terms.e + 2.0) * math.log(t_hi)
        logv = logv + 3.0 * np.log(np.maximum(1.0, (terms.e + 2.0) / t_lo))
        return np.flatnonzero(logv > self._log_thr(eps, terms.count))

    def _anchor_bits(self, terms: _Terms, sel: np.ndarray, t0: float, h: float, eps: float, n_taylor: int):
        """(fixed-point fraction bits Qa, mantissa precision) at one anchor.

        A term's rounding error reaches c_n multiplied by (e + 2)_n (h/t0)^n / n!, at most
        min((1 + h/t0)^(e+N), N max_n x^n/n!) with x = (e + N) h/t0: those bits come on top of
        the tolerance, the number of terms and the derivatives' 1/h^3.
        """
        e_max = float(terms.e[sel].max()) + 2.0 if sel.size else 2.0
        x = (e_max + n_taylor) * h / t0
        n = np.arange(n_taylor)
        by_terms = float(np.max(n * math.log(max(x, 1e-300)) - gammaln(n + 1.0))) + math.log(n_taylor)
        amplification = max(0.0, min((e_max + n_taylor) * math.log1p(h / t0), by_terms)) / _LN2
        qa = math.log2(1.0 / eps) + math.log2(max(sel.size, 1)) + 5 * math.log2(n_taylor)
        qa += amplification + 3 * max(0.0, -math.log2(h)) + 8
        qa = int(math.ceil(qa))
        top = float(np.max(terms.logg[sel] + (terms.e[sel] + 2.0) * math.log(t0))) / _LN2 if sel.size else 0.0
        prec = int(math.ceil(max(top, 0.0) + qa + 8 + int(max(terms.k.max(), 1)).bit_length()))
        return qa, prec

    def _plan_anchors(self, times: np.ndarray, eps: float):
        """Anchors (t0, H) covering the (sorted) times beyond the direct region."""
        n_taylor, c, t_direct = self._setup(eps)
        out = []
        rest = times[times > t_direct]
        i = 0
        while i < rest.size:
            start = float(rest[i])
            t0, h = _anchor_place(start, float(rest[-1]), self._h_nominal(start, eps, n_taylor, c))
            out.append((t0, h))
            i = int(np.searchsorted(rest, t0 + h, side="right"))
        return out, n_taylor, t_direct

    # ---- estimates -------------------------------------------------------------------------
    def estimate(self, times: np.ndarray, eps: float) -> dict:
        """Digits, terms, anchors and seconds the evaluation at ``times`` will take (no big-number work).

        Far beyond what the back end would run (r t_end in the thousands) the answer is a rough
        extrapolation instead, so that refusing stays cheap.
        """
        times = np.asarray(times, dtype=float)
        t_max = float(times.max()) if times.size else 0.0
        info = {"alpha": self.alpha, "a": self.a, "b": self.b, "growth_rate": self.r}
        rt = self.r * t_max
        rough = 6.0 * (rt / 375.0) ** 3.5  # extrapolated from alpha = 0.9, a = 9, b = 1, t = 50 (r t = 375)
        if rough > 5.0 * MAX_SECONDS:
            digits = int(rt / math.log(10) + math.log10(1.0 / eps)) + 1
            info.update(direct_until=0.0, anchors=None, taylor_terms=None, coefficients=None, terms=None,
                        digits=digits, estimated_seconds=rough, rough=True)
            return info
        anchors, n_taylor, t_direct = self._plan_anchors(times, eps) if t_max > 0 else ([], 0, 0.0)
        t_big = max((t0 + h for t0, h in anchors), default=max(t_max, t_direct, 1e-3))
        terms = _screen(self.alpha, self.a, self.b, t_big, self._log_thr(eps, 10**5) - 5.0)
        seconds = 0.0
        max_terms = max_digits = 0
        bits_top = 64
        for t0, h in anchors:
            sel = self._select(terms, t0, h, eps)
            prec = self._anchor_bits(terms, sel, t0, h, eps, n_taylor)[1]
            max_terms = max(max_terms, sel.size)
            max_digits = max(max_digits, int(prec * math.log10(2)) + 1)
            bits_top = max(bits_top, prec)
            # fitted on the 2-core development machine (CPython ints), with ~30% margin
            seconds += sel.size * n_taylor * (1.0e-7 + 2.6e-10 * prec) + 2e-3
        columns = int(np.unique(terms.j).size) if terms.count else 0
        seconds += terms.count * (0.8e-6 + 5e-12 * bits_top * bits_top) + columns * 1e-5
        info.update(
            direct_until=t_direct,
            anchors=len(anchors),
            taylor_terms=n_taylor,
            coefficients=terms.count,
            terms=max_terms,
            digits=max_digits,
            estimated_seconds=seconds,
            rough=False,
        )
        return info

    # ---- evaluation ------------------------------------------------------------------------
    def evaluate(self, times: np.ndarray, eps: float) -> np.ndarray:
        """(4, nt): G, G', G'', G''' at ``times`` to about ``eps`` absolute."""
        clock = _time.perf_counter()
        times = np.asarray(times, dtype=float)
        out = np.zeros((4, times.size))
        if times.size == 0:
            return out
        order = np.argsort(times, kind="stable")
        ts = times[order]
        anchors, n_taylor, t_direct = self._plan_anchors(ts, eps)
        t_big = max([t0 + h for t0, h in anchors] + [float(ts[-1]), t_direct, 1e-3])
        terms = _screen(self.alpha, self.a, self.b, t_big, self._log_thr(eps, 10**5) - 5.0)
        # precision of the coefficients: the largest term at the largest anchor
        prec = 64
        for t0, h in anchors:
            sel = self._select(terms, t0, h, eps)
            prec = max(prec, self._anchor_bits(terms, sel, t0, h, eps, n_taylor)[1])
        _coefficients(terms, self.alpha, self.a, self.b, prec + 16)
        result = np.zeros((4, ts.size))
        direct = ts <= t_direct
        if np.any(direct):
            t_ref = float(ts[direct][-1]) or 1.0
            sel = self._select(terms, t_ref, 0.0, eps)  # terms and 3 derivatives peak at t_ref
            mant, expo = self._values_at(terms, sel, t_ref, 64)
            values = np.array([_to_float(m, x) for m, x in zip(mant, expo)])
            result[:, direct] = _direct_float(values, terms.e[sel] + 2.0, t_ref, ts[direct])
        stats = {"anchors": 0, "retries": 0, "max_terms": 0, "max_digits": 0}
        n_taylor, c, _ = self._setup(eps)
        scale = 1.0
        i = int(np.count_nonzero(direct))
        while i < ts.size:
            start = float(ts[i])
            t0, h = _anchor_place(start, float(ts[-1]), self._h_nominal(start, eps, n_taylor, c), scale)
            coef, theta = self._anchor(terms, t0, h, eps, n_taylor, stats)
            if theta < 1.0 and t0 - theta * h > start * (1 + 1e-15):
                # the expansion does not reach back to start: a smaller interval, from start again
                stats["retries"] += 1
                scale *= max(theta * 0.8, 0.05)
                if scale < 1e-6:
                    raise NumericalError("series back end: the Taylor expansion of the series does not converge")
                continue
            right = t0 + theta * h
            stop = max(int(np.searchsorted(ts, right, side="right")), i + 1)
            result[:, i:stop] = _taylor_eval(coef, (ts[i:stop] - t0) / h, h)
            i = stop
            scale = min(1.0, scale * 1.5) if theta >= 1.0 else scale * theta
        out[:, order] = result
        self.counters = {
            "seconds": _time.perf_counter() - clock,
            "coefficients": terms.count,
            "coefficient_bits": prec + 16,
            "direct_points": int(np.count_nonzero(direct)),
            **stats,
        }
        return out

    def _values_at(self, terms: _Terms, sel: np.ndarray, t0: float, prec: int) -> tuple[list, list]:
        """The selected terms of G at t0, ``v = g t0^(2k+2) t0^(-alpha j)``, as integer pairs
        (m, x) with v = m 2^x good to ``prec`` bits (plain lists and fused comprehensions: about
        twice as fast as numpy object arrays here)."""
        import mpmath

        ks, js = terms.k[sel], terms.j[sel]
        k_max = int(ks.max()) if sel.size else 0
        j_max = int(js.max()) if sel.size else 0
        guard = prec + 8 + max(k_max, j_max, 1).bit_length()
        tm, td = float(t0).as_integer_ratio()
        tx = -(td.bit_length() - 1)  # t0 = tm * 2^tx
        t2m, t2x = tm * tm, 2 * tx
        pm, px = _capped_powers(t2m, t2x, t2m, t2x, k_max + 1, guard)  # t0^(2k+2)
        with mpmath.workprec(guard + 16):
            ym_, yx_ = _signed_man_exp(mpmath.power(mpmath.mpf(t0), -mpmath.mpf(self.alpha)))
        ym, yx = _capped_powers(1, 0, ym_, yx_, j_max + 1, guard)  # t0^(-alpha j)
        gm, gx = terms.mant[sel].tolist(), terms.expo[sel].tolist()
        ks_l, js_l = ks.tolist(), js.tolist()
        mant = [pm[k] * ym[j] * g for k, j, g in zip(ks_l, js_l, gm)]
        expo = [px[k] + yx[j] + x for k, j, x in zip(ks_l, js_l, gx)]
        return mant, expo

    def _anchor(self, terms: _Terms, t0: float, h: float, eps: float, n_taylor: int, stats: dict):
        """Taylor coefficients c_n = G^(n)(t0) h^n / n! (float64) and the covered fraction theta."""
        import mpmath

        sel = self._select(terms, t0, h, eps)
        qa, prec = self._anchor_bits(terms, sel, t0, h, eps, n_taylor)
        stats["anchors"] += 1
        stats["max_terms"] = max(stats["max_terms"], int(sel.size))
        stats["max_digits"] = max(stats["max_digits"], int(prec * math.log10(2)) + 1)
        clock = _time.perf_counter()
        ks_l, js_l = terms.k[sel].tolist(), terms.j[sel].tolist()
        mant, expo = self._values_at(terms, sel, t0, prec)
        v = [_shift(m, x + qa) for m, x in zip(mant, expo)]
        middle = _time.perf_counter()
        stats["seconds_terms"] = stats.get("seconds_terms", 0.0) + middle - clock
        # falling factorial moments F_n = sum v (e + 2)_n, with e + 2 = E / 2^s exactly. Each step
        # also divides by 2^sigma_n ~ (n + 1) t0 / h (a power of two, tracked exactly), so the
        # integers stay the size of the Taylor coefficients instead of growing like e^n.
        A, den = float(self.alpha).as_integer_ratio()
        s = den.bit_length() - 1
        one_s = 1 << s
        e0 = [(2 * k + 2) * one_s - j * A for k, j in zip(ks_l, js_l)]
        moments, scales = [], []
        total = 0  # F_n = moments[n] * 2^total
        for n in range(n_taylor):
            moments.append(sum(v))
            scales.append(total)
            if n + 1 < n_taylor:
                sigma = max(0, int(math.floor(math.log2((n + 1) * t0 / h))))
                off, sh = n * one_s, s + sigma
                v = [(x * (e - off)) >> sh for x, e in zip(v, e0)]
                total += sigma
        stats["seconds_moments"] = stats.get("seconds_moments", 0.0) + _time.perf_counter() - middle
        with mpmath.workprec(80):
            ratio = mpmath.mpf(h) / mpmath.mpf(t0)
            coef = np.empty(n_taylor)
            factor = mpmath.mpf(1)
            for n, f in enumerate(moments):
                coef[n] = float(mpmath.ldexp(mpmath.mpf(f) * factor, scales[n] - qa))
                factor = factor * ratio / (n + 1)
        # the coefficients' decay decides how much of [t0 - h, t0 + h] the expansion covers
        tail = float(np.max(np.abs(coef[-4:]))) * 2.0 * n_taylor**3
        budget = eps * 0.1
        if tail <= budget:
            theta = 1.0
        else:
            theta = (budget / tail) ** (1.0 / (n_taylor - 4))
        return coef, theta


def _capped_powers(m: int, x: int, base_m: int, base_x: int, count: int, guard: int) -> tuple[list[int], list[int]]:
    """``count`` successive powers (m 2^x) * (base_m 2^base_x)^k as (mantissa, exponent) lists,
    mantissas truncated to ``guard`` bits."""
    mantissas, exponents = [], []
    for _ in range(count):
        mantissas.append(m)
        exponents.append(x)
        m, x = m * base_m, x + base_x
        extra = m.bit_length() - guard
        if extra > 0:
            m >>= extra
            x += extra
    return mantissas, exponents


def _shift(m: int, x: int) -> int:
    """floor(m * 2^x) for an integer exponent x of either sign."""
    return m << x if x >= 0 else m >> -x


def _anchor_place(start: float, last: float, h_cap: float, scale: float = 1.0) -> tuple[float, float]:
    """(t0, H) of the anchor whose interval [t0 - H, t0 + H] starts at ``start``: H <= t0/3
    (the branch point t = 0 stays three radii away), H <= h_cap, times ``scale`` (after a failed
    try), and no wider than needed."""
    h = min(start / 2.0, h_cap) * scale
    span = last - start
    if span < 2.0 * h:
        h = max(span / 2.0, 1e-6 * start)
    return start + h, h


def _taylor_eval(coef: np.ndarray, theta: np.ndarray, h: float) -> np.ndarray:
    """G^(m)(t0 + theta h) for m = 0..3 from c_n = G^(n)(t0) h^n / n!."""
    out = np.empty((4, theta.size))
    c = coef.copy()
    for m in range(4):
        out[m] = np.polyval(c[::-1], theta) / h**m
        c = c[1:] * np.arange(1, c.size)  # d/dtheta: coefficients (n + 1) c_(n+1)
    return out


def _closed_harmonic(b: float, times: np.ndarray):
    """a = 0: phi'' + b phi = 0. (T1, T1~, T1', T1~')."""
    t = np.asarray(times, dtype=float)
    if b == 0.0:
        return np.ones_like(t), t.copy(), np.zeros_like(t), np.ones_like(t)
    w = math.sqrt(b)
    c, s = np.cos(w * t), np.sin(w * t)
    return c, s / w, -w * s, c


def _closed_damped(a: float, b: float, times: np.ndarray, derivative: str):
    """alpha = 1: phi'' + a phi' + b phi = 0. (T1, T1~, T1', T1~').

    T1~ and its derivative are the classical ones. T1 is the limit alpha -> 1 of the creep
    oscillator's phi0 part: Caputo starts at rest, Riemann-Liouville with phi'(0+) = -a
    (L^-1 of p / (p^2 + a p + b))."""
    t = np.asarray(times, dtype=float)
    half = 0.5 * a
    w2 = b - half * half
    if w2 > 0:
        w = math.sqrt(w2)
        decay = np.exp(-half * t)
        cc = decay * np.cos(w * t)
        ss = decay * np.sin(w * t) / w
    elif w2 < 0:
        kappa = math.sqrt(-w2)
        up, down = np.exp((kappa - half) * t), np.exp((-kappa - half) * t)
        cc = 0.5 * (up + down)
        ss = (up - down) / (2 * kappa)
    else:
        decay = np.exp(-half * t)
        cc, ss = decay, decay * t
    # cc = e^(-a t/2) cos(w t), ss = e^(-a t/2) sin(w t)/w (cosh/sinh past critical damping):
    # ss' = cc - (a/2) ss and cc' = -(a/2) cc - w^2 ss
    t1tilde = ss
    d_t1tilde = cc - half * ss
    if derivative == CAPUTO:
        t1 = cc + half * ss  # phi0 = 1, v0 = 0
        d_t1 = -b * ss
    else:
        t1 = cc - half * ss  # phi0 = 1, v0 = -a
        d_t1 = -b * ss - a * (cc - half * ss)
    return t1, t1tilde, d_t1, d_t1tilde


def _check_times(times) -> np.ndarray:
    t = np.asarray(times, dtype=float).reshape(-1)
    if t.size and (not np.all(np.isfinite(t)) or t.min() < 0):
        raise ValueError("times must be finite and >= 0")
    return t


def _closed_stiff(a: float, b: float, times: np.ndarray, derivative: str):
    """alpha = 0: D^0 x = x (RL) or x - x(0) (Caputo), so the stiffness is a + b. (T1, T1~, T1', T1~')."""
    t1, t1t, d1, d1t = _closed_harmonic(a + b, times)
    if derivative == CAPUTO and a + b > 0:  # phi'' + (a + b) phi = a phi0
        t1, d1 = (a + b * t1) / (a + b), b * d1 / (a + b)
    return t1, t1t, d1, d1t


def _mode_functions(alpha: float, a: float, b: float, times: np.ndarray, eps: float, derivative: str, counters: list | None = None):
    """(T1, T1~, T1', T1~') of one mode: closed forms at a = 0, alpha = 0 and alpha = 1, else the series."""
    if derivative not in DEFINITIONS:
        raise ValueError(f"derivative must be one of {DEFINITIONS}")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1], got {alpha}")
    if a == 0.0:
        return _closed_harmonic(b, times)
    if alpha == 0.0:
        return _closed_stiff(a, b, times, derivative)
    if alpha == 1.0:
        return _closed_damped(a, b, times, derivative)
    _require_mpmath()
    series = _ModeSeries(alpha, a, b)
    g = series.evaluate(times, eps / max(1.0, b))
    if counters is not None:
        counters.append(series.counters)
    t1tilde, d_t1tilde = g[1], g[2]
    if derivative == CAPUTO:
        t1, d_t1 = 1.0 - b * g[0], -b * g[1]
    else:
        t1, d_t1 = g[2], g[3]
    return t1, t1tilde, d_t1, d_t1tilde


def _require_mpmath() -> None:
    import importlib.util

    if importlib.util.find_spec("mpmath") is None:  # pragma: no cover - a dependency of the back end
        raise _refuse("the mpmath package (arbitrary precision) is not installed", "modal")


def _eps(tolerance: float) -> float:
    if not tolerance > 0:
        raise ValueError("tolerance must be > 0")
    return max(float(tolerance) * 1e-2, _EPS_FLOOR)


def creep_modes(
    alpha: float,
    a: float,
    b: float,
    times: np.ndarray,
    tolerance: float = 1e-10,
    *,
    derivative: str = RIEMANN_LIOUVILLE,
    derivatives: bool = False,
):
    """The creeping modes of ``phi'' + b phi + a D^alpha phi = 0`` at ``times`` (float64).

    Returns ``(T1, T1tilde)``: the phi0 = 1, v0 = 0 and the phi0 = 0, v0 = 1 solutions, each within
    ``tolerance`` (absolute; internally 1e-2 of it) at every time. With ``derivatives=True`` returns
    ``(T1, T1tilde, dT1/dt, dT1tilde/dt)``. ``derivative`` is "riemann-liouville" (the papers') or
    "caputo". ``a = 0`` gives the harmonic closed form.
    """
    t = _check_times(times)
    if a < 0 or b < 0:
        raise ValueError("a and b must be >= 0")
    t1, t1t, d1, d1t = _mode_functions(float(alpha), float(a), float(b), t, _eps(tolerance), derivative)
    return (t1, t1t, d1, d1t) if derivatives else (t1, t1t)


def creep_mode_surface(
    alphas: np.ndarray,
    kinetic_ratio: float,
    times: np.ndarray,
    b: float = 1.0,
    tolerance: float = 1e-10,
    *,
    derivative: str = RIEMANN_LIOUVILLE,
) -> tuple[np.ndarray, np.ndarray]:
    """The papers' Figs. 4/5: T1(t, alpha) and T1~(t, alpha) for a = kinetic_ratio * b.

    ``alphas`` may include both ends: alpha = 0 is the oscillator of stiffness a + b, alpha = 1 the
    damped oscillator ``phi'' + a phi' + b phi = 0`` (see the module notes for its phi0 part).
    Returns arrays of shape (n_alpha, nt).
    """
    t = _check_times(times)
    al = np.asarray(alphas, dtype=float).reshape(-1)
    if np.any((al < 0) | (al > 1)):
        raise ValueError("alphas must lie in [0, 1]")
    a = float(kinetic_ratio) * float(b)
    t1 = np.empty((al.size, t.size))
    t1t = np.empty_like(t1)
    eps = _eps(tolerance)
    for i, alpha in enumerate(al):
        t1[i], t1t[i], _, _ = _mode_functions(float(alpha), a, float(b), t, eps, derivative)
    return t1, t1t


# ============================================================================ chains


@dataclass
class SeriesPlan:
    """A homogeneous linear creep chain decoupled into independent one-degree oscillators.

    Mode s (column s of ``shapes``, unit norm) obeys ``xi'' + b_s xi + a_s D^alpha xi = 0`` with
    ``b_s = w0t^2 + u_s k_el`` and ``a_s = u_s k_creep`` (``k = sum c h^2 / (m l^2)`` over the link's
    elements, ``u_s`` the eigenvalues of the path Laplacian L; for one pendulum ``u = 1`` with wall
    links and 0 without). ``q = shapes @ xi``; a mode with ``a_s = 0`` is harmonic.
    """

    n: int
    alpha: float | None
    derivative: str
    shapes: np.ndarray  # (n, n), columns
    eigenvalues: np.ndarray  # u_s
    a: np.ndarray
    b: np.ndarray
    xi0: np.ndarray
    xiv: np.ndarray
    w0t2: float
    k_elastic: float
    k_creep: float
    notes: list[str] = field(default_factory=list)

    @property
    def n_modes(self) -> int:
        return self.n

    def is_creeping(self) -> np.ndarray:
        return self.a > 0.0


def path_laplacian(n: int) -> np.ndarray:
    """The path-graph Laplacian (MODEL.md §3)."""
    lap = np.zeros((n, n))
    for k in range(n - 1):
        lap[k, k] += 1.0
        lap[k + 1, k + 1] += 1.0
        lap[k, k + 1] -= 1.0
        lap[k + 1, k] -= 1.0
    return lap


def laplacian_modes(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues 4 sin^2(s pi/(2n)) and unit eigenvectors cos(s pi (k - 1/2)/n) (columns)."""
    s = np.arange(n)
    values = 4.0 * np.sin(s * np.pi / (2 * n)) ** 2
    k = np.arange(1, n + 1)[:, None]
    vectors = np.cos(s[None, :] * np.pi * (k - 0.5) / n)
    vectors /= np.linalg.norm(vectors, axis=0, keepdims=True)
    return values, vectors


def _multiple_of(matrix: np.ndarray, pattern: np.ndarray) -> float | None:
    """kappa with matrix = kappa * pattern (relative 1e-10), else None."""
    scale = float(np.max(np.abs(matrix))) if matrix.size else 0.0
    if scale == 0.0:
        return 0.0
    kappa = float(np.sum(matrix * pattern) / np.sum(pattern * pattern))
    if np.max(np.abs(matrix - kappa * pattern)) <= 1e-10 * scale:
        return kappa
    return None


def decompose(model: Model) -> SeriesPlan:
    """Decouple a homogeneous linear creep chain into modes, or raise :class:`SeriesRefusal`.

    Poses: linear gravity and springs, equal inertia ``m l^2`` and gravity moment ``m g l``,
    springs and at most one creep group (one alpha, one definition), no dampers and no
    hereditary elements; for n >= 2 every element matrix must be a multiple of the path
    Laplacian (free ends, the same element, arm and parameters on every link k-(k+1)); one
    pendulum may have any wall links.
    """
    n = model.n
    if not model.is_linear:
        raise _refuse('the model is nonlinear (gravity_model = "exact" or cubic springs) and the series solves linear chains only', "timestep")
    if model.dampers.count:
        raise _refuse("dampers are not part of the creep series (MODEL.md §4 poses springs and creep only)", "modal")
    if model.hereditary.count:
        raise _refuse("hereditary elements are not part of the creep series (MODEL.md §4 poses springs and creep only)", "modal")
    if len(model.creep) > 1:
        kinds = ", ".join(f"alpha = {g.alpha:g} ({g.derivative})" for g in model.creep)
        raise _refuse(f"the series takes one creep order and definition, the model has several: {kinds}", "modal")
    inertia = model.inertia
    gmom = model.gravity_moment
    if not (np.allclose(inertia, inertia[0], rtol=1e-12, atol=0) and np.allclose(gmom, gmom[0], rtol=1e-12, atol=1e-300)):
        raise _refuse("the chain is inhomogeneous (masses or lengths differ), so the modes of L do not decouple it", "modal")
    m_l2 = float(inertia[0])
    w0t2 = float(gmom[0]) / m_l2
    k_spring = model.springs.stiffness_matrix(model.springs.params["stiffness"]).toarray() / m_l2
    group = model.creep[0] if model.creep else None
    if group is not None:
        k_c0 = group.elements.stiffness_matrix(group.elements.params["c0"]).toarray() / m_l2
        k_ca = group.elements.stiffness_matrix(group.elements.params["c_alpha"]).toarray() / m_l2
    else:
        k_c0 = np.zeros((n, n))
        k_ca = np.zeros((n, n))
    k_el_matrix = k_spring + k_c0
    if n == 1:
        k_el, k_cr = float(k_el_matrix[0, 0]), float(k_ca[0, 0])
        values = np.array([1.0 if (k_el > 0 or k_cr > 0) else 0.0])
        vectors = np.ones((1, 1))
        if values[0] == 0.0:
            k_el = k_cr = 0.0
        b_s = np.array([w0t2 + float(k_el_matrix[0, 0])])
        a_s = np.array([float(k_ca[0, 0])])
    else:
        lap = path_laplacian(n)
        k_el = _multiple_of(k_el_matrix, lap)
        k_cr = _multiple_of(k_ca, lap)
        if k_el is None or k_cr is None:
            raise _refuse(
                "the links are not those of a homogeneous free chain (arms or parameters differ from link to link, "
                "a wall link, or a link other than k-(k+1)), so the modes of L do not decouple it",
                "modal",
            )
        values, vectors = laplacian_modes(n)
        values[0] = 0.0
        b_s = w0t2 + values * k_el
        a_s = values * k_cr
        a_s[np.abs(a_s) <= 1e-14 * max(float(np.max(np.abs(a_s))), 1e-300)] = 0.0
    xi0 = vectors.T @ model.initial_angle
    xiv = vectors.T @ model.initial_velocity
    return SeriesPlan(
        n=n,
        alpha=None if group is None else float(group.alpha),
        derivative=RIEMANN_LIOUVILLE if group is None else group.derivative,
        shapes=vectors,
        eigenvalues=values,
        a=a_s,
        b=b_s,
        xi0=xi0,
        xiv=xiv,
        w0t2=w0t2,
        k_elastic=float(k_el),
        k_creep=float(k_cr),
    )


def refusal(model: Model) -> str | None:
    """Why the series cannot pose ``model`` (None when it can); the cost is judged by :func:`solve`."""
    try:
        decompose(model)
    except SeriesRefusal as err:
        return str(err)
    return None


def _distinct_creep_modes(plan: SeriesPlan) -> dict[tuple[float, float], list[int]]:
    groups: dict[tuple[float, float], list[int]] = {}
    for s in range(plan.n):
        if plan.a[s] > 0:
            groups.setdefault((float(plan.a[s]), float(plan.b[s])), []).append(s)
    return groups


def estimate_cost(model: Model, times: np.ndarray, tolerance: float = 1e-10) -> dict:
    """The work the series needs for ``model`` at ``times``: per creeping mode and in total.

    Keys: ``digits`` (largest working precision, decimal), ``terms`` (most series terms summed at
    one anchor), ``coefficients`` (series coefficients computed), ``anchors``,
    ``estimated_seconds``, ``modes`` (per-mode dicts). Raises :class:`SeriesRefusal` when the model
    cannot be posed.
    """
    plan = decompose(model)
    t = _check_times(times)
    eps = _eps(tolerance)
    per_mode = []
    if t.size and t.max() > 0:
        for (a, b), modes in _distinct_creep_modes(plan).items():
            info = _ModeSeries(plan.alpha, a, b).estimate(t, eps / max(1.0, b))
            info["modes"] = modes
            per_mode.append(info)
    return {
        "digits": max((m["digits"] for m in per_mode), default=0),
        "terms": max((m["terms"] or 0 for m in per_mode), default=0),
        "coefficients": sum(m["coefficients"] or 0 for m in per_mode),
        "anchors": sum(m["anchors"] or 0 for m in per_mode),
        "estimated_seconds": sum(m["estimated_seconds"] for m in per_mode),
        "rough": any(m["rough"] for m in per_mode),
        "modes": per_mode,
    }


def solve(model: Model, times: np.ndarray, tolerance: float = 1e-10, max_seconds: float = MAX_SECONDS, counters: dict | None = None):
    """Angles and velocities of a homogeneous creep chain by the series, mode by mode.

    Returns ``(q (nt, n), v (nt, n), T1 (n_modes, nt), T1tilde (n_modes, nt))``; mode s is column s
    of ``decompose(model).shapes``. Mode functions are summed to ``1e-2 * tolerance`` absolute,
    so ``|q - q_exact| <~ tolerance * (|q0| + |v0|)``. Refuses (:class:`SeriesRefusal`) models it
    cannot pose and runs estimated above ``max_seconds``.
    """
    plan = decompose(model)
    t = _check_times(times)
    cost = estimate_cost(model, t, tolerance)
    if cost["estimated_seconds"] > max_seconds:
        raise _refuse(
            f"the series would need about {cost['estimated_seconds']:.0f} s here "
            f"({cost['digits']} digits" + ("" if cost["rough"] else f", {cost['terms']} terms per anchor")
            + f"; limit {max_seconds:g} s)",
            "modal",
        )
    eps = _eps(tolerance)
    n, nt = plan.n, t.size
    t1 = np.empty((n, nt))
    t1t = np.empty((n, nt))
    d1 = np.empty((n, nt))
    d1t = np.empty((n, nt))
    runs: list = []
    done: dict[tuple[float, float], int] = {}
    clock = _time.perf_counter()
    for s in range(n):
        key = (float(plan.a[s]), float(plan.b[s]))
        if key in done:
            k = done[key]
            t1[s], t1t[s], d1[s], d1t[s] = t1[k], t1t[k], d1[k], d1t[k]
            continue
        alpha = plan.alpha if plan.alpha is not None else 0.5  # (no creep: every mode has a = 0)
        t1[s], t1t[s], d1[s], d1t[s] = _mode_functions(alpha, key[0], key[1], t, eps, plan.derivative, runs)
        done[key] = s
    xi = plan.xi0[:, None] * t1 + plan.xiv[:, None] * t1t
    dxi = plan.xi0[:, None] * d1 + plan.xiv[:, None] * d1t
    q = (plan.shapes @ xi).T
    v = (plan.shapes @ dxi).T
    if counters is not None:
        counters.update(
            seconds=_time.perf_counter() - clock,
            estimated_seconds=cost["estimated_seconds"],
            digits=cost["digits"],
            terms=cost["terms"],
            mode_runs=runs,
        )
    return q, v, t1, t1t
