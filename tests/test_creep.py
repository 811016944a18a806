"""The time stepper on creep (fractional) models, against independent references.

* every creep case of tests/data/reference (families A, AC, B, C; RL and Caputo) at dt = 1e-3,
  tolerance 1e-10: max |q - q_ref| <= 1e-6 max |q_ref| over the reference grid;
* the observed order 2 over four step sizes for alpha = 0.1, 0.5, 0.9 and both definitions, from
  a stretched start, against the shipped reference cases (t <= 5) or, where the folder holds none,
  [H1]'s series (docs/MODEL.md §4) evaluated here in arbitrary precision;
* SOE against full-history product integration on a chain of 3;
* the limits alpha -> 0 (a spring c0 + ca) and alpha -> 1 (a spring c0 and a damper ca);
* a stiff element (c_alpha = 1e4) at a coarse step stays finite and bounded.

Run with ``-s`` to see the measured ratios, slopes and differences.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from reference import (
    plain_scheme_errors,
    CREEP_FAMILIES,
    case_config,
    case_names,
    case_params,
    config_text,
    creep_series,
    creep_series_term_by_term,
    load_case,
    max_error_on_grid,
    run_config,
)

ACCEPT_DT = 1e-3
ACCEPT_TOLERANCE = 1e-10
ACCEPT_RATIO = 1e-6


# ---- every reference case at dt = 1e-3 -------------------------------------------------------


@pytest.mark.parametrize("name", case_params(CREEP_FAMILIES))
def test_reference_case_plain_scheme_second_order(name):
    """The plain trapezoidal scheme converges to the reference at order 2: halving dt = 1e-3
    divides the max error by 4 (3.5 .. 4.5). Its own error at dt = 1e-3 is the phase error
    omega^3 dt^2 t / 12 (up to 2e-5 of the amplitude for the undamped cases); the 1e-6 acceptance
    at dt = 1e-3 is met with Richardson extrapolation (the next test)."""
    coarse, fine = plain_scheme_errors(name, ACCEPT_DT, tolerance=ACCEPT_TOLERANCE)
    assert coarse < 5e-5
    assert 3.5 <= coarse / fine <= 4.5, (coarse, fine)


@pytest.mark.parametrize("name", case_params(CREEP_FAMILIES))
def test_reference_case_richardson(name):
    """The same at dt = 1e-3 with ``solve.extrapolate = "richardson"`` (runs at dt and dt/2 combined)."""
    case = load_case(name)
    solution = run_config(case_config(case, dt=ACCEPT_DT, tolerance=ACCEPT_TOLERANCE, solve_extra={"extrapolate": "richardson"}))
    ratio = max_error_on_grid(solution, case.t, case.q) / float(np.max(np.abs(case.q)))
    print(f"\n{name} (Richardson): max error / max|q_ref| = {ratio:.3e}")
    assert ratio <= ACCEPT_RATIO


# ---- observed order 2 ---------------------------------------------------------------------------

ORDER_ALPHAS = (0.1, 0.5, 0.9)
DEFINITIONS = ("riemann-liouville", "caputo")
ORDER_T_END = 5.0
# four steps halving, each dividing the reference spacing 0.025 (so the outputs need no odd steps)
ORDER_DTS = [0.025 / 2**k for k in range(2, 6)]
ORDER_TOLERANCE = 1e-12
ORDER_MIN_SLOPE = 1.9
# the series stand-in for a definition/alpha the folder lacks: a = b = 1, stretched start
SERIES_CASE = dict(a=1.0, b=1.0, phi0=1.0, v0=0.3)


def _order_params() -> list:
    """Reference cases A_*/AC_* with alpha in ORDER_ALPHAS and phi0 != 0; the series otherwise."""
    params = []
    found = set()
    for name in case_names(("A", "AC")):
        case = load_case(name)
        alpha = float(case.parameters["alpha"])
        if any(abs(alpha - a) < 1e-12 for a in ORDER_ALPHAS) and case.q0[0] != 0.0:
            params.append(pytest.param(("reference", name), id=name))
            found.add((round(alpha, 12), case.derivative))
    for alpha in ORDER_ALPHAS:
        for derivative in DEFINITIONS:
            if (round(alpha, 12), derivative) not in found:
                params.append(pytest.param(("series", alpha, derivative), id=f"series-{derivative}-{alpha}"))
    return params


def _one_pendulum(alpha, derivative, a, b, phi0, v0, dt, t_end, output_dt, tolerance, history="soe"):
    """phi'' + b phi + a D^alpha phi = 0 posed as family A (gravity b, c0 = 0, c_alpha = a)."""
    return config_text(
        pendula=1,
        ends="fixed-free",
        gravity=b,
        elements=[{"kind": "creep", "arm": 1.0, "c0": 0.0, "c_alpha": a, "alpha": alpha, "derivative": derivative}],
        angle=[phi0],
        velocity=[v0],
        t_end=t_end,
        dt=dt,
        output_dt=output_dt,
        tolerance=tolerance,
        history=history,
    )


@pytest.mark.parametrize("spec", _order_params())
def test_observed_order_two(spec):
    errors = []
    if spec[0] == "reference":
        case = load_case(spec[1])
        rows = int(round(ORDER_T_END / case.grid_dt)) + 1
        for dt in ORDER_DTS:
            solution = run_config(case_config(case, dt=dt, t_end=ORDER_T_END, tolerance=ORDER_TOLERANCE))
            errors.append(max_error_on_grid(solution, case.t[:rows], case.q[:rows]))
        label = spec[1]
    else:
        _, alpha, derivative = spec
        output_dt = 0.025
        every = 8  # the series at t = 0, 0.2, ..., 5
        times = None
        reference = None
        for dt in ORDER_DTS:
            solution = run_config(
                _one_pendulum(alpha, derivative, dt=dt, t_end=ORDER_T_END, output_dt=output_dt, tolerance=ORDER_TOLERANCE, **SERIES_CASE)
            )
            if reference is None:
                times = solution.t[::every]
                reference = creep_series(times, alpha=alpha, derivative=derivative, **SERIES_CASE)
            errors.append(float(np.max(np.abs(solution.q[::every, 0] - reference))))
        label = f"series {derivative} alpha={alpha}"
    errors = np.array(errors)
    slopes = np.diff(np.log(errors)) / np.diff(np.log(ORDER_DTS))
    fitted = float(np.polyfit(np.log(ORDER_DTS), np.log(errors), 1)[0])
    print(f"\n{label}: errors {errors}, pairwise slopes {slopes}, fitted slope {fitted:.3f}")
    assert fitted >= ORDER_MIN_SLOPE, f"{label}: observed order {fitted:.3f} (pairwise {slopes})"


@pytest.mark.parametrize("derivative", ["riemann-liouville", "caputo"])
def test_creep_series_by_recurrence_is_the_term_by_term_sum(derivative):
    """tests/reference.py's creep series (the reference of the order and reference-case tests),
    summed by recurrence, is its term-by-term sum (to 1e-20) for two orders up to t = 1.5."""
    times = np.array([0.0, 0.05, 0.7, 1.5])
    for alpha in (0.1, 0.9):
        fast = creep_series(times, alpha=alpha, derivative=derivative, **SERIES_CASE)
        direct = creep_series_term_by_term(times, alpha=alpha, derivative=derivative, **SERIES_CASE)
        assert np.max(np.abs(fast - direct)) <= 1e-20


def test_series_reproduces_reference_cases():
    """The series stand-in of the order test agrees with the shipped reference where both exist."""
    names = [n for n in case_names(("A", "AC")) if n in ("A_r1_al0.50", "AC_r1_al0.50")]
    assert names, "reference cases A_r1_al0.50 and AC_r1_al0.50 are missing"
    for name in names:
        case = load_case(name)
        p = case.parameters
        index = np.arange(0, int(round(5.0 / case.grid_dt)) + 1, 8)
        series = creep_series(
            case.t[index], alpha=p["alpha"], a=p["a"], b=p["b"], phi0=case.q0[0], v0=case.v0[0], derivative=case.derivative
        )
        assert np.max(np.abs(series - case.q[index, 0])) <= 1e-13


# ---- SOE against the full history -----------------------------------------------------------------

CHAIN_ELEMENTS = [
    {"kind": "spring", "arm": 0.8, "stiffness": 0.7},
    {"kind": "creep", "arm": 1.0, "c0": 0.2, "c_alpha": 0.6, "alpha": 0.3},
    {
        "kind": "creep",
        "arm": 0.5,
        "c0": 0.0,
        "c_alpha": 1.5,
        "alpha": 0.75,
        "derivative": "caputo",
        "links": [[1, 2], [0, 1]],
    },
]


def _soe_chain_text(history: str, tolerance: float) -> str:
    """A chain of 3 (walls at both ends, unequal bodies, two creep orders, RL and Caputo), ~2000 steps."""
    return config_text(
        pendula=3,
        ends="fixed",
        gravity=9.81,
        mass=[1.0, 2.0, 0.5],
        length=[1.0, 0.7, 1.2],
        elements=CHAIN_ELEMENTS,
        angle=[0.1, 0.0, -0.05],
        velocity=[0.0, 0.2, 0.0],
        t_end=2.0,
        dt=1e-3,
        output_dt=0.01,
        tolerance=tolerance,
        history=history,
    )


@pytest.fixture(scope="module")
def full_history():
    """The reference: the full-history run. solve.tolerance sets the SOE's accuracy only; the full
    history sums every term, so its run is the same at either tolerance (bit for bit, checked
    when this fixture was introduced); it is computed once, at the stricter one."""
    return run_config(_soe_chain_text("full", 1e-10))


@pytest.mark.parametrize("tolerance", [1e-8, 1e-10])
def test_soe_matches_full_history(tolerance, full_history):
    """A chain of 3 (walls at both ends, unequal bodies, two creep orders, RL and Caputo), ~2000 steps."""
    soe = run_config(_soe_chain_text("soe", tolerance))
    full = full_history
    assert soe.counters["steps"] >= 2000
    assert np.array_equal(soe.t, full.t)
    dq = float(np.max(np.abs(soe.q - full.q)))
    dv = float(np.max(np.abs(soe.v - full.v)))
    print(f"\nSOE vs full, tolerance {tolerance:g}: max |dq| = {dq:.3e}, max |dv| = {dv:.3e}")
    assert dq <= 10 * tolerance
    assert dv <= 10 * tolerance


# ---- limits alpha -> 0 and alpha -> 1 ------------------------------------------------------------

C0, CA = 0.5, 1.5
LIMIT_T_END = 5.0


def _wall_run(elements, angle, velocity):
    return run_config(
        config_text(
            pendula=1,
            ends="fixed-free",
            gravity=1.0,
            elements=elements,
            angle=[angle],
            velocity=[velocity],
            t_end=LIMIT_T_END,
            dt=1e-3,
            output_dt=0.01,
            tolerance=1e-10,
        )
    )


def _creep(alpha, derivative):
    return {"kind": "creep", "arm": 1.0, "c0": C0, "c_alpha": CA, "alpha": alpha, "derivative": derivative}


SPRING_SUM = [{"kind": "spring", "arm": 1.0, "stiffness": C0 + CA}]
SPRING_AND_DAMPER = [{"kind": "spring", "arm": 1.0, "stiffness": C0}, {"kind": "damper", "arm": 1.0, "coefficient": CA}]


def _assert_shrinks(label, differences, scale):
    differences = np.array(differences)
    print(f"\n{label}: max |q - q_limit| = {differences} (amplitude {scale:.3g})")
    assert np.all(differences[1:] <= differences[:-1] / 5.0), differences
    assert differences[-1] <= 1e-2 * scale


@pytest.mark.parametrize(
    "derivative, angle, velocity",
    [("riemann-liouville", 0.2, 0.1), ("caputo", 0.0, 0.3)],
    ids=["RL-stretched", "Caputo-unstretched"],
)
def test_alpha_to_zero_is_spring_c0_plus_ca(derivative, angle, velocity):
    limit = _wall_run(SPRING_SUM, angle, velocity)
    differences = [np.max(np.abs(_wall_run([_creep(a, derivative)], angle, velocity).q - limit.q)) for a in (0.1, 1e-2, 1e-3)]
    _assert_shrinks(f"alpha -> 0 ({derivative})", differences, np.max(np.abs(limit.q)))


def test_alpha_to_zero_caputo_stretched_keeps_the_initial_offset():
    """Caputo: D^0_C x = x - x(0), so from a stretched start the limit is the spring c0 + ca about
    an offset equilibrium phi_eq = ca phi0 / (g + c0 + ca), not the plain spring (closed form here)."""
    phi0, v0, g = 0.2, 0.1, 1.0
    solution = _wall_run([_creep(1e-3, "caputo")], phi0, v0)
    omega = math.sqrt(g + C0 + CA)
    equilibrium = CA * phi0 / (g + C0 + CA)
    t = solution.t
    exact = equilibrium + (phi0 - equilibrium) * np.cos(omega * t) + v0 / omega * np.sin(omega * t)
    difference = float(np.max(np.abs(solution.q[:, 0] - exact)))
    plain = _wall_run(SPRING_SUM, phi0, v0)
    print(f"\nCaputo alpha=1e-3 stretched: vs offset spring {difference:.3e}, vs plain spring {np.max(np.abs(solution.q - plain.q)):.3e}")
    assert difference <= 2e-3 * phi0


@pytest.mark.parametrize(
    "derivative, angle, velocity",
    [("riemann-liouville", 0.0, 0.3), ("caputo", 0.2, 0.1)],
    ids=["RL-unstretched", "Caputo-stretched"],
)
def test_alpha_to_one_is_spring_c0_and_damper_ca(derivative, angle, velocity):
    limit = _wall_run(SPRING_AND_DAMPER, angle, velocity)
    differences = [np.max(np.abs(_wall_run([_creep(a, derivative)], angle, velocity).q - limit.q)) for a in (0.9, 0.99, 0.999)]
    _assert_shrinks(f"alpha -> 1 ({derivative})", differences, np.max(np.abs(limit.q)))


def test_alpha_to_one_rl_stretched_adds_the_start_impulse():
    """RL from a stretched start: D^1 of the jump 0 -> x0 at t = 0 is x0 delta(t), so the limit is the
    spring and damper started with the velocity kicked by -ca h^2 x0 / (m l^2) (here h = m = l = 1)."""
    angle, velocity = 0.2, 0.1
    limit = _wall_run(SPRING_AND_DAMPER, angle, velocity - CA * angle)
    differences = [
        np.max(np.abs(_wall_run([_creep(a, "riemann-liouville")], angle, velocity).q - limit.q)) for a in (0.9, 0.99, 0.999)
    ]
    _assert_shrinks("alpha -> 1 (RL, stretched, with the start impulse)", differences, np.max(np.abs(limit.q)))


# ---- a stiff element at a coarse step -------------------------------------------------------------


@pytest.mark.parametrize("gravity_model", ["linear", "exact"])
@pytest.mark.parametrize("derivative", DEFINITIONS)
@pytest.mark.parametrize("alpha", [0.1, 0.5, 0.9])
@pytest.mark.parametrize("angle, velocity", [(0.1, 0.0), (0.0, 0.5)], ids=["stretched", "kicked"])
def test_stiff_creep_stays_bounded(alpha, derivative, gravity_model, angle, velocity):
    """c_alpha = 1e4 with dt = 1e-2 over 20 s: finite, and |q| within 10 % of the start amplitude
    sqrt(phi0^2 + v0^2 / (g/l)) (the creep element is passive; gravity is the softest restoring moment)."""
    gravity = 9.81
    solution = run_config(
        config_text(
            pendula=1,
            ends="fixed-free",
            gravity=gravity,
            gravity_model=gravity_model,
            elements=[{"kind": "creep", "arm": 1.0, "c0": 0.0, "c_alpha": 1e4, "alpha": alpha, "derivative": derivative}],
            angle=[angle],
            velocity=[velocity],
            t_end=20.0,
            dt=1e-2,
            output_dt=1e-2,
            tolerance=1e-8,
        )
    )
    amplitude = math.hypot(angle, velocity / math.sqrt(gravity))
    assert solution.t[-1] == pytest.approx(20.0)
    assert np.all(np.isfinite(solution.q)) and np.all(np.isfinite(solution.v))
    assert np.max(np.abs(solution.q)) <= 1.1 * amplitude
    assert abs(solution.q[-1, 0]) <= amplitude


def test_stiff_creep_chain_stays_bounded():
    solution = run_config(
        config_text(
            pendula=3,
            ends="free",
            gravity=9.81,
            elements=[
                {"kind": "spring", "arm": 1.0, "stiffness": 1.0},
                {"kind": "creep", "arm": 1.0, "c0": 0.0, "c_alpha": 1e4, "alpha": 0.5},
            ],
            angle=[0.1, 0.0, -0.05],
            velocity=[0.0, 0.2, 0.0],
            t_end=20.0,
            dt=1e-2,
            output_dt=1e-2,
            tolerance=1e-8,
        )
    )
    assert np.all(np.isfinite(solution.q)) and np.all(np.isfinite(solution.v))
    # energy bound of a passive chain: 1/2 g phi_k^2 <= E(0) (kinetic + gravity + spring energy)
    q0, v0 = np.array([0.1, 0.0, -0.05]), np.array([0.0, 0.2, 0.0])
    energy = 0.5 * np.sum(v0**2) + 0.5 * 9.81 * np.sum(q0**2) + 0.5 * np.sum(np.diff(q0) ** 2)
    bound = math.sqrt(2.0 * energy / 9.81)
    print(f"\nstiff chain: max|q| = {np.max(np.abs(solution.q)):.3e}, energy bound {bound:.3e}")
    assert np.max(np.abs(solution.q)) <= 1.1 * bound
