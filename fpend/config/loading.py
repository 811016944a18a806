"""Loading: a file, TOML text or a dict -> ``LoadedConfig`` (overrides applied, validated, table
files read), with the limits on nesting and integer size checked first."""

from __future__ import annotations

import copy
import functools
import os
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NoReturn

from pydantic import ValidationError

from fpend.errors import ConfigError

from .fields import _describe
from .functions import TableFunction
from .messages import _collect, _located_error, _pendula_problems
from .root import Config
from .tablewise import KeptTables, validate_by_table


@dataclass(frozen=True)
class LoadedConfig:
    """A validated config together with the TOML text as run and where it came from.

    ``text`` (the config as run: the file's text, or with ``--set`` applied the TOML of the data
    they made) is written out on first use only: a sweep validates every point up front and
    stores no point's text (its file keeps the config once), so its points never pay for it."""

    config: Config
    _text: str | None  # None: ``text`` is the TOML of ``_run_data``, made when first asked for
    source: str
    _file_text: str = field(default="", repr=False, compare=False)
    _overrides: tuple[tuple[str, ...], ...] = field(default=(), repr=False, compare=False)
    _lines: bool = field(default=True, repr=False, compare=False)  # False: no text to point into (a dict)
    _run_data: dict[str, Any] | None = field(default=None, repr=False, compare=False)

    @functools.cached_property
    def text(self) -> str:
        """The config as run (TOML text)."""
        return self._text if self._text is not None else _run_text(self._run_data, self.source)

    @property
    def path(self) -> str:
        """The file path as given (alias of ``source``)."""
        return self.source

    def error(self, key: str, message: str) -> ConfigError:
        """A ConfigError located at dotted ``key`` (for checks done after loading)."""
        text = (self._file_text or self.text) if self._lines else ""
        return _located_error(key.split("."), message, self.source, text, self._overrides)



def _toml_error(exc: tomllib.TOMLDecodeError, text: str, source: str) -> ConfigError:
    message = str(exc)
    m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", message)
    line = None
    if m:
        line = int(m.group(1))
        message = message[: m.start()] + f" (column {m.group(2)})"
    elif message.endswith("(at end of document)"):
        line = max(1, len(text.splitlines()))
        message = message.removesuffix(" (at end of document)") + " (at end of file)"
    message = message[:1].lower() + message[1:]
    return ConfigError(f"not valid TOML: {message}", file=source, line=line)


def parse_config_text(text: str, source: str = "<string>", overrides: Sequence[str] = ()) -> LoadedConfig:
    """Parse and validate config TOML ``text``; ``overrides`` are ``KEY=VALUE`` strings (``--set``)."""
    return _validate(parse_config_template(text, source)._data, text, source, overrides, verbatim=True)


@dataclass(frozen=True)
class ConfigTemplate:
    """Config TOML parsed once (and its nesting checked), for many runs that differ only by their
    overrides (the points of a sweep): :meth:`load` validates one of them exactly as
    :func:`parse_config_text` does, the same checks and the same error messages, without parsing
    the text again."""

    text: str
    source: str
    _data: dict[str, Any] = field(repr=False, compare=False)
    _kept: KeptTables = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_kept", KeptTables(self._data))

    def load(self, overrides: Sequence[str] = ()) -> LoadedConfig:
        # every load copies the tables and lists its overrides change (_copy_along), so the
        # template's data stays as parsed for the next load; the tables it leaves alone are the
        # template's own, whose validated objects are kept (tablewise.KeptTables)
        return _validate(self._data, self.text, self.source, overrides, verbatim=True, kept=self._kept)


def _copy_along(data: dict[str, Any], paths: Sequence[tuple[str, ...]]) -> dict[str, Any]:
    """``data`` (parsed TOML: dicts, lists and immutable values) with a copy of each table and
    list on the way to each of ``paths`` (as :func:`.overrides._apply_override` walks it: list
    members by their decimal index), so that setting those paths changes nothing of ``data``;
    everything else is ``data``'s own."""
    root = dict(data)
    mine = {id(root)}  # the containers copied here: changed in place by the overrides
    for path in paths:
        node: Any = root
        for part in path[:-1]:
            if type(node) is dict:
                key: str | int = part
                child = node.get(part)
            elif type(node) is list and part.isdigit() and int(part) < len(node):
                key = int(part)
                child = node[key]
            else:
                break  # the override fails here, changing nothing
            if type(child) is dict or type(child) is list:
                if id(child) not in mine:
                    child = dict(child) if type(child) is dict else list(child)
                    node[key] = child
                    mine.add(id(child))
                node = child
            else:
                break  # no table here (the override makes one in the copy, or fails)
    return root


def parse_config_template(text: str, source: str = "<string>") -> ConfigTemplate:
    """Parse config TOML ``text`` for :meth:`ConfigTemplate.load` (raises the TOML errors of
    :func:`parse_config_text`)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _toml_error(exc, text, source) from None
    except RecursionError:
        raise ConfigError(f"not valid TOML for fpend: nested more than {MAX_NESTING} levels deep",
                          file=source) from None
    except ValueError:  # an integer beyond Python's digit limit (4300 digits)
        raise ConfigError("not valid TOML for fpend: an integer has more than 4300 digits", file=source) from None
    _check_nesting(data, source, text)
    return ConfigTemplate(text, source, data)


def parse_config_data(data: dict[str, Any], source: str = "<dict>", overrides: Sequence[str] = ()) -> LoadedConfig:
    """Validate a config given as a dict (the shape ``tomllib`` gives); the text as run is its TOML.

    Errors name the key path but no line (``<dict>: key.path: message``).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"a config must be a table (dict), got {_describe(data)}", file=source)
    _check_nesting(data, source, "")  # before deepcopy, which recurses
    return _validate(copy.deepcopy(data), "", source, overrides, verbatim=False)


def _validate(data: dict[str, Any], text: str, source: str, overrides: Sequence[str], verbatim: bool,
              kept: KeptTables | None = None) -> LoadedConfig:
    """Apply the overrides to a copy of ``data`` and validate it; ``text`` (may be empty) locates
    errors. ``kept``: the validated tables of ``data`` (a template's), whose loads copy only what
    the overrides change and take the tables they leave alone from ``kept``."""
    parsed = []
    if overrides:
        from .overrides import _apply_override, _parse_override  # --set only

        parsed = [_parse_override(item, source) for item in overrides]
        data = _copy_along(data, [o.path for o in parsed]) if kept is not None else copy.deepcopy(data)
        for override in parsed:
            _apply_override(data, override, source)
    paths = tuple(o.path for o in parsed)
    if not all(_within_limits(o.value, len(o.path)) for o in parsed):
        _check_nesting(data, source, text, paths)  # the whole data again: the same error as ever
    try:
        # the tables present, each by its own validator (built on first use); any error, or a
        # shape that path does not take, goes through the whole schema, which reports every error
        config = validate_by_table(data, kept)
        if config is None:
            config = Config.model_validate(data)
    except ValidationError as exc:
        # the checks against system.pendula run in the schema only once every key is valid on its
        # own; on the raw data they report their errors together with the others
        raise _collect(exc.errors(), data, source, text, paths, _pendula_problems(data)) from None
    _read_tables(config, source, text, paths)
    if not verbatim:  # a dict may hold what TOML cannot: refused now
        return LoadedConfig(config, _run_text(data, source), source, _file_text=text, _overrides=paths, _lines=False)
    if parsed:  # TOML text and --set values (TOML literals): their TOML is written when asked for
        return LoadedConfig(config, None, source, _file_text=text, _overrides=paths, _run_data=data)
    return LoadedConfig(config, text, source, _file_text=text, _overrides=paths)


def _run_text(data: dict[str, Any], source: str) -> str:
    """The TOML text of validated config data (the config as run)."""
    import tomli_w

    try:
        return tomli_w.dumps(plain_toml(data))
    except TypeError as exc:
        raise ConfigError(f"not representable as TOML: {exc}", file=source) from None


def plain_toml(value: Any) -> Any:
    """Tuples -> lists and None (an absent key) left out, recursively: what TOML can hold."""
    if isinstance(value, dict):
        return {k: plain_toml(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [plain_toml(v) for v in value]
    return value


def _read_tables(config: Config, source: str, text: str, overrides: Sequence[tuple[str, ...]]) -> None:
    """Read and check every ``kind = "table"`` time function (files relative to the config's folder):
    a missing or unreadable file, too few rows, NaN, unsorted times or a table that ends before
    ``solve.t_end`` is refused with the key of its ``file``."""
    for key, function in config.time_functions():
        if not isinstance(function, TableFunction):
            continue
        from fpend import timefunctions  # a table function's reader and checks: not imported without one

        where = key + ".file"

        def refuse(message: str, at: str = where) -> NoReturn:
            raise _located_error(at.split("."), message, source, text, overrides)

        path = function.file
        if not os.path.isabs(path) and source not in ("<string>", ""):
            path = os.path.join(os.path.dirname(os.path.abspath(source)), path)
        if not os.path.isfile(path):
            refuse(f"no such table file: {function.file}")
        try:
            if path.lower().endswith((".h5", ".hdf5", ".hdf")):
                from fpend.hdf5 import read_time_table

                times, values = read_time_table(path, "moment" if key.startswith("load") else "temperature")
            else:
                times, values = timefunctions.read_csv_table(path)
        except (OSError, ValueError, KeyError) as exc:
            refuse(f"cannot read table {function.file}: {exc}")
        problem = timefunctions.check_table(times, values)
        if problem:
            refuse(f"{function.file}: {problem}")
        if times[-1] < config.solve.t_end * (1 - 1e-12):
            refuse(f"{function.file}: the table ends at t = {times[-1]:g} s, before solve.t_end = "
                   f"{config.solve.t_end:g} s (the run would outlast it)")
        function._samples = (times, values)


MAX_NESTING = 16  # tables and lists inside one another; the schema needs 4
MAX_INT_DIGITS = 30  # no integer of the schema needs more; bigger ones are refused before use


def _check_nesting(data: Any, source: str, text: str, overrides: Sequence[tuple[str, ...]] = ()) -> None:
    """Refuse values nested deeper than MAX_NESTING and absurdly long integers, without recursion."""
    stack: list[tuple[Any, tuple[str | int, ...]]] = [(data, ())]
    while stack:
        node, path = stack.pop()
        if len(path) > MAX_NESTING:
            raise _located_error(path[:MAX_NESTING], f"nested more than {MAX_NESTING} levels deep",
                                 source, text, overrides)
        if isinstance(node, dict):
            stack.extend((v, path + (k,)) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, path + (i,)) for i, v in enumerate(node))
        elif _too_long(node):
            raise _located_error(path, f"integer with more than {MAX_INT_DIGITS} digits", source, text, overrides)


def _within_limits(value: Any, depth: int) -> bool:
    """A ``--set`` value that cannot break the limits :func:`_check_nesting` enforces, set at
    ``depth`` into data that met them (every caller of :func:`_validate` checked its data): a
    scalar (no table, no list) no deeper than MAX_NESTING and no over-long integer. Then the
    overridden data need not be walked again (a sweep point's overrides are such values)."""
    if isinstance(value, (dict, list)) or depth > MAX_NESTING:
        return False
    return not _too_long(value)


def _too_long(value: Any) -> bool:
    """An integer of more than MAX_INT_DIGITS digits (by its bits: no decimal conversion)."""
    return isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 3.33 * MAX_INT_DIGITS


def load_config(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> LoadedConfig:
    """Read, parse and validate the config file at ``path`` (see :func:`parse_config_text`)."""
    source = os.fspath(path)
    try:
        with open(source, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise ConfigError("no such file", file=source) from None
    except IsADirectoryError:
        raise ConfigError("is a directory, not a config file", file=source) from None
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", file=source) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text (byte {exc.start})", file=source) from None
    return parse_config_text(text, source, overrides)
