"""Dampers on spherical pendula (docs/MODEL.md §5, docs/NUMERICS.md "Spherical pendula"): RATTLE
with the damper forces explicit in the first half step and implicit in the rate update.

Independent checks: motion started in the x-z plane stays there and is the planar exact-geometry
model's (a different scheme, fpend/backends/exact_step.py); order 2; the energy balance kinetic +
potential + absorbed work = initial; the element output's damper force b x'.
"""

from __future__ import annotations

import numpy as np
import pytest

from fpend.api import Run, solve_trajectory
from fpend.config import parse_config_text
from fpend.model import build_model

_BASE = """
[system]
pendula = 2
mass = [1.0, 1.4]
length = [1.0, 0.8]
gravity = 9.81
geometry = "exact"
pivot_spacing = 0.6
{motion}
[[element]]
kind = "spring"
arm = 0.7
stiffness = 6.0
links = [[1, 2]]
[[element]]
kind = "damper"
arm = 0.5
coefficient = 0.4
links = [[1, 2], [2, 0]]
[initial]
angle = [0.9, -0.4]
velocity = [0.0, 0.5]
{azimuth}
[solve]
backend = "timestep"
t_end = 5.0
dt = 1e-3
output_dt = 0.05
[output]
energy = true
elements = true
"""
SPHERICAL = 'motion = "spherical"'
OUT_OF_PLANE = "azimuth = [0.3, -0.2]\nazimuth_velocity = [0.5, 0.0]"


def _solve(text: str, overrides=()):
    loaded = parse_config_text(text, "<test>", overrides)
    return solve_trajectory(Run(loaded, build_model(loaded.config)))


def test_planar_start_matches_the_planar_exact_geometry_model():
    planar = _solve(_BASE.format(motion="", azimuth=""), ["solve.extrapolate=richardson"])
    space = _solve(_BASE.format(motion=SPHERICAL, azimuth=""), ["solve.extrapolate=richardson"])
    phi = planar.angle
    expected = np.stack([np.sin(phi), np.zeros_like(phi), -np.cos(phi)], axis=-1)
    assert np.max(np.abs(space.spherical["direction"] - expected)) < 1e-8
    assert np.max(np.abs(space.force - planar.force)) < 1e-7 * np.max(np.abs(planar.force))
    assert space.energy[-1, 3] == pytest.approx(planar.energy[-1, 3], rel=1e-8)  # absorbed work


@pytest.fixture(scope="module")
def out_of_plane_runs():
    """The out-of-plane start at dt = 4e-3, 2e-3, 1e-3 (the config's own) and 5e-4; read only."""
    text = _BASE.format(motion=SPHERICAL, azimuth=OUT_OF_PLANE)
    return {dt: _solve(text, [f"solve.dt={dt}"]) for dt in (4e-3, 2e-3, 1e-3, 5e-4)}


def test_order_two_and_energy_balance_out_of_plane(out_of_plane_runs):
    text = _BASE.format(motion=SPHERICAL, azimuth=OUT_OF_PLANE)
    runs = list(out_of_plane_runs.values())
    differences = [np.max(np.abs(a.spherical["direction"] - b.spherical["direction"])) for a, b in zip(runs[:-1], runs[1:])]
    orders = np.log2(np.array(differences[:-1]) / np.array(differences[1:]))
    assert np.all(orders > 1.8) and np.all(orders < 2.2), orders
    balance = [np.max(np.abs(r.energy[:, 4] - r.energy[0, 4])) / r.energy[0, 4] for r in runs]
    assert balance[2] < 1e-5 and 3.5 < balance[1] / balance[2] < 4.5, balance  # O(dt^2)
    assert runs[-1].energy[-1, 3] > 0.3 * runs[-1].energy[0, 4]  # the dampers do absorb
    extrapolated = _solve(text, ["solve.extrapolate=richardson"])
    assert np.max(np.abs(extrapolated.energy[:, 4] - extrapolated.energy[0, 4])) < 1e-6 * extrapolated.energy[0, 4]


def test_damper_force_is_b_times_the_elongation_rate(out_of_plane_runs):
    """x' from the output directions and rates: n . h (u_j' - u_i') (wall anchor fixed)."""
    traj = out_of_plane_runs[1e-3]  # the config as written (dt = 1e-3)
    assert traj.element_kind == ("spring", "damper", "damper")
    u = traj.spherical["direction"]
    theta, psi = traj.angle, traj.spherical["azimuth"]
    dtheta, dpsi = traj.angular_velocity, traj.spherical["azimuth_velocity"]
    du = np.stack([np.cos(theta) * np.cos(psi) * dtheta - np.sin(theta) * np.sin(psi) * dpsi,
                   np.cos(theta) * np.sin(psi) * dtheta + np.sin(theta) * np.cos(psi) * dpsi,
                   np.sin(theta) * dtheta], axis=-1)
    a1, a2 = 0.5 * u[:, 0], np.array([0.6, 0.0, 0.0]) + 0.5 * u[:, 1]
    unit = (a2 - a1) / np.linalg.norm(a2 - a1, axis=1)[:, None]
    rate = np.einsum("tc,tc->t", unit, 0.5 * (du[:, 1] - du[:, 0]))
    assert np.max(np.abs(traj.force[:, 1] - 0.4 * rate)) < 1e-12
