"""General discrete systems with massless nodes: classification and consistent start (docs/MODEL.md §5).

Physics only. A model's coordinates are the n angles followed by one displacement u per massless
node (:mod:`fpend.model`). A node has no inertia: its equation is the balance of the forces of the
elements meeting there, algebraic for springs, first order for dampers and standard linear solids,
fractional for creep elements.

Consistent start (docs/MODEL.md §5). At t = 0+ an element without prehistory either cannot change
its elongation by a jump (a Riemann-Liouville creep element: a jump e0 would push with
``ca e0 t^-alpha / Gamma(1-alpha)``; a damper: a jump would take an impulse) and is *rigid*, or it
answers a jump with a finite *momentary* stiffness (a spring ``c (1 + 3 cubic x^2)``, a standard
linear solid its momentary ``c``, a Caputo creep element ``c0``, since Caputo differentiates
``x - x(0)``). The node displacements at t = 0+ therefore make every rigid element unstretched
and, within what that leaves free, balance the momentary forces. When the rigid elements cannot
all stay unstretched (two creep elements from pendula at different angles onto one node), the
start minimises ``sum w_e x_e^2`` over them with ``w_e`` their creep rigidity ``ca`` (damper
``b``): for creep elements of one order that is the balance of the leading ``t^-alpha`` forces.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .incidence import Incidence
from .model import Model

_RANK_TOLERANCE = 1e-12
_NEWTON_ITERATIONS = 50


def _stacked(blocks: list[Incidence], dof: int) -> np.ndarray:
    """The incidence matrices of ``blocks`` one under the other, dense (no scipy.sparse)."""
    if not blocks:
        return np.zeros((0, dof))
    return np.vstack([block.dense for block in blocks])


def _rigid_rows(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Incidence rows of the elements rigid at t = 0+ and their weights (ca, b)."""
    blocks, weights = [], []
    for group in model.creep:
        if group.derivative != "caputo":
            blocks.append(group.elements.coordinates)
            weights.append(group.elements.params["c_alpha"])
    if model.dampers.count:
        blocks.append(model.dampers.coordinates)
        weights.append(model.dampers.params["coefficient"])
    return _stacked(blocks, model.dof), np.concatenate(weights) if weights else np.zeros(0)


def _compliant_rows(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Incidence rows of the elements with a finite momentary stiffness, that stiffness and the
    cubic coefficient (springs only)."""
    blocks, stiffness, cubic = [], [], []
    if model.springs.count:
        blocks.append(model.springs.coordinates)
        stiffness.append(model.springs.params["stiffness"])
        cubic.append(model.springs.params["cubic"])
    if model.hereditary.count:
        blocks.append(model.hereditary.coordinates)
        stiffness.append(model.hereditary_momentary())
        cubic.append(np.zeros(model.hereditary.count))
    for group in model.creep:
        if group.derivative == "caputo":
            blocks.append(group.elements.coordinates)
            stiffness.append(group.elements.params["c0"])
            cubic.append(np.zeros(group.elements.count))
    if not blocks:
        return np.zeros((0, model.dof)), np.zeros(0), np.zeros(0)
    return _stacked(blocks, model.dof), np.concatenate(stiffness), np.concatenate(cubic)


def consistent_node_start(model: Model) -> np.ndarray:
    """Node displacements u(0+) (m) of the consistent start (module docstring, docs/MODEL.md §5)."""
    n, m = model.n, len(model.nodes)
    phi = np.asarray(model.initial_angle, dtype=float)
    rigid, weights = _rigid_rows(model)
    a_u = np.sqrt(weights)[:, None] * rigid[:, n:]
    r = -np.sqrt(weights) * (rigid[:, :n] @ phi)
    if a_u.size and np.any(a_u):
        # weighted least squares of the rigid elongations; its minimisers are u_p + N y
        left, sing, right_t = np.linalg.svd(a_u, full_matrices=True)
        rank = int(np.sum(sing > _RANK_TOLERANCE * max(sing.max(), 1e-300)))
        u_p = right_t[:rank].T @ ((left[:, :rank].T @ r) / sing[:rank])
        null = right_t[rank:].T
    else:
        u_p, null = np.zeros(m), np.eye(m)
    if null.shape[1] == 0:
        return u_p
    rows, stiffness, cubic = _compliant_rows(model)
    b_u, x_fixed = rows[:, n:] @ null, rows[:, :n] @ phi + rows[:, n:] @ u_p
    y = np.zeros(null.shape[1])
    for _ in range(_NEWTON_ITERATIONS):
        x = x_fixed + b_u @ y
        force = stiffness * (x + cubic * x**3)
        gradient = b_u.T @ force
        hessian = b_u.T @ ((stiffness * (1.0 + 3.0 * cubic * x**2))[:, None] * b_u)
        step = np.linalg.lstsq(hessian, gradient, rcond=None)[0]
        y = y - step
        if not np.any(cubic) or np.max(np.abs(step)) <= 1e-15 * (1.0 + np.max(np.abs(y))):
            break
    return u_p + null @ y


def creep_orders_loaded_at_start(model: Model) -> list[float]:
    """Orders alpha of the creep groups with an element at a node whose compliant elements do not
    balance at t = 0+: the rigid (creep) elements there carry a force from the start and creep
    like ``t^alpha`` (docs/MODEL.md §5); elsewhere the creep elongation starts like t^(1+alpha)."""
    if not model.nodes or not model.creep:
        return []
    rows, stiffness, cubic = _compliant_rows(model)
    x = rows @ model.initial_coordinates
    force = rows[:, model.n :].T @ (stiffness * (x + cubic * x**3))
    scale = np.max(np.abs(stiffness[:, None] * rows[:, model.n :]), initial=0.0) * max(np.max(np.abs(model.initial_coordinates)), 1e-300)
    loaded = np.abs(force) > 1e-12 * scale
    orders = []
    for group in model.creep:
        at_nodes = np.abs(group.elements.incidence[:, model.n :]).toarray() > 0
        if np.any(at_nodes[:, loaded]):
            orders.append(group.alpha)
    return orders


# ---- classification (what `fpend validate` prints) ------------------------------------------


@dataclass(frozen=True)
class NodeEquation:
    """The balance equation of one massless node: which element kinds meet there and its order."""

    name: str
    kinds: tuple[str, ...]
    order: str  # "algebraic", "1", "fractional alpha = ..."


@dataclass(frozen=True)
class Classification:
    """[H2]'s classification of a discrete system (docs/MODEL.md §5)."""

    defined: bool
    reason: str
    coordinates: int  # generalized coordinates n
    internal_coordinates: int  # massless nodes
    memory_elements: int  # K: hereditary and creep element instances
    rank: int  # rank of the K x n matrix b of the memory elements
    body_order: str
    nodes: list[NodeEquation] = field(default_factory=list)


def _kinds_at(model: Model) -> dict[str, dict[str, list[float]]]:
    """For each node: element kind -> the orders (alpha) or [] of the elements attached."""
    at: dict[str, dict[str, list[float]]] = {name: {} for name in model.nodes}
    sets = [("spring", model.springs, None), ("damper", model.dampers, None), ("hereditary", model.hereditary, None)]
    sets += [("creep", group.elements, group.alpha) for group in model.creep]
    for kind, elements, alpha in sets:
        for link in elements.links:
            for end in link:
                if isinstance(end, str):
                    at[end].setdefault(kind, [])
                    if alpha is not None:
                        at[end][kind].append(alpha)
    return at


def classify(model: Model) -> Classification:
    """Dynamically defined (no massless node, K <= n, b of full rank K) or undefined (docs/MODEL.md §5)."""
    n = model.n
    memory = [model.hereditary.coordinates] + [group.elements.coordinates for group in model.creep]
    b = _stacked([m for m in memory if m.shape[0]], model.dof)
    k = b.shape[0]
    rank = int(np.linalg.matrix_rank(b[:, :n])) if k else 0
    if model.nodes:
        defined, reason = False, f"{len(model.nodes)} massless node(s): elements meet where no mass is"
    elif k > n:
        defined, reason = False, f"more memory elements than coordinates (K = {k} > n = {n})"
    elif rank < k:
        defined, reason = False, f"the K x n matrix b has rank {rank} < K = {k}"
    else:
        defined, reason = True, f"every memory element joins bodies, K = {k} <= n = {n}, rank b = K"
    if model.hereditary.count:
        body = "order 3 in the angles once the standard-linear-solid forces are eliminated (3n initial conditions)"
    else:
        body = "order 2 in the angles"
    if model.creep:
        alphas = sorted({group.alpha for group in model.creep})
        body += ", with fractional terms D^alpha, alpha = " + ", ".join(f"{a:g}" for a in alphas)
    nodes = []
    for name, kinds in _kinds_at(model).items():
        if "creep" in kinds:
            order = "fractional, alpha = " + ", ".join(f"{a:g}" for a in sorted(set(kinds["creep"])))
        elif "damper" in kinds or "hereditary" in kinds:
            order = "order 1"
        else:
            order = "algebraic"
        nodes.append(NodeEquation(name, tuple(sorted(kinds)), order))
    coordinates = 2 * n if model.motion == "spherical" else n  # theta and psi per pendulum in space
    return Classification(defined, reason, coordinates, len(model.nodes), k, rank, body, nodes)
