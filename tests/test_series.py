"""The series back end (fpend.backends.series) against independent references.

References: the high-precision solutions in ``tests/data/reference`` (residues plus branch-cut
integrals, computed outside fpend; read at test time, never copied), [H1]'s double series
summed here term by term in mpmath at a few points (an implementation independent of the back
end's anchored Taylor scheme), and closed forms at the ends alpha = 0 and alpha = 1 (the damped
one also checked against scipy's ODE solver). Models are posed through the config, as the
reference README's table says.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fpend.backends import series
from fpend.backends.series import SeriesRefusal
from fpend.config import parse_config_text
from fpend.model import build_model

from reference import case_params as _cases
from reference import load_arrays as _load

CREEP_FAMILIES = ("A", "AC", "B", "C")


def _toml(value) -> str:
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(float(value)) if not isinstance(value, int) else str(value)


def config_text(*, pendula, ends, gravity, elements, angle, velocity, t_end=1.0, gravity_model="linear", mass=1.0, length=1.0) -> str:
    lines = [
        "[system]",
        f"pendula = {pendula}",
        f"mass = {_toml(mass)}",
        f"length = {_toml(length)}",
        f"gravity = {_toml(gravity)}",
        f'gravity_model = "{gravity_model}"',
        f'ends = "{ends}"',
    ]
    for element in elements:
        lines += ["", "[[element]]"] + [f"{k} = {_toml(v)}" for k, v in element.items()]
    lines += ["", "[initial]", f"angle = {_toml(angle)}", f"velocity = {_toml(velocity)}", "", "[solve]", 'backend = "series"', f"t_end = {_toml(t_end)}"]
    return "\n".join(lines) + "\n"


def model_of(text: str):
    return build_model(parse_config_text(text, "<test>").config)


def reference_model(meta: dict):
    """The fpend model of a reference case, posed as tests/data/reference/README.md says."""
    p = meta["parameters"]
    family = meta["name"].split("_", 1)[0]
    derivative = "caputo" if meta["definition"] == "Caputo" else "riemann-liouville"

    def creep(c0):
        return {"kind": "creep", "arm": 1.0, "c0": c0, "c_alpha": p["a"], "alpha": p["alpha"], "derivative": derivative}

    if family in ("A", "AC"):
        ends, gravity, elements = "fixed-free", p["omega0tilde2"], [creep(p["omega002"])]
    else:
        stiffness = p["omega002"] if family == "B" else p["wc2"]
        ends, gravity, elements = "free", p["w2"], [{"kind": "spring", "arm": 1.0, "stiffness": stiffness}, creep(0.0)]
    ic = meta["initial_conditions"]
    n = len(ic["q0"])
    return model_of(config_text(pendula=n, ends=ends, gravity=gravity, elements=elements, angle=ic["q0"], velocity=ic["v0"], t_end=meta["time_grid"]["T"]))


# ---------------------------------------------------------------------------- reference cases


@pytest.mark.parametrize("name", _cases(CREEP_FAMILIES))
def test_reference_case_angles_and_velocities(name):
    """Every creep case (A, B, C and their Caputo variants AC, B_4C, C_n5C) to 1e-10 of its
    largest angle (velocities: of the largest velocity) at every grid time up to t = 50."""
    meta, ref = _load(name)
    model = reference_model(meta)
    counters: dict = {}
    q, v, t1, t1t = series.solve(model, ref["t"], tolerance=1e-10, counters=counters)
    assert q.shape == ref["q"].shape and v.shape == ref["dq"].shape
    assert t1.shape == (model.n, ref["t"].size) and t1t.shape == t1.shape
    q_err = np.max(np.abs(q - ref["q"])) / np.max(np.abs(ref["q"]))
    v_err = np.max(np.abs(v - ref["dq"])) / np.max(np.abs(ref["dq"]))
    assert q_err < 1e-10, (q_err, counters)
    assert v_err < 1e-10, (v_err, counters)


@pytest.mark.parametrize("name", _cases(("A",)))
def test_creeping_modes_T1_T1tilde(name):
    """T1 and T1~ of family A (Riemann-Liouville) to 1e-10 absolute, with their derivatives
    consistent with the RL identities T1~' = T1 and q' from the reference."""
    meta, ref = _load(name)
    p = meta["parameters"]
    t1, t1t, d1, d1t = series.creep_modes(p["alpha"], p["a"], p["b"], ref["t"], 1e-10, derivatives=True)
    assert np.max(np.abs(t1 - ref["T1"])) < 1e-10
    assert np.max(np.abs(t1t - ref["T1tilde"])) < 1e-10
    assert np.max(np.abs(d1t - t1)) < 1e-10
    q0, v0 = meta["initial_conditions"]["q0"][0], meta["initial_conditions"]["v0"][0]
    assert np.max(np.abs(q0 * d1 + v0 * d1t - ref["dq"][:, 0])) < 1e-10 * max(1.0, np.max(np.abs(ref["dq"])))


@pytest.mark.parametrize("name", _cases(("B", "C")))
def test_reference_modal_data(name):
    """decompose: a_s, b_s, Laplacian eigenvalues and mode shapes equal the reference's modal data."""
    meta, ref = _load(name)
    plan = series.decompose(reference_model(meta))
    modes = meta["modes"]
    assert plan.n == len(modes)
    np.testing.assert_allclose(plan.eigenvalues, [m["lambda"] for m in modes], rtol=0, atol=1e-12)
    np.testing.assert_allclose(plan.a, [m["a_s"] for m in modes], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(plan.b, [m["b_s"] for m in modes], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.sqrt(plan.b), ref["elastic_frequencies"], rtol=1e-12)
    # same eigenvectors up to sign
    overlap = np.abs(np.sum(plan.shapes * ref["mode_shapes"], axis=0))
    np.testing.assert_allclose(overlap, 1.0, atol=1e-10)


# ---------------------------------------------------------------------------- [H1]'s series, summed here


def _mp_series_term_by_term(alpha, a, b, t, shift, caputo=False):
    """sum_k (-1)^k sum_j C(k,j) a^j b^(k-j) t^(2k + shift - alpha j) / Gamma(2k + shift + 1 - alpha j),
    summed term by term in mpmath with digits for the cancellation (docs/MODEL.md §4). ``caputo`` adds
    the phi0 term a t^(2k+2-alpha(j+1)) / Gamma(2k+3-alpha(j+1)) (shift must be 0)."""
    mpmath = pytest.importorskip("mpmath")
    r = series.growth_rate(alpha, a, b)
    with mpmath.workdps(30 + int(r * t / math.log(10)) + 10):
        mt, ma, mb, al = mpmath.mpf(t), mpmath.mpf(a), mpmath.mpf(b), mpmath.mpf(alpha)
        total = mpmath.mpf(0)
        k, quiet = 0, 0
        while quiet < 4:
            block = mpmath.mpf(0)
            for j in range(k + 1):
                coef = mpmath.binomial(k, j) * ma**j * mb ** (k - j)
                e = 2 * k + shift - al * j
                term = mt**e * mpmath.rgamma(e + 1)
                if caputo:
                    e2 = 2 * k + 2 - al * (j + 1)
                    term += ma * mt**e2 * mpmath.rgamma(e2 + 1)
                block += coef * term
            total += (-1) ** k * block
            quiet = quiet + 1 if (k > 2 * r * t + 5 and abs(block) < mpmath.mpf(10) ** -30) else 0
            k += 1
        return float(total)


def _mp_series(alpha, a, b, t, shift, caputo=False):
    """The double series of :func:`_mp_series_term_by_term`, the same terms, the same digits and the
    same stopping rule, with each term of a fixed j got from the one of k - 1 by the ratio
    C(k,j)/C(k-1,j) b t^2 / ((e+1)(e+2)), e the exponent at k - 1 (Gamma(e+3) = (e+2)(e+1)Gamma(e+1)):
    one power and one Gamma function per k instead of per term. Summed in mpmath as well (no
    shared code with the back end); test_recurrence_sum_is_the_term_by_term_sum compares the two."""
    mpmath = pytest.importorskip("mpmath")
    r = series.growth_rate(alpha, a, b)
    with mpmath.workdps(30 + int(r * t / math.log(10)) + 10):
        mt, ma, mb, al = mpmath.mpf(t), mpmath.mpf(a), mpmath.mpf(b), mpmath.mpf(alpha)
        t2 = mt * mt
        terms: list[list] = []  # per j: [exponent, term] (+ [exponent, term] of the Caputo phi0 part)
        total = mpmath.mpf(0)
        k, quiet = 0, 0
        while quiet < 4:
            for j, term in enumerate(terms):  # from k - 1 to k, for j < k
                ratio = mpmath.mpf(k) / (k - j) * mb * t2
                for at in range(0, len(term), 2):
                    e = term[at]
                    term[at], term[at + 1] = e + 2, term[at + 1] * ratio / ((e + 1) * (e + 2))
            e = 2 * k + shift - al * k  # the new j = k
            fresh = [e, ma**k * mt**e * mpmath.rgamma(e + 1)]
            if caputo:
                e2 = 2 * k + 2 - al * (k + 1)
                fresh += [e2, ma ** (k + 1) * mt**e2 * mpmath.rgamma(e2 + 1)]
            terms.append(fresh)
            block = mpmath.fsum(term[at] for term in terms for at in range(1, len(term), 2))
            total += (-1) ** k * block
            quiet = quiet + 1 if (k > 2 * r * t + 5 and abs(block) < mpmath.mpf(10) ** -30) else 0
            k += 1
        return float(total)


@pytest.mark.parametrize("caputo", [False, True])
def test_recurrence_sum_is_the_term_by_term_sum(caputo):
    """The reference of the next test, summed by recurrence, is the term-by-term sum (to 1e-20)."""
    for alpha, a, b in [(0.3, 2.0, 0.5), (0.45, 1.5, 0.0), (0.999999, 0.7, 1.2)]:
        for t in (0.0, 0.2, 1.3, 6.0):
            for shift in (0,) if caputo else (0, 1):
                direct = _mp_series_term_by_term(alpha, a, b, t, shift, caputo)
                assert abs(_mp_series(alpha, a, b, t, shift, caputo) - direct) <= 1e-20 * max(1.0, abs(direct))


@pytest.mark.parametrize(
    "alpha, a, b",
    [(0.3, 2.0, 0.5), (0.6, 0.4, 3.0), (0.45, 1.5, 0.0), (0.999999, 0.7, 1.2), (1e-6, 0.7, 1.2)],
    ids=["a2-b0.5", "a0.4-b3", "b0", "alpha-near-1", "alpha-near-0"],
)
@pytest.mark.parametrize("derivative", ["riemann-liouville", "caputo"])
def test_against_directly_summed_series(alpha, a, b, derivative):
    times = np.array([0.0, 0.2, 1.3, 6.0, 13.0, 21.5])
    t1, t1t = series.creep_modes(alpha, a, b, np.linspace(0.0, 21.5, 400).tolist() + times.tolist(), 1e-12, derivative=derivative)
    t1, t1t = t1[-times.size :], t1t[-times.size :]
    caputo = derivative == "caputo"
    for k, t in enumerate(times):
        assert abs(t1[k] - _mp_series(alpha, a, b, t, 0, caputo)) < 1e-12
        assert abs(t1t[k] - _mp_series(alpha, a, b, t, 1)) < 1e-12


def test_times_any_order_and_zero():
    times = np.array([12.0, 0.0, 3.5, 40.0, 0.01, 3.5])
    t1, t1t, d1, d1t = series.creep_modes(0.4, 1.0, 1.0, times, derivatives=True)
    order = np.argsort(times)
    s1, s1t = series.creep_modes(0.4, 1.0, 1.0, times[order])
    np.testing.assert_array_equal(t1[order], s1)
    np.testing.assert_array_equal(t1t[order], s1t)
    assert t1[1] == 1.0 and t1t[1] == 0.0 and d1t[1] == 1.0 and d1[1] == 0.0
    assert t1[2] == t1[5]


# ---------------------------------------------------------------------------- the alpha surface and its ends


def _damped_ode(a, b, y0, v0, times):
    from scipy.integrate import solve_ivp

    sol = solve_ivp(lambda t, y: [y[1], -a * y[1] - b * y[0]], (0.0, times[-1]), [y0, v0], t_eval=times, rtol=1e-12, atol=1e-14, method="DOP853")
    return sol.y[0]


@pytest.mark.parametrize("derivative", ["riemann-liouville", "caputo"])
@pytest.mark.parametrize("ratio", [1.0, 1.0 / 16.0, 1.0 / 9.0, 9.0])
def test_surface_ends_are_the_closed_forms(ratio, derivative):
    b = 1.0
    a = ratio * b
    times = np.linspace(0.0, 20.0, 201)
    t1, t1t = series.creep_mode_surface(np.array([0.0, 1.0]), ratio, times, b=b, derivative=derivative)
    w = math.sqrt(a + b)
    # alpha = 0: D^0 x = x (RL) or x - x(0) (Caputo): the oscillator of stiffness a + b
    expected0 = np.cos(w * times) if derivative == "riemann-liouville" else (a + b * np.cos(w * times)) / (a + b)
    np.testing.assert_allclose(t1[0], expected0, atol=1e-13)
    np.testing.assert_allclose(t1t[0], np.sin(w * times) / w, atol=1e-13)
    # alpha = 1: the damped oscillator; RL's phi0 part starts with phi'(0+) = -a (the limit of p/(p^2+ap+b))
    start = -a if derivative == "riemann-liouville" else 0.0
    np.testing.assert_allclose(t1[1], _damped_ode(a, b, 1.0, start, times), atol=1e-9)
    np.testing.assert_allclose(t1t[1], _damped_ode(a, b, 0.0, 1.0, times), atol=1e-9)


@pytest.mark.parametrize("derivative", ["riemann-liouville", "caputo"])
@pytest.mark.parametrize("ratio", [1.0, 1.0 / 16.0])
def test_surface_interior_converges_to_the_ends(ratio, derivative):
    times = np.linspace(0.0, 30.0, 301)
    alphas = np.array([0.0, 1e-6, 1e-3, 0.5, 1 - 1e-3, 1 - 1e-6, 1.0])
    t1, t1t = series.creep_mode_surface(alphas, ratio, times, derivative=derivative)
    for surface in (t1, t1t):
        near0 = np.max(np.abs(surface[1] - surface[0]))
        far0 = np.max(np.abs(surface[2] - surface[0]))
        near1 = np.max(np.abs(surface[5] - surface[6]))
        far1 = np.max(np.abs(surface[4] - surface[6]))
        assert near0 < 1e-4 and near1 < 1e-5
        # first order in alpha (resp. 1 - alpha): a thousand times closer
        assert 300 < far0 / near0 < 3000
        assert 300 < far1 / near1 < 3000
        assert np.max(np.abs(surface[3] - surface[0])) > 1e-2  # the middle is not an end
    assert t1.shape == (alphas.size, times.size)


def test_surface_middle_equals_creep_modes():
    times = np.linspace(0.0, 10.0, 51)
    t1, t1t = series.creep_mode_surface(np.array([0.25, 0.75]), 1.0 / 9.0, times, b=2.0)
    for i, alpha in enumerate((0.25, 0.75)):
        m1, m1t = series.creep_modes(alpha, 2.0 / 9.0, 2.0, times)
        np.testing.assert_array_equal(t1[i], m1)
        np.testing.assert_array_equal(t1t[i], m1t)


# ---------------------------------------------------------------------------- chains without creep, harmonic modes


def test_elastic_chain_is_harmonic_modes():
    """Springs only: every mode is cos/sin at omega_s = sqrt(w0t^2 + u_s c h^2/(m l^2))."""
    m, l, h, c, g = 1.3, 0.7, 0.5, 2.1, 9.81
    n = 4
    text = config_text(
        pendula=n, ends="free", gravity=g, mass=m, length=l,
        elements=[{"kind": "spring", "arm": h, "stiffness": c}], angle=[0.1, 0.0, -0.05, 0.02], velocity=[0.0, 0.3, 0.0, 0.0],
    )
    model = model_of(text)
    times = np.linspace(0.0, 5.0, 101)
    q, v, t1, t1t = series.solve(model, times)
    s = np.arange(n)
    omega = np.sqrt(g / l + 4 * c * h**2 / (m * l**2) * np.sin(s * np.pi / (2 * n)) ** 2)
    np.testing.assert_allclose(t1, np.cos(np.outer(omega, times)), atol=1e-14)
    np.testing.assert_allclose(t1t, np.sin(np.outer(omega, times)) / omega[:, None], atol=1e-14)
    # against the dense matrix exponential of the first-order system assembled here
    from scipy.linalg import expm

    lap = np.diag([1.0] + [2.0] * (n - 2) + [1.0]) - np.eye(n, k=1) - np.eye(n, k=-1)
    stiff = g / l * np.eye(n) + c * h**2 / (m * l**2) * lap
    system = np.block([[np.zeros((n, n)), np.eye(n)], [-stiff, np.zeros((n, n))]])
    y0 = np.r_[model.initial_angle, model.initial_velocity]
    exact = np.array([expm(system * t) @ y0 for t in times])
    np.testing.assert_allclose(q, exact[:, :n], atol=1e-12)
    np.testing.assert_allclose(v, exact[:, n:], atol=1e-12)


def test_homogeneous_chain_with_arms_and_masses():
    """b_s = w0t^2 + u_s (c + c0) h^2/(m l^2), a_s = u_s c_alpha h^2/(m l^2) with units that are not 1."""
    m, l, h = 2.0, 0.5, 0.3
    text = config_text(
        pendula=3, ends="free", gravity=9.81, mass=m, length=l,
        elements=[
            {"kind": "spring", "arm": h, "stiffness": 4.0},
            {"kind": "creep", "arm": h, "c0": 1.0, "c_alpha": 3.0, "alpha": 0.4},
        ],
        angle=[0.05, 0.0, 0.0], velocity=[0.0, 0.0, 0.0],
    )
    plan = series.decompose(model_of(text))
    u = 4 * np.sin(np.arange(3) * np.pi / 6) ** 2
    np.testing.assert_allclose(plan.b, 9.81 / l + u * 5.0 * h**2 / (m * l**2), rtol=1e-12)
    np.testing.assert_allclose(plan.a, u * 3.0 * h**2 / (m * l**2), rtol=1e-12, atol=1e-15)
    assert plan.a[0] == 0.0 and plan.alpha == 0.4


def test_refusal_helper_accepts_posable_models():
    text = config_text(pendula=2, ends="free", gravity=1.0, elements=[SPRING, _creep()], angle=[0.1, 0.0], velocity=[0.0, 0.0])
    assert series.refusal(model_of(text)) is None
    elastic = series.decompose(model_of(config_text(pendula=2, ends="free", gravity=1.0, elements=[SPRING], angle=[0.1, 0.0], velocity=[0.0, 0.0])))
    assert elastic.alpha is None and not np.any(elastic.is_creeping())


def test_one_pendulum_two_walls():
    """n = 1 is scalar whatever its wall links: 'fixed' doubles the link."""
    text = config_text(
        pendula=1, ends="fixed", gravity=1.0,
        elements=[{"kind": "creep", "arm": 1.0, "c0": 0.25, "c_alpha": 0.5, "alpha": 0.5}], angle=[0.1], velocity=[0.0],
    )
    plan = series.decompose(model_of(text))
    assert plan.b[0] == pytest.approx(1.5) and plan.a[0] == pytest.approx(1.0)


# ---------------------------------------------------------------------------- refusals


def _creep(alpha=0.5, derivative="riemann-liouville", **extra):
    return {"kind": "creep", "arm": 1.0, "c0": 0.0, "c_alpha": 0.5, "alpha": alpha, "derivative": derivative, **extra}


SPRING = {"kind": "spring", "arm": 1.0, "stiffness": 0.5}


@pytest.mark.parametrize(
    "kwargs, words, alternative",
    [
        (dict(elements=[SPRING, _creep(0.5), _creep(0.3)]), ["one creep order", "alpha = 0.3"], "modal"),
        (dict(elements=[SPRING, _creep(0.5, "caputo"), _creep(0.5)]), ["one creep order", "caputo"], "modal"),
        (dict(elements=[SPRING, _creep(), {"kind": "damper", "arm": 1.0, "coefficient": 0.1}]), ["damper"], "modal"),
        (dict(elements=[SPRING, _creep(), {"kind": "hereditary", "arm": 1.0, "stiffness": 1.0, "stiffness_long": 0.5, "relaxation_time": 2.0}]), ["hereditary"], "modal"),
        (dict(elements=[SPRING, _creep()], mass=[1.0, 2.0, 1.0]), ["inhomogeneous"], "modal"),
        (dict(elements=[SPRING, _creep()], length=[1.0, 1.0, 0.8]), ["inhomogeneous"], "modal"),
        (dict(elements=[{**SPRING, "links": [[1, 2], [2, 3]]}, {**SPRING, "stiffness": 0.2, "links": [[2, 3]]}, _creep()]), ["homogeneous free chain"], "modal"),
        (dict(elements=[{**SPRING, "links": [[1, 2], [2, 3], [1, 3]]}, _creep()]), ["homogeneous free chain"], "modal"),
        (dict(elements=[SPRING, _creep()], ends="fixed"), ["homogeneous free chain"], "modal"),
        (dict(elements=[SPRING, _creep()], gravity_model="exact"), ["nonlinear"], "timestep"),
        (dict(elements=[{**SPRING, "cubic": 2.0}, _creep()]), ["nonlinear"], "timestep"),
    ],
    ids=["two-alphas", "two-definitions", "damper", "hereditary", "masses", "lengths", "links-differ", "non-chain-link", "wall-link", "sin-gravity", "cubic-spring"],
)
def test_refusals_name_the_alternative(kwargs, words, alternative):
    base = dict(pendula=3, ends="free", gravity=1.0, angle=[0.1, 0.0, 0.0], velocity=[0.0, 0.0, 0.0])
    base.update(kwargs)
    model = model_of(config_text(**base))
    for call in (lambda: series.decompose(model), lambda: series.solve(model, np.linspace(0, 1, 11)), lambda: series.estimate_cost(model, np.linspace(0, 1, 11), 1e-10)):
        with pytest.raises(SeriesRefusal) as info:
            call()
        message = str(info.value)
        assert f'backend = "{alternative}"' in message
        assert 'backend = "timestep"' in message
        for word in words:
            assert word in message
        assert info.value.alternative == alternative
    assert series.refusal(model) == str(info.value)


def test_cost_refusal_and_estimate():
    text = config_text(pendula=1, ends="fixed-free", gravity=1.0, elements=[_creep(0.9, c_alpha=9.0)], angle=[1.0], velocity=[0.0])
    model = model_of(text)
    cheap = series.estimate_cost(model, np.linspace(0, 10, 401), 1e-10)
    assert {"digits", "terms", "anchors", "estimated_seconds", "modes"} <= set(cheap)
    assert 0 < cheap["estimated_seconds"] < 10 and cheap["digits"] > 15
    # digits follow r t / ln 10 (r the root of r^2 = a r^alpha + b)
    r = series.growth_rate(0.9, 9.0, 1.0)
    longer = series.estimate_cost(model, np.linspace(0, 40, 401), 1e-10)
    assert longer["digits"] - cheap["digits"] == pytest.approx(r * 30 / math.log(10), rel=0.2)
    with pytest.raises(SeriesRefusal) as info:
        series.solve(model, np.linspace(0, 400, 4001))
    assert "modal" in str(info.value) and "s here" in str(info.value)
    with pytest.raises(SeriesRefusal):
        series.solve(model, np.linspace(0, 10, 101), max_seconds=1e-6)


def test_bad_arguments():
    with pytest.raises(ValueError):
        series.creep_modes(0.5, 1.0, 1.0, np.array([-1.0, 1.0]))
    with pytest.raises(ValueError):
        series.creep_modes(1.5, 1.0, 1.0, np.array([1.0]))
    with pytest.raises(ValueError):
        series.creep_mode_surface(np.array([1.2]), 1.0, np.array([1.0]))
