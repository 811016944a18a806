"""Roots of det Z_b(p) = 0 on the principal sheet: rational blocks, Newton's method and continuation, the argument-principle count.

Part of the exact Laplace back end; the method is described in the package docstring
(:mod:`fpend.backends.laplace`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from ...errors import NumericalError
from .blocks import _Block, _log, _Pole

# ---- roots ---------------------------------------------------------------------------------------------


def _rational_poles(block: _Block) -> list[_Pole]:
    """Roots of a rational Z_b (no creep): eigenvalues of the linearization in (x, v, y_k)."""
    nb = block.nb
    X = dict()
    for (kind, par), x in zip(block.kinds, block.X, strict=True):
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
    if block.massless.size:
        # massless nodes make E singular: its infinite eigenvalues (QZ returns them huge or inf)
        # are no roots of det Z
        limit = 1e6 * block.elastic_frequency_bound()
        values = np.where(np.isfinite(values) & (np.abs(values) < limit), values, np.nan)
    scale = max(float(np.nanmax(np.abs(values))), 1e-300)
    poles = []
    for i in np.argsort(-values.imag):
        lam = values[i]
        if not np.isfinite(lam):
            continue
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


