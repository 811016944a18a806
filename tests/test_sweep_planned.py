"""A successful outcome sent as its layout and its values (fpend/sweep/planned.py) and written by
the plan of its layout (fpend/hdf5/point_plan.py): its body decodes to what the pickled outcome
decodes to; the plan route writes the bits that decoding writes (simulate with time series,
failing points, warnings, --reduce, modes, stability, 1 and 2 workers); its journal records
decode on their own; and no change of structure (a dtype, a shape, a name, an attribute, a
coord, a text, a field) keeps the layout's bytes, so none can take another layout's plan."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import h5py
import numpy as np
import pytest
from test_sweep import CHAIN, DIVERGENT, datasets_and_attrs
from test_sweep_worker_output import CREEP

from fpend.hdf5 import SweepFile
from fpend.hdf5.snapshot import GroupSnapshot, Snapshot, Variable
from fpend.hdf5.system_group import KeptGroup
from fpend.sweep import planned, spec, transfer
from fpend.sweep.journal import Journal
from fpend.sweep.runner import SweepRequest, run_sweep
from fpend.sweep.stages import run_points
from fpend.sweep.worker import PointOutcome, PointTask

REPO = Path(__file__).resolve().parents[1]
WALL_TIMES = ("solve_seconds",)


def _body(pieces: list) -> bytes:
    return b"".join(bytes(memoryview(p).cast("B")) for p in pieces)


def _same(a, b, where: str = "") -> None:
    """``a`` and ``b`` hold the same things: types, dict orders, array dtypes, shapes and bytes."""
    assert type(a) is type(b) or isinstance(a, GroupSnapshot) and isinstance(b, GroupSnapshot), (where, type(a), type(b))
    if isinstance(a, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape) and a.tobytes() == b.tobytes(), where
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for key in a:
            _same(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{k}]")
    elif isinstance(a, PointOutcome):
        for field in dataclasses.fields(PointOutcome):
            _same(getattr(a, field.name), getattr(b, field.name), f"{where}.{field.name}")
    elif isinstance(a, Snapshot):
        _same(a.attrs, b.attrs, f"{where}@")
        _same(a.groups, b.groups, where)
    elif isinstance(a, GroupSnapshot):
        for part in ("coords", "variables", "attrs"):
            _same(getattr(a, part), getattr(b, part), f"{where}.{part}")
    elif isinstance(a, Variable):
        _same((a.dims, a.values, a.attrs), (b.dims, b.values, b.attrs), where)
    else:
        assert a == b or (np.isnan(a) and np.isnan(b)), (where, a, b)


def _outcomes(text: str, command: str, overrides: list[tuple[str, ...]], reduce: bool = False) -> list[PointOutcome]:
    tasks = tuple(PointTask(p, text, "c.toml", o, command, reduce) for p, o in enumerate(overrides))
    return [outcome for outcome, _ in run_points(tasks, pack=False)]


def _config(name: str) -> str:
    return (REPO / "configs" / name).read_text()


CASES = {
    "creep chain": (CREEP, "simulate", "element.0.stiffness", (1.0, 2.0, 3.0, 4.0), False),
    "reduce": (CREEP, "simulate", "element.0.stiffness", (1.0, 2.0, 3.0, 4.0), True),
    "failures": (DIVERGENT, "simulate", "element.0.cubic", (0.0, -1.0, 0.5, 0.2, 0.1), False),
    "hereditary": (_config("hereditary_chain.toml").replace("t_end = 50.0", "t_end = 2.0"), "simulate",
                   "element.0.stiffness", (1.0, 1.5, 2.0, 2.5), False),
    "modes": (_config("three_pendula.toml"), "modes", "element.0.stiffness", (0.5, 1.0, 1.5, 2.0), False),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_planned_body_decodes_to_what_the_pickled_outcome_decodes_to(case):
    text, command, key, values, reduce = CASES[case]
    outcomes = _outcomes(text, command, [(f"{key}={v}",) for v in values], reduce)
    metas = []
    for outcome in outcomes:
        pickled = transfer.decode(_body(transfer.encode(outcome)[0]))
        body = _body(planned.encode_outcome(outcome)[0])
        _same(transfer.decode(body), pickled)
        meta = bytes(transfer.body_layout(body)[0])
        assert (b"outcome_of" in meta[:96]) == (outcome.status == 0)  # a failure: pickled as ever
        if outcome.status == 0 and not outcome.first_in_worker:
            metas.append(meta)
    # a point's values changed, its structure not: the same layout's bytes at every point after
    # the first success (whose /system is written whole: the next ones' is kept, KeptGroup)
    assert len(metas) >= 3 and all(m == metas[1] for m in metas[1:]), case


def _planned_body(outcome: PointOutcome) -> bytes:
    return _body(planned.encode_outcome(outcome)[0])


def _changed(outcome: PointOutcome, change) -> PointOutcome:
    """A copy of ``outcome`` (its kept /system a KeptGroup still) changed by ``change``."""
    memo = {id(g): KeptGroup(g._layout, g._data, dict(g.attrs)) for g in outcome.snapshot.groups.values()
            if type(g) is KeptGroup and g._plain is None}
    other = copy.deepcopy(outcome, memo)
    change(other)
    return other


def _set_group(outcome: PointOutcome, name: str, group: GroupSnapshot) -> None:
    outcome.snapshot.groups[name] = group


def _kept_with_text(group: KeptGroup, text: str) -> KeptGroup:
    """``group`` with its first element kind spelt ``text`` (the same length): only bytes of its buffer changed."""
    data = bytearray(group._data)
    for coord, name, _, _, dtype, shape, offset, _ in group._layout.arrays:
        if name == "kind":
            data[offset : offset + dtype.itemsize] = np.array([text], dtype=dtype).tobytes()
    return KeptGroup(group._layout, bytes(data), dict(group.attrs))


def _variable(outcome: PointOutcome, group: str, name: str) -> Variable:
    return outcome.snapshot.groups[group].variables[name]


def _rename(mapping: dict, old: str, new: str) -> None:
    items = list(mapping.items())
    mapping.clear()
    mapping.update((new if k == old else k, v) for k, v in items)


STRUCTURE = {
    "a dtype": lambda o: setattr(_variable(o, "trajectory", "angle"), "values",
                                 _variable(o, "trajectory", "angle").values.astype(np.float32)),
    "a shape": lambda o: setattr(_variable(o, "trajectory", "angle"), "values",
                                 _variable(o, "trajectory", "angle").values[:-1].copy()),
    "a dataset's name": lambda o: _rename(o.snapshot.groups["trajectory"].variables, "angle", "angles"),
    "a group's name": lambda o: _rename(o.snapshot.groups, "trajectory", "trajectories"),
    "a dataset's dims": lambda o: setattr(_variable(o, "trajectory", "angle"), "dims", ("time", "pendula")),
    "a dataset's attribute": lambda o: _variable(o, "trajectory", "angle").attrs.update(units="deg"),
    "a dataset's numeric attribute": lambda o: _variable(o, "trajectory", "angle").attrs.update(scale=2.0),
    "a coord's value": lambda o: setattr(o.snapshot.groups["trajectory"].coords["time"], "values",
                                         o.snapshot.groups["trajectory"].coords["time"].values + 1e-9),
    "a group's text attribute": lambda o: o.snapshot.groups["system"].attrs.update(ends="free"),
    "a number's type": lambda o: o.snapshot.attrs.update(steps=float(o.snapshot.attrs["steps"])),
    "a root text's length": lambda o: o.snapshot.attrs.update(warnings="inaccurate"),
    "a new root attribute": lambda o: o.snapshot.attrs.update(extra=1),
    "a root text that is not UTF-8": lambda o: o.snapshot.attrs.update(backend="time\udcffstep"),
    "an array attribute": lambda o: o.snapshot.groups["trajectory"].attrs.update(levels=np.arange(3.0)),
    "the number of warnings": lambda o: setattr(o, "warnings", ("inaccurate",)),
    "the first point of a worker": lambda o: setattr(o, "first_in_worker", True),
    "a kept /system text": lambda o: _set_group(o, "system", _kept_with_text(o.snapshot.groups["system"], "crept")),
    "a kept /system as a plain group": lambda o: _set_group(
        o, "system", GroupSnapshot(dict(o.snapshot.groups["system"].coords),
                                   dict(o.snapshot.groups["system"].variables), dict(o.snapshot.groups["system"].attrs))),
}

VALUES = {
    "a time series' values": lambda o: _variable(o, "trajectory", "angle").values.__iadd__(1.0),
    "a /system number": lambda o: _set_group(o, "system", o.snapshot.groups["system"]),  # (another point's below)
    "a root number": lambda o: o.snapshot.attrs.update(solve_seconds=1.5, steps=7),
    "a root text of the same length": lambda o: o.snapshot.attrs.update(backend="timesteq"),
    "the point and its timers": lambda o: (setattr(o, "point", 5), setattr(o, "seconds", 9.0)),
}


@pytest.fixture(scope="module")
def creep_outcomes() -> list[PointOutcome]:
    outcomes = _outcomes(CREEP, "simulate", [(f"element.0.stiffness={v}",) for v in (1.0, 2.0, 3.0)])
    assert isinstance(outcomes[1].snapshot.groups["system"], KeptGroup)
    for outcome in outcomes:  # arrays of their own, which the changes may replace or write
        for group in outcome.snapshot.groups.values():
            if not isinstance(group, KeptGroup):
                for var in group.variables.values():
                    var.values = var.values.copy()
    return outcomes


@pytest.fixture
def sweep_file(tmp_path, creep_outcomes) -> SweepFile:
    dim = spec.values_dim("element.0.stiffness=1.0,2.0,3.0,4.0")
    f = SweepFile.create(tmp_path / "s.h5", CREEP, [(dim.key, dim.coordinate(), dim.units)], {})
    f.create_layout(creep_outcomes[0].snapshot, 0)
    yield f
    f.close()


def _plans_of(sweep_file: SweepFile, body: bytes) -> planned.Plans:
    plans = planned.Plans(sweep_file)
    meta, spans, _ = transfer.body_layout(body)
    plans.learn(meta, spans)
    assert plans.match(meta, spans) is None  # seen once: no plan yet
    plans.learn(meta, spans)
    assert plans.match(meta, spans) is not None
    return plans


def _matches(plans: planned.Plans, body: bytes) -> bool:
    meta, spans, _ = transfer.body_layout(body)
    return plans.match(meta, spans) is not None


@pytest.mark.parametrize("change", sorted(STRUCTURE))
def test_no_change_of_structure_takes_the_plan_of_another_layout(change, creep_outcomes, sweep_file):
    outcome = creep_outcomes[1]
    plans = _plans_of(sweep_file, _planned_body(outcome))
    other = _changed(outcome, STRUCTURE[change])
    body = _planned_body(other)
    assert not _matches(plans, body), change
    _same(transfer.decode(body), transfer.decode(_body(transfer.encode(other)[0])))  # decoded as ever


@pytest.mark.parametrize("change", sorted(VALUES))
def test_a_change_of_values_keeps_the_layout(change, creep_outcomes, sweep_file):
    outcome = creep_outcomes[1]
    plans = _plans_of(sweep_file, _planned_body(outcome))
    assert _matches(plans, _planned_body(_changed(outcome, VALUES[change])))
    assert _matches(plans, _planned_body(creep_outcomes[2]))  # the next point: other numbers in /system


def test_a_warning_is_a_text_of_its_length(creep_outcomes, sweep_file):
    def warned(text: str) -> PointOutcome:
        return _changed(creep_outcomes[1], lambda o: (setattr(o, "warnings", (text,)), o.snapshot.attrs.update(warnings=text)))

    plans = _plans_of(sweep_file, _planned_body(warned("error 0.0058 rad")))
    assert _matches(plans, _planned_body(warned("error 0.0063 rad")))
    assert not _matches(plans, _planned_body(warned("error 0.00631 rad")))
    body = _planned_body(warned("error 0.0063 rad"))
    meta, spans, _ = transfer.body_layout(body)
    pos, length, _ = spans[0]
    outcome = plans.match(meta, spans).outcome(memoryview(body)[pos : pos + length])  # read by the plan
    assert outcome.warnings == ("error 0.0063 rad",) and outcome.point == 1 and outcome.snapshot is None


def test_a_layout_that_does_not_fit_the_file_gets_no_plan(creep_outcomes, sweep_file):
    shorter = _outcomes(CREEP.replace("t_end = 4.0", "t_end = 3.0"), "simulate",
                        [(f"element.0.stiffness={v}",) for v in (1.0, 2.0)])[1]
    assert sweep_file.mismatch(shorter.snapshot) is not None  # another time grid
    plans = planned.Plans(sweep_file)
    body = _planned_body(shorter)
    meta, spans, _ = transfer.body_layout(body)
    plans.learn(meta, spans)
    plans.learn(meta, spans)
    assert not _matches(plans, body)  # decoded at every point, and refused there as ever


def _file(tmp_path: Path, name: str, text: str, dims: list, monkeypatch=None, planned_route: bool = True, **request):
    """A sweep's file and its summary, by the plan route or (``planned_route`` False) decoded at every point."""
    config = tmp_path / f"{name}.toml"
    config.write_text(text)
    output = tmp_path / f"{name}-{int(planned_route)}.h5"
    if planned_route:
        summary = run_sweep(SweepRequest(config, dims, output=output, **request))
    else:
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(planned.Plans, "match", lambda self, meta, spans: None)
            summary = run_sweep(SweepRequest(config, dims, output=output, **request))
        assert summary.timing["planned_points"] == 0
    return output, summary


SWEEPS = {
    "creep, 1 worker": (CREEP, "element.0.stiffness=1.0,2.0,3.0,4.0,5.0,6.0,7.0,8.0", {"workers": 1}),
    "creep, 2 workers": (CREEP, "element.0.stiffness=1.0,2.0,3.0,4.0,5.0,6.0,7.0,8.0", {"workers": 2}),
    "creep, reduce": (CREEP, "element.0.stiffness=1.0,2.0,3.0,4.0,5.0,6.0", {"workers": 1, "reduce": True}),
    "failures": (DIVERGENT, "element.0.cubic=0.0,-1.0,0.5,0.2,-1.5,0.1,0.3", {"workers": 1}),
    "warnings": (CHAIN.replace("dt = 0.01", "dt = 0.2").replace("output_dt = 0.05", "output_dt = 0.2"),
                 "element.0.stiffness=1.0,2.0,3.0,4.0,5.0", {"workers": 1}),
    "modes": (_config("three_pendula.toml"), "element.0.stiffness=0.5,0.75,1.0,1.25,1.5,1.75", {"workers": 1,
                                                                                                "command": "modes"}),
    "stability": (_config("thermo_stability_chart.toml"), "element.0.stiffness=0.3,0.4,0.5,0.6,0.7,0.8",
                  {"workers": 1, "command": "stability"}),
}


@pytest.mark.parametrize("case", sorted(SWEEPS))
def test_the_plan_route_writes_the_bits_of_decoding(tmp_path, case):
    text, values, request = SWEEPS[case]
    dims = [spec.values_dim(values)]
    mine, summary = _file(tmp_path, "s", text, dims, **request)
    theirs, decoded = _file(tmp_path, "s", text, dims, planned_route=False, **request)
    assert summary.timing["planned_points"] >= 2, case
    assert summary.failures == decoded.failures
    assert datasets_and_attrs(mine, WALL_TIMES) == datasets_and_attrs(theirs, WALL_TIMES)


def test_the_records_of_planned_points_decode_on_their_own(tmp_path, monkeypatch):
    kept = []
    monkeypatch.setattr(Journal, "remove", lambda self: (self.close(), kept.append(self.path)))
    dims = [spec.values_dim("element.0.stiffness=1.0,2.0,3.0,4.0,5.0,6.0")]
    output, summary = _file(tmp_path, "s", CREEP, dims, workers=1)
    assert summary.timing["planned_points"] >= 3
    records = list(Journal(kept[0], "").records()) or None
    assert records is None  # (another sweep's key: nothing read)
    key = h5py.File(output, "r").attrs["sweep_fingerprint"]
    records = list(Journal(kept[0], str(key)).records())
    assert sorted(r.point for r in records) == list(range(6))
    with h5py.File(output, "r") as f:
        for record in records:
            system = record.snapshot.groups["system"]
            assert system.variables["stiffness"].values[0] == 1.0 + record.point
            assert np.array_equal(system.variables["mass"].values, f["system/mass"][record.point])
            if record.in_file:  # its time series in the file, zeros in the record
                assert not _variable(record, "trajectory", "angle").values.any()
