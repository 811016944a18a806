"""The incidence matrix in coordinate form (fpend/incidence.py): the dense route that keeps
scipy.sparse off the start-up path gives the numbers of the sparse one, to the last bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from fpend import api
from fpend.incidence import Incidence

REPO = Path(__file__).resolve().parents[1]
CONFIGS = ["three_pendula", "damped_chain_walls", "hereditary_chain", "creep_double_pendulum", "nonlinear_chain",
           "network_fig1_defined", "network_fig2_nodes", "network_fig3_crowded", "thermo_main_resonance",
           "large_swing_chain", "chain_100"]

# pendulum 2 on four links (three terms in its diagonal entry), a wall link, a repeated entry
MANY_LINKS = Incidence.from_triplets(
    rows=[0, 0, 1, 1, 2, 3, 3, 4, 4, 5, 5],
    cols=[0, 1, 1, 2, 1, 1, 3, 2, 2, 0, 3],
    values=[-0.5, 0.5, -0.7, 0.7, 0.3, -1.1, 1.1, 0.9, 0.4, -0.2, 0.2],
    shape=(6, 4),
)


def _sparse_gram(incidence: Incidence, c: np.ndarray) -> np.ndarray:
    b = incidence.sparse
    return (b.T @ sp.diags(c) @ b).toarray()


def test_the_forms_of_one_incidence_agree():
    """dense is the CSR matrix's array; a repeated (row, column) adds, in both forms."""
    assert np.array_equal(MANY_LINKS.dense, MANY_LINKS.sparse.toarray())
    assert MANY_LINKS.dense[4, 2] == 0.9 + 0.4
    assert isinstance(MANY_LINKS.sparse, sp.csr_matrix) and MANY_LINKS.sparse.shape == (6, 4)


@pytest.mark.parametrize("seed", range(5))
def test_the_dense_gram_is_the_sparse_product_to_the_bit(seed):
    """B^T diag(c) B summed densely in the sparse product's order: the same bits."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(0.1, 10.0, MANY_LINKS.shape[0]) * 10.0 ** rng.integers(-3, 4, MANY_LINKS.shape[0])
    assert np.array_equal(MANY_LINKS.gram(c), _sparse_gram(MANY_LINKS, c))


def test_the_gram_of_no_instances_is_zero():
    empty = Incidence.from_triplets([], [], [], (0, 3))
    assert np.array_equal(empty.gram(np.zeros(0)), np.zeros((3, 3)))
    assert empty.dense.shape == (0, 3)


@pytest.mark.parametrize("name", CONFIGS)
def test_dense_model_matrices_equal_the_sparse_ones(name):
    """Every matrix builder with dense=True returns the array of its sparse result, bit for bit."""
    model = api.load(REPO / "configs" / f"{name}.toml").model
    rng = np.random.default_rng(1)
    q = 0.3 * rng.standard_normal(model.dof)
    pairs = [
        (model.momentary_stiffness_matrix(dense=True), model.momentary_stiffness_matrix()),
        (model.damping_matrix(dense=True), model.damping_matrix()),
        (model.conservative_tangent(q, dense=True), model.conservative_tangent(q)),
    ]
    if model.thermo.count:
        pairs.append((model.thermo_tangent(model.reference_values(), dense=True),
                      model.thermo_tangent(model.reference_values())))
    for elements in model.element_sets():
        c = rng.uniform(0.5, 2.0, elements.count)
        pairs.append((elements.stiffness_matrix(c, dense=True), elements.stiffness_matrix(c)))
    for dense, sparse in pairs:
        assert isinstance(dense, np.ndarray)
        assert np.array_equal(dense, sparse.toarray())


@pytest.mark.parametrize("name", ["three_pendula", "nonlinear_chain", "network_fig2_nodes"])
def test_dense_moments_and_energy_agree_with_the_sparse_route(name):
    """x = B q, Q = B^T P and the potential energy through the dense B: round-off of the CSR ones."""
    model = api.load(REPO / "configs" / f"{name}.toml").model
    q = 0.2 * np.random.default_rng(2).standard_normal(model.dof)
    np.testing.assert_allclose(model.springs.elongation(q, dense=True), model.springs.elongation(q), rtol=0, atol=1e-15)
    np.testing.assert_allclose(model.conservative_moments(q, dense=True), model.conservative_moments(q),
                               rtol=1e-14, atol=1e-14)
    assert model.potential_energy(q, dense=True) == pytest.approx(model.potential_energy(q), rel=1e-14, abs=1e-16)


def test_incidence_reads_the_elongations_of_the_model():
    """x = h (phi_j - phi_i) for a link i-j, h phi_k for a link to the wall (either end), in both
    forms; links out of order, doubled and to either wall included."""
    from fpend.model import WALL, _incidence

    phi = np.array([0.1, -0.2, 0.4])
    links = [(1, 2), (3, 1), (WALL, 2), (3, WALL), (1, 2)]
    arms = np.array([0.5, 2.0, 1.5, 0.25, 0.5])
    incidence = _incidence(3, links, arms)
    expected = [0.5 * (-0.2 - 0.1), 2.0 * (0.1 - 0.4), 1.5 * -0.2, 0.25 * 0.4, 0.5 * (-0.2 - 0.1)]
    for form in (incidence.sparse, incidence.dense):
        assert form.shape == (5, 3)
        assert np.allclose(form @ phi, expected, rtol=0, atol=1e-15)
