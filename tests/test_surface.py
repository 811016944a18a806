"""Creep-mode surfaces (`fpend surface`, docs/MODEL.md §4, [H1]'s Figs. 4-5) and the series back end
through the CLI, against tests/data/reference."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
from reference import REFERENCE_DIR as REFERENCE
from test_cli import fpend_in_process

CONFIGS = REPO / "configs"


def fpend(*args: str, cwd: Path):
    """``fpend ARGS`` in-process (the typer app, in folder ``cwd``): these tests are about the
    surfaces, the series back end and their files; the process is tests/test_cli.py's subject."""
    return fpend_in_process(*args, cwd=cwd)


@pytest.mark.parametrize("ratio", ["1", "1by16", "1by9", "9"])
def test_shipped_surface_configs(ratio, tmp_path):
    """Each of [H1]'s four kinetic ratios has a config that writes a (alpha, time) surface."""
    out = tmp_path / "s.h5"
    run = fpend("surface", str(CONFIGS / f"surface_ratio_{ratio}.toml"), "-o", str(out), "--quiet", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    with h5py.File(out) as f:
        group = f["surface"]
        alphas = group["alpha"][:]
        assert alphas[0] == 0.0 and alphas[-1] == 1.0
        assert group["T1"].shape == (len(alphas), len(group["time"]))
        expected = {"1": 1.0, "1by16": 1 / 16, "1by9": 1 / 9, "9": 9.0}[ratio]
        assert group.attrs["kinetic_ratio"] == pytest.approx(expected, rel=1e-12)
        t1 = group["T1"][:]
        t = group["time"][:]
        # alpha = 0 end: the oscillator of stiffness a + b (RL): cos(sqrt(a + b) t)
        assert np.max(np.abs(t1[0] - np.cos(np.sqrt(1 + expected) * t))) < 1e-10


def _reference(name: str):
    return json.loads((REFERENCE / f"{name}.json").read_text()), np.load(REFERENCE / f"{name}.npz")


def test_surface_rows_match_reference_creeping_modes(tmp_path):
    """Rows alpha = 0.1 and 0.5 of the a/b = 1/16 surface are the reference T1, T1~ (to 1e-10)."""
    cases = [_reference("A_r1by16_al0.10"), _reference("A_r1by16_al0.50")]
    out = tmp_path / "s.h5"
    run = fpend(
        "surface", str(CONFIGS / "surface_ratio_1by16.toml"), "-o", str(out), "--quiet",
        "--set", "surface.alphas=[0.1, 0.5]", "--set", "solve.t_end=50", "--set", "solve.output_dt=0.025",
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    with h5py.File(out) as f:
        t1, t1tilde, time = f["surface/T1"][:], f["surface/T1tilde"][:], f["surface/time"][:]
    for row, (meta, data) in enumerate(cases):
        assert meta["parameters"]["a"] / meta["parameters"]["b"] == pytest.approx(1 / 16)
        assert np.allclose(time, data["t"], rtol=0, atol=1e-12)
        assert np.max(np.abs(t1[row] - data["T1"])) < 1e-10
        assert np.max(np.abs(t1tilde[row] - data["T1tilde"])) < 1e-10


def test_simulate_series_backend_writes_creeping_modes(tmp_path):
    """`simulate` with backend = "series" on the creep double pendulum: trajectory and /series."""
    meta, data = _reference("B_1")
    p = meta["parameters"]
    cfg = tmp_path / "b.toml"
    cfg.write_text(
        f"[system]\npendula = 2\ngravity = {p['w2']}\ngravity_model = \"linear\"\n"
        f"[[element]]\nkind = \"spring\"\narm = 1.0\nstiffness = {p['omega002']}\n"
        f"[[element]]\nkind = \"creep\"\narm = 1.0\nc_alpha = {p['a']}\nalpha = {p['alpha']}\n"
        f"[initial]\nangle = {meta['initial_conditions']['q0']}\nvelocity = {meta['initial_conditions']['v0']}\n"
        f"[solve]\nbackend = \"series\"\nt_end = {meta['time_grid']['T']}\noutput_dt = {meta['time_grid']['dt']}\n"
    )
    run = fpend("simulate", str(cfg), "--quiet", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    with h5py.File(tmp_path / "b.h5") as f:
        assert f.attrs["backend"] == "series"
        q = f["trajectory/angle"][:]
        assert np.max(np.abs(q - data["q"])) <= 1e-10 * np.max(np.abs(data["q"]))
        assert f["series/T1"].shape == (2, len(data["t"]))
        # mode 1 (in phase) never stretches the link: a = 0, a harmonic at w0t
        assert f["series/a"][0] == 0.0
        assert np.max(np.abs(f["series/T1"][0] - np.cos(np.sqrt(p["w2"]) * data["t"]))) < 1e-10
    drawn = fpend("plot", str(tmp_path / "b.h5"), "-o", str(tmp_path / "b.png"), cwd=tmp_path)
    assert drawn.returncode == 0, drawn.stderr
    assert (tmp_path / "b.png").stat().st_size > 10_000


def test_series_refusal_is_a_config_error(tmp_path):
    run = fpend("simulate", str(CONFIGS / "damped_chain_walls.toml"), "-o", str(tmp_path / "x.h5"),
                "--set", "solve.backend=series", cwd=tmp_path)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "solve.backend" in lines[0] and "timestep" in lines[0]
    assert not (tmp_path / "x.h5").exists()
