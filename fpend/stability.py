"""Floquet stability of a chain under periodic temperatures (docs/MODEL.md §3-4, eq. 6.29).

The model linearized about rest (sin phi -> phi, cubic springs -> linear), without its forcing
(thermal loads ``cT alphaT l0 T`` and external moments do not enter the variational equation), is
the linear periodic system ``y' = A(t) y`` with state ``y = (q, q', w)``:

    M q'' = -C q' - K q - sum_e cT_e alphaT_e T_e(t) B_e^T B_e q - B_h^T (ct B_h q + sum_k c_k w_k)
    w_k'  = B_h q' - w_k / n_k                      (one Maxwell arm per hereditary term)

``K`` holds linear gravity, springs, the thermo stiffness ``cT`` and the creep momentary part is
absent (creep elements are refused: their memory is not finite-dimensional). So
``A(t) = A0 + sum_f T_f(t) A_f`` with one constant matrix ``A_f`` per temperature. The monodromy
matrix ``X(P)`` (``X' = A X``, ``X(0) = I``, P the common period) is integrated in the scaled time
``s = t/P`` on [0, 1] by scipy's DOP853 at rtol 1e-12, many parameter points side by side as one
system (the Ince-Strutt chart); its eigenvalues are the Floquet multipliers. Liouville's formula
``det X(P) = exp(P tr A0)`` (the A_f are traceless) checks the integration.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .model import Model, linearized
from .timefunctions import MultiHarmonic, common_period


class StabilityRefusal(ValueError):
    """The model cannot be posed as a finite linear periodic system."""


@dataclass(frozen=True)
class PeriodicSystem:
    """``y' = (A0 + sum_f T_f(t) A_f) y``: ``a0`` (d, d), ``parts`` (F, d, d), state size d = 2n + arms."""

    a0: np.ndarray
    parts: np.ndarray
    n: int

    @property
    def size(self) -> int:
        return self.a0.shape[0]


@dataclass(frozen=True)
class Floquet:
    """Floquet multipliers (sorted by modulus, largest first) and what follows from them."""

    multipliers: np.ndarray
    period: float
    liouville_error: float

    @property
    def exponents(self) -> np.ndarray:
        """Real parts of the Floquet exponents, ln|rho| / period (1/s)."""
        with np.errstate(divide="ignore"):
            return np.log(np.abs(self.multipliers)) / self.period

    @property
    def growth_rate(self) -> float:
        return float(np.max(self.exponents))

    @property
    def stable(self) -> bool:
        """No |rho| above 1 + 1e-9 (neutral undamped modes count as stable; README.md)."""
        return bool(np.max(np.abs(self.multipliers)) <= 1.0 + 1e-9)


def _refuse_kind(model: Model) -> None:
    """StabilityRefusal for a model Floquet theory here does not take (nodes, exact geometry,
    spherical motion, creep)."""
    if model.nodes or model.geometry != "small" or model.motion != "planar":
        raise StabilityRefusal("Floquet analysis takes planar small-angle models without massless nodes (the others are not implemented yet)")
    if model.creep:
        raise StabilityRefusal(
            "creep elements have a fractional (infinite-dimensional) memory: the Floquet multipliers of a "
            "finite monodromy matrix do not describe them; use fpend simulate to follow the motion"
        )


def periodic_system(model: Model) -> PeriodicSystem:
    """The linearized homogeneous equations of ``model`` as ``A0 + sum_f T_f A_f`` (see module doc)."""
    _refuse_kind(model)
    lin = linearized(model)
    n = lin.n
    inv_m = 1.0 / lin.inertia
    stiffness = (lin.conservative_tangent(np.zeros(n)) + lin.thermo.stiffness_matrix(lin.thermo.params["stiffness"])).toarray()
    here = lin.hereditary
    arms: list[tuple[int, float, float]] = []  # (instance, c_k, n_k)
    if here.count:
        stiffness = stiffness + here.stiffness_matrix(here.params["stiffness_long"]).toarray()
        for e in range(here.count):
            for c_k, n_k in zip(here.params["term_stiffness"][e], here.params["term_relaxation_time"][e], strict=True):
                if c_k != 0.0:
                    arms.append((e, float(c_k), float(n_k)))
    d = 2 * n + len(arms)
    a0 = np.zeros((d, d))
    a0[:n, n : 2 * n] = np.eye(n)
    a0[n : 2 * n, :n] = -inv_m[:, None] * stiffness
    a0[n : 2 * n, n : 2 * n] = -inv_m[:, None] * lin.damping_matrix().toarray()
    if arms:
        b = here.incidence.toarray()
        for k, (e, c_k, n_k) in enumerate(arms):
            col = 2 * n + k
            a0[n : 2 * n, col] = -inv_m * c_k * b[e]  # moment B^T (-c_k w_k)
            a0[col, n : 2 * n] = b[e]  # w_k' = x' - w_k / n_k
            a0[col, col] = -1.0 / n_k
    parts = np.zeros((len(lin.temperatures), d, d))
    thermo = lin.thermo
    if thermo.count:
        p = thermo.params
        for f in range(len(lin.temperatures)):
            coef = np.where(lin.thermo_temperature == f, p["stiffness"] * p["dilatation"], 0.0)
            parts[f, n : 2 * n, :n] = -inv_m[:, None] * thermo.stiffness_matrix(coef).toarray()
    return PeriodicSystem(a0, parts, n)


def period_of(model: Model) -> float:
    """The common period of the temperatures that thermo elements see (StabilityRefusal if none)."""
    used = sorted(set(model.thermo_temperature.tolist()))
    frequencies: list[float] = []
    for f in used:
        function = model.temperatures[f]
        if function.random:
            raise StabilityRefusal("random temperature: use [ensemble] (method = \"ensemble\")")
        if isinstance(function, MultiHarmonic):
            # every row with a frequency counts, also at zero amplitude (a chart passes through it)
            frequencies += [abs(w) for _, w, _ in function.rows if w != 0.0]
        elif not function.is_constant:
            raise StabilityRefusal(f"temperature of kind {function.kind!r} is not periodic (harmonic or multi-harmonic needed)")
    if not frequencies:
        raise StabilityRefusal("no periodic temperature acts on a thermo element: the model is time-invariant (use fpend modes)")
    period = common_period(frequencies)
    if period is None:
        raise StabilityRefusal(
            "the temperature frequencies are not commensurate (no common period within ratios up to 64)"
        )
    return period


def monodromy(
    system: PeriodicSystem,
    values: Callable[[np.ndarray], np.ndarray],
    periods: np.ndarray,
    rtol: float = 1e-12,
    parts: np.ndarray | None = None,
) -> np.ndarray:
    """Monodromy matrices (P, d, d) of ``y' = (A0 + sum_f v_f(t) A_f) y`` over the periods (P,).

    ``values(t)`` takes the times (P,) of every point and returns the temperatures (P, F). Solved
    in s = t/period on [0, 1] by DOP853, all points as one system. ``parts`` (P, F, d, d) may give
    every point its own A_f (default: the system's).
    """
    from scipy.integrate import solve_ivp

    periods = np.asarray(periods, dtype=float)
    count, d = periods.size, system.size
    per_point = parts if parts is not None else np.broadcast_to(system.parts, (count, *system.parts.shape))

    def rhs(s: float, y: np.ndarray) -> np.ndarray:
        x = y.reshape(count, d, d)
        v = values(s * periods)  # (P, F)
        a = system.a0[None] + np.einsum("pf,pfij->pij", v, per_point)
        return (periods[:, None, None] * (a @ x)).ravel()

    start = np.broadcast_to(np.eye(d), (count, d, d)).ravel().copy()
    sol = solve_ivp(rhs, (0.0, 1.0), start, method="DOP853", rtol=rtol, atol=rtol * 1e-2)
    if not sol.success:
        raise RuntimeError(f"monodromy integration failed: {sol.message}")
    return sol.y[:, -1].reshape(count, d, d)


def refusal(model: Model) -> None:
    """Raise the StabilityRefusal :func:`floquet` would raise before integrating (the model's
    kind, then its temperatures' period), without forming its matrices."""
    _refuse_kind(model)
    period_of(model)


def floquet(model: Model, rtol: float = 1e-12) -> Floquet:
    """Floquet multipliers of the linearized model over the common period of its temperatures."""
    system = periodic_system(model)
    period = period_of(model)
    functions = model.temperatures

    def values(t: np.ndarray) -> np.ndarray:
        return np.array([[float(f.value(ti)) if not f.random else 0.0 for f in functions] for ti in t]).reshape(len(t), len(functions))

    x = monodromy(system, values, np.array([period]), rtol)[0]
    rho = np.linalg.eigvals(x)
    order = np.argsort(-np.abs(rho), kind="stable")
    expected = np.exp(period * np.trace(system.a0))
    error = abs(np.linalg.det(x) - expected) / max(expected, 1e-300)
    return Floquet(rho[order], period, float(error))
