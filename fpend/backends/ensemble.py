"""Ensembles of sample paths for random temperatures and loads (README.md "Ensembles").

All paths advance together in one compiled call per batch of steps (:mod:`.ensemble_kernel`),
with the time-function values of every path and step drawn beforehand by
:class:`fpend.backends.excitation.Excitation` from one seeded generator (so the same seed gives
the same bits). Batches are sized so that the drawn values and the stored rows stay within a few
MiB whatever the number of paths. Statistics over the paths (mean, mean square and its standard
error) are computed per output row, batch by batch: with a ``rows`` sink each batch's rows go to
it and are not kept (``fpend simulate`` streams them to the file, so memory does not grow with the
output times), else they are gathered into the result. For stochastic stability the energy of
every path is kept as well (docs/NUMERICS.md, "Random temperatures").
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from ..errors import NumericalError
from ..model import Model, frozen, linearized
from . import ensemble_kernel, kernel
from .compiled import KernelState
from .excitation import Excitation
from .grid import OutputGrid, output_times, step_segments
from .step_plan import NEWTON_MAX_ITERATIONS, NEWTON_TOLERANCE, StepperOptions

BATCH_VALUES = 1 << 19  # time-function values drawn per batch (x 2 arrays x 8 bytes)
BATCH_ROWS_BYTES = 1 << 22


def refusal(model: Model) -> str | None:
    """Why the ensemble loop cannot run ``model`` (None when it can)."""
    from .linsolve import BANDED_LIMIT

    if model.nodes or model.geometry != "small" or model.motion != "planar":
        return "ensembles take planar small-angle models without massless nodes (the others are not implemented yet)"
    if model.has_memory:
        return "ensembles take models without hereditary or creep elements (their per-path memory is not implemented)"
    if model.bandwidth() > BANDED_LIMIT:
        return f"ensembles take link bands up to {BANDED_LIMIT}"
    return None


@dataclass
class EnsembleResult:
    """Statistics over the paths at the output times, the first path, optionally every path's energy."""

    time: np.ndarray
    mean: np.ndarray  # (time, pendulum)
    mean_square: np.ndarray
    mean_square_stderr: np.ndarray
    first_angle: np.ndarray
    first_velocity: np.ndarray
    energy: np.ndarray | None  # (time, path)
    steps: int
    peak: np.ndarray | None = None  # (path, pendulum): max |angle| over the late window


@dataclass(frozen=True)
class EnsembleRows:
    """Consecutive output rows ``start:start + len(time)`` of an ensemble run, as they are done:
    the statistics over the paths (time, pendulum) and the first path's state."""

    start: int
    time: np.ndarray
    mean: np.ndarray
    mean_square: np.ndarray
    mean_square_stderr: np.ndarray
    first_angle: np.ndarray
    first_velocity: np.ndarray


def _batches(segments: Iterable[tuple[float, float, int, bool]], max_steps: int, max_rows: int):
    """Group segments (split where longer than max_steps) into batches of at most max_steps
    steps and max_rows outputs; every piece carries its start time."""
    batch: list[tuple[float, float, int, bool]] = []  # (t_start, h, count, is_output)
    steps = rows = 0
    t = 0.0
    for t_end, h, count, is_output in segments:
        done = 0
        while done < count:
            take = min(count - done, max_steps - steps)
            last = done + take == count
            batch.append((t + done * h, h, take, bool(is_output and last)))
            steps += take
            rows += int(is_output and last)
            done += take
            if steps >= max_steps or rows >= max_rows:
                yield batch
                batch, steps, rows = [], 0, 0
        t = t_end
    if batch:
        yield batch


def energy_weights(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """(inertia, K) of the energy ``E = 1/2 (v^T I v + q^T K q)`` of the linearized model at its
    reference temperature; identity weights where K is not positive definite."""
    lin = frozen(linearized(model))
    stiffness = lin.momentary_stiffness_matrix().toarray()
    if np.min(np.linalg.eigvalsh(stiffness)) <= 0.0:
        return np.ones(model.n), np.eye(model.n)
    return lin.inertia, stiffness


class PerPathFunctions:
    """Deterministic time functions that differ from path to path (a frequency sweep: path p sees
    ``functions[p]``); the same ``steps`` interface as :class:`Excitation`."""

    def __init__(self, functions: list[list]) -> None:
        self.functions = functions

    def steps(self, t0: np.ndarray, hs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        left = np.array([[f.value(t0) for f in path] for path in self.functions]).transpose(2, 1, 0)
        right = np.array([[f.value(t0 + hs) for f in path] for path in self.functions]).transpose(2, 1, 0)
        return left, right


def run_ensemble(
    model: Model, options: StepperOptions, paths: int, keep_energy: bool = False,
    progress: Callable[[float], None] | None = None, excitation=None, peak_from: float | None = None,
    rows: Callable[[EnsembleRows], None] | None = None,
) -> EnsembleResult:
    """Run ``paths`` sample paths from the model's initial state to t_end (see module doc).

    ``excitation`` (default: the model's own time functions, seeded) gives the values per path;
    with ``peak_from`` the result's ``peak`` holds max |angle| of every path over t >= peak_from.
    With ``rows``, the statistics and the first path go to it block by block of output rows, and
    the result's ``mean``, ``mean_square``, ``mean_square_stderr``, ``first_angle`` and
    ``first_velocity`` are empty (0 rows); the same bits either way."""
    reason = refusal(model)
    if reason:
        raise ValueError(reason)
    state = KernelState(model, options, options.dt)
    excitation = excitation if excitation is not None else Excitation(model, options.seed, paths)
    n = model.n
    outputs = output_times(options.t_end, options.output_dt)
    # planned chunk by chunk of output rows (OutputGrid), never held whole; the same segments
    segments = step_segments(options.t_end, options.dt, OutputGrid(options.t_end, options.output_dt), None, 1)
    functions = max(len(model.functions), 1)
    max_steps = max(1, BATCH_VALUES // (functions * paths))
    max_rows = max(1, BATCH_ROWS_BYTES // (16 * n * paths))
    k_band = None
    if model.is_linear:
        # constant stiffness: linear gravity, springs and the thermo cT part (the rest per path)
        from .linsolve import to_symmetric_banded

        stiffness = model.conservative_tangent(np.zeros(n)) + model.thermo.stiffness_matrix(model.thermo.params["stiffness"])
        k_band = to_symmetric_banded(stiffness.tocsr(), state.w)
    q_all = np.tile(state.q, (paths, 1))
    v_all = np.tile(state.v, (paths, 1))
    stats = _Accumulator(model, keep_energy, outputs, rows)
    peak = np.zeros((paths, n))
    rows_done = 1  # the row at t = 0
    stats.add(q_all[None], v_all[None])
    steps = 0
    for batch in _batches(segments, max_steps, max_rows):
        t0 = np.array([b[0] for b in batch])
        seg_h = np.array([b[1] for b in batch])
        seg_count = np.array([b[2] for b in batch], dtype=np.int64)
        seg_output = np.array([b[3] for b in batch], dtype=np.bool_)
        hs = np.repeat(seg_h, seg_count)
        offsets = np.arange(hs.size) - np.repeat(np.cumsum(seg_count) - seg_count, seg_count)
        left, right = excitation.steps(np.repeat(t0, seg_count) + offsets * hs, hs)
        fn_left = np.ascontiguousarray(left)  # (steps, functions, paths)
        fn_right = fn_left if right is left else np.ascontiguousarray(right)
        count = int(seg_output.sum())  # output rows in this batch
        out_q = np.empty((max(count, 1), paths, n))
        out_v = np.empty((max(count, 1), paths, n))
        if k_band is not None:
            code, path, seg = ensemble_kernel.run_paths_linear(
                seg_h, seg_count, seg_output, q_all, v_all, state.inertia, k_band, state.c_band, state.w,
                fn_left, fn_right, state.th_i, state.th_j, state.th_arm, state.th_c, state.th_a, state.th_l0,
                state.th_f, state.ld_p, state.ld_f, out_q, out_v,
            )
        else:
            code, path, seg = ensemble_kernel.run_paths(
                seg_h, seg_count, seg_output, q_all, v_all, state.inertia, state.g_moment, state.exact_gravity,
                state.s_i, state.s_j, state.s_arm, state.s_c, state.s_eps, state.c_band, state.w,
                NEWTON_TOLERANCE, NEWTON_MAX_ITERATIONS, fn_left, fn_right,
                state.th_i, state.th_j, state.th_arm, state.th_c, state.th_a, state.th_l0, state.th_f, state.ld_p,
                state.ld_f, out_q, out_v,
            )
        if code != kernel.ERR_OK:
            what = {kernel.ERR_NOT_FINITE: "the solution diverged (non-finite angles)",
                    kernel.ERR_NEWTON: "Newton's method did not converge (try a smaller solve.dt)",
                    kernel.ERR_NOT_POSITIVE: "the step matrix is not positive definite (try a smaller solve.dt)"}[code]
            raise NumericalError(f"{what} on path {path + 1} near t = {t0[seg]:.6g} s")
        steps += int(seg_count.sum())
        if count:
            stats.add(out_q[:count], out_v[:count])
            if peak_from is not None:
                late = outputs[rows_done : rows_done + count] >= peak_from
                if late.any():
                    peak = np.maximum(peak, np.max(np.abs(out_q[:count][late]), axis=0))
            rows_done += count
        if progress is not None:
            progress(float(t0[-1] + seg_h[-1] * seg_count[-1]))
    return EnsembleResult(*stats.result(), stats.energy(), steps * paths,
                          peak if peak_from is not None else None)


class _Accumulator:
    """Per-row statistics over the paths and the first path, handed to ``sink`` block by block or
    gathered (and the energies when kept)."""

    def __init__(self, model: Model, keep_energy: bool, times: np.ndarray,
                 sink: Callable[[EnsembleRows], None] | None = None) -> None:
        self.blocks: list[EnsembleRows] = []
        self.times = times
        self.done = 0
        self.sink = sink
        self.keep = keep_energy
        self.energies: list[np.ndarray] = []
        self.inertia, self.stiffness = energy_weights(model) if keep_energy else (None, None)

    def add(self, q: np.ndarray, v: np.ndarray) -> None:
        """q, v: (rows, paths, n)."""
        count, paths = q.shape[0], q.shape[1]
        square = q * q
        spread = square.std(axis=1, ddof=1) if paths > 1 else np.zeros_like(square[:, 0])
        block = EnsembleRows(self.done, self.times[self.done:self.done + count], q.mean(axis=1),
                             square.mean(axis=1), spread / np.sqrt(paths), q[:, 0].copy(), v[:, 0].copy())
        self.done += count
        if self.sink is not None:
            self.sink(block)
        else:
            self.blocks.append(block)
        if self.keep:
            e = 0.5 * (np.einsum("rpi,i,rpi->rp", v, self.inertia, v) + np.einsum("rpi,ij,rpj->rp", q, self.stiffness, q))
            self.energies.append(e)

    def result(self) -> tuple[np.ndarray, ...]:
        """(time, mean, mean square, its standard error, first angle, first velocity) gathered
        (0 rows each, but the times, when the blocks went to a sink)."""
        if not self.blocks:
            empty = np.empty((0, 0))
            return self.times, empty, empty, empty, empty, empty
        return (self.times, *(np.concatenate([getattr(b, name) for b in self.blocks]) for name in
                              ("mean", "mean_square", "mean_square_stderr", "first_angle", "first_velocity")))

    def energy(self) -> np.ndarray | None:
        return np.concatenate(self.energies) if self.keep else None


def growth_rates(time: np.ndarray, energy: np.ndarray, groups: int = 20) -> dict[str, float]:
    """Top Lyapunov exponent and mean-square growth rate (1/s) from path energies (time, path),
    both as least-squares slopes over the last three quarters of the run:

    * top Lyapunov: slope of ``E_paths[ln E]/2`` (E is quadratic in the state), standard error from
      the spread of the per-path slopes (independent paths);
    * mean-square growth: slope of ``ln E_paths[E]``, standard error by the jackknife over
      ``groups`` groups of paths.
    """
    if np.any(energy[0] <= 0.0):
        raise ValueError("the stability ensemble follows a perturbation: give a nonzero [initial] state")
    window = time >= time[-1] / 4.0
    t = time[window]
    tc = t - t.mean()
    denom = float(np.sum(tc * tc))
    with np.errstate(divide="ignore"):
        logs = 0.5 * np.log(energy[window])
    if not np.all(np.isfinite(logs)):
        raise ValueError("a path came to rest exactly (zero energy): no exponent can be estimated")
    slopes = tc @ logs / denom  # per path
    paths = energy.shape[1]
    lyapunov = float(slopes.mean())
    lyap_se = float(slopes.std(ddof=1) / np.sqrt(paths)) if paths > 1 else float("nan")

    def ms_slope(columns: np.ndarray) -> float:
        return float(tc @ np.log(energy[window][:, columns].mean(axis=1)) / denom)

    everything = np.arange(paths)
    ms = ms_slope(everything)
    g = min(groups, paths)
    if g >= 2:
        parts = np.array_split(everything, g)
        leave_out = np.array([ms_slope(np.setdiff1d(everything, part)) for part in parts])
        ms_se = float(np.sqrt((g - 1) / g * np.sum((leave_out - leave_out.mean()) ** 2)))
    else:
        ms_se = float("nan")
    return {"top_lyapunov": lyapunov, "top_lyapunov_stderr": lyap_se,
            "mean_square_growth_rate": ms, "mean_square_growth_rate_stderr": ms_se}
