"""The config file: TOML text -> validated pydantic ``Config``, with line numbers and ``--set`` overrides.

Every failure is a :class:`fpend.errors.ConfigError` printed as one line
``FILE:LINE: key.path: message`` (``FILE: --set key.path: message`` for a value given by ``--set``).
"""

from __future__ import annotations

import bisect
import copy
import difflib
import os
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Any, Literal, NoReturn, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Strict,
    Tag,
    PrivateAttr,
    ValidationError,
    model_validator,
)
from pydantic_core import PydanticCustomError

from fpend.errors import ConfigError, ConfigErrors

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "Config",
    "CreepElement",
    "DamperElement",
    "Element",
    "ELEMENT_KINDS",
    "HereditaryElement",
    "InitialConfig",
    "NodeConfig",
    "LoadedConfig",
    "OutputConfig",
    "PronyTerm",
    "SolveConfig",
    "SpringElement",
    "SystemConfig",
    "ThermoElement",
    "load_config",
    "parse_config_data",
    "parse_config_text",
]

Path = tuple[str | int, ...]

# ---------------------------------------------------------------------------------------------
# Schema
# ---------------------------------------------------------------------------------------------

Number = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Positive = Annotated[Number, Field(gt=0)]
NonNegative = Annotated[Number, Field(ge=0)]
Int = Annotated[int, Strict()]
Text = Annotated[str, Strict()]
NodeName = Annotated[Text, Field(min_length=1)]
def _link_end(value: Any) -> int | str:
    """A link end: a pendulum 1..n, the wall 0, or a massless node by name (docs/MODEL.md §5);
    one message per bad end (not one per member of a union)."""
    if isinstance(value, str) and value:
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 0:
            raise PydanticCustomError("link_end", "must be >= 0 (a pendulum number, 0 for the wall) or a node name")
        return value
    if isinstance(value, str):
        raise PydanticCustomError("link_end", "must not be empty (a node name)")
    raise PydanticCustomError("link_end", "must be a pendulum number, 0 for the wall, or a node name, got {got}",
                              {"got": _describe(value)})


LinkEnd = Annotated[Union[int, str], BeforeValidator(_link_end)]


def end_text(end: int | str) -> str:
    """How a link end reads in a message: the wall, pendulum k, node 'a'."""
    if isinstance(end, str):
        return f"node {end!r}"
    return "the wall" if end == 0 else f"pendulum {end}"

# Ranges the float arithmetic of every back end survives (README.md, "Limits"): products of
# masses, lengths, arms and stiffnesses stay far from overflow and underflow, and a time scale
# ratio below 1e24 keeps the step matrices and the Laplace-domain blocks well scaled.
MASS_RANGE = (1e-9, 1e9)  # kg
LENGTH_RANGE = (1e-6, 1e6)  # m: rod lengths and arms
GRAVITY_MAX = 1e6  # m/s^2
RIGIDITY_MAX = 1e12  # stiffness, stiffness_long, Prony stiffness, coefficient, c0, c_alpha, |cubic|
TIME_RANGE = (1e-12, 1e12)  # s: t_end, dt, output_dt, relaxation_time
ALPHA_EPS = 1e-3  # creep order alpha in [ALPHA_EPS, 1 - ALPHA_EPS]
TOLERANCE_MIN = 1e-14
STATE_MAX = 1e6  # |initial angle| (rad), |initial velocity| (rad/s)
PENDULA_MAX = 1_000_000  # besides the resource estimate of fpend/resources.py
ALPHAS_MAX = 10_000  # surface.alpha_count, len(surface.alphas)

def _within(low: float, high: float, units: str) -> AfterValidator:
    """A range check after the sign check, so that 0 still reads "must be > 0"."""
    def check(value: float) -> float:
        if not low <= value <= high:
            unit = f" {units}" if units else ""
            raise ValueError(f"must be in [{low:g}, {high:g}]{unit} (the range fpend's arithmetic "
                             "is tested for; README.md, Limits)")
        return value
    return AfterValidator(check)


Mass = Annotated[Number, Field(gt=0), _within(*MASS_RANGE, "kg")]
Length = Annotated[Number, Field(gt=0), _within(*LENGTH_RANGE, "m")]
Rigidity = Annotated[Number, Field(ge=0), _within(0.0, RIGIDITY_MAX, "")]
PositiveRigidity = Annotated[Number, Field(gt=0), _within(0.0, RIGIDITY_MAX, "")]
Duration = Annotated[Number, Field(gt=0), _within(*TIME_RANGE, "s")]
State = Annotated[Number, Field(ge=-STATE_MAX, le=STATE_MAX)]


def _number_or_list(value: Any) -> str:
    return "list" if isinstance(value, (list, tuple)) else "number"


def _number_or_list_of(item: Any) -> Any:
    return Annotated[
        Union[Annotated[item, Tag("number")], Annotated[list[item], Tag("list")]],
        Discriminator(_number_or_list),
    ]


MassOrList = _number_or_list_of(Mass)
LengthOrList = _number_or_list_of(Length)


def _fail(at: str, message: str) -> NoReturn:
    """Raise a validation error for the sub-key ``at`` (dotted, relative to the model validated)."""
    raise PydanticCustomError("fpend", "{text}", {"text": message, "at": at})


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _length_message(n: int, got: int) -> str:
    return f"expected a list of {n} numbers (system.pendula = {n}), got {got}"


class SystemConfig(_Table):
    """``[system]``: the chain of ``pendula`` rigid pendula."""

    pendula: Annotated[Int, Field(ge=1, le=PENDULA_MAX)]
    mass: MassOrList = 1.0
    length: LengthOrList = 1.0
    gravity: Annotated[Number, Field(ge=0, le=GRAVITY_MAX)] = 9.81
    gravity_model: Literal["exact", "linear"] = "exact"
    ends: Literal["free", "fixed", "fixed-free", "free-fixed"] = "free"
    # docs/MODEL.md §5: "small" is the lever geometry of docs/MODEL.md §3, "exact" the true line
    geometry: Literal["small", "exact"] = "small"
    pivot_spacing: NonNegative | None = None
    pivots: list[Annotated[list[Number], Field(min_length=3, max_length=3)]] | None = None
    motion: Literal["planar", "spherical"] = "planar"

    @model_validator(mode="after")
    def _check_lengths(self) -> SystemConfig:
        for name in ("mass", "length"):
            value = getattr(self, name)
            if isinstance(value, list) and len(value) != self.pendula:
                _fail(name, _length_message(self.pendula, len(value)))
        if self.motion == "spherical":
            if "geometry" in self.model_fields_set and self.geometry == "small":
                _fail("geometry", 'motion = "spherical" couples pendula in exact geometry (geometry = "exact")')
            self.geometry = "exact"  # pendula in space: elements act along the true line
        if self.geometry == "small":
            for name in ("pivot_spacing", "pivots"):
                if getattr(self, name) is not None:
                    _fail(name, 'applies with geometry = "exact" (the small-angle model has no pivot positions)')
        else:
            if self.pivot_spacing is not None and self.pivots is not None:
                _fail("pivots", "give pivot_spacing or pivots, not both")
            if self.pivot_spacing is None and self.pivots is None:
                _fail("geometry", 'geometry = "exact" needs pivot_spacing (m) or pivots = [[x, y, z], ...]')
            if self.pivots is not None and len(self.pivots) != self.pendula:
                _fail("pivots", f"expected {self.pendula} points [x, y, z] (system.pendula = {self.pendula}), got {len(self.pivots)}")
        return self

    def pivot_points(self) -> np.ndarray:
        """Pivot positions (n, 3), m: explicit, or ((i - 1) * spacing, 0, 0) (docs/MODEL.md §5)."""
        import numpy as np

        if self.pivots is not None:
            return np.asarray(self.pivots, dtype=float)
        spacing = self.pivot_spacing or 0.0
        return np.stack((spacing * np.arange(self.pendula), np.zeros(self.pendula), np.zeros(self.pendula)), axis=1)

    def wall_spacing(self) -> float | None:
        """The spacing a wall anchor sits at beyond a chain end: pivot_spacing, or the distance of
        the first two explicit pivots (None for one explicit pivot)."""
        import numpy as np

        if self.pivot_spacing is not None:
            return self.pivot_spacing
        if self.pivots is not None and len(self.pivots) >= 2:
            return float(np.linalg.norm(np.subtract(self.pivots[1], self.pivots[0])))
        return None

    def _array(self, value: float | list[float]) -> np.ndarray:
        import numpy as np

        if isinstance(value, list):
            return np.asarray(value, dtype=float)
        return np.full(self.pendula, float(value))

    def masses(self) -> np.ndarray:
        """Masses (kg), one per pendulum."""
        return self._array(self.mass)

    def lengths(self) -> np.ndarray:
        """Rod lengths (m), one per pendulum."""
        return self._array(self.length)


class _ElementBase(_Table):
    arm: Length
    links: list[tuple[LinkEnd, LinkEnd]] | None = None
    # geometry = "exact" only (docs/MODEL.md §5): unstressed length, wall point of wall links
    rest_length: NonNegative | None = None
    anchor: Annotated[list[Number], Field(min_length=3, max_length=3)] | None = None

    @model_validator(mode="after")
    def _check_links(self) -> _ElementBase:
        seen: set[frozenset[int]] = set()
        for k, (i, j) in enumerate(self.links or ()):
            if i == j:
                _fail(f"links.{k}", f"links {end_text(i)} to itself")
            pair = frozenset((i, j))
            if pair in seen:
                _fail(f"links.{k}", f"duplicate link [{i!r}, {j!r}]")
            seen.add(pair)
        return self


class SpringElement(_ElementBase):
    """``kind = "spring"``: P = -c (x + cubic x^3)."""

    kind: Literal["spring"] = "spring"
    stiffness: Rigidity
    cubic: Annotated[Number, Field(ge=-RIGIDITY_MAX, le=RIGIDITY_MAX)] = 0.0


class DamperElement(_ElementBase):
    """``kind = "damper"``: P = -b x'."""

    kind: Literal["damper"] = "damper"
    coefficient: Rigidity


class CreepElement(_ElementBase):
    """``kind = "creep"``: fractional (Riemann-Liouville or Caputo) creep of order alpha."""

    kind: Literal["creep"] = "creep"
    c0: Rigidity = 0.0
    c_alpha: Rigidity
    alpha: Annotated[Number, Field(gt=0, lt=1)]
    derivative: Literal["riemann-liouville", "caputo"] = "riemann-liouville"

    @model_validator(mode="after")
    def _check_alpha(self) -> CreepElement:
        if not ALPHA_EPS <= self.alpha <= 1 - ALPHA_EPS:  # the memory kernels' tested range
            _fail("alpha", f"must be in [{ALPHA_EPS:g}, 1 - {ALPHA_EPS:g}] (use a spring or a damper "
                           "for the limits 0 and 1)")
        return self


class PronyTerm(_Table):
    """One relaxing term of a generalized (Prony) standard linear solid."""

    stiffness: Rigidity
    relaxation_time: Duration


class HereditaryElement(_ElementBase):
    """``kind = "hereditary"``: standard linear solid, one-term or generalized (Prony ``terms``)."""

    kind: Literal["hereditary"] = "hereditary"
    stiffness: PositiveRigidity | None = None
    stiffness_long: Rigidity
    relaxation_time: Duration | None = None
    terms: Annotated[list[PronyTerm], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _check_form(self) -> HereditaryElement:
        if self.terms is not None:
            for name in ("stiffness", "relaxation_time"):
                if getattr(self, name) is not None:
                    _fail(name, "not allowed together with terms (give one form)")
            return self
        for name in ("stiffness", "relaxation_time"):
            if getattr(self, name) is None:
                _fail(name, "missing required key (or give terms = [...])")
        if self.stiffness_long > self.stiffness:
            _fail("stiffness_long", f"must be <= stiffness ({self.stiffness:g})")
        return self

    def prony_terms(self) -> list[tuple[float, float]]:
        """The relaxing terms as [(stiffness_k, relaxation_time_k), ...]."""
        if self.terms is not None:
            return [(t.stiffness, t.relaxation_time) for t in self.terms]
        return [(self.stiffness - self.stiffness_long, self.relaxation_time)]

    @property
    def momentary_stiffness(self) -> float:
        """Instantaneous rigidity: stiffness_long plus every term's stiffness."""
        return self.stiffness_long + sum(c for c, _ in self.prony_terms())


class ThermoElement(_ElementBase):
    """``kind = "thermo"``: P = -cT [x (1 + alphaT T(t)) + alphaT l0 T(t)] (docs/MODEL.md §2)."""

    kind: Literal["thermo"] = "thermo"
    stiffness: NonNegative
    dilatation: Number
    natural_length: NonNegative = 0.0
    temperature: Annotated[Text, Field(min_length=1)]


Element = Annotated[
    Union[SpringElement, DamperElement, HereditaryElement, CreepElement, ThermoElement],
    Field(discriminator="kind"),
]
ELEMENT_KINDS: dict[str, type[_ElementBase]] = {
    "spring": SpringElement,
    "damper": DamperElement,
    "hereditary": HereditaryElement,
    "creep": CreepElement,
    "thermo": ThermoElement,
}


class NodeConfig(_Table):
    """``[[node]]``: a massless node (docs/MODEL.md §5), named in ``links`` by its string."""

    name: NodeName


# ---- time functions: [temperature.NAME] tables and [[load]] moments (docs/MODEL.md §2-3) ------


class ConstantFunction(_Table):
    """``kind = "constant"``: value."""

    kind: Literal["constant"] = "constant"
    value: Number


class HarmonicFunction(_Table):
    """``kind = "harmonic"``: mean + amplitude cos(frequency t + phase)."""

    kind: Literal["harmonic"] = "harmonic"
    mean: Number = 0.0
    amplitude: Number
    frequency: NonNegative
    phase: Number = 0.0


class MultiHarmonicFunction(_Table):
    """``kind = "multi-harmonic"``: mean + sum of rows [amplitude, frequency, phase]."""

    kind: Literal["multi-harmonic"] = "multi-harmonic"
    mean: Number = 0.0
    harmonics: Annotated[list[tuple[Number, NonNegative, Number]], Field(min_length=1)]


class RandomFunction(_Table):
    """``kind = "random"``: white noise (``intensity``) or stationary Ornstein-Uhlenbeck
    (``std``, ``correlation_time``) around ``mean``."""

    kind: Literal["random"] = "random"
    process: Literal["white", "ou", "ornstein-uhlenbeck"]
    mean: Number = 0.0
    intensity: NonNegative | None = None
    std: NonNegative | None = None
    correlation_time: Positive | None = None

    @model_validator(mode="after")
    def _check_process(self) -> RandomFunction:
        needed = ("intensity",) if self.process == "white" else ("std", "correlation_time")
        other = ("std", "correlation_time") if self.process == "white" else ("intensity",)
        for name in needed:
            if getattr(self, name) is None:
                _fail(name, f"missing required key (process = {self.process!r} needs {' and '.join(needed)})")
        for name in other:
            if getattr(self, name) is not None:
                _fail(name, f"not a key of process = {self.process!r} (it takes {' and '.join(needed)})")
        return self


class TableFunction(_Table):
    """``kind = "table"``: samples from a CSV (columns t, value) or HDF5 file (datasets ``time`` and
    ``temperature``, or ``moment`` for a load), interpolated linearly; the samples are read and
    checked when the config is loaded (:func:`parse_config_text`)."""

    kind: Literal["table"] = "table"
    file: Annotated[Text, Field(min_length=1)]
    interpolation: Literal["linear"] = "linear"
    _samples: tuple = PrivateAttr(default=())

    def samples(self):
        """(times, values) as read from the file."""
        return self._samples


TimeFunctionConfig = Annotated[
    Union[ConstantFunction, HarmonicFunction, MultiHarmonicFunction, RandomFunction, TableFunction],
    Field(discriminator="kind"),
]
TIME_FUNCTION_KINDS: dict[str, type[_Table]] = {
    "constant": ConstantFunction,
    "harmonic": HarmonicFunction,
    "multi-harmonic": MultiHarmonicFunction,
    "random": RandomFunction,
    "table": TableFunction,
}


class _LoadBase(_Table):
    pendulum: Annotated[Int, Field(ge=1)]


class ConstantLoad(_LoadBase, ConstantFunction):
    """``[[load]] kind = "constant"``: a constant moment (N m) on a pendulum."""


class HarmonicLoad(_LoadBase, HarmonicFunction):
    """``[[load]] kind = "harmonic"``."""


class MultiHarmonicLoad(_LoadBase, MultiHarmonicFunction):
    """``[[load]] kind = "multi-harmonic"``."""


class RandomLoad(_LoadBase, RandomFunction):
    """``[[load]] kind = "random"``."""


class TableLoad(_LoadBase, TableFunction):
    """``[[load]] kind = "table"``."""


LoadConfig = Annotated[
    Union[ConstantLoad, HarmonicLoad, MultiHarmonicLoad, RandomLoad, TableLoad],
    Field(discriminator="kind"),
]
LOAD_KINDS: dict[str, type[_Table]] = {
    "constant": ConstantLoad,
    "harmonic": HarmonicLoad,
    "multi-harmonic": MultiHarmonicLoad,
    "random": RandomLoad,
    "table": TableLoad,
}


class ChartConfig(_Table):
    """``[chart]`` for `fpend chart`: a stability chart (growth rate over frequency x amplitude of
    one harmonic temperature) or resonance curves (steady amplitudes over its frequency)."""

    kind: Literal["stability", "resonance"]
    temperature: Annotated[Text, Field(min_length=1)]
    frequency: Annotated[list[Positive], Field(min_length=2, max_length=2)]
    frequency_count: Annotated[Int, Field(ge=2)] = 100
    amplitude: Annotated[list[Number], Field(min_length=2, max_length=2)] | None = None
    amplitude_count: Annotated[Int, Field(ge=2)] = 40
    settle: Annotated[Number, Field(ge=0, lt=1)] = 0.5

    @model_validator(mode="after")
    def _check(self) -> ChartConfig:
        if self.kind == "stability" and self.amplitude is None:
            _fail("amplitude", "missing required key (a stability chart needs amplitude = [low, high], K)")
        return self

    def frequencies(self):
        import numpy as np

        return np.linspace(self.frequency[0], self.frequency[1], self.frequency_count)

    def amplitudes(self):
        import numpy as np

        assert self.amplitude is not None
        return np.linspace(self.amplitude[0], self.amplitude[1], self.amplitude_count)


class EnsembleConfig(_Table):
    """``[ensemble]``: independent sample paths of a model with random time functions."""

    paths: Annotated[Int, Field(ge=1)]


class InitialConfig(_Table):
    """``[initial]``: angles (rad) and angular velocities (rad/s) at t = 0."""

    angle: list[State] | None = None
    velocity: list[State] | None = None
    azimuth: list[State] | None = None  # motion = "spherical": psi (rad) and psi' (rad/s)
    azimuth_velocity: list[State] | None = None

    @staticmethod
    def _array(value: list[float] | None, n: int) -> np.ndarray:
        import numpy as np

        return np.zeros(n) if value is None else np.asarray(value, dtype=float)

    def angles(self, n: int) -> np.ndarray:
        """Initial angles, zeros when not given."""
        return self._array(self.angle, n)

    def velocities(self, n: int) -> np.ndarray:
        """Initial angular velocities, zeros when not given."""
        return self._array(self.velocity, n)

    def azimuths(self, n: int) -> np.ndarray:
        """Initial azimuths psi (spherical motion), zeros when not given."""
        return self._array(self.azimuth, n)

    def azimuth_velocities(self, n: int) -> np.ndarray:
        """Initial azimuth rates psi' (spherical motion), zeros when not given."""
        return self._array(self.azimuth_velocity, n)


class SolveConfig(_Table):
    """``[solve]``: back end, span and accuracy."""

    backend: Literal["auto", "timestep", "modal", "series"] = "auto"
    t_end: Duration
    dt: Duration = 1e-3
    output_dt: Duration | None = None
    tolerance: Annotated[Number, Field(ge=TOLERANCE_MIN, lt=1)] = 1e-8
    history: Literal["soe", "full"] = "soe"
    extrapolate: Literal["none", "richardson"] = "none"
    accuracy: Annotated[Number, Field(gt=0, lt=1)] | None = None
    seed: Annotated[Int, Field(ge=0)] = 0

    @model_validator(mode="after")
    def _check_output_dt(self) -> SolveConfig:
        if self.output_dt is not None and self.output_dt < self.dt and self.dt_given:
            _fail("output_dt", f"must be >= dt ({self.dt:g})")
        return self

    @property
    def dt_given(self) -> bool:
        """Whether the config (or a --set) gave dt; without dt and accuracy a default accuracy holds."""
        return "dt" in self.model_fields_set

    @property
    def output_step(self) -> float:
        """Spacing of stored samples: output_dt, else max(dt, 1e-2)."""
        return self.output_dt if self.output_dt is not None else max(self.dt, 1e-2)


class OutputConfig(_Table):
    """``[output]``: where the result goes (``-o`` wins)."""

    file: Annotated[Text, Field(min_length=1)] | None = None
    # /trajectory/energy (kinetic, gravitational, elastic, absorbed work); runs the Python stepper
    energy: Annotated[bool, Strict()] = False

    @model_validator(mode="after")
    def _check_name(self) -> OutputConfig:
        from fpend.outputs import check_name

        why = check_name(self.file) if self.file is not None else None
        if why is not None:
            _fail("file", f"the output {why}")
        return self


class SurfaceConfig(_Table):
    """``[surface]``: creep-mode surfaces T1(t, alpha), T1~(t, alpha) of one decoupled mode
    (docs/MODEL.md §4, [H1]'s Figs. 4-5) for `fpend surface`; the times are those of [solve]."""

    alpha_count: Annotated[Int, Field(ge=2, le=ALPHAS_MAX)] = 21
    alphas: Annotated[list[Annotated[Number, Field(ge=0, le=1)]], Field(max_length=ALPHAS_MAX)] | None = None
    mode: Annotated[Int, Field(ge=1)] | None = None

    def alpha_values(self) -> np.ndarray:
        """The alphas: the list if given, else alpha_count values evenly over [0, 1], ends included."""
        import numpy as np

        if self.alphas is not None:
            return np.asarray(self.alphas, dtype=float)
        return np.linspace(0.0, 1.0, self.alpha_count)


class SweepDimConfig(_Table):
    """One ``[[sweep.dim]]``: a swept key and its values, as ``--grid`` or ``--values`` give them."""

    key: Annotated[Text, Field(min_length=1)]
    grid: Text | None = None  # "START:STOP:NUM" or "log:START:STOP:NUM"
    values: Annotated[list[Any], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> SweepDimConfig:
        if (self.grid is None) == (self.values is None):
            _fail("grid", "give exactly one of grid = \"START:STOP:NUM\" and values = [...]")
        return self


class SweepConfig(_Table):
    """``[sweep]``: what `fpend sweep` runs when the command line does not say (see fpend/sweep/);
    a single run ignores it."""

    command: Text | None = None
    dim: list[SweepDimConfig] = Field(default_factory=list)
    max_output: Text | None = None  # e.g. "2 GiB"
    reduce: Annotated[bool, Strict()] | None = None


class LimitsConfig(_Table):
    """``[limits]``: the resource limits a run is checked against before it starts (fpend/resources.py;
    README.md, "Limits"); unset keys keep the defaults."""

    steps: Annotated[Number, Field(gt=0)] | None = None
    rows: Annotated[Number, Field(gt=0)] | None = None
    file_bytes: Annotated[Number, Field(gt=0)] | None = None
    memory_bytes: Annotated[Number, Field(gt=0)] | None = None
    wall_seconds: Annotated[Number, Field(gt=0)] | None = None  # off unless given


class Config(_Table):
    """The whole validated config."""

    title: Text | None = None
    system: SystemConfig
    element: list[Element] = Field(default_factory=list)
    node: list[NodeConfig] = Field(default_factory=list)
    initial: InitialConfig = Field(default_factory=InitialConfig)
    solve: SolveConfig
    output: OutputConfig = Field(default_factory=OutputConfig)
    surface: SurfaceConfig | None = None
    temperature: dict[str, TimeFunctionConfig] = Field(default_factory=dict)
    load: list[LoadConfig] = Field(default_factory=list)
    ensemble: EnsembleConfig | None = None
    chart: ChartConfig | None = None
    sweep: SweepConfig | None = None
    limits: LimitsConfig | None = None

    def time_functions(self) -> list[tuple[str, Any]]:
        """(key path, config) of every time function: temperatures, then loads."""
        return [(f"temperature.{name}", t) for name, t in self.temperature.items()] + [
            (f"load.{k}", load) for k, load in enumerate(self.load)
        ]

    @property
    def is_random(self) -> bool:
        return any(isinstance(f, RandomFunction) for _, f in self.time_functions())

    @model_validator(mode="after")
    def _check_against_pendula(self) -> Config:
        n = self.system.pendula
        for name in ("angle", "velocity", "azimuth", "azimuth_velocity"):
            value = getattr(self.initial, name)
            if value is not None and len(value) != n:
                _fail(f"initial.{name}", _length_message(n, len(value)))
        names: dict[str, int] = {}
        for k, node in enumerate(self.node):
            if node.name in names:
                _fail(f"node.{k}.name", f"duplicate node name {node.name!r} (also node.{names[node.name]})")
            names[node.name] = k
        for k, element in enumerate(self.element):
            for m, pair in enumerate(element.links or ()):
                for end in pair:
                    if isinstance(end, str) and end not in names:
                        known = ", ".join(repr(x) for x in names) or "none: add [[node]] name = ..."
                        _fail(f"element.{k}.links.{m}", f"no node named {end!r} (nodes: {known})")
                    if isinstance(end, int) and end > n:
                        _fail(f"element.{k}.links.{m}", f"links to pendulum {end} but system.pendula = {n}")
            if isinstance(element, ThermoElement) and element.temperature not in self.temperature:
                known = ", ".join(repr(name) for name in self.temperature) or "none: add a [temperature.NAME] table"
                _fail(f"element.{k}.temperature", f"unknown temperature {element.temperature!r} (defined: {known})")
        for k, load in enumerate(self.load):
            if load.pendulum > n:
                _fail(f"load.{k}.pendulum", f"pendulum {load.pendulum} but system.pendula = {n}")
        if self.ensemble is not None and not self.is_random:
            _fail("ensemble", "an ensemble needs a random temperature or load (kind = \"random\")")
        if self.chart is not None and self.chart.temperature not in self.temperature:
            known = ", ".join(repr(name) for name in self.temperature) or "none"
            _fail("chart.temperature", f"unknown temperature {self.chart.temperature!r} (defined: {known})")
        if self.is_random and self.solve.accuracy is not None:
            _fail("solve.accuracy", "step selection by an error estimate needs a smooth solution; a random temperature"
                  " or load is not (give solve.dt)")
        if self.is_random and self.solve.extrapolate != "none":
            _fail("solve.extrapolate", "Richardson extrapolation needs a smooth solution; a random temperature or load is not")
        self._check_nodes_held()
        for k, element in enumerate(self.element):
            for name in ("rest_length", "anchor"):
                if getattr(element, name) is not None and self.system.geometry != "exact":
                    _fail(f"element.{k}.{name}", 'applies with system.geometry = "exact"')
        if self.system.motion == "spherical":
            for k, element in enumerate(self.element):
                if element.kind != "spring":
                    _fail(f"element.{k}.kind", f'{element.kind} elements on spherical pendula are not implemented yet (springs only)')
        else:
            for name in ("azimuth", "azimuth_velocity"):
                if getattr(self.initial, name) is not None:
                    _fail(f"initial.{name}", 'applies with system.motion = "spherical"')
        if self.node and self.system.geometry == "exact":
            _fail("system.geometry", 'massless nodes with geometry = "exact" are not implemented yet (use "small")')
        for k, element in enumerate(self.element):
            if isinstance(element, ThermoElement) and self.node:
                _fail(f"element.{k}.kind", "thermo elements on models with massless nodes are not implemented yet")
            if isinstance(element, ThermoElement) and self.system.geometry == "exact":
                _fail(f"element.{k}.kind", 'thermo elements with system.geometry = "exact" are not implemented yet (use "small")')
        if self.load and (self.system.geometry == "exact" or self.system.motion == "spherical"):
            which = 'system.geometry = "exact"' if self.system.geometry == "exact" else 'system.motion = "spherical"'
            _fail("load", f"loads with {which} are not implemented yet")
        if self.output.energy and (self.load or any(isinstance(e, ThermoElement) for e in self.element)):
            _fail("output.energy", "the energy balance holds no work of loads or thermo elements (not implemented yet)")
        return self

    def _check_nodes_held(self) -> None:
        """Refuse a node that carries no force balance (docs/MODEL.md §5): attached to nothing,
        or held only through one link (a dangling end: the elements there carry no force, and a
        lone creep element has no elongation to creep by)."""
        neighbours: dict[str, set] = {node.name: set() for node in self.node}
        for element in self.element:
            for i, j in element.links or ():
                if isinstance(i, str):
                    neighbours[i].add(j)
                if isinstance(j, str):
                    neighbours[j].add(i)
        for k, node in enumerate(self.node):
            ends = neighbours[node.name]
            if not ends:
                _fail(f"node.{k}.name", f"node {node.name!r} is attached to no element (name it in an element's links)")
            if len(ends) == 1:
                (other,) = ends
                _fail(
                    f"node.{k}.name",
                    f"node {node.name!r} is held only through its link to {end_text(other)}: the elements "
                    "there carry no force (a dangling end); link the node to a second pendulum, node or the wall",
                )


# ---------------------------------------------------------------------------------------------
# Line numbers
# ---------------------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


class _Locator:
    """Line of every key, table header and array item of a valid TOML text."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.lines: dict[tuple[str, ...], int] = {}
        self._starts = [0] + [m.end() for m in re.finditer("\n", text)]
        self._aot: dict[tuple[str, ...], int] = {}
        self.pos = 0
        try:
            self._document()
        except (IndexError, ValueError, tomllib.TOMLDecodeError):
            pass  # keep what was found: lines are a help, not a must

    def line(self, path: Sequence[str | int]) -> int | None:
        """Line of ``path``, else of its nearest located ancestor, else None."""
        parts = tuple(str(p) for p in path)
        for k in range(len(parts), 0, -1):
            if parts[:k] in self.lines:
                return self.lines[parts[:k]]
        return None

    # -- scanning helpers
    def _line_at(self, pos: int) -> int:
        return bisect.bisect_right(self._starts, pos)

    def _record(self, path: tuple[str, ...], pos: int, exact: bool = True) -> None:
        line = self._line_at(pos)
        for k in range(1, len(path)):
            self.lines.setdefault(path[:k], line)
        if exact:
            self.lines[path] = line
        else:
            self.lines.setdefault(path, line)

    def _peek(self, s: str) -> bool:
        return self.text.startswith(s, self.pos)

    def _skip(self, newlines: bool) -> None:
        """Skip blanks and comments (and newlines when asked)."""
        text = self.text
        while self.pos < len(text):
            c = text[self.pos]
            if c in " \t" or (newlines and c in "\r\n"):
                self.pos += 1
            elif c == "#":
                end = text.find("\n", self.pos)
                self.pos = len(text) if end < 0 else end
            else:
                break

    def _key(self) -> tuple[str, ...]:
        parts = []
        while True:
            self._skip(False)
            start = self.pos
            if self._peek('"') or self._peek("'"):
                self._string()
                parts.append(tomllib.loads("k = " + self.text[start : self.pos])["k"])
            else:
                m = _BARE_KEY.match(self.text, self.pos)
                if not m:
                    raise ValueError("no key")
                parts.append(m.group())
                self.pos = m.end()
            self._skip(False)
            if not self._peek("."):
                return tuple(parts)
            self.pos += 1

    def _string(self) -> None:
        text = self.text
        for quote in ('"""', "'''", '"', "'"):
            if text.startswith(quote, self.pos):
                break
        self.pos += len(quote)
        while True:
            if quote[0] == '"' and text[self.pos] == "\\":
                self.pos += 2
            elif text.startswith(quote, self.pos):
                run = len(quote)
                if len(quote) == 3:  # up to two quotes may end the content
                    while run < 5 and self.pos + run < len(text) and text[self.pos + run] == quote[0]:
                        run += 1
                self.pos += run
                return
            else:
                self.pos += 1

    # -- grammar
    def _resolve(self, parts: tuple[str, ...], array: bool) -> tuple[str, ...]:
        path: tuple[str, ...] = ()
        for k, part in enumerate(parts):
            path += (part,)
            if array and k == len(parts) - 1:
                index = self._aot.get(path, 0)
                self._aot[path] = index + 1
                path += (str(index),)
            elif path in self._aot:
                path += (str(self._aot[path] - 1),)
        return path

    def _document(self) -> None:
        table: tuple[str, ...] = ()
        while True:
            self._skip(True)
            if self.pos >= len(self.text):
                return
            start = self.pos
            if self._peek("["):
                array = self._peek("[[")
                self.pos += 2 if array else 1
                parts = self._key()
                self.pos += 2 if array else 1
                table = self._resolve(parts, array)
                if len(table) > 1:
                    self._record(table[:-1], start, exact=False)
                self._record(table, start)
            else:
                path = table + self._key()
                self._record(path, start)
                self.pos += 1  # '='
                self._value(path)

    def _value(self, path: tuple[str, ...]) -> None:
        self._skip(False)
        text = self.text
        c = text[self.pos]
        if c in "\"'":
            self._string()
        elif c in "[{":
            closing = "]" if c == "[" else "}"
            self.pos += 1
            index = 0
            while True:
                self._skip(True)
                if text[self.pos] == closing:
                    self.pos += 1
                    return
                if text[self.pos] == ",":
                    self.pos += 1
                    index += 1
                    continue
                if c == "[":
                    item = path + (str(index),)
                    self._record(item, self.pos)
                else:
                    start = self.pos
                    item = path + self._key()
                    self._record(item, start)
                    self.pos += 1  # '='
                self._value(item)
        else:
            while self.pos < len(text) and text[self.pos] not in ",]}#\r\n":
                self.pos += 1


# ---------------------------------------------------------------------------------------------
# Overrides
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Override:
    path: tuple[str, ...]
    value: Any


def _parse_value(text: str) -> Any:
    try:
        parsed = tomllib.loads("v = " + text)
    except tomllib.TOMLDecodeError:
        return text
    return parsed["v"] if list(parsed) == ["v"] else text


def _parse_override(item: str, source: str) -> _Override:
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep:
        raise ConfigError(f"expected KEY=VALUE, got {item!r}", file=source, key="--set")
    parts = tuple(p.strip() for p in key.split("."))
    if not key or not all(parts):
        raise ConfigError(f"bad key {key!r} in {item!r} (expected a dotted path like solve.dt)",
                          file=source, key="--set")
    return _Override(parts, _parse_value(value.strip()))


def _apply_override(data: dict[str, Any], override: _Override, source: str) -> None:
    where = "--set " + ".".join(override.path)
    node: Any = data
    for depth, part in enumerate(override.path):
        name = ".".join(override.path[:depth]) or "the config"
        last = depth == len(override.path) - 1
        if isinstance(node, dict):
            if last:
                node[part] = override.value
            else:
                node = node.setdefault(part, {})
        elif isinstance(node, list):
            if not part.isdigit():
                raise ConfigError(f"{name} is a list: {part!r} is not an index", file=source, key=where)
            index = int(part)
            if index >= len(node):
                raise ConfigError(
                    f"index {index} is past the end of {name} ({len(node)} entries)", file=source, key=where
                )
            if last:
                node[index] = override.value
            else:
                node = node[index]
        else:
            raise ConfigError(f"{name} is {_describe(node)}, not a table or list", file=source, key=where)


# ---------------------------------------------------------------------------------------------
# Error messages
# ---------------------------------------------------------------------------------------------


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}" if len(value) <= 40 else f"string {value[:37]!r}..."
    if isinstance(value, (int, float)):
        return f"number {value!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return f"{type(value).__name__} {value}"


def _table_fields(model: type[BaseModel]) -> list[str]:
    names = [n for n in model.model_fields if n != "kind"]
    for common in ("rest_length", "anchor", "links"):  # the optional common keys read best last
        if common in names:
            names.remove(common)
            names.append(common)
    return names


def _model_at(path: Path) -> type[BaseModel] | None:
    """The schema class that the table at ``path`` (tags stripped) is validated by, if known."""
    top = {"system": SystemConfig, "initial": InitialConfig, "solve": SolveConfig, "output": OutputConfig,
           "ensemble": EnsembleConfig, "chart": ChartConfig, "limits": LimitsConfig}
    if not path:
        return Config
    if len(path) == 1:
        return top.get(str(path[0]))
    return None


def _strip_tags(loc: Sequence[str | int], data: Any, missing: bool) -> list[str | int]:
    """Drop union tags from a pydantic location by walking the input data."""
    path: list[str | int] = []
    node = data
    for k, part in enumerate(loc):
        last = k == len(loc) - 1
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        elif last and missing and isinstance(node, dict):
            node = None
        else:
            continue  # a union tag, not a key
        path.append(part)
    return path


def _expected(ctx: dict[str, Any]) -> str:
    return ", ".join(re.findall(r"'([^']*)'", str(ctx.get("expected", ""))))


def _message(err: dict[str, Any], path: list[str | int], data: Any) -> tuple[list[str | int], str]:
    """A short human message for one pydantic error (and the path it is about)."""
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    got = _describe(value)
    if kind == "fpend":
        at = [int(p) if p.isdigit() else p for p in str(ctx["at"]).split(".")]
        return path + at, str(ctx["text"])
    if kind == "missing" and isinstance(_lookup(data, path), list):  # a short [i, j] pair
        count = len(_lookup(data, path))
        return path, f"must be a pair [i, j], got {count} entr{'y' if count == 1 else 'ies'}"
    table_kinds = TIME_FUNCTION_KINDS if path and path[0] in ("temperature", "load") else ELEMENT_KINDS
    if kind == "union_tag_invalid":
        tag = value.get("kind") if isinstance(value, dict) else ctx.get("tag")
        kinds = ", ".join(table_kinds)
        if isinstance(tag, str):
            text = f"unknown kind {tag!r}{did_you_mean(tag, table_kinds)}"
        else:
            text = f"kind must be a string, got {_describe(tag)}"
        return path + ["kind"], f"{text} (expected {kinds})"
    if kind == "union_tag_not_found":
        return path + ["kind"], f"missing required key (kind = one of {', '.join(table_kinds)})"
    if kind == "extra_forbidden":
        parent = path[:-1]
        model = _model_at(parent)
        if model is None and len(parent) >= 2 and parent[0] == "element":
            element = _lookup(data, parent)
            if isinstance(element, dict):
                model = ELEMENT_KINDS.get(element.get("kind"))
            if len(parent) == 4 and parent[2] == "terms":
                model = PronyTerm
        if model is None and len(parent) == 2 and parent[0] in ("temperature", "load"):
            table = _lookup(data, parent)
            kinds = TIME_FUNCTION_KINDS if parent[0] == "temperature" else LOAD_KINDS
            if isinstance(table, dict):
                model = kinds.get(table.get("kind"))
        text = f"unknown key {path[-1]!r}"
        if model is not None:
            fields = _table_fields(model)
            text += f"{did_you_mean(str(path[-1]), fields)} (expected one of: {', '.join(fields)})"
        return path, text
    simple = {
        "missing": "missing required key",
        "finite_number": "must be finite",
        "float_type": f"must be a number, got {got}",
        "float_parsing": f"must be a number, got {got}",
        "int_type": f"must be an integer, got {got}",
        "int_parsing": f"must be an integer, got {got}",
        "int_from_float": f"must be an integer, got {got}",
        "string_type": f"must be a string, got {got}",
        "bool_type": f"must be true or false, got {got}",
        "list_type": f"must be a list, got {got}",
        "tuple_type": f"must be a pair [i, j], got {got}",
        "model_type": f"must be a table, got {got}",
        "model_attributes_type": f"must be a table, got {got}",
        "dict_type": f"must be a table, got {got}",
        "greater_than": f"must be > {ctx.get('gt', 0):g}",
        "greater_than_equal": f"must be >= {ctx.get('ge', 0):g}",
        "less_than": f"must be < {ctx.get('lt', 0):g}",
        "less_than_equal": f"must be <= {ctx.get('le', 0):g}",
    }
    if kind in simple:
        return path, simple[kind]
    if kind == "literal_error":
        options = _expected(ctx)
        if isinstance(value, str):
            hint = did_you_mean(value, options.split(", "))
            return path, f"unknown value {value!r}{hint} (expected one of: {options})"
        return path, f"must be one of: {options}, got {got}"
    if kind in ("too_short", "too_long"):
        if ctx.get("field_type") == "Tuple":
            return path, f"must be a pair [i, j], got {ctx.get('actual_length')} entries"
        if kind == "too_short" and ctx.get("min_length") == 1:
            return path, "must not be empty"
        bound = "at least" if kind == "too_short" else "at most"
        limit = ctx.get("min_length", ctx.get("max_length"))
        return path, f"must have {bound} {limit} entries, got {ctx.get('actual_length')}"
    return path, str(err.get("msg", "invalid value")).removeprefix("Value error, ")


def _lookup(data: Any, path: Sequence[str | int]) -> Any:
    for part in path:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def did_you_mean(word: str, options: Sequence[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``options`` to a misspelt ``word``, else ``""``."""
    close = difflib.get_close_matches(word, [str(o) for o in options], n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


_SUGGESTION = re.compile(r"did you mean '([^']*)'\?")


def _pendula_problems(data: Any) -> list[tuple[list[str | int], str]]:
    """Lists and links of the raw ``data`` checked against a valid ``system.pendula``: (path, message)."""
    system = data.get("system") if isinstance(data, dict) else None
    n = system.get("pendula") if isinstance(system, dict) else None
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        return []
    problems: list[tuple[list[str | int], str]] = []
    initial = data.get("initial")
    for table, names in ((system, ("mass", "length")), (initial, ("angle", "velocity"))):
        for name in names:
            value = table.get(name) if isinstance(table, dict) else None
            if isinstance(value, list) and len(value) != n:
                problems.append(([("system" if table is system else "initial"), name], _length_message(n, len(value))))
    elements = data.get("element")
    for k, item in enumerate(elements if isinstance(elements, list) else ()):
        links = item.get("links") if isinstance(item, dict) else None
        for m, pair in enumerate(links if isinstance(links, list) else ()):
            ends = [e for e in (pair if isinstance(pair, list) else ()) if isinstance(e, int) and not isinstance(e, bool)]
            for end in ends:
                if end > n:
                    problems.append((["element", k, "links", m], f"links to pendulum {end} but system.pendula = {n}"))
                    break
    return problems


def _collect(
    errors: Sequence[dict[str, Any]],
    data: Any,
    source: str,
    text: str,
    overrides: Sequence[tuple[str, ...]],
    extra: Sequence[tuple[list[str | int], str]] = (),
) -> ConfigError:
    """Every pydantic error as its own located ConfigError, sorted by line (one, or a ConfigErrors).

    A missing key that an unknown key in the same table is a likely misspelling of is left out:
    the 'did you mean' of the unknown key already says how to fix both.
    """
    found: list[tuple[list[str | int], str, str]] = []
    for err in errors:
        path = _strip_tags(err["loc"], data, err["type"] == "missing")
        path, message = _message(err, path, data)
        found.append((path, message, err["type"]))
    found += [(list(path), message, "fpend") for path, message in extra]
    misspelt = set()
    for path, message, kind in found:
        m = _SUGGESTION.search(message)
        if kind == "extra_forbidden" and m:
            misspelt.add(tuple(str(p) for p in path[:-1]) + (m.group(1),))
    located: list[ConfigError] = []
    seen: set[str] = set()
    for path, message, kind in found:
        if kind == "missing" and tuple(str(p) for p in path) in misspelt:
            continue
        error = _located_error(path, message, source, text, overrides)
        if str(error) not in seen:
            seen.add(str(error))
            located.append(error)
    located.sort(key=lambda e: (e.line is None, e.line or 0, e.key or ""))
    return located[0] if len(located) == 1 else ConfigErrors(located)


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoadedConfig:
    """A validated config together with the TOML text as run and where it came from."""

    config: Config
    text: str
    source: str
    _file_text: str = field(default="", repr=False, compare=False)
    _overrides: tuple[tuple[str, ...], ...] = field(default=(), repr=False, compare=False)
    _lines: bool = field(default=True, repr=False, compare=False)  # False: no text to point into (a dict)

    @property
    def path(self) -> str:
        """The file path as given (alias of ``source``)."""
        return self.source

    def error(self, key: str, message: str) -> ConfigError:
        """A ConfigError located at dotted ``key`` (for checks done after loading)."""
        text = (self._file_text or self.text) if self._lines else ""
        return _located_error(key.split("."), message, self.source, text, self._overrides)


def _located_error(
    path: Sequence[str | int],
    message: str,
    source: str,
    text: str,
    overrides: Sequence[tuple[str, ...]],
) -> ConfigError:
    parts = tuple(str(p) for p in path)
    key = ".".join(parts)
    locator = _Locator(text)
    if any(parts[: len(o)] == o for o in overrides):
        return ConfigError(message, file=source, key="--set " + key)
    if parts and parts not in locator.lines and any(o[: len(parts)] == parts for o in overrides):
        return ConfigError(message, file=source, key="--set " + key)  # a table only --set made
    return ConfigError(message, file=source, line=locator.line(parts), key=key or None)


def _toml_error(exc: tomllib.TOMLDecodeError, text: str, source: str) -> ConfigError:
    message = str(exc)
    m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", message)
    line = None
    if m:
        line = int(m.group(1))
        message = message[: m.start()] + f" (column {m.group(2)})"
    elif message.endswith("(at end of document)"):
        line = max(1, len(text.splitlines()))
        message = message.removesuffix(" (at end of document)") + " (at end of file)"
    message = message[:1].lower() + message[1:]
    return ConfigError(f"not valid TOML: {message}", file=source, line=line)


def parse_config_text(text: str, source: str = "<string>", overrides: Sequence[str] = ()) -> LoadedConfig:
    """Parse and validate config TOML ``text``; ``overrides`` are ``KEY=VALUE`` strings (``--set``)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _toml_error(exc, text, source) from None
    except RecursionError:
        raise ConfigError(f"not valid TOML for fpend: nested more than {MAX_NESTING} levels deep",
                          file=source) from None
    except ValueError as exc:  # an integer beyond Python's digit limit (4300 digits)
        raise ConfigError("not valid TOML for fpend: an integer has more than 4300 digits", file=source) from None
    _check_nesting(data, source, text)
    return _validate(data, text, source, overrides, verbatim=True)


def parse_config_data(data: dict[str, Any], source: str = "<dict>", overrides: Sequence[str] = ()) -> LoadedConfig:
    """Validate a config given as a dict (the shape ``tomllib`` gives); the text as run is its TOML.

    Errors name the key path but no line (``<dict>: key.path: message``).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"a config must be a table (dict), got {_describe(data)}", file=source)
    _check_nesting(data, source, "")  # before deepcopy, which recurses
    return _validate(copy.deepcopy(data), "", source, overrides, verbatim=False)


def _validate(data: dict[str, Any], text: str, source: str, overrides: Sequence[str], verbatim: bool) -> LoadedConfig:
    """Apply the overrides to ``data`` and validate it; ``text`` (may be empty) locates errors."""
    parsed = [_parse_override(item, source) for item in overrides]
    if parsed:
        data = copy.deepcopy(data)
        for override in parsed:
            _apply_override(data, override, source)
    paths = tuple(o.path for o in parsed)
    if parsed:
        _check_nesting(data, source, text, paths)
    try:
        config = Config.model_validate(data)
    except ValidationError as exc:
        # the checks against system.pendula run in the schema only once every key is valid on its
        # own; on the raw data they report their errors together with the others
        raise _collect(exc.errors(), data, source, text, paths, _pendula_problems(data)) from None
    _read_tables(config, source, text, paths)
    if parsed or not verbatim:
        import tomli_w

        try:
            run_text = tomli_w.dumps(_without_none(data))
        except TypeError as exc:
            raise ConfigError(f"not representable as TOML: {exc}", file=source) from None
    else:
        run_text = text
    return LoadedConfig(config, run_text, source, _file_text=text, _overrides=paths, _lines=verbatim)


def _without_none(value: Any) -> Any:
    """The dict with None values (absent keys in TOML) left out, recursively."""
    if isinstance(value, dict):
        return {k: _without_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_without_none(v) for v in value]
    return value


def _read_tables(config: Config, source: str, text: str, overrides: Sequence[tuple[str, ...]]) -> None:
    """Read and check every ``kind = "table"`` time function (files relative to the config's folder):
    a missing or unreadable file, too few rows, NaN, unsorted times or a table that ends before
    ``solve.t_end`` is refused with the key of its ``file``."""
    from fpend import timefunctions

    for key, function in config.time_functions():
        if not isinstance(function, TableFunction):
            continue
        where = key + ".file"

        def refuse(message: str, at: str = where) -> NoReturn:
            raise _located_error(at.split("."), message, source, text, overrides)

        path = function.file
        if not os.path.isabs(path) and source not in ("<string>", ""):
            path = os.path.join(os.path.dirname(os.path.abspath(source)), path)
        if not os.path.isfile(path):
            refuse(f"no such table file: {function.file}")
        try:
            if path.lower().endswith((".h5", ".hdf5", ".hdf")):
                from fpend.hdf5 import read_time_table

                times, values = read_time_table(path, "moment" if key.startswith("load") else "temperature")
            else:
                times, values = timefunctions.read_csv_table(path)
        except (OSError, ValueError, KeyError) as exc:
            refuse(f"cannot read table {function.file}: {exc}")
        problem = timefunctions.check_table(times, values)
        if problem:
            refuse(f"{function.file}: {problem}")
        if times[-1] < config.solve.t_end * (1 - 1e-12):
            refuse(f"{function.file}: the table ends at t = {times[-1]:g} s, before solve.t_end = "
                   f"{config.solve.t_end:g} s (the run would outlast it)")
        function._samples = (times, values)


MAX_NESTING = 16  # tables and lists inside one another; the schema needs 4
MAX_INT_DIGITS = 30  # no integer of the schema needs more; bigger ones are refused before use


def _check_nesting(data: Any, source: str, text: str, overrides: Sequence[tuple[str, ...]] = ()) -> None:
    """Refuse values nested deeper than MAX_NESTING and absurdly long integers, without recursion."""
    stack: list[tuple[Any, tuple[str | int, ...]]] = [(data, ())]
    while stack:
        node, path = stack.pop()
        if len(path) > MAX_NESTING:
            raise _located_error(path[:MAX_NESTING], f"nested more than {MAX_NESTING} levels deep",
                                 source, text, overrides)
        if isinstance(node, dict):
            stack.extend((v, path + (k,)) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, path + (i,)) for i, v in enumerate(node))
        elif isinstance(node, int) and not isinstance(node, bool) and node.bit_length() > 3.33 * MAX_INT_DIGITS:
            raise _located_error(path, f"integer with more than {MAX_INT_DIGITS} digits", source, text, overrides)


def load_config(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> LoadedConfig:
    """Read, parse and validate the config file at ``path`` (see :func:`parse_config_text`)."""
    source = os.fspath(path)
    try:
        with open(source, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise ConfigError("no such file", file=source) from None
    except IsADirectoryError:
        raise ConfigError("is a directory, not a config file", file=source) from None
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", file=source) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text (byte {exc.start})", file=source) from None
    return parse_config_text(text, source, overrides)
