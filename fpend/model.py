"""Model assembly: bodies, links, lever arms and elements of a pendulum chain (docs/MODEL.md §1-3).

Massless nodes (docs/MODEL.md §5) are extra coordinates after the n angles: a node's
displacement u (m, along the link) enters an elongation with coefficient 1 (``arm`` applies at
pendulum ends only), so a pendulum-node link has ``x = u - h phi_i`` and a node-wall link
``x = u``. Nodes have no inertia and no gravity; their consistent start is
:func:`fpend.network.consistent_node_start`.

Physics only. Every element instance (an element of the config placed on one link) has an
elongation ``x = h (phi_j - phi_i)`` (pendulum-pendulum) or ``x = h phi_i`` (pendulum-wall) and
its axial force ``P`` returns the moments ``Q = B^T P`` (docs/MODEL.md §3), where the rows of the
sparse *incidence* matrix ``B`` hold ``+h`` at j and ``-h`` at i (``+h`` at i for a wall link).
Elements of one kind are gathered into one :class:`ElementSet` so that their forces are array
operations.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from .config import (
    Config,
    ConstantFunction,
    CreepElement,
    DamperElement,
    HarmonicFunction,
    HereditaryElement,
    MultiHarmonicFunction,
    RandomFunction,
    SpringElement,
    TableFunction,
    ThermoElement,
)
from .element_sets import (  # noqa: F401  (DENSE_LIMIT and _incidence: re-exported, the model's parts)
    DENSE_LIMIT,
    CreepGroup,
    ElementSet,
    _element_set,
    _hereditary_set,
    _incidence,
    _kept_element_set,
    _Placed,
)
from .incidence import WALL

if TYPE_CHECKING:
    import scipy.sparse as sp  # imported where a sparse matrix is built: it costs ~0.2 s of start-up

    # spherical motion: imported by the functions that build it
    from .spherical import SphericalSystem

    # temperatures and loads: imported where a model with time functions is built (five frozen
    # dataclasses, ~5 ms of start-up that a model without them does not need)
    from . import timefunctions as tf


@dataclass(frozen=True)
class Model:
    """A linearizable pendulum chain: ``M phi'' + G(phi) = Q(t)`` (docs/MODEL.md §3).

    ``inertia`` holds ``m_k l_k^2``, ``gravity_moment`` ``m_k g l_k``; springs carry
    ``stiffness`` and ``cubic``; dampers ``coefficient``; hereditary elements the long-time
    stiffness ``stiffness_long`` and Prony arms ``term_stiffness``, ``term_relaxation_time``
    (K x terms, zero-padded); creep groups ``c0`` and ``c_alpha``.
    """

    n: int
    masses: np.ndarray
    lengths: np.ndarray
    gravity: float
    gravity_model: str
    springs: ElementSet
    dampers: ElementSet
    hereditary: ElementSet
    creep: list[CreepGroup]
    initial_angle: np.ndarray
    initial_velocity: np.ndarray
    geometry: str = "small"  # "exact": element sets carry ElementGeometry, incidence is b at rest
    motion: str = "planar"  # "spherical": pendula in space, solved from `spherical`
    spherical: SphericalSystem | None = None
    nodes: tuple[str, ...] = ()  # massless nodes, coordinates n .. n + len(nodes) - 1
    initial_node: np.ndarray = field(default_factory=lambda: np.zeros(0))  # consistent start (m)
    # thermo elements (params stiffness, dilatation, natural_length) and the index of the
    # temperature each one sees; temperatures and loads are time functions (docs/MODEL.md §2-3)
    thermo: ElementSet = field(default_factory=lambda: _element_set(0, [], ["stiffness", "dilatation", "natural_length"]))
    thermo_temperature: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    temperatures: list[tf.TimeFunction] = field(default_factory=list)
    temperature_names: list[str] = field(default_factory=list)
    loads: list[tf.TimeFunction] = field(default_factory=list)
    load_pendulum: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def inertia(self) -> np.ndarray:
        return self.masses * self.lengths**2

    @property
    def dof(self) -> int:
        """Number of coordinates: n angles plus one displacement per massless node."""
        return self.n + len(self.nodes)

    @property
    def coordinate_inertia(self) -> np.ndarray:
        """Inertia per coordinate: m l^2 for the angles, 0 for the massless nodes."""
        return np.concatenate((self.inertia, np.zeros(len(self.nodes))))

    @property
    def initial_coordinates(self) -> np.ndarray:
        return np.concatenate((np.asarray(self.initial_angle, dtype=float), self.initial_node))

    @property
    def initial_rates(self) -> np.ndarray:
        """Initial velocities; node rates are not state (nodes have no inertia) and start at 0."""
        return np.concatenate((np.asarray(self.initial_velocity, dtype=float), np.zeros(len(self.nodes))))

    @property
    def gravity_moment(self) -> np.ndarray:
        return self.masses * self.gravity * self.lengths

    @property
    def is_linear(self) -> bool:
        """No sin gravity (or no gravity) and no cubic springs."""
        linear_gravity = self.gravity_model == "linear" or self.gravity == 0.0
        linear_geometry = self.geometry == "small"
        return linear_gravity and linear_geometry and not np.any(self.springs.params["cubic"] != 0.0)

    @property
    def has_memory(self) -> bool:
        return self.hereditary.count > 0 or bool(self.creep)

    def element_sets(self) -> list[ElementSet]:
        return [self.springs, self.dampers, self.hereditary, *[c.elements for c in self.creep]]

    # ---- time functions: temperatures of thermo elements, external moments (docs/MODEL.md §2-3) ---
    @property
    def functions(self) -> list[tf.TimeFunction]:
        """Every time function the model evaluates: temperatures first, then loads."""
        return [*self.temperatures, *self.loads]

    @property
    def has_excitation(self) -> bool:
        """Thermo elements or loads: the model needs temperatures and moments over time."""
        return self.thermo.count > 0 or len(self.loads) > 0

    @property
    def is_time_varying(self) -> bool:
        """A thermo element sees a temperature, or a load, that is not constant."""
        used = [self.temperatures[k] for k in set(self.thermo_temperature.tolist())]
        return any(not f.is_constant for f in [*used, *self.loads])

    @property
    def is_random(self) -> bool:
        return any(f.random for f in self.functions)

    def split_values(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values of :attr:`functions` (functions, ...) split into (temperatures, loads)."""
        k = len(self.temperatures)
        return values[:k], values[k:]

    def function_values(self, t: float) -> np.ndarray:
        """Values of the deterministic :attr:`functions` at time t, (functions,)."""
        return np.array([f.value(t) for f in self.functions], dtype=float).reshape(len(self.functions))

    def thermo_coefficient(self, temperatures: np.ndarray) -> np.ndarray:
        """Per-instance stiffness ``cT (1 + alphaT T_e)`` of the thermo elements (docs/MODEL.md §3)."""
        p = self.thermo.params
        t_e = temperatures[self.thermo_temperature]
        return p["stiffness"] * (1.0 + p["dilatation"] * t_e)

    def excitation_moments(self, angles: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Moments of the thermo elements, ``B^T P`` with ``P = -cT [x (1 + alphaT T) + alphaT l0 T]``,
        plus the external loads, for the values of :attr:`functions`."""
        temperatures, loads = self.split_values(values)
        out = np.zeros(self.n)
        if self.thermo.count:
            p = self.thermo.params
            t_e = temperatures[self.thermo_temperature]
            x = self.thermo.elongation(angles)
            force = -(self.thermo_coefficient(temperatures) * x + p["stiffness"] * p["dilatation"] * p["natural_length"] * t_e)
            out += self.thermo.moments(force)
        np.add.at(out, self.load_pendulum, loads)
        return self._on_coordinates(angles, out)  # node coordinates take none (docs/MODEL.md §5)

    def thermo_tangent(self, values: np.ndarray, dense: bool = False) -> sp.csr_matrix | np.ndarray:
        """``B^T diag(cT (1 + alphaT T)) B``: minus the derivative of the thermo moments."""
        temperatures, _ = self.split_values(values)
        return self.thermo.stiffness_matrix(self.thermo_coefficient(temperatures), dense)

    def reference_values(self) -> np.ndarray:
        """Mean value of every time function: the reference state of modes and linearization."""
        return np.array([f.mean for f in self.functions], dtype=float)

    def all_links(self) -> list[tuple[int | str, int | str]]:
        links: dict[tuple[int | str, int | str], None] = {}  # insertion-ordered set: O(1) membership
        for group in [*self.element_sets(), self.thermo]:
            for link in group.links:
                links.setdefault(link, None)
        # pendula and the wall by number, nodes (strings) after them
        return sorted(links, key=lambda link: tuple((isinstance(e, str), str(e).zfill(12)) for e in link))

    def bandwidth(self) -> int:
        """Half bandwidth of the step matrix: the largest |i - j| among pendulum-pendulum links (1 for
        a chain, 0 without links); with nodes, the widest column spread of an incidence row.
        Found once per model (:meth:`derived`): a run asks for it several times."""
        return self.derived("bandwidth", self._bandwidth)

    def _bandwidth(self) -> int:
        if not self.nodes:  # (every group's links as they are: the widest pair needs no sorted, merged list)
            return max((abs(i - j) for group in [*self.element_sets(), self.thermo] for i, j in group.links
                        if i != WALL and j != WALL), default=0)
        width = 0
        for group in self.element_sets():
            matrix = group.incidence.tocsr()
            for row in range(matrix.shape[0]):
                cols = matrix.indices[matrix.indptr[row] : matrix.indptr[row + 1]]
                if len(cols) > 1:
                    width = max(width, int(cols.max() - cols.min()))
        return width

    # ---- linear parts (docs/MODEL.md §3) --------------------------------------------------------
    def gravity_stiffness(self) -> np.ndarray:
        """Diagonal of the linearized gravity moment, m g l."""
        return self.gravity_moment

    def momentary_stiffness_matrix(self, dense: bool = False) -> sp.csr_matrix | np.ndarray:
        """Elastic moment matrix at t = 0+: springs c, creep c0, hereditary momentary c, plus
        linearized gravity. Its generalized eigenproblem with the inertia gives the elastic
        modes (docs/MODEL.md §3-4). ``dense``: a numpy array with the same numbers, no scipy.
        Assembled once per model and representation (the step plan and the a-priori error
        estimate of one run both need it); each call returns a copy of its own."""
        return self._assembled(("momentary_stiffness", dense), lambda: self._assemble_momentary_stiffness(dense))

    def _assemble_momentary_stiffness(self, dense: bool) -> sp.csr_matrix | np.ndarray:
        total = self.springs.stiffness_matrix(self.springs.params["stiffness"], dense)
        total = total + self.hereditary.stiffness_matrix(self.hereditary_momentary(), dense)
        for group in self.creep:
            total = total + group.elements.stiffness_matrix(group.elements.params["c0"], dense)
        if self.thermo.count:
            # thermo elements at their mean temperatures (the reference state)
            total = total + self.thermo_tangent(self.reference_values(), dense)
        gravity = self._on_coordinates(np.zeros(self.dof), self.gravity_stiffness())
        return _plus_diagonal(total, gravity, dense)

    def damping_matrix(self, dense: bool = False) -> sp.csr_matrix | np.ndarray:
        """B^T diag(c) B of the dampers (docs/MODEL.md §3); assembled once per model and
        representation (every level of a controlled run builds a stepper), a copy per call."""
        return self._assembled(("damping", dense),
                               lambda: self.dampers.stiffness_matrix(self.dampers.params["coefficient"], dense))

    def _assembled(self, key: tuple, assemble):
        """A matrix of this model assembled on first use and kept; each call returns a copy of its
        own, so a caller that changes it in place changes nothing else. The model is frozen and its
        element parameters are never changed after :func:`build_model` (``dataclasses.replace``
        makes a new model with an empty store), so a kept matrix cannot go stale."""
        return self.derived(key, assemble).copy()

    def derived(self, key: str | tuple, compute):
        """A value the numerics derive from this model alone (a float, a tuple: immutable), computed
        on first use and kept for the model's life, as :meth:`_assembled` keeps matrices. What it
        is stays with the caller; the model only holds it (physics knows nothing of numerics)."""
        store = self.__dict__.setdefault("_derived_store", {})
        if key not in store:
            store[key] = compute()
        return store[key]

    def hereditary_momentary(self) -> np.ndarray:
        h = self.hereditary.params
        return h["stiffness_long"] + h["term_stiffness"].sum(axis=1)

    # ---- nonlinear conservative moments (docs/MODEL.md §1-3) -------------------------------------
    def conservative_moments(self, angles: np.ndarray, dense: bool = False) -> np.ndarray:
        """Gravity and spring moments: ``-m g l sin(phi)`` (or ``phi``) plus ``B^T P`` with
        ``P = -c (x + cubic x^3)``; ``dense``: with the dense B (small systems, no scipy)."""
        gravity = self._on_coordinates(angles, -self._gravity_term(angles[: self.n]))
        x = self.springs.elongation(angles, dense)
        p = self.springs.params
        force = -p["stiffness"] * (x + p["cubic"] * x**3)
        return gravity + self.springs.moments(force, dense)

    def conservative_tangent(self, angles: np.ndarray, dense: bool = False) -> sp.csr_matrix | np.ndarray:
        """d(conservative moments)/d(angles), negated: the tangent stiffness (sparse, banded;
        ``dense``: a numpy array with the same numbers)."""
        if self.gravity_model == "exact":
            gravity = self.gravity_moment * np.cos(angles[: self.n])
        else:
            gravity = self.gravity_moment
        gravity = self._on_coordinates(angles, gravity)
        x = self.springs.elongation(angles, dense)
        p = self.springs.params
        tangent = p["stiffness"] * (1.0 + 3.0 * p["cubic"] * x**2)
        return _plus_diagonal(self.springs.stiffness_matrix(tangent, dense), gravity, dense)

    def potential_energy(self, angles: np.ndarray, dense: bool = False) -> float:
        """Gravity and elastic spring energy (conservative part; memory elements excluded);
        ``dense`` as in :meth:`ElementSet.elongation`."""
        phi = angles[: self.n]
        if self.gravity_model == "exact":
            gravity = np.sum(self.gravity_moment * (1.0 - np.cos(phi)))
        else:
            gravity = np.sum(0.5 * self.gravity_moment * phi**2)
        x = self.springs.elongation(angles, dense)
        p = self.springs.params
        elastic = np.sum(p["stiffness"] * (0.5 * x**2 + 0.25 * p["cubic"] * x**4))
        return float(gravity + elastic)

    def kinetic_energy(self, velocities: np.ndarray) -> float:
        return float(0.5 * np.sum(self.inertia * velocities[: self.n] ** 2))

    def _gravity_term(self, phi: np.ndarray) -> np.ndarray:
        """m g l sin(phi) (exact) or m g l phi (linear)."""
        if self.gravity_model == "exact":
            return self.gravity_moment * np.sin(phi)
        return self.gravity_moment * phi

    def _on_coordinates(self, coordinates: np.ndarray, pendulum_part: np.ndarray) -> np.ndarray:
        """A per-pendulum vector padded with zeros for the node coordinates (none without nodes)."""
        if not self.nodes:
            return pendulum_part
        return np.concatenate((pendulum_part, np.zeros(len(coordinates) - self.n)))


def _plus_diagonal(matrix, diagonal: np.ndarray, dense: bool):
    """matrix + diag(diagonal): CSR for a sparse matrix, a new array for a dense one."""
    if dense:
        out = np.array(matrix, dtype=float)
        out[np.diag_indices_from(out)] += diagonal
        return out
    import scipy.sparse as sp

    return (matrix + sp.diags(diagonal)).tocsr()


# ---- assembly ------------------------------------------------------------------------------


def default_links(n: int, ends: str) -> list[tuple[int, int]]:
    """Chain links k-(k+1) plus the wall links named by ``ends`` (docs/MODEL.md §3).

    "fixed" links pendulum 1 and pendulum n to the wall (for n = 1 the one pendulum twice),
    "fixed-free" only pendulum 1, "free-fixed" only pendulum n.
    """
    links = [(k, k + 1) for k in range(1, n)]
    if ends in ("fixed", "fixed-free"):
        links.insert(0, (WALL, 1))
    if ends in ("fixed", "free-fixed"):
        links.append((n, WALL))
    return links


@lru_cache(maxsize=64)
def _chain_links(n: int, ends: str) -> tuple[tuple[int, int], ...]:
    """:func:`default_links` as a tuple, kept for the last 64 (n, ends): every element without
    ``links`` lies on them."""
    return tuple(default_links(n, ends))


def build_model(config: Config) -> Model:
    """Assemble the model of a validated config (docs/MODEL.md §1-3)."""
    system = config.system
    n = system.pendula
    chain_links = _chain_links(n, system.ends)
    placed: dict[str, list[_Placed]] = {"spring": [], "damper": [], "hereditary": [], "thermo": []}
    temperature_names = list(config.temperature)
    thermo_temperature: list[int] = []
    creep: dict[tuple[float, str], list[_Placed]] = {}
    # the Prony terms' columns: as many as the element with most of them has, placed or not
    max_terms = max(
        (len(e.prony_terms()) for e in config.element if isinstance(e, HereditaryElement)), default=0
    )
    for index, element in enumerate(config.element):
        links = [tuple(link) for link in element.links] if element.links is not None else chain_links
        if not links:  # no instance (one pendulum, free ends; or links = []): no trace in the model
            continue
        if isinstance(element, SpringElement):
            placed["spring"].append(_Placed(index, links, element))
        elif isinstance(element, DamperElement):
            placed["damper"].append(_Placed(index, links, element))
        elif isinstance(element, HereditaryElement):
            placed["hereditary"].append(_Placed(index, links, element))
        elif isinstance(element, ThermoElement):
            placed["thermo"].append(_Placed(index, links, element))
            thermo_temperature += [temperature_names.index(element.temperature)] * len(links)
        elif isinstance(element, CreepElement):
            creep.setdefault((element.alpha, element.derivative), []).append(_Placed(index, links, element))
    nodes = tuple(node.name for node in config.node)
    setting = (n, system.ends, nodes)

    def kept(kind: str, names: list[str], with_nodes: tuple[str, ...] = nodes) -> ElementSet:
        return _kept_element_set((kind,), setting, placed[kind], lambda: _element_set(n, placed[kind], names, with_nodes))

    springs = kept("spring", ["stiffness", "cubic"])
    dampers = kept("damper", ["coefficient"])
    hereditary = _kept_element_set(("hereditary",), (*setting, max_terms), placed["hereditary"],
                                   lambda: _hereditary_set(n, placed["hereditary"], max_terms, nodes))
    groups = [
        CreepGroup(alpha, derivative, _kept_element_set(("creep", alpha, derivative), setting, items,
                                                        lambda items=items: _element_set(n, items, ["c0", "c_alpha"], nodes)))
        for (alpha, derivative), items in sorted(creep.items())
    ]
    spherical = _spherical_system(config, springs, dampers) if system.motion == "spherical" else None
    if system.geometry == "exact" and spherical is None:
        sets = [springs, dampers, hereditary, *[group.elements for group in groups]]
        exact = [_with_exact_geometry(config, elements) for elements in sets]
        springs, dampers, hereditary = exact[:3]
        groups = [CreepGroup(g.alpha, g.derivative, e) for g, e in zip(groups, exact[3:], strict=True)]
    model = Model(
        n=n,
        masses=system.masses(),
        lengths=system.lengths(),
        gravity=system.gravity,
        gravity_model=system.gravity_model,
        springs=springs,
        dampers=dampers,
        hereditary=hereditary,
        creep=groups,
        initial_angle=config.initial.angles(n),
        initial_velocity=config.initial.velocities(n),
        thermo=kept("thermo", ["stiffness", "dilatation", "natural_length"], ()),
        thermo_temperature=np.array(thermo_temperature, dtype=int),
        temperatures=[time_function(t) for t in config.temperature.values()],
        temperature_names=temperature_names,
        loads=[time_function(load) for load in config.load],
        load_pendulum=np.array([load.pendulum - 1 for load in config.load], dtype=int),
        geometry=system.geometry,
        motion=system.motion,
        spherical=spherical,
        nodes=nodes,
    )
    if nodes:
        from .network import consistent_node_start

        model = replace(model, initial_node=consistent_node_start(model))
    return model


def assembly_can_refuse(config: Config) -> bool:
    """Whether :func:`build_model` can refuse this validated config (a :class:`ModelError`;
    docs/MODEL.md §1-3, §5).

    Only the exact geometry and spherical motion evaluate the elements' attachment points (which
    may coincide at rest, or a wall link lack its anchor); massless nodes solve for their
    consistent start; time functions (temperatures, loads, thermo elements) are turned into the
    model's own. Every other validated config (pendula in the plane, small angles, elements
    placed on links that validation checked against ``system.pendula``) assembles: its model is
    arrays made from validated numbers. A sweep's validation assembles a point's model only when
    this says it can fail or a check needs the model (:func:`fpend.sweep.worker.check_points`)."""
    system = config.system
    return (system.geometry != "small" or system.motion != "planar" or bool(config.node)
            or bool(config.temperature) or bool(config.load)
            or any(isinstance(element, ThermoElement) for element in config.element))


class ModelError(ValueError):
    """A config that validates but poses no model; ``key`` is the dotted config path to blame."""

    def __init__(self, message: str, key: str) -> None:
        super().__init__(message)
        self.key = key


def _with_exact_geometry(config: Config, elements: ElementSet) -> ElementSet:
    """Attach the exact geometry (docs/MODEL.md §5) to an element set; its incidence becomes b at
    rest, the linearization the modal analysis and validate use."""
    from .geometry import element_geometry

    system = config.system
    picked = [config.element[k] for k in elements.config_index]
    rest = [e.rest_length for e in picked]
    anchors = [None if e.anchor is None else np.asarray(e.anchor, dtype=float) for e in picked]
    try:
        geometry = element_geometry(
            system.pendula, elements.links, elements.arms, system.pivot_points(), system.wall_spacing(), rest, anchors
        )
        x0, pairs, _ = geometry.evaluate(np.zeros(system.pendula))
    except (ValueError, ZeroDivisionError) as err:
        index = int(elements.config_index[0]) if elements.count else 0
        raise ModelError(f"{err} (with every pendulum at rest)", f"element.{index}") from None
    return replace(elements, coordinates=geometry.jacobian_triplets(pairs), geometry=geometry)


def _spherical_system(config: Config, springs: ElementSet, dampers: ElementSet) -> SphericalSystem:
    """Pendula in space coupled by springs and dampers along the true line (docs/MODEL.md §5)."""
    from .spherical import SphericalSystem, direction, direction_rate, spatial_springs

    system, initial = config.system, config.initial
    n = system.pendula
    pivots = system.pivot_points()

    def spatial(elements: ElementSet, strength: np.ndarray, cubic: np.ndarray):
        picked = [config.element[k] for k in elements.config_index]
        anchors = [None if e.anchor is None else np.asarray(e.anchor, dtype=float) for e in picked]
        try:
            return spatial_springs(elements.links, elements.arms, strength, cubic, pivots, system.wall_spacing(),
                                   [e.rest_length for e in picked], anchors)
        except ValueError as err:
            raise ModelError(str(err), f"element.{int(elements.config_index[0])}") from None

    spatial_spring_set = spatial(springs, springs.params["stiffness"], springs.params["cubic"])
    spatial_dampers = None
    if dampers.count:
        coefficient = dampers.params["coefficient"]
        spatial_dampers = spatial(dampers, coefficient, np.zeros_like(coefficient))
    theta, psi = initial.angles(n), initial.azimuths(n)
    return SphericalSystem(
        pivots=pivots,
        masses=system.masses(),
        lengths=system.lengths(),
        gravity=system.gravity,
        springs=spatial_spring_set,
        initial_direction=direction(theta, psi),
        initial_direction_rate=direction_rate(theta, psi, initial.velocities(n), initial.azimuth_velocities(n)),
        dampers=spatial_dampers,
    )


def time_function(spec) -> tf.TimeFunction:
    """The time function of a validated ``[temperature.NAME]`` or ``[[load]]`` table."""
    from . import timefunctions as tf

    if isinstance(spec, ConstantFunction):
        return tf.Constant(spec.value)
    if isinstance(spec, HarmonicFunction):
        return tf.MultiHarmonic(spec.mean, ((spec.amplitude, spec.frequency, spec.phase),), kind="harmonic")
    if isinstance(spec, MultiHarmonicFunction):
        return tf.MultiHarmonic(spec.mean, tuple(tuple(row) for row in spec.harmonics))
    if isinstance(spec, RandomFunction):
        if spec.process == "white":
            return tf.WhiteNoise(spec.mean, spec.intensity)
        return tf.OrnsteinUhlenbeck(spec.mean, spec.std, spec.correlation_time)
    if isinstance(spec, TableFunction):
        times, values = spec.samples()
        return tf.Table(times, values)
    raise TypeError(f"not a time function: {spec!r}")


def frozen(model: Model) -> Model:
    """The model at its reference state: every temperature constant at its mean, no loads (what
    `fpend modes` analyses; docs/MODEL.md §3)."""
    from dataclasses import replace

    from . import timefunctions as tf

    return replace(model, temperatures=[tf.Constant(f.mean) for f in model.temperatures], loads=[],
                   load_pendulum=np.zeros(0, dtype=int))


def geometry_at_rest(model: Model) -> Model:
    """Exact element geometry linearized about rest (docs/MODEL.md §5): the element sets' incidence
    already holds b at rest, so with every element unstretched at rest (no force there, hence no
    geometric stiffness) the linearization is the small-angle model with that b. A pre-stretched
    element (``rest_length`` other than its length at rest) is a ModelError: its force at rest adds
    a geometric stiffness, and rest need not be an equilibrium."""
    for elements in model.element_sets():
        if elements.geometry is None or not elements.count:
            continue
        stretch = elements.geometry.evaluate(np.zeros(model.n))[0]
        scale = max(1.0, float(np.max(np.abs(elements.geometry.rest_length))))
        stretched = np.flatnonzero(np.abs(stretch) > 1e-12 * scale)
        if stretched.size:
            raise ModelError(
                f"modes of exact geometry are taken about rest and need every element unstretched there; this one is "
                f"stretched by {stretch[stretched[0]]:.6g} m at rest (its geometric stiffness is not linearized): "
                "use simulate, or leave rest_length out",
                f"element.{int(elements.config_index[stretched[0]])}.rest_length",
            )
    return replace(model, geometry="small")


def linearized(model: Model) -> Model:
    """The model linearized about rest: sin(phi) -> phi, cubic springs -> linear (docs/MODEL.md §1-3)."""
    springs = model.springs
    params = dict(springs.params)
    params["cubic"] = np.zeros_like(params["cubic"])
    return replace(model, gravity_model="linear", springs=replace(springs, params=params))
