"""``/system`` of an in-memory output made from the layout of the point before
(fpend/hdf5/system_group.py) is what the short and the general route give, in every field
(values, dtypes, shapes, read-only flags, attributes, order), for configs of every kind, one
after another (each layout kept, then used or set aside), and a table that does not fit the
kept layout is written as ever."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_sweep_worker_output import CREEP

from fpend import api
from fpend.hdf5 import MemoryOutput
from fpend.hdf5 import system_group as kept
from fpend.hdf5 import whole_group as route
from fpend.provenance import system_table

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _system(run, monkeypatch=None, general: bool = False):
    out = MemoryOutput(False, False).provenance(None, None, system_table(run.config))
    if general:  # neither the kept layout nor the short route
        monkeypatch.setattr(kept, "kept_system", lambda table: None)
        monkeypatch.setattr(route, "whole_group", lambda *a: None)
    with out:
        pass
    if general:
        monkeypatch.undo()
    return out.snapshot().groups["system"]


def _same_group(mine, theirs) -> None:
    assert mine.attrs == theirs.attrs
    for kind in ("coords", "variables"):
        assert list(getattr(mine, kind)) == list(getattr(theirs, kind)), kind
        for name, var in getattr(theirs, kind).items():
            got = getattr(mine, kind)[name]
            assert got.dims == var.dims and got.attrs == var.attrs, name
            assert type(got.values) is type(var.values), name
            assert got.values.dtype == var.values.dtype and got.values.shape == var.values.shape, name
            assert got.values.flags.writeable == var.values.flags.writeable, name
            assert got.values.tobytes() == var.values.tobytes(), name


RUNS = [
    (CREEP, ()),
    (CREEP, ("element.0.stiffness=2.5",)),  # a number changed: the kept layout
    (CREEP, ("element.1.alpha=0.3", "initial.angle=[0.2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]")),
    (CREEP, ("system.pendula=5", "initial.angle=[0.1, 0, 0, 0, -0.1]")),  # fewer pendula: another layout
    (CREEP, ("element.1.derivative=riemann-liouville",)),  # a text label changed
    (CONFIGS / "hereditary_chain.toml", ()),  # Prony terms
    (CONFIGS / "network_fig2_nodes.toml", ()),  # massless nodes: links to nodes
    (CONFIGS / "thermo_main_resonance.toml", ()),
    (CONFIGS / "three_pendula.toml", ()),
    (CONFIGS / "three_pendula.toml", ("system.gravity=3.0",)),
]


def test_the_kept_layout_gives_the_groups_of_the_general_and_the_short_route(monkeypatch):
    kept.forget_system()
    used = 0
    for config, overrides in RUNS:
        run = api.load(config if isinstance(config, str) else str(config), list(overrides))
        table = system_table(run.config)
        fits = kept.kept_system(table) is not None
        used += fits
        mine = _system(run)
        general = _system(run, monkeypatch, general=True)
        kept.forget_system()
        short = _system(run)  # (no layout kept: the short route)
        _same_group(mine, general)
        _same_group(mine, short)
        _same_group(_system(run), general)  # (now from the layout the short route kept)
    assert used >= 3  # the runs that only change numbers took the kept layout


def test_a_table_that_does_not_fit_the_kept_layout_is_written_as_ever():
    kept.forget_system()
    run = api.load(CREEP)
    table = system_table(run.config)
    _system(run)
    assert kept.kept_system(table) is not None
    for changed in (
        lambda t: t.element_kind.__setitem__(0, "damper"),  # text
        lambda t: t.element_parameters.__setitem__("stiffness", (t.element_parameters["stiffness"][0], "N")),  # units
        lambda t: setattr(t, "mass", t.mass.astype(np.float32)),  # dtype
        lambda t: setattr(t, "link_element", t.link_element[:-1]),  # shape
        lambda t: setattr(t, "ends", "free"),  # a group attribute
    ):
        other = system_table(run.config)
        changed(other)
        assert kept.kept_system(other) is None


@pytest.mark.parametrize("overrides", [(), ("element.0.stiffness=3.0",)])
def test_a_sweep_points_system_is_the_same_after_another_points(overrides):
    """The kept layout holds copies: a snapshot taken from it and changed does not change it."""
    kept.forget_system()
    run = api.load(CREEP, list(overrides))
    first = _system(run)
    first.variables["mass"].attrs["units"] = "changed"
    first.coords["pendulum"].attrs["units"] = "changed"
    again = _system(run)
    assert again.variables["mass"].attrs["units"] == "kg" and again.coords["pendulum"].attrs["units"] == "1"


def test_a_kept_group_travels_as_the_group_of_the_short_route(monkeypatch):
    """Pickled as its layout and one buffer (transfer.encode: out of band; copy and plain
    pickle: in band), it reads back as the plain group of the short route, its arrays views
    into the body; once its variables are made (and changed), it travels as they are."""
    import copy
    import pickle

    from fpend.hdf5.snapshot import GroupSnapshot
    from fpend.sweep import transfer

    kept.forget_system()
    for config, overrides in RUNS:
        run = api.load(config if isinstance(config, str) else str(config), list(overrides))
        _system(run)  # (keeps the layout)
        group = _system(run)
        assert isinstance(group, kept.KeptGroup)
        general = _system(run, monkeypatch, general=True)
        pieces, length = transfer.encode(group)
        body = b"".join(bytes(p) for p in pieces)
        assert len(body) == length
        read = transfer.decode(body)
        assert type(read) is GroupSnapshot
        for name, var in {**read.coords, **read.variables}.items():
            assert var.values.base is not None, name  # a view into the body, as every decoded array
        for other in (read, pickle.loads(pickle.dumps(group)), copy.deepcopy(group), group):
            theirs = {k: (v.dims, v.attrs, v.values.dtype, v.values.shape, v.values.tobytes())
                      for k, v in {**general.coords, **general.variables}.items()}
            mine = {k: (v.dims, v.attrs, v.values.dtype, v.values.shape, v.values.tobytes())
                    for k, v in {**other.coords, **other.variables}.items()}
            assert list(mine) == list(theirs) and mine == theirs
            assert other.attrs == general.attrs
        group.variables["mass"].attrs["units"] = "changed"  # made: it travels as it is now
        again = transfer.decode(b"".join(bytes(p) for p in transfer.encode(group)[0]))
        assert again.variables["mass"].attrs["units"] == "changed"
