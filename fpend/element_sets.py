"""Element sets: the element instances of one kind of a model, their incidence ``B`` and
per-instance parameters (docs/MODEL.md §3), and their assembly from the config's elements.

Every element instance (an element of the config placed on one link) has an elongation
``x = h (phi_j - phi_i)`` (pendulum-pendulum) or ``x = h phi_i`` (pendulum-wall), ``x = u - h phi_i``
at a massless node (docs/MODEL.md §5), and its axial force ``P`` returns the moments ``Q = B^T P``.
:func:`fpend.model.build_model` places the elements and builds one set per kind here; the sets of
elements a sweep's point leaves alone are the last model's (:func:`_kept_element_set`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from .incidence import WALL, Incidence, pendulum_incidence

if TYPE_CHECKING:
    import scipy.sparse as sp  # imported where a sparse matrix is built: it costs ~0.2 s of start-up

    from .geometry import ElementGeometry

DENSE_LIMIT = 32  # coordinates up to which a model keeps its incidence matrices dense (sparse products cost more)


@dataclass(frozen=True)
class ElementSet:
    """Element instances of one kind: incidence ``B`` (K x n) and per-instance parameters.

    ``B`` is held as triplets (:class:`fpend.incidence.Incidence`); :attr:`incidence` is its CSR
    form, built (and scipy.sparse imported) on first use.
    """

    coordinates: Incidence
    links: list[tuple[int | str, int | str]]
    arms: np.ndarray
    params: dict[str, np.ndarray] = field(default_factory=dict)
    config_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def count(self) -> int:
        return self.coordinates.shape[0]

    @property
    def incidence(self) -> sp.csr_matrix:
        """B as a scipy CSR matrix."""
        return self.coordinates.sparse

    dense: bool = False  # small systems (at most DENSE_LIMIT coordinates): B held dense
    geometry: ElementGeometry | None = None  # geometry = "exact": attachments along the true line

    def elongation(self, angles: np.ndarray, dense: bool = False) -> np.ndarray:
        """x = B q (docs/MODEL.md §3, small-angle lever geometry); ``dense``: with the dense B
        whatever the set holds (small systems: no scipy.sparse)."""
        if self.dense or dense:
            return self._dense @ angles
        return self.incidence @ angles

    @property
    def _dense(self) -> np.ndarray:
        return self.coordinates.dense

    @property
    def elongation_matrix(self) -> np.ndarray:
        """B as a dense array (for sets with ``dense``)."""
        return self._dense

    @cached_property
    def transposed(self) -> sp.spmatrix | np.ndarray:
        """B^T, built once (a stepper forms B^T P every step)."""
        return self._dense.T.copy() if self.dense else self.incidence.T

    def moments(self, forces: np.ndarray, dense: bool = False) -> np.ndarray:
        """Q = B^T P (``dense`` as in :meth:`elongation`)."""
        if dense and not self.dense:
            return self._dense.T @ forces
        return self.transposed @ forces

    def stiffness_matrix(self, per_instance: np.ndarray, dense: bool = False) -> sp.csr_matrix | np.ndarray:
        """B^T diag(c) B: the moment matrix of a linear law P = -c x; ``dense``: as a numpy array,
        the same numbers as the sparse product (:meth:`fpend.incidence.Incidence.gram`)."""
        if dense:
            return self.coordinates.gram(per_instance)
        import scipy.sparse as sp

        return (self.incidence.T @ sp.diags(per_instance) @ self.incidence).tocsr()


@dataclass(frozen=True)
class CreepGroup:
    """Creep instances sharing one order alpha and one derivative definition (docs/MODEL.md §2)."""

    alpha: float
    derivative: str
    elements: ElementSet  # params: c0, c_alpha


def _incidence(n: int, links: list, arms: np.ndarray, nodes: tuple[str, ...] = ()) -> Incidence:
    """B of links ``links`` with lever arms ``arms`` (docs/MODEL.md §3): x = h (phi_j - phi_i)
    for a pendulum-pendulum link, h phi_k for a link to the wall at either end."""
    if nodes:
        return _incidence_with_nodes(n, links, arms, nodes)
    return pendulum_incidence(tuple(links), arms.tobytes(), n)


def _incidence_with_nodes(n: int, links: list, arms: np.ndarray, nodes: tuple[str, ...]) -> Incidence:
    """x = d_j - d_i with d = h phi at a pendulum, u at a node, 0 at the wall (docs/MODEL.md §5);
    a wall link reads x = d of its other end, as a pendulum-wall link does."""
    column = {name: n + k for k, name in enumerate(nodes)}
    rows, cols, vals = [], [], []
    for row, ((i, j), h) in enumerate(zip(links, arms, strict=True)):
        if i == WALL:
            i, j = j, WALL
        for end, sign in ((i, -1.0 if j != WALL else 1.0), (j, 1.0)):
            if end == WALL:
                continue
            rows.append(row)
            if isinstance(end, str):
                cols.append(column[end]), vals.append(sign)
            else:
                cols.append(end - 1), vals.append(sign * h)
    return Incidence.from_triplets(rows, cols, vals, (len(links), n + len(nodes)))


class _Placed(NamedTuple):
    """One element of the config placed on its links: its config index, the links (one instance
    on each) and the validated element, whose arm and parameters every instance takes."""

    index: int
    links: list[tuple] | tuple[tuple, ...]
    element: Any


# The element sets of the last model built, by kind: (what they were built from, the set). A
# sweep's points differ in a parameter or two, and the elements the overrides leave alone are the
# very objects of the point before (config.tablewise.KeptTables), so their sets are the ones
# built then. A set is taken from here only when it would be built from the same element objects
# (``is``: validated configs are never changed) at the same places of the config, with the same
# pendula, ends and nodes, and the same width of the Prony terms; it is shared by the models
# that take it, like their matrices (never changed after build_model, docs/ARCHITECTURE.md "What
# is kept"). Holding the elements keeps their ids from being reused. At most _KEPT_SETS kinds.
_kept_sets: dict[tuple, tuple[tuple, tuple, ElementSet]] = {}
_KEPT_SETS = 16


def _kept_element_set(kind: tuple, setting: tuple, placed: list[_Placed], build) -> ElementSet:
    """``build()``, the set of elements ``placed`` of kind ``kind`` under ``setting`` (n, ends,
    nodes, ...), or the one built last from the same elements (:data:`_kept_sets`)."""
    entry = _kept_sets.get(kind)
    if entry is not None:  # (compared without forming this call's key: most calls take the kept set)
        (kept_setting, indices), elements, made = entry
        if len(elements) == len(placed) and kept_setting == setting and all(
                p.element is element and p.index == index for p, element, index in zip(placed, elements, indices)):
            return made
    elements = tuple(p.element for p in placed)
    key = (setting, tuple(p.index for p in placed))
    made = build()
    if len(_kept_sets) >= _KEPT_SETS and kind not in _kept_sets:
        _kept_sets.clear()
    _kept_sets[kind] = (key, elements, made)
    return made


def _element_set(n: int, placed: list[_Placed], names: list[str], nodes: tuple[str, ...] = ()) -> ElementSet:
    """The element set of the elements ``placed`` (docs/MODEL.md §3): one instance per element and
    link, in the order of the elements and of each one's links; per-instance arrays of the arms and
    of the parameters ``names`` (the elements' attributes of those names)."""
    dense = n + len(nodes) <= DENSE_LIMIT
    if not placed:
        return ElementSet(Incidence(_NO_INDEX, _NO_INDEX, np.zeros(0), (0, n + len(nodes))), [], np.zeros(0),
                          {name: np.zeros(0) for name in names}, np.zeros(0, dtype=int), dense)
    counts = [len(p.links) for p in placed]
    links = [link for p in placed for link in p.links]
    arms = _per_instance([p.element.arm for p in placed], counts)
    params = {name: _per_instance([getattr(p.element, name) for p in placed], counts) for name in names}
    index = _per_instance([p.index for p in placed], counts, int)
    return ElementSet(_incidence(n, links, arms, nodes), links, arms, params, index, dense)


_NO_INDEX = np.zeros(0, dtype=np.intp)  # B's rows and columns of no instances (read only, as a kept pattern's)
_NO_INDEX.flags.writeable = False


def _per_instance(per_element: list, counts: list[int], dtype: type = float) -> np.ndarray:
    """Each element's value once per instance."""
    if len(per_element) == 1:  # np.full's result, without its Python-level checks
        out = np.empty(counts[0], dtype=dtype)
        out.fill(per_element[0])
        return out
    return np.repeat(np.array(per_element, dtype=dtype), counts)


def _hereditary_set(n: int, placed: list[_Placed], max_terms: int, nodes: tuple[str, ...]) -> ElementSet:
    """The hereditary elements' set; its Prony terms as (instances, ``max_terms``) arrays, padded
    with stiffness 0 and relaxation time 1 (docs/MODEL.md §2)."""
    hereditary = _element_set(n, placed, ["stiffness_long"], nodes)
    term_stiffness = np.zeros((hereditary.count, max_terms))
    term_time = np.ones((hereditary.count, max_terms))
    row = 0
    for item in placed:
        rows = slice(row, row + len(item.links))  # the element's instances
        for col, (stiffness, relaxation_time) in enumerate(item.element.prony_terms()):
            term_stiffness[rows, col] = stiffness
            term_time[rows, col] = relaxation_time
        row = rows.stop
    hereditary.params["term_stiffness"] = term_stiffness
    hereditary.params["term_relaxation_time"] = term_time
    return hereditary
