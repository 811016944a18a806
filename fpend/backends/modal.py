"""Modal back end: the elastic (momentary-stiffness) modes of the linearized chain (MODEL.md §3-4).

The generalized symmetric eigenproblem ``K phi = omega^2 M phi`` with M = diag(m l^2) is brought to
standard form ``M^-1/2 K M^-1/2 y = omega^2 y``, which keeps K's band, and solved with LAPACK's
banded symmetric eigensolver (dense ``eigh`` when the band is wide). Shapes ``phi = M^-1/2 y`` are
returned with unit Euclidean norm, first nonzero entry positive (INTERFACE.md, `/modes`).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la

from ..model import Model
from ..result import ModeQuantity, Modes, normalize_shapes
from .linsolve import BANDED_LIMIT, to_symmetric_banded


def elastic_eigenproblem(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues omega^2 (ascending) and M-orthonormal eigenvectors (columns) of (K, M)."""
    stiffness = model.momentary_stiffness_matrix()
    scale = 1.0 / np.sqrt(model.inertia)
    standard = stiffness.multiply(np.outer(scale, scale)).tocsr()
    bandwidth = model.bandwidth()
    if model.n > 1 and bandwidth <= BANDED_LIMIT:
        values, vectors = la.eig_banded(to_symmetric_banded(standard, bandwidth), lower=False)
    else:
        values, vectors = la.eigh(standard.toarray())
    return values, scale[:, None] * vectors


def elastic_modes(model: Model) -> Modes:
    """Undamped eigenfrequencies and shapes of the elastic part (springs, creep c0, hereditary
    momentary stiffness, linearized gravity), lowest first."""
    values, vectors = elastic_eigenproblem(model)
    frequency = np.sqrt(np.clip(values, 0.0, None))
    shapes = normalize_shapes(vectors.T)
    extra = {
        "frequency_squared": ModeQuantity(values, "rad^2/s^2", "omega^2; negative means an unstable static equilibrium"),
        "frequency_hz": ModeQuantity(frequency / (2 * np.pi), "Hz", "frequency / (2 pi)"),
    }
    return Modes(frequency=frequency, shape=shapes, extra=extra)
