"""Exact solution of linear time-invariant models in the Laplace domain (MODEL.md §2-4).

With zero history before t = 0 (every element unstressed), the Laplace transform ``Q(p)`` of the
angles solves ``Z(p) Q(p) = b(p)`` with

    Z(p) = p^2 M + p C + K_inf + sum_g p^(alpha_g) A_g + sum_k (n_k p / (n_k p + 1)) H_k
    b(p) = M (p q0 + v0) + C q0 + sum_{g Caputo} p^(alpha_g - 1) A_g q0

``M = diag(m l^2)``, ``C`` the damper matrix, ``K_inf`` the long-time stiffness (linear gravity
``m g l``, springs ``c``, creep ``c0``, hereditary ``stiffness_long``), ``A_g`` the creep group
of order ``alpha_g`` (``c_alpha``), ``H_k`` the Prony arm of relaxation time ``n_k`` (its term
stiffness ``c - ct``): all are ``B^T diag(.) B``. The Riemann-Liouville derivative brings no initial
term, Caputo ``-p^(alpha-1) x(0)``, a damper ``-b x(0)``; the hereditary law has none
(``L{P} = -(n c p + ct)/(n p + 1) L{x}`` for the three forms of MODEL.md §2).

``q(t)`` is the inverse transform, evaluated without time stepping:

* The system is split into independent *blocks*: connected components of the link graph, then,
  where all matrices share M-orthogonal eigenvectors (homogeneous chains, MODEL.md §4), scalar
  modes ``z_s(p) = p^2 + c_s p + k_s + sum_g a_gs p^alpha_g + sum_k h_ks n_k p/(n_k p + 1)``.
  Rigid motions (a common null vector of every stiffness-like matrix) are ``q0 + v0 t`` exactly.
* Poles: the roots of ``det Z_b(p) = 0`` on the principal sheet ``|arg p| < pi``. Blocks without
  creep have a rational ``Z_b``: its roots (oscillating pairs, the real relaxation roots of the
  hereditary elements, overdamped roots) are the eigenvalues of a linearization with the Prony
  forces as extra states, polished by Newton's method on ``Z_b``. With creep, roots are followed
  by Newton continuation (nonlinear inverse iteration, tangent predictor) from the elastic
  eigenvalues ``p = i omega`` of ``p^2 M + K_inf + sum H_k + sum A_g`` along the homotopy that
  switches the memory terms on. Their number is checked by the argument principle on the
  boundary of the upper half of the slit plane (samples refined until the phase steps are small
  and the spacing is below 1/|d log det/dp|, so roots next to the contour cannot be skipped);
  tracks that collide are re-followed with small steps and missing roots (for instance
  relaxation roots just above the cut) are found by Newton on the deflated determinant.
  Each pole contributes ``e^{p t} U (U^T Z_b'(p) U)^{-1} U^T b(p)`` (U: its null vectors;
  ``Z_b`` is complex symmetric), conjugate pairs together as twice the real part. Roots closer
  than 1e-3 (relative) to one another, whose single residues are ill-conditioned (and a
  defective double root, e.g. critical damping), are summed together by the trapezoidal rule on
  a circle about the cluster instead.
* Creep blocks add the branch-cut integral along the negative real axis,
  ``-(1/pi) int_0^inf e^{-r t} Im F(r e^{i pi}) dr`` with ``F = Z_b^{-1} b``. The integrand is smooth
  in ``x = ln r``; the trapezoidal rule in a variable ``s`` with ``x = s - exp(-(s - s0))`` (uniform
  where the integrand has structure, double-exponentially compressed towards r -> 0) converges
  exponentially, and the step is halved until two levels agree to the tolerance at probe times
  spanning the requested ones. Poles of F continued across the cut that lie next to it (the
  relaxation roots of hereditary elements sit beside the Prony poles -1/n_k, on either sheet)
  make narrow peaks: their pole parts are subtracted from the integrand and integrated exactly,
  ``int_0^inf e^{-r t}/(r + p_j) dr = e^{p_j t} E1(p_j t)``. One node set serves all times, so the
  cost does not grow with t.
* Velocities: ``L{q'} = p Q - q0``; the poles contribute ``p e^{p t} ...`` and the cut integrand is
  multiplied by ``p = -r``. At t = 0 the initial values are returned exactly (``q`` is continuous,
  ``v`` too; under Riemann-Liouville with a stretched start ``v - v0 ~ t^(1-alpha)``).

Limits (NumericalError): a creep block with a static mode held by no stiffness or creep element
(a pole at the branch point), creep orders so small that the cut integrand does not decay within
r > e^-700, and root sets the count and the searches cannot reconcile.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.special as special
from scipy.linalg import lapack
from scipy.sparse.csgraph import connected_components

from ..errors import NumericalError

__all__ = [
    "LinearSystem",
    "Root",
    "Spectrum",
    "linear_system",
    "principal_roots",
    "refusal",
    "solve",
]

RIEMANN_LIOUVILLE = "riemann-liouville"
CAPUTO = "caputo"

DENSE_STACK = 48  # blocks up to this size evaluate many Laplace points as one batched solve
BANDED_MIN = 48  # blocks from this size with a narrow band use LAPACK band LU
LOG_R_MIN = -700.0  # smallest ln r of the cut quadrature (r = e^-700 ~ 1e-304)


# ---- the linear system ------------------------------------------------------------------------


@dataclass
class LinearSystem:
    """Matrices of a linear time-invariant chain (see the module docstring for their meaning).

    ``creep`` holds ``(alpha, A_g, derivative)`` with derivative ``"riemann-liouville"`` or
    ``"caputo"``; ``prony`` holds ``(relaxation_time n_k, H_k)`` with the arm stiffness in ``H_k``.
    """

    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    creep: list[tuple[float, np.ndarray, str]]
    prony: list[tuple[float, np.ndarray]]
    q0: np.ndarray
    v0: np.ndarray

    def __post_init__(self) -> None:
        self.mass = np.atleast_2d(np.asarray(self.mass, dtype=float))
        n = self.mass.shape[0]
        if self.mass.shape != (n, n):
            raise ValueError(f"mass must be square, got shape {self.mass.shape}")

        def square(name: str, value) -> np.ndarray:
            array = np.asarray(value, dtype=float)
            if array.shape != (n, n):
                raise ValueError(f"{name} must have shape {(n, n)}, got {array.shape}")
            return array

        self.damping = square("damping", self.damping)
        self.stiffness = square("stiffness", self.stiffness)
        creep = []
        for alpha, matrix, derivative in self.creep:
            if not 0.0 < float(alpha) < 1.0:
                raise ValueError(f"creep order alpha must lie in (0, 1), got {alpha}")
            if derivative not in (RIEMANN_LIOUVILLE, CAPUTO):
                raise ValueError(f"creep derivative must be {RIEMANN_LIOUVILLE!r} or {CAPUTO!r}, got {derivative!r}")
            creep.append((float(alpha), square("creep matrix", matrix), derivative))
        self.creep = creep
        prony = []
        for time, matrix in self.prony:
            if not float(time) > 0.0:
                raise ValueError(f"relaxation time must be positive, got {time}")
            prony.append((float(time), square("prony matrix", matrix)))
        self.prony = prony
        self.q0 = np.asarray(self.q0, dtype=float).reshape(n)
        self.v0 = np.asarray(self.v0, dtype=float).reshape(n)

    @property
    def n(self) -> int:
        return self.mass.shape[0]


def refusal(model) -> str | None:
    """Why the exact Laplace back end cannot solve ``model`` (None when it can)."""
    reasons = []
    if model.gravity_model != "linear" and model.gravity != 0.0:
        reasons.append('exact gravity (sin phi) with gravity != 0; set system.gravity_model = "linear"')
    springs = model.springs
    if springs.count and np.any(springs.params["cubic"] != 0.0):
        reasons.append("cubic springs (cubic != 0)")
    thermo = getattr(model, "thermo", None)
    if thermo is not None and getattr(thermo, "count", 0):
        reasons.append("thermo-elastic elements (time-varying stiffness and forcing)")
    if not reasons and not model.is_linear:
        reasons.append("the model is not linear")
    if reasons:
        return "the modal (exact Laplace) back end solves linear time-invariant models only: it cannot take " + "; ".join(reasons)
    return None


def linear_system(model) -> LinearSystem:
    """The matrices of a linear ``fpend.model.Model`` (ValueError for a nonlinear one)."""
    reason = refusal(model)
    if reason is not None:
        raise ValueError(reason)
    n = model.n

    def dense(matrix) -> np.ndarray:
        return np.asarray(matrix.toarray(), dtype=float).reshape(n, n)

    def element_matrix(elements, values) -> np.ndarray:
        if elements.count == 0:
            return np.zeros((n, n))
        return dense(elements.stiffness_matrix(np.asarray(values, dtype=float)))

    stiffness = np.diag(np.asarray(model.gravity_stiffness(), dtype=float) * (model.gravity != 0.0))
    stiffness = stiffness + element_matrix(model.springs, model.springs.params.get("stiffness", []))
    hereditary = model.hereditary
    if hereditary.count:
        stiffness = stiffness + element_matrix(hereditary, hereditary.params["stiffness_long"])
    creep = []
    for group in model.creep:
        elements = group.elements
        stiffness = stiffness + element_matrix(elements, elements.params["c0"])
        c_alpha = np.asarray(elements.params["c_alpha"], dtype=float)
        if np.any(c_alpha != 0.0):
            creep.append((float(group.alpha), element_matrix(elements, c_alpha), group.derivative))
    prony = []
    if hereditary.count:
        term_stiffness = np.asarray(hereditary.params["term_stiffness"], dtype=float)
        term_time = np.asarray(hereditary.params["term_relaxation_time"], dtype=float)
        if term_stiffness.size:
            times = sorted({float(t) for t, c in zip(term_time.ravel(), term_stiffness.ravel()) if c != 0.0})
            for time in times:
                per_instance = np.where(term_time == time, term_stiffness, 0.0).sum(axis=1)
                prony.append((time, element_matrix(hereditary, per_instance)))
    damping = element_matrix(model.dampers, model.dampers.params.get("coefficient", [])) if model.dampers.count else np.zeros((n, n))
    return LinearSystem(
        mass=np.diag(np.asarray(model.inertia, dtype=float)),
        damping=damping,
        stiffness=stiffness,
        creep=creep,
        prony=prony,
        q0=np.asarray(model.initial_angle, dtype=float),
        v0=np.asarray(model.initial_velocity, dtype=float),
    )


# ---- public results of the analysis ----------------------------------------------------------


@dataclass
class Root:
    """A principal-sheet pole of ``Q(p)``: ``p`` (Im p >= 0; a complex root stands for its pair).

    ``shape`` holds the null vectors U of ``Z(p)`` in pendulum coordinates (n, m), ``core`` the
    matrix ``(U^T Z'(p) U)^-1`` (m, m), so that :attr:`residue` ``= U core U^T`` is the residue of
    ``Z(p)^-1`` at p (n, n); ``amplitude`` is the residue of ``Q(p)`` (n,): the motion holds
    ``2 Re(amplitude e^{p t})`` for a complex root, ``amplitude e^{p t}`` for a real one.
    ``block`` names the independent part of the system it belongs to (see :class:`Spectrum`).
    Roots closer than 1e-3 (relative) to one another have ill-conditioned single residues; the
    solution sums such clusters by a contour integral instead.
    """

    p: complex
    block: int
    shape: np.ndarray
    core: np.ndarray
    amplitude: np.ndarray

    @property
    def residue(self) -> np.ndarray:
        return self.shape @ self.core @ self.shape.T

    @property
    def is_real(self) -> bool:
        return self.p.imag == 0.0

    @property
    def multiplicity(self) -> int:
        return int(self.shape.shape[1])

    @property
    def damped_frequency(self) -> float:
        return float(self.p.imag)

    @property
    def decay_rate(self) -> float:
        return float(-self.p.real)

    @property
    def damping_ratio(self) -> float:
        return float(-self.p.real / abs(self.p)) if self.p != 0 else 0.0

    @property
    def log_decrement(self) -> float:
        return float(2.0 * math.pi * self.decay_rate / self.damped_frequency) if self.p.imag > 0 else math.inf

    @property
    def period(self) -> float:
        return float(2.0 * math.pi / self.damped_frequency) if self.p.imag > 0 else math.inf


@dataclass
class BlockInfo:
    """One independent part: ``kind`` "mode" (a decoupled scalar mode), "coupled" (a component
    solved with the matrix resolvent) or "rigid" (free motion q0 + v0 t); ``basis`` (n, nb) maps
    its coordinates to angles; ``has_cut`` says whether it creeps (branch cut); ``roots`` indexes
    :attr:`Spectrum.roots`; ``creep_at_0`` is the branch-cut part of q at t = 0+ (q0 minus the pole
    part), ``creep_velocity_at_0`` the same for v: the size of the aperiodic creeping motion."""

    kind: str
    basis: np.ndarray
    has_cut: bool
    roots: list[int]
    root_count: int | None
    creep_at_0: np.ndarray
    creep_velocity_at_0: np.ndarray


@dataclass
class Spectrum:
    """Principal-sheet roots of the whole system and the blocks they belong to."""

    roots: list[Root]
    blocks: list[BlockInfo]
    decoupled: bool

    @property
    def oscillating(self) -> list[Root]:
        return [r for r in self.roots if not r.is_real]

    @property
    def relaxation(self) -> list[Root]:
        """Real roots: relaxation roots of hereditary elements (and overdamped dampers)."""
        return [r for r in self.roots if r.is_real]

    @property
    def damped_frequency(self) -> np.ndarray:
        return np.array([r.damped_frequency for r in self.oscillating])

    @property
    def decay_rate(self) -> np.ndarray:
        return np.array([r.decay_rate for r in self.oscillating])

    @property
    def damping_ratio(self) -> np.ndarray:
        return np.array([r.damping_ratio for r in self.oscillating])

    @property
    def creep_at_0(self) -> np.ndarray:
        """Branch-cut (creeping) part of q at t = 0+, summed over blocks."""
        return np.sum([b.creep_at_0 for b in self.blocks], axis=0)


# ---- blocks -------------------------------------------------------------------------------------


@dataclass
class _Pole:
    p: complex
    U: np.ndarray  # (nb, m) null vectors of Z_b(p)
    Ginv: np.ndarray  # (m, m) inverse of U^T Z_b'(p) U
    amplitude: np.ndarray  # (nb,) residue of Q_b at p
    weight: float  # 2 for a complex pair, 1 for a real root
    defective: bool = False  # U^T Z' U singular: a repeated root without a full set of null vectors


def _times_real(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for complex a and real b by two real products (numpy's mixed-type matmul is slow)."""
    return a.real @ b + 1j * (a.imag @ b)


def _band_of(matrix: np.ndarray, bw: int) -> np.ndarray:
    """LAPACK general band storage with room for the LU fill: ab[2 bw + i - j, j] = a[i, j]."""
    n = matrix.shape[0]
    ab = np.zeros((3 * bw + 1, n), dtype=matrix.dtype)
    for k in range(-bw, bw + 1):
        diagonal = np.diagonal(matrix, -k)
        if k >= 0:
            ab[2 * bw + k, : n - k] = diagonal
        else:
            ab[2 * bw + k, -k:] = diagonal
    return ab


def _bandwidth(pattern: np.ndarray) -> int:
    rows, cols = np.nonzero(pattern)
    return int(np.max(np.abs(rows - cols))) if rows.size else 0


class _Block:
    """``Z_b(p) xi = b_b(p)`` of one independent part, ``q = basis @ xi``."""

    def __init__(self, system: LinearSystem, basis: np.ndarray, kind: str) -> None:
        self.basis = basis
        self.kind = kind
        self.nb = nb = basis.shape[1]
        bt = basis.T
        project = lambda x: bt @ x @ basis  # noqa: E731
        mass = project(system.mass)
        terms: list[tuple[str, float, np.ndarray]] = [("m", 0.0, mass)]

        def keep(matrix: np.ndarray, full: np.ndarray) -> bool:
            scale = np.max(np.abs(full)) if full.size else 0.0
            return scale > 0.0 and np.max(np.abs(matrix)) > 1e-13 * scale

        damping = project(system.damping)
        if keep(damping, system.damping):
            terms.append(("c", 0.0, damping))
        stiffness = project(system.stiffness)
        if keep(stiffness, system.stiffness):
            terms.append(("k", 0.0, stiffness))
        caputo = []
        for alpha, matrix, derivative in system.creep:
            projected = project(matrix)
            if keep(projected, matrix):
                terms.append(("a", alpha, projected))
                if derivative == CAPUTO:
                    caputo.append((alpha, bt @ (matrix @ system.q0)))
        for time, matrix in system.prony:
            projected = project(matrix)
            if keep(projected, matrix):
                terms.append(("h", time, projected))
        self.kinds = [(k, par) for k, par, _ in terms]
        self.X = np.array([x for _, _, x in terms], dtype=float)
        self.mass = mass
        self.has_cut = any(k == "a" for k, _ in self.kinds)
        self.alphas = [par for k, par in self.kinds if k == "a"]
        self.times = [par for k, par in self.kinds if k == "h"]
        self.ranks = []
        for (k, par), x in zip(self.kinds, self.X):
            if k == "h":
                ev = np.linalg.eigvalsh(x)
                self.ranks.append(int(np.sum(ev > 1e-12 * max(np.max(np.abs(ev)), 1e-300))))
        self.b_p = bt @ (system.mass @ system.q0)
        self.b_0 = bt @ (system.mass @ system.v0 + system.damping @ system.q0)
        self.caputo = caputo
        self.xi0 = np.linalg.solve(mass, bt @ (system.mass @ system.q0))
        self.eta0 = np.linalg.solve(mass, bt @ (system.mass @ system.v0))
        pattern = np.any(self.X != 0.0, axis=0)
        bw = _bandwidth(pattern)
        self.bw = bw
        self.banded = nb >= BANDED_MIN and 4 * bw < nb
        self.Xband = np.array([_band_of(x, bw) for x in self.X]) if self.banded else None
        self.Xband_flat = self.Xband.reshape(len(self.X), -1).astype(complex) if self.banded else None
        self.X_flat = self.X.reshape(len(self.X), -1).astype(complex)
        self.poles: list[_Pole] = []
        self.exits: list[complex] = []  # where continuation tracks left the principal sheet
        self.near_cut: list[_Pole] = []  # roots within THETA_CUT of the cut, either side (continued sheet)
        self.clusters: list = []
        self.root_count: int | None = None

    # -- evaluation
    def coefficients(self, p, lp, tau: float = 1.0):
        """Coefficients of the term matrices in Z_tau(p) and their p-derivatives (..., T).

        The homotopy ``Z_tau = p^2 M + tau p C + K + sum ((1 - tau) + tau p^alpha) A
        + sum (1 - tau/(n p + 1)) H`` joins the elastic problem (tau = 0) to Z (tau = 1).
        """
        p = np.asarray(p, dtype=complex)
        lp = np.asarray(lp, dtype=complex)
        shape = p.shape + (len(self.kinds),)
        coef = np.empty(shape, dtype=complex)
        dcoef = np.empty(shape, dtype=complex)
        for t, (kind, par) in enumerate(self.kinds):
            if kind == "m":
                coef[..., t] = p * p
                dcoef[..., t] = 2.0 * p
            elif kind == "c":
                coef[..., t] = tau * p
                dcoef[..., t] = tau
            elif kind == "k":
                coef[..., t] = 1.0
                dcoef[..., t] = 0.0
            elif kind == "a":
                coef[..., t] = (1.0 - tau) + tau * np.exp(par * lp)
                dcoef[..., t] = tau * par * np.exp((par - 1.0) * lp)
            else:  # "h"
                den = par * p + 1.0
                coef[..., t] = 1.0 - tau / den
                dcoef[..., t] = tau * par / den**2
        return coef, dcoef

    def rhs(self, p, lp) -> np.ndarray:
        p = np.asarray(p, dtype=complex)
        lp = np.asarray(lp, dtype=complex)
        b = p[..., None] * self.b_p + self.b_0
        for alpha, vector in self.caputo:
            b = b + np.exp((alpha - 1.0) * lp)[..., None] * vector
        return b

    def factor(self, coef: np.ndarray):
        """LU factors of Z = sum coef_t X_t (LAPACK band LU for wide narrow-band blocks)."""
        if self.banded:
            ab = (np.asarray(coef) @ self.Xband_flat).reshape(self.Xband.shape[1:])
            lu, piv, _ = lapack.zgbtrf(ab, self.bw, self.bw)
            return ("band", lu, piv)
        matrix = (np.asarray(coef) @ self.X_flat).reshape(self.nb, self.nb)
        lu, piv, _ = lapack.zgetrf(matrix)
        return ("dense", lu, piv)

    def solve_factored(self, fac, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=complex)
        if fac[0] == "band":
            x, _ = lapack.zgbtrs(fac[1], self.bw, self.bw, b, fac[2])
        else:
            x, _ = lapack.zgetrs(fac[1], fac[2], b)
        return x

    def logdet_factored(self, fac) -> complex:
        diag = fac[1][2 * self.bw] if fac[0] == "band" else np.diagonal(fac[1])
        swaps = int(np.sum(fac[2] != np.arange(self.nb)))
        with np.errstate(divide="ignore"):
            return complex(np.sum(np.log(diag.astype(complex))) + 1j * math.pi * swaps)

    def terms_times(self, u: np.ndarray) -> np.ndarray:
        """X_t @ u for every term matrix (T, nb), real BLAS on the two parts of u."""
        flat = self.X.reshape(-1, self.nb)
        out = flat @ u.real + 1j * (flat @ u.imag)
        return out.reshape(len(self.kinds), self.nb)

    def matrix(self, coef: np.ndarray) -> np.ndarray:
        return (np.asarray(coef, dtype=complex) @ self.X_flat).reshape(self.nb, self.nb)

    def resolve(self, p: np.ndarray, lp: np.ndarray) -> np.ndarray:
        """F = Z^-1 b at many points (N,) -> (N, nb)."""
        coef, _ = self.coefficients(p, lp)
        b = self.rhs(p, lp)
        if self.nb == 1:
            return b / (coef @ self.X_flat)
        if self.nb <= DENSE_STACK:
            Z = (coef @ self.X_flat).reshape(-1, self.nb, self.nb)
            return np.linalg.solve(Z, b[..., None])[..., 0]
        out = np.empty((p.size, self.nb), dtype=complex)
        for j in range(p.size):
            out[j] = self.solve_factored(self.factor(coef[j]), b[j])
        return out

    def phase(self, p: np.ndarray, lp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """arg f and |f'/f| of f = det Z(p) * prod_k (n_k p + 1)^rank(H_k) at many points (the
        factor removes the poles of Z on the cut and adds no zero off it);
        f'/f = tr(Z^-1 Z') + sum_k rank_k n_k / (n_k p + 1)."""
        coef, dcoef = self.coefficients(p, lp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if self.nb <= DENSE_STACK:
                Z = (coef @ self.X_flat).reshape(-1, self.nb, self.nb)
                dZ = (dcoef @ self.X_flat).reshape(-1, self.nb, self.nb)
                sign, _ = np.linalg.slogdet(Z)
                phase = np.angle(sign)
                try:
                    rate = np.trace(np.linalg.solve(Z, dZ), axis1=1, axis2=2)
                except np.linalg.LinAlgError:
                    rate = np.full(p.shape, np.inf, dtype=complex)
            else:
                # band LU only: log det at p and at p (1 + 1e-7) (the rate serves as a step bound)
                phase = np.empty(p.shape)
                rate = np.empty(p.shape, dtype=complex)
                step = 1e-7 * p
                coef2, _ = self.coefficients(p + step, lp + np.log1p(1e-7))
                for j in range(p.size):
                    here = self.logdet_factored(self.factor(coef[j]))
                    there = self.logdet_factored(self.factor(coef2[j]))
                    phase[j] = here.imag
                    diff = there - here
                    rate[j] = (diff.real + 1j * np.angle(np.exp(1j * diff.imag))) / step[j]
        for time, rank in zip(self.times, self.ranks):
            phase = phase + rank * np.angle(time * p + 1.0)
            rate = rate + rank * time / (time * p + 1.0)
        rate = np.where(np.isfinite(rate), rate, np.inf)
        return phase, np.abs(rate)

    # -- residues
    def pole(self, p: complex, U: np.ndarray, sheet: int = 0) -> _Pole:
        real = p.imag == 0.0
        lp = _log(p, sheet)
        _, dcoef = self.coefficients(p, lp)
        xu = np.array([self.terms_times(U[:, j]) for j in range(U.shape[1])])  # (m, T, nb)
        G = np.einsum("ka,t,btk->ab", U, dcoef, xu)
        size = np.einsum("t,jta->", np.abs(dcoef), np.abs(xu)) / U.shape[1]
        defective = bool(np.linalg.svd(G, compute_uv=False)[-1] <= 1e-11 * size)
        Ginv = np.linalg.pinv(G) if defective else np.linalg.inv(G)
        amplitude = U @ (Ginv @ (U.T @ self.rhs(p, lp)))
        if real:
            amplitude = amplitude.real.astype(complex)
        return _Pole(complex(p), U, Ginv, amplitude, 1.0 if real else 2.0, defective)

    def relative_eigenvalues(self, x: np.ndarray) -> np.ndarray:
        """Eigenvalues of (x, M)."""
        if self.nb == 1:
            return np.array([x[0, 0] / self.mass[0, 0]])
        return la.eigvalsh(x, self.mass)

    def elastic_frequency_bound(self) -> float:
        """A radius R beyond which Z(p) has no root (Rayleigh-quotient bound)."""
        gam = {}
        for (kind, par), x in zip(self.kinds, self.X):
            if kind == "m":
                continue
            ev = self.relative_eigenvalues(x)
            gam[(kind, par)] = max(float(np.max(ev)), 0.0)
        hmax = sum(v for (k, _), v in gam.items() if k == "h")
        x = 1.0 + sum(gam.values())
        for _ in range(200):
            rhs = gam.get(("k", 0.0), 0.0) + x * gam.get(("c", 0.0), 0.0) + 2.0 * hmax
            rhs += sum(v * x**par for (k, par), v in gam.items() if k == "a")
            x = math.sqrt(max(rhs, 0.0))
        radius = 1.25 * x + 1e-3
        if self.times:
            radius = max(radius, 2.02 / min(self.times))
        return radius


# ---- block decomposition --------------------------------------------------------------------------


def _all_matrices(system: LinearSystem) -> list[np.ndarray]:
    return [system.damping, system.stiffness] + [a for _, a, _ in system.creep] + [h for _, h in system.prony]


def _decompose(system: LinearSystem, decouple: bool = True) -> tuple[list[_Block], list[tuple[np.ndarray, np.ndarray, np.ndarray]], bool]:
    """Blocks and rigid parts (basis N, N^T M q0, N^T M v0) of the system; whether fully decoupled."""
    n = system.n
    matrices = _all_matrices(system)
    pattern = (system.mass != 0.0).astype(int)
    for x in matrices:
        pattern |= x != 0.0
    count, labels = connected_components(pattern, directed=False)
    blocks: list[_Block] = []
    rigid = []
    all_modes = True
    for c in range(count):
        index = np.flatnonzero(labels == c)
        sub = np.ix_(index, index)
        mass = system.mass[sub]
        chol = np.linalg.cholesky(mass)  # mass = L L^T
        linv = la.solve_triangular(chol, np.eye(len(index)), lower=True)
        tilde = [linv @ x[sub] @ linv.T for x in matrices]
        tilde = [0.5 * (t + t.T) for t in tilde]
        total = np.sum(tilde, axis=0) if tilde else np.zeros((len(index), len(index)))
        ev, vec = np.linalg.eigh(total)
        big = max(float(np.max(np.abs(ev))) if ev.size else 0.0, 1e-300)
        null = ev <= 1e-12 * big
        embed = np.zeros((n, len(index)))
        embed[index, :] = np.eye(len(index))
        back = embed @ linv.T  # xi (M-normalized coordinates of the component) -> q
        if np.any(null):
            basis_null = back @ vec[:, null]
            rigid.append((basis_null, basis_null.T @ system.mass @ system.q0, basis_null.T @ system.mass @ system.v0))
        moving = ~null
        if not np.any(moving):
            continue
        modes = _common_eigenvectors([vec[:, moving].T @ t @ vec[:, moving] for t in tilde]) if decouple else None
        if modes is not None:
            full = back @ vec[:, moving] @ modes
            for s in range(full.shape[1]):
                blocks.append(_Block(system, full[:, s : s + 1], "mode"))
            continue
        if len(index) == 1:
            blocks.append(_Block(system, back @ vec[:, moving], "mode"))
            continue
        all_modes = False
        if np.any(null):
            blocks.append(_Block(system, back @ vec[:, moving], "coupled"))
        else:
            blocks.append(_Block(system, embed, "coupled"))
    return blocks, rigid, all_modes


def _common_eigenvectors(matrices: list[np.ndarray]) -> np.ndarray | None:
    """Orthonormal V diagonalizing every (symmetric) matrix, or None when they do not commute."""
    size = matrices[0].shape[0]
    if size == 1:
        return np.ones((1, 1))
    weights = 1.0 + np.modf(np.arange(1, len(matrices) + 1) * 0.6180339887498949)[0]
    norms = [max(float(np.max(np.abs(x))), 0.0) for x in matrices]
    combo = sum(w * x / nm for w, x, nm in zip(weights, matrices, norms) if nm > 0.0)
    if not isinstance(combo, np.ndarray):
        return np.eye(size)
    _, vec = np.linalg.eigh(combo)
    for x, nm in zip(matrices, norms):
        if nm == 0.0:
            continue
        d = vec.T @ x @ vec
        off = d - np.diag(np.diag(d))
        if np.max(np.abs(off)) > 1e-11 * nm:
            return None
    return vec


# ---- roots ---------------------------------------------------------------------------------------------


def _rational_poles(block: _Block) -> list[_Pole]:
    """Roots of a rational Z_b (no creep): eigenvalues of the linearization in (x, v, y_k)."""
    nb = block.nb
    X = dict()
    for (kind, par), x in zip(block.kinds, block.X):
        X.setdefault(kind, []).append((par, x))
    mass = block.mass
    damping = X.get("c", [(0.0, np.zeros((nb, nb)))])[0][1]
    kmom = X.get("k", [(0.0, np.zeros((nb, nb)))])[0][1].copy()
    factors = []
    for time, h in X.get("h", []):
        kmom = kmom + h
        ev, vec = np.linalg.eigh(h)
        keep = ev > 1e-12 * max(np.max(np.abs(ev)), 1e-300)
        factors.append((time, vec[:, keep] * np.sqrt(ev[keep])))
    extra = sum(f.shape[1] for _, f in factors)
    size = 2 * nb + extra
    A = np.zeros((size, size))
    E = np.eye(size)
    A[:nb, nb : 2 * nb] = np.eye(nb)
    A[nb : 2 * nb, :nb] = -kmom
    A[nb : 2 * nb, nb : 2 * nb] = -damping
    E[nb : 2 * nb, nb : 2 * nb] = mass
    at = 2 * nb
    for time, f in factors:
        r = f.shape[1]
        A[nb : 2 * nb, at : at + r] = f
        A[at : at + r, :nb] = f.T / time
        A[at : at + r, at : at + r] = -np.eye(r) / time
        at += r
    values, vectors = la.eig(A, E)
    scale = max(float(np.max(np.abs(values))), 1e-300)
    poles = []
    for i in np.argsort(-values.imag):
        lam = values[i]
        real = abs(lam.imag) <= 1e-13 * abs(lam) + 1e-15 * scale
        if lam.imag < 0 and not real:
            continue  # the conjugate of an upper root
        p = complex(lam.real, 0.0) if real else complex(lam)
        u = vectors[:nb, i]
        if real:
            u = _real_basis(u[:, None])[:, 0]
        p, u = _polish(block, p, u, real)
        poles.append(block.pole(p, u[:, None]))
    return poles


def _real_basis(U: np.ndarray) -> np.ndarray:
    """A real basis of the span of (nearly real) complex vectors."""
    stacked = np.hstack([U.real, U.imag])
    u, s, _ = np.linalg.svd(stacked, full_matrices=False)
    return u[:, : U.shape[1]].astype(complex)


def _polish(block: _Block, p: complex, u: np.ndarray, real: bool) -> tuple[complex, np.ndarray]:
    """A few Newton steps on Z_b at tau = 1 (keeps the root real when it is)."""
    best = (p, u / np.linalg.norm(u))
    try:
        q, w, ok = _newton(block, p, u, 1.0, maxit=4, rtol=1e-15)
    except (FloatingPointError, ValueError, np.linalg.LinAlgError):
        return best
    if np.isfinite(q) and abs(q - p) <= 1e-8 * max(abs(p), 1e-300) + 1e-300:
        if real:
            q = complex(q.real, 0.0)
            w = _real_basis(w[:, None])[:, 0]
        return q, w
    return best


def _log(p: complex, sheet: int = 0) -> complex:
    """log p on the principal sheet (sheet 0) or continued across the cut from above (sheet 1:
    arg p in (0, 2 pi), the sheet that lies just below the upper edge of the cut)."""
    if p == 0:
        return complex(-745.0, 0.0)
    lp = complex(np.log(p))
    if sheet and p.imag < 0:
        lp += 2j * math.pi
    return lp


def _newton(block: _Block, p: complex, u: np.ndarray, tau: float, maxit: int = 20, rtol: float = 1e-14, sheet: int = 0):
    """Nonlinear inverse iteration for Z_tau(p) u = 0: w = Z^-1 Z' u, p <- p - 1/(u^H w)."""
    u = np.asarray(u, dtype=complex)
    u = u / np.linalg.norm(u)
    previous = math.inf
    for _ in range(maxit):
        lp = _log(p, sheet)
        coef, dcoef = block.coefficients(p, lp, tau)
        fac = block.factor(coef)
        w = block.solve_factored(fac, np.tensordot(dcoef, block.terms_times(u), 1))
        cw = np.vdot(u, w)
        if not np.isfinite(cw) or cw == 0:
            # Z(p) exactly singular: p is a root, u its null vector
            return p, u, True
        step = 1.0 / cw
        p = p - step
        norm = np.linalg.norm(w)
        if not np.isfinite(norm) or norm == 0:
            return p, u, False
        u = w / norm
        size = abs(step)
        if size <= rtol * abs(p):
            return p, u, True
        if size <= 1e-12 * abs(p) and size >= 0.5 * previous:
            return p, u, True  # rounding floor
        previous = size
    return p, u, False


@dataclass
class _Left:
    """A track that reached the cut near p (its root left the principal sheet)."""

    p: complex


def _in_sheet(p: complex) -> bool:
    return p.imag > 0.0 and np.isfinite(p)


def _tau_derivative(block: _Block, p: complex, u: np.ndarray, tau: float) -> complex:
    """dp/dtau along a root of Z_tau: -(u^T dZ/dtau u)/(u^T dZ/dp u) (Z_tau is complex symmetric)."""
    lp = np.log(p)
    _, dcoef = block.coefficients(p, lp, tau)
    dtau = np.zeros(len(block.kinds), dtype=complex)
    for t, (kind, par) in enumerate(block.kinds):
        if kind == "c":
            dtau[t] = p
        elif kind == "a":
            dtau[t] = np.exp(par * lp) - 1.0
        elif kind == "h":
            dtau[t] = -1.0 / (par * p + 1.0)
    xu = block.terms_times(u)
    return complex(-(u @ (dtau @ xu)) / (u @ (dcoef @ xu)))


def _track(block: _Block, p: complex, u: np.ndarray, max_step: float = 0.125):
    """Follow a root of Z_tau from tau = 0 to 1 (tangent predictor, Newton corrector).

    A step is taken when the corrector converges fast, stays on the sheet and moves the root little
    compared with the predicted motion (so that it cannot jump to a neighbouring root); otherwise
    it is halved. (The null vector may turn fast inside a cluster of nearly equal roots.)
    Returns (p, u) at tau = 1, or None when the root leaves the principal sheet through the cut.
    """
    tau = 0.0
    step = max_step / 4
    u = np.asarray(u, dtype=complex)
    while tau < 1.0:
        new_tau = min(1.0, tau + step)
        try:
            guess = p + _tau_derivative(block, p, u, tau) * (new_tau - tau)
        except (ZeroDivisionError, FloatingPointError):
            guess = p
        if not (np.isfinite(guess) and _in_sheet(guess)):
            guess = p
        q, w, ok = _newton(block, guess, u, new_tau, maxit=8, rtol=1e-9)
        accept = ok and _in_sheet(q)
        accept = accept and abs(q - guess) <= 0.1 * abs(guess - p) + 1e-3 * (new_tau - tau) * abs(p)
        if accept:
            tau, p, u = new_tau, q, w
            step = min(max_step, step * 1.5)
            continue
        step /= 2
        if step < 1e-7:
            if np.angle(p) > math.pi - 0.2 or abs(p) < 1e-8:
                return _Left(p)  # the root reaches the cut: it leaves the principal sheet
            return "failed"
    q, w, ok = _newton(block, p, u, 1.0, maxit=8, rtol=1e-15)
    if ok and _in_sheet(q):
        return q, w
    return p, u


def _winding(block: _Block, radius: float, eps: float, phi0: float, phi1: float) -> float:
    """(1/2 pi) * change of arg f (see :meth:`_Block.phase`) around the sector
    {eps < |p| < radius, phi0 < arg p < phi1}, arg taken continuously (log p = ln r + i phi, so
    that a sector across the negative axis counts the roots of Z continued from above the cut).

    Samples are refined until neighbouring phases differ by less than 0.6 and the spacing is
    below 1.2 / |d log f / du| at both ends, so that a zero close to the contour cannot slip
    between two samples with a full turn of the phase.
    """
    log_r, log_e = math.log(radius), math.log(eps)
    span = phi1 - phi0

    def arc(rho, log_rho, start, stop):
        def path(u):
            phi = start + (stop - start) * u
            return rho * np.exp(1j * phi), log_rho + 1j * phi, abs(stop - start) * rho * np.ones_like(u)
        return path

    def ray(phi, lr_start, lr_stop):
        def path(u):
            lr = lr_start + (lr_stop - lr_start) * u
            p = np.exp(lr + 1j * phi)
            return p, lr + 1j * phi, abs(lr_stop - lr_start) * np.abs(p)
        return path

    def sample(path, u):
        p, lp, speed = path(u)
        phase, rate = block.phase(p, lp)
        return phase, rate * speed

    pieces = [
        (arc(radius, log_r, phi0, phi1), int(4 * block.nb * span / math.pi) + 64),
        (ray(phi1, log_r, log_e), 4 * block.nb + 128),
        (arc(eps, log_e, phi1, phi0), 32),
        (ray(phi0, log_e, log_r), 4 * block.nb + 128 if phi0 != 0.0 else 64),
    ]
    total = 0.0
    for path, start in pieces:
        u = np.linspace(0.0, 1.0, start)
        phase, rate = sample(path, u)
        for _ in range(60):
            d = np.angle(np.exp(1j * np.diff(phase)))
            spacing = np.diff(u) * np.maximum(rate[:-1], rate[1:])
            bad = np.flatnonzero((np.abs(d) > 0.6) | (spacing > 1.2))
            if bad.size == 0:
                break
            if u.size + bad.size > 400000:
                raise NumericalError("argument-principle count did not resolve (a root lies on the contour?)")
            mid = 0.5 * (u[bad] + u[bad + 1])
            new_phase, new_rate = sample(path, mid)
            u = np.concatenate([u, mid])
            phase = np.concatenate([phase, new_phase])
            rate = np.concatenate([rate, new_rate])
            order = np.argsort(u)
            u, phase, rate = u[order], phase[order], rate[order]
        else:
            raise NumericalError("argument-principle count did not resolve (a root lies on the contour?)")
        total += float(np.sum(np.angle(np.exp(1j * np.diff(phase)))))
    return total / (2.0 * math.pi)


def _count(block: _Block, radius: float, eps: float, phi0: float, phi1: float) -> int:
    count = _winding(block, radius, eps, phi0, phi1)
    expected = int(round(count))
    if abs(count - expected) > 0.05 or expected < 0:
        raise NumericalError(f"argument-principle count of the roots is not an integer ({count:.3f})")
    return expected


THETA_CUT = 0.1  # half-width (rad) of the wedge about the cut whose roots are counted on the continued sheet


def _continued_arg(p: complex) -> float:
    """arg p in (0, 2 pi) (sheet 1: continued across the negative axis from above)."""
    phi = float(np.angle(p))
    return phi + 2.0 * math.pi if phi < 0 else phi


def _creep_poles(block: _Block) -> list[_Pole]:
    """Principal-sheet roots of a block with creep.

    The upper half plane is split into the sector arg p < pi - THETA_CUT and the wedge about the
    cut, pi - THETA_CUT < arg p < pi + THETA_CUT, counted with Z continued across the cut from
    above (roots close to the cut, such as relaxation roots of hereditary elements, then lie
    inside a region, not next to its boundary, whichever side of the cut they are on). Sector
    roots come from continuation and deflated Newton; wedge roots from deflated Newton on the
    continued sheet. Wedge roots above the cut are poles; all wedge roots are kept in
    ``block.near_cut`` to be subtracted from the cut integrand.
    """
    nb = block.nb
    start = np.zeros((nb, nb))
    for (kind, _), x in zip(block.kinds, block.X):
        if kind in ("k", "a", "h"):
            start = start + x
    w2, vecs = la.eigh(start, block.mass)
    if np.min(w2) <= 1e-14 * max(np.max(np.abs(w2)), 1e-300):
        raise NumericalError(
            "a creep block has a static mode held by no stiffness or creep element (a pole at the branch point "
            "p = 0); the exact Laplace back end cannot take it, use backend = \"timestep\""
        )
    radius = block.elastic_frequency_bound()
    eps = min(1e-9 * math.sqrt(float(np.min(w2))), 1e-6 * radius)
    edge = math.pi - THETA_CUT
    in_sector = lambda p: _in_sheet(p) and np.angle(p) < edge  # noqa: E731
    expected = _count(block, radius, eps, 0.0, edge)
    in_wedge = _count(block, radius, eps, edge, math.pi + THETA_CUT)
    found: list[tuple[complex, np.ndarray]] = []
    near: list[tuple[complex, np.ndarray]] = []
    origin: list[int] = []
    retry: set[int] = set()
    for s in range(nb):
        result = _track(block, 1j * math.sqrt(w2[s]), vecs[:, s])
        if isinstance(result, tuple):
            if in_sector(result[0]):
                found.append(result)
                origin.append(s)
            else:
                near.append(result)
        elif isinstance(result, _Left):
            block.exits.append(result.p)
        elif result == "failed":
            retry.add(s)
    roots, duplicated = _distinct_roots(block, found)
    if _multiplicity(roots) != expected and (retry or duplicated):
        # follow the failed tracks and those that collided again, with small steps
        for (p, _), s in zip(found, origin):
            if any(abs(p - d) <= 1e-6 * abs(d) for d in duplicated):
                retry.add(s)
        for s in sorted(retry):
            result = _track(block, 1j * math.sqrt(w2[s]), vecs[:, s], max_step=1.0 / 128)
            if isinstance(result, tuple):
                (found if in_sector(result[0]) else near).append(result)
        roots, duplicated = _distinct_roots(block, found)
    if _multiplicity(roots) < expected:
        roots = _deflated_search(block, roots, expected, radius, duplicated, in_sector)
    if _multiplicity(roots) != expected:
        raise NumericalError(
            f"found {_multiplicity(roots)} principal-sheet roots where the argument principle counts {expected}; "
            "use backend = \"timestep\""
        )
    wedge = _wedge_roots(block, in_wedge, near, roots, radius, eps)
    block.near_cut = [block.pole(p, u[:, None], sheet=1) for p, u in wedge]
    above = [(p, u[:, None]) for p, u in wedge if p.imag > 0]
    block.root_count = expected + len(above)
    return [block.pole(p, U) for p, U in roots + above]


def _wedge_roots(block: _Block, expected: int, initial, sector_roots, radius: float, eps: float):
    """The `expected` roots of Z continued across the cut from above with |arg p - pi| < THETA_CUT:
    deflated Newton on the continued sheet from seeds at the Prony poles, where tracks left the
    sheet, and along the cut, repeated from each seed while it yields new roots."""
    roots: list[tuple[complex, np.ndarray]] = []

    def inside(p: complex) -> bool:
        return np.isfinite(p) and abs(_continued_arg(p) - math.pi) < THETA_CUT and eps < abs(p) < radius

    def add(p: complex, u: np.ndarray) -> bool:
        if not inside(p) or any(abs(p - q) <= 1e-10 * abs(p) for q, _ in roots):
            return False
        roots.append((p, u / np.linalg.norm(u)))
        return True

    for p, u in initial:
        add(p, u)
    # relaxation roots next to each Prony pole -1/n_k: with zeta = n_k p + 1, Z = Z_reg - H_k / zeta,
    # so H_k x = zeta Z_reg x with Z_reg frozen at the pole gives starting values and vectors
    for k, (time, rank) in enumerate(zip(block.times, block.ranks)):
        if len(roots) >= expected:
            break
        p0 = complex(-1.0 / time, 0.0)
        with np.errstate(all="ignore"):
            coef, _ = block.coefficients(p0, complex(math.log(1.0 / time), math.pi))
        index = [t for t, (kind, par) in enumerate(block.kinds) if kind == "h"][k]
        coef[index] = 1.0
        H = block.X[index]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                zeta, vectors = la.eig(H, block.matrix(coef))
            except (la.LinAlgError, ValueError):
                continue
        size = np.nanmax(np.abs(zeta[np.isfinite(zeta)])) if np.any(np.isfinite(zeta)) else 0.0
        for z, x in zip(zeta, vectors.T):
            if len(roots) >= expected:
                break
            if not np.isfinite(z) or abs(z) <= 1e-12 * size:
                continue
            q, w, ok = _newton(block, complex((z - 1.0) / time), x, 1.0, maxit=30, rtol=1e-15, sheet=1)
            if ok:
                add(q, w)
    seeds = [-1.0 / t for t in block.times] + [-abs(p) for p in block.exits] + [-abs(p) for p, _ in initial]
    seeds += list(-np.geomspace(max(eps * 10, radius * 1e-6), radius, 48))
    known_sector = [p for p, _ in sector_roots]
    for seed in seeds:
        if len(roots) >= expected:
            break
        for _ in range(sum(block.ranks) + expected + 2):
            if len(roots) >= expected:
                break
            progress = False
            for theta in (1e-9, 1e-3, -1e-3, 3e-2):
                start = abs(seed) * np.exp(1j * (math.pi - theta))
                deflate = np.array([p for p, _ in roots] + known_sector, dtype=complex)
                q, ok = _det_newton(block, complex(start), 1, deflate, np.ones(deflate.size), radius)
                if not (ok and inside(q)):
                    continue
                u = _null_vector(block, q, 1)
                polished, w, ok = _newton(block, q, u, 1.0, maxit=6, rtol=1e-15, sheet=1)
                if not (ok and abs(polished - q) <= 1e-6 * abs(q)):
                    continue
                if add(polished, w):
                    progress = True
                    break
            if not progress:
                break
    if len(roots) != expected:
        raise NumericalError(
            f"found {len(roots)} roots next to the branch cut where the argument principle counts {expected}; "
            "use backend = \"timestep\""
        )
    return roots


def _multiplicity(roots) -> int:
    return sum(U.shape[1] for _, U in roots)


def _distinct_roots(block: _Block, found):
    """Merge tracks that ended on the same root. Returns (roots, duplicated root values).

    Two results are one root when they coincide to 1e-10 (relative) or to 1e-6 with the same
    null vector; coinciding results with independent null vectors form a multiple root (its
    multiplicity the dimension of the null space of Z, checked by SVD).
    """
    groups: list[list[tuple[complex, np.ndarray]]] = []
    for p, u in found:
        u = np.asarray(u, dtype=complex) / np.linalg.norm(u)
        for group in groups:
            q, v = group[0]
            close = abs(p - q) <= 1e-10 * abs(q)
            same = abs(p - q) <= 1e-6 * abs(q) and abs(np.vdot(v, u)) >= 0.99
            if close or same:
                group.append((p, u))
                break
        else:
            groups.append([(p, u)])
    roots = []
    duplicated = []
    for group in groups:
        p = group[0][0]
        if len(group) == 1:
            roots.append((p, group[0][1][:, None]))
            continue
        vectors = np.array([u for _, u in group]).T
        left, sv, _ = np.linalg.svd(vectors, full_matrices=False)
        rank = int(np.sum(sv > 1e-3 * sv[0]))
        if rank > 1:
            coef, _ = block.coefficients(p, np.log(p))
            _, zs, vh = np.linalg.svd(block.matrix(coef))
            nullity = int(np.sum(zs <= 1e-8 * zs[0]))
            if nullity >= rank:
                roots.append((p, vh[-nullity:].conj().T.copy()))  # right null vectors (Z^T = Z: left ones too)
                continue
        roots.append((p, left[:, :1]))
        duplicated.append(p)
    return roots, duplicated


def _deflated_search(block: _Block, roots, expected: int, radius: float, duplicated, accept=None):
    """Newton on det Z(p) / prod (p - p_j)^m_j (the known roots and their conjugates divided out),
    d/dp log det Z = tr(Z^-1 Z'), from seeds near the duplicated and known roots, then a polar grid."""
    roots = list(roots)
    seeds = []
    for p in list(duplicated) + [p for p, _ in roots]:
        for k in range(4):
            seeds.append(p * (1.0 + 0.02 * np.exp(1j * (0.3 + k * math.pi / 2))))
    for p in block.exits + [-1.0 / t for t in block.times]:  # roots near the cut
        for theta in (1e-5, 1e-3, 3e-2, 0.2):
            seeds.append(abs(p) * np.exp(1j * (math.pi - theta)))
    for magnitude in np.geomspace(radius * 1e-4, radius, 12):
        for angle in np.array([0.5, 0.7, 0.3, 0.85, 0.15, 0.95, 0.05]) * math.pi:
            seeds.append(magnitude * complex(math.cos(angle), math.sin(angle)))
    for seed in seeds:
        if _multiplicity(roots) >= expected:
            break
        known = np.array([p for p, _ in roots])
        mult = np.array([U.shape[1] for _, U in roots])
        p, ok = _det_newton(block, complex(seed), 0, known, mult, radius, maxit=80)
        if not (ok and _in_sheet(p) and abs(p) < radius and (accept is None or accept(p))):
            continue
        u = _null_vector(block, p, 0)
        q, w, ok = _newton(block, p, u, 1.0, maxit=6, rtol=1e-15)
        if not (ok and abs(q - p) <= 1e-6 * abs(p) and _in_sheet(q) and (accept is None or accept(q))):
            continue  # not confirmed by inverse iteration (a false stationary point)
        p, u = q, w
        if np.any(np.abs(known - p) <= 1e-10 * abs(p)):
            continue
        roots.append((p, u[:, None]))
    return roots


def _det_newton(block: _Block, p: complex, sheet: int, known: np.ndarray, mult: np.ndarray, radius: float, maxit: int = 60):
    """Newton on f(p) = det Z(p) prod_k (n_k p + 1)^rank_k / prod_j ((p - p_j)(p - conj p_j))^m_j:
    f'/f = tr(Z^-1 Z') + sum_k rank_k n_k/(n_k p + 1) - sum_j m_j (1/(p - p_j) + 1/(p - conj p_j)).
    The Prony factor removes the poles of Z; the known roots are divided out (deflation; on sheet
    1, the continuation across the cut from above, the conjugates are no roots and stay)."""
    previous = math.inf
    for _ in range(maxit):
        if not np.isfinite(p) or abs(p) > 2 * radius or p == 0:
            return p, False
        coef, dcoef = block.coefficients(p, _log(p, sheet))
        with np.errstate(all="ignore"):
            g = np.trace(block.solve_factored(block.factor(coef), block.matrix(dcoef).astype(complex)))
        for time, rank in zip(block.times, block.ranks):
            g += rank * time / (time * p + 1.0)
        if known.size:
            g -= np.sum(mult / (p - known))
            if sheet == 0:
                g -= np.sum(mult / (p - known.conj()))
        if not np.isfinite(g) or g == 0:
            return p, False
        new = p - 1.0 / g
        if sheet == 0 and p.imag > 0 and new.imag < 0 and new.real < 0:
            new = new.conjugate()  # crossed the cut: the upper half sees f(conj p) = conj f(p)
        size = abs(new - p)
        p = new
        if size <= 1e-14 * abs(p) or (size <= 1e-9 * abs(p) and size >= 0.5 * previous):
            return p, True  # converged, or at the rounding floor (polished by inverse iteration)
        previous = size
    return p, False


def _null_vector(block: _Block, p: complex, sheet: int) -> np.ndarray:
    """Null vector of Z(p) at a root p, by inverse iteration."""
    coef, _ = block.coefficients(p, _log(p, sheet))
    fac = block.factor(coef)
    u = np.random.default_rng(7).standard_normal(block.nb) + 0j
    with np.errstate(all="ignore"):
        for _ in range(3):
            w = block.solve_factored(fac, u)
            norm = np.linalg.norm(w)
            if not np.isfinite(norm) or norm == 0:
                break
            u = w / norm
    return u


# ---- analysis and evaluation ------------------------------------------------------------------------


@dataclass
class _Analysis:
    system: LinearSystem
    blocks: list[_Block]
    rigid: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
    decoupled: bool


def _analyse(system: LinearSystem, decouple: bool = True) -> _Analysis:
    blocks, rigid, decoupled = _decompose(system, decouple)
    for block in blocks:
        block.poles = _creep_poles(block) if block.has_cut else _rational_poles(block)
        block.clusters = _clusters(block)
    return _Analysis(system, blocks, rigid, decoupled)


CLUSTER_GAP = 1e-3  # roots closer than this (relative) are summed together by a contour integral


@dataclass
class _Cluster:
    members: list[int]
    center: complex
    diameter: float
    room: float  # largest radius of a circle about the center enclosing no other singularity / 3


@dataclass
class _Contour:
    """(1/2 pi i) \\oint e^{p t} F(p) dp about a cluster of nearly equal roots, by the trapezoidal
    rule on a circle: the sum of their residues without the ill-conditioned single residues."""

    members: list[int]
    nodes: np.ndarray  # (N,)
    weights: np.ndarray  # (N,) includes dp/(2 pi i) and the factor 2 of a complex pair
    values: np.ndarray  # (N, nb) F at the nodes
    real: bool


def _clusters(block: _Block) -> list[_Cluster]:
    """Groups of singular points of F closer than CLUSTER_GAP (relative) to one another.

    The points are the upper and real poles and the conjugates of the upper ones. A group inside
    the upper half plane is a complex cluster (its pair of circles gives twice the real part); a
    group that holds a pole and its conjugate, or real poles, is centred on the real axis.
    """
    poles = block.poles
    points, owner, side = [], [], []
    for k, pole in enumerate(poles):
        points.append(pole.p)
        owner.append(k)
        side.append(0 if pole.p.imag == 0.0 else 1)
        if pole.p.imag != 0.0:
            points.append(pole.p.conjugate())
            owner.append(k)
            side.append(-1)
    points = np.array(points, dtype=complex)
    if points.size < 2:
        return []
    parent = list(range(points.size))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(points.size):
        for j in range(i):
            if abs(points[i] - points[j]) <= CLUSTER_GAP * max(abs(points[i]), abs(points[j])):
                parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(points.size):
        groups.setdefault(find(i), []).append(i)
    clusters = []
    for group in groups.values():
        sides = {side[i] for i in group}
        if len(group) < 2 or sides == {-1}:
            continue
        real = -1 in sides or 0 in sides
        center = complex(np.mean(points[group]))
        if real:
            center = complex(center.real, 0.0)
        diameter = float(np.max(np.abs(points[group] - center)))
        outside = np.ones(points.size, dtype=bool)
        outside[group] = False
        if not real:  # the mirror group is outside too
            outside[[i for i in range(points.size) if owner[i] in {owner[g] for g in group}]] = False
            mirror = np.abs(points[[i for i in range(points.size) if owner[i] in {owner[g] for g in group} and side[i] == -1]] - center)
        else:
            mirror = np.empty(0)
        others = np.concatenate([np.abs(points[outside] - center), mirror])
        room = float(np.min(others)) if others.size else abs(center) + 1.0
        if block.has_cut:  # the circle must not reach the cut (-inf, 0]
            room = min(room, abs(center.imag) if center.real < 0 else abs(center))
        members = sorted({owner[i] for i in group})
        clusters.append(_Cluster(members, center, diameter, room / 3.0))
    return clusters


def _contours(block: _Block, t_max: float, tol_rel: float = 1e-13) -> list[_Contour]:
    """Contours about the clusters whose circle fits: radius >= 4 x the cluster's size, within its
    room, and small enough that e^{rho t} does not amplify rounding beyond the tolerance."""
    contours = []
    for cluster in block.clusters:
        decay = -cluster.center.real
        t_eff = min(t_max, 40.0 / decay) if decay > 0 else t_max
        rho_time = max(math.log(max(tol_rel, 1e-15) / 1e-16) / max(t_eff, 1e-300), 0.9 * max(decay, 0.0))
        rho = min(cluster.room, rho_time)
        if rho < 4.0 * cluster.diameter or rho <= 0:
            continue
        count = int(min(512, 40 + math.ceil(math.e * rho * t_eff)))
        theta = 2.0 * math.pi * (np.arange(count) + 0.5) / count
        shift = rho * np.exp(1j * theta)
        nodes = cluster.center + shift
        real = cluster.center.imag == 0.0
        weights = shift / count * (1.0 if real else 2.0)
        with np.errstate(all="ignore"):
            values = block.resolve(nodes, np.log(nodes))
        contours.append(_Contour(cluster.members, nodes, weights, values, real))
    return contours


def _pole_part(block: _Block, times: np.ndarray, contours: list[_Contour] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sum over the poles of w Re(c e^{p t}) and its derivative, block coordinates (N, nb)."""
    zero = np.zeros((times.size, block.nb))
    xq, xv = zero, zero.copy()
    contours = contours or []
    covered = {m for contour in contours for m in contour.members}
    single = [pole for k, pole in enumerate(block.poles) if k not in covered]
    if any(pole.defective for pole in single):
        bad = next(pole for pole in single if pole.defective)
        raise NumericalError(f"the root p = {bad.p:.6g} of the Laplace denominator is defective (a repeated root); "
                             "perturb a parameter slightly or use backend = \"timestep\"")
    if single:
        p = np.array([pole.p for pole in single])
        c = np.array([pole.weight * pole.amplitude for pole in single])  # (K, nb)
        e = np.exp(np.outer(times, p))
        xq = xq + (e @ c).real
        xv = xv + (e @ (p[:, None] * c)).real
    for contour in contours:
        e = np.exp(np.outer(times, contour.nodes)) * contour.weights
        xq = xq + (e @ contour.values).real
        xv = xv + (e @ (contour.nodes[:, None] * contour.values)).real
    return xq, xv


def _feature_scales(block: _Block, t_max: float) -> tuple[float, float]:
    """ln of the smallest and largest magnitudes where the cut integrand changes character."""
    scales = [1.0 / t_max]
    powers = {"m": 2.0, "c": 1.0, "k": 0.0}
    entries = []
    for (kind, par), x in zip(block.kinds, block.X):
        ev = block.relative_eigenvalues(x)
        pos = ev[ev > 1e-14 * max(np.max(np.abs(ev)), 1e-300)]
        if pos.size == 0:
            continue
        power = par if kind == "a" else powers.get(kind, 0.0)
        if kind == "h":
            scales.append(1.0 / par)
            power = 0.0
        entries.append((power, float(np.min(pos)), float(np.max(pos))))
    for i, (e1, lo1, hi1) in enumerate(entries):
        for e2, lo2, hi2 in entries[i + 1 :]:
            if abs(e1 - e2) < 1e-12:
                continue
            for a in (lo1, hi1):
                for b in (lo2, hi2):
                    scales.append((b / a) ** (1.0 / (e1 - e2)))
    scales += [abs(pole.p) for pole in block.poles if pole.p != 0]
    scales = [s for s in scales if s > 0 and np.isfinite(s)]
    return math.log(min(scales)), math.log(max(scales))


NEAR_CUT = 0.3  # poles within this angle of the cut are subtracted from the cut integrand


def _exp_e1(z: np.ndarray) -> np.ndarray:
    """e^z E1(z) (principal branch, |arg z| < pi), without overflow for large |z|."""
    z = np.asarray(z, dtype=complex)
    out = np.empty_like(z)
    big = np.abs(z) > 40.0
    small = ~big
    out[small] = np.exp(z[small]) * special.exp1(z[small])
    if np.any(big):
        zb = z[big]
        term = 1.0 / zb
        total = term.copy()
        for k in range(1, 40):
            term = -term * k / zb
            total += term
        out[big] = total
    return out


def _near_cut_singularities(block: _Block, extra_seeds=(), known=None) -> list[tuple[complex, np.ndarray]]:
    """Poles of F continued from the upper edge of the cut that lie close to the cut: principal
    roots just above it and roots of the next sheet just below it (such as the relaxation roots
    of hereditary elements, which sit next to the Prony poles -1/n_k, up to rank(H_k) of them).
    Each is (p, residue of F).

    Their pole parts make narrow peaks in the cut integrand; they are subtracted there and
    integrated exactly (exponential integrals) instead. The search runs deflated Newton on the
    next sheet from seeds at the Prony poles, where tracks left the sheet, at the mirror images
    of near-cut principal roots and at ``extra_seeds`` (magnitudes of peaks seen in the cut
    integrand), repeating from each seed while it yields new roots.
    """
    if known is None:
        found: list[tuple[complex, np.ndarray]] = []
        for pole in block.poles:
            if pole.p.imag > 0 and np.angle(pole.p) > math.pi - NEAR_CUT and not pole.defective:
                found.append((pole.p, pole.amplitude))
    else:
        found = list(known)
    seeds = [-1.0 / t for t in block.times] + list(block.exits) + list(extra_seeds)
    seeds += [pole.p.conjugate() for pole in block.poles if pole.p.imag > 0 and np.angle(pole.p) > math.pi - NEAR_CUT]
    secondary: list[complex] = [p for p, _ in found if p.imag < 0]
    radius = block.elastic_frequency_bound()
    budget = sum(block.ranks) + 3
    for seed in seeds:
        new_here = 0
        progress = True
        while progress and new_here < budget:
            progress = False
            for theta in (1e-9, 1e-3, 3e-2):
                start = abs(seed) * np.exp(-1j * (math.pi - theta))  # just below the cut, on the next sheet
                deflate = np.array(secondary, dtype=complex)
                q, ok = _det_newton(block, start, 1, deflate, np.ones(deflate.size), radius)
                if not (ok and q.imag < 0 and q.real < 0 and abs(np.angle(q)) > math.pi - NEAR_CUT):
                    continue
                if any(abs(q - x) <= 1e-9 * abs(q) for x in secondary):
                    continue
                u = _null_vector(block, q, 1)
                polished, w, ok = _newton(block, q, u, 1.0, maxit=6, rtol=1e-15, sheet=1)
                if not (ok and abs(polished - q) <= 1e-6 * abs(q) and polished.imag < 0):
                    continue
                q, u = polished, w
                if any(abs(q - x) <= 1e-9 * abs(q) for x in secondary):
                    continue
                secondary.append(q)
                new_here += 1
                progress = True
                pole = block.pole(q, u[:, None], sheet=1)
                if not pole.defective:
                    found.append((q, pole.amplitude))
    return found


class _CutQuadrature:
    """Trapezoidal rule for the branch-cut integral of one creep block."""

    def __init__(self, block: _Block, s0: float, s_hi: float, singular=None) -> None:
        self.block = block
        if singular is None:
            singular = [(pole.p, pole.amplitude) for pole in block.near_cut if not pole.defective]
        self.singular = singular
        self.s0 = s0
        self.s_hi = s_hi
        # x(s) = s - exp(-(s - s0)) reaches LOG_R_MIN at s_lo
        target = -LOG_R_MIN + self.s0
        u = math.log(max(target, 1.0))
        for _ in range(50):
            u = math.log(max(target - u, 1.0))
        self.s_lo = self.s0 - u - 1e-9
        self.s = np.empty(0)
        self.r = np.empty(0)
        self.g = np.empty((0, block.nb))  # dr/ds * Im F / pi at the nodes

    def add(self, s: np.ndarray) -> None:
        expo = np.exp(-(s - self.s0))
        x = s - expo
        r = np.exp(x)
        drds = r * (1.0 + expo)
        p = -r + 0j
        F = self.block.resolve(p, x + 1j * math.pi)
        for pole, residue in self.singular:
            F = F - residue[None, :] / (p - pole)[:, None]
        g = drds[:, None] * F.imag / math.pi
        self.s = np.concatenate([self.s, s])
        self.r = np.concatenate([self.r, r])
        self.g = np.concatenate([self.g, g])

    def evaluate(self, times: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Cut parts of xi and xi' at the times (N, nb)."""
        e = np.exp(-np.outer(times, self.r))
        weighted = h * self.g
        q, v = -(e @ weighted), e @ (self.r[:, None] * weighted)
        positive = times > 0
        for pole, residue in self.singular:
            # int_0^inf e^{-r t} / (-r - pole) dr = -e^{pole t} E1(pole t)
            ee = _exp_e1(pole * times[positive])
            q[positive] += (ee[:, None] * residue[None, :]).imag / math.pi
            v[positive] += ((pole * ee - 1.0 / times[positive])[:, None] * residue[None, :]).imag / math.pi
        return q, v

    def peaks(self, count: int = 8) -> list[float]:
        """r of the sharpest local maxima of |integrand| on the current nodes (seeds for poles
        close to the cut that the search missed)."""
        order = np.argsort(self.s)
        size = np.max(np.abs(self.g[order]), axis=1)
        if size.size < 5:
            return []
        inner = np.arange(2, size.size - 2)
        base = np.maximum(size[inner - 2], size[inner + 2])
        sharp = (size[inner] > size[inner - 1]) & (size[inner] >= size[inner + 1]) & (size[inner] > 3.0 * base)
        picks = inner[sharp]
        picks = picks[np.argsort(-size[picks])][:count]
        return [float(self.r[order][k]) for k in picks]

    def tails(self, t_min: float) -> float:
        """Size of the q and v integrands at the two ends of the range (at the earliest time)."""
        lo, hi = np.argmin(self.s), np.argmax(self.s)
        left = np.max(np.abs(self.g[lo])) * max(1.0, self.r[lo])
        right = np.max(np.abs(self.g[hi])) * max(1.0, self.r[hi]) * math.exp(-self.r[hi] * t_min)
        return float(max(left, right))


def _probe_times(times: np.ndarray) -> np.ndarray:
    positive = np.unique(times[times > 0])
    if positive.size <= 300:
        return positive
    t_min, t_max = positive[0], positive[-1]
    picks = np.concatenate([np.geomspace(t_min, t_max, 150), np.linspace(t_min, t_max, 150)])
    index = np.unique(np.clip(np.searchsorted(positive, picks), 0, positive.size - 1))
    return positive[index]


def _cut_range(block: _Block, t_min: float, t_max: float) -> tuple[float, float]:
    """(s0, s_hi) of the cut quadrature: compression left of every feature, r up to 46 / t_min."""
    lo, hi = _feature_scales(block, t_max)
    return min(lo, 0.0) - 4.0, max(math.log(46.0 / t_min), min(hi, 0.0)) + 1.0


def _cut(block: _Block, times: np.ndarray, tol_q: float, tol_v: float, s0: float, s_hi: float):
    """Converged cut quadrature for one block: returns (quadrature, step h). Blocks sharing s0
    and s_hi share their nodes (nested grids s_lo + k h, h = 2^-j / 2)."""
    positive = times[times > 0]
    probes = _probe_times(times)
    basis_norm = float(np.max(np.sum(np.abs(block.basis), axis=1)))
    singular = None
    for attempt in range(3):
        quad = _CutQuadrature(block, s0, s_hi, singular)
        h = 0.5
        quad.add(np.arange(quad.s_lo, quad.s_hi + h, h))
        previous = quad.evaluate(probes, h)
        for level in range(12):
            h /= 2
            quad.add(np.arange(quad.s_lo + h, quad.s_hi + h, 2 * h))
            current = quad.evaluate(probes, h)
            dq = basis_norm * float(np.max(np.abs(current[0] - previous[0])))
            dv = basis_norm * float(np.max(np.abs(current[1] - previous[1])))
            if dq <= tol_q and dv <= tol_v:
                if basis_norm * quad.tails(float(np.min(positive))) > 1e-3 * min(tol_q, tol_v):
                    raise NumericalError("the branch-cut integrand does not decay at the ends of the quadrature "
                                         "range (creep order too small?); use backend = \"timestep\"")
                return quad, h
            previous = current
            if level == 5 and attempt < 2:
                # slow convergence: look for poles next to the cut behind peaks of the integrand
                seeds = quad.peaks()
                more = _near_cut_singularities(block, seeds, quad.singular) if seeds else quad.singular
                if len(more) > len(quad.singular):
                    singular = more
                    break
        else:
            break
    raise NumericalError(f"the branch-cut quadrature did not reach the tolerance (q: {dq:.2e} > {tol_q:.2e} "
                         f"or v: {dv:.2e} > {tol_v:.2e})")


def _scales(analysis: _Analysis) -> tuple[float, float]:
    system = analysis.system
    scale_q = float(np.max(np.abs(system.q0), initial=0.0))
    scale_v = float(np.max(np.abs(system.v0), initial=0.0))
    for block in analysis.blocks:
        clustered = {m for cluster in block.clusters for m in cluster.members}
        for k, pole in enumerate(block.poles):
            if pole.defective or k in clustered:
                continue
            amp = np.abs(_times_real(pole.amplitude, block.basis.T)) * pole.weight
            scale_q = max(scale_q, float(np.max(amp, initial=0.0)))
            scale_v = max(scale_v, float(np.max(amp, initial=0.0)) * abs(pole.p))
    return scale_q, scale_v


def solve(system: LinearSystem, times: np.ndarray, tolerance: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Angles and angular velocities (len(times), n) of a linear system at the given times."""
    return _solve(system, times, tolerance)


def _solve(system: LinearSystem, times, tolerance: float = 1e-10, decouple: bool = True, analysis: _Analysis | None = None):
    if not 0.0 < tolerance < 1.0:
        raise ValueError(f"tolerance must lie in (0, 1), got {tolerance}")
    times = np.asarray(times, dtype=float).ravel()
    if np.any(times < 0) or not np.all(np.isfinite(times)):
        raise ValueError("times must be finite and non-negative")
    if analysis is None:
        analysis = _analyse(system, decouple)
    terms = _Terms.build(analysis, times, tolerance)
    q, v = terms.evaluate(times)
    zero = times == 0
    q[zero] = system.q0
    v[zero] = system.v0
    return q, v


@dataclass
class _Terms:
    """Everything q(t), v(t) is summed from, in pendulum coordinates, shared by all blocks:
    exponentials e^{p t} (poles and contour nodes), the cut nodes e^{-r t}, the exactly
    integrated near-cut pole parts, and rigid motions."""

    p: np.ndarray  # (K,) complex
    c: np.ndarray  # (K, n) complex: q gets Re(c e^{p t}), v Re(p c e^{p t})
    r: np.ndarray  # (M,) cut nodes
    wq: np.ndarray  # (M, n): q gets e^{-r t} wq
    wv: np.ndarray  # (M, n)
    sp: np.ndarray  # (S,) near-cut poles subtracted from the cut integrand
    sc: np.ndarray  # (S, n) their residues
    rigid: list[tuple[np.ndarray, np.ndarray, np.ndarray]]

    @classmethod
    def build(cls, analysis: _Analysis, times: np.ndarray, tolerance: float) -> "_Terms":
        n = analysis.system.n
        scale_q, scale_v = _scales(analysis)
        cut_blocks = [b for b in analysis.blocks if b.has_cut]
        tol_q = 0.2 * tolerance * scale_q / math.sqrt(max(1, len(cut_blocks)))
        tol_v = 0.2 * tolerance * scale_v / math.sqrt(max(1, len(cut_blocks)))
        positive = times[times > 0]
        t_top = float(np.max(times)) if times.size else 0.0
        ps, cs = [np.zeros(0, dtype=complex)], [np.zeros((0, n), dtype=complex)]
        for block in analysis.blocks:
            contours = _contours(block, t_top, tolerance)
            covered = {m for contour in contours for m in contour.members}
            single = [pole for k, pole in enumerate(block.poles) if k not in covered]
            bad = [pole for pole in single if pole.defective]
            if bad:
                raise NumericalError(f"the root p = {bad[0].p:.6g} of the Laplace denominator is defective (a repeated "
                                     "root); perturb a parameter slightly or use backend = \"timestep\"")
            if single:
                ps.append(np.array([pole.p for pole in single]))
                cs.append(_times_real(np.array([pole.weight * pole.amplitude for pole in single]), block.basis.T))
            for contour in contours:
                ps.append(contour.nodes)
                cs.append(_times_real(contour.weights[:, None] * contour.values, block.basis.T))
        nodes: dict[int, int] = {}
        r_list: list[float] = []
        wq_rows: list[np.ndarray] = []
        wv_rows: list[np.ndarray] = []
        sps, scs = [np.zeros(0, dtype=complex)], [np.zeros((0, n), dtype=complex)]
        if cut_blocks and positive.size and (scale_q > 0 or scale_v > 0):
            t_min, t_max = float(np.min(positive)), float(np.max(positive))
            ranges = [_cut_range(b, t_min, t_max) for b in cut_blocks]
            s0 = min(lo for lo, _ in ranges)
            s_hi = max(hi for _, hi in ranges)
            finest = 0.5 / 2**14
            for block in cut_blocks:
                quad, h = _cut(block, times, max(tol_q, 1e-300), max(tol_v, 1e-300), s0, s_hi)
                keys = np.rint((quad.s - quad.s_lo) / finest).astype(np.int64)
                weighted = (h * quad.g) @ block.basis.T  # (nodes, n)
                for key, radius, row in zip(keys, quad.r, weighted):
                    at = nodes.get(int(key))
                    if at is None:
                        nodes[int(key)] = len(r_list)
                        r_list.append(float(radius))
                        wq_rows.append(-row)
                        wv_rows.append(radius * row)
                    else:
                        wq_rows[at] = wq_rows[at] - row
                        wv_rows[at] = wv_rows[at] + radius * row
                if quad.singular:
                    sps.append(np.array([pole for pole, _ in quad.singular]))
                    scs.append(_times_real(np.array([residue for _, residue in quad.singular]), block.basis.T))
        wq = np.array(wq_rows).reshape(-1, n)
        wv = np.array(wv_rows).reshape(-1, n)
        return cls(np.concatenate(ps), np.concatenate(cs), np.array(r_list), wq, wv,
                   np.concatenate(sps), np.concatenate(scs), analysis.rigid)

    def evaluate(self, times: np.ndarray, chunk: int = 2048) -> tuple[np.ndarray, np.ndarray]:
        n = self.c.shape[1]
        q = np.zeros((times.size, n))
        v = np.zeros((times.size, n))
        for start in range(0, times.size, chunk):
            t = times[start : start + chunk]
            e = np.exp(np.outer(t, self.p))
            qq = (e @ self.c).real
            vv = (e @ (self.p[:, None] * self.c)).real
            if self.r.size:
                ec = np.exp(-np.outer(t, self.r))
                qq += ec @ self.wq
                vv += ec @ self.wv
            if self.sp.size:
                positive = t > 0
                tp = t[positive]
                ee = _exp_e1(np.outer(tp, self.sp))  # int_0^inf e^{-r t}/(-r - p) dr = -e^{p t} E1(p t)
                qq[positive] += (ee @ self.sc).imag / math.pi
                vv[positive] += ((self.sp[None, :] * ee - 1.0 / tp[:, None]) @ self.sc).imag / math.pi
            for basis, a0, b0 in self.rigid:
                qq += (a0[None, :] + t[:, None] * b0[None, :]) @ basis.T
                vv += np.broadcast_to(b0 @ basis.T, (t.size, n))
            q[start : start + chunk] = qq
            v[start : start + chunk] = vv
        return q, v


def principal_roots(system: LinearSystem, tolerance: float = 1e-10) -> Spectrum:
    """Principal-sheet roots with frequencies, decay rates, damping ratios and residues, the real
    relaxation roots, and per block the size of the creeping (branch-cut) part at t = 0+."""
    if not 0.0 < tolerance < 1.0:
        raise ValueError(f"tolerance must lie in (0, 1), got {tolerance}")
    return _spectrum(_analyse(system), tolerance)


def _spectrum(analysis: _Analysis, tolerance: float = 1e-10) -> Spectrum:
    system = analysis.system
    roots: list[Root] = []
    infos: list[BlockInfo] = []
    for index, block in enumerate(analysis.blocks):
        basis = block.basis
        members = []
        for pole in block.poles:
            members.append(len(roots))
            roots.append(Root(pole.p, index, _times_real(pole.U.T, basis.T).T, pole.Ginv,
                              _times_real(pole.amplitude, basis.T)))
        xq, xv = _pole_part(block, np.zeros(1), _contours(block, 0.0, tolerance))
        creep_q = basis @ (block.xi0 - xq[0])
        creep_v = basis @ (block.eta0 - xv[0])
        if not block.has_cut:
            creep_q = np.zeros(system.n)
            creep_v = np.zeros(system.n)
        infos.append(BlockInfo(block.kind, basis, block.has_cut, members, block.root_count, creep_q, creep_v))
    for basis, a0, b0 in analysis.rigid:
        infos.append(BlockInfo("rigid", basis, False, [], None, np.zeros(system.n), np.zeros(system.n)))
    order = sorted(range(len(roots)), key=lambda k: (roots[k].p.imag == 0.0, roots[k].p.imag, -roots[k].p.real))
    remap = {old: new for new, old in enumerate(order)}
    roots = [roots[k] for k in order]
    for info in infos:
        info.roots = sorted(remap[k] for k in info.roots)
    return Spectrum(roots, infos, analysis.decoupled)
