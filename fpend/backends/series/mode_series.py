"""One mode's series summed by anchored Taylor expansions in fixed-point big integers.

Part of :mod:`fpend.backends.series`; the method is described in the package docstring.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Iterator
from typing import Protocol

import numpy as np
from scipy.special import gammaln

from ...errors import NumericalError
from .coefficients import (
    _coefficients,
    _direct_float,
    _screen,
    _signed_man_exp,
    _taylor_plan,
    _Terms,
    _to_float,
)
from .common import _LN2, MAX_SECONDS
from .poles import growth_rate, principal_poles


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

    def _plan_anchors(self, times: np.ndarray | SortedTimes, eps: float):
        """Anchors (t0, H) covering the (sorted) times beyond the direct region, walked chunk by
        chunk (an anchor covers every time up to t0 + H, whichever chunk it lies in)."""
        n_taylor, c, t_direct = self._setup(eps)
        source = _sorted_times(times)
        out = []
        covered = t_direct
        for chunk in source.chunks():
            i = int(np.searchsorted(chunk, covered, side="right"))
            while i < chunk.size:
                start = float(chunk[i])
                t0, h = _anchor_place(start, source.last, self._h_nominal(start, eps, n_taylor, c))
                out.append((t0, h))
                covered = t0 + h
                i = int(np.searchsorted(chunk, covered, side="right"))
        return out, n_taylor, t_direct

    # ---- estimates -------------------------------------------------------------------------
    def estimate(self, times: np.ndarray | SortedTimes, eps: float) -> dict:
        """Digits, terms, anchors and seconds the evaluation at ``times`` will take (no big-number work).

        Far beyond what the back end would run (r t_end in the thousands) the answer is a rough
        extrapolation instead, so that refusing stays cheap.
        """
        times = _sorted_times(times)
        t_max = max(times.last, 0.0) if len(times) else 0.0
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
        """(4, nt): G, G', G'', G''' at ``times`` (any order) to about ``eps`` absolute."""
        times = np.asarray(times, dtype=float)
        out = np.zeros((4, times.size))
        if times.size == 0:
            return out
        order = np.argsort(times, kind="stable")
        out[:, order] = np.concatenate(list(self.walk(_ArrayTimes(times[order]), eps)), axis=1)
        return out

    def walk(self, times: SortedTimes, eps: float) -> Iterator[np.ndarray]:
        """G, G', G'', G''' chunk by chunk of ``times``, (4, k) per chunk: the same values as one
        call over all the times. The coefficients and their precision are planned once over the
        whole grid; an anchor's expansion then serves every time it covers, in whichever chunk,
        so the memory is that of one chunk and the work that of the whole grid."""
        clock = _time.perf_counter()
        anchors, n_taylor, t_direct = self._plan_anchors(times, eps)
        t_big = max([t0 + h for t0, h in anchors] + [times.last, t_direct, 1e-3])
        terms = _screen(self.alpha, self.a, self.b, t_big, self._log_thr(eps, 10**5) - 5.0)
        # precision of the coefficients: the largest term at the largest anchor
        prec = 64
        for t0, h in anchors:
            sel = self._select(terms, t0, h, eps)
            prec = max(prec, self._anchor_bits(terms, sel, t0, h, eps, n_taylor)[1])
        _coefficients(terms, self.alpha, self.a, self.b, prec + 16)
        t_ref = times.last_at_most(t_direct)
        if t_ref is not None:
            t_ref = t_ref or 1.0
            sel = self._select(terms, t_ref, 0.0, eps)  # terms and 3 derivatives peak at t_ref
            mant, expo = self._values_at(terms, sel, t_ref, 64)
            direct_values = np.array([_to_float(m, x) for m, x in zip(mant, expo, strict=True)])
            direct_powers = terms.e[sel] + 2.0
        stats = {"anchors": 0, "retries": 0, "max_terms": 0, "max_digits": 0}
        self.counters = {"seconds": 0.0, "coefficients": terms.count, "coefficient_bits": prec + 16,
                         "direct_points": 0, **stats}
        n_taylor, c, _ = self._setup(eps)
        scale = 1.0
        current = None  # (coef, t0, h, right) of the anchor in use, carried from chunk to chunk
        for ts in times.chunks():
            result = np.zeros((4, ts.size))
            i = int(np.searchsorted(ts, t_direct, side="right"))
            for lo in range(0, i, _DIRECT_ROWS):  # (rows x terms) temporaries, a few MiB at a time
                hi = min(lo + _DIRECT_ROWS, i)
                result[:, lo:hi] = _direct_float(direct_values, direct_powers, t_ref, ts[lo:hi])
            self.counters["direct_points"] += i
            while i < ts.size:
                start = float(ts[i])
                if current is not None and start <= current[3]:
                    coef, t0, h, right = current
                    stop = int(np.searchsorted(ts, right, side="right"))
                else:
                    t0, h = _anchor_place(start, times.last, self._h_nominal(start, eps, n_taylor, c), scale)
                    coef, theta = self._anchor(terms, t0, h, eps, n_taylor, stats)
                    if theta < 1.0 and t0 - theta * h > start * (1 + 1e-15):
                        # the expansion does not reach back to start: a smaller interval, from start again
                        stats["retries"] += 1
                        scale *= max(theta * 0.8, 0.05)
                        if scale < 1e-6:
                            raise NumericalError("series back end: the Taylor expansion of the series does not converge")
                        continue
                    right = t0 + theta * h
                    current = (coef, t0, h, right)
                    # a new anchor always takes its first time (theta may leave it a rounding outside)
                    stop = max(int(np.searchsorted(ts, right, side="right")), i + 1)
                    scale = min(1.0, scale * 1.5) if theta >= 1.0 else scale * theta
                result[:, i:stop] = _taylor_eval(coef, (ts[i:stop] - t0) / h, h)
                i = stop
            self.counters.update(stats)
            self.counters["seconds"] = _time.perf_counter() - clock
            yield result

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
        mant = [pm[k] * ym[j] * g for k, j, g in zip(ks_l, js_l, gm, strict=True)]
        expo = [px[k] + yx[j] + x for k, j, x in zip(ks_l, js_l, gx, strict=True)]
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
        v = [_shift(m, x + qa) for m, x in zip(mant, expo, strict=True)]
        middle = _time.perf_counter()
        stats["seconds_terms"] = stats.get("seconds_terms", 0.0) + middle - clock
        # falling factorial moments F_n = sum v (e + 2)_n, with e + 2 = E / 2^s exactly. Each step
        # also divides by 2^sigma_n ~ (n + 1) t0 / h (a power of two, tracked exactly), so the
        # integers stay the size of the Taylor coefficients instead of growing like e^n.
        A, den = float(self.alpha).as_integer_ratio()
        s = den.bit_length() - 1
        one_s = 1 << s
        e0 = [(2 * k + 2) * one_s - j * A for k, j in zip(ks_l, js_l, strict=True)]
        moments, scales = [], []
        total = 0  # F_n = moments[n] * 2^total
        for n in range(n_taylor):
            moments.append(sum(v))
            scales.append(total)
            if n + 1 < n_taylor:
                sigma = max(0, int(math.floor(math.log2((n + 1) * t0 / h))))
                off, sh = n * one_s, s + sigma
                v = [(x * (e - off)) >> sh for x, e in zip(v, e0, strict=True)]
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


_DIRECT_ROWS = 4096  # times per block of the direct float64 sum (a rows x terms temporary)


class SortedTimes(Protocol):
    """Sorted times handed out in consecutive chunks (:class:`fpend.backends.grid.OutputGrid`
    is one): ``chunks()`` may be walked more than once; ``last`` is the largest time."""

    @property
    def last(self) -> float: ...

    def __len__(self) -> int: ...

    def chunks(self) -> Iterator[np.ndarray]: ...

    def last_at_most(self, bound: float) -> float | None: ...


class _ArrayTimes:
    """A sorted array as :class:`SortedTimes` (one chunk)."""

    def __init__(self, times: np.ndarray) -> None:
        self.times = times

    @property
    def last(self) -> float:
        return float(self.times[-1]) if self.times.size else 0.0

    def __len__(self) -> int:
        return int(self.times.size)

    def chunks(self) -> Iterator[np.ndarray]:
        return iter([self.times])

    def last_at_most(self, bound: float) -> float | None:
        index = int(np.searchsorted(self.times, bound, side="right"))
        return float(self.times[index - 1]) if index else None


def _sorted_times(times: np.ndarray | SortedTimes) -> SortedTimes:
    if hasattr(times, "chunks"):
        return times  # type: ignore[return-value]
    return _ArrayTimes(np.sort(np.asarray(times, dtype=float).reshape(-1)))
