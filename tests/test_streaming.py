"""Streaming (issue 14): the modal and series routes hand their rows over in bounded chunks, with
the values of the one-shot solve (up to rounding for modal; bit for bit for the series' mode
functions), and /series and /surface are written piece by piece with the values of one piece; the
chunked output grid is the output grid bit for bit."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from fpend.api import load, stepper_options
from fpend.backends import ModalBackend
from fpend.backends.grid import (OutputGrid, output_count, output_time_chunks, output_times, sample_output_times,
                                 step_segments)
from fpend.backends import laplace, series
from fpend.cli import app
from test_cli import BASE


@pytest.mark.parametrize("t_end, output_dt", [(1.0, 0.1), (1.05, 0.1), (1e-11, 0.05), (0.3, 0.1), (7.0, 1.0)])
def test_chunked_grid_is_the_grid(t_end, output_dt):
    whole = output_times(t_end, output_dt)
    assert output_count(t_end, output_dt) == len(whole)
    for rows in (1, 2, 3, 64):
        chunks = list(output_time_chunks(t_end, output_dt, rows))
        assert max(len(c) for c in chunks) <= rows
        assert np.array_equal(np.concatenate(chunks), whole)
    assert whole[0] == 0.0 and whole[-1] == t_end


def test_sample_of_a_long_grid_keeps_its_ends():
    sample = sample_output_times(2e5, 1e-2, limit=1000)
    assert sample[0] == 0.0 and sample[1] == 1e-2 and sample[-1] == 2e5 and len(sample) < 2500
    assert np.all(np.diff(sample) > 0)


CREEP = BASE.replace('kind = "spring"\narm = 1.0\nstiffness = 4.0',
                     'kind = "creep"\narm = 1.0\nc_alpha = 1.0\nalpha = 0.5').replace("t_end = 0.2", "t_end = 3.0")


@pytest.mark.parametrize("text", [BASE.replace("t_end = 0.2", "t_end = 3.0"), CREEP])
def test_modal_route_streams_the_one_shot_values(text):
    run = load(text, overrides=["solve.backend=modal"])
    backend = ModalBackend(run.model, stepper_options(run))
    backend.chunk_rows = 7
    chunks = []
    backend.simulate(lambda t, q, v: chunks.append((t, q, v)))
    assert max(len(c[0]) for c in chunks) <= 7 and len(chunks) > 10
    times = output_times(run.config.solve.t_end, run.config.solve.output_step)
    q, v = laplace.solve(laplace.linear_system(run.model), times, run.config.solve.tolerance)
    assert np.array_equal(np.concatenate([c[0] for c in chunks]), times)
    # the same terms summed; only BLAS blocking of the (rows x terms) products differs: rounding
    assert np.max(np.abs(np.concatenate([c[1] for c in chunks]) - q)) <= 1e-14
    assert np.max(np.abs(np.concatenate([c[2] for c in chunks]) - v)) <= 1e-13


@pytest.mark.parametrize("t_end, dt, output_dt, layer", [
    (3.0, 0.01, 0.05, None),
    (3.0, 0.01, 0.01, None),
    (2.0, 0.013, 0.05, np.array([0.0, 0.001, 0.004, 0.05, 0.0905, 0.2, 0.5])),  # a layer across chunks
    (0.3, 0.01, 0.1, np.array([0.0, 0.01, 0.1, 0.35])),  # a layer beyond t_end, one equal to an output
])
def test_stepper_plan_streams_the_same_segments(t_end, dt, output_dt, layer):
    whole = list(step_segments(t_end, dt, output_times(t_end, output_dt), layer))
    for rows in (1, 2, 7, 1000):
        assert list(step_segments(t_end, dt, OutputGrid(t_end, output_dt, rows), layer)) == whole


# ---------------------------------------------------------------------------- series and surface

SURFACE_CONFIG = (Path(__file__).resolve().parents[1] / "configs" / "surface_ratio_1.toml").read_text()
CHAIN = SURFACE_CONFIG.replace("pendula = 1", "pendula = 3").replace('ends = "fixed-free"', 'ends = "free"').replace(
    "angle = [1.0]", "angle = [0.1, 0.0, -0.2]\nvelocity = [0.0, 0.3, 0.0]")


@pytest.mark.parametrize("text", [SURFACE_CONFIG, CHAIN])
def test_series_chunks_are_the_one_shot_solve(text):
    """The anchors of the series walk the chunks as they walked the whole grid: the mode functions
    are the same bit for bit (chunk boundaries fall inside anchors' intervals); q and v are the
    mode shapes times them, equal up to the BLAS blocking of that product."""
    model = load(text).model
    grid = OutputGrid(20.0, 0.05, rows=37)
    chunks = list(series.solve_chunks(model, grid, 1e-10))
    assert len(chunks) == 11 and max(len(c[0]) for c in chunks) == 37
    times = output_times(20.0, 0.05)
    q, v, t1, t1t = series.solve(model, times, 1e-10)
    assert np.array_equal(np.concatenate([c[0] for c in chunks]), times)
    assert np.array_equal(np.concatenate([c[3] for c in chunks], axis=1), t1)
    assert np.array_equal(np.concatenate([c[4] for c in chunks], axis=1), t1t)
    assert np.max(np.abs(np.concatenate([c[1] for c in chunks]) - q)) <= 1e-15
    assert np.max(np.abs(np.concatenate([c[2] for c in chunks]) - v)) <= 1e-15
    assert np.abs(t1).max() > 0.1 and np.abs(q).max() > 0.05  # not a trivially zero solution


def test_surface_rows_are_the_surface():
    alphas = np.array([0.0, 0.3, 0.5, 1.0])  # the closed-form ends and two series rows
    grid = OutputGrid(20.0, 0.05, rows=50)
    times = output_times(20.0, 0.05)
    t1, t1t = series.creep_mode_surface(alphas, 1.0, times)
    got1, got1t = np.full_like(t1, np.nan), np.full_like(t1t, np.nan)
    for i, start, row1, row1t in series.creep_mode_surface_rows(alphas, 1.0, grid):
        assert row1.size <= 50
        got1[i, start:start + row1.size], got1t[i, start:start + row1.size] = row1, row1t
    assert np.array_equal(got1, t1) and np.array_equal(got1t, t1t)


@pytest.mark.parametrize("command, patch", [("simulate", "fpend.backends.SeriesBackend.chunk_rows"),
                                            ("surface", "fpend.api.SURFACE_CHUNK_ROWS")])
def test_streamed_files_equal_whole_ones(tmp_path, monkeypatch, command, patch):
    """/trajectory, /series and /surface written in chunks of 23 rows hold what one chunk writes."""
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(SURFACE_CONFIG.replace("alpha_count = 21", "alpha_count = 3"))
    files = {}
    for rows in (100_000, 23):
        monkeypatch.setattr(patch, rows)
        out = tmp_path / f"{rows}.h5"
        result = CliRunner().invoke(app, [command, str(cfg), "-o", str(out), "-q"])
        assert result.exit_code == 0, result.stderr
        with h5py.File(out) as f:
            files[rows] = {name: f[name][()] for name in ("series/T1", "series/T1tilde", "series/time",
                                                          "trajectory/angle", "surface/T1", "surface/T1tilde",
                                                          "surface/time") if name in f}
            if "surface/T1" in f:  # the time axis has its dimension scale, as write_group attaches it
                assert f["surface/T1"].dims[1][0].name == "/surface/time"
    assert set(files[23]) == set(files[100_000]) and len(files[23]) >= 3
    for name, values in files[100_000].items():
        assert np.array_equal(files[23][name], values), name


def test_streamed_group_refuses_non_finite_values_naming_the_time(tmp_path):
    from fpend.errors import NumericalError
    from fpend.hdf5 import OutputFile
    from fpend.result import Streamed

    with pytest.raises(NumericalError, match=r"not finite \(NaN or inf\) at t = 0.3 s"), \
            OutputFile(tmp_path / "out.h5", "") as out:
        group = out.write_group("surface", {"alpha": (np.array([0.5, 0.7]), "1"), "time": (Streamed(4), "s")},
                                {"T1": (("alpha", "time"), None, "1")})
        group.write("time", 0, np.array([0.0, 0.1, 0.2, 0.3]))
        group.write("T1", 0, np.ones(4), at=(0,))
        group.write("T1", 2, np.array([1.0, np.inf]), at=(1,))
    assert list(tmp_path.iterdir()) == []


def test_series_and_surface_memory_estimates_do_not_grow_with_rows():
    from fpend import resources
    from fpend.config import parse_config_text

    peaks = {}
    for rows in (2e5, 2e7):
        loaded = parse_config_text(SURFACE_CONFIG, "cfg.toml", [f"solve.output_dt={20.0 / (rows - 1)!r}",
                                                                f"solve.dt={20.0 / (rows - 1)!r}"])
        peaks[rows] = (resources.estimate(loaded, "simulate", "series"), resources.estimate(loaded, "surface", "series"))
    for small, large in zip(peaks[2e5], peaks[2e7]):
        assert large.rows > 90 * small.rows and large.file_bytes > 90 * small.file_bytes
        assert large.memory_bytes == small.memory_bytes
