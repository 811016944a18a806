"""The table-by-table fast path of config validation (fpend/config/tablewise.py) against the whole
schema (``Config.model_validate``), which stays the reference: whatever the fast path accepts, the
whole schema accepts with the same values and the same ``model_fields_set`` at every level, and
whatever the whole schema refuses, the fast path leaves to it (returns None)."""

from __future__ import annotations

import ast
import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from pydantic import BaseModel, ValidationError

from fpend.config import Config, parse_config_text
from fpend.config.tablewise import dump_config, validate_by_table
from fuzz_configs import config as fuzzed_config

REPO = Path(__file__).resolve().parents[1]

# hostile leaf values: wrong types, bounds, None (dict API), empty containers, model-like tables
HOSTILE: list[Any] = [None, 0, -1, 1.5, 10**31, math.nan, math.inf, "", "x", True, [], [1.0], {}, {"a": 1},
                      [[1, 2]], [{"kind": "spring"}], {"kind": "harmonic", "amplitude": 1.0, "frequency": 1.0}]


EXTRA = ['''title = "tables the other configs leave out"
[system]
pendula = 2
mass = [1.0, 2.0]
[[element]]
kind = "hereditary"
arm = 0.5
stiffness_long = 1.0
terms = [{stiffness = 1.0, relaxation_time = 0.3}]
links = [[0, 1], [1, 2]]
[solve]
t_end = 1.0
dt = 1e-2
[output]
file = "out.h5"
energy = true
[limits]
steps = 1e6
wall_seconds = 30.0
[sweep]
command = "simulate"
max_output = "1 GiB"
reduce = false
[[sweep.dim]]
key = "element.0.arm"
values = [0.5, 1.0]
[[sweep.dim]]
key = "solve.dt"
grid = "log:1e-3:1e-2:3"
''', '''[system]
pendula = 2
[[element]]
kind = "spring"
arm = 1.0
stiffness = 1.0
[[load]]
kind = "random"
pendulum = 1
process = "ou"
std = 0.1
correlation_time = 0.5
[ensemble]
paths = 4
[solve]
t_end = 1.0
[output]
elements = false
''']


def _corpus() -> list[tuple[str, dict[str, Any]]]:
    """Every shipped config and every TOML config text written in the tests."""
    found = [(path.name, tomllib.loads(path.read_text())) for path in sorted((REPO / "configs").glob("*.toml"))]
    for path in sorted((REPO / "tests").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and "[system]" in node.value:
                try:
                    data = tomllib.loads(node.value)
                except tomllib.TOMLDecodeError:
                    continue
                found.append((f"{path.name}:{node.lineno}", data))
    return found


CORPUS = _corpus()


def _copied(value: Any) -> Any:
    """A fresh copy of TOML-like data (nested dicts and lists of immutable leaves): what
    copy.deepcopy gives such data, without its memo bookkeeping (most of this file's run time)."""
    if isinstance(value, dict):
        return {key: _copied(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_copied(item) for item in value]
    if isinstance(value, (str, int, float, type(None))) or type(value).__module__ == "datetime":
        return value  # immutable
    return copy.deepcopy(value)


def _fields_sets(value: Any, path: str = "") -> dict[str, set[str]]:
    """model_fields_set of every model inside ``value``, by path."""
    if isinstance(value, BaseModel):
        out = {path: set(value.model_fields_set)}
        for name in type(value).model_fields:
            out.update(_fields_sets(getattr(value, name), f"{path}.{name}"))
        return out
    if isinstance(value, list):
        return {k: v for i, item in enumerate(value) for k, v in _fields_sets(item, f"{path}.{i}").items()}
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in _fields_sets(item, f"{path}.{key}").items()}
    return {}


def _same_as_whole_schema(data: dict[str, Any]) -> bool:
    """Check the fast path against the whole schema on ``data``; True when the fast path answered."""
    try:
        whole = Config.model_validate(_copied(data))
    except ValidationError:
        whole = None
    fast = validate_by_table(_copied(data))
    if fast is None:
        return False
    assert whole is not None, "the fast path accepted a config the whole schema refuses"
    assert fast == whole
    assert _fields_sets(fast) == _fields_sets(whole)
    assert dump_config(fast) == whole.model_dump()
    return True


def test_the_corpus_is_large_and_varied():
    """The corpus below holds every table and kind (else the tests would not cover them)."""
    assert len(CORPUS) > 40
    keys = {key for _, data in CORPUS for key in data}
    assert {"system", "element", "node", "initial", "solve", "output", "surface", "temperature", "load",
            "ensemble", "chart", "limits", "sweep", "title"} <= keys
    kinds = {e.get("kind") for _, data in CORPUS for e in data.get("element", [])}
    assert {"spring", "damper", "creep", "hereditary", "thermo"} <= kinds


def _valid_under_whole_schema(data: dict[str, Any]) -> bool:
    try:
        Config.model_validate(_copied(data))
    except ValidationError:
        return False
    return True


# split at collection, so that no case is skipped: the corpus holds the invalid configs of the
# error tests too
VALID = [(name, data) for name, data in CORPUS if _valid_under_whole_schema(data)]
INVALID = [(name, data) for name, data in CORPUS if not _valid_under_whole_schema(data)]


@pytest.mark.parametrize("name,data", VALID, ids=[name for name, _ in VALID])
def test_valid_configs_take_the_fast_path_with_the_same_result(name, data):
    assert _same_as_whole_schema(data), "a valid plain config should not need the whole schema"


@pytest.mark.parametrize("name,data", INVALID, ids=[name for name, _ in INVALID])
def test_invalid_configs_are_left_to_the_whole_schema(name, data):
    """The fast path never accepts what the whole schema refuses: it defers, and the whole
    schema reports (so the error messages are those of the whole schema)."""
    assert not _same_as_whole_schema(data)


def test_the_corpus_holds_valid_and_invalid_configs():
    assert len(VALID) > 40 and INVALID


def _leaves(data: Any, path: tuple = ()) -> list[tuple]:
    """Paths of every key and list entry in ``data``, tables included."""
    out = [path] if path else []
    if isinstance(data, dict):
        for key, value in data.items():
            out += _leaves(value, path + (key,))
    elif isinstance(data, list):
        for k, value in enumerate(data):
            out += _leaves(value, path + (k,))
    return out


def _edited(data: dict[str, Any], path: tuple, value: Any, remove: bool) -> dict[str, Any]:
    out = _copied(data)
    node = out
    for part in path[:-1]:
        node = node[part]
    if remove:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


def test_every_single_edit_of_every_config_agrees_with_the_whole_schema():
    """Each key of each corpus config replaced by each hostile value, or removed, and unknown keys
    added to each table: the fast path accepts exactly with the whole schema's result, or defers."""
    answered = deferred = 0
    for _, data in CORPUS:
        for path in _leaves(data):
            for value in HOSTILE:
                ok = _same_as_whole_schema(_edited(data, path, value, remove=False))
                answered, deferred = answered + ok, deferred + (not ok)
            ok = _same_as_whole_schema(_edited(data, path, None, remove=True))
            answered, deferred = answered + ok, deferred + (not ok)
        for path in [()] + [p for p in _leaves(data) if isinstance(_get(data, p), dict)]:
            _same_as_whole_schema(_edited(data, path + ("no_such_key",), 1.0, remove=False))
    assert answered > 1000 and deferred > 1000  # both paths taken many times


def _get(data: Any, path: tuple) -> Any:
    for part in path:
        data = data[part]
    return data


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fuzzed_config())
def test_fuzzed_configs_agree_with_the_whole_schema(data):
    _same_as_whole_schema(data)


def test_configs_defaults_take_no_validated_data():
    """The fast path calls Config's default factories with no argument (as pydantic does for these)."""
    for field in Config.model_fields.values():
        assert field.default_factory is None or not field.default_factory_takes_validated_data


def test_errors_still_come_from_the_whole_schema():
    """A config with errors in several tables reports all of them at once, located and with
    'did you mean' (the fast path defers on the first error it meets)."""
    text = ('[system]\npendula = 2\nmas = 1.0\n\n[[element]]\nkind = "sprung"\narm = 1.0\n\n'
            '[solve]\nt_end = -1.0\n')
    with pytest.raises(Exception) as info:
        parse_config_text(text, "c.toml")
    lines = str(info.value).splitlines()
    assert lines == [
        "c.toml:3: system.mas: unknown key 'mas'; did you mean 'mass'? (expected one of: pendula, mass, length,"
        " gravity, gravity_model, ends, geometry, pivot_spacing, pivots, motion)",
        "c.toml:6: element.0.kind: unknown kind 'sprung'; did you mean 'spring'? (expected spring, damper,"
        " hereditary, creep, thermo)",
        "c.toml:10: solve.t_end: must be > 0",
    ]
