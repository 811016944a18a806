"""The in-memory single-run output (fpend.hdf5.MemoryOutput, what a sweep point writes into): it
holds exactly what the file would hold, read back by the same rules (fpend.hdf5.read_snapshot):
the same groups in the same order, the same datasets with their dims, dtypes, shapes and bits,
and the same attributes with their types, values and order; and it never touches the disk.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from fpend import api
from fpend.hdf5 import MemoryOutput, Snapshot, read_snapshot

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "configs"

# attributes that depend on the clock, not on the run
_CLOCK = {"created", "solve_seconds"}

SPHERICAL = """\
[system]
pendula = 2
motion = "spherical"
pivot_spacing = 1.0
gravity_model = "exact"
[[element]]
kind = "spring"
arm = 0.5
stiffness = 2.0
[[element]]
kind = "damper"
arm = 0.5
coefficient = 0.1
[initial]
angle = [0.2, -0.1]
[solve]
backend = "timestep"
t_end = 0.5
dt = 0.01
output_dt = 0.05
"""

# (config file or text, overrides, API function)
CASES = {
    "three_pendula simulate": ("three_pendula.toml", ["solve.t_end=2"], "simulate"),
    "three_pendula modes": ("three_pendula.toml", [], "modes"),
    "creep timestep, energy and elements": ("creep_double_pendulum.toml",
                                            ["solve.t_end=1", "solve.backend=timestep", "output.energy=true",
                                             "output.elements=true"], "simulate"),
    "creep modes (relaxation roots)": ("creep_double_pendulum.toml", [], "modes"),
    "nodes": ("network_fig2_nodes.toml", ["solve.t_end=1"], "simulate"),
    "nodes with elements": ("network_fig2_nodes.toml", ["solve.t_end=1", "output.elements=true"], "simulate"),
    "hereditary": ("hereditary_chain.toml", ["solve.t_end=1"], "simulate"),
    "nonlinear": ("nonlinear_chain.toml", ["solve.t_end=1"], "simulate"),
    "series (streamed groups)": ("surface_ratio_1.toml", ["solve.backend=series", "solve.t_end=2"], "simulate"),
    "surface": ("surface_ratio_1.toml", ["solve.t_end=2", "surface.alpha_count=3"], "surface"),
    "floquet stability": ("thermo_principal_tongue.toml", [], "stability"),
    "ensemble": ("thermo_random_white.toml", ["solve.t_end=1", "ensemble.paths=4"], "simulate"),
    "ensemble stability": ("thermo_random_white.toml", ["solve.t_end=1", "ensemble.paths=4"], "stability"),
    "spherical": (SPHERICAL, [], "simulate"),
}


def _run(config: str, overrides: list[str]) -> api.Run:
    if "\n" in config:
        return api.load(config, overrides)
    return api.load(CONFIGS / config, overrides)


def _assert_same_value(where: str, mine, theirs) -> None:
    assert type(mine) is type(theirs), f"{where}: {type(mine).__name__} in memory, {type(theirs).__name__} in the file"
    if isinstance(theirs, np.ndarray):
        assert mine.dtype == theirs.dtype, f"{where}: dtype {mine.dtype} in memory, {theirs.dtype} in the file"
        assert mine.shape == theirs.shape, f"{where}: shape {mine.shape} in memory, {theirs.shape} in the file"
        if theirs.dtype.kind in "iufb":
            assert mine.tobytes() == theirs.tobytes(), f"{where}: other bits"
        else:
            assert mine.tolist() == theirs.tolist(), f"{where}: other values"
    elif isinstance(theirs, float):
        assert np.float64(mine).tobytes() == np.float64(theirs).tobytes(), f"{where}: {mine!r} != {theirs!r}"
    else:
        assert mine == theirs, f"{where}: {mine!r} != {theirs!r}"


def _assert_same_attrs(where: str, mine: dict, theirs: dict) -> None:
    assert list(mine) == list(theirs), f"{where}: attributes {list(mine)} in memory, {list(theirs)} in the file"
    for key, value in theirs.items():
        if key not in _CLOCK:
            _assert_same_value(f"{where} attr {key}", mine[key], value)


def assert_same_snapshot(mine: Snapshot, theirs: Snapshot) -> None:
    _assert_same_attrs("/", mine.attrs, theirs.attrs)
    assert list(mine.groups) == list(theirs.groups)
    for name, group in theirs.groups.items():
        other = mine.groups[name]
        _assert_same_attrs(f"/{name}", other.attrs, group.attrs)
        for kind in ("coords", "variables"):
            assert list(getattr(other, kind)) == list(getattr(group, kind)), f"/{name} {kind}"
            for key, var in getattr(group, kind).items():
                got = getattr(other, kind)[key]
                assert got.dims == var.dims, f"/{name}/{key}: dims"
                _assert_same_value(f"/{name}/{key}", got.values, var.values)
                _assert_same_attrs(f"/{name}/{key}", got.attrs, var.attrs)


@pytest.mark.parametrize("case", list(CASES))
def test_memory_output_holds_what_the_file_holds(case, tmp_path):
    config, overrides, function = CASES[case]
    run = _run(config, overrides)
    getattr(api, function)(run, tmp_path / "out.h5")
    from_file = read_snapshot(tmp_path / "out.h5")
    sink = MemoryOutput()
    summary = getattr(api, function)(_run(config, overrides), sink)
    assert summary.output == "<memory>"
    assert_same_snapshot(sink.snapshot(), from_file)
    assert sorted(os.listdir(tmp_path)) == ["out.h5"]


def test_memory_output_writes_nothing_and_keeps_nothing_of_a_failed_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run = api.load(CONFIGS / "three_pendula.toml", ["solve.t_end=1"])
    sink = MemoryOutput()
    api.simulate(run, sink)
    assert os.listdir(tmp_path) == []
    with pytest.raises(RuntimeError):  # one instance, one run
        api.simulate(run, sink)
    failing = MemoryOutput()
    with pytest.raises(ZeroDivisionError), failing:
        failing.set_attrs(backend="x")
        raise ZeroDivisionError
    with pytest.raises(RuntimeError):
        failing.snapshot()


def test_memory_tree_reads_back_as_h5py_does(tmp_path):
    """Edge cases of what h5py gives back, outside what today's writers store: 0-d numbers and
    strings, string attributes and arrays, a replaced attribute (it becomes the newest), a
    resized dataset (new rows are 0), attribute order by name on datasets."""
    import h5py

    def fill(root):
        root.attrs["b"] = 1
        root.attrs["a"] = np.float32(2.5)
        root.attrs["text"] = "x"
        root.attrs["raw"] = b"y"
        root.attrs["names"] = np.array(["p", "q"], dtype=h5py.string_dtype())
        root.attrs["ints"] = np.array([1, 0], dtype=np.int8)
        root.attrs["zero_d"] = np.array(2.0)
        root.attrs["b"] = 3
        group = root.create_group("g", track_order=True)
        group.attrs["z"] = 1
        group.attrs["y"] = 2
        scale = group.create_dataset("t", shape=(0,), maxshape=(None,), chunks=(4,), dtype="f8")
        scale.make_scale("t")
        scale.resize((3,))
        scale[:] = [1.0, 2.0, 3.0]
        scale.resize((1,))
        scale.resize((5,))
        data = group.create_dataset("v", data=np.arange(5, dtype=np.int16))
        data.dims[0].attach_scale(scale)
        data.attrs["units"] = "1"
        data.attrs["long_name"] = "v"
        data.attrs["CLASS"] = b"x"  # a dimension-scale attribute: left out by the snapshot
        group.create_dataset("s0", data=np.array("abc", dtype=h5py.string_dtype()))
        group.create_dataset("f0", data=np.float64(4.0))
        group.create_dataset("empty", data=np.array([], dtype=h5py.string_dtype()))
        group.create_dataset("words", data=np.array([["ab", "c"], ["", "d"]], dtype=h5py.string_dtype()))
        plain = root.create_group("a")
        plain.create_dataset("y", data=[1.0])
        plain.create_dataset("x", data=[2])

    from fpend.hdf5 import snapshot_of
    from fpend.hdf5.memory import MemoryGroup

    with h5py.File(tmp_path / "t.h5", "w", track_order=True) as f:
        fill(f)
    tree = MemoryGroup("/", track_order=True)
    fill(tree)
    assert_same_snapshot(snapshot_of(tree), read_snapshot(tmp_path / "t.h5"))


def test_point_block_writes_what_h5py_writes(tmp_path):
    """A sweep file's raw point write (hdf5.sweep_file._PointBlock) stores what h5py's own
    ``dataset[index] = value`` stores: numbers cast to the dataset's dtype, text cut at a
    character boundary to the fixed length, the block of one point and nothing else."""
    import h5py

    from fpend.hdf5.sweep_file import _fixed_text, _PointBlock, _text_dtype

    cases = [  # (dtype, dataset shape, swept axes, one point's value)
        ("f8", (3, 2, 4), 1, np.arange(8, dtype=np.int64).reshape(2, 4)),  # ints into doubles
        ("f8", (3, 2, 4), 2, np.array([0.5, -1.0, 2.0, 3.0])),
        ("i8", (3, 2), 2, np.float64(7.0)),  # a float scalar into an int64 per-point dataset
        ("i2", (6,), 1, 5),
        ("text", (2, 2, 2), 1, np.array([["é" * 40, "b"], ["", "ü" * 3]])),  # cut inside a 2-byte character
        ("text", (4,), 1, "x" * 100),
    ]
    with h5py.File(tmp_path / "p.h5", "w") as f:
        for k, (kind, shape, swept, value) in enumerate(cases):
            dtype = _text_dtype(64) if kind == "text" else np.dtype(kind)
            fill = b"" if kind == "text" else 0
            mine = f.create_dataset(f"mine{k}", shape=shape, dtype=dtype, fillvalue=fill)
            theirs = f.create_dataset(f"theirs{k}", shape=shape, dtype=dtype, fillvalue=fill)
            index = tuple(1 for _ in range(swept))
            _PointBlock(mine, swept).write(index, value)
            if kind == "text":
                expected = (_fixed_text(value, 64) if np.ndim(value) == 0 else
                            np.array([_fixed_text(v, 64) for v in np.ravel(value)], dtype=dtype).reshape(np.shape(value)))
            else:
                expected = value
            theirs[index] = expected
            assert mine[()].tobytes() == theirs[()].tobytes(), kind
            assert np.any(mine[()] != np.zeros((), dtype=dtype) if kind != "text" else mine[()] != b"")
