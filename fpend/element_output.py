"""Per-element elongation and force over time (`[output] elements`, docs/MODEL.md §2-3 and §5).

Physics only. Every element *instance* (an `[[element]]` table placed on one link) gets one
column: its elongation ``x`` (m; ``h (phi_j - phi_i)`` in the small-angle geometry, ``u - h phi``
at a massless node, ``|a_j - a_i| - rest_length`` in exact geometry and in space) and its
tension ``F = -P`` (N; positive when the element pulls its two ends together, ``F = c (x + cubic
x^3)`` for a spring, ``b x'`` for a damper). At a massless node the tensions of the elements
meeting there balance (docs/MODEL.md §5).

Columns are in the order of the config: by `[[element]]` table, then by link as placed. The
steppers hand the columns on in *set order* (springs, dampers, hereditary, creep groups, thermo;
each set in its own instance order): :attr:`ElementTable.order` maps set order to config order.
Memory-free models can be sampled after the solve from (t, q, v) (:func:`sample_memory_free`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Model

WALL = 0


def _end(end) -> str:
    return str(end) if not isinstance(end, str) else end


@dataclass(frozen=True)
class ElementTable:
    """Who each output column is: kind, link ("1-a", "2-0") and `[[element]]` table (1-based)."""

    kind: tuple[str, ...]
    link: tuple[str, ...]
    table: np.ndarray
    order: np.ndarray  # column k of the output is column order[k] of the set-order columns

    @property
    def count(self) -> int:
        return len(self.kind)


def element_sets(model: Model) -> list[tuple[str, object]]:
    """(kind, ElementSet) in set order; spherical models: springs and dampers (in space)."""
    if model.spherical is not None:
        return [("spring", model.springs), ("damper", model.dampers)]
    sets = [("spring", model.springs), ("damper", model.dampers), ("hereditary", model.hereditary)]
    sets += [("creep", group.elements) for group in model.creep]
    sets.append(("thermo", model.thermo))
    return sets


def element_table(model: Model) -> ElementTable:
    """The columns of `/trajectory/elongation` and `/trajectory/force` of ``model``."""
    kinds, links, tables = [], [], []
    for kind, elements in element_sets(model):
        for position, link in enumerate(elements.links):
            kinds.append(kind)
            links.append("-".join(_end(e) for e in link))
            tables.append(int(elements.config_index[position]) + 1 if len(elements.config_index) else 0)
    tables_arr = np.array(tables, dtype=np.int64)
    order = np.array(sorted(range(len(kinds)), key=lambda k: (tables[k], k)), dtype=np.int64)
    return ElementTable(tuple(kinds[k] for k in order), tuple(links[k] for k in order), tables_arr[order], order)


def has_sampled_forces(model: Model) -> bool:
    """Whether every element force follows from the state (t, q, v) alone: no memory elements
    (their force needs the history) and no dampers at massless nodes (node rates are not state)."""
    if model.has_memory:
        return False
    if model.nodes and model.dampers.count:
        return not np.any(model.dampers.incidence.toarray()[:, model.n :] != 0.0)
    return True


def spring_tension(model: Model, x: np.ndarray) -> np.ndarray:
    p = model.springs.params
    return p["stiffness"] * (x + p["cubic"] * x**3)


def thermo_tension(model: Model, t: float, x: np.ndarray) -> np.ndarray:
    """cT [x (1 + alphaT T) + alphaT l0 T] at the temperatures of time t (docs/MODEL.md §2.5)."""
    if not model.thermo.count:
        return np.zeros(0)
    temperatures, _ = model.split_values(model.function_values(t))
    p = model.thermo.params
    t_e = temperatures[model.thermo_temperature]
    return model.thermo_coefficient(temperatures) * x + p["stiffness"] * p["dilatation"] * p["natural_length"] * t_e


def sample_memory_free(model: Model, t: np.ndarray, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elongations and tensions (rows, K) in config order from sampled coordinates q and rates v
    of a model for which :func:`has_sampled_forces` holds (springs, dampers, thermo)."""
    table = element_table(model)
    rows = len(t)
    x_cols, f_cols = [], []
    for kind, elements in element_sets(model):
        if not elements.count:
            continue
        if model.spherical is not None:
            system = model.spherical
            spatial = system.springs if kind == "spring" else system.dampers
            x = np.array([spatial.elongation(system.pivots, row.reshape(-1, 3))[0] for row in q])
            x_cols.append(x)
            if kind == "spring":
                f_cols.append(spatial.stiffness * (x + spatial.cubic * x**3))
            else:
                rate = np.array([spatial.elongation_rate(system.pivots, a.reshape(-1, 3), b.reshape(-1, 3))[0]
                                 for a, b in zip(q, v, strict=True)])
                f_cols.append(spatial.stiffness * rate)
            continue
        if elements.geometry is not None:
            evaluated = [elements.geometry.evaluate(row[: model.n]) for row in q]
            x = np.array([e[0] for e in evaluated])
            rate = np.array([elements.geometry.jacobian(e[1], dense=True) @ row[: model.n] for e, row in zip(evaluated, v, strict=True)])
        else:
            b = elements.incidence.toarray()
            x = q[:, : b.shape[1]] @ b.T
            rate = v[:, : b.shape[1]] @ b.T
        if kind == "spring":
            force = spring_tension(model, x)
        elif kind == "damper":
            force = model.dampers.params["coefficient"] * rate
        elif kind == "thermo":
            force = np.array([thermo_tension(model, float(ti), xi) for ti, xi in zip(t, x, strict=True)])
        else:
            raise ValueError(f"{kind} elements need the stepper's history for their force")
        x_cols.append(x)
        f_cols.append(force)
    if not x_cols:
        return np.zeros((rows, 0)), np.zeros((rows, 0))
    x_all, f_all = np.hstack(x_cols), np.hstack(f_cols)
    return x_all[:, table.order], f_all[:, table.order]


def backward_rate(times: list[float], values: list[np.ndarray]) -> np.ndarray:
    """d/dt at the last of up to three (time, value) samples: the second-order backward
    difference on a non-uniform grid (first order with two samples)."""
    if len(values) < 2:
        return np.zeros_like(values[-1])
    if len(values) == 2:
        return (values[1] - values[0]) / (times[1] - times[0])
    h1, h2 = times[1] - times[0], times[2] - times[1]
    y0, y1, y2 = values
    return y2 * (2 * h2 + h1) / (h2 * (h1 + h2)) - y1 * (h1 + h2) / (h1 * h2) + y0 * h2 / (h1 * (h1 + h2))
