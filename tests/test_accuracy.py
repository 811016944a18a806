"""Accuracy on request (`solve.accuracy`, docs/NUMERICS.md "Accuracy on request") and the warning
on an inaccurate fixed dt. True errors come from the shipped reference solutions (read at test time)
and, for the nonlinear double pendulum, from a fine run of the same scheme."""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from fpend import api
from fpend.backends import accuracy as acc_module
from fpend.cli import app
from fpend.config import parse_config_text
from fpend.errors import NumericalError
from fpend.model import build_model

from accuracy_cases import double_pendulum, solve
from reference import case_config, load_case

# one case per family, the cheapest of each (the benchmark runs them all)
SAMPLE = ["A_r1by16_al0.10", "AC_r1by16_al0.90", "B_2", "C_n3", "D_5_fast", "CH_n3"]

DOUBLE_PENDULUM = double_pendulum(10.0)


@pytest.mark.parametrize("name", SAMPLE)
@pytest.mark.parametrize("accuracy", [1e-6, 1e-8])
def test_accuracy_is_met_and_the_estimate_is_honest(name: str, accuracy: float) -> None:
    case = load_case(name)
    solution = solve(case_config(case, dt=None, tolerance=1e-8, solve_extra={"accuracy": accuracy}))
    rows = len(case.t)
    assert np.allclose(solution.t[:rows], case.t, atol=1e-9)
    error = float(np.max(np.abs(solution.q[:rows] - case.q)))
    estimate = solution.counters["estimated_error"]
    print(f"\n{name}: accuracy {accuracy:g}, dt {solution.counters['dt_used']:.3g}, estimate {estimate:.3g}, error {error:.3g}")
    assert error <= accuracy
    assert estimate <= accuracy
    assert error <= estimate


def test_default_is_a_stated_accuracy() -> None:
    case = load_case("D_1")
    solution = solve(case_config(case, dt=None, tolerance=1e-8))
    assert solution.counters["accuracy"] == acc_module.DEFAULT_ACCURACY
    error = float(np.max(np.abs(solution.q[: len(case.t)] - case.q)))
    assert error <= solution.counters["estimated_error"] <= acc_module.DEFAULT_ACCURACY


def test_a_given_dt_is_honoured() -> None:
    case = load_case("D_1")
    solution = solve(case_config(case, dt=0.025, tolerance=1e-8))
    assert "accuracy" not in solution.counters
    assert solution.counters["steps"] == pytest.approx(case.t_end / 0.025)


def test_double_pendulum_against_a_fine_run() -> None:
    reference = solve(double_pendulum(4.0, "dt = 1e-5\n"), extrapolate="richardson")
    for accuracy in (1e-6, 1e-8):
        text = double_pendulum(4.0, f"accuracy = {accuracy}\n")
        solution = solve(text)
        error = float(np.max(np.abs(solution.q - reference.q)))
        assert error <= solution.counters["estimated_error"] <= accuracy


def test_unreachable_accuracy_exits_3_naming_the_time(monkeypatch) -> None:
    monkeypatch.setattr(acc_module, "TARGET", 50.0)  # aim far above the bound: the check must catch it
    monkeypatch.setattr(acc_module, "RETRIES", 0)
    case = load_case("D_1")
    with pytest.raises(NumericalError, match=r"not reached.*from t = \d"):
        solve(case_config(case, dt=None, tolerance=1e-8, solve_extra={"accuracy": 1e-8}))


def test_step_budget_refuses_hopeless_requests() -> None:
    case = load_case("D_1")
    with pytest.raises(NumericalError, match="cannot be met"):
        solve(case_config(case, dt=None, tolerance=1e-8, solve_extra={"accuracy": 1e-15}))


def test_fixed_dt_warning_on_the_double_pendulum(tmp_path) -> None:
    config = tmp_path / "dp.toml"
    config.write_text(DOUBLE_PENDULUM)
    out = tmp_path / "dp.h5"
    result = CliRunner().invoke(app, ["simulate", str(config), "-o", str(out), "--quiet",
                                      "--set", "solve.dt=0.2", "--set", "solve.output_dt=0.2"])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.stderr.splitlines() if line.startswith("fpend: warning:")]
    assert len(lines) == 1 and "estimated angle error" in lines[0] and "solve.dt = 0.2" in lines[0]
    with h5py.File(out, "r") as f:
        assert "estimated angle error" in str(f.attrs["warnings"])
        assert f.attrs["dt_used"] == 0.2


def test_no_warning_for_an_accurate_dt() -> None:
    text, _ = acc_module.fixed_dt_warning(build_model(parse_config_text(DOUBLE_PENDULUM, "<t>").config), 1e-4, 10.0)
    assert text is None


def test_file_and_json_report_the_estimate(tmp_path) -> None:
    config = tmp_path / "dp.toml"
    config.write_text(double_pendulum(2.0))
    out = tmp_path / "dp.h5"
    result = CliRunner().invoke(app, ["simulate", str(config), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    import json

    summary = json.loads(result.stdout)
    assert summary["accuracy"] == acc_module.DEFAULT_ACCURACY
    assert 0 < summary["estimated_error"] <= summary["accuracy"]
    with h5py.File(out, "r") as f:
        assert f.attrs["accuracy"] == acc_module.DEFAULT_ACCURACY
        assert f.attrs["estimated_error"] == pytest.approx(summary["estimated_error"])
        assert f.attrs["dt_used"] == pytest.approx(summary["dt_used"])


def test_leading_order_of_the_pair_follows_the_model() -> None:
    """4 without creep, 3 - alpha for Caputo creep, 2 - alpha for Riemann-Liouville creep."""
    def order(name: str) -> float:
        return acc_module.leading_order(build_model(parse_config_text(
            case_config(load_case(name), dt=0.025), "<t>").config))

    assert order("D_1") == 4.0
    assert order("AC_r1by16_al0.90") == pytest.approx(3.0 - 0.9)
    assert order("A_r9_al0.90") == pytest.approx(2.0 - 0.9)


def test_coarse_run_on_every_other_output_gives_the_plain_pair() -> None:
    """Without creep the base step may be 2 output_dt: the pair is then the Richardson pair at
    dt = output_dt, row for row, and the coarse pair is compared on every other row only."""
    text = case_config(load_case("D_1"), dt=0.025, t_end=5.0)
    pair = solve(text, extrapolate="richardson")
    loaded = parse_config_text(text, "<t>")
    model = build_model(loaded.config)
    options = api.stepper_options(api.Run(loaded, model))
    base = dataclasses.replace(options, dt=0.05, extrapolate="none")
    chunks = list(acc_module.pair_chunks(model, base, {}, None))
    t = np.concatenate([c[0][0] for c in chunks])
    q = np.concatenate([c[0][1] for c in chunks])
    tc = np.concatenate([c[1] for c in chunks])
    assert np.array_equal(t, pair.t) and np.array_equal(q, pair.q)
    assert np.allclose(tc, pair.t[::2], rtol=0, atol=1e-12)


@pytest.mark.parametrize("base, t_end, layer_end", [(0.05, 1.0, 0.3), (0.05 / 3, 1.0, 0.3), (0.0125, 1.0, 0.0),
                                                    (0.02, 0.97, 0.3), (0.05 / 397, 2.0, 0.3)])
def test_thinned_plans_are_nested_and_hand_on_every_output(base: float, t_end: float, layer_end: float) -> None:
    """The controller's runs at 2D, D, D/2 (grid.ThinnedOutputGrid): each an exact bisection of the
    one before, the two finer ones landing on every output time, the coarse one on a subset."""
    from fpend.backends.grid import ThinnedOutputGrid, graded_layer, output_times, step_segments, with_skipped_outputs
    from fpend.backends.grid import expand_segments as _expand

    output_dt = 0.025
    layer = graded_layer(layer_end, base, 2.5) if layer_end else None
    grid = ThinnedOutputGrid(t_end, output_dt, int(np.ceil(layer_end / output_dt)) + 1 if layer_end else 0)
    points, outputs = {}, {}
    for refine in (1, 2, 4):
        segments = step_segments(t_end, base, grid, layer, refine)
        steps = list(_expand(with_skipped_outputs(segments, grid) if refine > 1 else segments))
        points[refine] = np.array([s[0] for s in steps])
        outputs[refine] = np.array([s[0] for s in steps if s[2]])
    every = output_times(t_end, output_dt)[1:]
    for refine in (2, 4):
        assert len(outputs[refine]) == len(every) and np.allclose(outputs[refine], every, rtol=0, atol=1e-12)
    assert np.allclose(points[2][1::2], points[1], rtol=0, atol=1e-12)
    assert np.allclose(points[4][1::2], points[2], rtol=0, atol=1e-12)
    assert set(np.round(outputs[1] / output_dt).astype(int)) <= set(np.round(every / output_dt).astype(int))
    assert len(outputs[1]) < len(every)
