"""Helpers shared by the creep and hereditary tests: the reference cases and small configs.

The high-precision reference solutions are shipped with the tests in ``tests/data/reference``
(see its README.md and PROVENANCE.md). Each case ``NAME.json`` + ``NAME.npz`` is posed in fpend exactly as that
README's table says; the family is read from the file-name prefix (``A_``, ``AC_``, ``B_``,
``C_``, ``D_``, ``CH_``). Nothing here copies reference numbers: they are read at test time.

Also here: a time-stepper run of a TOML config (:func:`run_config`) and [H1]'s series of the
creep one-pendulum oscillator (docs/MODEL.md §4), in arbitrary precision, for cases the reference
folder does not hold.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from fpend.api import Run, stepper_options
from fpend.backends.timestep import integrate
from fpend.config import parse_config_text
from fpend.model import build_model

REFERENCE_DIR = Path(__file__).resolve().parent / "data" / "reference"

CREEP_FAMILIES = ("A", "AC", "B", "C")
HEREDITARY_FAMILIES = ("D", "CH")


def family_of(name: str) -> str:
    """Family by file-name prefix: the part before the first underscore (A, AC, B, C, D, CH)."""
    return name.split("_", 1)[0]


def case_names(families: tuple[str, ...]) -> list[str]:
    """Names of the reference cases of the given families (sorted); [] when the folder is absent."""
    names = []
    for path in sorted(REFERENCE_DIR.glob("*.json")):
        if path.with_suffix(".npz").is_file() and family_of(path.stem) in families:
            names.append(path.stem)
    return names


def case_params(families: tuple[str, ...]) -> list:
    """pytest parameters, one per reference case (a missing or empty folder is an error, never a skip)."""
    names = case_names(families)
    if not names:
        raise RuntimeError(f"no reference case of families {families} in {REFERENCE_DIR}")
    return [pytest.param(name, id=name) for name in names]


@dataclass(frozen=True)
class Case:
    """One reference case: its metadata (the JSON) and arrays (the NPZ)."""

    name: str
    meta: dict
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray

    @property
    def family(self) -> str:
        return family_of(self.name)

    @property
    def parameters(self) -> dict:
        return self.meta["parameters"]

    @property
    def q0(self) -> list[float]:
        return [float(x) for x in self.meta["initial_conditions"]["q0"]]

    @property
    def v0(self) -> list[float]:
        return [float(x) for x in self.meta["initial_conditions"]["v0"]]

    @property
    def grid_dt(self) -> float:
        return float(self.meta["time_grid"]["dt"])

    @property
    def t_end(self) -> float:
        return float(self.meta["time_grid"]["T"])

    @property
    def derivative(self) -> str:
        return "caputo" if self.meta.get("definition") == "Caputo" else "riemann-liouville"

    @property
    def n(self) -> int:
        return int(self.q.shape[1])


def load_arrays(name: str) -> tuple[dict, dict[str, np.ndarray]]:
    """The JSON description and every array of reference case ``name``."""
    meta = json.loads((REFERENCE_DIR / f"{name}.json").read_text())
    with np.load(REFERENCE_DIR / f"{name}.npz") as arrays:
        return meta, {key: np.array(arrays[key]) for key in arrays.files}


def load_case(name: str) -> Case:
    meta = json.loads((REFERENCE_DIR / f"{name}.json").read_text())
    with np.load(REFERENCE_DIR / f"{name}.npz") as arrays:
        return Case(name, meta, np.array(arrays["t"]), np.array(arrays["q"]), np.array(arrays["dq"]))


# ---- configs --------------------------------------------------------------------------------


def _toml_value(value) -> str:
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


def config_text(
    *,
    pendula: int,
    ends: str,
    gravity: float,
    elements: list[dict],
    angle: list[float],
    velocity: list[float],
    t_end: float,
    dt: float | None = None,
    output_dt: float | None = None,
    tolerance: float = 1e-10,
    history: str = "soe",
    backend: str = "timestep",
    gravity_model: str = "linear",
    mass: float = 1.0,
    length: float = 1.0,
    solve_extra: dict | None = None,
) -> str:
    """A whole fpend config as TOML text (elements: dicts of their keys, ``kind`` included)."""
    lines = [
        "[system]",
        f"pendula = {pendula}",
        f"mass = {_toml_value(mass)}",
        f"length = {_toml_value(length)}",
        f"gravity = {_toml_value(gravity)}",
        f"gravity_model = {_toml_value(gravity_model)}",
        f"ends = {_toml_value(ends)}",
    ]
    for element in elements:
        lines += ["", "[[element]]"] + [f"{k} = {_toml_value(v)}" for k, v in element.items()]
    lines += [
        "",
        "[initial]",
        f"angle = {_toml_value(list(angle))}",
        f"velocity = {_toml_value(list(velocity))}",
        "",
        "[solve]",
        f"backend = {_toml_value(backend)}",
        f"t_end = {_toml_value(t_end)}",
        f"tolerance = {_toml_value(tolerance)}",
        f"history = {_toml_value(history)}",
    ]
    steps = {"dt": dt, "output_dt": output_dt, **(solve_extra or {})}
    lines += [f"{k} = {_toml_value(v)}" for k, v in steps.items() if v is not None]
    return "\n".join(lines) + "\n"


def case_elements(case: Case, *, alpha: float | None = None, derivative: str | None = None) -> tuple[str, float, list[dict]]:
    """(ends, gravity, elements) of a reference case, following tests/data/reference/README.md."""
    p = case.parameters
    family = case.family
    creep = lambda c0: {  # noqa: E731
        "kind": "creep",
        "arm": 1.0,
        "c0": c0,
        "c_alpha": p["a"],
        "alpha": p["alpha"] if alpha is None else alpha,
        "derivative": case.derivative if derivative is None else derivative,
    }
    if family in ("A", "AC"):
        return "fixed-free", p["omega0tilde2"], [creep(p["omega002"])]
    if family in ("B", "C"):
        stiffness = p["omega002"] if family == "B" else p["wc2"]
        return "free", p["w2"], [{"kind": "spring", "arm": 1.0, "stiffness": stiffness}, creep(0.0)]
    if family in ("D", "CH"):
        hereditary = {
            "kind": "hereditary",
            "arm": 1.0,
            "stiffness": p["wh2"],
            "stiffness_long": p["wh2"] * p["ctilde"] / p["c"],
            "relaxation_time": p["nrel"],
        }
        return ("fixed-free" if family == "D" else "free"), p["w2"], [hereditary]
    raise ValueError(f"unknown family of case {case.name}")


def case_config(
    case: Case,
    *,
    dt: float,
    t_end: float | None = None,
    tolerance: float = 1e-10,
    history: str = "soe",
    solve_extra: dict | None = None,
) -> str:
    """The fpend config of a reference case, its outputs on the reference grid."""
    ends, gravity, elements = case_elements(case)
    return config_text(
        pendula=case.n,
        ends=ends,
        gravity=gravity,
        elements=elements,
        angle=case.q0,
        velocity=case.v0,
        t_end=case.t_end if t_end is None else t_end,
        dt=dt,
        output_dt=case.grid_dt,
        tolerance=tolerance,
        history=history,
        solve_extra=solve_extra,
    )


# ---- running --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Solution:
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    counters: dict


HAS_COMPILED_SWITCH = "compiled" in inspect.signature(integrate).parameters


def run_config(text: str, *, compiled: bool | None = None, **option_overrides) -> Solution:
    """Parse, build and integrate with the time stepper; the output rows concatenated.

    ``compiled`` picks the compiled or the Python step loop where :func:`integrate` offers the
    choice (None: its default); ``option_overrides`` replace StepperOptions fields.
    """
    loaded = parse_config_text(text, "<test>")
    model = build_model(loaded.config)
    # the [solve] table as the CLI reads it (every StepperOptions field it sets), then the overrides
    options = dataclasses.replace(stepper_options(Run(loaded, model)), **option_overrides)
    chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    kwargs = {} if compiled is None or not HAS_COMPILED_SWITCH else {"compiled": compiled}
    counters = integrate(model, options, lambda t, q, v: chunks.append((t, q, v)), **kwargs)
    t, q, v = (np.concatenate([c[i] for c in chunks]) for i in range(3))
    return Solution(t, q, v, counters)


def max_error_on_grid(solution: Solution, t_ref: np.ndarray, q_ref: np.ndarray) -> float:
    """max |q - q_ref| over the reference times (the outputs must be those times)."""
    rows = len(t_ref)
    assert len(solution.t) >= rows
    assert np.allclose(solution.t[:rows], t_ref, rtol=0, atol=1e-9 * max(1.0, float(t_ref[-1])))
    return float(np.max(np.abs(solution.q[:rows] - q_ref)))


# ---- [H1]'s series (docs/MODEL.md §4) -----------------------------------------------------------


def _series_growth_rate(alpha: float, a: float, b: float) -> float:
    """The positive root r of r^2 = a r^alpha + b (fixed-point iteration from above): the creep
    series' absolute terms sum to about e^(r t)."""
    r = math.sqrt(b + a) + 1.0
    for _ in range(200):
        r = math.sqrt(a * r**alpha + b)
    return r


def _alternating_sum(times, phi0: float, alpha: float, a: float, b: float, blocks) -> np.ndarray:
    """The creep series at each time: sum over k of (-1)^k block_k, with ``blocks(mpmath, t)``
    yielding (block_k, sum of |terms| of block_k) for k = 0, 1, ...; at 25 + 5 digits beyond the
    cancellation e^(r t), stopped once three blocks in a row past the hump (k > 2 r t + 10) are
    below 1e-25 of the sum. Shared by both sums, so their digits and stopping rule are one."""
    mpmath = pytest.importorskip("mpmath", reason="mpmath is needed to evaluate the creep series")
    r = _series_growth_rate(alpha, a, b)
    values = []
    for t in np.asarray(times, dtype=float):
        if t == 0.0:
            values.append(phi0)
            continue
        with mpmath.workdps(25 + int(r * t / math.log(10)) + 5):
            total = mpmath.mpf(0)
            tiny = mpmath.mpf(10) ** -25
            small_run = 0
            for k, (block, block_abs) in enumerate(blocks(mpmath, t)):
                total += (-1) ** k * block
                if k > 2 * r * t + 10 and block_abs < tiny * (1 + abs(total)):
                    small_run += 1
                    if small_run >= 3:
                        break
                else:
                    small_run = 0
            values.append(float(total))
    return np.array(values)


def creep_series_term_by_term(times, *, alpha: float, a: float, b: float, phi0: float, v0: float, derivative: str) -> np.ndarray:
    """phi(t) of ``phi'' + b phi + a D^alpha phi = 0`` by the series of docs/MODEL.md §4, with mpmath.

    Riemann-Liouville: ``L{phi} = (p phi0 + v0)/(p^2 + a p^alpha + b)``, the series of docs/MODEL.md §4.
    Caputo adds ``a phi0 p^(alpha-1)`` to the numerator (``L{D_C x} = p^alpha L{x} - p^(alpha-1) x(0)``),
    whose inverse contributes ``a phi0 t^(2k+2-alpha(j+1)) / Gamma(2k+3-alpha(j+1))`` to term (k, j).
    The working precision covers the cancellation (the absolute terms sum to about e^(r t), r the
    positive root of r^2 = a r^alpha + b) plus 25 digits.
    """
    caputo = derivative == "caputo"

    def blocks(mpmath, t: float):
        mt, ma, mb, al = mpmath.mpf(t), mpmath.mpf(a), mpmath.mpf(b), mpmath.mpf(alpha)
        k = 0
        while True:
            block = mpmath.mpf(0)
            block_abs = mpmath.mpf(0)
            for j in range(k + 1):
                coef = mpmath.binomial(k, j) * ma**j * mb ** (k - j)
                e = 2 * k - al * j
                term = phi0 * mt**e * mpmath.rgamma(e + 1) + v0 * mt ** (e + 1) * mpmath.rgamma(e + 2)
                if caputo:
                    e2 = 2 * k + 2 - al * (j + 1)
                    term += ma * phi0 * mt**e2 * mpmath.rgamma(e2 + 1)
                term *= coef
                block += term
                block_abs += abs(term)
            yield block, block_abs
            k += 1

    return _alternating_sum(times, phi0, alpha, a, b, blocks)


def creep_series(times, *, alpha: float, a: float, b: float, phi0: float, v0: float, derivative: str) -> np.ndarray:
    """:func:`creep_series_term_by_term`'s sum (the same terms, digits and stopping rule), each
    power-over-Gamma factor t^e / Gamma(e+1) of a fixed j got from the one at k - 1 by
    t^2 / ((e+1)(e+2)) and the coefficient by C(k,j)/C(k-1,j) b: one power and one Gamma
    function per k and part instead of per term. tests/test_creep.py compares the two."""
    caputo = derivative == "caputo"

    def blocks(mpmath, t: float):
        mt, ma, mb, al = mpmath.mpf(t), mpmath.mpf(a), mpmath.mpf(b), mpmath.mpf(alpha)
        t2 = mt * mt
        # the parts of a term: (weight, exponent e, C(k,j) a^j b^(k-j) t^e / Gamma(e+1))
        weights = [mpmath.mpf(phi0), mpmath.mpf(v0)] + ([ma * phi0] if caputo else [])
        parts: list[list] = []  # per j: [exponent, value] per part
        k = 0
        while True:
            for j, part in enumerate(parts):  # from k - 1 to k, for j < k
                ratio = mpmath.mpf(k) / (k - j) * mb * t2
                for at in range(0, len(part), 2):
                    e = part[at]
                    part[at], part[at + 1] = e + 2, part[at + 1] * ratio / ((e + 1) * (e + 2))
            e = 2 * k - al * k  # the new j = k: C(k,k) a^k t^e / Gamma(e+1), and e + 1, e2
            exponents = [e, e + 1] + ([2 * k + 2 - al * (k + 1)] if caputo else [])
            fresh = []
            for exponent in exponents:
                fresh += [exponent, ma**k * mt**exponent * mpmath.rgamma(exponent + 1)]
            parts.append(fresh)
            block = mpmath.mpf(0)
            block_abs = mpmath.mpf(0)
            for part in parts:
                term = mpmath.fsum(w * part[2 * i + 1] for i, w in enumerate(weights))
                block += term
                block_abs += abs(term)
            yield block, block_abs
            k += 1

    return _alternating_sum(times, phi0, alpha, a, b, blocks)


def plain_scheme_errors(name: str, dt: float, **case_options) -> tuple[float, float]:
    """Max error / max|q_ref| of the plain trapezoidal scheme at dt and dt/2 on a reference case."""
    case = load_case(name)
    errors = []
    for step in (dt, dt / 2):
        solution = run_config(case_config(case, dt=step, **case_options))
        errors.append(max_error_on_grid(solution, case.t, case.q) / float(np.max(np.abs(case.q))))
    print(f"\n{name}: plain max error / max|q_ref| = {errors[0]:.3e} at dt = {dt:g}, ratio {errors[0] / errors[1]:.3f}")
    return errors[0], errors[1]
