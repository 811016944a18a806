"""`solve.accuracy` on models with massless nodes (docs/NUMERICS.md, "Accuracy on request"): the
controlled time stepper meets the bound against the N1-N3 references (angles and node
displacement), the node displacements being coordinates of the Romberg estimate like the angles."""

from __future__ import annotations

import numpy as np
import pytest

from fpend.api import Run, solve_trajectory
from fpend.config import parse_config_text
from fpend.model import build_model

from networks_cases import config_text, load_case

BOUND = 1e-7  # rad (and m for the node displacement: h = 1 m or less in these cases)


def _errors(name: str, t_end: float) -> tuple[float, float]:
    """Largest angle error and largest node-displacement error of a controlled run."""
    case = load_case(name)
    text = config_text(case, t_end, 1e-3).replace("dt = 0.001\n", f"accuracy = {BOUND!r}\n")
    loaded = parse_config_text(text, "<test>", ())
    traj = solve_trajectory(Run(loaded, build_model(loaded.config)))
    rows = len(traj.time)
    angle = float(np.max(np.abs(traj.angle - case.arrays["q"][:rows])))
    node = float(np.max(np.abs(traj.node_displacement[:, 0] - case.node_displacement[:rows])))
    return angle, node


def _check(name: str, t_end: float) -> None:
    angle, node = _errors(name, t_end)
    assert angle <= BOUND
    assert node <= BOUND


def test_accuracy_with_a_hereditary_node_angles():
    angle, _ = _errors("N2_1", 6.0)
    assert angle <= BOUND


def test_accuracy_with_a_hereditary_node_displacement():
    """The node's start transient peaks at the first output row: every level of the controller
    keeps the first outputs with massless nodes (accuracy.KEEP_FIRST_ROWS), so it is estimated."""
    _, node = _errors("N2_1", 6.0)
    assert node <= BOUND


@pytest.mark.slow
@pytest.mark.parametrize("name", ["N1_1", "N3_2"])
def test_accuracy_with_a_creep_node(name):
    """Creep at a node (graded start r = 2/alpha): about a minute each under load."""
    _check(name, 6.0)
