"""The sweep grid: swept dims from ``--grid``, ``--values`` and the config's ``[sweep]`` table.

A dim is a key path (as in ``--set``) and its values; the points are the product of the dims in
the order given, first dim slowest (C order), and point ``i`` is one full run with the overrides
``KEY=VALUE`` of its coordinates (README.md, "Sweeps").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fpend.config.overrides import parse_value
from fpend.errors import ConfigError, UsageError

# units of the swept coordinate, by the last part of the key path (docs/MODEL.md §1-2 symbols)
_KEY_UNITS = {
    "dt": "s", "t_end": "s", "output_dt": "s", "relaxation_time": "s", "mass": "kg", "length": "m",
    "arm": "m", "gravity": "m/s^2", "stiffness": "N/m", "stiffness_long": "N/m", "c0": "N/m",
    "c_alpha": "N s^alpha/m", "alpha": "1", "coefficient": "N s/m", "cubic": "1/m^2", "angle": "rad",
    "velocity": "rad/s", "tolerance": "1", "pendula": "1",
}


@dataclass(frozen=True)
class Dim:
    """One swept dim: ``key`` (dotted path), ``values`` (Python values), ``literals`` (their TOML
    text, as given to ``--set``) and ``origin`` (where it was given, for messages)."""

    key: str
    values: tuple[Any, ...]
    literals: tuple[str, ...]
    origin: str

    @property
    def size(self) -> int:
        return len(self.values)

    def coordinate(self) -> np.ndarray:
        """The coordinate array: int64, float64, 0/1 for booleans, else the values' TOML text."""
        vals = self.values
        if all(isinstance(v, bool) for v in vals):
            return np.asarray(vals, dtype=np.int8)
        if all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            return np.asarray(vals, dtype=np.int64)
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            return np.asarray(vals, dtype=np.float64)
        if all(isinstance(v, str) for v in vals):
            return np.asarray(vals, dtype=str)
        return np.asarray(self.literals, dtype=str)

    @property
    def units(self) -> str:
        return _KEY_UNITS.get(self.key.rsplit(".", 1)[-1], "unknown")


@dataclass(frozen=True)
class Grid:
    """The product grid of the dims, in order."""

    dims: tuple[Dim, ...]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(d.size for d in self.dims)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def index(self, point: int) -> tuple[int, ...]:
        """The multi-index of linear point number ``point`` (first dim slowest)."""
        return tuple(int(i) for i in np.unravel_index(point, self.shape))

    def overrides(self, point: int) -> tuple[str, ...]:
        """``KEY=VALUE`` strings of point ``point``."""
        return tuple(f"{d.key}={d.literals[i]}" for d, i in zip(self.dims, self.index(point), strict=True))

    def describe(self, point: int) -> str:
        return ", ".join(self.overrides(point))


def _toml_literal(value: Any) -> str:
    import tomli_w

    return tomli_w.dumps({"v": value}).strip().removeprefix("v = ")


def _split_key(item: str, flag: str) -> tuple[str, str]:
    key, sep, rest = item.partition("=")
    key = key.strip()
    parts = key.split(".")
    if not sep or not key or not all(p.strip() for p in parts):
        raise UsageError(f"{flag} {item!r}: expected KEY=... with KEY a dotted path like element.0.alpha")
    return ".".join(p.strip() for p in parts), rest.strip()


def parse_range(text: str, where: str) -> np.ndarray:
    """``START:STOP:NUM`` (evenly spaced, ends included) or ``log:START:STOP:NUM`` (geometric)."""
    fields = [f.strip() for f in text.split(":")]
    log = bool(fields) and fields[0].lower() == "log"
    if log:
        fields = fields[1:]
    form = "log:START:STOP:NUM" if log else "START:STOP:NUM (or log:START:STOP:NUM)"
    if len(fields) != 3:
        raise UsageError(f"{where}: expected {form}, got {text!r}")
    try:
        start, stop = float(fields[0]), float(fields[1])
        num = int(fields[2])
    except ValueError:
        raise UsageError(f"{where}: expected {form} with numbers and an integer NUM, got {text!r}") from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise UsageError(f"{where}: START and STOP must be finite, got {text!r}")
    if num < 1:
        raise UsageError(f"{where}: NUM must be >= 1, got {num}")
    if num == 1 and start != stop:
        raise UsageError(f"{where}: NUM = 1 needs START = STOP (one value), got {text!r}")
    if log:
        if start <= 0 or stop <= 0:
            raise UsageError(f"{where}: a log grid needs START > 0 and STOP > 0, got {text!r}")
        return np.geomspace(start, stop, num)
    return np.linspace(start, stop, num)


def _float_dim(key: str, values: np.ndarray, origin: str) -> Dim:
    floats = tuple(float(v) for v in values)
    return Dim(key, floats, tuple(repr(v) for v in floats), origin)


def grid_dim(item: str) -> Dim:
    """``--grid KEY=START:STOP:NUM`` or ``KEY=log:START:STOP:NUM``."""
    key, text = _split_key(item, "--grid")
    return _float_dim(key, parse_range(text, f"--grid {key}"), f"--grid {key}")


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at commas outside brackets, braces and quotes."""
    items, depth, quote, start = [], 0, "", 0
    for k, c in enumerate(text):
        if quote:
            if c == quote:
                quote = ""
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            items.append(text[start:k])
            start = k + 1
    items.append(text[start:])
    return [s.strip() for s in items]


def values_dim(item: str) -> Dim:
    """``--values KEY=V1,V2,...``: each value read as ``--set`` reads it."""
    key, text = _split_key(item, "--values")
    literals = split_values(text)
    if not text or any(not s for s in literals):
        raise UsageError(f"--values {key}: expected V1,V2,... with no empty value, got {text!r}")
    return Dim(key, tuple(parse_value(s) for s in literals), tuple(literals), f"--values {key}")


def table_dims(table: Any, loaded) -> list[Dim]:
    """The dims of a validated ``[sweep]`` table (``[[sweep.dim]]`` entries, in file order)."""
    dims = []
    for k, entry in enumerate(table.dim if table is not None else ()):
        where = f"sweep.dim.{k}"
        if entry.grid is not None:
            try:
                values = parse_range(entry.grid, where + ".grid")
            except UsageError as err:
                raise loaded.error(where + ".grid", str(err).split(": ", 1)[1]) from None
            dims.append(_float_dim(entry.key, values, where))
        else:
            values = tuple(entry.values)
            dims.append(Dim(entry.key, values, tuple(_toml_literal(v) for v in values), where))
    return dims


def make_grid(dims: Sequence[Dim]) -> Grid:
    """Check the dims (distinct keys, distinct values) and form the grid."""
    if not dims:
        raise UsageError("nothing to sweep: give --grid KEY=START:STOP:NUM, --values KEY=V1,V2,... or [[sweep.dim]]")
    seen: dict[str, str] = {}
    for d in dims:
        if d.key in seen:
            raise UsageError(f"{d.origin}: key {d.key} is swept twice (also by {seen[d.key]})")
        seen[d.key] = d.origin
        if len(set(d.literals)) != len(d.literals):
            raise UsageError(f"{d.origin}: a value is given twice")
    return Grid(tuple(dims))


def point_error(err: ConfigError, grid: Grid, point: int) -> ConfigError:
    """A point's config error, naming the swept flag for a swept key and the point's overrides."""
    key = err.key
    for d in grid.dims:
        if key == f"--set {d.key}" or (key or "").startswith(f"--set {d.key}."):
            key = d.origin + key[len("--set ") + len(d.key):]
    where = f"sweep point {point + 1} of {grid.size}: {grid.describe(point)}"
    return ConfigError(f"{err.message} ({where})", file=err.file, line=err.line, key=key)
