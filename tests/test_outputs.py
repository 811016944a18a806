"""The output policy (fpend/outputs.py, README.md "Output files"): a wrong path, a signal, a full
disk or a damaged file never costs the user data or shows a traceback. Each case is a reproducer
of issue 14, driven as a user would (`fpend ...` in a scratch folder): as a subprocess where the
process matters (signals, a full disk's exit status with HDF5 closing at exit, a full stdout,
stale temporary files of dead processes, damaged files (the HDF5 library writes to the stderr
file descriptor, which only a process run sees)), in-process through the same typer app otherwise
(refused names, read-only outputs, and runs that only make an input file)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from test_cli import BASE, LONG, files_in, fpend_cmd, fpend_in_process, one_line

from fpend.errors import UsageError
from fpend.outputs import (
    Terminated,
    check_name,
    check_target,
    is_temp_name,
    remove_stale_temps,
    signals_as_exceptions,
    temp_prefix,
)

# ---------------------------------------------------------------------------- the policy itself


def test_check_target_refuses_what_would_cost_data(tmp_path):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(BASE)
    (tmp_path / "link.toml").symlink_to(cfg)
    os.link(cfg, tmp_path / "hard.toml")
    (tmp_path / "folder").mkdir()
    os.mkfifo(tmp_path / "fifo")
    ro = tmp_path / "ro.h5"
    ro.write_text("keep")
    ro.chmod(0o444)
    protected = [("the config", cfg)]
    refused = {
        str(cfg): "overwrite the config",
        str(tmp_path / "link.toml"): "overwrite the config",
        str(tmp_path / "hard.toml"): "overwrite the config",
        "/dev/null": "not a regular file",
        str(tmp_path / "fifo"): "not a regular file",
        str(tmp_path / "folder"): "is a folder",
        str(tmp_path / "newdir") + "/": "names a folder",
        str(ro): "read-only",
        str(tmp_path / "a\0b.h5"): "NUL",
        str(tmp_path / ("x" * 300 + ".h5")): "longer than 255 bytes",
        str(tmp_path / "nodir" / "out.h5"): "does not exist",
        str(tmp_path / ".out.h5.tmp-123-abcdefgh"): "temporary file",
    }
    for target, fragment in refused.items():
        with pytest.raises(UsageError, match=fragment):
            check_target(target, protected)
    assert not (tmp_path / "newdir").exists()
    assert os.path.exists("/dev/null") and not Path("/dev/null").is_file()
    for fine in (tmp_path / "new.h5", tmp_path / "cfg.h5"):
        assert check_target(fine, protected) == fine
    assert check_name("ok.h5") is None and check_name("sub/ok.h5") is None


def test_temp_names_carry_the_pid_and_dead_ones_are_removed(tmp_path):
    mine = tmp_path / (temp_prefix(tmp_path / "out.h5") + "abcdefgh")
    assert is_temp_name(mine.name)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    stale = tmp_path / f".out.h5.tmp-{int(dead.stdout)}-zz9_zz9_"
    other = tmp_path / ".unrelated.tmp-file"
    for p in (mine, stale, other):
        p.write_text("x")
    assert remove_stale_temps(tmp_path) == [stale]
    assert files_in(tmp_path) == {mine.name, other.name}  # a live writer's file is left alone


# ---------------------------------------------------------------------------- reproducers, CLI


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "cfg.toml").write_text(BASE)
    return tmp_path


@pytest.mark.parametrize("argv", [
    ["simulate", "cfg.toml", "-o", "cfg.toml"],
    ["modes", "cfg.toml", "-o", "cfg.toml"],
    ["simulate", "cfg.toml", "-o", "newdir/"],
    ["simulate", "cfg.toml", "-o", "/dev/null"],
    ["simulate", "cfg.toml", "--set", 'output.file="cfg.toml"'],
])
def test_wrong_output_refused_and_nothing_destroyed(folder, argv):
    proc = fpend_in_process(*argv, cwd=folder)
    assert proc.returncode == 2, proc.stderr
    one_line(proc.stderr)
    assert (folder / "cfg.toml").read_text() == BASE
    assert files_in(folder) == {"cfg.toml"}
    assert Path("/dev/null").is_char_device()


def test_read_only_output_kept_and_plot_never_replaces_its_input(folder):
    assert fpend_in_process("simulate", "cfg.toml", "-o", "run.png", cwd=folder).returncode == 0
    data = (folder / "run.png").read_bytes()
    proc = fpend_in_process("plot", "run.png", cwd=folder)  # default figure name is the input itself
    assert proc.returncode == 2 and "overwrite the input" in one_line(proc.stderr)
    (folder / "ro.h5").write_text("keep")
    (folder / "ro.h5").chmod(0o444)
    proc = fpend_in_process("simulate", "cfg.toml", "-o", "ro.h5", cwd=folder)
    assert proc.returncode == 2 and "chmod" in one_line(proc.stderr)
    (folder / "d").mkdir()
    proc = fpend_in_process("plot", "run.png", "-o", "d", cwd=folder)
    assert proc.returncode == 2 and "folder" in one_line(proc.stderr)
    assert (folder / "run.png").read_bytes() == data and (folder / "ro.h5").read_text() == "keep"
    assert files_in(folder) == {"cfg.toml", "run.png", "ro.h5", "d"}


def test_json_onto_a_full_stdout_is_one_line(folder):
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "fpend", "validate", "cfg.toml", "--json"],
                              cwd=folder, stdout=full, stderr=subprocess.PIPE, text=True, timeout=60)
    assert proc.returncode == 3
    assert "stdout" in one_line(proc.stderr)


# ---------------------------------------------------------------------------- signals


def _start_long(folder: Path) -> subprocess.Popen:
    (folder / "long.toml").write_text(LONG)
    proc = subprocess.Popen(
        [sys.executable, "-m", "fpend", "simulate", "long.toml", "-o", "long.h5"],
        cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "MPLBACKEND": "Agg"}, start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if any(is_temp_name(n) for n in files_in(folder)):
            time.sleep(0.5)  # well inside the run
            return proc
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(proc.communicate())


def test_an_error_raised_while_a_termination_is_on_its_way_is_reported_as_the_termination():
    """A SIGHUP whose exception lands inside a library that then fails its own way (numba's
    compiler raised "RuntimeError: no compiled object yet" after a SIGHUP mid-compile, seen in
    2 of about 200 runs, and the command said "internal error", exit 1) is the termination."""
    before = signal.getsignal(signal.SIGHUP)
    with pytest.raises(Terminated) as caught:
        with signals_as_exceptions():
            try:
                os.kill(os.getpid(), signal.SIGHUP)
                time.sleep(2.0)  # the handler raises Terminated here
            except Terminated:
                raise RuntimeError("no compiled object yet") from None  # what the library did with it
    assert caught.value.signum == signal.SIGHUP
    assert signal.getsignal(signal.SIGHUP) == before  # the handlers are put back


def test_an_error_without_a_signal_passes_through_unchanged():
    with pytest.raises(RuntimeError, match="a bug"):
        with signals_as_exceptions():
            raise RuntimeError("a bug")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_sighup_remove_the_temp_file(tmp_path, signum):
    proc = _start_long(tmp_path)
    try:
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 128 + signum, stderr
    assert "terminated" in one_line(stderr)
    assert files_in(tmp_path) == {"long.toml"}


def test_sigkill_temp_file_removed_by_the_next_run_and_plot_refuses_it(tmp_path):
    proc = _start_long(tmp_path)
    proc.kill()
    proc.communicate(timeout=20)
    (left,) = [n for n in files_in(tmp_path) if is_temp_name(n)]
    proc = fpend_cmd("plot", left, "-o", "x.png", cwd=tmp_path)
    assert proc.returncode == 2 and "did not finish" in one_line(proc.stderr)
    (tmp_path / "cfg.toml").write_text(BASE)
    assert fpend_cmd("simulate", "cfg.toml", "-o", "other.h5", cwd=tmp_path).returncode == 0
    assert files_in(tmp_path) == {"long.toml", "cfg.toml", "other.h5"}


# ---------------------------------------------------------------------------- a full disk


@pytest.fixture
def tiny_disk(tmp_path):
    """A 1 MiB tmpfs (CI runs as root); unmounted in teardown."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mount = tmp_path / "disk"
    mount.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)], check=True)
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def test_full_disk_exit_3_old_file_intact_no_temp(tiny_disk, tmp_path):
    (tmp_path / "cfg.toml").write_text(BASE.replace("t_end = 0.2", "t_end = 200.0").replace(
        "output_dt = 0.02", "output_dt = 0.01"))  # 20001 rows: 0.8 MB of data beyond 1 MiB with overhead
    old = tiny_disk / "out.h5"
    old.write_text("the old result")
    (tiny_disk / "fill").write_bytes(b"\0" * 400_000)
    for argv in (["simulate", "cfg.toml", "-o", str(old)], ["simulate", "cfg.toml", "-o", str(tiny_disk / "new.h5")]):
        proc = fpend_cmd(*argv, cwd=tmp_path)
        assert proc.returncode == 3, (proc.returncode, proc.stderr)  # not 139: no HDF5 crash at exit
        assert "no space left" in one_line(proc.stderr)
        assert old.read_text() == "the old result"
        assert files_in(tiny_disk) == {"out.h5", "fill"}
    (tiny_disk / "fill").write_bytes(b"\0" * 1_040_000)
    small = tmp_path / "small.toml"
    small.write_text(BASE)
    assert fpend_in_process("simulate", "small.toml", cwd=tmp_path).returncode == 0
    proc = fpend_cmd("plot", "small.h5", "-o", str(tiny_disk / "fig.png"), cwd=tmp_path)
    assert proc.returncode == 3 and "no space left" in one_line(proc.stderr)
    assert files_in(tiny_disk) == {"out.h5", "fill"}


def test_netcdf_export_onto_a_full_disk_exit_3_old_file_intact_no_temp(tiny_disk, tmp_path):
    import h5netcdf  # noqa: F401 - test dependencies (tests/test_export.py): a missing one fails
    import xarray  # noqa: F401
    (tmp_path / "cfg.toml").write_text(BASE.replace("t_end = 0.2", "t_end = 200.0").replace(
        "output_dt = 0.02", "output_dt = 0.01"))  # 20001 rows: 0.8 MB of NetCDF, more than the disk has left
    assert fpend_in_process("simulate", "cfg.toml", "-o", "run.h5", cwd=tmp_path).returncode == 0
    old = tiny_disk / "run.nc"
    old.write_text("the old export")
    (tiny_disk / "fill").write_bytes(b"\0" * 400_000)
    for target in (old, tiny_disk / "new.nc"):
        proc = fpend_cmd("export", "run.h5", "--format", "netcdf", "-o", str(target), cwd=tmp_path)
        assert proc.returncode == 3, (proc.returncode, proc.stderr)  # not 1 (h5py's RuntimeError), not 139
        assert "no space left" in one_line(proc.stderr)
        assert old.read_text() == "the old export"
        assert files_in(tiny_disk) == {"run.nc", "fill"}


# ---------------------------------------------------------------------------- damaged files


def _good_file(folder: Path) -> Path:
    (folder / "cfg.toml").write_text(BASE)
    assert fpend_in_process("simulate", "cfg.toml", cwd=folder).returncode == 0
    return folder / "cfg.h5"


def test_plot_damaged_or_inconsistent_files_exit_2(tmp_path):
    good = _good_file(tmp_path)
    raw = bytearray(good.read_bytes())
    flipped = tmp_path / "flipped.h5"
    headers = [i for i in range(len(raw)) if raw[i:i + 4] == b"OHDR"]
    assert headers
    for i in headers[1:]:  # every object header but the root's: checksums now fail
        raw[i + 8] ^= 0xFF
    flipped.write_bytes(bytes(raw))
    shapes = tmp_path / "shapes.h5"
    strings = tmp_path / "strings.h5"
    for path in (shapes, strings):
        path.write_bytes(good.read_bytes())
    with h5py.File(shapes, "a") as f:
        del f["trajectory/angle"]
        f["trajectory/angle"] = np.zeros((3, 2))
    with h5py.File(strings, "a") as f:
        del f["trajectory/time"]
        f["trajectory/time"] = np.array([b"a"] * f["trajectory/angle"].shape[0])
    for path, fragment in ((flipped, "damaged"), (shapes, "inconsistent shapes"), (strings, "not numbers")):
        proc = fpend_cmd("plot", path.name, "-o", "fig.png", cwd=tmp_path)
        assert proc.returncode == 2, (path, proc.stderr)
        assert fragment in one_line(proc.stderr), proc.stderr
    assert "fig.png" not in files_in(tmp_path)
