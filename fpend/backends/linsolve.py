"""Factor-once, solve-many linear solvers for the (banded, symmetric) step Jacobian."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp

BANDED_LIMIT = 64  # wider bands go to the sparse LU


def to_symmetric_banded(matrix: sp.spmatrix | np.ndarray, bandwidth: int) -> np.ndarray:
    """Upper symmetric banded storage (LAPACK 'U' form) of a symmetric sparse (or dense) matrix:
    entry (i, j), j >= i, at row ``bandwidth + i - j`` of column j, added onto zeros (so a dense
    matrix's zeros and a sparse one's missing entries give the same bits)."""
    n = matrix.shape[0]
    banded = np.zeros((bandwidth + 1, n))
    if isinstance(matrix, np.ndarray):
        for offset in range(min(bandwidth, n - 1) + 1):
            banded[bandwidth - offset, offset:] += np.diagonal(matrix, offset)
        return banded
    import scipy.sparse as sp

    coo = sp.triu(matrix).tocoo()
    banded[bandwidth + coo.row - coo.col, coo.col] += coo.data
    return banded


class Factorization:
    """A factorized step matrix: banded Cholesky when it applies, sparse LU otherwise."""

    def __init__(self, matrix: sp.spmatrix, bandwidth: int) -> None:
        self.n = matrix.shape[0]
        self._cholesky: np.ndarray | None = None
        self._lu = None
        import scipy.linalg as la  # here, not at import: scipy.linalg costs start-up

        if bandwidth <= BANDED_LIMIT:
            try:
                self._cholesky = la.cholesky_banded(to_symmetric_banded(matrix, bandwidth), lower=False)
                # the LAPACK routine cho_solve_banded calls, without its per-call wrapping
                (self._pbtrs,) = la.get_lapack_funcs(("pbtrs",), (self._cholesky,))
                return
            except la.LinAlgError:
                pass  # not positive definite (large angles past pi/2, big steps): use LU
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla

        self._lu = spla.splu(sp.csc_matrix(matrix))

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        if self._cholesky is not None:
            x, info = self._pbtrs(self._cholesky, np.asarray(rhs, dtype=float), lower=0)
            if info != 0:
                import scipy.linalg as la

                raise la.LinAlgError(f"banded Cholesky solve failed (info = {info})")
            return x
        return self._lu.solve(rhs)
