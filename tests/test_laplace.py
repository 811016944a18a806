"""The exact Laplace back end (fpend/backends/laplace.py).

Models are built through the real config path (``parse_config_text`` -> ``build_model``), posed as
``tests/data/reference/README.md`` says. The reference solutions are read at test time (never copied);
a missing folder fails the tests. Independent checks where no reference exists:
numerical Laplace inversion with mpmath (de Hoog, 50 digits) of the same ``Z(p)^-1 b(p)``, a fixed
Talbot contour in double precision at small t, closed forms, and for the half order the polynomial
``s^4 + a s + b = 0`` in ``s = p^(1/2)``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fpend.backends import laplace
from fpend.config import parse_config_text
from fpend.model import build_model
from reference import REFERENCE_DIR as REFERENCE
from reference import config_text as reference_config_text
from reference import load_arrays


# ---- configs ------------------------------------------------------------------------------------


def config_text(*, t_end: float = 50.0, **keys) -> str:
    """A config for the modal back end (tests/reference.py writes it)."""
    return reference_config_text(backend="modal", t_end=t_end, **keys)


def build(text: str):
    return build_model(parse_config_text(text, "<test>").config)


def system_of(text: str) -> laplace.LinearSystem:
    return laplace.linear_system(build(text))


# ---- reference cases ---------------------------------------------------------------------------


def _case_names() -> list[str]:
    return sorted(p.stem for p in REFERENCE.glob("*.json") if p.with_suffix(".npz").is_file())


def _params(names: list[str]):
    assert names, f"no reference cases in {REFERENCE}"
    return [pytest.param(name, id=name) for name in names]


def load_case(name: str):
    return load_arrays(name)


def case_text(name: str, meta: dict) -> str:
    """The fpend config of a reference case, per the table of tests/data/reference/README.md."""
    family = name.split("_", 1)[0]
    p = meta["parameters"]
    q0 = [float(x) for x in meta["initial_conditions"]["q0"]]
    v0 = [float(x) for x in meta["initial_conditions"]["v0"]]
    derivative = "caputo" if meta.get("definition") == "Caputo" else "riemann-liouville"

    def creep(c0):
        return {"kind": "creep", "arm": 1.0, "c0": c0, "c_alpha": p["a"], "alpha": p["alpha"], "derivative": derivative}

    if family in ("A", "AC"):
        ends, gravity, elements = "fixed-free", p["omega0tilde2"], [creep(p["omega002"])]
    elif family in ("B", "C"):
        stiffness = p["omega002"] if family == "B" else p["wc2"]
        ends, gravity, elements = "free", p["w2"], [{"kind": "spring", "arm": 1.0, "stiffness": stiffness}, creep(0.0)]
    elif family in ("D", "CH"):
        hereditary = {
            "kind": "hereditary",
            "arm": 1.0,
            "stiffness": p["wh2"],
            "stiffness_long": p["wh2"] * p["ctilde"] / p["c"],
            "relaxation_time": p["nrel"],
        }
        ends, gravity, elements = ("fixed-free" if family == "D" else "free"), p["w2"], [hereditary]
    else:
        raise ValueError(f"unknown family of {name}")
    return config_text(pendula=len(q0), ends=ends, gravity=gravity, elements=elements, angle=q0, velocity=v0)


def _errors(name: str, **options) -> tuple[float, float]:
    meta, data = load_case(name)
    system = system_of(case_text(name, meta))
    q, v = laplace._solve(system, data["t"], **options)
    error_q = float(np.max(np.abs(q - data["q"]))) / float(np.max(np.abs(data["q"])))
    error_v = float(np.max(np.abs(v - data["dq"]))) / float(np.max(np.abs(data["dq"])))
    return error_q, error_v


@pytest.mark.parametrize("name", _params(_case_names()))
def test_reference_case(name):
    """q and v on the whole reference grid (to t = 50) within 1e-10 of the largest value."""
    error_q, error_v = _errors(name, tolerance=1e-10)
    assert error_q <= 1e-10, f"{name}: q error {error_q:.2e} of the largest angle"
    assert error_v <= 1e-10, f"{name}: v error {error_v:.2e} of the largest angular velocity"


@pytest.mark.parametrize("name", _params(_case_names()))
def test_reference_case_matrix_route(name):
    """The same without decoupling: the matrix resolvent of the whole chain."""
    error_q, error_v = _errors(name, tolerance=1e-10, decouple=False)
    assert error_q <= 1e-10 and error_v <= 1e-10, f"{name}: errors {error_q:.2e}, {error_v:.2e}"


@pytest.mark.parametrize("tolerance", [1e-6, 1e-12])
def test_tolerance_is_met(tolerance):
    names = [n for n in _case_names() if n.startswith(("AC_", "A_r9", "C_n5"))]
    assert names, f"reference cases missing in {REFERENCE}"
    for name in names:
        error_q, error_v = _errors(name, tolerance=tolerance)
        assert max(error_q, error_v) <= max(tolerance, 2e-14), f"{name}: {error_q:.2e} {error_v:.2e}"


def _chain_cases() -> list[str]:
    names = []
    for name in _case_names():
        meta, _ = load_case(name)
        if meta.get("modes"):
            names.append(name)
    return names


@pytest.mark.parametrize("name", _params(_chain_cases()))
@pytest.mark.parametrize("decouple", [True, False], ids=["modes", "matrix"])
def test_chain_mode_data(name, decouple):
    """Damped frequencies and decay rates of every chain mode (reference `modes`); for modes of a
    decoupled homogeneous chain the residue of Z^-1 along the mode shape is 1/z_s'(p)."""
    meta, data = load_case(name)
    system = system_of(case_text(name, meta))
    spectrum = laplace._spectrum(laplace._analyse(system, decouple=decouple))
    assert spectrum.decoupled == decouple
    oscillating = spectrum.oscillating
    assert len(oscillating) == len(meta["modes"])
    for mode in meta["modes"]:
        match = min(oscillating, key=lambda r: abs(r.damped_frequency - mode["damped_frequency"]) + abs(r.decay_rate - mode["decay_rate"]))
        assert abs(match.damped_frequency - mode["damped_frequency"]) <= 1e-10
        assert abs(match.decay_rate - mode["decay_rate"]) <= 1e-10
        if "residue_T1tilde" in mode and "mode_shapes" in data:
            phi = data["mode_shapes"][:, mode["s"]]
            assert abs(phi @ match.residue @ phi - complex(*mode["residue_T1tilde"])) <= 1e-10


# ---- the E table and the half order ----------------------------------------------------------------


def _one_pendulum(a: float, b: float, alpha: float, derivative="riemann-liouville", q0=1.0, v0=0.0) -> laplace.LinearSystem:
    creep = {"kind": "creep", "arm": 1.0, "c0": 0.0, "c_alpha": a, "alpha": alpha, "derivative": derivative}
    return system_of(config_text(pendula=1, ends="fixed-free", gravity=b, elements=[creep], angle=[q0], velocity=[v0]))


def _e_table() -> list[dict]:
    return json.loads((REFERENCE / "E_table.json").read_text())


def test_e_table():
    """Principal root, frequencies, decay, damping ratio, residues and creeping part at 0."""
    rows = _e_table()
    assert rows
    for row in rows:
        spectrum = laplace.principal_roots(_one_pendulum(row["a"], row["b"], row["alpha"]))
        assert 2 * len(spectrum.oscillating) == row["n_roots"] and not spectrum.relaxation
        root = spectrum.oscillating[0]
        label = f"a/b = {row['ratio']}, alpha = {row['alpha']}"
        for name in ("damped_frequency", "decay_rate", "damping_ratio"):
            assert abs(getattr(root, name) - row[name]) <= 1e-10, f"{label}: {name}"
        assert abs(root.log_decrement - row["log_decrement"]) <= 1e-10 * max(1.0, row["log_decrement"])
        assert abs(root.residue[0, 0] - complex(*row["residue_T1tilde"])) <= 1e-10, label
        assert abs(root.p * root.residue[0, 0] - complex(*row["residue_T1"])) <= 1e-10, label
        assert abs(2 * root.amplitude[0].real - row["T1_oscillating_part_at_0"]) <= 1e-10, label
        assert abs(spectrum.creep_at_0[0] - row["T1_creep_part_at_0"]) <= 1e-10, label


@pytest.mark.parametrize("ratio", [1.0, 1 / 16, 1 / 9, 9.0, 0.01, 100.0])
def test_half_order_roots_match_companion_polynomial(ratio):
    """alpha = 1/2: p^2 + a p^(1/2) + b = 0 is s^4 + a s + b = 0 in s = p^(1/2); the roots with
    |arg s| < pi/2 are the principal-sheet roots p = s^2."""
    b = 1.0
    a = ratio * b
    s = np.roots([1.0, 0.0, 0.0, a, b])
    expected = sorted((x * x for x in s if abs(np.angle(x)) < math.pi / 2 and (x * x).imag > 0), key=lambda p: p.imag)
    spectrum = laplace.principal_roots(_one_pendulum(a, b, 0.5))
    found = sorted((r.p for r in spectrum.oscillating), key=lambda p: p.imag)
    assert len(found) == len(expected)
    for p, q in zip(found, expected):
        assert abs(p - q) <= 1e-12 * max(1.0, abs(q))


# ---- independent inversion of coupled (inhomogeneous) chains ------------------------------------------


def _mp_transform(system: laplace.LinearSystem):
    """Q(p) = Z(p)^-1 b(p) in mpmath, cached per point."""
    mp = pytest.importorskip("mpmath")
    M, C, K = (mp.matrix(x.tolist()) for x in (system.mass, system.damping, system.stiffness))
    creep = [(mp.mpf(a), mp.matrix(A.tolist()), d) for a, A, d in system.creep]
    prony = [(mp.mpf(t), mp.matrix(H.tolist())) for t, H in system.prony]
    q0, v0 = mp.matrix(system.q0.tolist()), mp.matrix(system.v0.tolist())
    cache: dict = {}

    def transform(p):
        key = mp.nstr(p, mp.mp.dps)
        if key not in cache:
            Z = p**2 * M + p * C + K
            rhs = M * (p * q0 + v0) + C * q0
            for alpha, A, derivative in creep:
                Z += mp.power(p, alpha) * A
                if derivative == "caputo":
                    rhs += mp.power(p, alpha - 1) * (A * q0)
            for time_, H in prony:
                Z += (time_ * p / (time_ * p + 1)) * H
            cache[key] = mp.lu_solve(Z, rhs)
        return cache[key]

    return mp, transform


def _mp_solution(system, times, dps=50):
    mp, transform = _mp_transform(system)
    q = np.zeros((len(times), system.n))
    v = np.zeros_like(q)
    with mp.workdps(dps):
        for k, t in enumerate(times):
            for i in range(system.n):
                q[k, i] = float(mp.invertlaplace(lambda p, i=i: transform(p)[i], t, method="dehoog"))
                v[k, i] = float(mp.invertlaplace(lambda p, i=i: p * transform(p)[i], t, method="dehoog"))
    return q, v


def chain_text(n: int, extra: list[dict] | None = None, ends: str = "fixed") -> str:
    """An inhomogeneous chain: different masses and lengths, a spring, two creep element sets of
    different orders (Riemann-Liouville and Caputo), walls at both ends."""
    k = np.arange(n)
    elements = [
        {"kind": "spring", "arm": 0.5, "stiffness": 3.0},
        {"kind": "creep", "arm": 0.8, "c0": 1.0, "c_alpha": 2.0, "alpha": 0.3},
        {"kind": "creep", "arm": 0.6, "c0": 0.5, "c_alpha": 1.5, "alpha": 0.7, "derivative": "caputo"},
    ] + (extra or [])
    return config_text(
        pendula=n,
        ends=ends,
        gravity=9.81,
        mass=list(1.0 + 0.5 * np.sin(0.7 * k) ** 2),
        length=list(1.0 + 0.3 * np.cos(0.3 * k)),
        elements=elements,
        angle=list(0.1 * np.sin(0.37 * (k + 1))),
        velocity=list(0.05 * np.cos(0.21 * (k + 1))),
    )


MIXED = [
    {"kind": "hereditary", "arm": 0.7, "stiffness_long": 0.4,
     "terms": [{"stiffness": 0.5, "relaxation_time": 0.8}, {"stiffness": 0.3, "relaxation_time": 6.0}]},
    {"kind": "damper", "arm": 0.5, "coefficient": 0.05, "links": [[1, 2]]},
]


@pytest.mark.parametrize(
    "text",
    [
        pytest.param(chain_text(4), id="creep-n4"),
        pytest.param(chain_text(3, MIXED), id="creep-hereditary-damper-n3"),
        pytest.param(chain_text(3, MIXED[:1], ends="free"), id="free-creep-hereditary-n3"),
    ],
)
def test_small_inhomogeneous_chain_against_mpmath(text):
    system = system_of(text)
    analysis = laplace._analyse(system)
    assert not analysis.decoupled  # the coupled (matrix) route
    times = np.array([0.7, 6.0, 25.0])
    q, v = laplace.solve(system, times, tolerance=1e-12)
    q_ref, v_ref = _mp_solution(system, times)
    scale = float(np.max(np.abs(system.q0)))
    assert float(np.max(np.abs(q - q_ref))) <= 1e-12 * scale
    assert float(np.max(np.abs(v - v_ref))) <= 1e-12 * scale * 10


def _talbot(system: laplace.LinearSystem, t: float, nodes: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Fixed Talbot contour in double precision (good at small t only): an independent check."""
    r = 2.0 * nodes / (5.0 * t)
    theta = np.arange(1, nodes) * np.pi / nodes
    cot = 1.0 / np.tan(theta)
    points = np.concatenate([[r], r * theta * (cot + 1j)])
    sigma = np.concatenate([[0.0], theta + (theta * cot - 1.0) * cot])
    q = np.zeros(system.n)
    v = np.zeros(system.n)
    for k, p in enumerate(points):
        Z = p * p * system.mass + p * system.damping + system.stiffness
        rhs = system.mass @ (p * system.q0 + system.v0) + system.damping @ system.q0
        for alpha, A, derivative in system.creep:
            Z = Z + p**alpha * A
            if derivative == "caputo":
                rhs = rhs + p ** (alpha - 1) * (A @ system.q0)
        for time_, H in system.prony:
            Z = Z + time_ * p / (time_ * p + 1) * H
        F = np.linalg.solve(Z, rhs)
        weight = 0.5 * np.exp(r * t) if k == 0 else np.exp(t * p) * (1 + 1j * sigma[k])
        q += (weight * F).real
        v += (weight * (p * F - system.q0)).real
    return r / nodes * q, r / nodes * v


@pytest.fixture(scope="module")
def hundred() -> laplace.LinearSystem:
    return system_of(chain_text(100))


def _counted(system, times, monkeypatch):
    """Solve and count the Laplace points at which Z_b(p)^-1 b(p) was evaluated: the work of the
    back end, independent of machine load (speed itself is measured in benchmarks/)."""
    from fpend.backends.laplace import blocks

    points = [0]
    original = blocks._Block.resolve

    def counting(self, p, *args, **kwargs):
        points[0] += int(np.size(p))
        return original(self, p, *args, **kwargs)

    monkeypatch.setattr(blocks._Block, "resolve", counting)
    result = laplace.solve(system, times, tolerance=1e-10)
    monkeypatch.setattr(blocks._Block, "resolve", original)
    return points[0], result


@pytest.fixture(scope="module")
def hundred_to_50(hundred):
    """The chain of 100 solved at 2000 times up to t = 50 (tolerance 1e-10), with its count of
    Laplace points: (points, q, v). Read by the two tests below (counting does not change the
    solve: the counter calls the original; the back end keeps no cache between solves)."""
    with pytest.MonkeyPatch.context() as patch:
        points, (q, v) = _counted(hundred, np.linspace(0.0, 50.0, 2000), patch)
    return points, q, v


def test_hundred_pendulum_chain(hundred, hundred_to_50):
    """100 inhomogeneous pendula with two creep sets, 2000 output times; checked against a Talbot
    inversion at small times."""
    _, q, v = hundred_to_50
    assert q.shape == (2000, 100) and np.all(np.isfinite(q)) and np.all(np.isfinite(v))
    scale = float(np.max(np.abs(q)))
    checks = np.array([0.25, 0.5, 1.0])
    q_check, v_check = laplace.solve(hundred, checks, tolerance=1e-10)
    for k, t in enumerate(checks):
        q_ref, v_ref = _talbot(hundred, float(t))
        assert float(np.max(np.abs(q_check[k] - q_ref))) <= 1e-10 * scale
        assert float(np.max(np.abs(v_check[k] - v_ref))) <= 1e-9 * scale


def test_hundred_pendulum_chain_with_hereditary_links():
    """Creep and hereditary elements together: ~100 relaxation roots sit next to the branch cut
    (on both sheets) beside the Prony pole; counted in a wedge about the cut and subtracted from
    the cut integrand. Checked against a Talbot inversion at small times."""
    hereditary = {"kind": "hereditary", "arm": 0.7, "stiffness": 1.0, "stiffness_long": 0.4, "relaxation_time": 2.0}
    system = system_of(chain_text(100, [hereditary]))
    checks = np.array([0.25, 0.5, 1.0])
    q, v = laplace.solve(system, checks, tolerance=1e-10)
    scale = float(np.max(np.abs(system.q0)))
    for k, t in enumerate(checks):
        q_ref, v_ref = _talbot(system, float(t))
        assert float(np.max(np.abs(q[k] - q_ref))) <= 1e-10 * scale
        assert float(np.max(np.abs(v[k] - v_ref))) <= 1e-9 * scale


def test_cost_does_not_grow_with_t_end(hundred, hundred_to_50, monkeypatch):
    """One node set serves all times: 100x the horizon costs at most 2x the Laplace evaluations."""
    short = hundred_to_50[0]
    long, (q, _) = _counted(hundred, np.linspace(0.0, 5000.0, 2000), monkeypatch)
    assert long <= 2.0 * short, f"Laplace points: t_end 50: {short}, t_end 5000: {long}"
    assert np.all(np.isfinite(q))


def test_long_times_against_mpmath():
    """The slow creep tails (t^(-2-alpha) RL, t^(-alpha) Caputo) far beyond the reference grid."""
    times = np.array([200.0, 1000.0, 5000.0])
    for derivative in ("riemann-liouville", "caputo"):
        system = _one_pendulum(1.0, 1.0, 0.3, derivative, q0=1.0, v0=0.5)
        q, v = laplace.solve(system, times, tolerance=1e-12)
        q_ref, v_ref = _mp_solution(system, times, dps=40)
        assert float(np.max(np.abs(q - q_ref))) <= 1e-13
        assert float(np.max(np.abs(v - v_ref))) <= 1e-13


# ---- closed forms and small contracts -----------------------------------------------------------------


def test_initial_values_are_exact():
    """RL with a stretched start: v - v0 ~ t^(1-alpha), yet q(0) = q0 and v(0) = v0 exactly."""
    system = _one_pendulum(1.0, 1.0, 0.5, q0=0.7, v0=-0.2)
    q, v = laplace.solve(system, np.array([0.0, 1e-6, 1e-3]))
    assert q[0, 0] == 0.7 and v[0, 0] == -0.2
    assert abs(q[1, 0] - 0.7) < 1e-5 and abs(v[1, 0] + 0.2) < 1e-2


def test_critical_damping_double_root():
    """p^2 + 2 p + 1 (a defective double root): q = (q0 + (v0 + q0) t) e^-t."""
    damper = {"kind": "damper", "arm": 1.0, "coefficient": 2.0}
    system = system_of(config_text(pendula=1, ends="fixed-free", gravity=1.0, elements=[damper], angle=[1.0], velocity=[0.5]))
    t = np.linspace(0.0, 40.0, 401)
    q, v = laplace.solve(system, t)
    exact = (1.0 + 1.5 * t) * np.exp(-t)
    assert float(np.max(np.abs(q[:, 0] - exact))) <= 1e-12
    assert float(np.max(np.abs(v[:, 0] - (1.5 - 1.0 - 1.5 * t) * np.exp(-t)))) <= 1e-12


def test_free_chain_without_gravity_moves_rigidly_on_average():
    """gravity = 0, free ends: the M-weighted mean angle is q0 + v0 t exactly (no link stretches)."""
    creep = {"kind": "creep", "arm": 1.0, "c0": 0.2, "c_alpha": 0.6, "alpha": 0.5}
    mass = [1.0, 2.0, 1.5]
    system = system_of(config_text(pendula=3, ends="free", gravity=0.0, mass=mass, elements=[creep], angle=[0.1, 0.0, -0.05], velocity=[0.0, 0.02, 0.0]))
    t = np.linspace(0.0, 30.0, 61)
    q, v = laplace.solve(system, t)
    weights = np.diag(system.mass) / np.sum(np.diag(system.mass))
    mean0, meanv = weights @ system.q0, weights @ system.v0
    assert float(np.max(np.abs(q @ weights - (mean0 + meanv * t)))) <= 1e-13
    assert float(np.max(np.abs(v @ weights - meanv))) <= 1e-13


def test_refusal_of_nonlinear_models():
    spring = {"kind": "spring", "arm": 1.0, "stiffness": 1.0}
    exact = build(config_text(pendula=2, ends="free", gravity=9.81, gravity_model="exact", elements=[spring], angle=[0.1, 0.0], velocity=[0.0, 0.0]))
    reason = laplace.refusal(exact)
    assert reason and "gravity" in reason
    with pytest.raises(ValueError, match="gravity"):
        laplace.linear_system(exact)
    cubic = build(config_text(pendula=2, ends="free", gravity=9.81, elements=[dict(spring, cubic=0.5)], angle=[0.1, 0.0], velocity=[0.0, 0.0]))
    assert "cubic" in (laplace.refusal(cubic) or "")
    no_gravity = build(config_text(pendula=2, ends="free", gravity=0.0, gravity_model="exact", elements=[spring], angle=[0.1, 0.0], velocity=[0.0, 0.0]))
    assert laplace.refusal(no_gravity) is None
    linear = build(config_text(pendula=2, ends="free", gravity=9.81, elements=[spring], angle=[0.1, 0.0], velocity=[0.0, 0.0]))
    assert laplace.refusal(linear) is None


def test_linear_system_matrices():
    """K_inf + sum H_k is the model's momentary stiffness; Prony arms are grouped by relaxation time."""
    model = build(chain_text(4, MIXED + [{"kind": "hereditary", "arm": 0.4, "stiffness": 1.0, "stiffness_long": 0.5, "relaxation_time": 6.0}]))
    system = laplace.linear_system(model)
    assert sorted(t for t, _ in system.prony) == [0.8, 6.0]
    momentary = system.stiffness + sum(H for _, H in system.prony)
    assert np.allclose(momentary, model.momentary_stiffness_matrix().toarray(), rtol=1e-14, atol=1e-14)
    assert np.allclose(system.damping, model.damping_matrix().toarray())
    assert [(a, d) for a, _, d in system.creep] == [(0.3, "riemann-liouville"), (0.7, "caputo")]
    assert np.allclose(system.mass, np.diag(model.inertia))
    assert np.array_equal(system.q0, model.initial_angle)
