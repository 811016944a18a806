"""A sweep of a network with named massless nodes (docs/MODEL.md §5): the node names are a text
coordinate of `/trajectory`, which the sweep file reads back as bytes; every point must still fit
the layout (each point used to fail with "its /trajectory/node differs from the sweep's")."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
from test_sweep import fpend_cmd

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "network_fig2_nodes.toml"


def test_a_sweep_of_named_nodes_runs_every_point_as_its_single_run(tmp_path):
    (tmp_path / "net.toml").write_text(CONFIG.read_text())
    short = ("--set", "solve.t_end=1.0")
    swept = fpend_cmd("sweep", "net.toml", *short, "--values", "element.1.stiffness=20,40", "--workers", "1",
                      "-o", "s.h5", cwd=tmp_path)
    assert swept.returncode == 0, swept.stderr
    single = fpend_cmd("simulate", "net.toml", *short, "--set", "element.1.stiffness=40", "-q", "-o", "one.h5",
                       cwd=tmp_path)
    assert single.returncode == 0, single.stderr
    with h5py.File(tmp_path / "s.h5") as sweep, h5py.File(tmp_path / "one.h5") as one:
        assert sweep["sweep/status"][()].tolist() == [0, 0], sweep["sweep/message"][()]
        assert sweep["trajectory/node"].asstr()[()].tolist() == one["trajectory/node"].asstr()[()].tolist() == ["a", "b"]
        for name in ("angle", "angular_velocity", "node_displacement"):
            assert np.array_equal(sweep[f"trajectory/{name}"][1], one[f"trajectory/{name}"][()]), name
        assert not np.array_equal(sweep["trajectory/node_displacement"][0], sweep["trajectory/node_displacement"][1])
