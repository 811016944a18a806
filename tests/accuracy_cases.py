"""Cases of the accuracy-on-request checks, shared by tests/test_accuracy.py and
benchmarks/accuracy.py (docs/NUMERICS.md, "Accuracy on request"): the large-swing nonlinear double
pendulum, the shipped reference cases as (config builder, true-error function) pairs, and a run of
a config through :func:`fpend.backends.timestep.integrate` as the API configures it."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fpend import api
from fpend.backends.timestep import integrate
from fpend.config import parse_config_text
from fpend.model import build_model

from reference import Solution, case_config, load_case

THERMO_DIR = Path(__file__).resolve().parent / "data" / "reference" / "thermo"


def double_pendulum(t_end: float, solve_lines: str = "") -> str:
    """The large-swing double pendulum (exact gravity, angles 2 and -0.5 rad): two unit pendula on
    one spring, a nonlinear motion with no closed form; ``solve_lines`` are appended to [solve]."""
    return f"""title = "large-swing double pendulum"
[system]
pendula = 2
mass = 1.0
length = 1.0
gravity = 9.81
gravity_model = "exact"
ends = "free"

[[element]]
kind = "spring"
arm = 0.5
stiffness = 5.0

[initial]
angle = [2.0, -0.5]
velocity = [0.0, 1.0]

[solve]
backend = "timestep"
t_end = {t_end!r}
output_dt = 0.01
{solve_lines}"""


def solve(text: str, **overrides) -> Solution:
    """integrate() the config as the API configures it (StepperOptions fields overridden); a repeated
    accuracy-controlled run rewinds the rows."""
    loaded = parse_config_text(text, "<test>")
    model = build_model(loaded.config)
    options = dataclasses.replace(api.stepper_options(api.Run(loaded, model)), **overrides)
    chunks: list = []
    counters = integrate(model, options, lambda t, q, v: chunks.append((t, q, v)), restart=chunks.clear)
    t, q, v = (np.concatenate([c[i] for c in chunks]) for i in range(3))
    return Solution(t, q, v, counters)


def solve_line(accuracy: float | None, dt: float | None) -> dict:
    """The [solve] keys of an accuracy request or of a fixed dt."""
    return {"accuracy": accuracy} if accuracy is not None else {"dt": dt}


def chain_case(name: str) -> tuple[Callable[..., str], Callable[[np.ndarray, np.ndarray], float], float]:
    """(config of accuracy or dt, max angle error on the reference grid, output_dt) of a chain
    reference case; tolerance 1e-8 (lowered to accuracy/100 under a request) for requests, 1e-12 for
    fixed steps so that the memory kernel does not limit them."""
    case = load_case(name)
    rows = len(case.t)

    def text(accuracy: float | None = None, dt: float | None = None) -> str:
        return case_config(case, dt=None, tolerance=1e-8 if accuracy is not None else 1e-12,
                           solve_extra=solve_line(accuracy, dt))

    def error(t: np.ndarray, q: np.ndarray) -> float:
        assert np.allclose(t[:rows], case.t, atol=1e-9)
        return float(np.max(np.abs(q[:rows] - case.q)))

    return text, error, case.grid_dt


def thermo_names() -> list[str]:
    return sorted(p.stem for p in THERMO_DIR.glob("TH*.json"))


def thermo_case(name: str) -> tuple[Callable[..., str], Callable[[np.ndarray, np.ndarray], float], float]:
    """As :func:`chain_case` for a thermo reference case (its own TOML, on the time stepper)."""
    meta = json.loads((THERMO_DIR / f"{name}.json").read_text())
    with np.load(THERMO_DIR / f"{name}.npz") as arrays:
        t_ref, q_ref = np.array(arrays["t"]), np.array(arrays["q"])
    toml = meta["fpend"]["toml"].replace("[solve]\n", "[solve]\nbackend = \"timestep\"\n")

    def text(accuracy: float | None = None, dt: float | None = None) -> str:
        key, value = next(iter(solve_line(accuracy, dt).items()))
        return toml.replace("[solve]\n", f"[solve]\n{key} = {value!r}\n")

    def error(t: np.ndarray, q: np.ndarray) -> float:
        assert len(t) >= len(t_ref) and np.allclose(t[: len(t_ref)], t_ref, atol=1e-9)
        return float(np.max(np.abs(q[: len(t_ref)] - q_ref)))

    return text, error, float(meta["time_grid"]["dt"])
