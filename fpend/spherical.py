"""Pendula in space (docs/MODEL.md §5): spherical pendula coupled by springs and dampers along the true line.

Physics only. Pendulum k is a point mass m_k on a rod of length l_k from its pivot P_k; its state
is the unit vector u_k (pivot -> bob, z up), free of the pole singularity of the angles, and its
velocity u_k'. The polar angle theta (from the downward vertical) and azimuth psi are read off u:
``u = (sin theta cos psi, sin theta sin psi, -cos theta)``. An element with lever arm h is attached
at ``a = P + h u``; its elongation is ``x = |a_j - a_i| - rho_0`` and its force P acts along
``n = (a_j - a_i)/|a_j - a_i|``, so pendulum j feels ``h P n`` and pendulum i ``-h P n`` on u
(docs/MODEL.md §5: generalized forces through the attachment Jacobian). With ``J = m l^2``:

    J u'' = f - (f . u) u - J |u'|^2 u,      f = -m g l e_z + sum_e (+-) h P_e n_e

the motion on the sphere |u| = 1 (the constraint force keeps u a unit vector).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from .jit import lazy_njit

WALL = 0


def direction(theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """u from the polar angle and azimuth, (..., 3)."""
    st = np.sin(theta)
    return np.stack((st * np.cos(psi), st * np.sin(psi), -np.cos(theta)), axis=-1)


def direction_rate(theta: np.ndarray, psi: np.ndarray, theta_rate: np.ndarray, psi_rate: np.ndarray) -> np.ndarray:
    """u' = theta' du/dtheta + psi' du/dpsi."""
    st, ct, sp_, cp = np.sin(theta), np.cos(theta), np.sin(psi), np.cos(psi)
    return theta_rate[..., None] * np.stack((ct * cp, ct * sp_, st), axis=-1) + (psi_rate * st)[..., None] * np.stack(
        (-sp_, cp, np.zeros_like(psi)), axis=-1
    )


def angles(u: np.ndarray, du: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(theta, psi, theta', psi') from u, u' (..., 3); psi wrapped to (-pi, pi] (unwrap along time).

    At the pole (sin theta = 0) psi and psi' are undefined; they are returned as 0 and theta' as
    |horizontal speed|, the limits along the path through the pole.
    """
    horizontal = np.hypot(u[..., 0], u[..., 1])
    theta = np.arctan2(horizontal, -u[..., 2])
    psi = np.arctan2(u[..., 1], u[..., 0])
    safe = np.where(horizontal > 0, horizontal, 1.0)
    radial_rate = (u[..., 0] * du[..., 0] + u[..., 1] * du[..., 1]) / safe
    theta_rate = np.where(horizontal > 0, radial_rate * (-u[..., 2]) + horizontal * du[..., 2], np.hypot(du[..., 0], du[..., 1]))
    psi_rate = np.where(horizontal > 0, (u[..., 0] * du[..., 1] - u[..., 1] * du[..., 0]) / safe**2, 0.0)
    return theta, psi, theta_rate, psi_rate


@dataclass(frozen=True)
class SpatialSprings:
    """Springs between attachment points in space: ends 0-based (-1 = wall) and their data."""

    i: np.ndarray
    j: np.ndarray
    arm: np.ndarray
    anchor_i: np.ndarray  # (K, 3)
    anchor_j: np.ndarray
    rest_length: np.ndarray
    stiffness: np.ndarray
    cubic: np.ndarray

    @property
    def count(self) -> int:
        return len(self.i)

    def attachments(self, pivots: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ai = np.where((self.i < 0)[:, None], self.anchor_i, pivots[self.i] + self.arm[:, None] * u[self.i])
        aj = np.where((self.j < 0)[:, None], self.anchor_j, pivots[self.j] + self.arm[:, None] * u[self.j])
        return ai, aj

    def elongation(self, pivots: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x (K,) and the unit vectors n (K, 3) from end i to end j."""
        ai, aj = self.attachments(pivots, u)
        d = aj - ai
        length = np.linalg.norm(d, axis=1)
        if np.any(length <= 1e-12):
            raise ZeroDivisionError("an element's attachment points coincide: its direction is undefined")
        return length - self.rest_length, d / length[:, None]

    def forces(self, pivots: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Force on each u, (n, 3): +h P n at end j, -h P n at end i, P = -c (x + cubic x^3)."""
        out, shortest = _spring_forces(
            u, pivots, self.i, self.j, self.arm, self.anchor_i, self.anchor_j, self.rest_length, self.stiffness, self.cubic
        )
        if shortest <= 1e-12:
            raise ZeroDivisionError("an element's attachment points coincide: its direction is undefined")
        return out

    def energy(self, pivots: np.ndarray, u: np.ndarray) -> float:
        x, _ = self.elongation(pivots, u)
        return float(np.sum(self.stiffness * (0.5 * x**2 + 0.25 * self.cubic * x**4)))

    def elongation_rate(self, pivots: np.ndarray, u: np.ndarray, du: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x' = n . (a_j' - a_i') (K,) with a' = h u' (wall anchors fixed), and n (K, 3)."""
        _, unit = self.elongation(pivots, u)
        zero = np.zeros((len(self.i), 3))
        rate_i = np.where((self.i < 0)[:, None], zero, self.arm[:, None] * du[self.i])
        rate_j = np.where((self.j < 0)[:, None], zero, self.arm[:, None] * du[self.j])
        return np.einsum("kc,kc->k", unit, rate_j - rate_i), unit

    def damping_forces(self, pivots: np.ndarray, u: np.ndarray, du: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dampers (``stiffness`` holds the coefficient b): the force on each u (n, 3) of
        ``P = -b x'`` (+h P n at end j, -h P n at end i), and the rates x' (K,)."""
        out, rate, shortest = _damper_forces(u, du, pivots, self.i, self.j, self.arm, self.anchor_i, self.anchor_j,
                                             self.stiffness)
        if shortest <= 1e-12:
            raise ZeroDivisionError("an element's attachment points coincide: its direction is undefined")
        return out, rate


@lazy_njit(cache=True)
def _spring_forces(u, pivots, ends_i, ends_j, arm, anchor_i, anchor_j, rest, stiffness, cubic):
    """The loop of :meth:`SpatialSprings.forces` (and the shortest attachment distance)."""
    out = np.zeros_like(u)
    shortest = np.inf
    for e in range(ends_i.shape[0]):
        i, j, h = ends_i[e], ends_j[e], arm[e]
        d = np.empty(3)
        for c in range(3):
            ai = anchor_i[e, c] if i < 0 else pivots[i, c] + h * u[i, c]
            aj = anchor_j[e, c] if j < 0 else pivots[j, c] + h * u[j, c]
            d[c] = aj - ai
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        shortest = min(shortest, length)
        if length == 0.0:
            continue
        x = length - rest[e]
        push = -stiffness[e] * (x + cubic[e] * x * x * x) * h / length
        for c in range(3):
            if j >= 0:
                out[j, c] += push * d[c]
            if i >= 0:
                out[i, c] -= push * d[c]
    return out, shortest


@lazy_njit(cache=True)
def _damper_forces(u, du, pivots, ends_i, ends_j, arm, anchor_i, anchor_j, coefficient):
    """The loop of :meth:`SpatialSprings.damping_forces`: forces on each u, the rates x' and the
    shortest attachment distance (the RATTLE rate update calls it several times a step)."""
    out = np.zeros_like(u)
    rate = np.zeros(ends_i.shape[0])
    shortest = np.inf
    for e in range(ends_i.shape[0]):
        i, j, h = ends_i[e], ends_j[e], arm[e]
        d = np.empty(3)
        for c in range(3):
            ai = anchor_i[e, c] if i < 0 else pivots[i, c] + h * u[i, c]
            aj = anchor_j[e, c] if j < 0 else pivots[j, c] + h * u[j, c]
            d[c] = aj - ai
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        shortest = min(shortest, length)
        if length == 0.0:
            continue
        x_rate = 0.0
        for c in range(3):
            rate_i = 0.0 if i < 0 else h * du[i, c]
            rate_j = 0.0 if j < 0 else h * du[j, c]
            x_rate += d[c] / length * (rate_j - rate_i)
        rate[e] = x_rate
        push = -coefficient[e] * x_rate * h / length
        for c in range(3):
            if j >= 0:
                out[j, c] += push * d[c]
            if i >= 0:
                out[i, c] -= push * d[c]
    return out, rate, shortest


@dataclass(frozen=True)
class SphericalSystem:
    """n spherical pendula: pivots (n, 3), inertia J = m l^2, gravity moment m g l, springs."""

    pivots: np.ndarray
    masses: np.ndarray
    lengths: np.ndarray
    gravity: float
    springs: SpatialSprings
    initial_direction: np.ndarray  # (n, 3)
    initial_direction_rate: np.ndarray  # (n, 3)
    dampers: SpatialSprings | None = None  # ``stiffness`` holds the damper coefficient b

    @property
    def inertia(self) -> np.ndarray:
        return self.masses * self.lengths**2

    def forces(self, u: np.ndarray) -> np.ndarray:
        """f = -dV/du: gravity on the bob and the springs at their attachments."""
        f = np.zeros_like(u)
        f[:, 2] = -self.masses * self.gravity * self.lengths
        if self.springs.count:
            f = f + self.springs.forces(self.pivots, u)
        return f

    def energy(self, u: np.ndarray, du: np.ndarray) -> float:
        """Kinetic + gravitational + spring energy (zero with every pendulum hanging at rest)."""
        kinetic = 0.5 * np.sum(self.inertia * np.einsum("kc,kc->k", du, du))
        gravity = np.sum(self.masses * self.gravity * self.lengths * (1.0 + u[:, 2]))
        return float(kinetic + gravity + (self.springs.energy(self.pivots, u) if self.springs.count else 0.0))

    def vertical_angular_momentum(self, u: np.ndarray, du: np.ndarray) -> float:
        """L_z about the vertical through the first pivot: sum m (r x r')_z, r = P + l u."""
        r = self.pivots - self.pivots[0] + self.lengths[:, None] * u
        rate = self.lengths[:, None] * du
        return float(np.sum(self.masses * (r[:, 0] * rate[:, 1] - r[:, 1] * rate[:, 0])))


def spatial_springs(
    links: list[tuple[int, int]],
    arms: np.ndarray,
    stiffness: np.ndarray,
    cubic: np.ndarray,
    pivots: np.ndarray,
    spacing: float | None,
    rest_lengths: list[float | None],
    anchors: list[np.ndarray | None],
) -> SpatialSprings:
    """Spring data; a wall anchor defaults to a pendulum at rest one spacing beyond the chain end
    (left for [0, k], right for [k, 0]), a rest length to the attachment distance at rest."""
    from .geometry import default_anchor

    count = len(links)
    i = np.full(count, -1, dtype=np.int64)
    j = np.full(count, -1, dtype=np.int64)
    anchor_i, anchor_j = np.zeros((count, 3)), np.zeros((count, 3))
    for row, ((a, b), arm, anchor) in enumerate(zip(links, arms, anchors, strict=True)):
        if a != WALL:
            i[row] = a - 1
        if b != WALL:
            j[row] = b - 1
        if WALL in (a, b):
            if anchor is None:
                if spacing is None:
                    raise ValueError("wall link without anchor: give system.pivot_spacing or the element's anchor")
                anchor = default_anchor(pivots, spacing, b if a == WALL else a, float(arm), left=a == WALL)
            (anchor_i if a == WALL else anchor_j)[row] = anchor
    springs = SpatialSprings(i, j, np.asarray(arms, float), anchor_i, anchor_j, np.zeros(count), stiffness, cubic)
    rest = np.zeros(count)
    if count:
        hanging = np.tile([0.0, 0.0, -1.0], (len(pivots), 1))
        ai, aj = springs.attachments(pivots, hanging)
        at_rest = np.linalg.norm(aj - ai, axis=1)
        rest = np.array([at_rest[k] if r is None else r for k, r in enumerate(rest_lengths)], dtype=float)
    return SpatialSprings(i, j, springs.arm, anchor_i, anchor_j, rest, np.asarray(stiffness, float), np.asarray(cubic, float))


class SphericalSamples:
    """Turns chunks of flattened (u, u') rows into theta, psi (unwrapped, continuous across
    chunks), theta', psi' and the directions, for output."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._last_psi: np.ndarray | None = None

    def __call__(self, q: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
        u = q.reshape(len(q), self.n, 3)
        du = v.reshape(len(v), self.n, 3)
        theta, psi, theta_rate, psi_rate = angles(u, du)
        if self._last_psi is not None:
            psi = np.unwrap(np.vstack((self._last_psi, psi)), axis=0)[1:]
        else:
            psi = np.unwrap(psi, axis=0)
        if len(psi):
            self._last_psi = psi[-1:]
        return {"angle": theta, "angular_velocity": theta_rate, "azimuth": psi, "azimuth_velocity": psi_rate, "direction": u}
