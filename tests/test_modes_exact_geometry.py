"""`fpend modes` of exact element geometry: the modes of the linearization about rest
(docs/MODEL.md §5), checked against the nonlinear exact-geometry time stepper at a small amplitude
(an independent route: the true attachment lines, exact gravity, nothing linearized), and the
refusal of elements stretched at rest (their geometric stiffness is not linearized)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from fpend.api import Run, compute_modes, solve_trajectory
from fpend.config import parse_config_text
from fpend.errors import ConfigError
from fpend.model import build_model

# unequal masses, lengths and arms: no symmetry makes the shapes trivial
CHAIN = """
[system]
pendula = 3
mass = [1.0, 1.3, 0.8]
length = [1.0, 0.9, 1.2]
gravity = 9.81
geometry = "exact"
pivot_spacing = 0.7
[[element]]
kind = "spring"
arm = 0.6
stiffness = 12.0
[[element]]
kind = "spring"
arm = 0.4
stiffness = 9.0
links = [[0, 1]]
{rest}
[initial]
angle = {angle}
[solve]
backend = "timestep"
t_end = {t_end}
dt = 5e-4
output_dt = 0.01
"""


def _run(text: str) -> Run:
    loaded = parse_config_text(text, "<test>")
    return Run(loaded, build_model(loaded.config))


def test_a_mode_started_small_swings_at_its_frequency_in_the_exact_stepper():
    modes = compute_modes(_run(CHAIN.format(rest="", angle="[0.0, 0.0, 0.0]", t_end=1.0)))
    for index in range(3):
        omega, shape = float(modes.frequency[index]), np.asarray(modes.shape[index], dtype=float)
        amplitude = 1e-4 / np.max(np.abs(shape))
        period = 2 * np.pi / omega
        text = CHAIN.format(rest="", angle="[" + ", ".join(repr(float(a)) for a in amplitude * shape) + "]", t_end=round(3 * period, 2))
        traj = solve_trajectory(_run(text))
        expected = np.cos(omega * traj.time)[:, None] * (amplitude * shape)[None, :]
        # a linear mode stays in its shape at its frequency; the exact model departs by O(amplitude^2)
        # and the step by a phase error (omega dt)^2 omega t / 12 (below 1e-5 here): both far below 1e-4
        assert np.max(np.abs(traj.angle - expected)) < 1e-4 * np.max(np.abs(amplitude * shape)), index


def test_modes_of_exact_geometry_through_the_command_line(tmp_path):
    config = tmp_path / "exact.toml"
    config.write_text(CHAIN.format(rest="", angle="[0.1, 0.0, 0.0]", t_end=1.0))
    out = subprocess.run([sys.executable, "-m", "fpend", "modes", str(config), "-o", str(tmp_path / "m.h5"), "-q"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "m.h5").exists()


def test_an_element_stretched_at_rest_is_refused_by_name():
    text = CHAIN.format(rest="rest_length = 0.3", angle="[0.0, 0.0, 0.0]", t_end=1.0)
    with pytest.raises(ConfigError) as err:
        compute_modes(_run(text))
    message = str(err.value)
    assert "element.1.rest_length" in message and "stretched" in message and "\n" not in message
