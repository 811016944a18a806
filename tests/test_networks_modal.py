"""The modal (exact Laplace) back end with massless nodes (docs/MODEL.md §5, docs/NUMERICS.md):
N1-N3 to 1e-10 over the full reference horizons, `auto` routing, node chains of springs, and
`fpend modes` of node systems (condensation with the elements as they act at t = 0+, roots of
the characteristic function).

The references (tests/data/reference/networks/) were computed independently (residues + branch
cut in mpmath, Talbot; partial fractions of the quintic for N2) and are accurate to ~1e-15.
"""

from __future__ import annotations

import numpy as np
import pytest

from fpend.api import Run, compute_modes, solve_trajectory
from fpend.backends import choose_backend
from fpend.config import parse_config_text
from fpend.model import build_model

from networks_cases import TWO_NODES_DAMPER_CREEP, case_names, config_text, load_case

NODE_CASES = case_names(("N1", "N2", "N3"))
RELATIVE = 1e-10  # of the largest angle (issue 13: "the modal back end meets N1-N3 to 1e-10")


def _run(text: str, overrides=()) -> Run:
    loaded = parse_config_text(text, "<test>", overrides)
    return Run(loaded, build_model(loaded.config))


def _modal_text(case, backend: str = "modal") -> str:
    text = config_text(case, case.meta["time_grid"]["T"], 1e-3)
    return text.replace('backend = "timestep"', f'backend = "{backend}"\ntolerance = 1e-12')


@pytest.mark.parametrize("name", NODE_CASES)
def test_modal_meets_node_reference_full_horizon(name):
    """Angles, angular velocities and node displacement at every reference time, 0 to T."""
    case = load_case(name)
    traj = solve_trajectory(_run(_modal_text(case)))
    assert np.allclose(traj.time, case.arrays["t"], rtol=0, atol=1e-12)
    scale = case.meta["max_abs_q"]
    errors = {
        "angle": np.max(np.abs(traj.angle - case.arrays["q"])),
        "velocity": np.max(np.abs(traj.angular_velocity - case.arrays["dq"])),
        "node": np.max(np.abs(traj.node_displacement[:, 0] - case.node_displacement)),
    }
    assert all(e <= RELATIVE * scale for e in errors.values()), f"{name}: {errors}"


def test_auto_chooses_modal_for_linear_node_systems():
    case = load_case("N1_1")
    run = _run(config_text(case, 1.0, 1e-3).replace('backend = "timestep"', 'backend = "auto"'))
    backend, note = choose_backend("auto", run.model)
    assert backend.name == "modal", note
    # exact gravity (sin phi) keeps nodes on the time stepper
    nonlinear = _run(config_text(case, 1.0, 1e-3).replace('gravity_model = "linear"', 'gravity_model = "exact"'))
    assert choose_backend("auto", nonlinear.model)[0].name == "timestep"


def test_modal_node_start_is_the_consistent_start():
    """N1: the creep element is rigid at t = 0+ (the node starts with the pendulum); N2: the node
    jumps to the balance of ks and the momentary stiffness c. The Laplace solution is not told
    u(0+) (the node rows of b are zero): it must come out of Z(p)^-1 b as p -> infinity."""
    for name in ("N1_1", "N2_3_asym"):
        case = load_case(name)
        text = config_text(case, 0.001, 1e-6).replace('backend = "timestep"', 'backend = "modal"\ntolerance = 1e-12')
        text = text.replace("output_dt = 0.025", "output_dt = 1e-6")
        traj = solve_trajectory(_run(text))
        start = _run(text).model.initial_node[0]
        # the first output after 0 is 1e-6 later: continuous start (N1 creeps like t^alpha)
        assert traj.node_displacement[1, 0] == pytest.approx(start, abs=2e-3 * abs(start))


_SPRING = '[[element]]\nkind = "spring"\narm = 0.5\nstiffness = {k}\nlinks = [{link}]\n'
_SERIES = """
[system]
pendula = 1
gravity = 9.81
gravity_model = "linear"
{nodes}
{elements}
[initial]
angle = [0.3]
velocity = [1.0]
[solve]
backend = "modal"
tolerance = 1e-12
t_end = 5.0
output_dt = 0.05
"""


def test_chain_of_node_springs_is_one_series_spring_modal():
    """pendulum - k1 - a - k2 - b - k3 - wall acts as 1/(1/k1 + 1/k2 + 1/k3) (a linear eigenproblem
    after static condensation): same motion as one spring, the nodes split the deflection by
    compliance."""
    chain = _SERIES.format(
        nodes='[[node]]\nname = "a"\n[[node]]\nname = "b"',
        elements=_SPRING.format(k=2.0, link='[1, "a"]') + _SPRING.format(k=4.0, link='["a", "b"]')
        + _SPRING.format(k=4.0, link='["b", 0]'),
    )
    single = _SERIES.format(nodes="", elements=_SPRING.format(k=1.0, link="[0, 1]"))
    a, b = solve_trajectory(_run(chain)), solve_trajectory(_run(single))
    assert np.max(np.abs(a.angle - b.angle)) < 1e-12
    assert np.max(np.abs(a.angular_velocity - b.angular_velocity)) < 1e-11
    attach = 0.5 * a.angle[:, 0]
    assert np.max(np.abs(a.node_displacement[:, 0] - 0.5 * attach)) < 1e-12
    assert np.max(np.abs(a.node_displacement[:, 1] - 0.25 * attach)) < 1e-12


def test_modal_agrees_with_time_stepper_on_damper_and_two_nodes():
    """A damper and a creep element meeting at nodes (no reference): modal against the Richardson-
    extrapolated time stepper, which meets the references to 1e-7."""
    text = """
[system]
pendula = 2
mass = [1.0, 1.5]
length = [1.0, 0.8]
gravity = 1.0
gravity_model = "linear"
""" + TWO_NODES_DAMPER_CREEP + """[solve]
backend = "modal"
tolerance = 1e-12
t_end = 4.0
dt = 1e-3
output_dt = 0.1
"""
    exact = solve_trajectory(_run(text))
    stepped = solve_trajectory(_run(text, ["solve.backend=timestep", "solve.extrapolate=richardson"]))
    assert np.max(np.abs(exact.angle - stepped.angle)) < 1e-7 * 0.1
    assert np.max(np.abs(exact.node_displacement - stepped.node_displacement)) < 1e-7 * 0.1


# ---- fpend modes --------------------------------------------------------------------------


@pytest.mark.parametrize("name", case_names(("N1",)))
def test_modes_of_node_system_are_the_modal_roots(name):
    """Elastic frequency: the nodes condensed with the RL creep element rigid, as at t = 0+
    (docs/MODEL.md §5; the reference's momentary frequency sqrt(w2 + k)); damped frequency and
    decay rate: the principal-sheet root of the characteristic function, which the modal back
    end sums the residues of."""
    case = load_case(name)
    modes = compute_modes(_run(config_text(case, 1.0, 1e-3)))
    reference = case.meta["modal"]
    assert modes.frequency[0] == pytest.approx(reference["momentary_frequency"], rel=1e-12)
    assert modes.extra["damped_frequency"].values[0] == pytest.approx(reference["damped_frequency"], rel=1e-10)
    assert modes.extra["decay_rate"].values[0] == pytest.approx(reference["decay_rate"], rel=1e-10)


def test_modes_of_hereditary_node_system_match_the_quintic_roots():
    """N2: the five roots of the quintic Q(p): two oscillating pairs and one relaxation root."""
    from fpend.api import _modes_and_relaxation

    case = load_case("N2_1")
    modes, relaxation = _modes_and_relaxation(_run(config_text(case, 1.0, 1e-3)))
    roots = [complex(*r) for r in case.meta["modal"]["roots_Q"]]
    upper = sorted((r for r in roots if r.imag > 0), key=lambda r: r.imag)
    assert np.sort(modes.extra["damped_frequency"].values) == pytest.approx([r.imag for r in upper], rel=1e-10)
    assert np.sort(modes.extra["decay_rate"].values) == pytest.approx(sorted(-r.real for r in upper), abs=1e-12)
    real = [-r.real for r in roots if r.imag == 0]
    assert relaxation == pytest.approx(real, rel=1e-10)
