"""``--set KEY=VALUE`` overrides: parsed as TOML values and applied to the raw config data."""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from typing import Any

from fpend.errors import ConfigError

from .fields import _describe


@dataclass(frozen=True)
class _Override:
    path: tuple[str, ...]
    value: Any


# A decimal TOML integer or float without underscores, and a bare boolean: the literals a sweep's
# points and most ``--set`` values are. TOML reads such a literal as Python's int() or float() of
# the same text (tomllib's number rule), so :func:`parse_value` converts it directly instead of
# parsing a one-line TOML document (some 15 us a value; a sweep point parses every override again).
# Integers are limited to 18 digits, far below Python's limit on the digits of int() (which
# tomllib would hit too: such values go to it, to fail as they always did).
_DECIMAL = re.compile(r"[+-]?(?:0|[1-9][0-9]{0,17})(?P<float>(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?)")
_BOOLEANS = {"true": True, "false": False}


def parse_value(text: str) -> Any:
    """A value as ``--set`` reads it: TOML, else the bare string (also ``fpend sweep --values``)."""
    number = _DECIMAL.fullmatch(text)
    if number is not None:  # what tomllib gives for it (tests/test_override_values.py)
        return float(text) if number.group("float") else int(text)
    if text in _BOOLEANS:
        return _BOOLEANS[text]
    try:
        parsed = tomllib.loads("v = " + text)
    except tomllib.TOMLDecodeError:
        return text
    return parsed["v"] if list(parsed) == ["v"] else text


# Overrides parsed before, by their text: a sweep's points all carry the command line's own
# ``--set`` items (and a grid's values recur across its other dims). Only overrides whose value is
# an immutable scalar are kept (a table or list value is parsed anew, as the data it lands in is
# changed by later overrides); errors are never kept (raised anew). At most _KEPT_OVERRIDES.
_kept_overrides: dict[str, _Override] = {}
_KEPT_OVERRIDES = 1024
_SCALARS = (int, float, bool, str)


def _parse_override(item: str, source: str) -> _Override:
    """``KEY=VALUE`` -> the key's path and the value as TOML reads it (:func:`parse_value`)."""
    kept = _kept_overrides.get(item)
    if kept is not None:
        return kept
    override = _parse_new_override(item, source)
    if type(override.value) in _SCALARS:
        if len(_kept_overrides) >= _KEPT_OVERRIDES:
            _kept_overrides.clear()
        _kept_overrides[item] = override
    return override


def _parse_new_override(item: str, source: str) -> _Override:
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep:
        raise ConfigError(f"expected KEY=VALUE, got {item!r}", file=source, key="--set")
    parts = tuple(p.strip() for p in key.split("."))
    if not key or not all(parts):
        raise ConfigError(f"bad key {key!r} in {item!r} (expected a dotted path like solve.dt)",
                          file=source, key="--set")
    return _Override(parts, parse_value(value.strip()))


def _apply_override(data: dict[str, Any], override: _Override, source: str) -> None:
    where = "--set " + ".".join(override.path)
    node: Any = data
    for depth, part in enumerate(override.path):
        name = ".".join(override.path[:depth]) or "the config"
        last = depth == len(override.path) - 1
        if isinstance(node, dict):
            if last:
                node[part] = override.value
            else:
                node = node.setdefault(part, {})
        elif isinstance(node, list):
            if not part.isdigit():
                raise ConfigError(f"{name} is a list: {part!r} is not an index", file=source, key=where)
            index = int(part)
            if index >= len(node):
                raise ConfigError(
                    f"index {index} is past the end of {name} ({len(node)} entries)", file=source, key=where
                )
            if last:
                node[index] = override.value
            else:
                node = node[index]
        else:
            raise ConfigError(f"{name} is {_describe(node)}, not a table or list", file=source, key=where)


# ---------------------------------------------------------------------------------------------
# Error messages
# ---------------------------------------------------------------------------------------------
