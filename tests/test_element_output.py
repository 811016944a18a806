"""`[output] elements`: per-element `/trajectory/elongation` and `/trajectory/force` (README,
"Output layout"; fpend/element_output.py).

Checked against independent quantities: the N1/N2 references' link force, tension and creep
elongation (tests/data/reference/networks/), the lever geometry x = h (phi_j - phi_i), the laws
F = c x and F = b x', attachment distances computed here from the angles (exact geometry, space),
and the force balance at massless nodes (sum_e B_(e,node) F_e = 0).
"""

from __future__ import annotations

import numpy as np
import pytest

from fpend.api import Run, solve_trajectory
from fpend.config import parse_config_text
from fpend.errors import ConfigError
from fpend.model import build_model

from networks_cases import TWO_NODES_DAMPER_CREEP, config_text, exact_chain_text, load_case, spherical_text

ELEMENTS = "\n[output]\nelements = true\n"


def _run(text: str, overrides=()) -> Run:
    loaded = parse_config_text(text, "<test>", overrides)
    return Run(loaded, build_model(loaded.config))


def _node_imbalance(run: Run, force: np.ndarray) -> np.ndarray:
    """max over nodes of |sum_e B_(e,node) F_e| per row (config order of the columns)."""
    from fpend.element_output import element_sets, element_table

    model = run.model
    blocks = [elements.incidence.toarray()[:, model.n :] for _, elements in element_sets(model) if elements.count]
    incidence = np.vstack(blocks)[element_table(model).order]
    return np.max(np.abs(force @ incidence), axis=1)


def test_n1_elongations_and_forces_match_the_reference():
    """pendulum - creep - node - spring - wall: the spring's tension is the reference link force
    k y, its elongation the node displacement; the creep elongation is u - h phi (= -e of the
    reference); the creep tension balances the spring at the node."""
    case = load_case("N1_1")
    run = _run(config_text(case, 6.0, 1e-3, "richardson") + ELEMENTS)
    traj = solve_trajectory(run)
    rows = len(traj.time)
    assert traj.element_kind == ("creep", "spring") and traj.element_link == ("1-a", "a-0")
    scale = case.meta["max_abs_q"]
    force_scale = np.max(np.abs(case.arrays["link_force"]))
    assert np.max(np.abs(traj.elongation[:, 0] + case.arrays["creep_elongation"][:rows])) <= 1e-7 * scale
    assert np.max(np.abs(traj.elongation[:, 1] - case.node_displacement[:rows])) <= 1e-7 * scale
    assert np.max(np.abs(traj.force[:, 1] - case.arrays["link_force"][:rows])) <= 1e-7 * force_scale
    # RL creep: its force at t = 0+ is set by the node's balance, not by the state: NaN there
    assert np.isnan(traj.force[0, 0]) and np.all(np.isfinite(traj.force[1:]))
    assert np.max(_node_imbalance(run, traj.force[1:])) <= 1e-7 * force_scale


def test_n2_hereditary_tension_matches_the_reference():
    """spring - node - standard linear solid: both carry the reference tension T = ks (u - h phi1)."""
    case = load_case("N2_3_asym")
    run = _run(config_text(case, 6.0, 1e-3, "richardson") + ELEMENTS)
    traj = solve_trajectory(run)
    rows = len(traj.time)
    assert traj.element_kind == ("spring", "hereditary", "spring")
    tension = case.arrays["link_tension"][:rows]
    scale = np.max(np.abs(tension))
    assert np.max(np.abs(traj.force[:, 0] - tension)) <= 1e-7 * scale
    assert np.max(np.abs(traj.force[:, 1] - tension)) <= 1e-7 * scale
    # the momentary start: the hereditary element answers its initial elongation with c
    p = case.meta["physical_parameters"]
    assert traj.force[0, 1] == pytest.approx(p["hereditary_stiffness"] * traj.elongation[0, 1], rel=1e-13)
    assert np.max(_node_imbalance(run, traj.force)) <= 1e-7 * scale


_CHAIN = """
[system]
pendula = 3
mass = [1.0, 1.3, 0.8]
length = [1.0, 0.7, 1.2]
gravity = 9.81
ends = "fixed"
{nodes}
[[element]]
kind = "spring"
arm = 0.6
stiffness = 4.0
cubic = 0.5
{spring_links}
[[element]]
kind = "damper"
arm = 0.4
coefficient = 0.3
links = [[1, 2], [2, 3]]
[initial]
angle = [0.4, -0.2, 0.1]
velocity = [0.0, 1.0, 0.0]
[solve]
backend = "timestep"
t_end = 2.0
dt = 1e-3
output_dt = 0.01
[output]
elements = true
"""


@pytest.mark.parametrize("compiled", [True, False])
def test_chain_elongation_is_lever_geometry_and_laws_hold(compiled, monkeypatch):
    """Small geometry: x = h (phi_j - phi_i) (wall links h phi_i), F = c (x + cubic x^3), F = b x'
    to round-off, in the compiled route and in the Python stepper alike."""
    if not compiled:
        import fpend.backends.timestep as timestep

        monkeypatch.setattr(timestep, "compiled_applies", lambda model, options: False)
    text = _CHAIN.format(nodes="", spring_links="")
    traj = solve_trajectory(_run(text))
    phi, rate = traj.angle, traj.angular_velocity
    # springs on the default links of a fixed-end chain: [0, 1], [1, 2], [2, 3], [3, 0]
    expected_x = np.column_stack([0.6 * phi[:, 0], 0.6 * (phi[:, 1] - phi[:, 0]), 0.6 * (phi[:, 2] - phi[:, 1]),
                                  0.6 * phi[:, 2]])
    assert traj.element_kind == ("spring",) * 4 + ("damper",) * 2
    assert traj.element_table.tolist() == [1, 1, 1, 1, 2, 2]
    assert np.max(np.abs(traj.elongation[:, :4] - expected_x)) < 1e-15
    assert np.max(np.abs(traj.force[:, :4] - 4.0 * (expected_x + 0.5 * expected_x**3))) < 1e-13
    damper_rate = 0.4 * np.column_stack([rate[:, 1] - rate[:, 0], rate[:, 2] - rate[:, 1]])
    assert np.max(np.abs(traj.force[:, 4:] - 0.3 * damper_rate)) < 1e-14


def test_spring_nodes_balance_to_round_off():
    """Springs through nodes: the node equation is algebraic and the trapezoidal rule keeps it
    (sum_e B F = 0) to round-off at every output, time stepper and modal alike."""
    text = _CHAIN.format(nodes='[[node]]\nname = "a"\n[[node]]\nname = "b"',
                         spring_links='links = [[1, "a"], ["a", "b"], ["b", 2], [2, 3], [3, 0]]')
    for overrides in ([], ["system.gravity_model=linear", "solve.backend=modal", "element.0.cubic=0"]):
        run = _run(text, overrides)
        traj = solve_trajectory(run)
        scale = np.max(np.abs(traj.force))
        assert np.max(_node_imbalance(run, traj.force)) < 1e-12 * scale
        # the node elongations: x = u - h phi at a pendulum end, u_b - u_a between nodes
        u = traj.node_displacement
        assert np.max(np.abs(traj.elongation[:, 0] - (u[:, 0] - 0.6 * traj.angle[:, 0]))) < 1e-15
        assert np.max(np.abs(traj.elongation[:, 1] - (u[:, 1] - u[:, 0]))) < 1e-15


def test_damper_and_creep_at_nodes_balance_at_the_scheme_order():
    """Memory elements and dampers at nodes: their tensions come from the history (creep
    c0 x + ca D^alpha x, D^alpha by a backward difference of I^(1-alpha) x; damper b x' with the
    node rate differenced likewise), so the node balance holds to O(dt^2): it shrinks by 4 or more when
    dt halves, and Richardson extrapolation takes it below 1e-7 of the forces."""
    text = """
[system]
pendula = 2
gravity = 1.0
gravity_model = "linear"
""" + TWO_NODES_DAMPER_CREEP + """[solve]
backend = "timestep"
t_end = 3.0
dt = 2e-3
output_dt = 0.1
[output]
elements = true
"""
    imbalance = []
    for dt in (2e-3, 1e-3):
        run = _run(text, [f"solve.dt={dt}"])
        traj = solve_trajectory(run)
        imbalance.append(np.max(_node_imbalance(run, traj.force[1:])))
    assert imbalance[0] / imbalance[1] > 3.0, imbalance  # order >= 1.6 (2 and above: start layer)
    run = _run(text, ["solve.dt=1e-3", "solve.extrapolate=richardson"])
    traj = solve_trajectory(run)
    # the node rates are weakly singular at the start (~ t^(alpha-1), docs/MODEL.md §5): the
    # backward differences settle to the scheme's accuracy after a few tenths of a second
    later = traj.time >= 0.5
    assert np.max(_node_imbalance(run, traj.force[later])) < 1e-7 * np.max(np.abs(traj.force[1:]))


def test_exact_geometry_elongation_is_the_attachment_distance():
    """N4: x = |a_2 - a_1| - rest, a_k = pivot_k + h (sin phi_k, -cos phi_k), rest the distance at rest."""
    case = load_case("N4_n2")
    p = case.meta["physical_parameters"]
    traj = solve_trajectory(_run(exact_chain_text(case, 2.0, 1e-3) + ELEMENTS))
    h, spacing = p["lever_arm"], p["pivot_spacing"]
    phi = traj.angle
    dx = spacing + h * (np.sin(phi[:, 1]) - np.sin(phi[:, 0]))
    dy = -h * (np.cos(phi[:, 1]) - np.cos(phi[:, 0]))
    x = np.hypot(dx, dy) - spacing
    assert np.max(np.abs(traj.elongation[:, 0] - x)) < 1e-14
    assert np.max(np.abs(traj.force[:, 0] - p["spring_stiffness"][0] * x)) < 1e-13


def test_spherical_elongation_is_the_distance_in_space():
    case = load_case("N5_sep")
    p = case.meta["physical_parameters"]
    traj = solve_trajectory(_run(spherical_text(case, 1.0, 1e-3) + ELEMENTS))
    u = traj.spherical["direction"]  # (time, pendulum, axis)
    a1 = p["lever_arm"] * u[:, 0]
    a2 = np.array([p["pivot_spacing"], 0.0, 0.0]) + p["lever_arm"] * u[:, 1]
    x = np.linalg.norm(a2 - a1, axis=1) - p["spring_rest_length"]
    assert np.max(np.abs(traj.elongation[:, 0] - x)) < 1e-13
    assert np.max(np.abs(traj.force[:, 0] - p["spring_stiffness"] * x)) < 1e-12


def test_routing_and_refusal():
    """Memory elements' forces need the stepper: auto takes it, modal by name is refused at the key."""
    case = load_case("N1_1")
    text = config_text(case, 1.0, 1e-3) + ELEMENTS
    from fpend.api import _backend_for

    auto = _run(text.replace('backend = "timestep"', 'backend = "auto"'))
    assert _backend_for(auto)[0].name == "timestep"
    modal = _run(text.replace('backend = "timestep"', 'backend = "modal"'))
    with pytest.raises(ConfigError, match="output.elements"):
        _backend_for(modal)


def test_hdf5_layout(tmp_path):
    from typer.testing import CliRunner

    from fpend.cli import app

    config = tmp_path / "n2.toml"
    config.write_text(config_text(load_case("N2_1"), 0.5, 1e-3) + ELEMENTS)
    out = tmp_path / "n2.h5"
    result = CliRunner().invoke(app, ["simulate", str(config), "-o", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(out, group="trajectory", engine="h5netcdf") as ds:
        for name, units in (("elongation", "m"), ("force", "N")):
            assert ds[name].dims == ("time", "element") and ds[name].attrs["units"] == units
        assert list(ds["element"].values) == [1, 2, 3]
        assert list(ds["element_kind"].values) == ["spring", "hereditary", "spring"]
        assert list(ds["element_link"].values) == ["1-a", "a-2", "1-2"]
        assert list(ds["element_table"].values) == [1, 2, 3]
    from fpend.hdf5 import read_file

    traj = read_file(out).trajectory
    assert traj.force.shape == (len(traj.time), 3) and traj.element_kind[1] == "hereditary"
