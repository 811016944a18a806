"""Back ends: numerical methods over a :class:`fpend.model.Model`, chosen by name.

``REGISTRY`` maps the `solve.backend` names to classes; each class says whether it applies to a
model (:meth:`Backend.refusal`) and solves it. ``auto`` takes the first exact route that applies
and the time stepper otherwise.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from ..model import Model
from .timestep import Progress, Sink, StepperOptions, integrate


class Backend(ABC):
    """A solution method for the motion of a model."""

    name: str = ""

    def __init__(self, model: Model, options: StepperOptions) -> None:
        self.model = model
        self.options = options

    @classmethod
    @abstractmethod
    def refusal(cls, model: Model) -> str | None:
        """Why this back end cannot solve ``model`` (None when it can)."""

    @abstractmethod
    def simulate(self, sink: Sink, progress: Progress | None = None) -> dict[str, float]:
        """Solve from 0 to t_end, handing output rows to ``sink``; return run counters."""


class TimestepBackend(Backend):
    """Implicit second-order stepping of the integrated equation of motion (any model)."""

    name = "timestep"

    @classmethod
    def refusal(cls, model: Model) -> str | None:
        return None

    def simulate(self, sink: Sink, progress: Progress | None = None) -> dict[str, float]:
        return integrate(self.model, self.options, sink, progress)


REGISTRY: dict[str, type[Backend]] = {"timestep": TimestepBackend}
NOT_YET = {
    "modal": "the exact modal/Laplace back end for simulate is not implemented yet; use backend = \"timestep\"",
    "series": "the series back end is not implemented yet; use backend = \"timestep\"",
}
AUTO_ORDER: list[str] = []  # exact routes tried before the stepper, best first


def choose_backend(name: str, model: Model) -> tuple[type[Backend] | None, str]:
    """The back-end class for `solve.backend` = name, or None with the reason it cannot run."""
    if name == "auto":
        for candidate in AUTO_ORDER:
            if REGISTRY[candidate].refusal(model) is None:
                return REGISTRY[candidate], f"auto chose {candidate}"
        return REGISTRY["timestep"], "auto chose timestep"
    if name in NOT_YET:
        return None, NOT_YET[name]
    backend = REGISTRY[name]
    reason = backend.refusal(model)
    return (None, reason) if reason else (backend, name)
