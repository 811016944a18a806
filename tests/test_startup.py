"""Start-up (docs/ARCHITECTURE.md, "Start-up"): small memory-free linear models step by their step
matrix (:mod:`fpend.backends.propagator`), and a command imports only what it runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fpend import api
from fpend.backends import timestep as ts
from fpend.backends.propagator import propagator_applies, propagator_chunks, step_matrix

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "configs" / "three_pendula.toml"

DAMPED_FIXED = """\
[system]
pendula = 4
mass = [1.0, 2.0, 1.5, 1.0]
length = [1.0, 0.8, 1.2, 1.0]
gravity = 9.81
gravity_model = "linear"
ends = "fixed"

[[element]]
kind = "spring"
arm = 0.5
stiffness = 3.0

[[element]]
kind = "damper"
arm = 0.4
coefficient = 0.2

[initial]
angle = [0.1, -0.05, 0.0, 0.02]
velocity = [0.0, 0.1, 0.0, 0.0]

[solve]
backend = "timestep"
t_end = 7.003
dt = 1e-3
output_dt = 0.0137
"""


def _collect(chunks) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    parts = list(chunks)
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))  # type: ignore[return-value]


@pytest.mark.parametrize("source", ["demo", "damped"])
def test_the_step_matrix_runs_the_python_steppers_scheme(source, tmp_path):
    """Same scheme, other order of operations: the Python reference stepper and the matrix route
    agree to rounding at every output time (uneven last intervals included)."""
    if source == "demo":
        run = api.load(DEMO)
    else:
        (tmp_path / "d.toml").write_text(DAMPED_FIXED)
        run = api.load(tmp_path / "d.toml")
    options = api.stepper_options(run)
    assert propagator_applies(run.model, options)
    c_matrix: dict = {}
    c_python: dict = {}
    t_m, q_m, v_m = _collect(propagator_chunks(run.model, options, c_matrix))
    t_p, q_p, v_p = _collect(ts.python_chunks(run.model, options, c_python, None, 4096))
    assert np.array_equal(t_m, t_p)
    assert c_matrix["steps"] == c_python["steps"] and c_matrix["min_step"] == c_python["min_step"]
    assert np.max(np.abs(q_m - q_p)) <= 1e-11 * np.max(np.abs(q_p))
    assert np.max(np.abs(v_m - v_p)) <= 1e-11 * np.max(np.abs(v_p))


def test_one_step_matrix_is_the_steppers_step(tmp_path):
    """P_h applied to a state is one TimeStepper.step of size h (docs/MODEL.md §3)."""
    (tmp_path / "d.toml").write_text(DAMPED_FIXED)
    run = api.load(tmp_path / "d.toml")
    options = api.stepper_options(run)
    stepper = ts.TimeStepper(run.model, options, min_step=options.dt)
    state = np.concatenate((stepper.q, stepper.v))
    h = 0.0173
    stepper.step(h)
    assert np.allclose(step_matrix(run.model, h) @ state, np.concatenate((stepper.q, stepper.v)), rtol=0, atol=1e-15)


def test_the_undamped_step_keeps_the_energy(tmp_path):
    """The trapezoidal rule conserves the energy of a linear spring chain exactly (docs/MODEL.md §3):
    the matrix route keeps it to rounding: a few eps per step over its 20000 steps (a wrong term
    in the step would change it by about dt^2, 1e-6 of it)."""
    run = api.load(DEMO)
    options = api.stepper_options(run)
    counters: dict = {}
    _, q, v = _collect(propagator_chunks(run.model, options, counters))
    stiffness = run.model.momentary_stiffness_matrix().toarray()
    energy = 0.5 * np.einsum("ti,i,ti->t", v, run.model.inertia, v) + 0.5 * np.einsum("ti,ij,tj->t", q, stiffness, q)
    rounding = 4 * np.finfo(float).eps * counters["steps"]
    assert np.max(np.abs(energy - energy[0])) <= rounding * energy[0]


@pytest.mark.parametrize("override", ["system.gravity_model=\"exact\"", "solve.history=\"full\""])
def test_the_step_matrix_is_only_for_linear_memory_free_models(override, tmp_path):
    run = api.load(DEMO, [override])
    options = api.stepper_options(run)
    expected = override.startswith("solve.history")  # the history method is irrelevant without memory
    assert propagator_applies(run.model, options) is expected


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning", "ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.parametrize("chunk_rows", [1, 7, 4096])
def test_a_diverging_step_matrix_is_refused_at_its_first_non_finite_segment(chunk_rows, monkeypatch):
    """The finiteness check runs once per chunk, yet the refusal names the first segment whose
    state overflows and counts the steps up to it: with P_h = 10 I and 10 steps a segment, the
    angle 0.1 * 1e10^k first overflows at segment k = 31 (t = 0.31 s, 310 steps); the rows before
    it are handed on, none after it."""
    from fpend.backends import propagator
    from fpend.errors import NumericalError

    run = api.load(DEMO)  # dt = 1e-3, output_dt = 1e-2: 10 steps a segment, angle 0.1 at the start
    monkeypatch.setattr(propagator, "step_matrix", lambda model, h: 10.0 * np.eye(2 * model.n))
    counters: dict = {}
    times = []
    with pytest.raises(NumericalError, match=r"diverged \(non-finite angles\) at t = 0\.31 s"):
        for t, q, _ in propagator_chunks(run.model, api.stepper_options(run), counters, chunk_rows=chunk_rows):
            assert np.isfinite(q).all()
            times.extend(t)
    assert counters["steps"] == 310.0
    assert len(times) == 1 + (30 // chunk_rows) * chunk_rows  # whole chunks before the failing one


def test_creep_models_keep_the_compiled_loop():
    run = api.load(REPO / "configs" / "creep_double_pendulum.toml", ["solve.backend=\"timestep\""])
    assert not propagator_applies(run.model, api.stepper_options(run))


_PROBE = """
import runpy, sys, json
sys.argv = ["fpend"] + sys.argv[1:]
try:
    runpy.run_module("fpend", run_name="__main__")
except SystemExit as stop:
    code = stop.code
print(json.dumps({"exit": code, "modules": sorted(sys.modules)}))
"""


def _run_probe(*args: str, cwd: Path) -> tuple[int, set[str]]:
    """``fpend ARGS`` in a fresh interpreter: its exit status and the modules it left in sys.modules."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", _PROBE, *args], check=False, cwd=cwd, capture_output=True,
                          text=True, env=env, timeout=300)
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    return seen["exit"], set(seen["modules"])


def _imports_of(*args: str, cwd: Path) -> dict:
    code, modules = _run_probe(*args, cwd=cwd)
    heavy = ("numba", "scipy.linalg", "scipy.special", "matplotlib", "mpmath", "rich")
    return {"exit": code, "imported": [m for m in heavy if m in modules]}


def test_simulate_of_the_demo_config_loads_no_compiler_and_no_heavy_scipy(tmp_path):
    """The shipped three-pendulum config runs without numba, scipy.linalg, scipy.special, plotting or Rich."""
    seen = _imports_of("simulate", str(DEMO), "-q", "-o", str(tmp_path / "s.h5"), cwd=tmp_path)
    assert seen == {"exit": 0, "imported": []}


def test_validate_loads_no_compiler(tmp_path):
    seen = _imports_of("validate", str(DEMO), cwd=tmp_path)
    assert seen["exit"] == 0 and "numba" not in seen["imported"]


def _modules_after(*args: str, cwd: Path) -> dict:
    """The command run in a fresh interpreter; the heavy modules it left in sys.modules."""
    code, modules = _run_probe(*args, cwd=cwd)
    heavy = ("scipy", "numba", "matplotlib", "mpmath", "rich", "numpy.ma", "numpy.f2py")
    return {"exit": code, "imported": sorted(m for m in modules if any(m == h or m.startswith(h + ".") for h in heavy))}


@pytest.mark.parametrize("source", ["demo", "damped"])
def test_simulate_of_a_small_linear_model_imports_no_scipy_at_all(source, tmp_path):
    """docs/ARCHITECTURE.md, "Start-up": the step-matrix route, its a-priori estimate and the file
    it writes need numpy and h5py only (scipy.sparse alone costs about 0.2 s)."""
    config = DEMO
    if source == "damped":
        config = tmp_path / "d.toml"
        config.write_text(DAMPED_FIXED)
    seen = _modules_after("simulate", str(config), "-q", "-o", str(tmp_path / "s.h5"), cwd=tmp_path)
    assert seen == {"exit": 0, "imported": []}
    assert (tmp_path / "s.h5").stat().st_size > 0


def test_plot_of_a_small_chain_imports_no_scipy(tmp_path):
    """The energy panel of a small chain takes the dense incidence: matplotlib, but no scipy."""
    code = subprocess.run([sys.executable, "-m", "fpend", "simulate", str(DEMO), "-q", "-o", str(tmp_path / "s.h5")], check=False,
                          cwd=tmp_path, env={**os.environ, "MPLBACKEND": "Agg"}, timeout=300).returncode
    assert code == 0
    seen = _modules_after("plot", str(tmp_path / "s.h5"), "-q", "-o", str(tmp_path / "s.png"), cwd=tmp_path)
    assert seen["exit"] == 0 and (tmp_path / "s.png").stat().st_size > 0
    assert not [m for m in seen["imported"] if m.startswith("scipy")]
    assert "matplotlib" in seen["imported"]  # the probe sees imports


def test_a_run_names_its_command_to_typer_alone():
    """typer builds only the command a run names; help, version and unknown names get the full app."""
    from fpend import cli

    assert [c.callback.__name__ for c in cli._app_for(["simulate", "x.toml"]).registered_commands] == ["simulate"]
    assert cli._app_for(["--help"]) is cli.app
    assert cli._app_for([]) is cli.app
    assert cli._app_for(["simulat"]) is cli.app
    names = {cli._command_name(c) for c in cli.app.registered_commands}
    assert {"simulate", "modes", "sweep", "plot", "validate"} <= names
    for name in names:
        assert [cli._command_name(c) for c in cli._app_for([name]).registered_commands] == [name]


TWO_ALIKE = """\
[system]
pendula = 2
gravity = 9.81
gravity_model = "linear"
ends = "free"

[[element]]
kind = "spring"
arm = 0.5
stiffness = 3.0
links = [[0, 1], [2, 0]]

[initial]
angle = [0.1, 0.0]

[solve]
backend = "timestep"
t_end = 1.0
dt = 1e-3
"""


@pytest.mark.parametrize("source", ["demo", "damped"])
def test_small_modes_by_numpy_agree_with_the_banded_solver(source, tmp_path):
    """fpend modes of a small model with distinct frequencies takes numpy's dense solver (no scipy
    to import): frequencies and normalized shapes those of LAPACK's banded solver to round-off."""
    from fpend.backends import modal
    from fpend.result import normalize_shapes

    if source == "demo":
        model = api.load(DEMO).model
    else:
        (tmp_path / "d.toml").write_text(DAMPED_FIXED)
        model = api.load(tmp_path / "d.toml").model
    small = modal._small_eigenproblem(model)
    assert small is not None
    values, vectors = modal.elastic_eigenproblem(model)
    np.testing.assert_allclose(small[0], values, rtol=1e-13, atol=0)
    np.testing.assert_allclose(normalize_shapes(small[1].T), normalize_shapes(vectors.T), rtol=0, atol=1e-12)
    np.testing.assert_allclose(modal.elastic_eigenvalues(model), values, rtol=1e-13, atol=0)


def test_equal_frequencies_keep_the_banded_solver(tmp_path):
    """Two alike pendula on their own wall springs share one frequency: the shapes are not unique,
    so the dense shortcut steps aside and the modes are those the banded solver always gave."""
    from fpend.backends import modal

    (tmp_path / "alike.toml").write_text(TWO_ALIKE)
    model = api.load(tmp_path / "alike.toml").model
    assert modal._small_eigenproblem(model) is None
    modes = modal.elastic_modes(model)
    values, _ = modal.elastic_eigenproblem(model)
    assert np.array_equal(modes.frequency, np.sqrt(np.clip(values, 0.0, None)))


_LAZY_PROBE = """
import inspect, json, sys
from fpend.backends import laplace, series
light = sorted(m for m in sys.modules if m.startswith("scipy"))
first = getattr(series, sys.argv[1]), getattr(laplace, sys.argv[2])
print(json.dumps({"scipy_before": light, "series_solve_is_function": inspect.isfunction(series.solve),
                  "laplace_solve_is_function": inspect.isfunction(laplace.solve),
                  "refusal": inspect.isfunction(series.refusal) and inspect.isfunction(laplace.refusal)}))
"""


@pytest.mark.parametrize("series_first, laplace_first", [("solve_chunks", "solve_chunks"), ("creep_modes", "principal_roots"),
                                                         ("solve", "solve")])
def test_the_lazy_solver_packages_give_the_same_names(series_first, laplace_first):
    """backends/series and backends/laplace load their solvers on first use: importing the packages
    loads no scipy, and whichever name comes first, `solve` is the function (not the submodule
    `series/solve.py` that the import of its module sets as the package attribute)."""
    proc = subprocess.run([sys.executable, "-c", _LAZY_PROBE, series_first, laplace_first], check=False,
                          capture_output=True, text=True, timeout=300)
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen == {"scipy_before": [], "series_solve_is_function": True, "laplace_solve_is_function": True,
                    "refusal": True}


_GC_PROBE = """
import gc, json, runpy, sys
import fpend.api
seen = {"enabled_before": gc.isenabled()}
original = fpend.api.simulate
def simulate(*args, **kwargs):
    seen["enabled_in_run"] = gc.isenabled()
    return original(*args, **kwargs)
fpend.api.simulate = simulate
sys.argv = ["fpend"] + sys.argv[1:]
try:
    runpy.run_module("fpend", run_name="__main__")
except SystemExit as stop:
    seen["exit"] = stop.code
seen["enabled_at_exit"] = gc.isenabled()
seen["frozen_at_exit"] = gc.get_freeze_count()
print(json.dumps(seen))
"""


def test_the_command_line_collects_during_the_run_and_not_at_exit(tmp_path):
    """fpend/collector.py: the collector is paused while a command imports, on again (with the
    start-up heap frozen) while it runs, and what is alive when it returns is frozen."""
    out = tmp_path / "s.h5"
    proc = subprocess.run([sys.executable, "-c", _GC_PROBE, "simulate", str(DEMO), "-q", "-o", str(out)], check=False,
                          cwd=tmp_path, capture_output=True, text=True, env={**os.environ, "MPLBACKEND": "Agg"},
                          timeout=300)
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen["exit"] == 0 and out.stat().st_size > 0
    assert seen["enabled_before"] and seen["enabled_in_run"] and seen["enabled_at_exit"]
    assert seen["frozen_at_exit"] > 10_000  # numpy, h5py, pydantic and fpend at least


def test_the_collector_pause_is_the_command_lines_own():
    """A pause only lifts what pause_for_startup paused: a collector the caller switched off stays
    off, and resuming without a pause (the library, typer's test runner) does nothing."""
    import gc

    from fpend import collector

    assert gc.isenabled()
    before = gc.get_freeze_count()
    collector.resume_after_startup()
    assert gc.isenabled() and gc.get_freeze_count() == before
    gc.disable()
    try:
        collector.pause_for_startup()
        collector.resume_after_startup()
        assert not gc.isenabled() and gc.get_freeze_count() == before
    finally:
        gc.enable()
    collector.pause_for_startup()
    assert not gc.isenabled()
    collector.resume_after_startup()
    assert gc.isenabled()
    assert gc.get_freeze_count() > before
    gc.unfreeze()  # this test process goes on: give its objects back to the collector


def test_simulate_of_the_demo_imports_only_the_fpend_modules_it_runs(tmp_path):
    """docs/ARCHITECTURE.md, "Start-up": a memory-free model without time functions, nodes or
    element output, written to a file, loads none of the modules that serve those."""
    code, modules = _run_probe("simulate", str(DEMO), "-q", "-o", str(tmp_path / "s.h5"), cwd=tmp_path)
    seen = {"exit": code, "modules": sorted(m for m in modules if m.startswith("fpend"))}
    assert seen["exit"] == 0
    unneeded = {"fpend.timefunctions", "fpend.memory", "fpend.network", "fpend.element_output",
                "fpend.config.overrides", "fpend.hdf5.reading", "fpend.hdf5.snapshot", "fpend.hdf5.memory",
                "fpend.hdf5.sweep_file", "fpend.backends.compiled", "fpend.backends.kernel"}
    assert not unneeded & set(seen["modules"])
    assert {"fpend.config.tablewise", "fpend.backends.propagator", "fpend.collector"} <= set(seen["modules"])
