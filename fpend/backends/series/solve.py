"""Cost estimate and solve of the series back end.

Part of :mod:`fpend.backends.series`; the method is described in the package docstring.
"""

from __future__ import annotations

import time as _time
from collections.abc import Iterator

import numpy as np

from ...model import Model
from .common import MAX_SECONDS, _refuse
from .mode_series import SortedTimes, _ArrayTimes, _ModeSeries, _sorted_times
from .modes import _check_times, _eps, _mode_walk
from .plan import SeriesPlan, decompose


def _distinct_creep_modes(plan: SeriesPlan) -> dict[tuple[float, float], list[int]]:
    groups: dict[tuple[float, float], list[int]] = {}
    for s in range(plan.n):
        if plan.a[s] > 0:
            groups.setdefault((float(plan.a[s]), float(plan.b[s])), []).append(s)
    return groups


def estimate_cost(model: Model, times: np.ndarray | SortedTimes, tolerance: float = 1e-10) -> dict:
    """The work the series needs for ``model`` at ``times``: per creeping mode and in total.

    Keys: ``digits`` (largest working precision, decimal), ``terms`` (most series terms summed at
    one anchor), ``coefficients`` (series coefficients computed), ``anchors``,
    ``estimated_seconds``, ``modes`` (per-mode dicts). Raises :class:`SeriesRefusal` when the model
    cannot be posed.
    """
    plan = decompose(model)
    t = _sorted_times(times if hasattr(times, "chunks") else _check_times(times))
    eps = _eps(tolerance)
    per_mode = []
    if len(t) and t.last > 0:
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
    cannot pose and runs estimated above ``max_seconds``. :func:`solve_chunks` is the same solve
    handed out chunk by chunk of a sorted grid.
    """
    t = _check_times(times)
    order = np.argsort(t, kind="stable")
    n = decompose(model).n
    q, v = np.empty((t.size, n)), np.empty((t.size, n))
    t1, t1t = np.empty((n, t.size)), np.empty((n, t.size))
    for _, q_c, v_c, t1_c, t1t_c in solve_chunks(model, _ArrayTimes(t[order]), tolerance, max_seconds, counters):
        q[order], v[order], t1[:, order], t1t[:, order] = q_c, v_c, t1_c, t1t_c
    return q, v, t1, t1t


def solve_chunks(model: Model, times: SortedTimes, tolerance: float = 1e-10, max_seconds: float = MAX_SECONDS,
                 counters: dict | None = None) -> Iterator[tuple[np.ndarray, ...]]:
    """:func:`solve` over sorted ``times`` given in chunks (an :class:`~fpend.backends.grid.OutputGrid`):
    yields ``(times, q, v, T1, T1tilde)`` per chunk, so the memory does not grow with the number
    of times; the cost check and the series' plan cover the whole grid before the first chunk."""
    plan = decompose(model)
    cost = estimate_cost(model, times, tolerance)
    if cost["estimated_seconds"] > max_seconds:
        raise _refuse(
            f"the series would need about {cost['estimated_seconds']:.0f} s here "
            f"({cost['digits']} digits" + ("" if cost["rough"] else f", {cost['terms']} terms per anchor")
            + f"; limit {max_seconds:g} s)",
            "modal",
        )
    eps = _eps(tolerance)
    n = plan.n
    runs: list = []
    walks: dict[tuple[float, float], Iterator] = {}  # one per distinct (a, b): equal modes share it
    alpha = plan.alpha if plan.alpha is not None else 0.5  # (no creep: every mode has a = 0)
    for s in range(n):
        key = (float(plan.a[s]), float(plan.b[s]))
        if key not in walks:
            walks[key] = _mode_walk(alpha, key[0], key[1], times, eps, plan.derivative, runs)
    seconds = 0.0  # the solve's own time, not the consumer's between chunks
    for ts in times.chunks():
        clock = _time.perf_counter()
        values = {key: next(walk) for key, walk in walks.items()}
        t1 = np.empty((n, ts.size))
        t1t, d1, d1t = np.empty_like(t1), np.empty_like(t1), np.empty_like(t1)
        for s in range(n):
            t1[s], t1t[s], d1[s], d1t[s] = values[(float(plan.a[s]), float(plan.b[s]))]
        xi = plan.xi0[:, None] * t1 + plan.xiv[:, None] * t1t
        dxi = plan.xi0[:, None] * d1 + plan.xiv[:, None] * d1t
        q, v = (plan.shapes @ xi).T, (plan.shapes @ dxi).T
        seconds += _time.perf_counter() - clock
        yield ts, q, v, t1, t1t
    if counters is not None:
        counters.update(
            seconds=seconds,
            estimated_seconds=cost["estimated_seconds"],
            digits=cost["digits"],
            terms=cost["terms"],
            mode_runs=runs,
        )
