"""Driver of the compiled step loop (:mod:`.kernel`): the model and memory as flat arrays.

The same scheme as :class:`fpend.backends.timestep.TimeStepper`, for models with SOE (or no)
memory and a band of at most 64. Element sets become index arrays with the wall as a ghost
entry ``q[n] = 0``, so that ``x = arm (q[j] - q[i])`` for both kinds of link.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from scipy.special import gamma as gamma_fn

from ..errors import NumericalError
from ..model import DENSE_LIMIT, Model
from . import kernel
from .excitation import Excitation
from .history_blocks import block_layout
from .linsolve import to_symmetric_banded
from .memory_terms import CreepTerm
from .plan_arrays import Segments, batches
from .row_target import RowTarget, target_rows
from .step_plan import (
    NEWTON_MAX_ITERATIONS,
    NEWTON_TOLERANCE,
    Chunk,
    Progress,
    StepperOptions,
    creep_terms,
    plan_run,
    plan_steps,
)


def ghost_indices(n: int, links: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """(i, j) 0-based with the wall as ghost index n, so that x = arm (q[j] - q[i])."""
    i_idx, j_idx = [], []
    for i, j in links:
        if i == 0 or j == 0:
            i_idx.append(n)
            j_idx.append((j or i) - 1)
        else:
            i_idx.append(i - 1)
            j_idx.append(j - 1)
    return np.array(i_idx, dtype=np.int64), np.array(j_idx, dtype=np.int64)


def _concat(parts: list[np.ndarray], dtype: type = float) -> np.ndarray:
    return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)


class KernelState:
    """Every array the kernel reads or advances, built once from the model and options."""

    def __init__(self, model: Model, options: StepperOptions, min_step: float) -> None:
        # the starting state and memory terms exactly as the Python stepper builds them
        self.q = np.array(model.initial_coordinates, dtype=float)
        self.v = np.array(model.initial_rates, dtype=float)
        creep = creep_terms(model, options, self.q, min_step)  # builds the SOE kernels
        n = model.n
        self.n = n
        self.w = max(model.bandwidth(), 0)
        self.inertia = model.inertia
        self.g_moment = model.gravity_moment
        self.exact_gravity = model.gravity_model == "exact" and model.gravity != 0.0
        springs = model.springs
        self.s_i, self.s_j = ghost_indices(n, springs.links)
        self.s_arm = np.asarray(springs.arms, dtype=float)
        self.s_c = np.asarray(springs.params["stiffness"], dtype=float)
        self.s_eps = np.asarray(springs.params["cubic"], dtype=float)
        # a small model's damping matrix dense (the same numbers, no scipy.sparse assembly)
        self.c_band = to_symmetric_banded(model.damping_matrix(dense=model.dof <= DENSE_LIMIT), self.w)
        self._creep(creep)
        self._hereditary(model)
        # [Jacobian factor valid, Newton iterations, factorizations] (kernel._newton)
        self.factor_state = np.zeros(3, dtype=np.int64)
        self._excitation(model)
        # time functions over every step (None: none)
        self.excitation = Excitation(model, options.seed) if model.has_excitation else None
        self._arguments: tuple[tuple, tuple] | None = None  # run()'s arguments, gathered at its first call

    def _excitation(self, model: Model) -> None:
        thermo = model.thermo
        self.th_i, self.th_j = ghost_indices(self.n, thermo.links)
        self.th_arm = np.asarray(thermo.arms, dtype=float)
        self.th_c = np.asarray(thermo.params["stiffness"], dtype=float)
        self.th_a = np.asarray(thermo.params["dilatation"], dtype=float)
        self.th_l0 = np.asarray(thermo.params["natural_length"], dtype=float)
        self.th_f = np.asarray(model.thermo_temperature, dtype=np.int64)
        self.ld_p = np.asarray(model.load_pendulum, dtype=np.int64)
        self.ld_f = np.arange(len(model.temperatures), len(model.functions), dtype=np.int64)
        self.varying = bool(model.is_time_varying or model.is_random)
        self.n_functions = max(len(model.functions), 1)

    def values(self, seg_t_start: np.ndarray | None, seg_h: np.ndarray, seg_count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) values of the time functions for every step of a batch of segments
        (zeros without time functions, when ``seg_t_start``, the segments' start times, may be None)."""
        steps = int(seg_count.sum())
        if self.excitation is None:
            empty = np.zeros((max(steps, 1), self.n_functions))
            return empty, empty
        hs = np.repeat(seg_h, seg_count)
        offsets = np.arange(steps) - np.repeat(np.cumsum(seg_count) - seg_count, seg_count)
        t0 = np.repeat(seg_t_start, seg_count) + offsets * hs
        left, right = self.excitation.steps(t0, hs)
        return np.ascontiguousarray(left[:, :, 0]), np.ascontiguousarray(right[:, :, 0])

    def _creep(self, creep: list[CreepTerm]) -> None:
        nodes = max((len(t.integral.kernel.rates) for t in creep), default=1)
        self.g_rates = np.zeros((max(len(creep), 1), nodes))
        self.g_weights = np.zeros_like(self.g_rates)
        parts: dict[str, list[np.ndarray]] = {k: [] for k in ("i", "j", "arm", "group", "c0", "ca", "off")}
        for g, term in enumerate(creep):
            soe = term.integral.kernel
            self.g_rates[g, : len(soe.rates)] = soe.rates
            self.g_weights[g, : len(soe.weights)] = soe.weights
            elements = term.group.elements
            i_idx, j_idx = ghost_indices(self.n, elements.links)
            parts["i"].append(i_idx), parts["j"].append(j_idx), parts["arm"].append(elements.arms)
            parts["group"].append(np.full(elements.count, g, dtype=np.int64))
            parts["c0"].append(term.c0), parts["ca"].append(term.c_alpha), parts["off"].append(term.offset)
        self.c_i, self.c_j = _concat(parts["i"], np.int64), _concat(parts["j"], np.int64)
        self.c_group = _concat(parts["group"], np.int64)
        self.c_arm, self.c_c0 = _concat(parts["arm"]), _concat(parts["c0"])
        self.c_ca, self.c_off = _concat(parts["ca"]), _concat(parts["off"])
        self.g_alpha = np.array([t.group.alpha for t in creep], dtype=float)
        self.g_inv_gamma3 = np.array([1.0 / gamma_fn(3.0 - a) for a in self.g_alpha], dtype=float)
        count = len(self.c_i)
        # (elements, nodes); rows of a block of history_blocks.LANES elements hold its [node][lane] tile
        self.c_state = np.zeros((count, nodes))
        self.c_block, self.c_tail = block_layout(self.c_group)
        self.c_value = np.zeros(count)
        self.c_pend_old, self.c_pend_new = np.zeros(count), np.zeros(count)
        self.g_pwold, self.g_pwnew = np.zeros_like(self.g_rates), np.zeros_like(self.g_rates)

    def _hereditary(self, model: Model) -> None:
        hset = model.hereditary
        self.h_i, self.h_j = ghost_indices(self.n, hset.links)
        stiffness = hset.params["term_stiffness"]
        terms = max(stiffness.shape[1], 1) if hset.count else 1
        self.h_term_c = np.zeros((hset.count, terms))
        self.h_term_rate = np.zeros((hset.count, terms))
        if hset.count and stiffness.shape[1]:
            self.h_term_c[:] = stiffness
            self.h_term_rate[:] = 1.0 / hset.params["term_relaxation_time"]
        self.h_state = np.zeros((hset.count, terms))
        self.h_arm = np.asarray(hset.arms, dtype=float)
        self.h_long = np.asarray(hset.params["stiffness_long"], dtype=float)

    def run(self, seg_h, seg_count, seg_output, out_q, out_v, fn_left=None, fn_right=None) -> tuple[int, int, int, int]:
        """:func:`.kernel.run_schedule` over these segments: (error code, failing segment, rows
        written, rows written that hold a NaN or inf)."""
        if fn_left is None:
            fn_left = fn_right = np.zeros((1, self.n_functions))
        if self._arguments is None:  # the arrays the kernel reads or advances in place: gathered once
            self._arguments = (
                (self.q, self.v, self.inertia, self.g_moment, self.exact_gravity,
                 self.s_i, self.s_j, self.s_arm, self.s_c, self.s_eps, self.c_band, self.w,
                 NEWTON_TOLERANCE, NEWTON_MAX_ITERATIONS,
                 self.c_i, self.c_j, self.c_arm, self.c_group, self.c_c0, self.c_ca, self.c_off,
                 self.g_alpha, self.g_inv_gamma3, self.g_rates, self.g_weights, self.c_state, self.c_block,
                 self.c_tail, self.c_value, self.c_pend_old, self.c_pend_new, self.g_pwold, self.g_pwnew,
                 self.h_i, self.h_j, self.h_arm, self.h_long, self.h_term_c, self.h_term_rate, self.h_state),
                (self.varying, self.th_i, self.th_j, self.th_arm, self.th_c, self.th_a, self.th_l0,
                 self.th_f, self.ld_p, self.ld_f))
        state, excitation = self._arguments
        return kernel.run_schedule(seg_h, seg_count, seg_output, *state, fn_left, fn_right, *excitation,
                                   out_q, out_v, self.factor_state)


def compiled_chunks(
    model: Model,
    options: StepperOptions,
    counters: dict,
    progress: Progress | None = None,
    chunk_rows: int = 4096,
    steps_per_call: int = 50_000,
    row_target: RowTarget | None = None,
) -> Iterator[Chunk]:
    """Output rows of the compiled loop, in chunks; at most ``steps_per_call`` steps per kernel
    call so that progress and Ctrl-C are seen within a fraction of a second.

    With ``row_target`` (:mod:`.row_target`), each call's rows are written straight into the rows
    the target gives for them, and the chunk handed on is those arrays themselves (no copy) when
    every value the kernel stored there is finite (it checks each as it stores it), else copies
    of them; a call whose rows the target does not give (none left, another form) writes into
    the loop's own buffer, whose rows are handed on as copies, as without a target. The first row
    (the initial state) leads the first rows written in place; without them it is handed on
    alone, as a copy of its own, before the first call."""
    _, _, min_step, blocks = plan_run(model, options)  # the plan read once: its smallest step, then its blocks
    state = KernelState(model, options, min_step)
    n = model.n
    own: list[np.ndarray] = []  # the loop's own (out_q, out_v) of chunk_rows rows, made when first needed
    steps = 0
    t_done = 0.0
    written = 0  # rows handed on so far

    def first_row() -> Chunk:
        nonlocal written
        written = 1
        return np.array([0.0]), state.q[None, :].copy(), state.v[None, :].copy()

    def run(batch: Segments, in_place: tuple[np.ndarray, np.ndarray] | None, lead: int) -> Chunk:
        """One kernel call; ``in_place``: the target's rows for it, the first ``lead`` of them
        (the initial state) written already."""
        nonlocal steps, t_done, written
        seg_t, seg_h, seg_count, seg_output = batch
        # segment k runs from the end of segment k-1 (the first from where the last call ended);
        # without time functions their values are zeros, wherever the segments start
        seg_start = None if state.excitation is None else np.concatenate([[t_done], seg_t[:-1]])
        fn_left, fn_right = state.values(seg_start, seg_h, seg_count)
        t_done = float(seg_t[-1])
        if in_place is not None:
            out_q, out_v = in_place[0][lead:], in_place[1][lead:]
        else:
            if not own:
                own.extend((np.empty((chunk_rows, n)), np.empty((chunk_rows, n))))
            out_q, out_v = own
        code, where, rows, not_finite = state.run(seg_h, seg_count, seg_output, out_q, out_v, fn_left, fn_right)
        if code == kernel.ERR_NOT_FINITE:
            raise NumericalError(f"the solution diverged (non-finite angles) at t = {seg_t[where]:.6g} s")
        if code == kernel.ERR_NEWTON:
            raise NumericalError(f"Newton's method did not converge at t = {seg_t[where]:.6g} s (try a smaller solve.dt)")
        if code == kernel.ERR_NOT_POSITIVE:
            raise NumericalError(
                f"the step matrix is not positive definite at t = {seg_t[where]:.6g} s "
                "(an unstable configuration with a large step: try a smaller solve.dt)"
            )
        steps += int(seg_count.sum())
        counters["steps"] = float(steps)  # kept current: an abandoned run's steps are still counted
        written += lead + rows
        if in_place is None:
            return seg_t[seg_output], out_q[:rows].copy(), out_v[:rows].copy()
        if rows != len(out_q):  # (one row per output segment: a run that went through fills them all)
            raise RuntimeError(f"the compiled loop wrote {rows} rows of the {len(out_q)} it was given")
        times = np.concatenate([[0.0], seg_t[seg_output]]) if lead else seg_t[seg_output]
        if not_finite:  # handed on as copies, which the consumer checks (and refuses) as any rows
            return times, in_place[0].copy(), in_place[1].copy()
        return times, in_place[0], in_place[1]

    lead = 1  # the initial state, not handed on yet: at the head of the first rows written in place, else alone
    # batches of at most about steps_per_call steps and chunk_rows outputs (plan_arrays.batches)
    for batch in batches(blocks, steps_per_call, chunk_rows):
        in_place = None
        if row_target is not None:
            # the call writes one row per output segment, at most chunk_rows (plan_arrays.batches)
            count = int(np.count_nonzero(batch.output))
            in_place = target_rows(row_target, written, lead + count, n)
            if in_place is not None and lead:
                in_place[0][0], in_place[1][0] = state.q, state.v
                if not (np.isfinite(in_place[0][0]).all() and np.isfinite(in_place[1][0]).all()):
                    in_place = None  # (then handed on alone, as a copy the consumer checks)
        if lead and in_place is None:
            yield first_row()
            lead = 0
            if row_target is not None:
                in_place = target_rows(row_target, written, count, n)
        chunk = run(batch, in_place, lead)
        lead = 0
        if len(chunk[0]):
            yield chunk
        if progress is not None and (batch.count.sum() >= steps_per_call or batch.output.sum() >= chunk_rows):
            progress(float(batch.end[-1]))
    if lead:  # (no steps at all)
        yield first_row()
    counters.update(steps=float(steps), min_step=float(min_step))
    if state.factor_state[1]:
        counters.update(newton_iterations=float(state.factor_state[1]), jacobian_factorizations=float(state.factor_state[2]))


_kernel_loaded = False  # the kernel has a compiled signature in this process (it never loses it)


def warm_up(model: Model, options: StepperOptions) -> None:
    """Load (or compile) the kernel for this model's argument types without stepping, so that a
    timed solve measures the solve alone (numba loads its cache on the first call). Once the
    kernel is loaded in this process (a sweep worker's later points) there is nothing to do: the
    argument types never change (float64, int64 and bool arrays), so nothing is built twice.
    Whether it is loaded is remembered here: asking numba (``signatures``) costs some 0.1 ms."""
    global _kernel_loaded
    if _kernel_loaded:
        return
    if kernel.run_schedule.signatures:
        _kernel_loaded = True
        return
    _, _, min_step = plan_steps(model, options)
    state = KernelState(model, options, min_step)
    empty = np.zeros(0)
    state.run(empty, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.bool_), np.empty((1, model.n)), np.empty((1, model.n)))
