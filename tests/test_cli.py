"""The command line (README.md, "Commands", "Output layout"), driven as a user would: `fpend ...`
in a scratch folder, with configs written there.

What is about the process itself runs `python -m fpend` in a subprocess: exit statuses as the
OS sees them on each error route, stdout on a pipe (--json), --help/--version/completion, Ctrl-C,
a divergent run, a good run end to end, a plot of a file that is not HDF5 (the HDF5 library would
write on the stderr descriptor). What only depends on fpend's own handling (messages,
summary lines, which files are written, kept or removed, relative paths) runs the same typer
app in-process (fpend_in_process, in the same folder), which skips ~0.5 s of start-up a call.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest

import fpend

BASE = """\
title = "cli test"

[system]
pendula = 2
mass = 1.0
length = 1.0
gravity = 9.81
gravity_model = "linear"
ends = "free"

[[element]]
kind = "spring"
arm = 1.0
stiffness = 4.0

[initial]
angle = [0.1, 0.0]

[solve]
backend = "timestep"
t_end = 0.2
dt = 0.01
output_dt = 0.02
"""

# a physically divergent model: a softening spring (P = -c (x - x^3)) to both walls, started
# beyond its barrier x = 1; the angle runs off to infinity in finite time (~0.3 s)
DIVERGENT = """\
[system]
pendula = 1
gravity = 0.0
ends = "fixed"

[[element]]
kind = "spring"
arm = 1.0
stiffness = 10.0
cubic = -1.0

[initial]
angle = [1.5]

[solve]
backend = "timestep"
t_end = 10.0
dt = 1e-3
"""


def fpend_cmd(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("FPEND_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "fpend", *args],
        cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env,
    )


def edit(old: str, new: str) -> str:
    assert BASE.count(old) == 1, old
    return BASE.replace(old, new)


def line_of(text: str, fragment: str) -> int:
    """1-based line of the first line of ``fragment`` in ``text``."""
    first = fragment.splitlines()[0]
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip() == first.strip():
            return number
    raise AssertionError(f"{first!r} not in the text")


def one_line(stderr: str) -> str:
    """The whole of stderr is one non-empty line (no traceback, no blank lines)."""
    assert "Traceback" not in stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].strip(), f"expected one line on stderr, got:\n{stderr!r}"
    return lines[0]


def files_in(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


# ---------------------------------------------------------------------------- bad inputs

# id -> (config text or None for a missing file, extra args, key expected in the message,
#        fragment whose line the message must give, or None where no line applies)
BAD = {
    "unknown-key": (edit("mass = 1.0\n", "mass = 1.0\nmasss = 2.0\n"), [], "system.masss", "masss = 2.0"),
    "unknown-element-key": (
        edit("stiffness = 4.0\n", "stiffness = 4.0\nstifness = 1.0\n"), [], "element.0.stifness", "stifness = 1.0"
    ),
    "unknown-table": (BASE + "\n[solver]\ndt = 0.1\n", [], "solver", "[solver]"),
    "misspelled-kind": (edit('kind = "spring"', 'kind = "sprng"'), [], "element.0.kind", 'kind = "sprng"'),
    "negative-mass": (edit("mass = 1.0", "mass = -1.0"), [], "system.mass", "mass = -1.0"),
    "zero-mass": (edit("mass = 1.0", "mass = 0.0"), [], "system.mass", "mass = 0.0"),
    "zero-length": (edit("length = 1.0", "length = 0.0"), [], "system.length", "length = 0.0"),
    "mass-list-too-long": (edit("mass = 1.0", "mass = [1.0, 2.0, 3.0]"), [], "system.mass", "mass = [1.0, 2.0, 3.0]"),
    "angle-list-too-short": (edit("angle = [0.1, 0.0]", "angle = [0.1]"), [], "initial.angle", "angle = [0.1]"),
    "string-for-number": (edit("stiffness = 4.0", 'stiffness = "four"'), [], "element.0.stiffness", 'stiffness = "four"'),
    "nan": (edit("dt = 0.01", "dt = nan"), [], "solve.dt", "dt = nan"),
    "inf": (edit("t_end = 0.2", "t_end = inf"), [], "solve.t_end", "t_end = inf"),
    "nan-in-list": (edit("angle = [0.1, 0.0]", "angle = [0.1, nan]"), [], "initial.angle.1", "angle = [0.1, nan]"),
    "dt-zero": (edit("dt = 0.01", "dt = 0.0"), [], "solve.dt", "dt = 0.0"),
    "dt-negative": (edit("dt = 0.01", "dt = -0.01"), [], "solve.dt", "dt = -0.01"),
    "pendula-zero": (edit("pendula = 2", "pendula = 0"), [], "system.pendula", "pendula = 0"),
    "link-to-missing-pendulum": (
        edit("stiffness = 4.0\n", "stiffness = 4.0\nlinks = [[1, 3]]\n"), [], "element.0.links.0", "links = [[1, 3]]"
    ),
    "unknown-ends": (edit('ends = "free"', 'ends = "clamped"'), [], "system.ends", 'ends = "clamped"'),
    "not-toml": (edit("pendula = 2", "pendula = = 2"), [], None, "pendula = = 2"),
    "missing-file": (None, [], None, None),
    "set-unknown-key": (BASE, ["--set", "solve.foo=1"], "--set solve.foo", None),
    "set-bad-value": (BASE, ["--set", "solve.dt=-1"], "--set solve.dt", None),
    "set-string-for-number": (BASE, ["--set", "system.mass=heavy"], "--set system.mass", None),
    "set-no-equals": (BASE, ["--set", "solve.dt"], "--set", None),
    "set-past-list-end": (BASE, ["--set", "element.3.arm=1.0"], "--set element.3.arm", None),
}
# validate and modes on a few of them (validate writes nothing anyway, but must fail the same)
OTHER_COMMANDS = [
    ("validate", case)
    for case in ["unknown-key", "negative-mass", "not-toml", "missing-file", "set-bad-value"]
] + [("modes", case) for case in ["zero-length", "set-unknown-key"]]
RUNS = [("simulate", case) for case in BAD] + OTHER_COMMANDS


# The cases run as a user runs them (`python -m fpend` in a subprocess): one per route an error
# takes to the exit status (TOML syntax, schema, value check, missing file, --set parsing) and
# per command. Every case, these included, also runs in-process through the same typer app
# (CliRunner): the message, the exit status fpend raises and the untouched folder depend on the
# case; what the process adds (the status as the OS sees it, nothing more on stderr at interpreter
# exit, stdout on a pipe) does not, and the subprocess runs check it on every route.
IN_A_SUBPROCESS = {
    ("simulate", "unknown-key"), ("simulate", "nan-in-list"), ("simulate", "not-toml"),
    ("simulate", "missing-file"), ("simulate", "set-no-equals"), ("simulate", "set-past-list-end"),
    ("validate", "negative-mass"), ("validate", "missing-file"), ("modes", "set-unknown-key"),
}


@dataclass(frozen=True)
class Outcome:
    returncode: int
    stdout: str
    stderr: str


def fpend_in_process(*args: str, cwd: Path) -> Outcome:
    """``fpend ARGS`` through the typer app in this process, in folder ``cwd`` (as fpend_cmd)."""
    from cli_in_process import invoke

    debug = os.environ.pop("FPEND_DEBUG", None)
    try:
        with contextlib.chdir(cwd):
            result = invoke(args, prog_name="fpend")
    finally:
        if debug is not None:
            os.environ["FPEND_DEBUG"] = debug
    return Outcome(result.exit_code, result.stdout, result.stderr)


@pytest.fixture(scope="module")
def bad_runs(tmp_path_factory):
    """Every bad case once in-process; those of IN_A_SUBPROCESS also as a process (several at a time)."""

    def scratch(command, case, how):
        text = BAD[case][0]
        folder = tmp_path_factory.mktemp(f"{command}-{case}-{how}")
        if text is not None:
            (folder / "cfg.toml").write_text(text)
        return folder

    def in_a_process(item):
        command, case = item
        folder = scratch(command, case, "process")
        return (command, case, "process"), (folder, fpend_cmd(command, "cfg.toml", *BAD[case][1], cwd=folder))

    runs = {}
    with ThreadPoolExecutor(max_workers=4) as pool:
        processes = pool.map(in_a_process, sorted(IN_A_SUBPROCESS))
        for command, case in RUNS:  # meanwhile, in this thread (the processes' folders are absolute)
            folder = scratch(command, case, "in-process")
            runs[(command, case, "in-process")] = (folder, fpend_in_process(command, "cfg.toml", *BAD[case][1], cwd=folder))
        runs.update(processes)
    return runs


def _check_bad_run(command: str, case: str, folder: Path, proc) -> None:
    text, _, key, fragment = BAD[case]
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    message = one_line(proc.stderr)
    assert proc.stdout == ""
    assert "cfg.toml" in message
    if key is not None:
        assert f"{key}:" in message, message  # FILE[:LINE]: key.path: message
    if fragment is not None:
        assert f"cfg.toml:{line_of(text, fragment)}:" in message, message
    # no output file, no temporary file: the folder holds what it held
    assert files_in(folder) == ({"cfg.toml"} if text is not None else set())


def test_subprocess_cases_are_bad_cases():
    assert IN_A_SUBPROCESS <= set(RUNS)
    assert {command for command, _ in IN_A_SUBPROCESS} == {command for command, _ in RUNS}


BAD_RUNS = [(c, k, "in-process") for c, k in RUNS] + [(c, k, "process") for c, k in RUNS if (c, k) in IN_A_SUBPROCESS]


@pytest.mark.parametrize("command, case, how", BAD_RUNS, ids=[f"{c}-{k}-{h}" for c, k, h in BAD_RUNS])
def test_bad_input(bad_runs, command, case, how):
    folder, proc = bad_runs[(command, case, how)]
    _check_bad_run(command, case, folder, proc)


def test_bad_input_json(tmp_path):
    """--json on a failure: still one JSON object on stdout, one line on stderr."""
    (tmp_path / "cfg.toml").write_text(edit("mass = 1.0", "mass = -1.0"))
    proc = fpend_cmd("simulate", "cfg.toml", "--json", cwd=tmp_path)
    assert proc.returncode == 2
    one_line(proc.stderr)
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1
    assert isinstance(json.loads(lines[0]), dict)
    assert files_in(tmp_path) == {"cfg.toml"}


# ---------------------------------------------------------------------------- good runs


def all_attrs(f: h5py.File):
    yield "/", f.attrs
    items = []
    f.visititems(lambda name, obj: items.append((name, obj)))
    for name, obj in items:
        yield name, obj.attrs


def datasets(f: h5py.File):
    items = []
    f.visititems(lambda name, obj: items.append((name, obj)) if isinstance(obj, h5py.Dataset) else None)
    return items


def check_layout(path: Path) -> None:
    """Every dataset has `units`; no attribute is a boolean."""
    with h5py.File(path, "r") as f:
        for name, ds in datasets(f):
            assert "units" in ds.attrs, name
        for name, attrs in all_attrs(f):
            for key, value in attrs.items():
                assert not isinstance(value, (bool, np.bool_)), (name, key)
                assert np.asarray(value).dtype.kind != "b", (name, key)


def test_simulate_good_run(tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    (tmp_path / "cfg.toml").write_text(BASE)
    proc = fpend_cmd("simulate", "cfg.toml", "-o", "out.h5", "--set", "solve.t_end=0.5", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    out = tmp_path / "out.h5"
    assert files_in(tmp_path) == {"cfg.toml", "out.h5"}  # no temporary file left
    with xr.open_dataset(out, group="trajectory", engine="h5netcdf") as ds:
        assert ds.sizes["time"] == 26  # 0, 0.02, ..., 0.5
        assert ds.sizes["pendulum"] == 2
        assert ds["angle"].dims == ("time", "pendulum")
        assert ds["angular_velocity"].dims == ("time", "pendulum")
        np.testing.assert_allclose(ds["time"].values, 0.02 * np.arange(26), rtol=0, atol=1e-12)
        assert ds["time"].values[-1] == 0.5
        np.testing.assert_array_equal(ds["pendulum"].values, [1, 2])
        np.testing.assert_array_equal(ds["angle"].values[0], [0.1, 0.0])
        # free pair (docs/MODEL.md §4, n = 2): phi1 +- phi2 = 0.1 cos(w t), w^2 = 9.81 and 9.81 + 2 * 4
        t = ds["time"].values
        xi1, xi2 = 0.1 * np.cos(np.sqrt(9.81) * t), 0.1 * np.cos(np.sqrt(17.81) * t)
        exact = np.stack([(xi1 + xi2) / 2, (xi1 - xi2) / 2], axis=1)
        # trapezoidal phase error w^3 dt^2 t / 12 ~ 3e-4 of the amplitude at dt = 0.01
        np.testing.assert_allclose(ds["angle"].values, exact, rtol=0, atol=1e-4)
        assert ds["angle"].attrs["units"] == "rad"
        assert ds["angular_velocity"].attrs["units"] == "rad/s"
        assert ds["time"].attrs["units"] == "s"
    with h5py.File(out, "r") as f:
        attrs = dict(f.attrs)
    config = attrs["config"]
    config = config.decode() if isinstance(config, bytes) else str(config)
    stored = tomllib.loads(config)
    assert stored["solve"]["t_end"] == 0.5  # the override, as run
    assert stored["system"]["pendula"] == 2
    assert str(attrs["fpend_version"]) == fpend.__version__
    created = dt.datetime.fromisoformat(str(attrs["created"]))
    assert abs((dt.datetime.now(dt.timezone.utc) - created.astimezone(dt.timezone.utc)).total_seconds()) < 600
    assert str(attrs["backend"]) == "timestep"
    solve_seconds = float(attrs["solve_seconds"])
    assert 0.0 <= solve_seconds < 60.0
    check_layout(out)


def test_output_file_key_relative_to_config(tmp_path):
    """`[output] file` is taken relative to the config's folder (and -o would win)."""
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "run.toml").write_text(BASE + '\n[output]\nfile = "result.h5"\n')
    proc = fpend_in_process("simulate", "sub/run.toml", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert files_in(sub) == {"run.toml", "result.h5"}
    assert files_in(tmp_path) == {"sub"}


def test_missing_output_folder_is_created(tmp_path):
    (tmp_path / "cfg.toml").write_text(BASE)
    proc = fpend_in_process("simulate", "cfg.toml", "-q", "-o", "new/deeper/out.h5", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert files_in(tmp_path / "new" / "deeper") == {"out.h5"}


def test_output_folder_that_is_a_file_is_refused_by_name(tmp_path):
    (tmp_path / "cfg.toml").write_text(BASE)
    proc = fpend_in_process("simulate", "cfg.toml", "-o", "cfg.toml/sub/out.h5", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "cannot create folder cfg.toml/sub: cfg.toml is a file, not a folder" in one_line(proc.stderr)
    assert files_in(tmp_path) == {"cfg.toml"}


def test_failed_run_removes_the_folders_it_created(tmp_path):
    (tmp_path / "divergent.toml").write_text(DIVERGENT)
    proc = fpend_in_process("simulate", "divergent.toml", "-o", "new/deeper/out.h5", cwd=tmp_path)
    assert proc.returncode == 3, proc.stderr
    assert files_in(tmp_path) == {"divergent.toml"}


def test_output_next_to_config(tmp_path):
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "run.toml").write_text(BASE)
    proc = fpend_in_process("simulate", "sub/run.toml", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # --quiet
    assert files_in(sub) == {"run.toml", "run.h5"}
    assert files_in(tmp_path) == {"sub"}
    with h5py.File(sub / "run.h5", "r") as f:
        assert f["trajectory/angle"].shape == (11, 2)


@pytest.mark.parametrize("command", ["simulate", "modes", "validate"])
def test_json_summary(tmp_path, command):
    (tmp_path / "cfg.toml").write_text(BASE)
    proc = fpend_cmd(command, "cfg.toml", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout
    summary = json.loads(lines[0])
    assert isinstance(summary, dict)
    assert proc.stdout.strip() == lines[0]
    if command != "validate":
        assert (tmp_path / "cfg.h5").exists()
        assert Path(tmp_path / summary["output"]).resolve() == (tmp_path / "cfg.h5").resolve()


def test_python_dash_m(tmp_path):
    proc = fpend_cmd("--help", cwd=tmp_path)
    assert proc.returncode == 0
    for command in ("simulate", "modes", "plot", "validate", "surface"):
        assert command in proc.stdout


def test_version(tmp_path):
    proc = fpend_cmd("--version", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout == f"fpend {fpend.__version__}\n" and proc.stderr == ""


def test_shell_completion_script(tmp_path):
    """The completion script for the shell it runs under (typer detects the parent shell, so the
    test runs it from bash whatever shell runs the suite, e.g. sh under make)."""
    proc = subprocess.run(["bash", "-c", f'"{sys.executable}" -m fpend --show-completion; exit $?'],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "_fpend_completion" in proc.stdout and "complete" in proc.stdout
    assert "--install-completion" in fpend_cmd("--help", cwd=tmp_path).stdout


def test_help_shows_table_names(tmp_path):
    """Help texts name TOML tables like [surface]: no markup may swallow them."""
    proc = fpend_cmd("surface", "--help", cwd=tmp_path)
    assert proc.returncode == 0
    assert "[surface] alphas" in " ".join(proc.stdout.split())


def test_summary_plain_words(tmp_path):
    one = edit("pendula = 2", "pendula = 1").replace("angle = [0.1, 0.0]", "angle = [0.1]")
    one = one.replace('ends = "free"', 'ends = "fixed-free"').replace('backend = "timestep"', 'backend = "auto"')
    (tmp_path / "one.toml").write_text(one)
    proc = fpend_in_process("simulate", "one.toml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    line = one_line(proc.stderr)
    assert line.startswith("simulate: 1 pendulum to t = 0.2 s with modal, ")
    assert line.endswith("; auto chose modal because the model is linear and time-invariant")
    proc = fpend_in_process("simulate", "one.toml", "--set", "system.gravity_model=exact", cwd=tmp_path)
    line = one_line(proc.stderr)
    assert line.endswith("; auto chose timestep because gravity acts through sin(phi)"), line
    for text in (line,):  # at most one level of parentheses
        assert not re.search(r"\([^)]*\(", text), text
    proc = fpend_in_process("modes", "one.toml", cwd=tmp_path)
    assert one_line(proc.stderr).startswith("modes: 1 mode, ")


def test_all_config_errors_at_once(tmp_path):
    text = edit("mass = 1.0", "mass = -1.0").replace('kind = "spring"', 'kind = "sprng"').replace("dt = 0.01", "dt = 0")
    (tmp_path / "cfg.toml").write_text(text)
    proc = fpend_in_process("simulate", "cfg.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    expected = [(line_of(text, "mass = -1.0"), "system.mass"), (line_of(text, 'kind = "sprng"'), "element.0.kind"),
                (line_of(text, "dt = 0"), "solve.dt")]
    assert len(lines) == len(expected), proc.stderr
    for line, (number, key) in zip(lines, expected):
        assert line.startswith(f"fpend: error: cfg.toml:{number}: {key}: "), line
    assert "did you mean 'spring'?" in lines[1]
    assert files_in(tmp_path) == {"cfg.toml"}
    proc = fpend_in_process("validate", "cfg.toml", "--json", cwd=tmp_path)
    summary = json.loads(proc.stdout)
    assert summary["exit_status"] == 2 and len(summary["errors"]) == 3 and summary["error"] == summary["errors"][0]


def test_surface_of_a_nonlinear_model_names_the_key(tmp_path):
    config = Path(__file__).resolve().parents[1] / "configs" / "surface_ratio_1.toml"
    proc = fpend_in_process("surface", str(config), "-o", "s.h5", "--set", "system.gravity_model=exact", cwd=tmp_path)
    assert proc.returncode == 2
    line = one_line(proc.stderr)
    assert "--set system.gravity_model:" in line and 'gravity_model = "linear"' in line
    assert "backend" not in line  # another back end would not make surfaces
    assert files_in(tmp_path) == set()


def test_full_history_warns_with_its_cost(tmp_path):
    text = BASE + '\n[[element]]\nkind = "creep"\narm = 1.0\nc_alpha = 1.0\nalpha = 0.5\n'
    (tmp_path / "cfg.toml").write_text(text.replace("t_end = 0.2", "t_end = 100.0"))
    proc = fpend_in_process("validate", "cfg.toml", "--set", "solve.history=full", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    [note] = [line for line in proc.stdout.splitlines() if "history" in line and "note:" in line]
    assert "10000 steps" in note and "5e+07 history terms" in note and "estimated" in note
    quiet = fpend_in_process("validate", "cfg.toml", "--set", "solve.history=soe", cwd=tmp_path)
    assert "history =" not in quiet.stdout


# ---------------------------------------------------------------------------- failures keep old files


def test_existing_output_untouched_by_failures(tmp_path):
    (tmp_path / "cfg.toml").write_text(BASE)
    (tmp_path / "bad.toml").write_text(edit("mass = 1.0", "mass = -1.0"))
    (tmp_path / "divergent.toml").write_text(DIVERGENT)
    proc = fpend_in_process("simulate", "cfg.toml", "-o", "out.h5", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    before = (tmp_path / "out.h5").read_bytes()
    for args, status in [
        (["simulate", "bad.toml", "-o", "out.h5"], 2),
        (["simulate", "cfg.toml", "-o", "out.h5", "--set", "solve.dt=0"], 2),
        (["modes", "bad.toml", "-o", "out.h5"], 2),
        (["simulate", "divergent.toml", "-o", "out.h5"], 3),  # fails after the file was opened
    ]:
        proc = fpend_in_process(*args, cwd=tmp_path)
        assert proc.returncode == status, (args, proc.stderr)
        one_line(proc.stderr)
        assert (tmp_path / "out.h5").read_bytes() == before, args
        assert files_in(tmp_path) == {"cfg.toml", "bad.toml", "divergent.toml", "out.h5"}


def test_divergence_exits_3(tmp_path):
    (tmp_path / "divergent.toml").write_text(DIVERGENT)
    proc = fpend_cmd("simulate", "divergent.toml", cwd=tmp_path)
    assert proc.returncode == 3, (proc.returncode, proc.stderr)
    message = one_line(proc.stderr)
    match = re.search(r"t = ([0-9.eE+-]+) ?s", message)
    assert match, message
    assert 0.0 < float(match.group(1)) < 10.0
    assert proc.stdout == ""
    assert files_in(tmp_path) == {"divergent.toml"}


# ---------------------------------------------------------------------------- Ctrl-C


LONG = """\
[system]
pendula = 3
gravity = 9.81
gravity_model = "exact"

[[element]]
kind = "spring"
arm = 0.5
stiffness = 2.0

[initial]
angle = [0.3, 0.0, -0.2]

[solve]
backend = "timestep"
t_end = 1e6
dt = 1e-3
output_dt = 1.0
"""


def test_ctrl_c(tmp_path):
    (tmp_path / "long.toml").write_text(LONG)
    env = {**os.environ, "MPLBACKEND": "Agg"}

    def default_sigint():  # as in a terminal, whatever the test runner's parent ignored
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen(
        [sys.executable, "-m", "fpend", "simulate", "long.toml", "-o", "long.h5"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True, preexec_fn=default_sigint,
    )
    try:
        # wait until the run is under way: its temporary output file exists
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and proc.poll() is None:
            if any(".tmp" in name for name in files_in(tmp_path)):
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        assert any(".tmp" in name for name in files_in(tmp_path)), files_in(tmp_path)
        time.sleep(1.5)
        assert proc.poll() is None
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=10)
        waited = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, (proc.returncode, stderr)
    assert waited < 5.0
    message = one_line(stderr)
    assert "interrupt" in message.lower()
    assert files_in(tmp_path) == {"long.toml"}  # neither output nor temporary file


# ---------------------------------------------------------------------------- plot


def test_modes_then_plot(tmp_path):
    (tmp_path / "cfg.toml").write_text(BASE)
    proc = fpend_in_process("modes", "cfg.toml", "-o", "modes.h5", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # --quiet
    with h5py.File(tmp_path / "modes.h5", "r") as f:
        # 2 pendula, free: w0t^2 = 9.81, w0t^2 + 2 w0cT^2 with w0cT^2 = 4
        np.testing.assert_allclose(f["modes/frequency"][()], np.sqrt([9.81, 9.81 + 8.0]), rtol=1e-12)
    check_layout(tmp_path / "modes.h5")
    proc = fpend_in_process("plot", "modes.h5", "-o", "modes.png", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    data = (tmp_path / "modes.png").read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 1000
    assert files_in(tmp_path) == {"cfg.toml", "modes.h5", "modes.png"}


def test_plot_missing_file(tmp_path):
    proc = fpend_in_process("plot", "missing.h5", cwd=tmp_path)
    assert proc.returncode == 2
    message = one_line(proc.stderr)
    assert "missing.h5" in message
    assert proc.stdout == ""
    assert files_in(tmp_path) == set()


def test_plot_trajectory_png_and_bad_suffix(tmp_path):
    (tmp_path / "cfg.toml").write_text(BASE)
    assert fpend_in_process("simulate", "cfg.toml", "--quiet", cwd=tmp_path).returncode == 0
    proc = fpend_in_process("plot", "cfg.h5", "-o", "fig.jpg", cwd=tmp_path)
    assert proc.returncode == 2
    assert "fig.jpg" in one_line(proc.stderr)
    assert files_in(tmp_path) == {"cfg.toml", "cfg.h5"}
    proc = fpend_in_process("plot", "cfg.h5", "--quiet", cwd=tmp_path)  # default: FILE.png
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "cfg.png").read_bytes().startswith(b"\x89PNG")
    assert files_in(tmp_path) == {"cfg.toml", "cfg.h5", "cfg.png"}


def test_plot_not_an_fpend_file(tmp_path):
    (tmp_path / "junk.h5").write_text("not hdf5 at all\n")
    proc = fpend_cmd("plot", "junk.h5", "-o", "junk.png", cwd=tmp_path)
    assert proc.returncode == 2
    message = one_line(proc.stderr)
    assert "junk.h5" in message
    assert files_in(tmp_path) == {"junk.h5"}
