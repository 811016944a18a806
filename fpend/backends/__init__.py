"""Back ends: numerical methods over a :class:`fpend.model.Model`, chosen by name.

``REGISTRY`` maps the `solve.backend` names to classes; each class says whether it applies to a
model (:meth:`Backend.refusal`) and solves it. ``auto`` takes the first exact route that applies
and the time stepper otherwise.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from ..model import Model
from ..result import Streamed
from .grid import OutputGrid
from .timestep import Progress, Sink, StepperOptions, integrate

# an extra output group: (coords, data_vars, attrs) in the form of hdf5.OutputFile.write_group
Group = tuple[dict[str, tuple], dict[str, tuple], dict[str, Any]]


class Backend(ABC):
    """A solution method for the motion of a model."""

    name: str = ""
    # True for a back end whose refusal is None whatever the model: a caller that only asks
    # whether it applies (a sweep's validation) need not assemble the model for it
    takes_every_model: bool = False

    def __init__(self, model: Model, options: StepperOptions) -> None:
        self.model = model
        self.options = options
        self.groups: dict[str, Group] = {}  # extra output groups filled by simulate()
        self.restart: Any = None  # callable rewinding the sink (a repeated accuracy-controlled run)
        # callable opening a streamed output group (hdf5.OutputFile.write_group); None: no file
        self.open_group: Any = None
        # where the rows of angles and rates may be written in place (.row_target.RowTarget);
        # None, or a back end that takes none: its own buffers
        self.row_target: Any = None

    @classmethod
    @abstractmethod
    def refusal(cls, model: Model) -> str | None:
        """Why this back end cannot solve ``model`` (None when it can)."""

    def prepare(self) -> None:  # noqa: B027 (optional hook: most back ends have nothing to prepare)
        """Start-up work that is not the solve (imports, loading compiled code); untimed."""

    @abstractmethod
    def simulate(self, sink: Sink, progress: Progress | None = None) -> dict[str, float]:
        """Solve from 0 to t_end, handing output rows to ``sink``; return run counters."""


class TimestepBackend(Backend):
    """Implicit second-order stepping of the integrated equation of motion (any model)."""

    name = "timestep"
    takes_every_model = True  # (its refusal below)

    @classmethod
    def refusal(cls, model: Model) -> str | None:
        return None

    def prepare(self) -> None:
        from .propagator import propagator_applies
        from .timestep import compiled_applies

        if compiled_applies(self.model, self.options) and not propagator_applies(self.model, self.options):
            from .compiled import warm_up

            warm_up(self.model, self.options)

    def simulate(self, sink: Sink, progress: Progress | None = None) -> dict[str, float]:
        return integrate(self.model, self.options, sink, progress, restart=self.restart, row_target=self.row_target)


class SeriesBackend(Backend):
    """[H1]'s series per decoupled mode of a homogeneous creep chain, in arbitrary precision
    (docs/MODEL.md §4); also writes the creeping modes T1, T1~ of every mode to ``/series``."""

    name = "series"
    chunk_rows = 65536  # output rows per streamed chunk

    @classmethod
    def refusal(cls, model: Model) -> str | None:
        from . import series

        return series.refusal(model)

    def prepare(self) -> None:
        import mpmath  # noqa: F401  (the import is start-up, not solve)

    def simulate(self, sink: Sink, progress: Progress | None = None) -> dict[str, float]:
        from . import series

        grid = OutputGrid(self.options.t_end, self.options.output_dt, self.chunk_rows)
        plan = series.decompose(self.model)
        counters: dict[str, float] = {}
        modes = np.arange(1, plan.n + 1)
        group = None
        start = 0
        # streamed: the trajectory and /series grow chunk by chunk, the memory stays that of one chunk
        for times, q, v, t1, t1tilde in series.solve_chunks(self.model, grid, self.options.tolerance, counters=counters):
            sink(times, q, v)
            if group is None and self.open_group is not None:
                group = self.open_group(
                    "series",
                    {"mode": (modes, "1"), "time": (Streamed(len(grid)), "s"), "pendulum": (np.arange(1, plan.n + 1), "1")},
                    {
                        "T1": (("mode", "time"), None, "1", {"long_name": "creeping mode T1(t): response to xi(0) = 1, xi'(0) = 0"}),
                        "T1tilde": (("mode", "time"), None, "s", {"long_name": "creeping mode T1~(t): response to xi(0) = 0, xi'(0) = 1"}),
                        "a": (("mode",), plan.a, "s^-2", {"long_name": "a_s: creep coefficient of the mode (xi'' + b xi + a D^alpha xi = 0)"}),
                        "b": (("mode",), plan.b, "s^-2", {"long_name": "b_s: elastic coefficient of the mode"}),
                        "shape": (("mode", "pendulum"), plan.shapes.T, "1", {"long_name": "mode shapes (eigenvectors of L), q = shape^T xi"}),
                    },
                    {"alpha": float(plan.alpha) if plan.alpha is not None else -1.0, "derivative": plan.derivative},
                )
            if group is not None:
                group.write("time", start, times)
                group.write("T1", start, t1)
                group.write("T1tilde", start, t1tilde)
            start += len(times)
            if progress is not None:
                progress(float(times[-1]))
        return {"modes": float(plan.n), **{k: float(v) for k, v in counters.items() if isinstance(v, (int, float))}}


class ModalBackend(Backend):
    """Exact solution of a linear time-invariant model at every output time, without stepping:
    residues at the principal-sheet poles plus the branch-cut integral of the (matrix) resolvent,
    decoupled into modes where the link matrices share eigenvectors (:mod:`.laplace`)."""

    name = "modal"
    chunk_rows = 65536  # output rows per streamed chunk

    @classmethod
    def refusal(cls, model: Model) -> str | None:
        from . import laplace

        return laplace.refusal(model)

    def simulate(self, sink: Sink, progress: Progress | None = None) -> dict[str, float]:
        from . import laplace

        from dataclasses import replace

        system = laplace.linear_system(self.model)
        load = laplace.static_load(self.model)
        static = np.zeros(system.n)  # angles, then node displacements (docs/MODEL.md §5)
        if np.any(load != 0.0):
            # constant temperature / moment on a memory-free model: q = q_s + (free motion from q0 - q_s),
            # K q_s = F (docs/NUMERICS.md)
            try:
                static = np.linalg.solve(system.stiffness, load)
            except np.linalg.LinAlgError:
                from ..errors import NumericalError

                raise NumericalError("the static load meets a singular stiffness (a free rigid motion): no static state") from None
            system = replace(system, q0=system.q0 - static)
        # the solve's cost does not grow with t_end; streamed chunks keep the memory flat
        rows = 0
        for times, q, v in laplace.solve_chunks(system, self.options.t_end, self.options.output_dt,
                                                self.options.tolerance, self.chunk_rows):
            sink(times, q + static, v)
            rows += len(times)
            if progress is not None:
                progress(float(times[-1]))
        return {"output_times": float(rows)}


REGISTRY: dict[str, type[Backend]] = {"timestep": TimestepBackend, "modal": ModalBackend, "series": SeriesBackend}
AUTO_ORDER: list[str] = ["modal"]  # exact routes tried before the stepper, best first


def _not_exact(model: Model) -> str:
    """In plain words, why the model is not linear and time-invariant."""
    reasons = []
    if model.gravity_model != "linear" and model.gravity != 0.0:
        reasons.append("gravity acts through sin(phi)")
    if model.springs.count and np.any(model.springs.params["cubic"] != 0.0):
        reasons.append("a spring is cubic")
    if model.is_random:
        reasons.append("a temperature or load is random so the coefficients change in time")
    elif model.is_time_varying:
        reasons.append("its temperatures or loads are time-varying so the coefficients change in time")
    elif model.has_memory and model.has_excitation:
        reasons.append("a static thermal load or moment meets memory elements")
    return " and ".join(reasons) or "it is not linear and time-invariant"


def choose_backend(name: str, model: Model) -> tuple[type[Backend] | None, str]:
    """The back-end class for `solve.backend` = name, or None with the reason it cannot run.

    The note says in plain words (one sentence, no parentheses) which back end runs and why.
    """
    if name == "auto":
        for candidate in AUTO_ORDER:
            if REGISTRY[candidate].refusal(model) is None:
                return REGISTRY[candidate], f"auto chose {candidate} because the model is linear and time-invariant"
        return REGISTRY["timestep"], f"auto chose timestep because {_not_exact(model)}"
    backend = REGISTRY[name]
    reason = backend.refusal(model)
    return (None, reason) if reason else (backend, f"solve.backend = {name}")
