"""Time functions: ``[temperature.NAME]`` tables and ``[[load]]`` moments (docs/MODEL.md §2-3)."""

# annotations evaluated as written (no __future__ import): pydantic would otherwise compile every
# field's annotation string when the class is made (docs/ARCHITECTURE.md, "Start-up")

from typing import Annotated, Literal, Union

from pydantic import Field, PrivateAttr, model_validator

from .fields import Int, NonNegative, Number, Positive, Text, _fail, _Table


class ConstantFunction(_Table):
    """``kind = "constant"``: value."""

    kind: Literal["constant"] = "constant"
    value: Number


class HarmonicFunction(_Table):
    """``kind = "harmonic"``: mean + amplitude cos(frequency t + phase)."""

    kind: Literal["harmonic"] = "harmonic"
    mean: Number = 0.0
    amplitude: Number
    frequency: NonNegative
    phase: Number = 0.0


class MultiHarmonicFunction(_Table):
    """``kind = "multi-harmonic"``: mean + sum of rows [amplitude, frequency, phase]."""

    kind: Literal["multi-harmonic"] = "multi-harmonic"
    mean: Number = 0.0
    harmonics: Annotated[list[tuple[Number, NonNegative, Number]], Field(min_length=1)]


class RandomFunction(_Table):
    """``kind = "random"``: white noise (``intensity``) or stationary Ornstein-Uhlenbeck
    (``std``, ``correlation_time``) around ``mean``."""

    kind: Literal["random"] = "random"
    process: Literal["white", "ou", "ornstein-uhlenbeck"]
    mean: Number = 0.0
    intensity: NonNegative | None = None
    std: NonNegative | None = None
    correlation_time: Positive | None = None

    @model_validator(mode="after")
    def _check_process(self) -> "RandomFunction":
        needed = ("intensity",) if self.process == "white" else ("std", "correlation_time")
        other = ("std", "correlation_time") if self.process == "white" else ("intensity",)
        for name in needed:
            if getattr(self, name) is None:
                _fail(name, f"missing required key (process = {self.process!r} needs {' and '.join(needed)})")
        for name in other:
            if getattr(self, name) is not None:
                _fail(name, f"not a key of process = {self.process!r} (it takes {' and '.join(needed)})")
        return self


class TableFunction(_Table):
    """``kind = "table"``: samples from a CSV (columns t, value) or HDF5 file (datasets ``time`` and
    ``temperature``, or ``moment`` for a load), interpolated linearly; the samples are read and
    checked when the config is loaded (:func:`parse_config_text`)."""

    kind: Literal["table"] = "table"
    file: Annotated[Text, Field(min_length=1)]
    interpolation: Literal["linear"] = "linear"
    _samples: tuple = PrivateAttr(default=())

    def samples(self):
        """(times, values) as read from the file."""
        return self._samples


TimeFunctionConfig = Annotated[
    Union[ConstantFunction, HarmonicFunction, MultiHarmonicFunction, RandomFunction, TableFunction],
    Field(discriminator="kind"),
]
TIME_FUNCTION_KINDS: dict[str, type[_Table]] = {
    "constant": ConstantFunction,
    "harmonic": HarmonicFunction,
    "multi-harmonic": MultiHarmonicFunction,
    "random": RandomFunction,
    "table": TableFunction,
}


class _LoadBase(_Table):
    pendulum: Annotated[Int, Field(ge=1)]


class ConstantLoad(_LoadBase, ConstantFunction):
    """``[[load]] kind = "constant"``: a constant moment (N m) on a pendulum."""


class HarmonicLoad(_LoadBase, HarmonicFunction):
    """``[[load]] kind = "harmonic"``."""


class MultiHarmonicLoad(_LoadBase, MultiHarmonicFunction):
    """``[[load]] kind = "multi-harmonic"``."""


class RandomLoad(_LoadBase, RandomFunction):
    """``[[load]] kind = "random"``."""


class TableLoad(_LoadBase, TableFunction):
    """``[[load]] kind = "table"``."""


LoadConfig = Annotated[
    Union[ConstantLoad, HarmonicLoad, MultiHarmonicLoad, RandomLoad, TableLoad],
    Field(discriminator="kind"),
]
LOAD_KINDS: dict[str, type[_Table]] = {
    "constant": ConstantLoad,
    "harmonic": HarmonicLoad,
    "multi-harmonic": MultiHarmonicLoad,
    "random": RandomLoad,
    "table": TableLoad,
}
