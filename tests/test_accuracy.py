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


@pytest.mark.parametrize("name, accuracy", [(name, accuracy) for name in SAMPLE for accuracy in (1e-6, 1e-8)]
                         + [("D_5_fast", 1e-10), ("C_n3", 1e-10)])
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
    monkeypatch.setattr(acc_module, "RUNGS", 0)  # no ladder: a rung over the bound would only climb on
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


def test_coarse_runs_on_every_fourth_output_give_the_plain_pair() -> None:
    """Without creep the base step may be 4 output_dt: the pair is then the Richardson pair at
    dt = output_dt, row for row; |P_2D - P| comes on every other row, the fit on every fourth."""
    text = case_config(load_case("D_1"), dt=0.025, t_end=5.0)
    pair = solve(text, extrapolate="richardson")
    loaded = parse_config_text(text, "<t>")
    model = build_model(loaded.config)
    options = api.stepper_options(api.Run(loaded, model))
    base = dataclasses.replace(options, dt=0.1, extrapolate="none")
    chunks = list(acc_module.pair_chunks(model, base, {}, None))
    t = np.concatenate([c[0][0] for c in chunks])
    q = np.concatenate([c[0][1] for c in chunks])
    t_half = np.concatenate([c[1] for c in chunks])
    first, first_quarter = (np.concatenate([c[k] for c in chunks]) for k in (2, 3))
    assert np.array_equal(t, pair.t) and np.array_equal(q, pair.q)
    assert np.allclose(t_half, pair.t[::2], rtol=0, atol=1e-12)
    assert len(first) == len(t_half) and np.array_equal(first_quarter, first[::2])


def test_two_term_fit_recovers_both_terms() -> None:
    """Pairs at D, 2D, 4D built from a D^p1 + b D^p2 exactly: the fit returns A = a D^p1 and
    B = b D^p2 (the error model of docs/NUMERICS.md, "Accuracy on request")."""
    from fpend.backends.accuracy_estimate import two_term_error

    p1, p2, step = 2.25, 4.0, 0.01
    a, b = np.array([[3.0, -2.0]]), np.array([[-40.0, 7.0]])

    def error(h: float) -> np.ndarray:
        return a * h**p1 + b * h**p2

    first = error(2 * step) - error(step)
    second = error(4 * step) - error(2 * step)
    fitted_a, fitted_b = two_term_error(first, second, (p1, p2))
    assert np.allclose(fitted_a, a * step**p1, rtol=1e-10, atol=0)
    assert np.allclose(fitted_b, b * step**p2, rtol=1e-10, atol=0)


def test_controller_levels_keep_the_order_of_the_first_exponent() -> None:
    """B_3 (Riemann-Liouville, alpha = 0.75): on the controller's levels (layers graded anew) the
    pair converges with order p1 = 3 - alpha = 2.25 against the reference (a uniform or bisected
    start would leave 2 - alpha), and the fitted estimate is within 5 % above the true error."""
    from accuracy_cases import chain_case

    text, error_of, output_dt = chain_case("B_3")
    loaded = parse_config_text(text(accuracy=1e-8), "<t>")
    model = build_model(loaded.config)
    options = api.stepper_options(api.Run(loaded, model))
    errors = []
    for m in (8, 16):
        base = dataclasses.replace(options, dt=4 * output_dt / m, extrapolate="none", accuracy=None, tolerance=1e-12)
        chunks = list(acc_module.pair_chunks(model, base, {}, None))
        t = np.concatenate([c[0][0] for c in chunks])
        q = np.concatenate([c[0][1] for c in chunks])
        estimate = acc_module.PairEstimate(model)
        for c in chunks:
            estimate.add(c[2], c[3], c[4], c[5])
        errors.append(error_of(t, q))
        assert errors[-1] <= estimate.factor() * estimate.largest <= 1.05 * 1.1 * errors[-1]
    assert acc_module.error_orders(model) == (pytest.approx(2.25), 4.0)
    assert np.log2(errors[0] / errors[1]) == pytest.approx(2.25, abs=0.1)


@pytest.mark.parametrize("base, t_end, layer_end", [(0.1, 1.0, 0.3), (0.1 / 3, 1.0, 0.3), (0.025, 1.0, 0.0),
                                                    (0.04, 0.97, 0.3), (0.1 / 397, 2.0, 0.3), (0.1 / 5, 1.03, 0.0)])
def test_thinned_plans_are_nested_and_hand_on_every_output(base: float, t_end: float, layer_end: float) -> None:
    """The controller's runs at 4D, 2D, D, D/2 (grid.ThinnedOutputGrid of stride 4): each an exact
    bisection of the one before outside the layer and nested in it (graded anew), the 2D run
    landing on every other output, the two finer ones on every output, the coarse one on a subset."""
    from fpend.backends.grid import ThinnedOutputGrid, graded_layer, output_times, step_segments
    from fpend.backends.grid import expand_segments as _expand
    from fpend.backends.plan_arrays import segment_blocks, with_skipped

    output_dt, grading = 0.025, 2.5
    layer = graded_layer(layer_end, base, grading) if layer_end else None
    grid = ThinnedOutputGrid(t_end, output_dt, int(np.ceil(layer_end / output_dt)) + 1 if layer_end else 0, stride=4)
    points, outputs = {}, {}
    for refine, hand_on in ((1, 4), (2, 2), (4, 1), (8, 1)):
        regrading = grading if layer_end else None
        if hand_on < 4:
            blocks = with_skipped(segment_blocks(t_end, base, grid, layer, refine, regrading), grid, hand_on)
            segments = (segment for block in blocks for segment in block.tuples())
        else:
            segments = step_segments(t_end, base, grid, layer, refine, regrading)
        steps = list(_expand(segments))
        points[refine] = np.array([s[0] for s in steps])
        outputs[refine] = np.array([s[0] for s in steps if s[2]])
    every = output_times(t_end, output_dt)[1:]
    for refine in (4, 8):
        assert len(outputs[refine]) == len(every) and np.allclose(outputs[refine], every, rtol=0, atol=1e-12)
    index = set(np.round(outputs[2] / output_dt).astype(int))
    assert {int(i) for i in np.round(every / output_dt) if i % 2 == 0} <= index
    for refine in (1, 2, 4):
        assert np.allclose(points[2 * refine][1::2], points[refine], rtol=0, atol=1e-12)
    assert set(np.round(outputs[1] / output_dt).astype(int)) <= index
    assert len(outputs[1]) < len(outputs[2]) < len(every)
    if layer_end:  # the first step of each level is that of a graded layer of its own step
        first = [points[r][0] for r in (1, 2, 4, 8)]
        assert np.allclose(np.diff(np.log(first)) / np.log(0.5), grading, rtol=1e-9)


def _levels_run(text: str, steps_per_output: int, probe_m: int, recorded: dict, reuse: bool):
    """One run of the controller's four levels at D = output_dt / steps_per_output on the probe's
    plan (B = output_dt / probe_m), rows held: (t, q, v), the estimate and the steps run."""
    loaded = parse_config_text(text, "<t>")
    model = build_model(loaded.config)
    options = api.stepper_options(api.Run(loaded, model))
    options = dataclasses.replace(options, layer_end=acc_module.default_layer_end(model, options.t_end),
                                  accuracy=1e-8)
    attempt = acc_module.run_levels(model, options, steps_per_output, probe_m, None, True, None, False,
                                    recorded, True, reuse=reuse)
    rows = tuple(np.concatenate([c[k] for c in attempt.held]) for k in range(3))
    return rows, attempt.worst, attempt.steps


def _pair_fields(text: str, refinement: int, recorded: dict | None) -> list[np.ndarray]:
    """Every array :func:`accuracy.pair_chunks` yields, concatenated: at D = output_dt/refinement on
    the probe's plan (B = output_dt) handing on the ``recorded`` levels, or (None) on D's own plan."""
    loaded = parse_config_text(text, "<t>")
    model = build_model(loaded.config)
    options = dataclasses.replace(api.stepper_options(api.Run(loaded, model)), extrapolate="none", layer_end=0.0)
    output_dt = options.output_dt
    if recorded is None:
        chunks = list(acc_module.pair_chunks(model, dataclasses.replace(options, dt=4 * output_dt / refinement), {},
                                             None))
    else:
        chunks = list(acc_module.pair_chunks(model, dataclasses.replace(options, dt=4 * output_dt), {}, None,
                                             first_refine=refinement, replay=recorded))
    fields = [np.concatenate([c[0][k] for c in chunks]) for k in range(3)]
    return fields + [np.concatenate([c[k] for c in chunks]) for k in range(1, 6)]


def _configs():
    from accuracy_cases import thermo_case

    thermo, _, _ = thermo_case("TH2_main")
    return [case_config(load_case("B_3"), dt=0.025, t_end=6.0, tolerance=1e-10),  # RL creep: graded layers
            case_config(load_case("D_1"), dt=0.025, t_end=6.0),  # no creep, propagator
            thermo(dt=0.025).replace("t_end = ", "t_end = 6.0 # ")]  # time-varying coefficients


@pytest.mark.parametrize("which", [0, 1, 2])
@pytest.mark.parametrize("refinement", [2, 4, 8])
def test_reused_levels_give_the_output_of_a_fresh_run_to_the_last_bit(which: int, refinement: int) -> None:
    """A rung at D = B/2, B/4, B/8 that hands on three, two, one of the probe's recorded levels
    (without creep, whose 4D level is not run, two, one, none) gives, bit for bit, the rows and estimate of the same run computing all four levels anew; and
    it runs only the levels it does not reuse (docs/NUMERICS.md, "Accuracy on request"). Without
    creep it is also, bit for bit, the run on D's own plan (base step 4D), each coarse level taking
    only the rows of its role (with time-varying coefficients the differences to 1e-16); with creep that plan's graded layer has ceil(r T0 / 4D) spans where
    the probe's plan has 2^j ceil(r T0 / 4B), so the two differ (by 4 % of the error on B_3)."""
    text = _configs()[which]
    creep = which == 0  # without creep the 4D level is not run (nor recorded for the next rung)
    recorded: dict = {}
    _levels_run(text, 1, 1, recorded, True)  # the probe at B = output_dt: records levels 2, 4, 8
    assert sorted(recorded) == ([2, 4, 8] if creep else [4, 8])
    reused, reused_worst, reused_steps = _levels_run(text, refinement, 1, dict(recorded), True)
    fresh, fresh_worst, fresh_steps = _levels_run(text, refinement, 1, {}, False)
    for a, b in zip(reused, fresh):
        assert a.shape == b.shape and np.array_equal(a, b)
    assert reused_worst == fresh_worst
    if which:  # no graded layer: the plan of D itself is the same computation, row sets included
        own, own_worst, _ = _levels_run(text, refinement, refinement, {}, True)
        for a, b in zip(reused, own):
            assert a.shape == b.shape and np.array_equal(a, b)
        assert reused_worst == own_worst
        for k, (a, b) in enumerate(zip(_pair_fields(text, refinement, recorded), _pair_fields(text, refinement, None))):
            # with time-varying coefficients a coarse level's extra stops (the probe's plan hands on
            # more outputs there) move step times by an ulp: its differences agree to 1e-16
            exact = which == 1 or k < 4
            assert a.shape == b.shape and (np.array_equal(a, b) if exact else np.allclose(a, b, rtol=0, atol=1e-16))
    needed = [refinement << k for k in range(0 if creep else 1, 4)]
    run = [r for r in needed if r not in recorded]
    assert reused_steps < fresh_steps if len(run) < len(needed) else reused_steps == fresh_steps
    # the levels run are those not recorded: their steps are proportional to their refinement
    assert reused_steps == pytest.approx(fresh_steps * sum(run) / sum(needed), rel=0.02)


@pytest.mark.parametrize("which", [1, 2])
def test_without_creep_the_coarsest_level_is_not_run(which: int) -> None:
    """Without creep the estimate is |u_1| / 15 of the 2D run alone: the levels at 2D, D, D/2 give,
    bit for bit, the pair, the differences and the estimate of all four levels (the 4D level only
    fed the second difference of the two-term fit), at 3.5 instead of 3.75 units of t_end / D."""
    text = _configs()[which]
    loaded = parse_config_text(text, "<t>")
    model = build_model(loaded.config)
    assert not model.creep
    options = dataclasses.replace(api.stepper_options(api.Run(loaded, model)), extrapolate="none", layer_end=0.0,
                                  dt=4 * 0.025)
    runs = {}
    for coarsest in (True, False):
        counters: dict = {}
        chunks = list(acc_module.pair_chunks(model, options, counters, None, coarsest=coarsest))
        estimate = acc_module.PairEstimate(model)
        for c in chunks:
            estimate.add(c[2], c[3], c[4], c[5])
        fields = [np.concatenate([c[0][k] for c in chunks]) for k in range(3)] + [
            np.concatenate([c[k] for c in chunks]) for k in (1, 2)]
        runs[coarsest] = fields, estimate.factor() * estimate.largest, counters["steps"]
    for a, b in zip(runs[True][0], runs[False][0]):
        assert a.shape == b.shape and np.array_equal(a, b)
    assert runs[True][1] == runs[False][1] > 0.0
    assert runs[False][2] == pytest.approx(runs[True][2] * 3.5 / 3.75, rel=0.01)
    assert acc_module.cost_units(model) == 3.5


def _case_model(name: str, accuracy: float):
    """(model, options as the controller runs them, output_dt) of a reference case under ``accuracy``."""
    loaded = parse_config_text(case_config(load_case(name), dt=None, tolerance=1e-8,
                                           solve_extra={"accuracy": accuracy}), "<t>")
    model = build_model(loaded.config)
    options = api.stepper_options(api.Run(loaded, model))
    options = dataclasses.replace(options, layer_end=acc_module.default_layer_end(model, options.t_end),
                                  tolerance=acc_module.memory_tolerance(options.tolerance, accuracy))
    return model, options, options.output_dt


def test_a_coarse_level_that_drifts_in_phase_is_not_trusted() -> None:
    """C_n5 (omega_max 2.15, t_end 50): at the probe's step output_dt its coarsest level 4D drifts
    by 1.65 rad over the span, and its two-term model predicts the run at output_dt/2 more than 2x
    too high (docs/NUMERICS.md, "Accuracy on request"); so the ladder climbs to that rung, which
    meets 1e-6, instead of a run at output_dt/3 (the cheapest fixed pair is at output_dt/2)."""
    model, options, output_dt = _case_model("C_n5", 1e-6)
    omega = acc_module.a_priori_error(model, options.dt, options.t_end)["omega_max"]
    assert acc_module.coarse_drift(model, omega, output_dt, options.t_end) > acc_module.DRIFT
    assert acc_module.coarse_drift(model, omega, output_dt / 2, options.t_end) < acc_module.DRIFT
    probe = acc_module.run_levels(model, options, 1, 1, None, True, None, False, {}, True)
    rung = acc_module.run_levels(model, options, 2, 1, None, True, None, False, {}, True)
    predicted = probe.probe.step_error(0.5) + probe.kernel + probe.floor
    assert predicted > 2.0 * rung.worst
    case = load_case("C_n5")
    solution = solve(case_config(case, dt=None, tolerance=1e-8, solve_extra={"accuracy": 1e-6}))
    assert solution.counters["dt_used"] == pytest.approx(output_dt / 2)
    assert solution.counters["attempts"] == 2
    assert float(np.max(np.abs(solution.q[: len(case.t)] - case.q))) <= solution.counters["estimated_error"] <= 1e-6


def test_a_final_run_found_out_early_is_repeated_early(monkeypatch) -> None:
    """AC_r9_al0.75 at 1e-8: the probe's model aims at output_dt/3, whose estimate passes the bound
    in the first 1/16 of the span; checked every 1/16 of it, the run is abandoned there, not at its
    end, and the repeat at output_dt/4 gives the same rows for fewer steps in all."""
    case = load_case("AC_r9_al0.75")
    text = case_config(case, dt=None, tolerance=1e-8, solve_extra={"accuracy": 1e-8})
    early = solve(text)
    monkeypatch.setattr(acc_module, "CHECKS", 1)
    late = solve(text)
    for solution in (early, late):
        assert solution.counters["attempts"] == 3
        assert float(np.max(np.abs(solution.q[: len(case.t)] - case.q))) <= solution.counters["estimated_error"] <= 1e-8
    assert early.counters["dt_used"] == late.counters["dt_used"] and np.array_equal(early.q, late.q)
    assert early.counters["steps"] < 0.7 * late.counters["steps"]


def test_predicted_growth_follows_the_step_not_the_rung() -> None:
    """A start-layer term of the low order p1 early and a p2 = 4 term late: at the rung's own step
    the late term is 100x larger, at 1/16 of it only 1.5x; the growth a repeat projects with is the
    model's at the step (accuracy_probe.ProbeModel.predicted_growth), the rung's own profile is not."""
    model, _, _ = _case_model("C_n3", 1e-8)
    from fpend.backends.accuracy_estimate import PairEstimate
    from fpend.backends.accuracy_probe import ProbeModel

    probe = ProbeModel(PairEstimate(model), t_end=10.0)
    p1, p2 = probe.orders
    a = np.array([[1e-6], [0.0]])
    b = np.array([[0.0], [1e-4]])
    first = np.abs(a * (2**p1 - 1) + b * (2**p2 - 1))[:, 0]
    probe.add(np.array([0.5, 9.5]), first, (a, b), np.array([0.5, 9.5]))
    at_rung, at_fine = probe.predicted_growth(1.0), probe.predicted_growth(1.0 / 16)
    assert at_rung(1.0) == pytest.approx(1e-4 / 1e-6, rel=1e-9)
    assert at_fine(1.0) == pytest.approx((1e-4 * 16.0**-p2) / (1e-6 * 16.0**-p1), rel=1e-9)
    assert at_fine(9.9) == 1.0
    assert probe.growth_after(1.0) == pytest.approx(first[1] / first[0])


def test_a_rung_predicted_to_meet_the_bound_is_climbed_to() -> None:
    """D_4_ct_eq_c at 1e-6: the probe predicts 8.9e-7 at output_dt/2, above TARGET of the bound but
    below it; the rung there (held, checked whole) is run rather than a run at output_dt/3, and
    meets it (the fixed pair at output_dt/2 errs by 8.4e-7)."""
    case = load_case("D_4_ct_eq_c")
    solution = solve(case_config(case, dt=None, tolerance=1e-8, solve_extra={"accuracy": 1e-6}))
    assert solution.counters["dt_used"] == pytest.approx(case.t[1] / 2)
    assert solution.counters["attempts"] == 2
    error = float(np.max(np.abs(solution.q[: len(case.t)] - case.q)))
    assert error <= solution.counters["estimated_error"] <= 1e-6
    assert solution.counters["estimated_error"] > acc_module.TARGET * 1e-6


def test_the_ladder_climbs_to_the_last_rung_above_the_predicted_step() -> None:
    """D_2 at 1e-10: the probe at output_dt predicts output_dt/5, the rung at output_dt/4 (the last
    rung of the ladder at or above that step) is itself predicted to meet the bound, so the ladder
    climbs to it, a rung at a time (two levels), instead of one run at output_dt/5 (four levels);
    it meets the bound (docs/NUMERICS.md, "Accuracy on request")."""
    assert [acc_module.coarser_rung(m, 1) for m in (2, 3, 4, 5, 7, 8, 17)] == [2, 2, 4, 4, 4, 8, 16]
    assert acc_module.coarser_rung(25, 4) == 16 and acc_module.coarser_rung(11, 2) == 8
    case = load_case("D_2")
    solution = solve(case_config(case, dt=None, tolerance=1e-8, solve_extra={"accuracy": 1e-10}))
    assert solution.counters["dt_used"] == pytest.approx(case.t[1] / 4)
    assert solution.counters["attempts"] == 3
    error = float(np.max(np.abs(solution.q[: len(case.t)] - case.q)))
    assert error <= solution.counters["estimated_error"] <= 1e-10
