"""`fpend surface` on the sweep machinery (README.md, "Sweeps"): one point per alpha, the same bits
in this process, on a pool of workers and as the direct series evaluation of docs/MODEL.md §4."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from fpend import api
from fpend.backends import series
from fpend.backends.grid import output_times
from fpend.sweep import executors

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "surface_ratio_1by16.toml"
SHORT = ["surface.alphas=[0.0, 0.3, 0.7, 1.0]", "solve.t_end=4", "solve.output_dt=0.1"]


def _read(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        return {name: f["surface"][name][()] for name in ("alpha", "time", "T1", "T1tilde")}


def test_rows_are_points_with_the_bits_of_the_direct_series(tmp_path):
    run = api.load(CONFIG, SHORT)
    summary = api.surface(run, tmp_path / "s.h5")
    got = _read(tmp_path / "s.h5")
    plan = series.decompose(run.model)
    index = int(np.flatnonzero(plan.a > 0)[0])
    a, b = float(plan.a[index]), float(plan.b[index])
    times = output_times(run.config.solve.t_end, run.config.solve.output_step)
    t1, t1tilde = series.creep_mode_surface(got["alpha"], a / b, times, b, run.config.solve.tolerance,
                                            derivative=plan.derivative)
    assert got["T1"].tobytes() == t1.tobytes() and got["T1tilde"].tobytes() == t1tilde.tobytes()
    assert summary.counters["alphas"] == 4 and summary.solve_seconds > 0
    # alpha = 0: the oscillator of stiffness a + b (docs/MODEL.md §4), T1 = cos(sqrt(a + b) t)
    assert np.max(np.abs(got["T1"][0] - np.cos(np.sqrt(a + b) * times))) < 1e-10


def test_two_workers_give_the_same_file_bits(tmp_path):
    sets = [arg for item in SHORT for arg in ("--set", item)]
    for name, extra in (("one.h5", []), ("two.h5", ["--workers", "2"])):
        proc = subprocess.run([sys.executable, "-m", "fpend", "surface", str(CONFIG), *sets, *extra, "-q", "-o", name],
                              cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
    one, two = _read(tmp_path / "one.h5"), _read(tmp_path / "two.h5")
    for name in one:
        assert one[name].tobytes() == two[name].tobytes(), name


def test_map_points_yields_in_point_order_whatever_finishes_first():
    class Shuffled(executors.InProcessExecutor):
        def run(self, tasks, window, function=None):
            outcomes = [executors.PointOutcome(t.point, 0, "") for t in tasks]
            yield from reversed(outcomes)

    tasks = [executors.PointTask(k, "", "", (), "surface") for k in range(5)]
    original = executors.InProcessExecutor
    executors.InProcessExecutor = Shuffled
    try:
        assert [o.point for o in executors.map_points(tasks)] == [0, 1, 2, 3, 4]
    finally:
        executors.InProcessExecutor = original


def test_a_failing_row_fails_the_surface_with_its_alpha(tmp_path, monkeypatch):
    run = api.load(CONFIG, SHORT)

    def failing(task):
        return executors.PointOutcome(task.point, 3, "the series did not converge")

    # the pooled route (workers > 1: one sweep point per alpha); in one process rows are streamed
    monkeypatch.setattr(executors, "map_points", lambda tasks, workers: (failing(t) for t in tasks))
    with pytest.raises(api.NumericalError, match=r"did not converge \(surface alpha = 0\)"):
        api.surface(run, tmp_path / "s.h5", workers=2)
    assert not (tmp_path / "s.h5").exists()


def test_sweep_of_surfaces_over_the_kinetic_ratio_holds_each_surface(tmp_path):
    """`fpend sweep --command surface`: every point is a whole surface (its alphas run as points
    inside the worker), the same bits as `fpend surface` of that point alone."""
    sets = [arg for item in SHORT for arg in ("--set", item)]
    proc = subprocess.run([sys.executable, "-m", "fpend", "sweep", str(CONFIG), "--command", "surface",
                           "--values", "element.0.c_alpha=0.0625,1.0", *sets, "--workers", "1", "-q", "-o", "sw.h5"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    single = subprocess.run([sys.executable, "-m", "fpend", "surface", str(CONFIG), *sets, "--set",
                             "element.0.c_alpha=1.0", "-q", "-o", "one.h5"], cwd=tmp_path, capture_output=True,
                            text=True, timeout=600)
    assert single.returncode == 0, single.stderr
    one = _read(tmp_path / "one.h5")
    with h5py.File(tmp_path / "sw.h5", "r") as f:
        assert list(f["sweep/status"][()]) == [0, 0]
        assert f["surface/T1"].shape == (2, 4, one["time"].size)
        assert f["surface/T1"][1].tobytes() == one["T1"].tobytes()
        assert f["surface/T1tilde"][1].tobytes() == one["T1tilde"].tobytes()
        assert list(f["surface/kinetic_ratio"][()]) == pytest.approx([1 / 16, 1.0], rel=1e-12)
