"""What a sweep point no longer pays for, and that nothing it guaranteed is lost: the journal's
records checked without a CRC of the whole body (fpend/sweep/journal.py), the sweep file's
datasets allocated but not filled (fpend/hdf5/sweep_file.py), the config text as run written on
first use (fpend.config.LoadedConfig.text), a sweep point's in-memory output without the per-point
config text, and a pool worker's collector freeze (fpend/sweep/worker.py)."""

from __future__ import annotations

import copy
import os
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
from fpend.hdf5 import MemoryOutput, SweepFile
from fpend.sweep import journal as journal_module
from fpend.sweep.journal import Journal
from fpend.sweep.worker import PointTask, run_point

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def outcomes():
    # t_end = 10: a record longer than the journal's checked first 4 KiB (a point's body has no
    # per-point config text, which made the short run's record long enough before)
    found = [run_point(PointTask(p, CHAIN, "chain.toml", (f"element.0.stiffness={1.0 + p}", "solve.t_end=10"), "simulate"))
             for p in range(3)]
    assert all(o.status == 0 for o in found), [o.message for o in found]
    return found


def _angles(records) -> list[bytes]:
    return [o.snapshot.groups["trajectory"].variables["angle"].values.tobytes() for o in records]


def _journal(path: Path, outcomes) -> Journal:
    journal = Journal(path, "k" * 8)
    journal.open(fresh=True)
    for outcome in outcomes:
        journal.append(outcome)
    journal.close()
    return journal


def test_a_journal_cut_anywhere_in_its_last_record_keeps_the_whole_ones_and_resumes_after_them(tmp_path, outcomes):
    whole = _journal(tmp_path / "whole", outcomes)
    data = whole.path.read_bytes()
    two = _journal(tmp_path / "two", outcomes[:2]).path.stat().st_size
    last = len(data) - two
    assert last > 2 * 24 + 4096  # the cuts below fall in the head, the checked bytes, the arrays and the end
    for cut in (1, 23, 24, 25, 24 + 4095, last // 2, last - 24, last - 1):
        path = tmp_path / f"cut{cut}"
        path.write_bytes(data[: two + cut])
        journal = Journal(path, "k" * 8)
        assert [o.point for o in journal.records()] == [0, 1], cut
        journal.open(fresh=False)  # the torn tail goes, the next record follows the whole ones
        journal.append(outcomes[2])
        journal.close()
        assert path.read_bytes() == data, cut
        assert _angles(journal.records()) == _angles(outcomes)


def test_a_record_with_a_wrong_end_or_checked_bytes_is_dropped_with_all_after_it(tmp_path, outcomes):
    data = _journal(tmp_path / "j", outcomes).path.read_bytes()
    header = len(b"FPENDJ1\n") + 8 + 1
    first = _journal(tmp_path / "one", outcomes[:1]).path.stat().st_size
    for at, what in ((first - 1, "the head repeated at its end"), (first - 24 - 1, "its last array byte is not checked"),
                     (header + 24 + 100, "the encoding's header and pickle")):
        spoiled = bytearray(data)
        spoiled[at] ^= 0xFF
        path = tmp_path / f"spoiled{at}"
        path.write_bytes(bytes(spoiled))
        points = [o.point for o in Journal(path, "k" * 8).records()]
        if what.startswith("its last array byte"):
            assert points == [0, 1, 2], what  # no kill changes written bytes: arrays carry no checksum
        else:
            assert points == [], what


def test_a_short_write_of_the_journal_raises_and_leaves_a_torn_record_that_is_dropped(tmp_path, outcomes, monkeypatch):
    journal = Journal(tmp_path / "j", "k" * 8)
    journal.open(fresh=True)
    journal.append(outcomes[0])
    real = os.writev

    def full_disk(fd, buffers):  # what a full disk does: part of the record, no error
        return real(fd, [bytes(memoryview(buffers[0]))[:10]])

    monkeypatch.setattr(journal_module.os, "writev", full_disk)
    with pytest.raises(OSError, match="cut short"):
        journal.append(outcomes[1])
    monkeypatch.setattr(journal_module.os, "writev", real)
    assert [o.point for o in journal.records()] == [0]


def _small_sweep(tmp_path: Path, outcome) -> SweepFile:
    sweep = SweepFile.create(tmp_path / "s.h5", CHAIN, [("element.0.stiffness", np.array([1.0, 2.0, 3.0]), "N/m")], {})
    sweep.create_layout(outcome.snapshot, 0)
    return sweep


def test_the_layout_allocates_without_filling_and_every_done_point_writes_every_block(tmp_path, outcomes):
    sweep = _small_sweep(tmp_path, outcomes[0])
    lacking = copy.deepcopy(outcomes[2].snapshot)  # a success whose output lacks a large and a small dataset
    del lacking.groups["trajectory"].variables["angular_velocity"]
    del lacking.attrs["dt_used"]
    sweep.write_point(0, 0, "", outcomes[0].snapshot)
    sweep.write_point(1, 3, "the solution is not finite", None)
    sweep.write_point(2, 0, "", lacking)
    sweep.close()
    with h5py.File(tmp_path / "s.h5", "r") as f:
        status = f["sweep/status"]
        assert status.id.get_create_plist().get_fill_time() != h5py.h5d.FILL_TIME_NEVER  # -1: not done
        checked = 0

        def check(name: str, ds) -> None:
            nonlocal checked
            if not isinstance(ds, h5py.Dataset) or ds.ndim == 0 or ds.shape[0] != 3 or name.startswith("sweep/status"):
                return
            if name in ("sweep/message", "sweep/element.0.stiffness") or ds.is_scale:
                return
            assert ds.id.get_create_plist().get_fill_time() == h5py.h5d.FILL_TIME_NEVER, name
            failed = ds[1]
            if ds.dtype.kind == "f":
                assert np.isnan(failed).all(), name
            elif ds.dtype.kind in "iu":
                assert (np.asarray(failed) == 0).all(), name
            else:
                assert (np.asarray(failed, dtype=bytes) == b"").all(), name
            checked += 1

        f.visititems(check)
        assert checked > 20
        assert np.isnan(f["trajectory/angular_velocity"][2]).all() and np.isnan(f["sweep/dt_used"][2])
        angle = outcomes[2].snapshot.groups["trajectory"].variables["angle"].values
        assert f["trajectory/angle"][2].tobytes() == angle.tobytes()
        assert f["sweep/dt_used"][0] == outcomes[0].snapshot.attrs["dt_used"]
        assert list(f["sweep/status"][()]) == [0, 3, 0]


def test_the_config_text_as_run_is_written_on_first_use_and_is_the_toml_of_the_overridden_config(tmp_path):
    loaded = parse_config_text(CHAIN, "chain.toml", overrides=["element.0.stiffness=7.5", "solve.t_end=0.5"])
    assert loaded._text is None  # nothing written yet
    data = tomllib.loads(loaded.text)
    assert data["element"][0]["stiffness"] == 7.5 and data["solve"]["t_end"] == 0.5
    assert loaded.text is loaded.text  # made once
    assert parse_config_text(loaded.text).config == loaded.config
    plain = parse_config_text(CHAIN, "chain.toml")
    assert plain.text == CHAIN  # without --set: the text as given


def test_a_sweep_points_memory_output_is_the_single_runs_without_the_config_text():
    run = api.load(CHAIN, ["element.0.stiffness=2.5"])
    full, point = MemoryOutput(), MemoryOutput(keep_config_text=False)
    api.simulate(run, full)
    api.simulate(api.load(CHAIN, ["element.0.stiffness=2.5"]), point)
    mine, theirs = point.snapshot(), full.snapshot()
    assert "config" in theirs.attrs and "config" not in mine.attrs
    volatile = {"config", "created", "solve_seconds"}
    assert [k for k in theirs.attrs if k != "config"] == list(mine.attrs)
    assert {k: v for k, v in mine.attrs.items() if k not in volatile} == {
        k: v for k, v in theirs.attrs.items() if k not in volatile}
    assert mine.groups.keys() == theirs.groups.keys()
    for name, group in theirs.groups.items():
        for vname, var in group.variables.items():
            assert mine.groups[name].variables[vname].values.tobytes() == var.values.tobytes(), (name, vname)


@pytest.mark.parametrize("pool_worker", [True, False], ids=["pool worker", "elsewhere"])
def test_a_pool_worker_freezes_what_its_first_point_leaves_alive(tmp_path, pool_worker):
    (tmp_path / "chain.toml").write_text(CHAIN)
    script = (
        "import gc, sys\n"
        "from fpend.sweep import worker\n"
        f"worker._freeze_after_first = {pool_worker}\n"
        "task = worker.PointTask(0, open('chain.toml').read(), 'chain.toml', (), 'simulate')\n"
        "assert worker.run_point(task).status == 0\n"
        "first = gc.get_freeze_count()\n"
        "worker.run_point(worker.PointTask(1, task.config_text, 'chain.toml', (), 'simulate'))\n"
        "print(first, gc.get_freeze_count())\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, env=env, check=False,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    first, later = map(int, proc.stdout.split())
    if pool_worker:
        assert first > 10000 and later == first  # once, after the first point only
    else:
        assert first == 0 and later == 0


@pytest.mark.parametrize("override, message", [
    ("element.0.stiffness=3.5", None),  # a scalar: the data is not walked again, and nothing is wrong
    ("system.pendula=" + "9" * 40, "integer with more than 30 digits"),
    ("element.0.arm=" + "[" * 17 + "1" + "]" * 17, "nested more than 16 levels"),
    ("a.b.c.d.e.f.g.h.i.j.k.l.m.n.o.p.q=1", "nested more than 16 levels"),
])
def test_a_template_load_checks_the_limits_of_its_overrides_as_a_fresh_parse_does(override, message):
    from fpend.config.loading import parse_config_template
    from fpend.errors import ConfigError

    def outcome(load):
        try:
            return load().config.element[0].stiffness
        except ConfigError as err:
            return str(err)

    template = parse_config_template(CHAIN, "chain.toml")
    mine = outcome(lambda: template.load((override,)))
    assert mine == outcome(lambda: parse_config_text(CHAIN, "chain.toml", overrides=[override]))
    assert (message is None) == isinstance(mine, float) and (message is None or message in mine), mine


def test_a_time_series_written_into_the_sweep_file_survives_the_process_killed_right_after(tmp_path):
    # what lets the journal leave a point's time series out once they are in the file: a block of
    # at least _IN_FILE_BYTES reaches the operating system in the write itself (no copy kept by HDF5)
    script = (
        "import os, numpy as np\n"
        "from fpend.hdf5 import GroupSnapshot, Snapshot, SweepFile, Variable\n"
        "angle = np.random.default_rng(5).standard_normal((4000, 20))\n"
        "snap = Snapshot({}, {'trajectory': GroupSnapshot(coords={'time': Variable(('time',), np.arange(4000.0))},"
        " variables={'angle': Variable(('time', 'pendulum'), angle)})})\n"
        "f = SweepFile.create('s.h5', '', [('k', np.array([1.0, 2.0]), '1')], {})\n"
        "f.create_layout(snap, 0)\n"
        "assert f.write_time_series(1, snap) == (('trajectory', 'angle'),)\n"
        "np.save('angle.npy', angle)\n"
        "os._exit(0)  # no flush, no close: as a killed process\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, env=env,
                          check=False, timeout=300)
    assert proc.returncode == 0, proc.stderr
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["trajectory/angle"][1].tobytes() == np.load(tmp_path / "angle.npy").tobytes()
        assert list(f["sweep/status"][()]) == [-1, -1]  # written, yet not done


# points whose time series are 256 KiB each (16385 rows of 2 pendula): their records leave them
# out once they are in the file
SERIES = CHAIN.replace("t_end = 0.25", "t_end = 16.384").replace("dt = 0.01", "dt = 1e-3").replace(
    "output_dt = 0.05", "output_dt = 1e-3")
# 12 points: the sweep is killed after its fourth record, so that 8 points (about 1.5 s) are left
# for the poll below to see it in time on a loaded machine (with 6, a sweep once ended first)
SERIES_GRID = ["--grid", "element.0.stiffness=1:4:12"]


def _killed_sweep(folder: Path) -> list:
    """A sweep of SERIES killed (SIGKILL) once its journal holds 4 whole records; its records."""
    import signal
    import time

    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "fpend", "sweep", "series.toml", *SERIES_GRID, "--workers", "1",
                             "-o", "s.h5"], cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, start_new_session=True)
    journal = Journal(folder / "s.h5.journal", "")
    deadline = time.monotonic() + 180
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            key = (folder / "s.h5.journal").read_bytes().split(b"\n", 2)[1] if (folder / "s.h5.journal").exists() else b""
            journal.key = key
            if key and sum(1 for _ in journal._scan()) - 1 >= 4:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return list(journal.records())


@pytest.mark.parametrize("file_kept", [True, False], ids=["file kept", "file lost"])
def test_a_killed_sweep_whose_records_name_time_series_in_the_file_resumes_to_the_same_bits(tmp_path, file_kept):
    import json

    from test_sweep import assert_same_bits, datasets, fpend_cmd

    (tmp_path / "series.toml").write_text(SERIES)
    reference = fpend_cmd("sweep", "series.toml", *SERIES_GRID, "--workers", "1", "-o", "ref.h5", cwd=tmp_path)
    assert reference.returncode == 0, reference.stderr
    records = _killed_sweep(tmp_path)
    series = (("trajectory", "angle"), ("trajectory", "angular_velocity"))
    assert records[0].in_file == () and all(r.in_file == series for r in records[1:])  # the layout's point: all of it
    for record in records[1:]:  # the time series left out of the record: zeros when read back
        assert not record.snapshot.groups["trajectory"].variables["angle"].values.any()
    size = (tmp_path / "s.h5.journal").stat().st_size
    # one point's series, then per record its time coordinate (16385 values) and some small datasets
    assert size < 2 * 16385 * 2 * 8 + len(records) * (16385 * 8 + 64 * 1024), size
    if not file_kept:
        (tmp_path / "s.h5").unlink()
    resumed = fpend_cmd("sweep", "series.toml", *SERIES_GRID, "--workers", "1", "--resume", "--json", "-o", "s.h5",
                        cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads(resumed.stdout)
    assert summary["already_done"] + summary["replayed"] + summary["ran"] == summary["points"]
    if not file_kept:  # records naming time series in the lost file are not replayed: those points run again
        assert summary["replayed"] == sum(1 for r in records if not r.in_file)
    assert_same_bits(datasets(tmp_path / "ref.h5"), datasets(tmp_path / "s.h5"))


def test_leaving_buffers_out_of_a_body_keeps_the_rest_bit_for_bit(outcomes):
    from fpend.sweep import transfer

    body = b"".join(transfer.encode(outcomes[0])[0])
    whole = transfer.decode(body)
    angle = whole.snapshot.groups["trajectory"].variables["angle"].values
    pieces = transfer.leave_out(body, [angle])
    shorter = b"".join(bytes(memoryview(p)) for p in pieces)
    assert len(shorter) == len(body) - angle.nbytes - (-angle.nbytes % 8)
    back = transfer.decode(shorter)
    for gname, group in whole.snapshot.groups.items():
        for vname, var in group.variables.items():
            mine = back.snapshot.groups[gname].variables[vname].values
            assert mine.dtype == var.values.dtype and mine.shape == var.values.shape, vname
            expected = np.zeros_like(var.values) if (gname, vname) == ("trajectory", "angle") else var.values
            assert mine.tobytes() == expected.tobytes(), vname
    assert back.snapshot.attrs == whole.snapshot.attrs
    assert transfer.leave_out(body, [angle.copy()]) is None  # not one of the body's buffers
