"""Blocks of the system: the evaluation of Z_b(p) and its derivative, and the decomposition into independent blocks and modes.

Part of the exact Laplace back end; the method is described in the package docstring
(:mod:`fpend.backends.laplace`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
from scipy.linalg import lapack
from scipy.sparse.csgraph import connected_components

from ...errors import NumericalError
from .system import BANDED_MIN, CAPUTO, DENSE_STACK, LinearSystem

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


def _log(p: complex, sheet: int = 0) -> complex:
    """log p on the principal sheet (sheet 0) or continued across the cut from above (sheet 1:
    arg p in (0, 2 pi), the sheet that lies just below the upper edge of the cut)."""
    if p == 0:
        return complex(-745.0, 0.0)
    lp = complex(np.log(p))
    if sheet and p.imag < 0:
        lp += 2j * math.pi
    return lp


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
        for (k, _par), x in zip(self.kinds, self.X, strict=True):
            if k == "h":
                ev = np.linalg.eigvalsh(x)
                self.ranks.append(int(np.sum(ev > 1e-12 * max(np.max(np.abs(ev)), 1e-300))))
        self.b_p = bt @ (system.mass @ system.q0)
        self.b_0 = bt @ (system.mass @ system.v0 + system.damping @ system.q0)
        self.caputo = caputo
        # massless coordinates (nodes): the block basis is a selection of coordinates
        self.massless = np.flatnonzero(np.all(mass == 0.0, axis=1))
        self.massive = np.flatnonzero(~np.all(mass == 0.0, axis=1))
        if self.massless.size:
            self.xi0, self.eta0 = bt @ system.q0, bt @ system.v0
        else:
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
        for time, rank in zip(self.times, self.ranks, strict=True):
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
        """Eigenvalues of (x, M); with massless nodes, of the massive coordinates' part of x."""
        if self.massless.size:
            keep = np.ix_(self.massive, self.massive)
            return la.eigvalsh(x[keep], self.mass[keep])
        if self.nb == 1:
            return np.array([x[0, 0] / self.mass[0, 0]])
        return la.eigvalsh(x, self.mass)

    def scale_eigenvalues(self, x: np.ndarray) -> np.ndarray:
        """Magnitudes that set where the cut integrand changes character: the eigenvalues of
        (x, M) and, with massless nodes, also those of x's node part (where the terms of
        elements in series trade places, e.g. k = ca r^alpha)."""
        values = self.relative_eigenvalues(x)
        if self.massless.size:
            values = np.concatenate([values, np.linalg.eigvalsh(x[np.ix_(self.massless, self.massless)])])
        return values

    def elastic_start(self, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eigenvalues omega^2 and vectors of (start, M): the homotopy's elastic roots p = i omega.
        Massless coordinates are condensed out statically (their rows carry no inertia), and the
        vectors are extended by the node displacements that balance them."""
        if not self.massless.size:
            return la.eigh(start, self.mass)
        a, u = self.massive, self.massless
        k_au = start[np.ix_(a, u)]
        try:
            tie = np.linalg.solve(start[np.ix_(u, u)], k_au.T)
        except np.linalg.LinAlgError:
            tie = np.linalg.pinv(start[np.ix_(u, u)]) @ k_au.T
        condensed = start[np.ix_(a, a)] - k_au @ tie
        w2, vecs_a = la.eigh(0.5 * (condensed + condensed.T), self.mass[np.ix_(a, a)])
        vecs = np.zeros((self.nb, a.size))
        vecs[a] = vecs_a
        vecs[u] = -tie @ vecs_a
        return w2, vecs

    def elastic_frequency_bound(self) -> float:
        """A radius R beyond which Z(p) has no root (Rayleigh-quotient bound)."""
        gam = {}
        for (kind, par), x in zip(self.kinds, self.X, strict=True):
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
        if self.massless.size:
            # elements in series through nodes are softer than their pendulum-side parts, whose
            # Rayleigh quotients bound them; a margin for the phase of p^alpha terms in series
            radius *= 2.0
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
    massless = set(system.massless.tolist())
    for c in range(count):
        index = np.flatnonzero(labels == c)
        sub = np.ix_(index, index)
        mass = system.mass[sub]
        if massless.intersection(index.tolist()):
            blocks.append(_node_block(system, index, matrices))
            all_modes = False
            continue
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


def _node_block(system: LinearSystem, index: np.ndarray, matrices: list[np.ndarray]) -> "_Block":
    """A component with massless nodes (docs/MODEL.md §5), solved whole in its own coordinates
    (the bordered matrix Z(p) with zero node rows in M). Its static stiffness must hold every
    coordinate: a free rigid motion through a node is refused."""
    sub = np.ix_(index, index)
    total = np.sum([x[sub] for x in matrices], axis=0)
    ev = np.linalg.eigvalsh(0.5 * (total + total.T))
    if ev.size == 0 or np.min(np.abs(ev)) <= 1e-12 * max(float(np.max(np.abs(ev))), 1e-300):
        raise NumericalError("a system with massless nodes has a free rigid motion (a coordinate held by no element); "
                             "the exact Laplace back end cannot take it, use backend = \"timestep\"")
    embed = np.zeros((system.n, len(index)))
    embed[index, :] = np.eye(len(index))
    return _Block(system, embed, "coupled")


def _common_eigenvectors(matrices: list[np.ndarray]) -> np.ndarray | None:
    """Orthonormal V diagonalizing every (symmetric) matrix, or None when they do not commute."""
    size = matrices[0].shape[0]
    if size == 1:
        return np.ones((1, 1))
    weights = 1.0 + np.modf(np.arange(1, len(matrices) + 1) * 0.6180339887498949)[0]
    norms = [max(float(np.max(np.abs(x))), 0.0) for x in matrices]
    combo = sum(w * x / nm for w, x, nm in zip(weights, matrices, norms, strict=True) if nm > 0.0)
    if not isinstance(combo, np.ndarray):
        return np.eye(size)
    _, vec = np.linalg.eigh(combo)
    for x, nm in zip(matrices, norms, strict=True):
        if nm == 0.0:
            continue
        d = vec.T @ x @ vec
        off = d - np.diag(np.diag(d))
        if np.max(np.abs(off)) > 1e-11 * nm:
            return None
    return vec


