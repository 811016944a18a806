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
    # (memory first: the cheapest test, and the one that rules out the models a sweep of creep
    # chains prepares at every point, before the linearity's look at every spring)
    if not (not model.has_memory and model.is_linear and not model.has_excitation and not model.nodes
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
    segment of equal steps (:func:`fpend.backends.grid.step_segments`).

    The segments' states are checked finite once per chunk, before it is handed on: a run that
    diverges is refused at the first segment whose state is not finite, with the steps up to it
    counted, as a check after every segment refuses it (only the segments after it, to the end of
    their chunk, are computed in vain).
    """
    outputs, layer, min_step = plan_steps(model, options)
    n = model.n
    state = np.concatenate((np.asarray(model.initial_coordinates, dtype=float),
                            np.asarray(model.initial_rates, dtype=float)))
    yield np.array([0.0]), state[None, :n].copy(), state[None, n:].copy()
    single: dict[float, np.ndarray] = {}
    powers: dict[tuple[float, int], np.ndarray] = {}
    key: tuple[float, int] | None = None
    matrix = state  # replaced at the first segment
    # every segment of the chunk being gathered: its state, end time, output flag, steps up to it
    states: list[np.ndarray] = []
    ends: list[float] = []
    is_row: list[bool] = []
    taken: list[int] = []
    rows = 0
    steps = 0
    report_every = max(1, chunk_rows // 4)
    for t_segment, h, count, is_output in plan_segments(options, outputs, layer):
        if key != (h, count):
            key = (h, count)
            matrix = powers.get(key)
            if matrix is None:
                if h not in single:
                    single[h] = step_matrix(model, h)
                matrix = _power(single[h], count)
                if len(powers) > 16:
                    powers.clear()
                powers[key] = matrix
        state = matrix @ state
        steps += count
        states.append(state)
        ends.append(t_segment)
        is_row.append(is_output)
        taken.append(steps)
        if is_output:
            rows += 1
            if rows == chunk_rows:
                yield _checked_rows(states, ends, is_row, taken, n, counters)
                states, ends, is_row, taken, rows = [], [], [], [], 0
            if progress is not None and rows % report_every == 0:
                progress(t_segment)
    if states:
        chunk = _checked_rows(states, ends, is_row, taken, n, counters)
        if rows:
            yield chunk
    counters.update(steps=float(steps), min_step=float(min_step))


def _checked_rows(states: list[np.ndarray], ends: list[float], is_row: list[bool], taken: list[int], n: int,
                  counters: dict) -> Chunk:
    """The output rows among the segments ``states``, once all are finite; else the divergence
    error at the first that is not (``counters["steps"]``: the steps up to it, as the run's)."""
    block = np.array(states)
    finite = np.isfinite(block).all(axis=1)  # one check of the chunk, not one per segment
    if not finite.all():
        from ..errors import NumericalError

        first = int(np.argmin(finite))
        counters["steps"] = float(taken[first])
        raise NumericalError(f"the solution diverged (non-finite angles) at t = {ends[first]:.6g} s")
    counters["steps"] = float(taken[-1])  # kept current: an abandoned controlled run is still counted
    if not all(is_row):
        block = block[np.array(is_row)]
        ends = [t for t, out in zip(ends, is_row, strict=True) if out]
    return np.array(ends), block[:, :n].copy(), block[:, n:].copy()
