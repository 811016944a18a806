"""The model assembly as fpend did it before its assembly per element (commit 63116c4,
fpend/model.py ``_incidence``, ``_incidence_with_nodes``, ``_element_set``, ``build_model``; the
sets are built in fpend/element_sets.py now): a
Python loop per element instance. Kept verbatim (only its imports added) as the reference that
:func:`fpend.model.build_model` must reproduce bit for bit (tests/test_model_assembly.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fpend.config import (
    Config,
    CreepElement,
    DamperElement,
    HereditaryElement,
    SpringElement,
    ThermoElement,
)
from fpend.incidence import Incidence
from fpend.model import (
    DENSE_LIMIT,
    WALL,
    CreepGroup,
    ElementSet,
    Model,
    _spherical_system,
    _with_exact_geometry,
    default_links,
    time_function,
)


def _incidence(n: int, links: list, arms: np.ndarray, nodes: tuple[str, ...] = ()) -> Incidence:
    if nodes:
        return _incidence_with_nodes(n, links, arms, nodes)
    rows, cols, vals = [], [], []
    for row, ((i, j), h) in enumerate(zip(links, arms, strict=True)):
        if i == WALL or j == WALL:
            k = j if i == WALL else i
            rows.append(row), cols.append(k - 1), vals.append(h)
        else:
            rows += [row, row]
            cols += [i - 1, j - 1]
            vals += [-h, h]
    return Incidence.from_triplets(rows, cols, vals, (len(links), n))


def _incidence_with_nodes(n: int, links: list, arms: np.ndarray, nodes: tuple[str, ...]) -> Incidence:
    """x = d_j - d_i with d = h phi at a pendulum, u at a node, 0 at the wall (docs/MODEL.md §5);
    a wall link reads x = d of its other end, as a pendulum-wall link does."""
    column = {name: n + k for k, name in enumerate(nodes)}
    rows, cols, vals = [], [], []
    for row, ((i, j), h) in enumerate(zip(links, arms, strict=True)):
        if i == WALL:
            i, j = j, WALL
        for end, sign in ((i, -1.0 if j != WALL else 1.0), (j, 1.0)):
            if end == WALL:
                continue
            rows.append(row)
            if isinstance(end, str):
                cols.append(column[end]), vals.append(sign)
            else:
                cols.append(end - 1), vals.append(sign * h)
    return Incidence.from_triplets(rows, cols, vals, (len(links), n + len(nodes)))


def _element_set(
    n: int, placed: list[tuple[int, tuple, float, dict[str, float]]], names: list[str], nodes: tuple[str, ...] = ()
) -> ElementSet:
    links = [link for _, link, _, _ in placed]
    arms = np.array([arm for _, _, arm, _ in placed], dtype=float)
    params = {name: np.array([p[name] for _, _, _, p in placed], dtype=float) for name in names}
    index = np.array([i for i, _, _, _ in placed], dtype=int)
    dense = n + len(nodes) <= DENSE_LIMIT
    return ElementSet(_incidence(n, links, arms, nodes), links, arms, params, index, dense)


def build_model(config: Config) -> Model:
    """Assemble the model of a validated config (docs/MODEL.md §1-3)."""
    system = config.system
    n = system.pendula
    chain_links = default_links(n, system.ends)
    placed: dict[str, list] = {"spring": [], "damper": [], "hereditary": [], "thermo": []}
    temperature_names = list(config.temperature)
    thermo_temperature: list[int] = []
    creep: dict[tuple[float, str], list] = {}
    max_terms = max(
        (len(e.prony_terms()) for e in config.element if isinstance(e, HereditaryElement)), default=0
    )
    for index, element in enumerate(config.element):
        links = [tuple(link) for link in element.links] if element.links is not None else chain_links
        for link in links:
            if isinstance(element, SpringElement):
                params = {"stiffness": element.stiffness, "cubic": element.cubic}
                placed["spring"].append((index, link, element.arm, params))
            elif isinstance(element, DamperElement):
                placed["damper"].append((index, link, element.arm, {"coefficient": element.coefficient}))
            elif isinstance(element, HereditaryElement):
                placed["hereditary"].append((index, link, element.arm, {"stiffness_long": element.stiffness_long, "terms": element.prony_terms()}))
            elif isinstance(element, ThermoElement):
                params = {"stiffness": element.stiffness, "dilatation": element.dilatation,
                          "natural_length": element.natural_length}
                placed["thermo"].append((index, link, element.arm, params))
                thermo_temperature.append(temperature_names.index(element.temperature))
            elif isinstance(element, CreepElement):
                key = (element.alpha, element.derivative)
                creep.setdefault(key, []).append((index, link, element.arm, {"c0": element.c0, "c_alpha": element.c_alpha}))
    nodes = tuple(node.name for node in config.node)
    springs = _element_set(n, placed["spring"], ["stiffness", "cubic"], nodes)
    dampers = _element_set(n, placed["damper"], ["coefficient"], nodes)
    hereditary = _element_set(n, placed["hereditary"], ["stiffness_long"], nodes)
    term_stiffness = np.zeros((hereditary.count, max_terms))
    term_time = np.ones((hereditary.count, max_terms))
    for row, (_, _, _, p) in enumerate(placed["hereditary"]):
        for col, (stiffness, relaxation_time) in enumerate(p["terms"]):
            term_stiffness[row, col] = stiffness
            term_time[row, col] = relaxation_time
    hereditary.params["term_stiffness"] = term_stiffness
    hereditary.params["term_relaxation_time"] = term_time
    groups = [
        CreepGroup(alpha, derivative, _element_set(n, items, ["c0", "c_alpha"], nodes))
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
        thermo=_element_set(n, placed["thermo"], ["stiffness", "dilatation", "natural_length"]),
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
        from fpend.network import consistent_node_start

        model = replace(model, initial_node=consistent_node_start(model))
    return model
