"""The previous forms of functions a sweep's worker runs for every point, kept as oracles for
tests/test_sweep_worker_setup.py: the current forms must give the same numbers to the bit."""

from __future__ import annotations

import numpy as np

from fpend.backends.accuracy import SMALL_EIGENPROBLEM
from fpend.config import HereditaryElement
from fpend.model import default_links
from fpend.provenance import ELEMENT_UNITS, _fields_of
from fpend.result import SystemTable


def old_estimate_eigenproblem(model, inertia=None):
    """fpend.backends.accuracy._estimate_eigenproblem as of f494b7a, without its cache."""
    if model.nodes or model.n > SMALL_EIGENPROBLEM:
        from fpend.backends.modal import elastic_eigenproblem

        return elastic_eigenproblem(model)
    if inertia is None:
        inertia = np.asarray(model.inertia, dtype=float)
    stiffness = model.momentary_stiffness_matrix(dense=True)
    scale = 1.0 / np.sqrt(inertia)
    standard = stiffness * np.outer(scale, scale)
    values, vectors = np.linalg.eigh(0.5 * (standard + standard.T))
    return values, scale[:, None] * vectors


def old_a_priori_error(model, dt, t_end):
    """fpend.backends.accuracy.a_priori_error as of f494b7a."""
    m = np.asarray(model.inertia, dtype=float)
    values, vectors = old_estimate_eigenproblem(model, m)
    omega = np.sqrt(np.abs(values))
    q0 = np.asarray(model.initial_angle, dtype=float)
    v0 = np.asarray(model.initial_velocity, dtype=float)
    norms = np.sqrt(np.einsum("ik,i,ik->k", vectors, m, vectors))
    shapes = vectors / np.where(norms > 0, norms, 1.0)
    a = shapes.T @ (m * q0)
    b = shapes.T @ (m * v0)
    amplitude_modes = np.sqrt(a**2 + (b / np.where(omega > 0, omega, 1.0)) ** 2)
    shape_max = np.abs(shapes).max(axis=0)
    phase = omega**3 * dt**2 * t_end / 12.0
    error = float((amplitude_modes * shape_max * np.minimum(phase, 2.0)).sum())
    amplitude = float(max(np.abs(q0).max() if q0.size else 0.0, (amplitude_modes * shape_max).sum()))
    omega_max = float(omega.max()) if omega.size else 0.0
    return {"error": error, "amplitude": amplitude, "omega_max": omega_max,
            "resolution": float(omega_max * dt) if omega.size else 0.0}


def old_system_table(config):
    """fpend.provenance.system_table as of f494b7a."""
    system = config.system
    n = system.pendula
    elements = config.element
    fields = [_fields_of(type(e)) for e in elements]
    columns = dict.fromkeys(name for _, names in fields for name in names)
    numeric = {}
    labels = {}
    for name in columns:
        values = [getattr(e, name, None) if name in keys else None for e, (keys, _) in zip(elements, fields)]
        if all(v is None or isinstance(v, str) for v in values) and any(isinstance(v, str) for v in values):
            labels[name] = [v if isinstance(v, str) else "" for v in values]
        else:
            numeric[name] = (np.array([np.nan if v is None else float(v) for v in values], dtype=float),
                             ELEMENT_UNITS.get(name, "1"))
    links = []
    link_element = []
    term_element = []
    terms = []
    chain = default_links(n, system.ends)
    node_code = {node.name: -(k + 1) for k, node in enumerate(config.node)}
    for index, element in enumerate(elements):
        if element.links is None:
            links.extend(chain)
        else:
            links.extend(tuple(node_code[e] if isinstance(e, str) else int(e) for e in pair) for pair in element.links)
        link_element.extend([index] * (len(links) - len(link_element)))
        if isinstance(element, HereditaryElement):
            for stiffness, relaxation_time in element.prony_terms():
                term_element.append(index)
                terms.append((stiffness, relaxation_time))
    return SystemTable(
        mass=system.masses(), length=system.lengths(), initial_angle=config.initial.angles(n),
        initial_velocity=config.initial.velocities(n), gravity=float(system.gravity),
        gravity_model=system.gravity_model, ends=system.ends, element_kind=[e.kind for e in elements],
        element_arm=np.array([e.arm for e in elements], dtype=float), element_parameters=numeric,
        element_labels=labels, link_ends=np.array(links, dtype=np.int64).reshape(-1, 2),
        link_element=np.array(link_element, dtype=np.int64), term_element=np.array(term_element, dtype=np.int64),
        term_stiffness=np.array([t[0] for t in terms], dtype=float),
        term_relaxation_time=np.array([t[1] for t in terms], dtype=float),
    )
