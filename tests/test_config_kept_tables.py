"""A config template's loads (fpend/config/loading.py ``ConfigTemplate.load``: the data copied only
along the overrides' paths, the tables they leave alone validated once and kept,
tablewise.KeptTables; scalar overrides kept by their text) give what a fresh
``parse_config_text`` with the same overrides gives: the same config, the same fields set at
every level, the same text as run, the same errors; and they never change the template's data."""

from __future__ import annotations

import tomllib
from typing import Any

import pytest
import tomli_w
from chain_texts import SPRING_AND_CREEP
from pydantic import BaseModel
from test_config_tablewise import CORPUS, _fields_sets, _leaves

from fpend.config import parse_config_text
from fpend.config.loading import parse_config_template
from fpend.config.overrides import _kept_overrides, _parse_override
from fpend.errors import ConfigError


def _literal(value: Any) -> str:
    return tomli_w.dumps({"v": value}).strip().removeprefix("v = ")


def _outcome(load) -> tuple:
    """What a load gives, comparable: (config, its fields sets, the text as run) or the error."""
    try:
        loaded = load()
    except ConfigError as err:
        return ("error", str(err))
    return ("config", loaded.config, _fields_sets(loaded.config), loaded.text, loaded.source)


def _typed(value: Any) -> Any:
    """Data with the type of every leaf beside it (``1 == 1.0 == True`` in Python)."""
    if isinstance(value, dict):
        return {key: _typed(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_typed(item) for item in value]
    return (type(value).__name__, value)


def _overrides_of(data: dict[str, Any]) -> list[tuple[str, ...]]:
    """Per leaf: its own value again, as another type, a wrong one, a list; an unknown key; a new table."""
    out: list[tuple[str, ...]] = [(), ("surface.alpha_count=3",), ("no_such_table.key=1",)]
    for path, value in [(p, v) for p, v in _leaves_with_values(data)]:
        parts = [str(part) for part in path]
        if any(not part or "." in part or part != part.strip() or "=" in part for part in parts):
            continue
        key = ".".join(parts)
        for literal in {_literal(value) if _literal_ok(value) else "1", "-1", "[0.5, 0.25]", *_retyped(value)}:
            out.append((f"{key}={literal}",))
        out.append((f"{key}=-1", "solve.t_end=2.0"))
    return out


def _retyped(value: Any) -> list[str]:
    """The same value as another type, equal to it in Python (``3 == 3.0``, ``True == 1``): a
    table holding it compares equal to the template's, and must not be taken for it."""
    if isinstance(value, bool):
        return [str(int(value))]
    if isinstance(value, int) and abs(value) < 10**15:
        return [f"{value}.0"]
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return [str(int(value))]
    return []


def _leaves_with_values(data: Any) -> list[tuple[tuple, Any]]:
    out = []
    for path in _leaves(data):
        node = data
        for part in path:
            node = node[part]
        out.append((path, node))
    return out


def _literal_ok(value: Any) -> bool:
    try:
        _literal(value)
    except (TypeError, ValueError):
        return False
    return True


def _texts() -> list[tuple[str, str]]:
    texts = []
    for name, data in CORPUS:
        try:
            text = tomli_w.dumps(data)
        except (TypeError, ValueError):
            continue
        texts.append((name, text))
    return texts


TEXTS = _texts()


@pytest.mark.parametrize("name, text", TEXTS, ids=[name for name, _ in TEXTS])
def test_template_loads_are_fresh_parses_override_by_override(name, text):
    template = parse_config_template(text, "c.toml")
    parsed = _typed(tomllib.loads(text))
    overrides = _overrides_of(tomllib.loads(text))
    for _ in range(2):  # the second round takes the kept tables and overrides of the first
        for items in overrides:
            fresh = _outcome(lambda: parse_config_text(text, "c.toml", items))  # noqa: B023
            assert _outcome(lambda: template.load(items)) == fresh, items  # noqa: B023
    assert _typed(template._data) == parsed  # the template's data as parsed, every leaf's type too


def test_the_corpus_gives_many_loads_of_both_outcomes():
    kinds = {"config": 0, "error": 0}
    for _, text in TEXTS[:40]:
        template = parse_config_template(text, "c.toml")
        for items in _overrides_of(tomllib.loads(text)):
            kinds[_outcome(lambda: template.load(items))[0]] += 1  # noqa: B023
    assert len(TEXTS) > 50 and kinds["config"] > 500 and kinds["error"] > 500, kinds


CHAIN = """\
[system]
pendula = 3
""" + SPRING_AND_CREEP + """\
[temperature.room]
kind = "constant"
value = 1.0
[[load]]
kind = "constant"
value = 0.1
pendulum = 1
[initial]
angle = [0.1, 0.0, -0.1]
[solve]
t_end = 1.0
dt = 1e-3
"""


def _models(value: Any, found: dict[int, Any]) -> dict[int, Any]:
    """Every pydantic model, list and dict inside a validated config, by id."""
    if isinstance(value, BaseModel):
        found[id(value)] = value
        for name in type(value).model_fields:
            _models(getattr(value, name), found)
    elif isinstance(value, (list, dict)):
        found[id(value)] = value
        for item in value.values() if isinstance(value, dict) else value:
            _models(item, found)
    return found


def _containers(value: Any, found: dict[int, Any]) -> dict[int, Any]:
    if isinstance(value, (list, dict)):
        found[id(value)] = value
        for item in value.values() if isinstance(value, dict) else value:
            _containers(item, found)
    return found


def test_the_tables_a_load_leaves_alone_are_kept_and_the_others_made_anew():
    template = parse_config_template(CHAIN, "chain.toml")
    first = template.load(("element.0.stiffness=3.0",)).config
    second = template.load(("element.0.stiffness=4.0",)).config
    assert second.system is first.system and second.initial is first.initial and second.solve is first.solve
    assert second.element[1] is first.element[1]  # the creep element: the template's own table
    assert second.element[0] is not first.element[0] and second.element[0].stiffness == 4.0
    assert second.output is first.output  # a default table, kept too
    # time functions take their samples when loaded: never kept
    assert second.temperature["room"] is not first.temperature["room"] and second.load[0] is not first.load[0]
    third = template.load(("solve.t_end=2.0",)).config
    assert third.solve is not first.solve and third.solve.t_end == 2.0 and third.element[0].stiffness == 2.0
    assert third.element[0] is template.load().config.element[0]  # the template's element again: kept


def test_a_config_shares_no_list_or_table_with_the_templates_data():
    # what the loads share is validated objects only, never the raw data the next load changes
    template = parse_config_template(CHAIN, "chain.toml")
    raw = _containers(template._data, {})
    for items in [(), ("element.0.stiffness=3.0",), ("initial.angle=[0.2, 0.0, 0.0]",)]:
        config = template.load(items).config
        assert not set(_models(config, {})) & set(raw), items


def test_kept_overrides_are_scalars_and_errors_are_raised_every_time():
    _kept_overrides.clear()
    assert _parse_override("solve.dt=0.01", "a.toml") is _parse_override("solve.dt=0.01", "b.toml")
    listed = _parse_override("initial.angle=[0.1, 0.2]", "a.toml")
    assert listed is not _parse_override("initial.angle=[0.1, 0.2]", "a.toml")  # a list: parsed anew
    assert "initial.angle=[0.1, 0.2]" not in _kept_overrides
    for _ in range(2):
        with pytest.raises(ConfigError, match="expected KEY=VALUE"):
            _parse_override("solve.dt", "a.toml")
    template = parse_config_template(CHAIN, "chain.toml")
    for _ in range(2):  # a list override changed by a later one: each load its own list
        changed = template.load(("initial.angle=[0.1, 0.2, 0.3]", "initial.angle.1=0.5"))
        assert changed.config.initial.angle == [0.1, 0.5, 0.3]
        assert template.load(("initial.angle=[0.1, 0.2, 0.3]",)).config.initial.angle == [0.1, 0.2, 0.3]


def test_the_schema_constants_are_configs():
    from fpend.config.root import Config
    from fpend.config.tablewise import _FIELDS, _REQUIRED

    assert _REQUIRED == {name for name, f in Config.model_fields.items() if f.is_required()}
    assert _FIELDS == set(Config.model_fields)
