"""The incidence matrix ``B`` of an element set in coordinate form (docs/MODEL.md §3).

``B`` (K x n) holds one row per element instance: ``x = B q`` are the elongations and ``Q = B^T P``
the moments of the axial forces. It is kept as (row, column, value) triplets, from which the two
forms the numerics need are built on first use:

* :attr:`Incidence.sparse`, a scipy CSR matrix for the steppers and solvers of large systems;
* :attr:`Incidence.dense`, a numpy array for small systems.

Why not a CSR matrix from the start: importing ``scipy.sparse`` costs about 0.2 s (it pulls
scipy's array-API layer), more than the whole solve of a small chain. The start-up path of a
small linear model (the step-matrix propagator, the a-priori accuracy estimate) takes only dense
products and never imports scipy (docs/ARCHITECTURE.md, "Start-up").

:meth:`Incidence.gram` forms ``B^T diag(c) B`` densely with the same products and the same order
of summation as the sparse product, so both forms give the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp


@dataclass(frozen=True, eq=False)
class Incidence:
    """``B`` as triplets: entry ``(rows[e], cols[e])`` adds ``values[e]``; ``shape`` is (K, n)."""

    rows: np.ndarray
    cols: np.ndarray
    values: np.ndarray
    shape: tuple[int, int]

    @classmethod
    def from_triplets(cls, rows, cols, values, shape: tuple[int, int]) -> Incidence:
        return cls(np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp),
                   np.asarray(values, dtype=float), (int(shape[0]), int(shape[1])))

    @cached_property
    def sparse(self) -> sp.csr_matrix:
        """B as a scipy CSR matrix (imports scipy.sparse on first use)."""
        import scipy.sparse as sp

        return sp.csr_matrix((self.values, (self.rows, self.cols)), shape=self.shape)

    @cached_property
    def dense(self) -> np.ndarray:
        """B as a dense array (no scipy)."""
        out = np.zeros(self.shape)
        np.add.at(out, (self.rows, self.cols), self.values)
        return out

    def gram(self, per_instance: np.ndarray) -> np.ndarray:
        """``B^T diag(c) B`` as a dense n x n array: the moment matrix of the linear law ``P = -c x``.

        Entry (i, j) sums ``(B_ki c_k) B_kj`` over the instances k in ascending order, as the sparse
        product ``B^T @ diags(c) @ B`` does, so the two agree to the last bit.
        """
        n = self.shape[1]
        out = np.zeros((n, n))
        if not len(self.values):
            return out
        b = self.dense
        c = np.asarray(per_instance, dtype=float)
        # the distinct nonzero positions (k, p) of B, by row k; each row pairs all of its columns
        position = np.sort(self.rows * n + self.cols)
        position = position[np.concatenate(([True], position[1:] != position[:-1]))]  # np.unique would import numpy.ma
        rows, cols = position // n, position % n
        per_row = np.bincount(rows, minlength=self.shape[0])
        first_of_row = np.cumsum(per_row) - per_row
        repeat = per_row[rows]
        entry = np.repeat(np.arange(rows.size), repeat)
        offset = np.arange(repeat.sum()) - np.repeat(np.cumsum(repeat) - repeat, repeat)
        partner = first_of_row[rows[entry]] + offset
        k, i, j = rows[entry], cols[entry], cols[partner]
        np.add.at(out, (i, j), (b[k, i] * c[k]) * b[k, j])  # in ascending k for every (i, j)
        return out
