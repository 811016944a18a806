"""What a model and the numerics keep once assembled (docs/ARCHITECTURE.md, "What is kept"): the
kept matrices are those a fresh assembly gives, to the bit; a caller changing what it got changes
nothing kept; SOE kernels are shared read-only; the step plan's set-up is the former one."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import plan_reference as reference
import pytest

from fpend import api, memory
from fpend.backends.accuracy_levels import coarse_runs
from fpend.backends.linsolve import to_symmetric_banded
from fpend.backends.step_plan import default_layer_end, plan_steps
from fpend.model import build_model

REPO = Path(__file__).resolve().parents[1]
CONFIGS = ["three_pendula", "damped_chain_walls", "hereditary_chain", "creep_double_pendulum", "nonlinear_chain",
           "network_fig1_defined", "network_fig2_nodes", "network_fig3_crowded", "thermo_main_resonance", "chain_100",
           "creep_chain_40"]


def creep_chain(pendula: int) -> str:
    """A creep chain of more pendula than a model keeps dense (fpend.model.DENSE_LIMIT)."""
    angles = ", ".join(["0.1"] + ["0.0"] * (pendula - 1))
    return f"""[system]
pendula = {pendula}
ends = "fixed"
[[element]]
kind = "spring"
arm = 0.5
stiffness = 2.0
[[element]]
kind = "creep"
arm = 0.5
c0 = 0.5
c_alpha = 1.3
alpha = 0.4
[[element]]
kind = "creep"
arm = 0.5
links = [[1, 3], [2, 5]]
c0 = 0.2
c_alpha = 0.7
alpha = 0.7
[[element]]
kind = "damper"
arm = 0.5
coefficient = 0.05
[initial]
angle = [{angles}]
[solve]
backend = "timestep"
t_end = 2.0
dt = 1e-3
output_dt = 1e-2
"""


def fresh(name: str):
    if name.startswith("creep_chain_"):
        return api.load(creep_chain(int(name.rsplit("_", 1)[1])))
    return api.load(REPO / "configs" / f"{name}.toml")


def dense_of(matrix) -> np.ndarray:
    return matrix if isinstance(matrix, np.ndarray) else matrix.toarray()


@pytest.mark.parametrize("name", CONFIGS)
@pytest.mark.parametrize("dense", [False, True])
def test_kept_matrices_are_fresh_assemblies_and_copies(name, dense):
    run = fresh(name)
    model = run.model
    for method in ("momentary_stiffness_matrix", "damping_matrix"):
        first = getattr(model, method)(dense)
        kept = dense_of(first).copy()
        # a caller scribbling on what it got
        if dense:
            first[...] = 7.0
        else:
            first.data[:] = 7.0
        again = getattr(model, method)(dense)
        assert np.array_equal(dense_of(again), kept)
        other = build_model(run.loaded.config)  # nothing kept yet
        assert np.array_equal(dense_of(getattr(other, method)(dense)), kept)


def test_derived_values_are_kept_per_model_and_not_by_a_replaced_one():
    model = fresh("creep_double_pendulum").model
    calls = []
    assert model.derived("probe", lambda: calls.append(1) or 2.5) == 2.5
    assert model.derived("probe", lambda: calls.append(1) or 3.5) == 2.5
    assert len(calls) == 1
    replaced = dataclasses.replace(model, gravity=2 * model.gravity)
    assert replaced.derived("probe", lambda: 4.5) == 4.5


def _layer_end_sparse(model, t_end: float) -> float:
    """default_layer_end as it was: from the sparse matrices, every call."""
    n = model.n
    stiffness = model._assemble_momentary_stiffness(False).diagonal()[:n]
    creep = sum(g.elements.stiffness_matrix(g.elements.params["c_alpha"]).diagonal()[:n] for g in model.creep)
    rate = float(np.max(np.sqrt((stiffness + creep) / model.inertia)))
    return min(t_end, 1.0 / max(rate, 1e-300)) if rate > 0 else min(t_end, 1.0)


@pytest.mark.parametrize("name", ["creep_double_pendulum", "network_fig2_nodes", "network_fig3_crowded",
                                  "surface_ratio_1by9", "surface_ratio_9", "creep_chain_20", "creep_chain_40"])
def test_the_layer_end_is_the_sparse_one(name):
    model = fresh(name).model
    assert model.creep
    for t_end in (1e-3, 0.3, 50.0):
        assert default_layer_end(model, t_end) == _layer_end_sparse(model, t_end)


@pytest.mark.parametrize("name", CONFIGS)
def test_banded_storage_of_dense_and_sparse_matrices_agree(name):
    model = fresh(name).model
    width = max(model.bandwidth(), 0)
    for matrix in (model.damping_matrix(), model.momentary_stiffness_matrix()):
        if width > 64:
            continue
        banded = to_symmetric_banded(matrix, width)
        assert np.array_equal(to_symmetric_banded(matrix.toarray(), width), banded)
        assert np.array_equal(np.signbit(to_symmetric_banded(matrix.toarray(), width)), np.signbit(banded))


def test_soe_kernels_are_kept_by_exact_inputs_and_read_only():
    memory.clear_soe_cache()
    assert memory._kept_kernel.cache_info().currsize == 0
    first = memory.soe_kernel(0.4, 1e-4, 10.0, 1e-9, compress=False)
    assert memory.soe_kernel(0.4, 1e-4, 10.0, 1e-9, compress=False) is first
    assert memory.soe_kernel(0.4, 1e-4 * (1 + 1e-15), 10.0, 1e-9, compress=False) is not first
    built = memory.trapezoidal_soe(0.4, 1e-4, 10.0, 1e-9)
    assert np.array_equal(first.rates, built.rates) and np.array_equal(first.weights, built.weights)
    with pytest.raises(ValueError):
        first.rates[0] = 1.0
    with pytest.raises(ValueError):
        first.weights[0] = 1.0
    for k in range(memory.SOE_CACHE_SIZE + 3):
        memory.soe_kernel(0.4, 1e-4 * (2 + k), 10.0, 1e-9, compress=False)
    assert memory._kept_kernel.cache_info().currsize == memory.SOE_CACHE_SIZE
    assert memory.soe_kernel(0.4, 1e-4, 10.0, 1e-9, compress=False) is not first  # dropped, built again


def _taken_reference(model, options) -> float:
    """plan_steps' smallest step as it was: the whole plan walked to the first segment past the layer."""
    outputs, layer, _ = plan_steps(model, options)
    from fpend.backends.grid import _split, graded_substeps
    from fpend.backends.step_plan import layer_grading

    min_step = options.dt / options.refine
    regrading = layer_grading(model, options)
    if layer is not None and regrading is not None:
        min_step = min(min_step, float(graded_substeps(0.0, float(layer[1]), options.refine, float(layer[-1]),
                                                       regrading)[1]))
    elif layer is not None:
        min_step = min(min_step, float(layer[1] - layer[0]) / options.refine)
    taken = min_step
    for t_segment, h, _, _ in reference.step_segments(options.t_end, options.dt, outputs, layer, options.refine,
                                                      regrading):
        taken = min(taken, h)
        if layer is None or t_segment > layer[-1]:
            break
    tail = np.concatenate(list(outputs.chunks()))[-2:]
    if len(tail) == 2:
        _, h, last = _split(float(tail[1] - tail[0]), options.dt, options.refine)
        taken = min(taken, h, last)
    return taken


@pytest.mark.parametrize("name", ["creep_double_pendulum", "three_pendula", "network_fig2_nodes", "surface_ratio_9",
                                  "creep_chain_40"])
def test_plan_steps_finds_the_former_smallest_step(name):
    run = fresh(name)
    options = api.stepper_options(run)
    variants = [options, dataclasses.replace(options, refine=2), dataclasses.replace(options, dt=0.013, t_end=2.0),
                dataclasses.replace(options, t_end=0.05, output_dt=0.1)]
    variants += list(coarse_runs(run.model, dataclasses.replace(options, layer_end=default_layer_end(run.model, options.t_end)), 2))
    for variant in variants:
        assert plan_steps(run.model, variant)[2] == _taken_reference(run.model, variant)


def _trapezoidal_soe_reference(alpha, delta, horizon, tolerance):
    """memory.trapezoidal_soe as it was before its check matrix was formed in place."""
    horizon = max(horizon, delta * (1 + 1e-12))
    samples = np.geomspace(delta, horizon, 2000)
    exact = memory.fractional_kernel(alpha, samples)
    target = tolerance
    for _ in range(12):
        u, du, _ = memory.soe_nodes(delta, horizon, target)
        rates, weights = memory._soe_weights(alpha, u, du)
        approx = np.exp(-np.multiply.outer(samples, rates)) @ weights
        error = float(np.max(np.abs(approx - exact) / exact))
        if error <= tolerance:
            return rates, weights, error
        target /= 3.0
    raise ValueError("no kernel")


@pytest.mark.parametrize("alpha", [0.05, 0.5, 0.99])
def test_trapezoidal_soe_is_the_former_one_to_the_bit(alpha):
    for delta, horizon, tolerance in [(1e-3, 1.0, 1e-6), (1e-5, 50.0, 1e-10), (1e-7, 10.0, 1e-12), (0.5, 0.5, 1e-8)]:
        rates, weights, error = _trapezoidal_soe_reference(alpha, delta, horizon, tolerance)
        kernel = memory.trapezoidal_soe(alpha, delta, horizon, tolerance)
        assert np.array_equal(kernel.rates, rates) and np.array_equal(kernel.weights, weights)
        assert kernel.max_relative_error == error


def test_the_decay_matrix_is_the_former_expression_to_the_bit():
    rng = np.random.default_rng(7)
    for _ in range(20):
        t = np.geomspace(10.0 ** rng.uniform(-9, -2), 10.0 ** rng.uniform(0, 3), int(rng.integers(1, 3000)))
        rates = np.concatenate(([0.0], np.exp(rng.uniform(-20, 25, int(rng.integers(1, 150))))))
        former = np.exp(-np.multiply.outer(t, rates))
        assert np.array_equal(memory.decay_matrix(t, rates).view(np.int64), former.view(np.int64))
