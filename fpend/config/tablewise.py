"""Validation table by table: the validators of the tables a config holds, built on first use.

``Config.model_validate`` builds one validator for the whole schema the first time it runs: every
table and every element, time-function and load kind, about three times the work of the few tables
a typical config holds (docs/ARCHITECTURE.md, "Start-up"). :func:`validate_by_table` validates each
table present with its own model (each builds its validator on its first use) and assembles the
``Config`` from them, then runs the checks that span tables (``Config._check_against_pendula``).

It is a fast path only, and the whole schema stays the reference: the config it accepts is the
one ``Config.model_validate`` gives (same values, same ``model_fields_set`` at every level;
tests/test_config_tablewise.py), and whenever anything is not plain (a key or shape the fast path
does not handle, or any error at all) it answers None and the caller validates with the whole schema,
whose errors are reported as before (every error at once, with its location and "did you mean").
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from typing import Any

from pydantic import BaseModel, ValidationError
from pydantic_core import PydanticCustomError

from .elements import ELEMENT_KINDS, NodeConfig
from .functions import LOAD_KINDS, TIME_FUNCTION_KINDS
from .root import Config
from .tables import (
    ChartConfig,
    EnsembleConfig,
    InitialConfig,
    LimitsConfig,
    OutputConfig,
    SolveConfig,
    SurfaceConfig,
    SweepConfig,
    SystemConfig,
)

# Config's fields that hold one table: required ones (system, solve), defaulted ones and optional ones
_TABLES: dict[str, type[BaseModel]] = {
    "system": SystemConfig,
    "initial": InitialConfig,
    "solve": SolveConfig,
    "output": OutputConfig,
    "surface": SurfaceConfig,
    "ensemble": EnsembleConfig,
    "chart": ChartConfig,
    "sweep": SweepConfig,
    "limits": LimitsConfig,
}
# Config's fields that hold a list of tables ([[element]], [[load]]: tagged by kind; [[node]])
_KINDS: dict[str, dict[str, type[BaseModel]]] = {"element": ELEMENT_KINDS, "load": LOAD_KINDS}


_REQUIRED = frozenset(("system", "solve"))  # Config's fields without a default
_FIELDS = frozenset(Config.model_fields)
_FIELD_ITEMS = tuple(Config.model_fields.items())


class _NotPlain(Exception):
    """The input is not of the shapes the fast path handles: the whole schema decides."""


class KeptTables:
    """The validated tables of one config's parsed data (a :class:`.loading.ConfigTemplate`'s), each
    validated on first use and kept, for loads of data that holds some of those very tables
    unchanged: a sweep point's overrides touch one table or two, and the others are the
    template's own objects (:func:`.loading._copy_along` copies only what an override changes).

    A table is taken from here only when the data holds the template's own object for it (``is``,
    not ``==``: ``1 == 1.0 == True`` in Python, and the schema tells them apart), and the template's
    data is never changed (every load copies what its overrides touch), so a kept table is the
    one validating it again would give. Only tables that nothing changes after validation are
    kept: the one-table tables (``[system]``, ``[solve]``, ...), the default ones of a data
    without them (``[initial]``, ``[output]``) and the members of ``[[element]]`` and
    ``[[node]]``; time functions (``[temperature.NAME]``, ``[[load]]``) are validated at every
    load, as a table function takes its samples when loaded (``loading._read_tables``). Bounded
    by the template: one validated object per table it holds. Each load's ``Config`` shares the
    kept objects with the other loads of the template, which fpend never changes (validated
    configs are read only: tests/test_config_kept_tables.py)."""

    def __init__(self, data: dict[str, Any]) -> None:
        self._data = data
        self._validated: dict[tuple[str, int], BaseModel] = {}

    def validated(self, name: str, index: int, value: Any, validate) -> BaseModel:
        """``validate(value)``, kept when ``value`` is the template's own table ``name`` (member
        ``index`` of the list ``name``, or -1 for a one-table field)."""
        own = self._data.get(name)
        if index >= 0:
            own = own[index] if type(own) is list and index < len(own) else None
        if own is None or value is not own:
            return validate(value)
        key = (name, index)
        found = self._validated.get(key)
        if found is None:
            found = self._validated[key] = validate(value)
        return found

    def default(self, name: str, make) -> BaseModel:
        """``make()``, the table ``name`` of its own defaults (a data without that table), kept."""
        key = (name, -2)
        found = self._validated.get(key)
        if found is None:
            found = self._validated[key] = make()
        return found


def validate_by_table(data: dict[str, Any], kept: KeptTables | None = None) -> Config | None:
    """The validated ``Config`` of ``data`` (the shape ``tomllib`` gives), or None when the whole
    schema must decide: a shape the fast path does not handle, or any validation error. ``kept``:
    the validated tables of the data ``data`` was made from (:class:`KeptTables`)."""
    if not _REQUIRED <= data.keys() or not data.keys() <= _FIELDS:
        return None  # a missing or unknown top-level key: an error, reported by the whole schema
    try:
        values = {name: _field(name, value, kept) for name, value in data.items()}
        # model_fields_set: the keys given, as validation sets it; the defaults of the others as
        # validation fills them in
        if kept is None:
            config = Config.model_construct(_fields_set=set(values), **_defaults(values.keys()), **values)
        else:
            config = Config.model_construct(_fields_set=set(values), **_with_kept_defaults(values, kept))
        config._check_against_pendula()
    except (_NotPlain, ValidationError, PydanticCustomError, ValueError, AssertionError):
        return None  # the errors a validator raises, which pydantic reports: the whole schema reports them
    return config


def _defaults(given: Iterable[str]) -> dict[str, Any]:
    """The defaults of Config's fields not ``given``: the factory's product, else the default.

    (What ``model_construct`` fills in by itself, without asking each factory's signature whether
    it takes the validated data: Config's factories take no argument, tests/test_config_tablewise.py.)
    """
    fields = Config.model_fields
    return {name: field.default_factory() if field.default_factory is not None else _copied(field.default)
            for name, field in fields.items() if name not in given}


def _with_kept_defaults(values: dict[str, Any], kept: KeptTables) -> dict[str, Any]:
    """Every field of Config in its order: ``values``, else its default as :func:`_defaults` makes
    it, the default tables (``[initial]``, ``[output]``: a table of its own defaults when absent)
    kept in ``kept`` (:meth:`KeptTables.default`); lists and dicts anew."""
    fields = {}
    for name, field in _FIELD_ITEMS:
        if name in values:
            fields[name] = values[name]
        elif field.default_factory is None:
            fields[name] = _copied(field.default)
        elif name in _TABLES:
            fields[name] = kept.default(name, field.default_factory)
        else:
            fields[name] = field.default_factory()
    return fields


def _copied(default: Any) -> Any:
    """A default as model_construct would own it: a deep copy, except of immutable plain values
    (None, text, numbers), which are themselves."""
    if default is None or type(default) in (str, int, float, bool):
        return default
    return copy.deepcopy(default)


def _field(name: str, value: Any, kept: KeptTables | None = None) -> Any:
    """One top-level value, validated as the field ``name`` of ``Config`` validates it (the
    tables ``kept`` holds taken from it)."""
    if name == "title":
        if type(value) is not str:  # Text | None: strict str
            raise _NotPlain
        return value
    if name in _TABLES:
        if kept is not None:
            return kept.validated(name, -1, value, lambda table: _table(_TABLES[name], table))
        return _table(_TABLES[name], value)
    if name == "node":
        if kept is not None:
            return [kept.validated(name, k, item, lambda table: _table(NodeConfig, table))
                    for k, item in enumerate(_list(value))]
        return [_table(NodeConfig, item) for item in _list(value)]
    if name == "element" and kept is not None:
        return [kept.validated(name, k, item, lambda table: _tagged(ELEMENT_KINDS, table))
                for k, item in enumerate(_list(value))]
    if name in _KINDS:
        return [_tagged(_KINDS[name], item) for item in _list(value)]
    if name == "temperature":
        if type(value) is not dict or any(type(key) is not str for key in value):
            raise _NotPlain
        return {key: _tagged(TIME_FUNCTION_KINDS, item) for key, item in value.items()}
    raise _NotPlain


def _list(value: Any) -> list[Any]:
    if type(value) is not list:
        raise _NotPlain
    return value


def _table(model: type[BaseModel], value: Any) -> BaseModel:
    if type(value) is not dict:
        raise _NotPlain  # None for an optional table, a model instance, a wrong type: the whole schema
    return model.model_validate(value)


def _tagged(kinds: dict[str, type[BaseModel]], value: Any) -> BaseModel:
    """A member of a union discriminated by ``kind``: the model its tag names."""
    if type(value) is not dict:
        raise _NotPlain
    kind = value.get("kind")
    if type(kind) is not str or kind not in kinds:
        raise _NotPlain
    return kinds[kind].model_validate(value)


def dump_config(config: Config) -> dict[str, Any]:
    """``config.model_dump()`` (mode "python") table by table: the serializers of the tables
    present, not one of the whole schema (which building ``Config``'s would take)."""
    return {name: _dump(getattr(config, name)) for name in Config.model_fields}


def _dump(value: Any) -> Any:
    if isinstance(value, BaseModel):
        return value.model_dump()
    if isinstance(value, list):
        return [_dump(item) for item in value]
    if isinstance(value, dict):
        return {key: _dump(item) for key, item in value.items()}
    return value
