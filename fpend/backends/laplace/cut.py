"""The branch-cut integral of creep blocks along the negative real axis, with near-cut poles subtracted.

Part of the exact Laplace back end; the method is described in the package docstring
(:mod:`fpend.backends.laplace`).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.special as special

from ...errors import NumericalError
from .blocks import _Block
from .creep_roots import _det_newton, _null_vector
from .roots import _newton
from .system import LOG_R_MIN


def _feature_scales(block: _Block, t_max: float) -> tuple[float, float]:
    """ln of the smallest and largest magnitudes where the cut integrand changes character."""
    scales = [1.0 / t_max]
    powers = {"m": 2.0, "c": 1.0, "k": 0.0}
    entries = []
    for (kind, par), x in zip(block.kinds, block.X, strict=True):
        ev = block.scale_eigenvalues(x)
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


