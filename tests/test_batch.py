"""Batch shell runs: `fpend simulate a.toml b.toml ...` runs several configs in one process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py

from test_cli import fpend_in_process
from test_sweep import CHAIN, DIVERGENT


def fpend_cmd(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("FPEND_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "fpend", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300, env=env)


def test_several_configs_in_one_process(tmp_path):
    (tmp_path / "a.toml").write_text(CHAIN)
    (tmp_path / "b.toml").write_text(CHAIN.replace("stiffness = 2.0", "stiffness = 3.0"))
    (tmp_path / "div.toml").write_text(DIVERGENT.replace("cubic = 0.0", "cubic = -1.0"))
    proc = fpend_cmd("simulate", "a.toml", "div.toml", "b.toml", "--json", cwd=tmp_path)
    assert proc.returncode == 3  # the first failure's status; the config after it still ran
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [d.get("output") for d in lines] == ["a.h5", None, "b.h5"] and lines[1]["exit_status"] == 3
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    # the single run to compare with: in-process (the batch above is the process under test)
    assert fpend_in_process("simulate", "b.toml", "-o", "single.h5", "-q", cwd=tmp_path).returncode == 0
    with h5py.File(tmp_path / "b.h5", "r") as batch, h5py.File(tmp_path / "single.h5", "r") as single:
        assert batch["trajectory/angle"][()].tobytes() == single["trajectory/angle"][()].tobytes()
    assert not (tmp_path / "div.h5").exists()


def test_one_output_name_for_several_configs_is_refused(tmp_path):
    (tmp_path / "a.toml").write_text(CHAIN)
    (tmp_path / "b.toml").write_text(CHAIN)
    proc = fpend_in_process("modes", "a.toml", "b.toml", "-o", "x.h5", cwd=tmp_path)
    assert proc.returncode == 2 and "-o names one output file" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.toml", "b.toml"]
    proc = fpend_in_process("validate", "a.toml", "b.toml", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.count(": valid") == 2
