"""The network reference cases (tests/data/reference/networks/) posed as fpend configs.

Each case's JSON states the system in full (equation, topology, physical_parameters); the TOML
written here poses exactly that system with massless nodes (docs/MODEL.md §5). Nothing here copies
reference numbers: parameters are read from the JSON at test time, arrays from the NPZ.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

NETWORK_DIR = Path(__file__).resolve().parent / "data" / "reference" / "networks"


@dataclass(frozen=True)
class NetworkCase:
    name: str
    meta: dict
    arrays: dict[str, np.ndarray]

    @property
    def family(self) -> str:
        return self.name.split("_", 1)[0]

    @property
    def node_displacement(self) -> np.ndarray:
        """The node displacement in metres (N1, N3 store it in units of the lever arm h)."""
        if self.family == "N2":
            return self.arrays["node_u"]
        arm = self.meta["physical_parameters"]["lever_arm"]
        key = "node_y" if self.family == "N1" else "node_u"
        return arm * self.arrays[key]


def case_names(families: tuple[str, ...]) -> list[str]:
    index = json.loads((NETWORK_DIR / "index.json").read_text())
    names = [c["name"] for c in index["cases"] if c["name"].split("_", 1)[0] in families]
    if not names:
        raise RuntimeError(f"no network reference case of families {families} in {NETWORK_DIR}")
    return names


def load_case(name: str) -> NetworkCase:
    meta = json.loads((NETWORK_DIR / f"{name}.json").read_text())
    with np.load(NETWORK_DIR / meta["npz"]) as data:
        arrays = {k: data[k] for k in data.files}
    return NetworkCase(name, meta, arrays)


def _list(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def config_text(case: NetworkCase, t_end: float, dt: float, extrapolate: str = "none") -> str:
    """The TOML of a node case: N1 pendulum - creep - node - spring - wall; N2 pendulum 1 - spring -
    node - standard linear solid - pendulum 2 plus a parallel spring; N3 pendulum 1 - creep - node -
    spring - pendulum 2 (free ends). Linear gravity: the references solve the linear equations."""
    p = case.meta["physical_parameters"]
    ic = case.meta["initial_conditions"]
    grid = case.meta["time_grid"]
    if case.family == "N2":
        n = 2
        mass, length, gravity = _list(p["mass"]), _list(p["length"]), p["g"]
        h = p["lever_arm"]
        elements = f"""
[[element]]
kind = "spring"
arm = {h!r}
stiffness = {p["series_spring_stiffness"]!r}
links = [[1, "a"]]

[[element]]
kind = "hereditary"
arm = {h!r}
stiffness = {p["hereditary_stiffness"]!r}
stiffness_long = {p["hereditary_stiffness_long"]!r}
relaxation_time = {p["hereditary_relaxation_time"]!r}
links = [["a", 2]]

[[element]]
kind = "spring"
arm = {h!r}
stiffness = {p["parallel_spring_stiffness"]!r}
links = [[1, 2]]
"""
    else:
        n = 1 if case.family == "N1" else 2
        mass, length, gravity = repr(p["mass"]), repr(p["length"]), p["g"]
        h = p["lever_arm"]
        spring_link = '[["a", 0]]' if case.family == "N1" else '[["a", 2]]'
        elements = f"""
[[element]]
kind = "creep"
arm = {h!r}
c0 = {p["creep_c0"]!r}
c_alpha = {p["creep_c_alpha"]!r}
alpha = {p["creep_alpha"]!r}
links = [[1, "a"]]

[[element]]
kind = "spring"
arm = {h!r}
stiffness = {p["spring_stiffness"]!r}
links = {spring_link}
"""
    return f"""title = "{case.name}"

[system]
pendula = {n}
mass = {mass}
length = {length}
gravity = {gravity!r}
gravity_model = "linear"

[[node]]
name = "a"
{elements}
[initial]
angle = {_list(ic["q0"])}
velocity = {_list(ic["v0"])}

[solve]
backend = "timestep"
t_end = {t_end!r}
dt = {dt!r}
output_dt = {grid["dt"]!r}
extrapolate = "{extrapolate}"
"""


def exact_chain_text(case: NetworkCase, t_end: float, dt: float, extrapolate: str = "none") -> str:
    """N4: springs along the true line between attachment points (geometry = "exact"), pivots
    ``pivot_spacing`` apart, unstressed at rest (the default rest length), free ends."""
    p = case.meta["physical_parameters"]
    ic = case.meta["initial_conditions"]
    stiffness = p["spring_stiffness"]
    n = len(p["mass"])
    springs = "".join(
        f"""
[[element]]
kind = "spring"
arm = {p["lever_arm"]!r}
stiffness = {k!r}
links = [[{i + 1}, {i + 2}]]
"""
        for i, k in enumerate(stiffness)
    )
    return f"""title = "{case.name}"

[system]
pendula = {n}
mass = {_list(p["mass"])}
length = {_list(p["length"])}
gravity = {p["g"]!r}
geometry = "exact"
pivot_spacing = {p["pivot_spacing"]!r}
{springs}
[initial]
angle = {_list(ic["q0"])}
velocity = {_list(ic["v0"])}

[solve]
backend = "timestep"
t_end = {t_end!r}
dt = {dt!r}
output_dt = {case.meta["time_grid"]["dt"]!r}
extrapolate = "{extrapolate}"
"""


def spherical_text(case: NetworkCase, t_end: float, dt: float, extrapolate: str = "none") -> str:
    """N5: two spherical pendula, pivots pivot_spacing apart on the x axis, one spring of rest
    length s0 between the points at lever arm h."""
    p = case.meta["physical_parameters"]
    ic = case.meta["initial_conditions"]
    return f"""title = "{case.name}"

[system]
pendula = 2
mass = {_list(p["mass"])}
length = {_list(p["length"])}
gravity = {p["g"]!r}
motion = "spherical"
pivot_spacing = {p["pivot_spacing"]!r}

[[element]]
kind = "spring"
arm = {p["lever_arm"]!r}
stiffness = {p["spring_stiffness"]!r}
rest_length = {p["spring_rest_length"]!r}

[initial]
angle = {_list(ic["theta0"])}
azimuth = {_list(ic["psi0"])}
velocity = {_list(ic["dtheta0"])}
azimuth_velocity = {_list(ic["dpsi0"])}

[solve]
backend = "timestep"
t_end = {t_end!r}
dt = {dt!r}
output_dt = {case.meta["time_grid"]["dt"]!r}
extrapolate = "{extrapolate}"
"""


# two pendula through two massless nodes: spring - node a - damper || spring - node b - creep
# (the tables after [system]; tests add [system], [solve] and [output])
TWO_NODES_DAMPER_CREEP = """\
[[node]]
name = "a"
[[node]]
name = "b"
[[element]]
kind = "spring"
arm = 0.7
stiffness = 2.0
links = [[1, "a"]]
[[element]]
kind = "damper"
arm = 0.7
coefficient = 0.3
links = [["a", "b"]]
[[element]]
kind = "spring"
arm = 0.7
stiffness = 1.5
links = [["a", "b"]]
[[element]]
kind = "creep"
arm = 0.7
c0 = 0.4
c_alpha = 0.8
alpha = 0.6
links = [["b", 2]]
[initial]
angle = [0.1, -0.05]
velocity = [0.0, 0.1]
"""
