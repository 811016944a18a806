"""The incidence matrix B of x = h (phi_j - phi_i) (docs/MODEL.md §3), built row by row as CSR:
the same matrix, entry for entry and in the same canonical form, as a COO assembly of the links,
for chains and for links given out of order, twice, to the wall on either side or with a zero arm."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from fpend.model import WALL, _incidence, default_links


def _coo_reference(n: int, links: list, arms: np.ndarray) -> sp.csr_matrix:
    rows, cols, vals = [], [], []
    for row, ((i, j), h) in enumerate(zip(links, arms)):
        if i == WALL or j == WALL:
            rows.append(row), cols.append((j if i == WALL else i) - 1), vals.append(h)
        else:
            rows += [row, row]
            cols += [i - 1, j - 1]
            vals += [-h, h]
    return sp.csr_matrix((vals, (rows, cols)), shape=(len(links), n))


CASES = {
    "fixed chain": (20, default_links(20, "fixed"), np.full(21, 0.5)),
    "fixed-free chain": (5, default_links(5, "fixed-free"), np.array([0.1, 0.2, 0.0, 0.4, 0.5])),
    "one pendulum between walls": (1, default_links(1, "fixed"), np.array([0.3, 0.7])),
    "no links": (3, [], np.zeros(0)),
    "out of order, doubled, self, walls": (4, [(3, 1), (1, 3), (2, 2), (WALL, 4), (4, WALL), (2, 4)],
                                           np.array([0.5, 0.25, 1.0, 0.0, 2.0, -0.5])),
}


@pytest.mark.parametrize("case", list(CASES))
def test_incidence_is_the_coo_assembly_entry_for_entry(case):
    n, links, arms = CASES[case]
    mine, reference = _incidence(n, links, arms), _coo_reference(n, links, arms)
    assert mine.shape == reference.shape == (len(links), n)
    for name in ("indptr", "indices", "data"):
        a, b = getattr(mine, name), getattr(reference, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name
    assert mine.has_canonical_format and mine.has_sorted_indices


def test_incidence_reads_the_elongations_of_the_model():
    """x = h (phi_j - phi_i) for a link i-j, h phi_k for a link to the wall (either end)."""
    phi = np.array([0.1, -0.2, 0.4])
    links = [(1, 2), (3, 1), (WALL, 2), (3, WALL)]
    arms = np.array([0.5, 2.0, 1.5, 0.25])
    x = _incidence(3, links, arms) @ phi
    expected = [0.5 * (-0.2 - 0.1), 2.0 * (0.1 - 0.4), 1.5 * -0.2, 0.25 * 0.4]
    assert np.allclose(x, expected, rtol=0, atol=1e-15)
