"""Validation that matches the numerics and the resource estimate (README.md, "Limits"; issue 14):
every hostile value and absurd size of the issue is a one-line config error (exit 2) before any
work, located at the key (FILE:LINE, or `--set KEY` for an override); degenerate time grids keep
t = 0 and t_end on every route; a result that is not finite is exit 3, never written."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from fpend import resources
from fpend.cli import app
from fpend.config import parse_config_text
from fpend.errors import ConfigError
from test_cli import BASE

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def refused(text: str, overrides=(), fragment: str = "", command: str = "simulate",
            backend: str = "timestep") -> ConfigError:
    with pytest.raises(ConfigError) as info:
        loaded = parse_config_text(text, "cfg.toml", overrides)
        resources.check(loaded, command, backend)
    lines = str(info.value).splitlines()  # one located line per error (a config may have several)
    assert any(fragment in line for line in lines), str(info.value)
    assert all(line.startswith("cfg.toml") for line in lines), str(info.value)
    return info.value


@pytest.mark.parametrize("override, fragment", [
    ("system.mass=1e308", "system.mass: must be in [1e-09, 1e+09] kg"),
    ("system.length=1e-308", "system.length: must be in [1e-06, 1e+06] m"),
    ("element.0.arm=1e200", "element.0.arm: must be in"),
    ("element.0.stiffness=1e300", "element.0.stiffness: must be in [0, 1e+12]"),
    ("solve.dt=1e-300", "solve.dt: must be in [1e-12, 1e+12] s"),
    ("solve.t_end=1e300", "solve.t_end: must be in"),
    ("solve.t_end=1e-300", "solve.t_end: must be in"),
    ("solve.tolerance=1e-300", "solve.tolerance: must be >= 1e-14"),
    ("system.pendula=10000000", "system.pendula: must be <= 1e+06"),
    ("initial.angle=[1e300, 0.0]", "initial.angle.0: must be <= 1e+06"),
    ('output.file="a\\u0000b.h5"', "output.file: the output contains a NUL character"),
    (f'output.file="{"x" * 300}.h5"', "longer than 255 bytes"),
    ('output.file="results/"', "names a folder"),
    ("system.pendula=" + "9" * 40, "integer with more than 30 digits"),
    ("element.0.links=[[1]]", "must be a pair [i, j], got 1 entry"),
])
def test_values_the_numerics_cannot_use_are_config_errors(override, fragment):
    err = refused(BASE, [override], fragment)
    (line,) = [line for line in str(err).splitlines() if fragment in line]
    assert line.startswith("cfg.toml: --set ")  # an override is blamed on --set, not a file line


CREEP = BASE.replace('kind = "spring"\narm = 1.0\nstiffness = 4.0',
                     'kind = "creep"\narm = 1.0\nc_alpha = 1.0\nalpha = 0.5')
PRONY = BASE + '\n[[element]]\nkind = "hereditary"\narm = 1.0\nstiffness_long = 1.0\nterms = [{stiffness = 1.0, relaxation_time = 1e300}]\n'


@pytest.mark.parametrize("text, override, fragment", [
    (CREEP, "element.0.alpha=0.9999999999999999", "element.0.alpha: must be in [0.001, 1 - 0.001]"),
    (CREEP, "element.0.alpha=5e-324", "element.0.alpha: must be in [0.001, 1 - 0.001]"),
    (CREEP, "element.0.c_alpha=1e308", "element.0.c_alpha: must be in [0, 1e+12]"),
    (PRONY, "solve.backend=modal", "element.1.terms.0.relaxation_time: must be in [1e-12, 1e+12] s"),
])
def test_creep_and_prony_extremes_are_config_errors(text, override, fragment):
    refused(text, [override], fragment)


def test_nesting_and_huge_integers_in_the_file():
    deep = BASE + "x = " + "[" * 900 + "]" * 900 + "\n"
    assert "nested more than 16 levels" in str(refused(deep))
    huge = BASE.replace("pendula = 2", "pendula = " + "9" * 5000)
    assert "more than 4300 digits" in str(refused(huge))
    long_int = BASE.replace("pendula = 2", "pendula = " + "9" * 400)
    err = refused(long_int, fragment="system.pendula: integer with more than 30 digits")
    assert str(err).startswith(f"cfg.toml:{BASE.splitlines().index('pendula = 2') + 1}: system.pendula")


@pytest.mark.parametrize("overrides, fragment", [
    (["solve.t_end=1e9"], "1e+11 steps (limit 1e+10; set by solve.t_end / solve.dt)"),
    (["solve.t_end=1e6", "solve.dt=1e-9", "solve.output_dt=1e-9"], "steps"),
    (["solve.t_end=1000", "solve.dt=1e-12"], "1e+15 steps"),
    (["solve.t_end=1e9", "solve.dt=1e-3", "limits.steps=1e20"], "output rows (limit 1e+09"),
    (["solve.t_end=1e8", "solve.output_dt=0.01", "limits.steps=1e20", "limits.rows=1e20"], "output file (limit"),
    (["system.pendula=100000", "initial.angle=[]", "solve.backend=modal"], "memory (limit 8 GiB; set by system.pendula)"),
])
def test_absurd_sizes_refused_up_front_naming_estimate_and_keys(overrides, fragment):
    text = BASE if "initial.angle=[]" not in overrides else BASE.replace("angle = [0.1, 0.0]", "")
    overrides = [o for o in overrides if o != "initial.angle=[]"]
    backend = "modal" if "solve.backend=modal" in overrides else "timestep"
    err = refused(text, overrides, fragment, backend=backend)
    assert "raise limits." in str(err)


def test_surface_alpha_count_and_modes_sizes():
    surface = (CONFIGS / "surface_ratio_1.toml").read_text()
    refused(surface, ["surface.alpha_count=1000000000"], "surface.alpha_count: must be <= 10000", "surface", "series")
    refused(surface, ["surface.alpha_count=10000", "solve.t_end=1e5"], "output file", "surface", "series")
    text = BASE.replace("angle = [0.1, 0.0]", "")
    refused(text, ["system.pendula=100000"], "memory", "modes", "modal")


def test_limits_are_configurable_and_defaults_stated():
    loaded = parse_config_text(BASE + "\n[limits]\nsteps = 10.0\n", "cfg.toml")
    assert resources.limits(loaded)["steps"] == 10.0
    assert resources.limits(loaded)["rows"] == resources.DEFAULT_LIMITS["rows"]
    with pytest.raises(ConfigError, match="20 steps"):
        resources.check(loaded, "simulate", "timestep")
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for key in resources.DEFAULT_LIMITS:
        assert f"limits.{key}" in readme


# ---------------------------------------------------------------------------- through the CLI


def cli(tmp_path: Path, text: str, *argv: str):
    (tmp_path / "cfg.toml").write_text(text)
    result = CliRunner().invoke(app, [argv[0], str(tmp_path / "cfg.toml"), *argv[1:]])
    return result.exit_code, result.stderr


def test_override_messages_point_at_set(tmp_path):
    code, stderr = cli(tmp_path, BASE, "validate", "--set", "nope.x=1")
    assert code == 2 and len(stderr.splitlines()) == 1
    assert "cfg.toml: --set nope: unknown key 'nope'" in stderr and "expected one of: title, system," in stderr
    code, stderr = cli(tmp_path, BASE, "simulate", "--set", "solve.t_end=1e9", "-o", str(tmp_path / "o.h5"))
    assert code == 2 and len(stderr.splitlines()) == 1 and "--set solve.t_end: the run would need" in stderr
    assert not (tmp_path / "o.h5").exists()


@pytest.mark.parametrize("backend", ["timestep", "modal", "series"])
def test_degenerate_time_grid_keeps_0_and_t_end(tmp_path, backend):
    text = (CONFIGS / "surface_ratio_1.toml").read_text()
    out = tmp_path / "out.h5"
    code, stderr = cli(tmp_path, text, "simulate", "--set", "solve.t_end=1e-11", "--set",
                       f"solve.backend={backend}", "-o", str(out), "-q")
    assert code == 0, stderr
    with h5py.File(out) as f:
        time = f["trajectory/time"][()]
        angle = f["trajectory/angle"][()]
    assert time.tolist() == [0.0, 1e-11]
    assert np.all(np.isfinite(angle))
    assert np.allclose(angle[1], angle[0], atol=1e-12)  # nothing moves in 1e-11 s from rest


def test_non_finite_result_is_exit_3_and_nothing_written(tmp_path):
    from fpend.hdf5 import OutputFile
    from fpend.errors import NumericalError

    target = tmp_path / "out.h5"
    with pytest.raises(NumericalError, match=r"not finite \(NaN or inf\) at t = 0.2 s"):
        with OutputFile(target, "") as out:
            writer = out.trajectory_writer(2)
            writer.append(np.array([0.0, 0.1]), np.zeros((2, 2)), np.zeros((2, 2)))
            writer.append(np.array([0.2]), np.array([[np.nan, 0.0]]), np.zeros((1, 2)))
    with pytest.raises(NumericalError, match="at t = 1 s"):
        with OutputFile(target, "") as out:
            out.write_group("series", {"mode": (np.arange(1, 3), "1"), "time": (np.array([0.0, 1.0]), "s")},
                            {"T1": (("mode", "time"), np.array([[1.0, 0.5], [1.0, np.inf]]), "1")})
    assert list(tmp_path.iterdir()) == []


def test_numpy_warnings_become_one_note_or_nothing(tmp_path, monkeypatch):
    import warnings

    import fpend.api
    import fpend.describe

    real = fpend.describe.describe

    def noisy(*args):
        warnings.warn("overflow encountered in exp", RuntimeWarning)
        warnings.warn("overflow encountered in exp", RuntimeWarning)
        return real(*args)

    monkeypatch.setattr(fpend.describe, "describe", noisy)
    code, stderr = cli(tmp_path, BASE, "validate")
    assert code == 0 and stderr.splitlines() == [
        "fpend: note: numpy reported overflow encountered in exp in intermediate values; "
        "the results written were checked finite"]
    code, stderr = cli(tmp_path, BASE, "validate", "--quiet")
    assert code == 0 and stderr == ""

    def failing(*args, **kwargs):
        warnings.warn("invalid value encountered in divide", RuntimeWarning)
        raise ConfigError("bad", file="cfg.toml", line=1, key="x")

    monkeypatch.setattr(fpend.api, "load", failing)
    code, stderr = cli(tmp_path, BASE, "validate")
    assert code == 2 and stderr.splitlines() == ["fpend: error: cfg.toml:1: x: bad"]


def test_series_cost_refusal_is_located(tmp_path):
    text = (CONFIGS / "surface_ratio_1.toml").read_text()
    code, stderr = cli(tmp_path, text, "simulate", "--set", "solve.t_end=2000", "-o", str(tmp_path / "o.h5"))
    line = text.splitlines().index(next(l for l in text.splitlines() if l.startswith("backend"))) + 1
    assert code == 2 and stderr.splitlines() == [
        stderr.splitlines()[0]] and f"cfg.toml:{line}: solve.backend: series back end: the series would need" in stderr
    assert not (tmp_path / "o.h5").exists()


def test_wall_seconds_refuses_up_front_what_its_steps_alone_exceed():
    err = refused(BASE, ["limits.wall_seconds=60", "solve.t_end=1000", "solve.dt=1e-6", "limits.steps=1e20"],
                  "--set solve.t_end: the run would need 1e+09 steps, at least 100 s (limit limits.wall_seconds = 60 s")
    assert "raise limits.wall_seconds" in str(err)
    # the same run without the limit is refused only by limits.steps, and with a generous one not at all
    loaded = parse_config_text(BASE, "cfg.toml", ["limits.wall_seconds=1000", "solve.t_end=1000", "solve.dt=1e-6",
                                                  "limits.steps=1e20", "limits.rows=1e20"])
    assert resources.check(loaded, "simulate", "timestep").steps == pytest.approx(1e9)


def test_wall_seconds_stops_a_long_run_exit_3_nothing_written(tmp_path):
    from test_cli import LONG

    out = tmp_path / "long.h5"
    # 5e6 steps: not refused up front (at least 0.5 s), but far longer than 1 s on any machine
    text = LONG.replace("t_end = 1e6", "t_end = 5000.0") + "\n[limits]\nwall_seconds = 1.0\n"
    code, stderr = cli(tmp_path, text, "simulate", "-o", str(out), "-q")
    assert code == 3, stderr
    (line,) = stderr.splitlines()
    assert line.startswith("fpend: error: the run took longer than limits.wall_seconds = 1 s and was stopped at t = ")
    assert "nothing was written" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cfg.toml"]


NO_MASS = "\n".join(line for line in BASE.splitlines() if not line.startswith("mass")) + "\n"
SURFACE = (CONFIGS / "surface_ratio_1.toml").read_text()


@pytest.mark.parametrize("text, argv, fragment", [
    # issue 14's reproducers, as a user types them: exit 2, one line at the right place, no file
    (SURFACE, ["simulate", "--set", "solve.t_end=1e-300"], "cfg.toml: --set solve.t_end: must be in [1e-12"),
    (SURFACE, ["surface", "--set", "solve.t_end=1e-300"], "cfg.toml: --set solve.t_end: must be in [1e-12"),
    (BASE, ["simulate", "--set", "solve.dt=1e-12", "--set", "solve.t_end=1000"],
     "cfg.toml: --set solve.t_end: the run would need 1e+15 steps (limit 1e+10; set by solve.t_end / solve.dt)"),
    (BASE, ["simulate", "--set", "solve.t_end=1e300"], "cfg.toml: --set solve.t_end: must be in"),
    (BASE, ["simulate", "--set", "solve.dt=1e-300"], "cfg.toml: --set solve.dt: must be in"),
    (BASE, ["simulate", "--set", "system.pendula=10000000"], "cfg.toml: --set system.pendula: must be <= 1e+06"),
    (SURFACE, ["surface", "--set", "surface.alpha_count=1000000000"], "cfg.toml: --set surface.alpha_count: must be <="),
    (NO_MASS, ["validate", "--set", "system.mass.1=2.0"], "cfg.toml: --set system.mass"),
])
def test_issue_reproducers_through_the_cli(tmp_path, text, argv, fragment):
    out = [] if argv[0] == "validate" else ["-o", str(tmp_path / "out.h5")]
    code, stderr = cli(tmp_path, text, argv[0], *argv[1:], *out)
    assert code == 2, stderr
    lines = stderr.splitlines()  # one located line per error; pendula = 1e7 also makes angle's length wrong
    assert len(lines) == 1 or "pendula" in fragment, stderr
    assert all(line.startswith("fpend: error: ") for line in lines), stderr
    assert any(fragment in line for line in lines), stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cfg.toml"]


def test_unusable_config_files_are_one_line(tmp_path):
    (tmp_path / "folder.toml").mkdir()
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe[system]\n")
    for name, fragment in (("folder.toml", "is a directory"), ("binary.toml", "not UTF-8"),
                           ("missing.toml", "missing.toml")):
        result = CliRunner().invoke(app, ["validate", str(tmp_path / name)])
        assert result.exit_code == 2, result.stderr
        (line,) = result.stderr.splitlines()
        assert line.startswith("fpend: error: ") and fragment in line, line


def test_a_lapack_failure_in_modes_is_exit_3_one_line(tmp_path, monkeypatch):
    import fpend.backends.modal

    def failing(model):
        raise np.linalg.LinAlgError("ggev did not converge")

    # api imports the modal functions when a command needs them (start-up): patched at their home
    monkeypatch.setattr(fpend.backends.modal, "elastic_modes", failing)
    code, stderr = cli(tmp_path, BASE, "modes", "-o", str(tmp_path / "m.h5"))
    assert code == 3, stderr
    assert stderr.splitlines() == ["fpend: error: the eigenvalue problem of the modes could not be solved "
                                   "(ggev did not converge); values that span many orders of magnitude can cause this"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cfg.toml"]
