"""Decoupling homogeneous chains by the path Laplacian: the series plan and its refusals.

Part of :mod:`fpend.backends.series`; the method is described in the package docstring.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...model import Model
from .common import RIEMANN_LIOUVILLE, SeriesRefusal, _refuse


@dataclass
class SeriesPlan:
    """A homogeneous linear creep chain decoupled into independent one-degree oscillators.

    Mode s (column s of ``shapes``, unit norm) obeys ``xi'' + b_s xi + a_s D^alpha xi = 0`` with
    ``b_s = w0t^2 + u_s k_el`` and ``a_s = u_s k_creep`` (``k = sum c h^2 / (m l^2)`` over the link's
    elements, ``u_s`` the eigenvalues of the path Laplacian L; for one pendulum ``u = 1`` with wall
    links and 0 without). ``q = shapes @ xi``; a mode with ``a_s = 0`` is harmonic.
    """

    n: int
    alpha: float | None
    derivative: str
    shapes: np.ndarray  # (n, n), columns
    eigenvalues: np.ndarray  # u_s
    a: np.ndarray
    b: np.ndarray
    xi0: np.ndarray
    xiv: np.ndarray
    w0t2: float
    k_elastic: float
    k_creep: float
    notes: list[str] = field(default_factory=list)

    @property
    def n_modes(self) -> int:
        return self.n

    def is_creeping(self) -> np.ndarray:
        return self.a > 0.0


def path_laplacian(n: int) -> np.ndarray:
    """The path-graph Laplacian (docs/MODEL.md §3)."""
    lap = np.zeros((n, n))
    for k in range(n - 1):
        lap[k, k] += 1.0
        lap[k + 1, k + 1] += 1.0
        lap[k, k + 1] -= 1.0
        lap[k + 1, k] -= 1.0
    return lap


def laplacian_modes(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues 4 sin^2(s pi/(2n)) and unit eigenvectors cos(s pi (k - 1/2)/n) (columns)."""
    s = np.arange(n)
    values = 4.0 * np.sin(s * np.pi / (2 * n)) ** 2
    k = np.arange(1, n + 1)[:, None]
    vectors = np.cos(s[None, :] * np.pi * (k - 0.5) / n)
    vectors /= np.linalg.norm(vectors, axis=0, keepdims=True)
    return values, vectors


def _multiple_of(matrix: np.ndarray, pattern: np.ndarray) -> float | None:
    """kappa with matrix = kappa * pattern (relative 1e-10), else None."""
    scale = float(np.max(np.abs(matrix))) if matrix.size else 0.0
    if scale == 0.0:
        return 0.0
    kappa = float(np.sum(matrix * pattern) / np.sum(pattern * pattern))
    if np.max(np.abs(matrix - kappa * pattern)) <= 1e-10 * scale:
        return kappa
    return None


def decompose(model: Model) -> SeriesPlan:
    """Decouple a homogeneous linear creep chain into modes, or raise :class:`SeriesRefusal`.

    Poses: linear gravity and springs, equal inertia ``m l^2`` and gravity moment ``m g l``,
    springs and at most one creep group (one alpha, one definition), no dampers and no
    hereditary elements; for n >= 2 every element matrix must be a multiple of the path
    Laplacian (free ends, the same element, arm and parameters on every link k-(k+1)); one
    pendulum may have any wall links.
    """
    n = model.n
    if getattr(model, "nodes", ()):
        raise _refuse("massless nodes put elements in series, which the chain series does not pose", "timestep")
    if not model.is_linear:
        raise _refuse('the model is nonlinear (gravity_model = "exact" or cubic springs) and the series solves linear chains only', "timestep")
    if model.dampers.count:
        raise _refuse("dampers are not part of the creep series (docs/MODEL.md §4 poses springs and creep only)", "modal")
    if model.hereditary.count:
        raise _refuse("hereditary elements are not part of the creep series (docs/MODEL.md §4 poses springs and creep only)", "modal")
    if len(model.creep) > 1:
        kinds = ", ".join(f"alpha = {g.alpha:g} ({g.derivative})" for g in model.creep)
        raise _refuse(f"the series takes one creep order and definition, the model has several: {kinds}", "modal")
    inertia = model.inertia
    gmom = model.gravity_moment
    if not (np.allclose(inertia, inertia[0], rtol=1e-12, atol=0) and np.allclose(gmom, gmom[0], rtol=1e-12, atol=1e-300)):
        raise _refuse("the chain is inhomogeneous (masses or lengths differ), so the modes of L do not decouple it", "modal")
    m_l2 = float(inertia[0])
    w0t2 = float(gmom[0]) / m_l2
    k_spring = model.springs.stiffness_matrix(model.springs.params["stiffness"], dense=True) / m_l2
    group = model.creep[0] if model.creep else None
    if group is not None:
        k_c0 = group.elements.stiffness_matrix(group.elements.params["c0"], dense=True) / m_l2
        k_ca = group.elements.stiffness_matrix(group.elements.params["c_alpha"], dense=True) / m_l2
    else:
        k_c0 = np.zeros((n, n))
        k_ca = np.zeros((n, n))
    k_el_matrix = k_spring + k_c0
    if n == 1:
        k_el, k_cr = float(k_el_matrix[0, 0]), float(k_ca[0, 0])
        values = np.array([1.0 if (k_el > 0 or k_cr > 0) else 0.0])
        vectors = np.ones((1, 1))
        if values[0] == 0.0:
            k_el = k_cr = 0.0
        b_s = np.array([w0t2 + float(k_el_matrix[0, 0])])
        a_s = np.array([float(k_ca[0, 0])])
    else:
        lap = path_laplacian(n)
        k_el = _multiple_of(k_el_matrix, lap)
        k_cr = _multiple_of(k_ca, lap)
        if k_el is None or k_cr is None:
            raise _refuse(
                "the links are not those of a homogeneous free chain (arms or parameters differ from link to link, "
                "a wall link, or a link other than k-(k+1)), so the modes of L do not decouple it",
                "modal",
            )
        values, vectors = laplacian_modes(n)
        values[0] = 0.0
        b_s = w0t2 + values * k_el
        a_s = values * k_cr
        a_s[np.abs(a_s) <= 1e-14 * max(float(np.max(np.abs(a_s))), 1e-300)] = 0.0
    xi0 = vectors.T @ model.initial_angle
    xiv = vectors.T @ model.initial_velocity
    return SeriesPlan(
        n=n,
        alpha=None if group is None else float(group.alpha),
        derivative=RIEMANN_LIOUVILLE if group is None else group.derivative,
        shapes=vectors,
        eigenvalues=values,
        a=a_s,
        b=b_s,
        xi0=xi0,
        xiv=xiv,
        w0t2=w0t2,
        k_elastic=float(k_el),
        k_creep=float(k_cr),
    )


def refusal(model: Model) -> str | None:
    """Why the series cannot pose ``model`` (None when it can); the cost is judged by :func:`solve`."""
    if model.has_excitation:
        return ("series back end: thermo elements and loads are not part of the creep series (docs/MODEL.md §4); "
                "use backend = \"timestep\" (or \"modal\" for constant temperatures)")
    try:
        decompose(model)
    except SeriesRefusal as err:
        return str(err)
    return None


