"""Modal back end: the elastic (momentary-stiffness) modes of the linearized chain (docs/MODEL.md §3-4).

The generalized symmetric eigenproblem ``K phi = omega^2 M phi`` with M = diag(m l^2) is brought to
standard form ``M^-1/2 K M^-1/2 y = omega^2 y``, which keeps K's band, and solved with LAPACK's
banded symmetric eigensolver (dense ``eigh`` when the band is wide). Shapes ``phi = M^-1/2 y`` are
returned with unit Euclidean norm, first nonzero entry positive (README.md, "Output layout", `/modes`).
"""

from __future__ import annotations

import numpy as np

from ..model import Model
from ..result import ModeQuantity, Modes, normalize_shapes
from .linsolve import BANDED_LIMIT, to_symmetric_banded


def elastic_eigenproblem(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues omega^2 (ascending) and M-orthonormal eigenvectors (columns) of (K, M)."""
    import scipy.linalg as la  # here, not at import: scipy costs start-up (`fpend validate` needs none)

    if model.nodes:
        return _condensed_eigenproblem(model)
    stiffness = model.momentary_stiffness_matrix()
    scale = 1.0 / np.sqrt(model.inertia)
    standard = stiffness.multiply(np.outer(scale, scale)).tocsr()
    bandwidth = model.bandwidth()
    if model.n > 1 and bandwidth <= BANDED_LIMIT:
        values, vectors = la.eig_banded(to_symmetric_banded(standard, bandwidth), lower=False)
    else:
        values, vectors = la.eigh(standard.toarray())
    return values, scale[:, None] * vectors


def _condensed_eigenproblem(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Massless nodes (docs/MODEL.md §5) condensed out with the elements as they act at t = 0+,
    as in the consistent start (:func:`fpend.network.consistent_node_start`): Riemann-Liouville
    creep elements and dampers that touch a node are rigid (they tie the node to what they hang
    on), springs, hereditary elements (momentary c) and Caputo creep elements (c0) are compliant.
    The angles then see the stiffness of the compliant elements with the nodes at their balance.
    (Creep elements between two pendula keep c0, the chain's convention of docs/MODEL.md §3.)
    Where the rigid elements cannot all stay unstretched, the nodes take the weighted
    least-squares positions of the start."""
    import scipy.linalg as la

    from ..network import _compliant_rows, _rigid_rows

    n, dof = model.n, model.dof
    rigid, weights = _rigid_rows(model)
    at_node = np.any(rigid[:, n:] != 0.0, axis=1) if rigid.size else np.zeros(0, dtype=bool)
    tied, tied_weights = rigid[at_node], weights[at_node]
    rows, compliant, _ = _compliant_rows(model)
    matrix = rows.T @ (compliant[:, None] * rows) if rows.size else np.zeros((dof, dof))
    for group in model.creep:  # RL creep between pendula: c0, as without nodes
        if group.derivative != "caputo":
            incidence = group.elements.incidence.toarray()
            free = ~np.any(incidence[:, n:] != 0.0, axis=1)
            matrix = matrix + incidence[free].T @ (group.elements.params["c0"][free, None] * incidence[free])
    matrix[:n, :n] += np.diag(model.gravity_stiffness())
    # u = tie x + null y: the rigid elements at nodes unstretched (weighted least squares)
    if tied.size:
        root = np.sqrt(tied_weights)[:, None]
        pinv = np.linalg.pinv(root * tied[:, n:], rcond=1e-12)
        tie = -pinv @ (root * tied[:, :n])
        _, sing, right_t = np.linalg.svd(root * tied[:, n:])
        rank = int(np.sum(sing > 1e-12 * max(float(sing.max()), 1e-300)))
        null = right_t[rank:].T
    else:
        tie, null = np.zeros((dof - n, n)), np.eye(dof - n)
    transform = np.zeros((dof, n + null.shape[1]))
    transform[:n, :n] = np.eye(n)
    transform[n:, :n] = tie
    transform[n:, n:] = null
    reduced = transform.T @ matrix @ transform
    k_xx, k_xy, k_yy = reduced[:n, :n], reduced[:n, n:], reduced[n:, n:]
    condensed = k_xx - k_xy @ np.linalg.pinv(k_yy) @ k_xy.T if k_yy.size else k_xx
    scale = 1.0 / np.sqrt(model.inertia)
    values, vectors = la.eigh(0.5 * (condensed + condensed.T) * np.outer(scale, scale))
    return values, scale[:, None] * vectors


def elastic_eigenvalues(model: Model) -> np.ndarray:
    """omega^2 of :func:`elastic_eigenproblem` (ascending), for a description: numpy's dense
    symmetric eigensolver for small models without nodes (no scipy to import; the values agree to
    round-off), else :func:`elastic_eigenproblem`."""
    if model.nodes or model.n > SMALL_DENSE:
        return elastic_eigenproblem(model)[0]
    return np.linalg.eigvalsh(_dense_standard(model)[0])


SMALL_DENSE = 64  # pendula: elastic_eigenvalues and elastic_modes take numpy's dense solver up to here
DISTINCT_GAP = 1e-6  # relative gap between eigenvalues above which numpy's eigenvectors are used


def _dense_standard(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """(M^-1/2 K M^-1/2 symmetrized, M^-1/2 as a vector), dense, for small models without nodes."""
    scale = 1.0 / np.sqrt(model.inertia)
    standard = model.momentary_stiffness_matrix(dense=True) * np.outer(scale, scale)
    return 0.5 * (standard + standard.T), scale


def _small_eigenproblem(model: Model) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`elastic_eigenproblem` by numpy's dense symmetric solver (LAPACK's syevd) for small
    models without nodes whose eigenvalues are distinct (relative gaps above DISTINCT_GAP): the
    eigenvectors are then unique up to sign, which :func:`fpend.result.normalize_shapes` fixes, and
    agree with the banded solver's to round-off. None otherwise (the banded route decides)."""
    if model.nodes or not 1 < model.n <= SMALL_DENSE:
        return None
    standard, scale = _dense_standard(model)
    values, vectors = np.linalg.eigh(standard)
    spread = max(float(np.max(np.abs(values))), 1e-300)
    if np.min(np.diff(values)) <= DISTINCT_GAP * spread:
        return None
    return values, scale[:, None] * vectors


def elastic_modes(model: Model) -> Modes:
    """Undamped eigenfrequencies and shapes of the elastic part (springs, creep c0, hereditary
    momentary stiffness, linearized gravity), lowest first. Small models with distinct frequencies
    take numpy's solver (:func:`_small_eigenproblem`: no scipy to import), the others
    :func:`elastic_eigenproblem`."""
    values, vectors = _small_eigenproblem(model) or elastic_eigenproblem(model)
    frequency = np.sqrt(np.clip(values, 0.0, None))
    shapes = normalize_shapes(vectors.T)
    extra = {
        "frequency_squared": ModeQuantity(values, "rad^2/s^2", "omega^2; negative means an unstable static equilibrium"),
        "frequency_hz": ModeQuantity(frequency / (2 * np.pi), "Hz", "frequency / (2 pi)"),
    }
    return Modes(frequency=frequency, shape=shapes, extra=extra)


def is_dissipative(model: Model) -> bool:
    """Dampers, creep or hereditary elements: the modes have damped frequencies and decay rates."""
    return model.dampers.count > 0 or model.hereditary.count > 0 or bool(model.creep)


def dissipative_modes(model: Model, tolerance: float = 1e-10) -> tuple[Modes, np.ndarray]:
    """Elastic modes plus, per mode, the principal-sheet root p = -sigma + i omega_d of the
    linearized model (damped frequency, decay rate, damping ratio, logarithmic decrement) and the
    size of its creeping (branch-cut) part at t = 0+ for the configured start; and the real
    relaxation rates (hereditary relaxation roots, overdamped motions).

    Roots are tracked from the elastic eigenvalues (:mod:`.laplace`); each oscillating root is
    assigned to the elastic mode its eigenvector overlaps most (in the inertia inner product). A
    mode with no oscillating root (overdamped) gets NaN.
    """
    from ..model import linearized
    from . import laplace

    modes = elastic_modes(model)
    linear = linearized(model)
    spectrum = laplace.principal_roots(laplace.linear_system(linear), tolerance)
    inertia = model.inertia
    shapes = modes.shape  # rows: modes
    n_modes = shapes.shape[0]
    columns = {name: np.full(n_modes, np.nan) for name in ("damped_frequency", "decay_rate", "damping_ratio", "log_decrement")}
    overlaps = []
    for index, root in enumerate(spectrum.oscillating):
        u = np.asarray(root.shape[: model.n, 0], dtype=complex)  # angles (node displacements follow)
        u = np.real(u * np.exp(-1j * np.angle(u[np.argmax(np.abs(u))])))  # rotate to (nearly) real
        weights = np.abs(shapes @ (inertia * u)) / (np.sqrt(np.sum(inertia * shapes**2, axis=1)) * np.sqrt(np.sum(inertia * u**2)))
        for s in range(n_modes):
            overlaps.append((weights[s], index, s))
    taken_roots: set[int] = set()
    taken_modes: set[int] = set()
    roots = spectrum.oscillating
    for _, index, s in sorted(overlaps, reverse=True):
        if index in taken_roots or s in taken_modes:
            continue
        root = roots[index]
        columns["damped_frequency"][s] = root.damped_frequency
        columns["decay_rate"][s] = root.decay_rate + 0.0  # no negative zero
        columns["damping_ratio"][s] = root.damping_ratio
        columns["log_decrement"][s] = root.log_decrement
        taken_roots.add(index)
        taken_modes.add(s)
    creep = np.asarray(spectrum.creep_at_0, dtype=float).reshape(-1)[: model.n]
    creep_modal = (shapes @ (inertia * creep)) / np.sum(inertia * shapes**2, axis=1)
    described = {
        "damped_frequency": ("rad/s", "Im p of the principal-sheet root p = -sigma + i omega_d (NaN: overdamped)"),
        "decay_rate": ("1/s", "sigma = -Re p"),
        "damping_ratio": ("1", "sigma / |p|"),
        "log_decrement": ("1", "2 pi sigma / omega_d"),
    }
    for name, (units, text) in described.items():
        modes.extra[name] = ModeQuantity(columns[name], units, text)
    modes.extra["creep_part"] = ModeQuantity(
        creep_modal, "rad", "modal coordinate of the creeping (branch-cut) part of q at t = 0+ for the configured start"
    )
    relaxation = np.array(sorted(-r.p.real for r in spectrum.relaxation), dtype=float)
    return modes, relaxation
