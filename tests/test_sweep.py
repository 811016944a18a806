"""`fpend sweep` (README.md, "Sweeps"): grid, validation, one file, executors, resume.

Points are tiny (two pendula, 25 steps) so that the 200-point sweeps cost start-up, not solves.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from fpend import api
from fpend.errors import ConfigError, UsageError
from fpend.sweep import spec

CHAIN = """\
title = "sweep test chain"

[system]
pendula = 2
gravity_model = "exact"
ends = "fixed-free"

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
t_end = 0.25
dt = 0.01
output_dt = 0.05
"""

# a softening spring to both walls started past its barrier: cubic = -1 diverges (exit 3)
DIVERGENT = """\
[system]
pendula = 1
gravity = 0.0
ends = "fixed"

[[element]]
kind = "spring"
arm = 1.0
stiffness = 10.0
cubic = 0.0

[initial]
angle = [1.5]

[solve]
backend = "timestep"
t_end = 2.0
dt = 1e-3
"""

GRID_200 = ["--grid", "element.0.stiffness=1:4:20", "--values", "system.gravity=9.81,9.0,8.0,7.0,6.0,5.0,4.0,3.0,2.0,1.0"]


def fpend_cmd(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("FPEND_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "fpend", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def datasets(path: Path, skip: tuple[str, ...] = ("sweep/solve_seconds",)) -> dict[str, np.ndarray]:
    """Every dataset of a file but the wall times (which differ run to run)."""
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return {k: v for k, v in out.items() if k not in skip}


def datasets_and_attrs(path: Path, skip: tuple[str, ...] = ()) -> dict:
    """Every dataset (dtype, shape, bytes; text as its list) and every attribute (repr) of a file,
    the creation time and the dimension scales' references aside, and the datasets whose names
    end with one of ``skip`` (wall times, which differ run to run)."""
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            for key, value in obj.attrs.items():
                if key not in ("DIMENSION_LIST", "REFERENCE_LIST", "created"):
                    out[f"{name}@{key}"] = repr(value)
            if isinstance(obj, h5py.Dataset) and not name.endswith(skip):
                value = obj[()]
                out[name] = (obj.dtype.str, obj.shape, value.tobytes() if value.dtype != object else repr(value.tolist()))
        f.visititems(visit)
    return out


def assert_same_bits(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name


@pytest.fixture
def chain(tmp_path: Path) -> Path:
    path = tmp_path / "chain.toml"
    path.write_text(CHAIN)
    return path


# ---------------------------------------------------------------------------- the grid


def test_grid_and_values_specs():
    d = spec.grid_dim("element.0.alpha=0.1:0.9:5")
    assert d.key == "element.0.alpha" and np.allclose(d.values, [0.1, 0.3, 0.5, 0.7, 0.9])
    assert d.values[0] == 0.1 and d.values[-1] == 0.9  # the ends exactly
    log = spec.grid_dim("solve.dt=log:1e-4:1e-2:3")
    assert np.allclose(log.values, [1e-4, 1e-3, 1e-2], rtol=1e-14)
    v = spec.values_dim('system.ends="free",fixed')
    assert v.values == ("free", "fixed") and v.coordinate().dtype.kind == "U"
    lists = spec.values_dim("initial.angle=[0.1, 0.2],[0.3, 0.4]")
    assert lists.values == ([0.1, 0.2], [0.3, 0.4])
    ints = spec.values_dim("system.pendula=2,3")
    assert ints.coordinate().dtype == np.int64
    grid = spec.make_grid([v, d])
    assert grid.shape == (2, 5) and grid.size == 10
    assert grid.overrides(7) == ('system.ends="fixed"' if False else "system.ends=fixed", "element.0.alpha=0.5")
    for bad in ("element.0.alpha=0.1:0.9", "element.0.alpha=a:b:3", "x=0:1:0", "=0:1:3", "x=log:0:1:3", "x=0:1:1.5"):
        with pytest.raises(UsageError):
            spec.grid_dim(bad)
    with pytest.raises(UsageError, match="swept twice"):
        spec.make_grid([d, spec.grid_dim("element.0.alpha=0.2:0.3:2")])
    with pytest.raises(UsageError, match="given twice"):
        spec.make_grid([spec.values_dim("solve.dt=0.1,0.1")])


# ---------------------------------------------------------------------------- one file


def test_points_are_the_single_runs_and_xarray_sees_swept_dims_first(chain, tmp_path):
    proc = fpend_cmd("sweep", "chain.toml", "--values", "system.gravity=9.81,2.0", "--grid",
                     "element.0.stiffness=1:3:3", "--workers", "1", "--json", "-o", "s.h5", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["points"] == 6 and summary["ran"] == 6 and summary["failed"] == 0
    assert summary["dims"] == ["system.gravity", "element.0.stiffness"]  # the order given
    assert not (tmp_path / "s.h5.journal").exists()
    with h5py.File(tmp_path / "s.h5", "r") as f:
        angle = f["trajectory/angle"][()]
        assert angle.shape == (2, 3, 6, 2)
        assert (f["sweep/status"][()] == 0).all() and (f["sweep/message"][()] == b"").all()
        assert list(f["trajectory/system.gravity"][()]) == [9.81, 2.0]
        assert f["trajectory/angle"].attrs["units"] == "rad"
    for i, g in enumerate([9.81, 2.0]):
        for j, c in enumerate([1.0, 2.0, 3.0]):
            run = api.load(chain, [f"system.gravity={g!r}", f"element.0.stiffness={c!r}"])
            single = tmp_path / f"single-{i}{j}.h5"
            api.simulate(run, single)
            with h5py.File(single, "r") as f:
                assert f["trajectory/angle"][()].tobytes() == angle[i, j].tobytes()
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(tmp_path / "s.h5", group="trajectory", engine="h5netcdf") as ds:
        assert ds["angle"].dims == ("system.gravity", "element.0.stiffness", "time", "pendulum")
        assert list(ds["element.0.stiffness"].values) == [1.0, 2.0, 3.0]
        assert ds["angle"].sel({"system.gravity": 2.0, "element.0.stiffness": 3.0}).shape == (6, 2)
    with xr.open_dataset(tmp_path / "s.h5", group="sweep", engine="h5netcdf") as ds:
        assert ds["status"].dims == ("system.gravity", "element.0.stiffness")
    from fpend.plotting.sweep import is_sweep
    from fpend.hdf5 import read_file

    contents = read_file(tmp_path / "s.h5")
    assert is_sweep(contents) and contents.trajectory is None  # no single-run reading of swept arrays
    proc = fpend_cmd("plot", "s.h5", "-o", "s.png", cwd=tmp_path)  # a heat map over the two swept dims
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_invalid_point_refused_before_any_run(chain, tmp_path):
    proc = fpend_cmd("sweep", "chain.toml", "--grid", "element.1.coefficient=-0.2:0.2:3", "-o", "s.h5", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "chain.toml: --grid element.1.coefficient: must be >= 0" in lines[0]
    assert "sweep point 1 of 3: element.1.coefficient=-0.2" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chain.toml"]
    proc = fpend_cmd("sweep", "chain.toml", "--grid", "element.0.stiffness=1:2", cwd=tmp_path)
    assert proc.returncode == 2 and "START:STOP:NUM" in proc.stderr
    proc = fpend_cmd("sweep", "chain.toml", "--grid", "element.0.stiffness=1:2:2", "--command", "bogus", cwd=tmp_path)
    assert proc.returncode == 2 and "--command 'bogus'" in proc.stderr


def test_large_sweep_is_validated_on_the_workers_with_the_same_message(chain, tmp_path):
    from fpend.sweep.runner import validate_points

    grid = ["--grid", "element.1.coefficient=1:-1:301"]  # the first negative value is point 152
    proc = fpend_cmd("sweep", "chain.toml", *grid, "--workers", "2", "-o", "s.h5", cwd=tmp_path)
    assert proc.returncode == 2
    line = proc.stderr.strip()
    assert "--grid element.1.coefficient: must be >= 0 (sweep point 152 of 301" in line and "\n" not in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chain.toml"]
    g = spec.make_grid([spec.grid_dim(grid[1])])
    with pytest.raises(ConfigError) as serial:  # validated here, in one chunk
        validate_points(CHAIN, "chain.toml", (), g, "simulate", False)
    assert str(serial.value) in line


def test_failing_point_is_recorded_and_the_sweep_goes_on(tmp_path):
    (tmp_path / "div.toml").write_text(DIVERGENT)
    proc = fpend_cmd("sweep", "div.toml", "--values", "element.0.cubic=0.0,-1.0,0.5", "--workers", "1", "--json",
                     cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["failures_by_status"] == {"3": 1}
    with h5py.File(tmp_path / "div.sweep.h5", "r") as f:
        assert list(f["sweep/status"][()]) == [0, 3, 0]
        message = f["sweep/message"][()]
        assert message[0] == b"" and message[2] == b"" and len(message[1]) > 10
        angle = f["trajectory/angle"][()]
        assert np.isfinite(angle[[0, 2]]).all() and np.isnan(angle[1]).all()  # the failed point stays empty
    proc = fpend_cmd("plot", "div.sweep.h5", "-o", "div.svg", cwd=tmp_path)  # curves over one swept dim
    assert proc.returncode == 0, proc.stderr
    assert b"<svg" in (tmp_path / "div.svg").read_bytes()


def test_sweep_table_reduce_and_size_limit(chain, tmp_path):
    table = '\n[sweep]\ncommand = "simulate"\nreduce = true\n[[sweep.dim]]\nkey = "element.0.stiffness"\ngrid = "1:2:2"\n' \
            '[[sweep.dim]]\nkey = "system.gravity_model"\nvalues = ["exact", "linear"]\n'
    (tmp_path / "t.toml").write_text(CHAIN + table)
    assert fpend_cmd("simulate", "t.toml", "-o", "single.h5", cwd=tmp_path).returncode == 0  # a single run ignores it
    proc = fpend_cmd("sweep", "t.toml", "--workers", "1", "-o", "r.h5", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    with h5py.File(tmp_path / "r.h5", "r") as f:
        assert "angle" not in f["trajectory"] and "time" not in f["trajectory"]
        final = f["trajectory/angle_final"][()]
        amplitude = f["trajectory/angle_max_abs"][()]
        assert final.shape == (2, 2, 2)
        assert [s.decode() for s in f["trajectory/system.gravity_model"][()]] == ["exact", "linear"]
        assert (f["sweep/status"][()] == 0).all()
    full = api.load(tmp_path / "t.toml", ["element.0.stiffness=2.0", "system.gravity_model=linear"])
    traj = api.solve_trajectory(full)
    assert final[1, 1].tobytes() == traj.angle[-1].tobytes()
    assert amplitude[1, 1].tobytes() == np.abs(traj.angle).max(axis=0).tobytes()
    proc = fpend_cmd("sweep", "chain.toml", "--grid", "element.0.stiffness=1:2:200", "--max-output", "10kB", cwd=tmp_path)
    assert proc.returncode == 2 and "over the limit" in proc.stderr and "--reduce" in proc.stderr
    assert not (tmp_path / "chain.sweep.h5").exists()


def test_a_key_that_changes_the_output_grid_fails_its_points_with_the_reason(chain, tmp_path):
    # ends = "fixed" adds a wall link: /system/link has 3 entries, not 2, and no longer fits the layout
    proc = fpend_cmd("sweep", "chain.toml", "--values", "system.ends=fixed-free,fixed", "--workers", "1", "--reduce",
                     "--json", "-o", "e.h5", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["failures_by_status"] == {"2": 1}
    with h5py.File(tmp_path / "e.h5", "r") as f:
        assert list(f["sweep/status"][()]) == [0, 2]
        assert b"/system/link" in f["sweep/message"][1] and b"cannot be swept into one file" in f["sweep/message"][1]


def test_dask_missing_says_how_to_install(monkeypatch):
    from fpend.sweep.executors import DaskExecutor

    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(UsageError, match=r"pip install 'fpend\[dask\]'"):
        DaskExecutor(1).__enter__()


# ---------------------------------------------------------------------------- same bits


def _start_dask_cluster(tmp_path: Path):
    """A scheduler and two single-threaded worker processes on loopback."""
    bin_dir = Path(sys.executable).parent
    scheduler_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(scheduler_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    deadline = time.monotonic() + 60
    while not scheduler_file.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    procs.append(subprocess.Popen([str(bin_dir / "dask"), "worker", "--scheduler-file", str(scheduler_file),
                                   "--nworkers", "2", "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    return scheduler_file, procs


def test_200_points_same_bits_on_1_and_2_workers_and_dask(chain, tmp_path):
    pytest.importorskip("distributed")
    scheduler_file, cluster = _start_dask_cluster(tmp_path)
    try:
        runs = {"one": ["--workers", "1"], "two": ["--workers", "2"],
                "dask": ["--executor", "dask", "--scheduler", str(scheduler_file)]}
        for name, flags in runs.items():
            proc = fpend_cmd("sweep", "chain.toml", *GRID_200, *flags, "--json", "-o", f"{name}.h5", cwd=tmp_path)
            assert proc.returncode == 0, (name, proc.stderr)
            summary = json.loads(proc.stdout)
            assert summary["points"] == 200 and summary["ran"] == 200 and summary["failed"] == 0
        assert json.loads(proc.stdout)["workers"] == 2
    finally:
        for p in cluster[::-1]:
            p.terminate()
        for p in cluster:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
    one = datasets(tmp_path / "one.h5")
    assert one["trajectory/angle"].shape == (20, 10, 6, 2)
    assert_same_bits(one, datasets(tmp_path / "two.h5"))
    assert_same_bits(one, datasets(tmp_path / "dask.h5"))


# ---------------------------------------------------------------------------- interrupt and resume

SLOW_GRID = ["--grid", "element.0.stiffness=1:4:6", "--values", "system.gravity=9.81,5.0,1.0"]


def _slow_config(tmp_path: Path) -> None:
    # ~0.1 s a point (a nonlinear chain, Newton every step) so that an interrupt lands mid-sweep
    text = CHAIN.replace("t_end = 0.25", "t_end = 8.0").replace("dt = 0.01", "dt = 1e-3").replace("output_dt = 0.05", "output_dt = 0.5")
    (tmp_path / "slow.toml").write_text(text)


def _journal_records(path: Path) -> int:
    """Whole records in a journal (read only: header of two lines, then <4sQQI> + payload each)."""
    import struct

    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return 0
    parts = data.split(b"\n", 2)
    if len(parts) < 3:
        return 0
    pos, body, count = 0, parts[2], 0
    head = struct.Struct("<4sQQI")
    while pos + head.size <= len(body):
        length = head.unpack_from(body, pos)[2]
        if pos + head.size + length > len(body):
            break
        pos += head.size + length
        count += 1
    return count


def _interrupt(tmp_path: Path, sig: int, out: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "fpend", "sweep", "slow.toml", *SLOW_GRID, "--workers", "1",
                             "-o", out], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    journal = tmp_path / f"{out}.journal"
    deadline = time.monotonic() + 120
    try:  # wait until some points are done: the journal holds three whole records
        while time.monotonic() < deadline and proc.poll() is None:
            if _journal_records(journal) >= 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> dict[str, np.ndarray]:
    """The slow sweep run through once, for the interrupted ones to match."""
    folder = tmp_path_factory.mktemp("reference-sweep")
    _slow_config(folder)
    proc = fpend_cmd("sweep", "slow.toml", *SLOW_GRID, "--workers", "1", "-o", "ref.h5", cwd=folder)
    assert proc.returncode == 0, proc.stderr
    return datasets(folder / "ref.h5")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=["SIGINT", "SIGTERM", "SIGKILL"])
def test_interrupted_sweep_resumes_to_the_same_bits(tmp_path, sig, uninterrupted):
    _slow_config(tmp_path)
    stopped = _interrupt(tmp_path, sig, "s.h5")
    if sig == signal.SIGKILL:
        assert stopped.returncode == -signal.SIGKILL
    else:
        assert stopped.returncode == 130, stopped.stderr
        assert "--resume" in stopped.stderr and len(stopped.stderr.strip().splitlines()) == 1
    with h5py.File(tmp_path / "s.h5", "r") as f:  # readable as it was left
        status = f["sweep/status"][()].reshape(-1)
    left = int((status < 0).sum())
    assert 0 < left < status.size, status
    assert set(status[status >= 0]) == {0}
    resumed = fpend_cmd("sweep", "slow.toml", *SLOW_GRID, "--workers", "1", "--resume", "--json", "-o", "s.h5",
                        cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads(resumed.stdout)
    assert summary["already_done"] == status.size - left
    assert summary["already_done"] + summary["replayed"] + summary["ran"] == summary["points"]  # each point once
    assert_same_bits(uninterrupted, datasets(tmp_path / "s.h5"))
    assert not (tmp_path / "s.h5.journal").exists()


def test_resume_rebuilds_an_unreadable_file_from_the_journal_and_refuses_another_sweep(chain, tmp_path):
    grid = ["--grid", "element.0.stiffness=1:4:4"]
    assert fpend_cmd("sweep", "chain.toml", *grid, "--workers", "1", "-o", "ref.h5", cwd=tmp_path).returncode == 0
    # a journal as a killed sweep leaves it: the points' records, a torn last record, and a ruined HDF5 file
    from fpend.sweep.journal import Journal, fingerprint, journal_path
    from fpend.sweep.runner import SweepRequest, run_sweep

    request = SweepRequest(chain, [spec.grid_dim("element.0.stiffness=1:4:4")], workers=1, output=tmp_path / "s.h5")
    run_sweep(request)
    with h5py.File(tmp_path / "s.h5", "r") as f:
        key = str(f.attrs["sweep_fingerprint"])
    from fpend.sweep.worker import PointTask, run_point

    journal = Journal(journal_path(tmp_path / "s.h5"), key)
    journal.open(fresh=True)
    for p in range(3):
        overrides = (f"element.0.stiffness={[1.0, 2.0, 3.0, 4.0][p]!r}",)
        journal.append(run_point(PointTask(p, CHAIN, str(chain), overrides, "simulate")))
    journal.close()
    with open(journal.path, "ab") as f:
        f.write(b"PNT1\x03\x00\x00")  # torn
    (tmp_path / "s.h5").write_bytes(b"not an HDF5 file any more")
    summary = run_sweep(SweepRequest(chain, request.dims, workers=1, output=tmp_path / "s.h5", resume=True))
    assert (summary.replayed, summary.ran) == (3, 1)
    assert_same_bits(datasets(tmp_path / "ref.h5"), datasets(tmp_path / "s.h5"))
    with pytest.raises(UsageError, match="different sweep"):
        run_sweep(SweepRequest(chain, [spec.grid_dim("element.0.stiffness=1:4:5")], workers=1,
                               output=tmp_path / "s.h5", resume=True))
    assert fingerprint("a", "b") != fingerprint("ab")


def test_dims_follow_the_command_line_order_across_grid_and_values():
    from fpend.cli import _dims_in_order

    raw = ["cfg.toml", "--grid", "a.x=0:1:2", "--values=b.y=1,2", "--grid=c.z=log:1:10:2", "-o", "out.h5"]
    dims = _dims_in_order(raw, ["a.x=0:1:2", "c.z=log:1:10:2"], ["b.y=1,2"])
    assert [d.key for d in dims] == ["a.x", "b.y", "c.z"]


def test_sweep_file_writes_touch_no_metadata_after_the_layout(chain, tmp_path):
    """Every dataset is allocated when the layout is made: writing points later neither grows the
    file nor changes anything but data, so a reader (or a kill) mid-sweep sees a whole file."""
    from fpend.hdf5 import SweepFile
    from fpend.sweep.worker import PointTask, run_point

    outcomes = [run_point(PointTask(p, CHAIN, str(chain), (f"element.0.stiffness={c!r}",), "simulate"))
                for p, c in enumerate([1.0, 2.0, 3.0])]
    assert all(o.status == 0 for o in outcomes)
    sweep = SweepFile.create(tmp_path / "s.h5", CHAIN, [("element.0.stiffness", np.array([1.0, 2.0, 3.0]), "N/m")], {})
    try:
        sweep.create_layout(outcomes[0].snapshot, 0)
        sweep.flush()
        size = (tmp_path / "s.h5").stat().st_size
        # another process reads it (default locking) while the writer holds it open
        probe = "import h5py, sys; f = h5py.File(sys.argv[1], 'r'); print(f['sweep/status'][()].tolist())"
        seen = subprocess.run([sys.executable, "-c", probe, str(tmp_path / "s.h5")], capture_output=True, text=True)
        assert seen.returncode == 0 and seen.stdout.strip() == "[-1, -1, -1]", seen.stderr
        with h5py.File(tmp_path / "s.h5", "r", locking=False) as reader:
            names = []
            reader.visit(names.append)
        for o in outcomes:
            sweep.write_point(o.point, o.status, o.message, o.snapshot)
            sweep.flush()
            assert (tmp_path / "s.h5").stat().st_size == size
        with h5py.File(tmp_path / "s.h5", "r", locking=False) as reader:
            after = []
            reader.visit(after.append)
            assert after == names and list(reader["sweep/status"][()]) == [0, 0, 0]
            assert reader["trajectory/angle"][1].tobytes() == outcomes[1].snapshot.groups["trajectory"].variables["angle"].values.tobytes()
        assert sweep.mismatch(outcomes[2].snapshot) is None
        shorter = run_point(PointTask(3, CHAIN, str(chain), ("solve.t_end=0.2",), "simulate")).snapshot
        assert "differs from the sweep's" in sweep.mismatch(shorter)
    finally:
        sweep.close()


def test_sweep_table_errors_name_the_key_and_line():
    base = CHAIN + '\n[sweep]\n'
    cases = {
        "reduce = 1\n": "sweep.reduce: must be true or false",
        '[[sweep.dim]]\nkey = "element.0.stiffness"\n': "sweep.dim.0.grid: give exactly one of",
        '[[sweep.dim]]\nkey = "element.0.stiffness"\ngrid = "1:2"\n': "sweep.dim.0.grid: expected START:STOP:NUM",
        "dims = 3\n": "unknown key 'dims'",
    }
    from fpend.config import parse_config_text

    for extra, expected in cases.items():
        text = base + extra
        with pytest.raises((ConfigError, UsageError)) as err:
            loaded = parse_config_text(text, "t.toml")
            spec.table_dims(loaded.config.sweep, loaded)
        assert expected in str(err.value), (extra, str(err.value))
        assert str(err.value).startswith("t.toml:")
