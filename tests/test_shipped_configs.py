"""Every shipped config through `validate` and `modes` as a user runs them: exit 0, or a clean
refusal (exit 2, one line) where the command does not apply; never an internal error (exit 1)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from fpend.cli import app

CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.toml"))


def test_the_shipped_configs_are_there():
    assert len(CONFIGS) >= 10


@pytest.mark.parametrize("config", CONFIGS, ids=[c.stem for c in CONFIGS])
def test_validate_and_modes_of_every_shipped_config(config, tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["validate", str(config)])
    assert result.exit_code == 0, result.output
    out = tmp_path / "modes.h5"
    result = runner.invoke(app, ["modes", str(config), "-o", str(out), "-q"])
    assert result.exit_code in (0, 2), result.output
    if result.exit_code == 0:
        assert out.exists()
    else:
        assert not out.exists() and len(result.output.strip().splitlines()) == 1, result.output
