"""What a sweep's worker sets up for every point besides the solve gives the numbers of its
previous forms (tests/worker_setup_oracles.py, kept copies) to the bit: the ``/system`` table
(fpend.provenance.system_table, its link arrays kept for the next point), the fixed-dt a-priori
estimate (fpend.backends.accuracy.a_priori_error) and a model's bandwidth; over the corpus of
shipped and test configs, each with overrides at each of its keys, and over points in a row
that share or change their links (what is kept must never leak from one point into the next)."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
from chain_texts import SPRING_AND_CREEP
from test_config_kept_tables import TEXTS, _overrides_of
from worker_setup_oracles import old_a_priori_error, old_system_table

from fpend import provenance
from fpend.backends import accuracy
from fpend.config import parse_config_text
from fpend.config.loading import parse_config_template
from fpend.errors import ConfigError
from fpend.model import ModelError, build_model


def _bits(value):
    """A comparable form of a table's field: arrays by dtype, shape and bytes; floats by hex."""
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, value.tobytes(), value.flags.c_contiguous, value.flags.writeable)
    if isinstance(value, float):
        return ("float", value.hex())
    if isinstance(value, dict):
        return {key: _bits(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_bits(item) for item in value]
    return value


def _table_bits(table) -> dict:
    return {field.name: _bits(getattr(table, field.name)) for field in dataclasses.fields(table)}


def _configs(text: str, limit: int | None = None):
    """The validated configs of ``text`` under its overrides (those that validate), loaded from
    one template in a row, as a sweep's worker loads its points."""
    template = parse_config_template(text, "c.toml")
    for items in _overrides_of(tomllib.loads(text))[:limit]:
        try:
            yield template.load(items).config
        except ConfigError:
            continue


@pytest.mark.parametrize("name, text", TEXTS, ids=[name for name, _ in TEXTS])
def test_the_system_table_is_the_previous_ones(name, text):
    for config in _configs(text):
        table = provenance.system_table(config)
        assert _table_bits(table) == _table_bits(old_system_table(config))
        again = provenance.system_table(config)  # from the kept link arrays: copies of their own
        assert _table_bits(again) == _table_bits(table)
        assert not np.shares_memory(again.link_ends, table.link_ends)
        assert not np.shares_memory(again.link_element, table.link_element)


CHAIN = """\
[system]
pendula = 3
""" + SPRING_AND_CREEP + """\
[solve]
t_end = 1.0
dt = 1e-3
"""


def test_kept_link_arrays_follow_the_links_of_each_point():
    base = parse_config_text(CHAIN, "c.toml").config
    links = parse_config_text(CHAIN, "c.toml", ("element.0.links=[[0, 1], [1, 2]]",)).config
    fixed = parse_config_text(CHAIN, "c.toml", ("system.ends=\"fixed\"",)).config
    more = parse_config_text(CHAIN, "c.toml", ("system.pendula=4",)).config
    for config in (base, links, base, links, links, fixed, more, base, fixed, more):
        assert _table_bits(provenance.system_table(config)) == _table_bits(old_system_table(config))
    table = provenance.system_table(base)
    table.link_ends[:] = 99  # a caller's copy: what is kept stays
    assert _table_bits(provenance.system_table(base)) == _table_bits(old_system_table(base))


@pytest.mark.parametrize("name, text", TEXTS, ids=[name for name, _ in TEXTS])
def test_the_a_priori_estimate_is_the_previous_ones(name, text):
    accuracy._last_eigenproblem[:] = [None, None]
    for config in _configs(text, 60):
        try:
            model = build_model(config)
        except ModelError:
            continue
        for dt, t_end in ((1e-3, 30.0), (0.05, 3.0)):
            expected = _bits(old_a_priori_error(model, dt, t_end))
            assert _bits(accuracy.a_priori_error(model, dt, t_end)) == expected
            assert _bits(accuracy.a_priori_error(model, dt, t_end)) == expected  # kept eigenproblem


def test_the_bandwidth_is_the_widest_pendulum_link():
    for _, text in TEXTS:
        for config in _configs(text, 30):
            try:
                model = build_model(config)
            except ModelError:
                continue
            if model.nodes:
                continue
            links = [link for group in [*model.element_sets(), model.thermo] for link in group.links]
            expected = max((abs(i - j) for i, j in links if i != 0 and j != 0), default=0)
            assert model.bandwidth() == expected
