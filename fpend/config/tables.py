"""The single tables of a config: ``[system]``, ``[initial]``, ``[solve]``, ``[output]``, ``[surface]``,
``[chart]``, ``[ensemble]``, ``[sweep]`` and ``[limits]``."""

# annotations evaluated as written (no __future__ import): pydantic would otherwise compile every
# field's annotation string when the class is made (docs/ARCHITECTURE.md, "Start-up")

from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import Field, Strict, model_validator

from .fields import (
    ALPHAS_MAX,
    GRAVITY_MAX,
    PENDULA_MAX,
    TOLERANCE_MIN,
    Duration,
    Int,
    LengthOrList,
    MassOrList,
    NonNegative,
    Number,
    Positive,
    State,
    Text,
    _fail,
    _length_message,
    _Table,
)

if TYPE_CHECKING:
    import numpy as np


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
    def _check_lengths(self) -> "SystemConfig":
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

    def pivot_points(self) -> "np.ndarray":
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

    def _array(self, value: float | list[float]) -> "np.ndarray":
        import numpy as np

        if isinstance(value, list):
            return np.asarray(value, dtype=float)
        return np.full(self.pendula, float(value))

    def masses(self) -> "np.ndarray":
        """Masses (kg), one per pendulum."""
        return self._array(self.mass)

    def lengths(self) -> "np.ndarray":
        """Rod lengths (m), one per pendulum."""
        return self._array(self.length)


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
    def _check(self) -> "ChartConfig":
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
    def _array(value: list[float] | None, n: int) -> "np.ndarray":
        import numpy as np

        return np.zeros(n) if value is None else np.asarray(value, dtype=float)

    def angles(self, n: int) -> "np.ndarray":
        """Initial angles, zeros when not given."""
        return self._array(self.angle, n)

    def velocities(self, n: int) -> "np.ndarray":
        """Initial angular velocities, zeros when not given."""
        return self._array(self.velocity, n)

    def azimuths(self, n: int) -> "np.ndarray":
        """Initial azimuths psi (spherical motion), zeros when not given."""
        return self._array(self.azimuth, n)

    def azimuth_velocities(self, n: int) -> "np.ndarray":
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
    def _check_output_dt(self) -> "SolveConfig":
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
    # /trajectory/elongation, /trajectory/force (time, element): per element instance (fpend.element_output)
    elements: Annotated[bool, Strict()] = False

    @model_validator(mode="after")
    def _check_name(self) -> "OutputConfig":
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

    def alpha_values(self) -> "np.ndarray":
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
    def _one_form(self) -> "SweepDimConfig":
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
