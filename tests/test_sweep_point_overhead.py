"""The per-point overhead of a sweep cut further (README.md, "Sweeps", "Cost per point"), and what
must not change with it: every dataset of every point is the single run's, the resolved config is
kept once in the sweep file's root (not cut to 64 bytes per point), the memory datasets' new rows
read back as h5py's do, the outcome's arrays travel as their bytes, and what is now remembered
(a model's bandwidth, the kernel's loaded state) never carries over to a point it does not fit."""

from __future__ import annotations

import dataclasses
import pickle
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
from test_sweep import CHAIN

from fpend import api
from fpend.config import parse_config_text
from fpend.hdf5 import MemoryOutput, read_snapshot
from fpend.hdf5.memory import MemoryGroup
from fpend.model import build_model
from fpend.provenance import resolved_text
from fpend.sweep import transfer

REPO = Path(__file__).resolve().parents[1]
_CLOCK = {"solve_seconds"}  # root attributes that depend on the clock, not on the run


def _sweep(tmp_path: Path, *args: str) -> Path:
    (tmp_path / "chain.toml").write_text(CHAIN)
    proc = subprocess.run([sys.executable, "-m", "fpend", "sweep", "chain.toml", *args, "--workers", "1", "-o", "s.h5"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    return tmp_path / "s.h5"


def test_every_dataset_of_every_point_is_the_single_runs_over_keys_that_change_system_and_the_estimate(tmp_path):
    """Swept: a spring stiffness (a /system column, the a-priori error estimate, the step matrix)
    and the initial angles (/system rows, the estimate's amplitudes); each point against the file
    of its own single run, dataset by dataset, bit for bit."""
    stiffness, angles = [1.0, 4.0], ["[0.2,-0.1]", "[0.05,0.3]"]
    path = _sweep(tmp_path, "--values", f"element.0.stiffness={','.join(map(str, stiffness))}",
                  "--values", f"initial.angle={','.join(angles)}", "--set", "solve.t_end=0.5")
    with h5py.File(path, "r") as f:
        assert (f["sweep/status"][()] == 0).all()
        checked = 0
        for i, c in enumerate(stiffness):
            for j, angle in enumerate(angles):
                run = api.load(CHAIN, [f"element.0.stiffness={c!r}", f"initial.angle={angle}", "solve.t_end=0.5"])
                single = tmp_path / f"single{i}{j}.h5"
                api.simulate(run, single)
                theirs = read_snapshot(single)
                for gname, group in theirs.groups.items():
                    for vname, var in group.variables.items():
                        mine = f[f"{gname}/{vname}"][i, j]
                        if var.values.dtype.kind in "iuf":
                            assert mine.tobytes() == var.values.astype(mine.dtype).tobytes(), (gname, vname)
                        else:
                            assert [v.decode() for v in np.ravel(mine)] == list(np.ravel(var.values)), (gname, vname)
                        checked += 1
                    for aname, value in group.attrs.items():
                        stored = f[f"{gname}/{aname}"][i, j]
                        assert (stored.decode() if isinstance(stored, bytes) else stored) == value, (gname, aname)
                for aname, value in theirs.attrs.items():
                    if aname in ("fpend_version", "config", "config_resolved", "created") or aname in _CLOCK:
                        continue
                    stored = f[f"sweep/{aname}"][i, j]
                    assert (stored.decode() if isinstance(stored, bytes) else stored) == value, aname
        assert checked >= 4 * 15  # /system and /trajectory, every dataset
        assert f["sweep/a_priori_error"][0, 0] != f["sweep/a_priori_error"][1, 0]  # the estimate follows the point
        assert f["system/stiffness"][0, 0, 0] == 1.0 and f["system/stiffness"][1, 1, 0] == 4.0


def test_the_resolved_config_is_kept_once_in_the_root_and_no_point_computes_it(tmp_path, monkeypatch):
    path = _sweep(tmp_path, "--grid", "element.0.stiffness=1:3:3", "--set", "solve.t_end=0.5")
    with h5py.File(path, "r") as f:
        resolved = f.attrs["config_resolved"]
        assert "config_resolved" not in f["sweep"]  # (was: its first 64 bytes, per point)
    base = parse_config_text(CHAIN, "chain.toml", overrides=["solve.t_end=0.5"])
    assert resolved == resolved_text(base.config)
    again = parse_config_text(resolved).config  # loadable: the config the points start from
    assert resolved_text(again) == resolved
    assert build_model(again).momentary_stiffness_matrix(dense=True).tolist() == \
        build_model(base.config).momentary_stiffness_matrix(dense=True).tolist()
    assert tomllib.loads(resolved)["solve"]["output_dt"] == 0.05  # every default filled in
    # a sweep point's run never writes it
    import fpend.provenance

    def refuse(config):
        raise AssertionError("a sweep point computed the resolved config")

    monkeypatch.setattr(api, "resolved_text", refuse)
    point = MemoryOutput(keep_config_text=False, keep_config_resolved=False)
    api.simulate(api.load(CHAIN, ["element.0.stiffness=2.0"]), point)
    assert "config_resolved" not in point.snapshot().attrs and "config" not in point.snapshot().attrs
    full = MemoryOutput()
    monkeypatch.setattr(api, "resolved_text", fpend.provenance.resolved_text)
    api.simulate(api.load(CHAIN, ["element.0.stiffness=2.0"]), full)
    assert "config_resolved" in full.snapshot().attrs  # a single run in memory keeps it


def _ops(root) -> None:
    """Resizes and writes of a resizable dataset, whole new rows and parts of them, past the
    reserve of one chunk and after a shrink; the same on h5py and on the memory tree."""
    group = root.create_group("g", track_order=True)
    ds = group.create_dataset("x", shape=(0, 3), maxshape=(None, 3), chunks=(4, 3), dtype="f8")
    ds.resize((3, 3))
    ds[0:, :] = np.arange(9.0).reshape(3, 3)  # the new rows whole
    ds.resize((5, 3))
    ds[3:4] = 7.0  # a part of the new rows: the rest reads 0
    ds.resize((9, 3))  # past the reserve: grows, the rows so far kept
    ds[5:] = np.full((4, 3), 2.0)
    ds.resize((2, 3))
    ds.resize((6, 3))  # the rows dropped by the shrink come back as 0
    ds.resize((8, 3))
    _ = ds[0]  # a read before the new rows are written: they are 0
    ds[7] = 5.0
    t = group.create_dataset("t", shape=(0,), maxshape=(None,), chunks=(2,), dtype="i8")
    t.resize((3,))
    t[1:] = [4, 5]  # not from the first new row: the first stays 0
    t.resize((5,))
    t[3:] = [8, 9]


def test_memory_datasets_new_rows_read_back_as_h5pys(tmp_path):
    with h5py.File(tmp_path / "r.h5", "w", track_order=True) as f:
        _ops(f)
        expected = {name: f[f"g/{name}"][()] for name in ("x", "t")}
    tree = MemoryGroup("/", track_order=True)
    _ops(tree)
    tree.finish()
    for name, values in expected.items():
        mine = tree["g"][name][()]
        assert mine.dtype == values.dtype and mine.tobytes() == values.tobytes(), (name, mine, values)


def test_numeric_arrays_travel_as_their_bytes_and_the_rest_as_numpy_pickles_them():
    rng = np.random.default_rng(5)
    data = {"float": rng.standard_normal((3, 4)), "int8": np.arange(5, dtype=np.int8), "bool": np.array([True, False]),
            "complex": np.array([1 + 2j]), "zero-d": np.array(3.5), "empty": np.zeros((0, 2)),
            "fortran": np.asfortranarray(rng.standard_normal((3, 2))), "strided": np.arange(10.0)[::3],
            "text": np.array(["a", "bc"]), "big-endian": np.arange(3, dtype=">i4"), "scalar": np.float64(1.5)}
    pieces, _ = transfer.encode(data)
    body = b"".join(pieces)
    back = transfer.decode(body)
    for name, value in data.items():
        assert type(back[name]) is type(value), name
        assert back[name].dtype == value.dtype and back[name].shape == np.shape(value), name
        assert np.asarray(back[name]).tobytes() == np.asarray(value).tobytes(), name
    assert back["fortran"].flags.f_contiguous  # numpy's own pickle, as before
    for name in ("float", "int8", "big-endian"):  # the C-contiguous numbers: views into the body
        assert np.shares_memory(back[name], np.frombuffer(body, dtype=np.uint8)), name
    numeric = {name: data[name] for name in ("float", "int8", "bool", "complex", "zero-d", "empty", "big-endian")}
    meta = bytes(transfer._spans(memoryview(b"".join(transfer.encode(numeric)[0])))[0])
    assert b"_frombuffer" not in meta and b"_array" in meta  # not through numpy's reducer
    # the snapshot's dataclasses pickle as their fields, and plain pickle reads them as ever
    out = MemoryOutput()
    api.simulate(api.load(CHAIN, ["solve.t_end=0.1"]), out)
    snap = out.snapshot()
    again = pickle.loads(pickle.dumps(snap))
    assert again.attrs == snap.attrs and again.groups.keys() == snap.groups.keys()
    for gname, group in snap.groups.items():
        assert again.groups[gname].attrs == group.attrs
        for kind in ("coords", "variables"):
            for vname, var in getattr(group, kind).items():
                other = getattr(again.groups[gname], kind)[vname]
                assert other.dims == var.dims and other.attrs == var.attrs, (gname, vname)
                assert other.values.dtype == var.values.dtype and (other.values.tobytes() == var.values.tobytes()
                                                             if var.values.dtype.kind in "iuf" else
                                                             other.values.tolist() == var.values.tolist())


LINKED = CHAIN.replace("pendula = 2", "pendula = 4").replace("angle = [0.2, -0.1]", "angle = [0.2, -0.1, 0.0, 0.1]")


def test_a_models_bandwidth_is_its_own_and_a_replaced_model_finds_its_own():
    chain = build_model(parse_config_text(LINKED).config)
    wide = build_model(parse_config_text(LINKED, overrides=["element.0.links=[[1, 4], [2, 3]]"]).config)
    assert chain.bandwidth() == 1 and wide.bandwidth() == 3
    assert wide.__dict__["_derived_store"]["bandwidth"] == 3 and wide.bandwidth() == 3  # kept, and the same
    copied = dataclasses.replace(wide)  # a model made from another starts with nothing kept
    assert "bandwidth" not in copied.__dict__.get("_derived_store", {}) and copied.bandwidth() == 3


@pytest.mark.parametrize("stiffness", [0.5, 8.0])
def test_points_after_the_first_in_one_process_are_the_runs_of_a_fresh_process(tmp_path, stiffness):
    """The kernel's loaded state and the other per-process memories: a point run after others in
    one worker gives the bits a process that runs only it gives."""
    from fpend.sweep.worker import PointTask, run_point

    overrides = (f"element.0.stiffness={stiffness!r}", "solve.t_end=0.5", "system.gravity_model=\"linear\"")
    warm = [run_point(PointTask(p, CHAIN, "chain.toml", (f"element.0.stiffness={1.0 + p}",), "simulate")) for p in range(2)]
    assert all(o.status == 0 for o in warm)
    mine = run_point(PointTask(9, CHAIN, "chain.toml", overrides, "simulate"))
    assert mine.status == 0, mine.message
    script = ("import sys\nfrom fpend.sweep.worker import PointTask, run_point\n"
              f"o = run_point(PointTask(9, {CHAIN!r}, 'chain.toml', {overrides!r}, 'simulate'))\n"
              "sys.stdout.buffer.write(o.snapshot.groups['trajectory'].variables['angle'].values.tobytes())\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=600, check=False,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout == mine.snapshot.groups["trajectory"].variables["angle"].values.tobytes()


def test_the_timing_counts_each_points_cpu_besides_its_solve(tmp_path):
    """--json timing: worker_solve_cpu_seconds (the solves' CPU, first points apart) and
    worker_overhead_cpu_seconds (the rest of those points' CPU), as benchmarks/sweep.py reads them."""
    import json

    (tmp_path / "chain.toml").write_text(CHAIN)
    proc = subprocess.run([sys.executable, "-m", "fpend", "sweep", "chain.toml", "--grid", "element.0.stiffness=1:3:4",
                           "--set", "solve.t_end=20", "--workers", "1", "--json", "-o", "s.h5"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600, check=False,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    timing = json.loads(proc.stdout)["timing"]
    with h5py.File(tmp_path / "s.h5", "r") as f:
        solve_wall = float(f["sweep/solve_seconds"][1:].sum())  # point 0: the worker's first
    assert 0 < timing["worker_solve_cpu_seconds"] <= 1.5 * solve_wall + 0.01
    assert 0 < timing["worker_overhead_cpu_seconds"] < timing["worker_cpu_seconds"]
    summary = api.simulate(api.load(CHAIN, ["solve.t_end=20"]), MemoryOutput())
    assert 0 < summary.solve_cpu_seconds and "solve_cpu_seconds" not in summary.as_dict()  # not in --json
