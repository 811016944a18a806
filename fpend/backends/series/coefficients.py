"""The double-sum coefficients g_kj in exact-integer floating point, screened in float64 first.

Part of :mod:`fpend.backends.series`; the method is described in the package docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaln

from .common import _refuse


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
        for lo, hi in zip(starts, ends, strict=True):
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


