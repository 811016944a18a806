"""Factor-once, solve-many linear solvers for the (banded, symmetric) step Jacobian."""

from __future__ import annotations

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

BANDED_LIMIT = 64  # wider bands go to the sparse LU


def to_symmetric_banded(matrix: sp.spmatrix, bandwidth: int) -> np.ndarray:
    """Upper symmetric banded storage (LAPACK 'U' form) of a symmetric sparse matrix."""
    n = matrix.shape[0]
    coo = sp.triu(matrix).tocoo()
    banded = np.zeros((bandwidth + 1, n))
    banded[bandwidth + coo.row - coo.col, coo.col] += coo.data
    return banded


class Factorization:
    """A factorized step matrix: banded Cholesky when it applies, sparse LU otherwise."""

    def __init__(self, matrix: sp.spmatrix, bandwidth: int) -> None:
        self.n = matrix.shape[0]
        self._cholesky: np.ndarray | None = None
        self._lu = None
        if bandwidth <= BANDED_LIMIT:
            try:
                self._cholesky = la.cholesky_banded(to_symmetric_banded(matrix, bandwidth), lower=False)
                return
            except la.LinAlgError:
                pass  # not positive definite (large angles past pi/2, big steps): use LU
        self._lu = spla.splu(sp.csc_matrix(matrix))

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        if self._cholesky is not None:
            return la.cho_solve_banded((self._cholesky, False), rhs, check_finite=False)
        return self._lu.solve(rhs)
