"""The time stepper's scheme as a matrix, for small memory-free linear models (docs/NUMERICS.md,
"Small linear models: the step as a matrix").

For a linear time-invariant model without memory, loads or massless nodes, one step of
:class:`fpend.backends.timestep.TimeStepper` (docs/MODEL.md §3: trapezoidal rule on the integrated
equation of motion) is the linear map

    dq = F^-1 (2 M v0 - h K q0),   F = 2M/h + C + h/2 K,
    q1 = q0 + dq,                  v1 = 2 dq / h - v0,

so ``(q1, v1) = P_h (q0, v0)`` with a constant 2n x 2n matrix ``P_h``. A segment of ``count``
equal steps is ``P_h^count`` (formed by repeated squaring), and the run is one small matrix-vector
product per output row. It is the same scheme as the compiled loop (the numbers agree to rounding),
without loading numba: for the small models where the loop's work is a few milliseconds, loading
the compiled kernel (about 0.3-0.5 s) would dominate the whole command.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..model import Model
from .step_plan import plan_segments, plan_steps

MAX_COORDINATES = 32  # angles: above this the banded compiled loop is cheaper per step than a dense 2n x 2n product

Chunk = tuple[np.ndarray, np.ndarray, np.ndarray]


def propagator_applies(model: Model, options) -> bool:
    """Small (at most MAX_COORDINATES angles), linear, time-invariant, memory-free, planar models
    without massless nodes, loads or energy output: the step is a constant matrix."""
    if not (model.is_linear and not model.has_memory and not model.has_excitation and not model.nodes
            and model.geometry == "small" and model.motion == "planar" and model.spherical is None
            and not options.energy and not options.elements and 0 < model.n <= MAX_COORDINATES):
        return False
    return not np.any(model.conservative_moments(np.zeros(model.dof), dense=True) != 0.0)  # f(q) = -K q, no offset


def step_matrix(model: Model, h: float) -> np.ndarray:
    """P_h of the module docstring: (q1, v1) = P_h (q0, v0) for one step of size h."""
    n = model.n
    inertia = np.asarray(model.coordinate_inertia, dtype=float)
    stiffness = model.conservative_tangent(np.zeros(n), dense=True)  # dense: no scipy.sparse to import
    damping = model.damping_matrix(dense=True)
    lhs = np.diag(2.0 * inertia / h) + damping + 0.5 * h * stiffness
    # [A B] = F^-1 [-h K, 2M]: dq = A q0 + B v0
    ab = np.linalg.solve(lhs, np.hstack((-h * stiffness, np.diag(2.0 * inertia))))
    a, b = ab[:, :n], ab[:, n:]
    p = np.empty((2 * n, 2 * n))
    p[:n, :n] = np.eye(n) + a
    p[:n, n:] = b
    p[n:, :n] = (2.0 / h) * a
    p[n:, n:] = (2.0 / h) * b - np.eye(n)
    return p


def _power(matrix: np.ndarray, count: int) -> np.ndarray:
    """matrix^count by repeated squaring (count >= 1)."""
    result = None
    base = matrix
    while count:
        if count & 1:
            result = base if result is None else result @ base
        count >>= 1
        if count:
            base = base @ base
    assert result is not None
    return result


def propagator_chunks(model: Model, options, counters: dict, progress=None, chunk_rows: int = 4096) -> Iterator[Chunk]:
    """Output rows of the run (as :func:`fpend.backends.timestep.run_chunks`), one product per
    segment of equal steps (:func:`fpend.backends.grid.step_segments`)."""
    outputs, layer, min_step = plan_steps(model, options)
    n = model.n
    state = np.concatenate((np.asarray(model.initial_coordinates, dtype=float),
                            np.asarray(model.initial_rates, dtype=float)))
    yield np.array([0.0]), state[None, :n].copy(), state[None, n:].copy()
    single: dict[float, np.ndarray] = {}
    powers: dict[tuple[float, int], np.ndarray] = {}
    times: list[float] = []
    rows: list[np.ndarray] = []
    steps = 0
    report_every = max(1, chunk_rows // 4)
    for t_segment, h, count, is_output in plan_segments(options, outputs, layer):
        matrix = powers.get((h, count))
        if matrix is None:
            if h not in single:
                single[h] = step_matrix(model, h)
            matrix = _power(single[h], count)
            if len(powers) > 16:
                powers.clear()
            powers[(h, count)] = matrix
        state = matrix @ state
        steps += count
        counters["steps"] = float(steps)  # kept current: an abandoned controlled run is still counted
        if not np.isfinite(state).all():  # the array method: a third of np.all's cost per row
            from ..errors import NumericalError

            raise NumericalError(f"the solution diverged (non-finite angles) at t = {t_segment:.6g} s")
        if is_output:
            times.append(t_segment)
            rows.append(state)
            if len(rows) == chunk_rows:
                yield _stack(times, rows, n)
                times, rows = [], []
            if progress is not None and len(rows) % report_every == 0:
                progress(t_segment)
    if rows:
        yield _stack(times, rows, n)
    counters.update(steps=float(steps), min_step=float(min_step))


def _stack(times: list[float], rows: list[np.ndarray], n: int) -> Chunk:
    block = np.array(rows)
    return np.array(times), block[:, :n].copy(), block[:, n:].copy()
