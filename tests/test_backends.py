"""Back-end routing (`solve.backend`) and agreement of the three routes (docs/MODEL.md §4)."""

from __future__ import annotations

import subprocess
from pathlib import Path
import sys

import numpy as np
import pytest

from fpend.api import Run, solve_trajectory
from fpend.backends import choose_backend
from fpend.config import parse_config_text
from fpend.model import build_model

CHAIN = """
[system]
pendula = {n}
gravity = 1.0
gravity_model = "{gravity}"
[[element]]
kind = "spring"
arm = 1.0
stiffness = 0.5
[[element]]
kind = "creep"
arm = 1.0
c_alpha = 0.4
alpha = 0.6
[initial]
angle = {angle}
[solve]
backend = "{backend}"
t_end = {t_end}
dt = 1e-3
output_dt = 0.05
tolerance = 1e-10
extrapolate = "richardson"
"""


def run_of(text: str) -> Run:
    loaded = parse_config_text(text, "<test>")
    return Run(loaded, build_model(loaded.config))


def chain(backend: str, n: int = 20, gravity: str = "linear", t_end: float = 10.0) -> Run:
    angle = [round(float(0.1 * np.sin(1.3 * k)), 4) for k in range(n)]
    return run_of(CHAIN.format(n=n, gravity=gravity, angle=angle, backend=backend, t_end=t_end))


def test_three_routes_agree_on_a_chain_of_20():
    """modal (residues + cut), series (mpmath) and timestep (Richardson) on one homogeneous creep
    chain: the exact two to 1e-10, the stepper to its own accuracy (1e-7 here)."""
    results = {name: solve_trajectory(chain(name)) for name in ("modal", "series", "timestep")}
    scale = np.max(np.abs(results["modal"].angle))
    assert np.allclose(results["modal"].time, results["timestep"].time, rtol=0, atol=1e-12)
    assert np.max(np.abs(results["modal"].angle - results["series"].angle)) <= 1e-10 * scale
    assert np.max(np.abs(results["modal"].angle - results["timestep"].angle)) <= 1e-7 * scale
    assert np.max(np.abs(results["modal"].angular_velocity - results["series"].angular_velocity)) <= 1e-9 * scale


def test_auto_takes_modal_for_linear_and_timestep_otherwise():
    linear, _ = choose_backend("auto", chain("auto").model)
    assert linear.name == "modal"
    nonlinear, note = choose_backend("auto", chain("auto", gravity="exact").model)
    assert nonlinear.name == "timestep" and "gravity" in note


def test_auto_says_which_back_end_it_took(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(chain("auto", n=3).loaded.text)
    out = subprocess.run([sys.executable, "-m", "fpend", "simulate", str(cfg)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "auto chose modal" in out.stderr


@pytest.mark.parametrize("backend", ["modal", "series"])
def test_exact_back_ends_refuse_nonlinear_models_with_the_key(backend, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(chain(backend, n=3, gravity="exact").loaded.text)
    out = subprocess.run([sys.executable, "-m", "fpend", "simulate", str(cfg)], capture_output=True, text=True)
    assert out.returncode == 2
    [line] = out.stderr.strip().splitlines()
    assert "solve.backend" in line and "c.toml:" in line and "Traceback" not in out.stderr
    assert not (tmp_path / "c.h5").exists()


def test_auto_falls_back_to_timestep_when_the_exact_route_fails(tmp_path):
    """Caputo alpha = 0.01: the cut integrand does not decay within the modal back end's range,
    so `modal` exits 3 and `auto` hands over to the stepper, saying so. The quadrature fails at
    the first output times already (the same error at t_end = 1 as at the config's 20, as in
    tests/test_api.py), so the run stops at t = 1; `auto` runs in-process (the fallback is
    fpend's, not the process's; the exit status 3 of a process is checked on `modal`)."""
    from typer.testing import CliRunner

    from fpend.cli import app

    config = Path(__file__).resolve().parents[1] / "configs" / "surface_ratio_1.toml"
    sets = ["--set", "element.0.alpha=0.01", "--set", "element.0.derivative=caputo", "--set", "solve.t_end=1"]
    exact = subprocess.run([sys.executable, "-m", "fpend", "simulate", str(config), "-o", str(tmp_path / "m.h5"),
                            "--set", "solve.backend=modal", *sets], capture_output=True, text=True)
    assert exact.returncode == 3 and not (tmp_path / "m.h5").exists()
    assert "branch-cut quadrature did not reach the tolerance" in exact.stderr, exact.stderr
    auto = CliRunner().invoke(app, ["simulate", str(config), "-o", str(tmp_path / "a.h5"),
                                    "--set", "solve.backend=auto", *sets])
    assert auto.exit_code == 0, auto.stderr
    assert "fell back to timestep" in auto.stderr
    import h5py

    with h5py.File(tmp_path / "a.h5") as f:
        assert f.attrs["backend"] == "timestep"
        assert f["trajectory/angle"].shape[0] == len(f["trajectory/time"])
