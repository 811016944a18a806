"""Provenance a user can use: the config as resolved (every default filled in) and the system
table (pendula and elements, docs/MODEL.md §1-3) that :mod:`fpend.hdf5` writes to ``/system``.

Both are derived from the validated :class:`fpend.config.Config` only, never from a solve, so a
file's ``config_resolved`` text loaded by fpend gives back the same model and the same run.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .config import Config, HereditaryElement
from .config.loading import plain_toml
from .config.tablewise import dump_config
from .model import default_links
from .result import SystemTable

# SI units of every numeric element key of the config (docs/MODEL.md §2); P in N, x in m
ELEMENT_UNITS: dict[str, str] = {
    "arm": "m",
    "stiffness": "N/m",
    "cubic": "1/m^2",
    "coefficient": "N s/m",
    "c0": "N/m",
    "c_alpha": "N s^alpha/m",
    "alpha": "1",
    "stiffness_long": "N/m",
    "relaxation_time": "s",
    "dilatation": "1/K",
    "natural_length": "m",
    "rest_length": "m",
    "anchor": "m",  # a point [x, y, z]: not a column of /system
}
# keys that are not a per-element scalar: written as their own tables (links, Prony terms)
_NOT_COLUMNS = ("kind", "arm", "links", "terms", "anchor")


def resolved_config(config: Config) -> dict[str, Any]:
    """The validated config as a plain dict with every default filled in.

    Derived defaults are written as the values they resolve to (``solve.output_dt``, zero initial
    angles and velocities); optional keys whose absence is itself the meaning stay absent
    (``links``: every chain link and the walls of ``ends``; ``surface.mode``: the first creeping mode).
    """
    data = dump_config(config)  # None kept until the end: derived values keep their place
    n = config.system.pendula
    data["solve"]["output_dt"] = config.solve.output_step
    data["initial"]["angle"] = [float(a) for a in config.initial.angles(n)]
    data["initial"]["velocity"] = [float(v) for v in config.initial.velocities(n)]
    data["element"] = [{"kind": e.pop("kind"), **e} for e in data.get("element", [])]
    data = plain_toml(data)
    return {k: v for k, v in data.items() if v != {}}  # an empty [output] says nothing


def resolved_text(config: Config) -> str:
    """:func:`resolved_config` as TOML text, loadable by fpend (root attribute ``config_resolved``)."""
    import tomli_w

    return tomli_w.dumps(resolved_config(config))


_ELEMENT_FIELDS: dict[type, tuple[frozenset[str], tuple[str, ...]]] = {}  # element class -> its fields


def _fields_of(kind: type) -> tuple[frozenset[str], tuple[str, ...]]:
    """An element class's field names, and of them those that are ``/system`` columns, in
    declaration order (a fixed property of the class, looked up once per class and process)."""
    fields = _ELEMENT_FIELDS.get(kind)
    if fields is None:
        names = tuple(kind.model_fields)
        fields = _ELEMENT_FIELDS[kind] = (frozenset(names), tuple(k for k in names if k not in _NOT_COLUMNS))
    return fields


def system_table(config: Config) -> SystemTable:
    """Pendula, elements, their links and Prony terms as flat arrays (NaN / "" where a key does not apply)."""
    system = config.system
    n = system.pendula
    elements = config.element
    fields = [_fields_of(type(e)) for e in elements]
    columns = dict.fromkeys(name for _, names in fields for name in names)  # in order of first use
    numeric: dict[str, tuple[np.ndarray, str]] = {}
    labels: dict[str, list[str]] = {}
    for name in columns:
        values = [getattr(e, name, None) if name in keys else None for e, (keys, _) in zip(elements, fields)]
        if all(v is None or isinstance(v, str) for v in values) and any(isinstance(v, str) for v in values):
            labels[name] = [v if isinstance(v, str) else "" for v in values]
        else:
            numeric[name] = (
                np.array([np.nan if v is None else float(v) for v in values], dtype=float),
                ELEMENT_UNITS.get(name, "1"),
            )
    link_ends, link_element = _link_arrays(config)
    term_element: list[int] = []
    terms: list[tuple[float, float]] = []
    for index, element in enumerate(elements):
        if isinstance(element, HereditaryElement):
            for stiffness, relaxation_time in element.prony_terms():
                term_element.append(index)
                terms.append((stiffness, relaxation_time))
    return SystemTable(
        mass=system.masses(),
        length=system.lengths(),
        initial_angle=config.initial.angles(n),
        initial_velocity=config.initial.velocities(n),
        gravity=float(system.gravity),
        gravity_model=system.gravity_model,
        ends=system.ends,
        element_kind=[e.kind for e in elements],
        element_arm=np.array([e.arm for e in elements], dtype=float),
        element_parameters=numeric,
        element_labels=labels,
        link_ends=link_ends,
        link_element=link_element,
        term_element=np.array(term_element, dtype=np.int64),
        term_stiffness=np.array([t[0] for t in terms], dtype=float),
        term_relaxation_time=np.array([t[1] for t in terms], dtype=float),
    )


def _link_arrays(config: Config) -> tuple[np.ndarray, np.ndarray]:
    """``/system``'s link instances: the two ends of each (n_links, 2) and the element each
    belongs to, in the order of the elements and of each one's links (the chain's links for an
    element without ``links``; a massless node, docs/MODEL.md §5, written as -k for the k-th
    ``[[node]]``). A pure function of the pendula, the ends, the node names and each element's
    links: the last one made is kept (:data:`_last_links`, one entry) and each call gets copies
    of its own, as a sweep's points usually share their links (docs/ARCHITECTURE.md, "What is kept")."""
    system = config.system
    key = (system.pendula, system.ends, tuple(node.name for node in config.node),
           tuple(None if e.links is None else tuple(tuple(pair) for pair in e.links) for e in config.element))
    entry = _last_links[0]  # (key, arrays): read and replaced as one object (a thread sees a whole entry)
    if entry is None or entry[0] != key:
        links: list[tuple[int, int]] = []
        link_element: list[int] = []
        chain = default_links(system.pendula, system.ends)
        node_code = {node.name: -(k + 1) for k, node in enumerate(config.node)}
        for index, element in enumerate(config.element):
            if element.links is None:  # the chain's links: pairs of ints already
                links.extend(chain)
            else:
                links.extend(tuple(node_code[e] if isinstance(e, str) else int(e) for e in pair) for pair in element.links)
            link_element.extend([index] * (len(links) - len(link_element)))
        entry = (key, (np.array(links, dtype=np.int64).reshape(-1, 2), np.array(link_element, dtype=np.int64)))
        _last_links[0] = entry
    ends, owners = entry[1]
    return ends.copy(), owners.copy()


# the link arrays of the last system table, with what they were made from (_link_arrays)
_last_links: list = [None]
