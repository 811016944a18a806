"""The whole validated ``Config`` and the checks that span its tables (lists and links against
``system.pendula``, node and temperature names, what is not implemented together)."""

# annotations evaluated as written (no __future__ import): pydantic would otherwise compile every
# field's annotation string when the class is made (docs/ARCHITECTURE.md, "Start-up")

from typing import Any

from pydantic import Field, model_validator

from .elements import Element, NodeConfig, ThermoElement
from .fields import Text, _fail, _length_message, _Table, end_text
from .functions import LoadConfig, RandomFunction, TimeFunctionConfig
from .tables import (
    ChartConfig,
    EnsembleConfig,
    InitialConfig,
    LimitsConfig,
    OutputConfig,
    SolveConfig,
    SurfaceConfig,
    SweepConfig,
    SystemConfig,
)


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
        """A temperature or a load is random (of :meth:`time_functions`, without their key paths)."""
        return (any(isinstance(f, RandomFunction) for f in self.temperature.values())
                or any(isinstance(f, RandomFunction) for f in self.load))

    @model_validator(mode="after")
    def _check_against_pendula(self) -> "Config":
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
                if element.kind not in ("spring", "damper"):
                    _fail(f"element.{k}.kind", f'{element.kind} elements on spherical pendula are not implemented yet '
                          '(springs and dampers only: a memory force would make the RATTLE step implicit in the history)')
        else:
            for name in ("azimuth", "azimuth_velocity"):
                if getattr(self.initial, name) is not None:
                    _fail(f"initial.{name}", 'applies with system.motion = "spherical"')
        if self.node and self.system.geometry == "exact":
            _fail("system.geometry", 'massless nodes with geometry = "exact" are not implemented yet (use "small"): a node in '
                  'the plane has two coordinates, and one held only by elements in line has no stiffness across them')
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
        if self.output.elements and (self.is_random or self.ensemble is not None):
            _fail("output.elements", "element forces of random temperatures or ensembles are not implemented yet")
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
