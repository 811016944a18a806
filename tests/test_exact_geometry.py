"""Exact element geometry (docs/MODEL.md §5): the N4 references, order 2, energy, every element kind.

N4 (tests/data/reference/networks/) are chains whose springs act along the true line between the
attachment points, at swings over 1 rad, solved independently (DOP853 at rtol 1e-13 and mpmath
Taylor). The default suite checks the first 6 s at dt = 1e-3 with Richardson extrapolation; the
full 30 s run with --runslow.
"""

from __future__ import annotations

import numpy as np
import pytest

from fpend.api import Run, solve_trajectory
from fpend.config import parse_config_text
from fpend.errors import ConfigError
from fpend.model import build_model

from networks_cases import case_names, exact_chain_text, load_case

EXACT_CASES = case_names(("N4",))
RELATIVE = 1e-7


def _run(text: str) -> Run:
    loaded = parse_config_text(text, "<test>")
    return Run(loaded, build_model(loaded.config))


def _energy(case, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The N4 energy from its stated equation (kinetic + gravity + springs on the true line)."""
    p = case.meta["parameters"]
    m, l, g, h, d = np.asarray(p["m"]), np.asarray(p["l"]), p["g"], p["h"], p["d"]
    k = np.asarray(p["k"])
    x = d * np.arange(len(m)) + h * np.sin(q)
    z = -h * np.cos(q)
    stretch = np.hypot(np.diff(x, axis=1), np.diff(z, axis=1)) - d
    return (0.5 * m * l**2 * v**2).sum(axis=1) + (m * g * l * (1 - np.cos(q))).sum(axis=1) + (0.5 * k * stretch**2).sum(axis=1)


def _check(name: str, t_end: float) -> None:
    case = load_case(name)
    traj = solve_trajectory(_run(exact_chain_text(case, t_end, 1e-3, "richardson")))
    rows = len(traj.time)
    scale = case.meta["max_abs_q"]
    error = np.max(np.abs(traj.angle - case.arrays["q"][:rows]))
    assert error <= RELATIVE * scale, f"{name}: angle error {error:.3e}"
    # the small-angle model is far off at these swings: the comparison means something
    assert np.max(np.abs(case.arrays["q_linear_model"][:rows] - case.arrays["q"][:rows])) > 1e3 * error
    energy = _energy(case, traj.angle, traj.angular_velocity)
    drift = np.max(np.abs(energy - energy[0])) / energy[0]
    assert drift <= 1e-7, f"{name}: relative energy drift {drift:.3e}"


@pytest.mark.parametrize("name", EXACT_CASES)
def test_exact_chain_first_6_seconds(name):
    _check(name, 6.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", EXACT_CASES)
def test_exact_chain_full_horizon(name):
    _check(name, load_case(name).meta["time_grid"]["T"])


def test_plain_scheme_is_second_order_on_n4():
    case = load_case("N4_n3")
    errors = []
    for dt in (2.5e-3, 1.25e-3, 6.25e-4):  # each divides output_dt = 0.025: uniform steps
        traj = solve_trajectory(_run(exact_chain_text(case, 2.0, dt)))
        errors.append(np.max(np.abs(traj.angle - case.arrays["q"][: len(traj.time)])))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 1.9) and np.all(orders < 2.1), orders


_ALL_KINDS = """
[system]
pendula = 3
gravity = 9.81
ends = "fixed"
{geometry}

[[element]]
kind = "spring"
arm = 0.6
stiffness = 3.0
cubic = 0.5

[[element]]
kind = "damper"
arm = 0.5
coefficient = 0.2

[[element]]
kind = "hereditary"
arm = 0.8
stiffness = 2.0
stiffness_long = 0.5
relaxation_time = 0.3

[[element]]
kind = "creep"
arm = 0.7
c0 = 0.4
c_alpha = 1.2
alpha = 0.6

[initial]
angle = [{a}, {b}, 0.0]
velocity = [0.0, {c}, 0.0]

[solve]
backend = "timestep"
t_end = 2.0
dt = 2e-3
output_dt = 0.02
"""


def test_every_element_kind_tends_to_the_small_angle_model():
    """At swings of 1e-4 rad the true-line geometry differs from the lever geometry by O(phi^2)
    relative: the exact assembly of springs, dampers, hereditary and creep elements (the memory
    elements fed the true elongation history) must agree with the small model to about that."""
    amplitude = 1e-4
    values = dict(a=amplitude, b=-0.5 * amplitude, c=2 * amplitude)
    small = solve_trajectory(_run(_ALL_KINDS.format(geometry="", **values)))
    exact = solve_trajectory(_run(_ALL_KINDS.format(geometry='geometry = "exact"\npivot_spacing = 1.5', **values)))
    difference = np.max(np.abs(exact.angle - small.angle)) / amplitude
    assert difference < 1e-6, difference
    # and at 0.3 rad they part by far more than the scheme's error: the geometry is really exact
    values = dict(a=0.3, b=-0.15, c=0.6)
    small = solve_trajectory(_run(_ALL_KINDS.format(geometry="", **values)))
    exact = solve_trajectory(_run(_ALL_KINDS.format(geometry='geometry = "exact"\npivot_spacing = 1.5', **values)))
    assert np.max(np.abs(exact.angle - small.angle)) / 0.3 > 1e-3


def test_exact_geometry_is_second_order_with_memory_elements():
    """Order 2 with dampers, hereditary and creep elements on the true line (self-convergence)."""
    values = dict(a=0.6, b=-0.3, c=0.5)
    text = _ALL_KINDS.format(geometry='geometry = "exact"\npivot_spacing = 1.5', **values)
    runs = [solve_trajectory(_run(text.replace("dt = 2e-3", f"dt = {dt!r}"))).angle for dt in (5e-3, 2.5e-3, 1.25e-3, 6.25e-4)]
    differences = [np.max(np.abs(a - b)) for a, b in zip(runs[:-1], runs[1:])]
    orders = np.log2(np.array(differences[:-1]) / np.array(differences[1:]))
    assert np.all(orders > 1.85) and np.all(orders < 2.15), orders


@pytest.mark.parametrize(
    "edit, message",
    [
        ('geometry = "exact"', "needs pivot_spacing"),
        ("pivot_spacing = 1.0", 'applies with geometry = "exact"'),
        ('geometry = "exact"\npivot_spacing = 1.0\npivots = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]', "not both"),
        ('geometry = "exact"\npivots = [[0, 0, 0], [1, 0, 0]]', "expected 3 points"),
        # dampers on spherical pendula are implemented (tests/test_spherical_dampers.py): the next kind is refused
        ('motion = "spherical"\npivot_spacing = 1.0', "hereditary elements on spherical pendula are not implemented yet"),
        ('motion = "spherical"\ngeometry = "small"', 'couples pendula in exact geometry'),
    ],
)
def test_geometry_refusals(edit, message):
    with pytest.raises(ConfigError, match=message):
        parse_config_text(_ALL_KINDS.format(geometry=edit, a=0.1, b=0.0, c=0.0), "bad.toml")


def test_rest_length_needs_exact_geometry():
    text = _ALL_KINDS.format(geometry="", a=0.1, b=0.0, c=0.0).replace("cubic = 0.5", "cubic = 0.5\nrest_length = 1.0")
    with pytest.raises(ConfigError, match="element.0.rest_length"):
        parse_config_text(text, "bad.toml")


def test_explicit_pivots_anchor_and_rest_length_against_an_ode_solver():
    """One pendulum on an explicit pivot, a prestressed cubic spring to a wall anchor off the
    swing plane: the equation written out here, J phi'' = -m g l sin phi - dV/dphi with
    V = c (x^2/2 + eps x^4/4), x = |a(phi) - anchor| - rho_0, solved by DOP853 at rtol 1e-12."""
    from scipy.integrate import solve_ivp

    m, l, g, h, c, eps, rest = 1.3, 0.9, 9.81, 0.7, 25.0, 2.0, 0.4
    pivot, anchor = np.array([0.2, 0.1, 1.0]), np.array([-0.5, 0.3, 0.2])
    text = f"""
[system]
pendula = 1
mass = {m}
length = {l}
gravity = {g}
geometry = "exact"
pivots = [[{pivot[0]}, {pivot[1]}, {pivot[2]}]]
[[element]]
kind = "spring"
arm = {h}
stiffness = {c}
cubic = {eps}
rest_length = {rest}
anchor = [{anchor[0]}, {anchor[1]}, {anchor[2]}]
links = [[0, 1]]
[initial]
angle = [0.9]
velocity = [-0.5]
[solve]
backend = "timestep"
t_end = 3.0
dt = 1e-3
output_dt = 0.05
extrapolate = "richardson"
"""
    traj = solve_trajectory(_run(text))

    def rhs(t, y):
        phi, omega = y
        a = pivot + h * np.array([np.sin(phi), 0.0, -np.cos(phi)])
        d = a - anchor
        x = np.linalg.norm(d) - rest
        dx = d @ (h * np.array([np.cos(phi), 0.0, np.sin(phi)])) / np.linalg.norm(d)
        force = c * (x + eps * x**3)
        return [omega, (-m * g * l * np.sin(phi) - force * dx) / (m * l**2)]

    ode = solve_ivp(rhs, (0.0, 3.0), [0.9, -0.5], method="DOP853", rtol=1e-12, atol=1e-13, t_eval=traj.time)
    assert np.max(np.abs(traj.angle[:, 0] - ode.y[0])) < 1e-7
    assert np.max(np.abs(traj.angular_velocity[:, 0] - ode.y[1])) < 1e-6
