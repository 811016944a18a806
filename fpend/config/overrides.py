"""``--set KEY=VALUE`` overrides: parsed as TOML values and applied to the raw config data."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from typing import Any

from fpend.errors import ConfigError

from .fields import _describe


@dataclass(frozen=True)
class _Override:
    path: tuple[str, ...]
    value: Any


def parse_value(text: str) -> Any:
    """A value as ``--set`` reads it: TOML, else the bare string (also ``fpend sweep --values``)."""
    try:
        parsed = tomllib.loads("v = " + text)
    except tomllib.TOMLDecodeError:
        return text
    return parsed["v"] if list(parsed) == ["v"] else text


def _parse_override(item: str, source: str) -> _Override:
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
