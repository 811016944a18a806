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


def _check(name: str, t_end: float) -> None:
    case = load_case(name)
    text = config_text(case, t_end, 1e-3).replace("dt = 0.001\n", f"accuracy = {BOUND!r}\n")
    loaded = parse_config_text(text, "<test>", ())
    traj = solve_trajectory(Run(loaded, build_model(loaded.config)))
    rows = len(traj.time)
    assert np.max(np.abs(traj.angle - case.arrays["q"][:rows])) <= BOUND
    assert np.max(np.abs(traj.node_displacement[:, 0] - case.node_displacement[:rows])) <= BOUND


def test_accuracy_with_a_hereditary_node():
    _check("N2_1", 6.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["N1_1", "N3_2"])
def test_accuracy_with_a_creep_node(name):
    """Creep at a node (graded start r = 2/alpha): about a minute each under load."""
    _check(name, 6.0)
