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

:func:`pendulum_incidence` builds B of pendulum links and lever arms (docs/MODEL.md §3: ``+h`` at
j and ``-h`` at i, ``+h`` at the pendulum of a wall link) and keeps the last few: the points of a
sweep over an element's parameter share their links and arms, and so one B and its forms.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp

WALL = 0  # the wall as a link end (docs/MODEL.md §3; fpend.model re-exports it)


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
        product ``B^T @ diags(c) @ B`` does, so the two agree to the last bit. The pairs (k, i, j)
        and their ``B_ki``, ``B_kj`` depend on B alone (:func:`_gram_terms`, kept for the B of
        the last models built: a sweep's points share it)."""
        n = self.shape[1]
        out = np.zeros((n, n))
        if not len(self.values):
            return out
        k, i, j, b_ki, b_kj = _gram_terms(np.ascontiguousarray(self.rows, dtype=np.intp).tobytes(),
                                          np.ascontiguousarray(self.cols, dtype=np.intp).tobytes(),
                                          np.ascontiguousarray(self.values, dtype=float).tobytes(),
                                          (int(self.shape[0]), int(n)))
        c = np.asarray(per_instance, dtype=float)
        np.add.at(out, (i, j), (b_ki * c[k]) * b_kj)  # in ascending k for every (i, j)
        return out


@lru_cache(maxsize=8)
def pendulum_incidence(links: tuple[tuple[int, int], ...], arms: bytes, n: int) -> Incidence:
    """B of pendulum links ``links`` with the lever arms ``arms`` (float64 bytes), kept for the
    last 8: B depends on the links and arms alone, and a sweep over a parameter of an element
    (a stiffness) leaves both alone. The models that take it share it, and its dense and CSR
    forms once made (never changed after fpend.model.build_model, docs/ARCHITECTURE.md "What is kept"); 8
    so that what they hold stays small beside a model's own arrays (a dense B of a
    1000-pendulum chain is 8 MB)."""
    rows, cols, signs = link_pattern(links)
    return Incidence(rows, cols, signs * np.frombuffer(arms)[rows], (len(links), n))


@lru_cache(maxsize=64)
def link_pattern(links: tuple[tuple[int, int], ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the entries of B lie for pendulum links ``links`` (no nodes), row by row, and the
    sign each takes of its row's arm: one entry (+) for a link to the wall, two (-, +) for a
    pendulum-pendulum link. It depends on the links alone, which every point of a sweep over a
    parameter shares, so the last 64 are kept per process; read-only arrays (the entries of every
    model with those links)."""
    rows, cols, signs = [], [], []
    for row, (i, j) in enumerate(links):
        if i == WALL or j == WALL:
            rows.append(row), cols.append((j if i == WALL else i) - 1), signs.append(1.0)
        else:
            rows += [row, row]
            cols += [i - 1, j - 1]
            signs += [-1.0, 1.0]
    pattern = (np.array(rows, dtype=np.intp), np.array(cols, dtype=np.intp), np.array(signs, dtype=float))
    for array in pattern:
        array.flags.writeable = False
    return pattern


@lru_cache(maxsize=64)
def _gram_terms(rows: bytes, cols: bytes, values: bytes, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """The terms of :meth:`Incidence.gram` of B given as its triplets' bytes: instance k, columns
    i and j of every product ``B_ki B_kj`` (by row k, each row pairing all of its columns), and
    the two entries; read-only arrays (the cache's values are shared)."""
    incidence = Incidence(np.frombuffer(rows, dtype=np.intp), np.frombuffer(cols, dtype=np.intp),
                          np.frombuffer(values, dtype=float), shape)
    n = shape[1]
    b = incidence.dense
    # the distinct nonzero positions (k, p) of B, by row k; each row pairs all of its columns
    position = np.sort(incidence.rows * n + incidence.cols)
    position = position[np.concatenate(([True], position[1:] != position[:-1]))]  # np.unique would import numpy.ma
    rows_, cols_ = position // n, position % n
    per_row = np.bincount(rows_, minlength=shape[0])
    first_of_row = np.cumsum(per_row) - per_row
    repeat = per_row[rows_]
    entry = np.repeat(np.arange(rows_.size), repeat)
    offset = np.arange(repeat.sum()) - np.repeat(np.cumsum(repeat) - repeat, repeat)
    partner = first_of_row[rows_[entry]] + offset
    k, i, j = rows_[entry], cols_[entry], cols_[partner]
    terms = (k, i, j, b[k, i], b[k, j])
    for array in terms:
        array.flags.writeable = False
    return terms
