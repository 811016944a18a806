"""Exact element geometry for planar pendula (docs/MODEL.md §5): elements along the true line.

Physics only. Pendulum k hangs from its pivot ``P_k`` and swings in the vertical x-z plane
through it (z up): its rod direction is ``u_k = (sin phi_k, 0, -cos phi_k)`` and an element with
lever arm h is attached at ``a = P_k + h u_k``. A wall end is a fixed anchor point. The element's
elongation (rheological coordinate) is

    x_e = |a_j - a_i| - rho_0,e

and its axial force P_e acts along ``n_e = (a_j - a_i)/|a_j - a_i|``: the generalized moments are
``Q = b^T P`` with ``b_(e,k) = d x_e / d phi_k = n_e . d(a_j - a_i)/d phi_k`` (docs/MODEL.md §5). The
second derivatives of x_e (the geometric stiffness a Newton step needs) are exact as well. For
small angles, equal spacing and rest lengths equal to the spacing, ``x_e -> h (phi_j - phi_i)``:
the small-angle lever geometry of docs/MODEL.md §3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from typing import TYPE_CHECKING

import numpy as np

from .incidence import Incidence
from .jit import lazy_njit

if TYPE_CHECKING:
    import scipy.sparse as sp

WALL = 0


def rod_direction(phi: np.ndarray) -> np.ndarray:
    """Unit vectors pivot -> bob, (n, 3), for planar pendula in the x-z plane (z up)."""
    return np.stack((np.sin(phi), np.zeros_like(phi), -np.cos(phi)), axis=-1)


def default_anchor(pivots: np.ndarray, spacing: float, pendulum: int, arm: float, left: bool) -> np.ndarray:
    """The wall point of a wall link: where the same arm of a pendulum hanging at rest one spacing
    beyond the chain end would be (left of pendulum k for a link written [0, k], right for [k, 0])."""
    shift = -spacing if left else spacing
    return pivots[pendulum - 1] + np.array([shift, 0.0, -arm])


@dataclass(frozen=True)
class ElementGeometry:
    """Attachment data of the K element instances of one set (0-based pendulum indices, -1 = wall)."""

    n: int
    i: np.ndarray  # (K,) first end
    j: np.ndarray  # (K,) second end
    arm: np.ndarray  # (K,)
    pivots: np.ndarray  # (n, 3)
    anchor_i: np.ndarray  # (K, 3) the wall point where i is the wall (unused otherwise)
    anchor_j: np.ndarray  # (K, 3)
    rest_length: np.ndarray  # (K,)

    @property
    def count(self) -> int:
        return len(self.i)

    def evaluate(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
        """Elongations x (K,), the rows of b as (K, 2) derivative pairs (d x/d phi_i, d x/d phi_j),
        and the second derivatives (d2x/dphi_i2, d2x/dphi_j2, d2x/dphi_i dphi_j) for :meth:`hessian`."""
        x, pairs, second, shortest = _evaluate(
            np.asarray(phi, dtype=float), self.i, self.j, self.arm, self.pivots, self.anchor_i, self.anchor_j, self.rest_length
        )
        if self.count and shortest <= 1e-12:
            raise ZeroDivisionError("an element's attachment points coincide: its direction is undefined")
        return x, pairs, (second, self.i < 0, self.j < 0)

    def elongation(self, phi: np.ndarray) -> np.ndarray:
        return self.evaluate(phi)[0]

    def _columns(self) -> tuple[np.ndarray, np.ndarray]:
        return np.where(self.i < 0, 0, self.i), np.where(self.j < 0, 0, self.j)

    def jacobian(self, b_pairs: np.ndarray, dense: bool = False) -> sp.csr_matrix | np.ndarray:
        """b (K x n) from the derivative pairs; wall ends contribute nothing."""
        if dense:
            return _dense_b(self.n, self.i, self.j, b_pairs)
        return self.jacobian_triplets(b_pairs).sparse

    def jacobian_triplets(self, b_pairs: np.ndarray) -> Incidence:
        """b of :meth:`jacobian` as (row, column, value) triplets."""
        ci, cj = self._columns()
        rows = np.arange(self.count)
        keep_i, keep_j = self.i >= 0, self.j >= 0
        data = np.concatenate((b_pairs[keep_i, 0], b_pairs[keep_j, 1]))
        r = np.concatenate((rows[keep_i], rows[keep_j]))
        c = np.concatenate((ci[keep_i], cj[keep_j]))
        return Incidence.from_triplets(r, c, data, (self.count, self.n))

    def hessian(self, parts: tuple, weights: np.ndarray, dense: bool = False) -> sp.csr_matrix | np.ndarray:
        """sum_e w_e d^2 x_e / d phi^2 (n x n, symmetric)."""
        second, wi, wj = parts
        if dense:
            return _dense_h(self.n, self.i, self.j, second, np.asarray(weights, dtype=float))
        hii, hjj, hij = second[:, 0], second[:, 1], second[:, 2]
        ci, cj = self._columns()
        keep_i, keep_j = ~wi, ~wj
        both = keep_i & keep_j
        rows = np.concatenate((ci[keep_i], cj[keep_j], ci[both], cj[both]))
        cols = np.concatenate((ci[keep_i], cj[keep_j], cj[both], ci[both]))
        data = np.concatenate(((weights * hii)[keep_i], (weights * hjj)[keep_j], (weights * hij)[both], (weights * hij)[both]))
        if dense:
            out = np.zeros((self.n, self.n))
            np.add.at(out, (rows, cols), data)
            return out
        import scipy.sparse as sp

        return sp.csr_matrix((data, (rows, cols)), shape=(self.n, self.n))


@lazy_njit(cache=True)
def _evaluate(phi, ends_i, ends_j, arm, pivots, anchor_i, anchor_j, rest):
    """Per element: x = |a_j - a_i| - rest, b pair, second derivatives; and the shortest |d|.

    With d = a_j - a_i, n = d/|d|, g the derivative of d along an end's angle (-a_i' or a_j'):
    dx/dphi = n.g, d2x/dphi_p dphi_q = (g_p.g_q - (n.g_p)(n.g_q))/|d| + n.d2d/dphi_p dphi_q, where
    d2d/dphi_i^2 = -a_i'', d2d/dphi_j^2 = a_j'' and the mixed second derivative of d is 0.
    """
    count = ends_i.shape[0]
    x = np.empty(count)
    pairs = np.zeros((count, 2))
    second = np.zeros((count, 3))
    shortest = np.inf
    a = np.empty((2, 3))
    g = np.zeros((2, 3))
    gg = np.zeros((2, 3))
    for e in range(count):
        for side in range(2):
            k = ends_i[e] if side == 0 else ends_j[e]
            sign = -1.0 if side == 0 else 1.0
            if k < 0:
                for c in range(3):
                    a[side, c] = anchor_i[e, c] if side == 0 else anchor_j[e, c]
                    g[side, c] = 0.0
                    gg[side, c] = 0.0
            else:
                h = arm[e]
                sn, cs = math.sin(phi[k]), math.cos(phi[k])
                a[side, 0] = pivots[k, 0] + h * sn
                a[side, 1] = pivots[k, 1]
                a[side, 2] = pivots[k, 2] - h * cs
                g[side, 0], g[side, 1], g[side, 2] = sign * h * cs, 0.0, sign * h * sn
                gg[side, 0], gg[side, 1], gg[side, 2] = -sign * h * sn, 0.0, sign * h * cs
        d0, d1, d2 = a[1, 0] - a[0, 0], a[1, 1] - a[0, 1], a[1, 2] - a[0, 2]
        length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        shortest = min(shortest, length)
        if length == 0.0:
            x[e] = -rest[e]
            continue
        n0, n1, n2 = d0 / length, d1 / length, d2 / length
        x[e] = length - rest[e]
        ng0 = n0 * g[0, 0] + n1 * g[0, 1] + n2 * g[0, 2]
        ng1 = n0 * g[1, 0] + n1 * g[1, 1] + n2 * g[1, 2]
        pairs[e, 0], pairs[e, 1] = ng0, ng1
        g00 = g[0, 0] * g[0, 0] + g[0, 1] * g[0, 1] + g[0, 2] * g[0, 2]
        g11 = g[1, 0] * g[1, 0] + g[1, 1] * g[1, 1] + g[1, 2] * g[1, 2]
        g01 = g[0, 0] * g[1, 0] + g[0, 1] * g[1, 1] + g[0, 2] * g[1, 2]
        second[e, 0] = (g00 - ng0 * ng0) / length + n0 * gg[0, 0] + n1 * gg[0, 1] + n2 * gg[0, 2]
        second[e, 1] = (g11 - ng1 * ng1) / length + n0 * gg[1, 0] + n1 * gg[1, 1] + n2 * gg[1, 2]
        second[e, 2] = (g01 - ng0 * ng1) / length
    return x, pairs, second, shortest


@lazy_njit(cache=True)
def _dense_b(n, ends_i, ends_j, pairs):
    b = np.zeros((ends_i.shape[0], n))
    for e in range(ends_i.shape[0]):
        if ends_i[e] >= 0:
            b[e, ends_i[e]] += pairs[e, 0]
        if ends_j[e] >= 0:
            b[e, ends_j[e]] += pairs[e, 1]
    return b


@lazy_njit(cache=True)
def _dense_h(n, ends_i, ends_j, second, weights):
    out = np.zeros((n, n))
    for e in range(ends_i.shape[0]):
        i, j, w = ends_i[e], ends_j[e], weights[e]
        if i >= 0:
            out[i, i] += w * second[e, 0]
        if j >= 0:
            out[j, j] += w * second[e, 1]
        if i >= 0 and j >= 0:
            out[i, j] += w * second[e, 2]
            out[j, i] += w * second[e, 2]
    return out


def element_geometry(
    n: int,
    links: list[tuple[int, int]],
    arms: np.ndarray,
    pivots: np.ndarray,
    spacing: float | None,
    rest_lengths: list[float | None],
    anchors: list[np.ndarray | None],
) -> ElementGeometry:
    """The attachment data of one element set; rest length defaults to the distance at rest."""
    count = len(links)
    i = np.full(count, -1, dtype=np.int64)
    j = np.full(count, -1, dtype=np.int64)
    anchor_i = np.zeros((count, 3))
    anchor_j = np.zeros((count, 3))
    for row, ((a, b), arm, anchor) in enumerate(zip(links, arms, anchors, strict=True)):
        if a != WALL:
            i[row] = a - 1
        if b != WALL:
            j[row] = b - 1
        if a == WALL or b == WALL:
            pendulum = b if a == WALL else a
            if anchor is None:
                if spacing is None:
                    raise ValueError("wall link without anchor: give system.pivot_spacing or the element's anchor")
                anchor = default_anchor(pivots, spacing, pendulum, float(arm), left=a == WALL)
            if a == WALL:
                anchor_i[row] = anchor
            else:
                anchor_j[row] = anchor
    geometry = ElementGeometry(n, i, j, np.asarray(arms, dtype=float), pivots, anchor_i, anchor_j, np.zeros(count))
    at_rest = geometry.evaluate(np.zeros(n))[0] if count else np.zeros(0)
    rest = np.array([at_rest[k] if r is None else r for k, r in enumerate(rest_lengths)], dtype=float)
    return ElementGeometry(n, i, j, geometry.arm, pivots, anchor_i, anchor_j, rest)


@lazy_njit(cache=True)
def add_to_band(band, ends_i, ends_j, pairs, second, slope, weight, factor):
    """band += factor (b^T diag(slope) b + sum_e weight_e d2x_e/dq2), in LAPACK upper banded
    storage ``band[w + i - j, j]`` (i <= j) of half bandwidth w = band.shape[0] - 1."""
    w = band.shape[0] - 1
    for e in range(ends_i.shape[0]):
        i, j = ends_i[e], ends_j[e]
        bi, bj = pairs[e, 0], pairs[e, 1]
        if i >= 0:
            band[w, i] += factor * (slope[e] * bi * bi + weight[e] * second[e, 0])
        if j >= 0:
            band[w, j] += factor * (slope[e] * bj * bj + weight[e] * second[e, 1])
        if i >= 0 and j >= 0:
            lo, hi = (i, j) if i < j else (j, i)
            band[w + lo - hi, hi] += factor * (slope[e] * bi * bj + weight[e] * second[e, 2])


@lazy_njit(cache=True)
def add_transposed(out, ends_i, ends_j, pairs, values, factor):
    """out += factor b^T values (b from its derivative pairs; wall ends add nothing)."""
    for e in range(ends_i.shape[0]):
        if ends_i[e] >= 0:
            out[ends_i[e]] += factor * pairs[e, 0] * values[e]
        if ends_j[e] >= 0:
            out[ends_j[e]] += factor * pairs[e, 1] * values[e]
