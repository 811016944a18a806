"""The linear time-invariant system of a model in the Laplace domain: matrices, refusal (docs/MODEL.md §2-4).

Part of the exact Laplace back end; the method is described in the package docstring
(:mod:`fpend.backends.laplace`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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

    @property
    def massless(self) -> np.ndarray:
        """Indices of the coordinates without inertia (massless nodes, docs/MODEL.md §5)."""
        return np.flatnonzero(np.all(self.mass == 0.0, axis=0) & np.all(self.mass == 0.0, axis=1))


def refusal(model) -> str | None:
    """Why the exact Laplace back end cannot solve ``model`` (None when it can)."""
    reasons = []
    if model.gravity_model != "linear" and model.gravity != 0.0:
        reasons.append('exact gravity (sin phi) with gravity != 0; set system.gravity_model = "linear"')
    springs = model.springs
    if springs.count and np.any(springs.params["cubic"] != 0.0):
        reasons.append("cubic springs (cubic != 0)")
    if model.is_random:
        reasons.append("random temperatures or loads")
    elif model.is_time_varying:
        reasons.append("temperatures or loads that vary in time (a time-varying stiffness and forcing)")
    elif model.has_memory and np.any(static_load(model) != 0.0):
        reasons.append("a static thermal load or constant moment together with memory elements")
    if getattr(model, "geometry", "small") == "exact":
        reasons.append('exact element geometry (geometry = "exact" is nonlinear)')
    if getattr(model, "motion", "planar") == "spherical":
        reasons.append('spherical pendula (motion = "spherical" is nonlinear)')
    if getattr(model, "nodes", ()) and (model.thermo.count or model.has_excitation):
        reasons.append("massless nodes together with thermo elements or loads")
    if not reasons and not model.is_linear:
        reasons.append("the model is not linear")
    if reasons:
        return "the modal (exact Laplace) back end solves linear time-invariant models only: it cannot take " + "; ".join(reasons)
    return None


def static_load(model) -> np.ndarray:
    """Constant moments of a time-invariant model: the thermal load ``-/+ cT alphaT l0 h T`` of thermo
    elements at constant temperature plus constant loads (docs/MODEL.md §3); zeros without them."""
    if not model.has_excitation:
        return np.zeros(model.n)
    return model.excitation_moments(np.zeros(model.n), model.reference_values())


def linear_system(model) -> LinearSystem:
    """The matrices of a linear ``fpend.model.Model`` (ValueError for a nonlinear one)."""
    reason = refusal(model)
    if reason is not None:
        raise ValueError(reason)
    # with massless nodes the coordinates are the n angles and one displacement per node, the
    # node rows of the mass matrix are zero (the bordered system of docs/MODEL.md §5)
    n = model.dof

    def dense(matrix) -> np.ndarray:
        return np.asarray(matrix.toarray(), dtype=float).reshape(n, n)

    def element_matrix(elements, values) -> np.ndarray:
        if elements.count == 0:
            return np.zeros((n, n))
        return dense(elements.stiffness_matrix(np.asarray(values, dtype=float)))

    gravity = np.zeros(n)
    gravity[: model.n] = np.asarray(model.gravity_stiffness(), dtype=float) * (model.gravity != 0.0)
    stiffness = np.diag(gravity)
    stiffness = stiffness + element_matrix(model.springs, model.springs.params.get("stiffness", []))
    if model.thermo.count:
        # constant temperatures: the thermo elements are springs cT (1 + alphaT T)
        stiffness = stiffness + dense(model.thermo_tangent(model.reference_values()))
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
            times = sorted({float(t) for t, c in zip(term_time.ravel(), term_stiffness.ravel(), strict=True) if c != 0.0})
            for time in times:
                per_instance = np.where(term_time == time, term_stiffness, 0.0).sum(axis=1)
                prony.append((time, element_matrix(hereditary, per_instance)))
    damping = element_matrix(model.dampers, model.dampers.params.get("coefficient", [])) if model.dampers.count else np.zeros((n, n))
    return LinearSystem(
        mass=np.diag(np.asarray(model.coordinate_inertia, dtype=float)),
        damping=damping,
        stiffness=stiffness,
        creep=creep,
        prony=prony,
        q0=np.asarray(model.initial_coordinates, dtype=float),
        v0=np.asarray(model.initial_rates, dtype=float),
    )


