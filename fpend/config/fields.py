"""Value types of the config schema: numbers, ranges, link ends, the base table, and the
helpers every table's validators share (README.md, "Limits"; docs/MODEL.md §5 for link ends)."""

# annotations evaluated as written (no __future__ import): pydantic would otherwise compile every
# field's annotation string when the class is made (docs/ARCHITECTURE.md, "Start-up")

from typing import Annotated, Any, NoReturn, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Strict,
    Tag,
)
from pydantic_core import PydanticCustomError

Path = tuple[str | int, ...]

Number = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Positive = Annotated[Number, Field(gt=0)]
NonNegative = Annotated[Number, Field(ge=0)]
Int = Annotated[int, Strict()]
Text = Annotated[str, Strict()]
NodeName = Annotated[Text, Field(min_length=1)]


def _link_end(value: Any) -> int | str:
    """A link end: a pendulum 1..n, the wall 0, or a massless node by name (docs/MODEL.md §5);
    one message per bad end (not one per member of a union)."""
    if isinstance(value, str) and value:
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 0:
            raise PydanticCustomError("link_end", "must be >= 0 (a pendulum number, 0 for the wall) or a node name")
        return value
    if isinstance(value, str):
        raise PydanticCustomError("link_end", "must not be empty (a node name)")
    raise PydanticCustomError("link_end", "must be a pendulum number, 0 for the wall, or a node name, got {got}",
                              {"got": _describe(value)})


LinkEnd = Annotated[Union[int, str], BeforeValidator(_link_end)]


def end_text(end: int | str) -> str:
    """How a link end reads in a message: the wall, pendulum k, node 'a'."""
    if isinstance(end, str):
        return f"node {end!r}"
    return "the wall" if end == 0 else f"pendulum {end}"

# Ranges the float arithmetic of every back end survives (README.md, "Limits"): products of
# masses, lengths, arms and stiffnesses stay far from overflow and underflow, and a time scale
# ratio below 1e24 keeps the step matrices and the Laplace-domain blocks well scaled.
MASS_RANGE = (1e-9, 1e9)  # kg
LENGTH_RANGE = (1e-6, 1e6)  # m: rod lengths and arms
GRAVITY_MAX = 1e6  # m/s^2
RIGIDITY_MAX = 1e12  # stiffness, stiffness_long, Prony stiffness, coefficient, c0, c_alpha, |cubic|
TIME_RANGE = (1e-12, 1e12)  # s: t_end, dt, output_dt, relaxation_time
ALPHA_EPS = 1e-3  # creep order alpha in [ALPHA_EPS, 1 - ALPHA_EPS]
TOLERANCE_MIN = 1e-14
STATE_MAX = 1e6  # |initial angle| (rad), |initial velocity| (rad/s)
PENDULA_MAX = 1_000_000  # besides the resource estimate of fpend/resources.py
ALPHAS_MAX = 10_000  # surface.alpha_count, len(surface.alphas)

def _within(low: float, high: float, units: str) -> AfterValidator:
    """A range check after the sign check, so that 0 still reads "must be > 0"."""
    def check(value: float) -> float:
        if not low <= value <= high:
            unit = f" {units}" if units else ""
            raise ValueError(f"must be in [{low:g}, {high:g}]{unit} (the range fpend's arithmetic "
                             "is tested for; README.md, Limits)")
        return value
    return AfterValidator(check)


Mass = Annotated[Number, Field(gt=0), _within(*MASS_RANGE, "kg")]
Length = Annotated[Number, Field(gt=0), _within(*LENGTH_RANGE, "m")]
Rigidity = Annotated[Number, Field(ge=0), _within(0.0, RIGIDITY_MAX, "")]
PositiveRigidity = Annotated[Number, Field(gt=0), _within(0.0, RIGIDITY_MAX, "")]
Duration = Annotated[Number, Field(gt=0), _within(*TIME_RANGE, "s")]
State = Annotated[Number, Field(ge=-STATE_MAX, le=STATE_MAX)]


def _number_or_list(value: Any) -> str:
    return "list" if isinstance(value, (list, tuple)) else "number"


def _number_or_list_of(item: Any) -> Any:
    return Annotated[
        Union[Annotated[item, Tag("number")], Annotated[list[item], Tag("list")]],
        Discriminator(_number_or_list),
    ]


MassOrList = _number_or_list_of(Mass)
LengthOrList = _number_or_list_of(Length)


def _fail(at: str, message: str) -> NoReturn:
    """Raise a validation error for the sub-key ``at`` (dotted, relative to the model validated)."""
    raise PydanticCustomError("fpend", "{text}", {"text": message, "at": at})


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", defer_build=True)


def _length_message(n: int, got: int) -> str:
    return f"expected a list of {n} numbers (system.pendula = {n}), got {got}"


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}" if len(value) <= 40 else f"string {value[:37]!r}..."
    if isinstance(value, (int, float)):
        return f"number {value!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return f"{type(value).__name__} {value}"
