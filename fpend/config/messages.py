"""Error messages: each pydantic error as one short located line ``FILE:LINE: key.path: message``,
with "did you mean" for misspelt keys, kinds and values."""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel

from fpend.errors import ConfigError, ConfigErrors

from .elements import ELEMENT_KINDS, PronyTerm
from .fields import Path, _describe, _length_message
from .functions import LOAD_KINDS, TIME_FUNCTION_KINDS
from .locator import _Locator
from .root import Config
from .tables import (
    ChartConfig,
    EnsembleConfig,
    InitialConfig,
    LimitsConfig,
    OutputConfig,
    SolveConfig,
    SystemConfig,
)


def _table_fields(model: type[BaseModel]) -> list[str]:
    names = [n for n in model.model_fields if n != "kind"]
    for common in ("rest_length", "anchor", "links"):  # the optional common keys read best last
        if common in names:
            names.remove(common)
            names.append(common)
    return names


def _model_at(path: Path) -> type[BaseModel] | None:
    """The schema class that the table at ``path`` (tags stripped) is validated by, if known."""
    top = {"system": SystemConfig, "initial": InitialConfig, "solve": SolveConfig, "output": OutputConfig,
           "ensemble": EnsembleConfig, "chart": ChartConfig, "limits": LimitsConfig}
    if not path:
        return Config
    if len(path) == 1:
        return top.get(str(path[0]))
    return None


def _strip_tags(loc: Sequence[str | int], data: Any, missing: bool) -> list[str | int]:
    """Drop union tags from a pydantic location by walking the input data."""
    path: list[str | int] = []
    node = data
    for k, part in enumerate(loc):
        last = k == len(loc) - 1
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        elif last and missing and isinstance(node, dict):
            node = None
        else:
            continue  # a union tag, not a key
        path.append(part)
    return path


def _expected(ctx: dict[str, Any]) -> str:
    return ", ".join(re.findall(r"'([^']*)'", str(ctx.get("expected", ""))))


def _message(err: dict[str, Any], path: list[str | int], data: Any) -> tuple[list[str | int], str]:
    """A short human message for one pydantic error (and the path it is about)."""
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    got = _describe(value)
    if kind == "fpend":
        at = [int(p) if p.isdigit() else p for p in str(ctx["at"]).split(".")]
        return path + at, str(ctx["text"])
    if kind == "missing" and isinstance(_lookup(data, path), list):  # a short [i, j] pair
        count = len(_lookup(data, path))
        return path, f"must be a pair [i, j], got {count} entr{'y' if count == 1 else 'ies'}"
    table_kinds = TIME_FUNCTION_KINDS if path and path[0] in ("temperature", "load") else ELEMENT_KINDS
    if kind == "union_tag_invalid":
        tag = value.get("kind") if isinstance(value, dict) else ctx.get("tag")
        kinds = ", ".join(table_kinds)
        if isinstance(tag, str):
            text = f"unknown kind {tag!r}{did_you_mean(tag, table_kinds)}"
        else:
            text = f"kind must be a string, got {_describe(tag)}"
        return path + ["kind"], f"{text} (expected {kinds})"
    if kind == "union_tag_not_found":
        return path + ["kind"], f"missing required key (kind = one of {', '.join(table_kinds)})"
    if kind == "extra_forbidden":
        parent = path[:-1]
        model = _model_at(parent)
        if model is None and len(parent) >= 2 and parent[0] == "element":
            element = _lookup(data, parent)
            if isinstance(element, dict):
                model = ELEMENT_KINDS.get(element.get("kind"))
            if len(parent) == 4 and parent[2] == "terms":
                model = PronyTerm
        if model is None and len(parent) == 2 and parent[0] in ("temperature", "load"):
            table = _lookup(data, parent)
            kinds = TIME_FUNCTION_KINDS if parent[0] == "temperature" else LOAD_KINDS
            if isinstance(table, dict):
                model = kinds.get(table.get("kind"))
        text = f"unknown key {path[-1]!r}"
        if model is not None:
            fields = _table_fields(model)
            text += f"{did_you_mean(str(path[-1]), fields)} (expected one of: {', '.join(fields)})"
        return path, text
    simple = {
        "missing": "missing required key",
        "finite_number": "must be finite",
        "float_type": f"must be a number, got {got}",
        "float_parsing": f"must be a number, got {got}",
        "int_type": f"must be an integer, got {got}",
        "int_parsing": f"must be an integer, got {got}",
        "int_from_float": f"must be an integer, got {got}",
        "string_type": f"must be a string, got {got}",
        "bool_type": f"must be true or false, got {got}",
        "list_type": f"must be a list, got {got}",
        "tuple_type": f"must be a pair [i, j], got {got}",
        "model_type": f"must be a table, got {got}",
        "model_attributes_type": f"must be a table, got {got}",
        "dict_type": f"must be a table, got {got}",
        "greater_than": f"must be > {ctx.get('gt', 0):g}",
        "greater_than_equal": f"must be >= {ctx.get('ge', 0):g}",
        "less_than": f"must be < {ctx.get('lt', 0):g}",
        "less_than_equal": f"must be <= {ctx.get('le', 0):g}",
    }
    if kind in simple:
        return path, simple[kind]
    if kind == "literal_error":
        options = _expected(ctx)
        if isinstance(value, str):
            hint = did_you_mean(value, options.split(", "))
            return path, f"unknown value {value!r}{hint} (expected one of: {options})"
        return path, f"must be one of: {options}, got {got}"
    if kind in ("too_short", "too_long"):
        if ctx.get("field_type") == "Tuple":
            return path, f"must be a pair [i, j], got {ctx.get('actual_length')} entries"
        if kind == "too_short" and ctx.get("min_length") == 1:
            return path, "must not be empty"
        bound = "at least" if kind == "too_short" else "at most"
        limit = ctx.get("min_length", ctx.get("max_length"))
        return path, f"must have {bound} {limit} entries, got {ctx.get('actual_length')}"
    return path, str(err.get("msg", "invalid value")).removeprefix("Value error, ")


def _lookup(data: Any, path: Sequence[str | int]) -> Any:
    for part in path:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def did_you_mean(word: str, options: Sequence[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``options`` to a misspelt ``word``, else ``""``."""
    close = difflib.get_close_matches(word, [str(o) for o in options], n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


_SUGGESTION = re.compile(r"did you mean '([^']*)'\?")


def _pendula_problems(data: Any) -> list[tuple[list[str | int], str]]:
    """Lists and links of the raw ``data`` checked against a valid ``system.pendula``: (path, message)."""
    system = data.get("system") if isinstance(data, dict) else None
    n = system.get("pendula") if isinstance(system, dict) else None
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        return []
    problems: list[tuple[list[str | int], str]] = []
    initial = data.get("initial")
    for table, names in ((system, ("mass", "length")), (initial, ("angle", "velocity"))):
        for name in names:
            value = table.get(name) if isinstance(table, dict) else None
            if isinstance(value, list) and len(value) != n:
                problems.append(([("system" if table is system else "initial"), name], _length_message(n, len(value))))
    elements = data.get("element")
    for k, item in enumerate(elements if isinstance(elements, list) else ()):
        links = item.get("links") if isinstance(item, dict) else None
        for m, pair in enumerate(links if isinstance(links, list) else ()):
            ends = [e for e in (pair if isinstance(pair, list) else ()) if isinstance(e, int) and not isinstance(e, bool)]
            for end in ends:
                if end > n:
                    problems.append((["element", k, "links", m], f"links to pendulum {end} but system.pendula = {n}"))
                    break
    return problems


def _collect(
    errors: Sequence[dict[str, Any]],
    data: Any,
    source: str,
    text: str,
    overrides: Sequence[tuple[str, ...]],
    extra: Sequence[tuple[list[str | int], str]] = (),
) -> ConfigError:
    """Every pydantic error as its own located ConfigError, sorted by line (one, or a ConfigErrors).

    A missing key that an unknown key in the same table is a likely misspelling of is left out:
    the 'did you mean' of the unknown key already says how to fix both.
    """
    found: list[tuple[list[str | int], str, str]] = []
    for err in errors:
        path = _strip_tags(err["loc"], data, err["type"] == "missing")
        path, message = _message(err, path, data)
        found.append((path, message, err["type"]))
    found += [(list(path), message, "fpend") for path, message in extra]
    misspelt = set()
    for path, message, kind in found:
        m = _SUGGESTION.search(message)
        if kind == "extra_forbidden" and m:
            misspelt.add(tuple(str(p) for p in path[:-1]) + (m.group(1),))
    located: list[ConfigError] = []
    seen: set[str] = set()
    for path, message, kind in found:
        if kind == "missing" and tuple(str(p) for p in path) in misspelt:
            continue
        error = _located_error(path, message, source, text, overrides)
        if str(error) not in seen:
            seen.add(str(error))
            located.append(error)
    located.sort(key=lambda e: (e.line is None, e.line or 0, e.key or ""))
    return located[0] if len(located) == 1 else ConfigErrors(located)


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------


def _located_error(
    path: Sequence[str | int],
    message: str,
    source: str,
    text: str,
    overrides: Sequence[tuple[str, ...]],
) -> ConfigError:
    parts = tuple(str(p) for p in path)
    key = ".".join(parts)
    locator = _Locator(text)
    if any(parts[: len(o)] == o for o in overrides):
        return ConfigError(message, file=source, key="--set " + key)
    if parts and parts not in locator.lines and any(o[: len(parts)] == parts for o in overrides):
        return ConfigError(message, file=source, key="--set " + key)  # a table only --set made
    return ConfigError(message, file=source, line=locator.line(parts), key=key or None)
