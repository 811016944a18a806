"""Analysis and evaluation: residues at the poles (single or clustered), the cut integral, q(t), v(t) and the spectrum.

Part of the exact Laplace back end; the method is described in the package docstring
(:mod:`fpend.backends.laplace`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ...errors import NumericalError
from .blocks import _Block, _decompose, _times_real
from .creep_roots import _creep_poles
from .cut import _cut, _cut_range, _exp_e1
from .roots import _rational_poles
from .spectrum import BlockInfo, Root, Spectrum
from .system import LinearSystem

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


def solve_chunks(system: LinearSystem, t_end: float, output_dt: float, tolerance: float = 1e-10,
                 rows: int = 65536) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`solve` at the output times of (t_end, output_dt), yielded in chunks of at most
    ``rows`` rows: the poles, contours and cut quadrature are planned once (from the output
    times themselves, or an even and geometric sample of them beyond a million), so peak memory
    does not grow with the number of rows. Up to a million rows the terms are those of
    :func:`solve`, and the values equal its values up to rounding."""
    from ..grid import output_time_chunks, sample_output_times

    if not 0.0 < tolerance < 1.0:
        raise ValueError(f"tolerance must lie in (0, 1), got {tolerance}")
    terms = _Terms.build(_analyse(system, True), sample_output_times(t_end, output_dt), tolerance)
    for times in output_time_chunks(t_end, output_dt, rows):
        q, v = terms.evaluate(times)
        zero = times == 0
        q[zero] = system.q0
        v[zero] = system.v0
        yield times, q, v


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
                for key, radius, row in zip(keys, quad.r, weighted, strict=True):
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
    for basis, _a0, _b0 in analysis.rigid:
        infos.append(BlockInfo("rigid", basis, False, [], None, np.zeros(system.n), np.zeros(system.n)))
    order = sorted(range(len(roots)), key=lambda k: (roots[k].p.imag == 0.0, roots[k].p.imag, -roots[k].p.real))
    remap = {old: new for new, old in enumerate(order)}
    roots = [roots[k] for k in order]
    for info in infos:
        info.roots = sorted(remap[k] for k in info.roots)
    return Spectrum(roots, infos, analysis.decoupled)
