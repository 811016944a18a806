"""The creeping mode functions T1, T1~ (closed forms at alpha -> 0, 1) and the creep-mode surface.

Part of :mod:`fpend.backends.series`; the method is described in the package docstring.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from .common import _EPS_FLOOR, CAPUTO, DEFINITIONS, RIEMANN_LIOUVILLE, _refuse
from .mode_series import SortedTimes, _ArrayTimes, _ModeSeries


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
    order = np.argsort(np.asarray(times, dtype=float).reshape(-1), kind="stable")
    sorted_times = _ArrayTimes(np.asarray(times, dtype=float).reshape(-1)[order])
    values = next(iter(_mode_walk(alpha, a, b, sorted_times, eps, derivative, counters)), None)
    out = tuple(np.empty(order.size) for _ in range(4))
    if values is not None:
        for target, value in zip(out, values, strict=True):
            target[order] = value
    return out


def _mode_walk(alpha: float, a: float, b: float, times: SortedTimes, eps: float, derivative: str,
               counters: list | None = None) -> Iterator[tuple[np.ndarray, ...]]:
    """:func:`_mode_functions` chunk by chunk of the sorted ``times``: (T1, T1~, T1', T1~') per chunk."""
    if derivative not in DEFINITIONS:
        raise ValueError(f"derivative must be one of {DEFINITIONS}")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1], got {alpha}")
    if a == 0.0 or alpha in (0.0, 1.0):
        for chunk in times.chunks():
            if a == 0.0:
                yield _closed_harmonic(b, chunk)
            elif alpha == 0.0:
                yield _closed_stiff(a, b, chunk, derivative)
            else:
                yield _closed_damped(a, b, chunk, derivative)
        return
    _require_mpmath()
    series = _ModeSeries(alpha, a, b)
    walk = series.walk(times, eps / max(1.0, b))
    first = True
    for g in walk:
        if first and counters is not None:
            counters.append(series.counters)  # the walk updates it in place
        first = False
        t1tilde, d_t1tilde = g[1], g[2]
        if derivative == CAPUTO:
            t1, d_t1 = 1.0 - b * g[0], -b * g[1]
        else:
            t1, d_t1 = g[2], g[3]
        yield t1, t1tilde, d_t1, d_t1tilde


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
    ``(T1, T1tilde, dT1/dt, dT1tilde/dt)``. ``derivative`` is "riemann-liouville" ([H1]'s) or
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
    """[H1]'s Figs. 4/5 (docs/MODEL.md §4): T1(t, alpha) and T1~(t, alpha) for a = kinetic_ratio * b.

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


def creep_mode_surface_rows(
    alphas: np.ndarray,
    kinetic_ratio: float,
    times: SortedTimes,
    b: float = 1.0,
    tolerance: float = 1e-10,
    *,
    derivative: str = RIEMANN_LIOUVILLE,
) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
    """:func:`creep_mode_surface` piece by piece, for grids too long to hold: yields
    ``(alpha index, first time index, T1 piece, T1~ piece)``, alpha by alpha and, within one
    alpha, chunk by chunk of the sorted ``times`` (an :class:`~fpend.backends.grid.OutputGrid`)."""
    al = np.asarray(alphas, dtype=float).reshape(-1)
    if np.any((al < 0) | (al > 1)):
        raise ValueError("alphas must lie in [0, 1]")
    a = float(kinetic_ratio) * float(b)
    eps = _eps(tolerance)
    for i, alpha in enumerate(al):
        start = 0
        for t1, t1t, _, _ in _mode_walk(float(alpha), a, float(b), times, eps, derivative):
            yield i, start, t1, t1t
            start += t1.size


# ============================================================================ chains


