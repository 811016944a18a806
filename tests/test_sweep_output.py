"""`fpend sweep`'s output name (the output policy of fpend/outputs.py) and the warnings of its points."""

from __future__ import annotations

import json

import h5py
import pytest

from test_sweep import CHAIN, fpend_cmd


@pytest.fixture
def chain(tmp_path):
    path = tmp_path / "chain.toml"
    path.write_text(CHAIN)
    return path


@pytest.mark.parametrize("target", ["out/", "folder"])
def test_a_folder_as_output_is_refused_before_any_work(chain, tmp_path, target):
    (tmp_path / "folder").mkdir()
    proc = fpend_cmd("sweep", "chain.toml", "--values", "element.0.stiffness=1,2", "--workers", "1", "-o", target,
                     cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "folder" in lines[0] and lines[0].startswith("fpend: error: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chain.toml", "folder"]  # nothing written
    assert not any((tmp_path / "folder").iterdir())


def test_the_config_itself_is_refused_as_output(chain, tmp_path):
    proc = fpend_cmd("sweep", "chain.toml", "--values", "element.0.stiffness=1,2", "-o", "chain.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "the config" in proc.stderr
    assert chain.read_text() == CHAIN


def test_point_warnings_reach_the_summary_stderr_and_the_file(chain, tmp_path):
    """A fixed dt that is probably too coarse warns in a single run (README.md, "Accuracy"); in a
    sweep the warning names its point, is listed in the --json summary and kept per point."""
    text = CHAIN.replace('gravity_model = "exact"', 'gravity_model = "linear"').replace("t_end = 0.25", "t_end = 20.0")
    text = text.replace("output_dt = 0.05", "output_dt = 0.1")
    chain.write_text(text)
    single = fpend_cmd("simulate", "chain.toml", "--set", "solve.dt=0.05", "-q", "-o", "one.h5", "--json", cwd=tmp_path)
    assert single.returncode == 0, single.stderr
    expected = json.loads(single.stdout)["warnings"]
    assert len(expected) == 1
    proc = fpend_cmd("sweep", "chain.toml", "--values", "solve.dt=0.001,0.05", "--workers", "1", "--json", "-o", "s.h5",
                     cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["warned_points"] == 1
    assert summary["warnings"] == [f"sweep point 2 of 2 (solve.dt=0.05): {expected[0]}"]
    assert f"fpend: warning: sweep point 2 of 2 (solve.dt=0.05): {expected[0]}" in proc.stderr
    with h5py.File(tmp_path / "s.h5", "r") as f:
        stored = [v.decode() for v in f["sweep/warnings"][()]]
        assert stored == ["", expected[0]]
        assert [v.decode() for v in f["sweep/message"][()]] == ["", ""]  # a warning is no failure


def test_batch_warnings_name_their_config(chain, tmp_path):
    text = CHAIN.replace('gravity_model = "exact"', 'gravity_model = "linear"').replace("t_end = 0.25", "t_end = 20.0")
    (tmp_path / "coarse.toml").write_text(text.replace("dt = 0.01", "dt = 0.05").replace("output_dt = 0.05", "output_dt = 0.1"))
    proc = fpend_cmd("simulate", "chain.toml", "coarse.toml", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if line.startswith("fpend: warning:")]
    assert len(warnings) == 1 and warnings[0].startswith("fpend: warning: coarse.toml: solve.dt = 0.05 s")
