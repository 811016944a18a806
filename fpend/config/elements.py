"""``[[element]]`` tables (docs/MODEL.md §2) and ``[[node]]`` massless nodes (docs/MODEL.md §5)."""

# annotations evaluated as written (no __future__ import): pydantic would otherwise compile every
# field's annotation string when the class is made (docs/ARCHITECTURE.md, "Start-up")

from typing import Annotated, Literal, Union

from pydantic import Field, model_validator

from .fields import (
    ALPHA_EPS,
    RIGIDITY_MAX,
    Duration,
    Length,
    LinkEnd,
    NodeName,
    NonNegative,
    Number,
    PositiveRigidity,
    Rigidity,
    Text,
    _fail,
    _Table,
    end_text,
)


class _ElementBase(_Table):
    arm: Length
    links: list[tuple[LinkEnd, LinkEnd]] | None = None
    # geometry = "exact" only (docs/MODEL.md §5): unstressed length, wall point of wall links
    rest_length: NonNegative | None = None
    anchor: Annotated[list[Number], Field(min_length=3, max_length=3)] | None = None

    @model_validator(mode="after")
    def _check_links(self) -> "_ElementBase":
        seen: set[frozenset[int]] = set()
        for k, (i, j) in enumerate(self.links or ()):
            if i == j:
                _fail(f"links.{k}", f"links {end_text(i)} to itself")
            pair = frozenset((i, j))
            if pair in seen:
                _fail(f"links.{k}", f"duplicate link [{i!r}, {j!r}]")
            seen.add(pair)
        return self


class SpringElement(_ElementBase):
    """``kind = "spring"``: P = -c (x + cubic x^3)."""

    kind: Literal["spring"] = "spring"
    stiffness: Rigidity
    cubic: Annotated[Number, Field(ge=-RIGIDITY_MAX, le=RIGIDITY_MAX)] = 0.0


class DamperElement(_ElementBase):
    """``kind = "damper"``: P = -b x'."""

    kind: Literal["damper"] = "damper"
    coefficient: Rigidity


class CreepElement(_ElementBase):
    """``kind = "creep"``: fractional (Riemann-Liouville or Caputo) creep of order alpha."""

    kind: Literal["creep"] = "creep"
    c0: Rigidity = 0.0
    c_alpha: Rigidity
    alpha: Annotated[Number, Field(gt=0, lt=1)]
    derivative: Literal["riemann-liouville", "caputo"] = "riemann-liouville"

    @model_validator(mode="after")
    def _check_alpha(self) -> "CreepElement":
        if not ALPHA_EPS <= self.alpha <= 1 - ALPHA_EPS:  # the memory kernels' tested range
            _fail("alpha", f"must be in [{ALPHA_EPS:g}, 1 - {ALPHA_EPS:g}] (use a spring or a damper "
                           "for the limits 0 and 1)")
        return self


class PronyTerm(_Table):
    """One relaxing term of a generalized (Prony) standard linear solid."""

    stiffness: Rigidity
    relaxation_time: Duration


class HereditaryElement(_ElementBase):
    """``kind = "hereditary"``: standard linear solid, one-term or generalized (Prony ``terms``)."""

    kind: Literal["hereditary"] = "hereditary"
    stiffness: PositiveRigidity | None = None
    stiffness_long: Rigidity
    relaxation_time: Duration | None = None
    terms: Annotated[list[PronyTerm], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _check_form(self) -> "HereditaryElement":
        if self.terms is not None:
            for name in ("stiffness", "relaxation_time"):
                if getattr(self, name) is not None:
                    _fail(name, "not allowed together with terms (give one form)")
            return self
        for name in ("stiffness", "relaxation_time"):
            if getattr(self, name) is None:
                _fail(name, "missing required key (or give terms = [...])")
        if self.stiffness_long > self.stiffness:
            _fail("stiffness_long", f"must be <= stiffness ({self.stiffness:g})")
        return self

    def prony_terms(self) -> list[tuple[float, float]]:
        """The relaxing terms as [(stiffness_k, relaxation_time_k), ...]."""
        if self.terms is not None:
            return [(t.stiffness, t.relaxation_time) for t in self.terms]
        return [(self.stiffness - self.stiffness_long, self.relaxation_time)]

    @property
    def momentary_stiffness(self) -> float:
        """Instantaneous rigidity: stiffness_long plus every term's stiffness."""
        return self.stiffness_long + sum(c for c, _ in self.prony_terms())


class ThermoElement(_ElementBase):
    """``kind = "thermo"``: P = -cT [x (1 + alphaT T(t)) + alphaT l0 T(t)] (docs/MODEL.md §2)."""

    kind: Literal["thermo"] = "thermo"
    stiffness: NonNegative
    dilatation: Number
    natural_length: NonNegative = 0.0
    temperature: Annotated[Text, Field(min_length=1)]


Element = Annotated[
    Union[SpringElement, DamperElement, HereditaryElement, CreepElement, ThermoElement],
    Field(discriminator="kind"),
]
ELEMENT_KINDS: dict[str, type[_ElementBase]] = {
    "spring": SpringElement,
    "damper": DamperElement,
    "hereditary": HereditaryElement,
    "creep": CreepElement,
    "thermo": ThermoElement,
}


class NodeConfig(_Table):
    """``[[node]]``: a massless node (docs/MODEL.md §5), named in ``links`` by its string."""

    name: NodeName
