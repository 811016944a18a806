"""`fpend modes` for dissipative models: principal-sheet roots per mode (docs/MODEL.md §4) against
tests/data/reference/E_table.json, and the assignment of roots to elastic modes."""

from __future__ import annotations

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from reference import REFERENCE_DIR as REFERENCE


def _table() -> list[dict]:
    return json.loads((REFERENCE / "E_table.json").read_text())


ONE_PENDULUM = """
[system]
pendula = 1
ends = "fixed-free"
gravity = {b}
gravity_model = "linear"
[[element]]
kind = "creep"
arm = 1.0
c_alpha = {a}
alpha = {alpha}
[initial]
angle = [1.0]
[solve]
t_end = 1.0
tolerance = 1e-12
"""


def test_damped_frequencies_and_decay_rates_match_e_table(tmp_path):
    """phi'' + a D^alpha phi + b phi = 0 for every (a/b, alpha) of the table: to 1e-10; and the
    creeping part of T1 at t = 0+ (phi0 = 1 start)."""
    from typer.testing import CliRunner

    from fpend.cli import app

    for index, row in enumerate(_table()):
        cfg = tmp_path / "e.toml"
        cfg.write_text(ONE_PENDULUM.format(a=row["a"], b=row["b"], alpha=row["alpha"]))
        args = ["modes", str(cfg), "-o", str(tmp_path / "e.h5"), "-q"]
        if index == 0:  # the first row as a user runs it, the rest in-process (same command, no start-up)
            out = subprocess.run([sys.executable, "-m", "fpend", *args], capture_output=True, text=True)
            assert out.returncode == 0, out.stderr
        else:
            result = CliRunner().invoke(app, args)
            assert result.exit_code == 0, result.output
        with h5py.File(tmp_path / "e.h5") as f:
            modes = f["modes"]
            assert modes["damped_frequency"][0] == pytest.approx(row["damped_frequency"], rel=1e-10, abs=1e-12)
            assert modes["decay_rate"][0] == pytest.approx(row["decay_rate"], rel=1e-10, abs=1e-12)
            assert modes["damping_ratio"][0] == pytest.approx(row["damping_ratio"], rel=1e-10, abs=1e-12)
            assert modes["log_decrement"][0] == pytest.approx(row["log_decrement"], rel=1e-10, abs=1e-12)
            assert modes["creep_part"][0] == pytest.approx(row["T1_creep_part_at_0"], rel=1e-8, abs=1e-12)
            assert modes["frequency"][0] == pytest.approx(np.sqrt(row["b"]), rel=1e-14)


def test_roots_go_to_the_mode_they_belong_to(tmp_path):
    """Creep double pendulum (docs/MODEL.md §4): the in-phase mode never stretches the link and keeps
    omega = w0t undamped; the out-of-phase mode is the creep oscillator a = 2 w0a^2, b = w0t^2 + 2 w00^2."""
    from fpend.api import Run, compute_modes
    from fpend.config import parse_config_text
    from fpend.model import build_model

    text = (
        "[system]\npendula = 2\ngravity = 1.0\ngravity_model = \"linear\"\n"
        "[[element]]\nkind = \"spring\"\narm = 1.0\nstiffness = 0.25\n"
        "[[element]]\nkind = \"creep\"\narm = 1.0\nc_alpha = 0.5\nalpha = 0.5\n"
        "[solve]\nt_end = 1.0\ntolerance = 1e-12\n"
    )
    loaded = parse_config_text(text, "<test>")
    modes = compute_modes(Run(loaded, build_model(loaded.config)))
    assert modes.extra["damped_frequency"].values[0] == pytest.approx(1.0, rel=1e-12)
    assert modes.extra["decay_rate"].values[0] == pytest.approx(0.0, abs=1e-12)
    # mode 2: p^2 + a p^(1/2) + b = 0, a = 1, b = 1.5; with s = p^(1/2): s^4 + a s + b = 0
    s = np.roots([1.0, 0.0, 0.0, 1.0, 1.5])
    p = s[np.abs(np.angle(s)) < np.pi / 2] ** 2
    p = p[np.argmax(p.imag)]
    assert modes.extra["damped_frequency"].values[1] == pytest.approx(p.imag, rel=1e-10)
    assert modes.extra["decay_rate"].values[1] == pytest.approx(-p.real, rel=1e-10)
