"""Roots of creep blocks: continuation from the elastic eigenvalues, roots beside the cut, deduplication and deflated searches.

Part of the exact Laplace back end; the method is described in the package docstring
(:mod:`fpend.backends.laplace`).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import scipy.linalg as la

from ...errors import NumericalError
from .blocks import _Block, _log, _Pole
from .roots import _count, _in_sheet, _Left, _newton, _track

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
    for (kind, _), x in zip(block.kinds, block.X, strict=True):
        if kind in ("k", "a", "h"):
            start = start + x
    w2, vecs = block.elastic_start(start)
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
    for s in range(w2.size):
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
        for (p, _), s in zip(found, origin, strict=True):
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
    for k, (time, _rank) in enumerate(zip(block.times, block.ranks, strict=True)):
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
        for z, x in zip(zeta, vectors.T, strict=True):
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
        for time, rank in zip(block.times, block.ranks, strict=True):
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


