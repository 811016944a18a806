"""Thermo elements under prescribed temperatures, loads and time functions (docs/MODEL.md §2-4).

References: the shipped thermo cases in tests/data/reference/thermo (high-precision solutions
computed independently of fpend), closed forms (a forced undamped pendulum), the exact
decoupling of xi1 = phi1 + phi2 from the temperature (docs/MODEL.md §4, eq. 6.29), and the exact
(modal) back end for constant temperatures.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from fpend.api import Run, solve_trajectory, stepper_options
from fpend.backends.timestep import python_chunks
from fpend.config import parse_config_text
from fpend.model import build_model

THERMO_DIR = Path(__file__).resolve().parent / "data" / "reference" / "thermo"
CASES = sorted(p.stem for p in THERMO_DIR.glob("TH*.json"))


def _case(name: str):
    meta = json.loads((THERMO_DIR / f"{name}.json").read_text())
    arrays = np.load(THERMO_DIR / f"{name}.npz")
    return meta, arrays


def _run(text: str, overrides=(), source: str = "<string>") -> Run:
    loaded = parse_config_text(text, source=source, overrides=list(overrides))
    return Run(loaded, build_model(loaded.config))


def _angles(name: str, *overrides: str):
    meta, ref = _case(name)
    run = _run(meta["fpend"]["toml"], ["solve.backend=timestep", *overrides])
    traj = solve_trajectory(run)
    q = np.column_stack([np.interp(ref["t"], traj.time, traj.angle[:, k]) for k in range(traj.angle.shape[1])])
    return traj, q, ref


def test_every_case_is_shipped():
    assert len(CASES) == 10, CASES


@pytest.mark.parametrize("name", CASES)
def test_richardson_meets_reference(name):
    """dt = 1e-3 with Richardson extrapolation: within 1e-8 of the largest angle, every sample."""
    _, q, ref = _angles(name, "solve.dt=1e-3", "solve.extrapolate=richardson")
    scale = np.max(np.abs(ref["q"]))
    assert np.max(np.abs(q - ref["q"])) <= 1e-8 * scale


@pytest.mark.parametrize("name", CASES)
def test_plain_scheme_is_second_order(name):
    errors = []
    for dt in (5e-3, 2.5e-3, 1.25e-3):  # each divides output_dt = 0.025: steps exactly halve
        _, q, ref = _angles(name, f"solve.dt={dt}")
        errors.append(np.max(np.abs(q - ref["q"])))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.98) & (orders < 2.02)), (errors, orders)


@pytest.mark.parametrize("name", ["TH2_tongue_in", "TH2_two_harmonic"])
def test_xi1_is_untouched_by_temperature(name):
    """xi1 = phi1 + phi2 obeys xi1'' + w0t^2 xi1 = 0 whatever the temperature: the run with the
    temperature and the run without thermo elements give the same xi1 to round-off."""
    meta, _ = _case(name)
    hot = solve_trajectory(_run(meta["fpend"]["toml"], ["solve.backend=timestep", "solve.dt=1e-3"]))
    names = meta["fpend"]["temperature"]
    zero = [f"temperature.{t}.{key}=0.0" for t in names for key in ("amplitude", "mean")]
    cold = solve_trajectory(_run(meta["fpend"]["toml"], ["solve.backend=timestep", "solve.dt=1e-3", *zero]))
    xi_hot = hot.angle.sum(axis=1)
    xi_cold = cold.angle.sum(axis=1)
    assert np.max(np.abs(hot.angle[:, 0] - cold.angle[:, 0])) > 1e-3  # the temperature does act
    # round-off only: in an oscillator each step's rounding shifts the phase and the shifts add up,
    # so the bound is (steps) x eps x max|xi1| (4e4 steps: 9e-12 relative; seen 0.9-1.0e-12, the
    # last bits varying with how numba linked the cached kernel parts). A leak of the temperature
    # into xi1 would be of the order of its effect on phi1, 1e-3 and more.
    steps = hot.time[-1] / 1e-3
    assert np.max(np.abs(xi_hot - xi_cold)) <= steps * np.finfo(float).eps * np.max(np.abs(xi_cold))


def test_python_stepper_and_compiled_loop_agree():
    meta, _ = _case("TH2_two_harmonic")
    run = _run(meta["fpend"]["toml"], ["solve.t_end=1", "solve.dt=1e-3", "system.gravity_model=exact"])
    compiled = solve_trajectory(run)
    counters: dict = {}
    rows = list(python_chunks(run.model, stepper_options(run), counters, None, 4096))
    q = np.concatenate([r[1] for r in rows])
    assert np.max(np.abs(q - compiled.angle)) <= 1e-13


CHAIN = """
[system]
pendula = 2
gravity = 1.0
gravity_model = "linear"
[[element]]
kind = "spring"
arm = 1.0
stiffness = 0.5
[[element]]
kind = "damper"
arm = 1.0
coefficient = 0.04
[[element]]
kind = "thermo"
arm = 1.0
stiffness = 1.0
dilatation = 0.03
natural_length = 0.2
temperature = "room"
links = [[1, 2], [0, 1]]
[temperature.room]
kind = "constant"
value = 10.0
[initial]
angle = [0.1, -0.05]
[solve]
t_end = 10.0
dt = 1e-3
"""


def test_constant_temperature_is_shifted_stiffness_plus_static_load():
    """auto takes the exact route (the static state plus the free motion about it) and it agrees
    with the stepper; the static load really shifts the equilibrium."""
    from fpend.backends import choose_backend

    run = _run(CHAIN)
    backend, note = choose_backend("auto", run.model)
    assert backend.name == "modal", note
    exact = solve_trajectory(run)
    stepped = solve_trajectory(_run(CHAIN, ["solve.backend=timestep", "solve.extrapolate=richardson"]))
    assert np.max(np.abs(exact.angle - stepped.angle)) <= 1e-9
    cold = solve_trajectory(_run(CHAIN, ["temperature.room.value=0.0"]))
    assert np.max(np.abs(cold.angle - exact.angle)) > 1e-3


def test_time_varying_temperature_routes_auto_to_timestep():
    from fpend.backends import choose_backend

    meta, _ = _case("TH2_main")
    backend, note = choose_backend("auto", _run(meta["fpend"]["toml"]).model)
    assert backend.name == "timestep"
    assert "time-varying" in note


LOADED = """
[system]
pendula = 1
mass = 2.0
length = 0.5
gravity = 9.81
gravity_model = "linear"
[[load]]
pendulum = 1
kind = "harmonic"
amplitude = 0.3
frequency = 3.0
[initial]
angle = [0.05]
[solve]
t_end = 10.0
backend = "timestep"
dt = 1e-3
extrapolate = "richardson"
"""


def test_harmonic_load_on_one_pendulum_matches_closed_form():
    """phi'' + w^2 phi = A/I cos(W t): phi = phi0 cos(w t) + A/(I (w^2 - W^2)) (cos W t - cos w t)."""
    traj = solve_trajectory(_run(LOADED))
    inertia, w2, amp, big_w = 2.0 * 0.25, 9.81 / 0.5, 0.3, 3.0
    t = traj.time
    w = np.sqrt(w2)
    exact = 0.05 * np.cos(w * t) + amp / (inertia * (w2 - big_w**2)) * (np.cos(big_w * t) - np.cos(w * t))
    assert np.max(np.abs(traj.angle[:, 0] - exact)) <= 1e-9 * np.max(np.abs(exact))


def test_table_temperature_csv_and_hdf5(tmp_path):
    """A table of a linear ramp is exact for linear interpolation: CSV and HDF5 give the same bits,
    and a constant table equals kind = "constant"."""
    times = np.linspace(0.0, 10.0, 11)
    (tmp_path / "ramp.csv").write_text("t,T\n" + "".join(f"{a},{2.0 * a}\n" for a in times.tolist()))
    with h5py.File(tmp_path / "ramp.h5", "w") as f:
        f["time"] = times
        f["temperature"] = 2.0 * times
    table = CHAIN.replace('kind = "constant"\nvalue = 10.0', 'kind = "table"\nfile = "ramp.csv"')
    source = str(tmp_path / "run.toml")
    a = solve_trajectory(_run(table, source=source))
    b = solve_trajectory(_run(table.replace("ramp.csv", "ramp.h5"), source=source))
    assert np.array_equal(a.angle, b.angle)
    (tmp_path / "flat.csv").write_text("".join(f"{a},10.0\n" for a in times.tolist()))
    flat = solve_trajectory(_run(table.replace("ramp.csv", "flat.csv"), ["solve.backend=timestep"], source=source))
    const = solve_trajectory(_run(CHAIN, ["solve.backend=timestep"]))
    assert np.max(np.abs(flat.angle - const.angle)) <= 1e-15


BAD_TABLES = {
    "unsorted": ("t,T\n0,1\n2,1\n1,1\n20,1\n", "not strictly increasing"),
    "short": ("t,T\n0,1\n", "too short"),
    "nan": ("t,T\n0,1\n1,nan\n20,1\n", "NaN"),
    "outlasted": ("t,T\n0,1\n5,1\n", "run would outlast it"),
}


@pytest.mark.parametrize("case", sorted(BAD_TABLES))
def test_bad_tables_are_refused_with_one_line(tmp_path, case, capsys):
    from fpend.cli import app
    from typer.testing import CliRunner

    content, message = BAD_TABLES[case]
    (tmp_path / "T.csv").write_text(content)
    config = tmp_path / "run.toml"
    config.write_text(CHAIN.replace('kind = "constant"\nvalue = 10.0', 'kind = "table"\nfile = "T.csv"'))
    result = CliRunner().invoke(app, ["simulate", str(config)])
    assert result.exit_code == 2
    line = result.output.strip()
    assert "\n" not in line and message in line
    assert f"{config}:" in line and "temperature.room.file" in line
    assert not (tmp_path / "run.h5").exists()


@pytest.mark.parametrize(
    "edit, key, message",
    [
        (('temperature = "room"', 'temperature = "attic"'), "element.2.temperature", "unknown temperature 'attic'"),
        (("value = 10.0", "amplitude = 10.0"), "temperature.room.amplitude", "unknown key 'amplitude'"),
        (('kind = "constant"\nvalue = 10.0', 'kind = "harmonic"\namplitude = 1.0'), "temperature.room.frequency", "missing required key"),
        (('kind = "constant"\nvalue = 10.0', 'kind = "random"\nprocess = "ou"\nstd = 1.0'), "temperature.room.correlation_time", "missing required key"),
        (('kind = "constant"\nvalue = 10.0', 'kind = "table"\nfile = "none.csv"'), "temperature.room.file", "no such table file"),
        (('kind = "constant"', 'kind = "warm"'), "temperature.room.kind", "unknown kind 'warm'"),
    ],
)
def test_bad_temperature_tables_are_located(edit, key, message):
    from fpend.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        parse_config_text(CHAIN.replace(*edit), source="run.toml")
    text = str(err.value)
    assert text.startswith("run.toml:") and f": {key}: " in text and message in text, text


RANDOM = CHAIN.replace('kind = "constant"\nvalue = 10.0', 'kind = "random"\nprocess = "white"\nintensity = 20.0')


def test_random_temperature_is_reproducible_bit_for_bit():
    """Same seed, same bits (compiled loop and Python stepper draw the same numbers); another seed differs."""
    a = solve_trajectory(_run(RANDOM, ["solve.t_end=2", "solve.seed=7"]))
    b = solve_trajectory(_run(RANDOM, ["solve.t_end=2", "solve.seed=7"]))
    c = solve_trajectory(_run(RANDOM, ["solve.t_end=2", "solve.seed=8"]))
    assert np.array_equal(a.angle, b.angle)
    assert np.max(np.abs(a.angle - c.angle)) > 1e-6
    run = _run(RANDOM, ["solve.t_end=2", "solve.seed=7"])
    rows = list(python_chunks(run.model, stepper_options(run), {}, None, 4096))
    assert np.max(np.abs(np.concatenate([r[1] for r in rows]) - a.angle)) <= 1e-13


def test_validate_prints_thresholds_in_the_papers_notation():
    """gamma_c = 4 delta omega_2 / w0T^2 (floquet_table thresholds) and D/D_c (stochastic.json)."""
    import re

    from fpend.describe import describe

    from stochastic_cases import STOCHASTIC, config_text, scenario

    table = json.loads((THERMO_DIR / "floquet_table.json").read_text())
    meta, _ = _case("TH2_tongue_in")
    run = _run(meta["fpend"]["toml"])
    text = "\n".join(describe(run.config, run.model))
    assert "omega_2 = 2 rad/s" in text
    gamma_c = float(re.search(r"gamma_c = alphaT A_c = ([0-9.eE+-]+)", text).group(1))
    assert gamma_c == pytest.approx(table["thresholds"]["k1_gamma_c_first_order"], rel=1e-5)
    run = _run(config_text("white_below", 10))
    text = "\n".join(describe(run.config, run.model))
    ratio = float(re.search(r"q/q_c = D/D_c = ([0-9.eE+-]+)", text).group(1))
    s = scenario("white_below")
    assert ratio == pytest.approx(s["noise"]["D"] / STOCHASTIC["boundaries"]["white"]["D_c_for_gamma_0.5"], rel=1e-4)


CONFIGS = Path(__file__).resolve().parent.parent / "configs"


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("thermo_*.toml")), ids=lambda p: p.stem)
def test_shipped_thermo_configs_validate(path):
    from fpend.api import load
    from fpend.describe import describe

    run = load(path)
    assert any("omega_2 = 2 rad/s" in line for line in describe(run.config, run.model))


@pytest.mark.parametrize("name, stable", [("thermo_principal_tongue", False), ("thermo_main_resonance", True),
                                          ("thermo_half_resonance", True)])
def test_shipped_resonance_configs_stability(name, stable):
    from fpend.api import load
    from fpend.stability import floquet

    assert floquet(load(CONFIGS / f"{name}.toml").model).stable == stable
