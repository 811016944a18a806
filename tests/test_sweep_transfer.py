"""How a sweep point's outcome travels (fpend/sweep/transfer.py) and how its config is parsed
once per worker (fpend.config.loading.ConfigTemplate): the same objects, the same bits, the same
errors as the plain routes."""

from __future__ import annotations

import pickle
import struct
import zlib
from pathlib import Path

import h5py
import numpy as np
import pytest
from test_sweep import CHAIN, assert_same_bits, datasets

from fpend.config import parse_config_text
from fpend.config.loading import parse_config_template
from fpend.errors import ConfigError
from fpend.sweep import spec, transfer
from fpend.sweep.journal import Journal
from fpend.sweep.worker import PointOutcome, PointTask, run_point

# a point of some 100 KB of output (2001 rows): large enough for the shared slots
LONG_CHAIN = CHAIN.replace("t_end = 0.25", "t_end = 2.0").replace("dt = 0.01", "dt = 1e-3").replace(
    "output_dt = 0.05", "output_dt = 1e-3")


def _arrays() -> dict[str, object]:
    rng = np.random.default_rng(3)
    matrix = rng.standard_normal((7, 5))
    return {
        "float": matrix,
        "fortran": np.asfortranarray(matrix),
        "strided": matrix[:, ::2],  # not contiguous: pickled in band
        "int": np.arange(11, dtype=np.int64),
        "int16": np.array([-1, 0, 3], dtype=np.int16),
        "bool": np.array([True, False, True]),
        "odd bytes": np.arange(3, dtype=np.int8),  # 3 bytes: the next buffer must still be aligned
        "after odd": np.linspace(0.0, 1.0, 9),
        "scalar": np.float64(2.5),
        "zero-d": np.array(4.0),
        "empty": np.zeros((0, 3)),
        "text": np.array([b"spring", b"creep"], dtype=object),
        "plain": {"title": "x", "numbers": [1, 2.5], "none": None},
    }


def test_encode_decode_gives_back_the_same_values_dtypes_and_aligned_views():
    data = _arrays()
    pieces, length = transfer.encode(data)
    body = b"".join(pieces)
    assert len(body) == length and length % 8 == 0
    back = transfer.decode(body)
    assert back.keys() == data.keys()
    for name, value in data.items():
        if isinstance(value, np.ndarray):
            assert back[name].dtype == value.dtype and back[name].shape == value.shape, name
            assert np.array_equal(back[name], value), name
            if back[name].dtype != object:
                assert back[name].ctypes.data % 8 == 0, name
        else:
            assert back[name] == value, name
    # the large contiguous arrays are views into the body, not copies
    assert np.shares_memory(back["float"], np.frombuffer(body, dtype=np.uint8))


def test_a_point_outcome_round_trips_through_a_memoryview_body():
    outcome = run_point(PointTask(0, CHAIN, "chain.toml", ("element.0.stiffness=3.0",), "simulate"))
    assert outcome.status == 0, outcome.message
    pieces, length = transfer.encode(outcome)
    body = bytearray(length)
    memoryview(body)[:] = b"".join(pieces)
    back = transfer.decode(memoryview(body))
    assert isinstance(back, PointOutcome) and back.point == 0 and back.status == 0
    for gname, group in outcome.snapshot.groups.items():
        for vname, var in group.variables.items():
            mine = back.snapshot.groups[gname].variables[vname]
            assert mine.dims == var.dims and mine.attrs == var.attrs
            assert mine.values.dtype == var.values.dtype and mine.values.tobytes() == var.values.tobytes()
    assert back.snapshot.attrs == outcome.snapshot.attrs


def test_journal_reads_encoded_records_given_as_views_and_plain_pickles_of_earlier_versions(tmp_path):
    outcomes = [run_point(PointTask(p, CHAIN, "chain.toml", (f"element.0.stiffness={1.0 + p}",), "simulate"))
                for p in range(3)]
    journal = Journal(tmp_path / "j", "k" * 8)
    journal.open(fresh=True)
    journal.close()
    body = b"".join(transfer.encode(outcomes[0])[0])  # a record of the PNT2 kind (a CRC-32 of the whole body)
    with open(journal.path, "ab") as f:
        f.write(struct.pack("<4sQQI", b"PNT2", 0, len(body), zlib.crc32(body)) + body)
    journal.open(fresh=False)
    journal.append(outcomes[1], memoryview(b"".join(transfer.encode(outcomes[1])[0])))  # as from a slot
    journal.close()
    old = pickle.dumps(outcomes[2], protocol=pickle.HIGHEST_PROTOCOL)  # a record of the PNT1 kind
    with open(journal.path, "ab") as f:
        f.write(struct.pack("<4sQQI", b"PNT1", 2, len(old), zlib.crc32(old)) + old)
        f.write(b"PNT2\x03")  # torn
    back = list(journal.records())
    assert [o.point for o in back] == [0, 1, 2]
    for mine, theirs in zip(back, outcomes):
        angle = theirs.snapshot.groups["trajectory"].variables["angle"].values
        assert mine.snapshot.groups["trajectory"].variables["angle"].values.tobytes() == angle.tobytes()


OVERRIDES = [
    ("element.0.stiffness=3.0",),
    ("element.0.stiffness=3.0", "system.gravity=2.0"),
    ("initial.angle=[0.1, 0.2]",),
    (),
    ("element.0.stiffness=-1.0",),  # out of range
    ("element.7.stiffness=1.0",),  # past the end of the list
    ("system.pendula=3",),  # the angles no longer fit
    ("solve.dt",),  # not KEY=VALUE
    ("system.gravity=fast",),
]


def test_template_loads_are_parse_config_text_including_the_errors():
    template = parse_config_template(CHAIN, "chain.toml")
    for _ in range(2):  # a load leaves the template as it was for the next one
        for overrides in OVERRIDES:
            try:
                expected = parse_config_text(CHAIN, "chain.toml", overrides)
            except ConfigError as err:
                with pytest.raises(ConfigError) as caught:
                    template.load(overrides)
                assert str(caught.value) == str(err), overrides
                continue
            loaded = template.load(overrides)
            assert loaded.config == expected.config and loaded.text == expected.text, overrides
            assert loaded.source == expected.source


def test_template_of_bad_toml_raises_what_parse_config_text_raises():
    bad = CHAIN.replace("[solve]", "[solve")
    with pytest.raises(ConfigError) as plain:
        parse_config_text(bad, "chain.toml", ("solve.dt=0.1",))
    with pytest.raises(ConfigError) as template:
        parse_config_template(bad, "chain.toml")
    assert str(template.value) == str(plain.value)


def test_large_points_come_back_through_shared_slots_with_the_same_bits(tmp_path, monkeypatch):
    from fpend.sweep.runner import SweepRequest, run_sweep

    config = tmp_path / "long.toml"
    config.write_text(LONG_CHAIN)
    dims = [spec.grid_dim("element.0.stiffness=1:4:7")]
    shared = run_sweep(SweepRequest(config, dims, workers=2, output=tmp_path / "shared.h5"))
    assert shared.timing["shared_points"] == 7  # every point's body came in a slot
    monkeypatch.setattr(transfer, "_MIN_SLOT_BYTES", 1 << 40)  # the parent offers no slots: all inline
    inline = run_sweep(SweepRequest(config, dims, workers=1, output=tmp_path / "inline.h5"))
    assert inline.timing["shared_points"] == 0
    one = datasets(tmp_path / "shared.h5")
    assert one["trajectory/angle"].shape == (7, 2001, 2)
    assert_same_bits(one, datasets(tmp_path / "inline.h5"))
    with h5py.File(tmp_path / "shared.h5", "r") as f:
        assert (f["sweep/status"][()] == 0).all()
    assert not Path(str(tmp_path / "shared.h5") + ".journal").exists()
