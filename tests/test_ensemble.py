"""Random temperatures: seeded ensembles against the exact moment equations of stochastic.json
(white noise and Ornstein-Uhlenbeck in the double pendulum), with modest path counts; the big
runs are in benchmarks/thermo.py."""

from __future__ import annotations

import numpy as np
import pytest

from fpend.api import Run, stochastic_stability
from fpend.backends.ensemble import run_ensemble
from fpend.api import stepper_options
from fpend.config import parse_config_text
from fpend.model import build_model

from stochastic_cases import config_text, scenario


def _run(text: str) -> Run:
    loaded = parse_config_text(text)
    return Run(loaded, build_model(loaded.config))


def _ensemble(label: str, paths: int, **kw):
    run = _run(config_text(label, paths, **kw))
    return run_ensemble(run.model, stepper_options(run), paths)


@pytest.mark.parametrize("label, dt", [("white_below", 2e-3), ("white_above", 2e-3), ("ou_below", 2e-3)])
def test_mean_squares_within_four_standard_errors(label, dt):
    """E[phi1^2](t) = E[xi2^2]/4 of the exact moment equations, at t = 0, 1, ..., 40 s, within 4
    standard errors; the standard error is the exact one, sqrt((E[phi1^4] - E[phi1^2]^2)/N) from the
    exact fourth moment (above the boundary the sample estimate of it is itself heavy-tailed), and
    the stored sample standard error is checked against it below the boundary."""
    paths = 400
    result = _ensemble(label, paths, dt=dt, output_dt=1.0)
    exact = scenario(label)["exact"]
    t_exact = np.array(exact["t"])
    ms = np.interp(result.time, t_exact, np.array(exact["E_xi2_sq"]) / 4.0)
    fourth = np.interp(result.time, t_exact, np.array(exact["E_xi2_4"]) / 16.0)
    se = np.sqrt(np.maximum(fourth - ms**2, 0.0) / paths)  # 0 at t = 0 (a sure start), not used
    z = (result.mean_square[1:, 0] - ms[1:]) / se[1:]
    assert np.max(np.abs(z)) <= 4.0, z
    if label.endswith("below"):
        ratio = result.mean_square_stderr[1:, 0] / se[1:]
        assert 0.7 < np.median(ratio) < 1.3, ratio
    assert np.allclose(result.mean_square[:, 0], result.mean_square[:, 1])  # phi2 = -phi1 on every path
    # xi1 = phi1 + phi2 stays 0 on every path: the mean of phi1 + phi2 is round-off
    assert np.max(np.abs(result.mean.sum(axis=1))) <= 1e-14


@pytest.mark.parametrize("label, sign", [("white_below", -1), ("white_above", 1), ("ou_below", -1), ("ou_above", 1)])
def test_mean_square_growth_on_the_right_side_of_zero(label, sign, tmp_path):
    run = _run(config_text(label, 300, dt=2e-3))
    summary = stochastic_stability(run, tmp_path / "s.h5")
    rate, se = summary.counters["mean_square_growth_rate"], summary.counters["mean_square_growth_rate_stderr"]
    # below the boundary the estimate is sharp; above it the mean square is carried by rare
    # large paths, so its error is large and only the sign and the agreement are asked
    assert sign * rate > (3 * se if sign < 0 else 0.0), (rate, se)
    exact = scenario(label)["exact"]["ms_exponent_order2"]
    assert abs(rate - exact) <= 4 * se + 0.01, (rate, se, exact)


def test_top_lyapunov_below_the_boundary():
    """White noise below the boundary: the top exponent lies between the mean-square rate and 0,
    and agrees with the reference Monte Carlo estimate within the errors."""
    run = _run(config_text("white_below", 300, dt=2e-3))
    import tempfile, os

    with tempfile.TemporaryDirectory() as folder:
        rates = stochastic_stability(run, os.path.join(folder, "s.h5")).counters
    mc = scenario("white_below")["monte_carlo"]
    se = np.hypot(rates["top_lyapunov_stderr"], mc["top_lyapunov_mc_se"])
    assert abs(rates["top_lyapunov"] - mc["top_lyapunov_mc"]) <= 4 * se
    assert scenario("white_below")["exact"]["ms_exponent_order2"] < rates["top_lyapunov"] < 0


@pytest.mark.parametrize("label", ["white_stationary", "ou_stationary"])
def test_stationary_mean_square(label):
    """Additive + multiplicative noise (white, and Ornstein-Uhlenbeck with tau = 0.25 s): the
    time-averaged E[xi2^2] over [100, 200] s against the exact value of the moment equations
    (for OU the closed moment hierarchy), within 4 one-time standard errors."""
    s = scenario(label)
    paths = 200
    result = _ensemble(label, paths, dt=4e-3, output_dt=1.0)
    window = result.time >= 100.0
    # E[xi2^2] = 4 E[phi1^2]; the exact value already includes its transient over the window
    value = 4.0 * result.mean_square[window, 0].mean()
    exact = s["monte_carlo"]["exact_time_avg_E_xi2_sq"]
    se_one_time = 4.0 * result.mean_square_stderr[window, 0].mean()
    assert abs(value - exact) <= 4.0 * se_one_time, (value, exact, se_one_time)


def test_ensemble_is_reproducible_bit_for_bit():
    a = _ensemble("ou_below", 8, t_end=2.0, seed=5)
    b = _ensemble("ou_below", 8, t_end=2.0, seed=5)
    c = _ensemble("ou_below", 8, t_end=2.0, seed=6)
    assert np.array_equal(a.mean_square, b.mean_square) and np.array_equal(a.first_angle, b.first_angle)
    assert not np.array_equal(a.mean_square, c.mean_square)


@pytest.mark.parametrize("gravity", ["linear", "exact"])
def test_ensemble_loop_equals_the_python_stepper_path_by_path(gravity):
    """Path 1 of the compiled ensemble is the Python stepper's run with the same draws (the
    linear loop, and Newton's method per path for sin gravity)."""
    from fpend.backends.timestep import Excitation, TimeStepper

    text = config_text("white_stationary", 3, t_end=1.0, dt=1e-2, output_dt=1e-2)
    loaded = parse_config_text(text, overrides=[f"system.gravity_model={gravity}", "initial.angle=[0.3, -0.2]"])
    run = Run(loaded, build_model(loaded.config))
    result = run_ensemble(run.model, stepper_options(run), 3)
    excitation = Excitation(run.model, run.config.solve.seed, 3)
    stepper = TimeStepper(run.model, stepper_options(run), min_step=1e-2)
    # feed path 0's values to the Python stepper
    values = [excitation.step(k * 1e-2, 1e-2) for k in range(100)]
    stepper.excitation = _Replay([(l[:, 0], r[:, 0]) for l, r in values])
    q = []
    for k in range(100):
        stepper.step(1e-2)
        q.append(stepper.q.copy())
    assert np.max(np.abs(np.array(q) - result.first_angle[1:])) <= 1e-14


class _Replay:
    def __init__(self, values):
        self.values = list(values)

    def step(self, t0, h):
        return self.values.pop(0)


def test_rows_streamed_block_by_block_are_the_gathered_result(monkeypatch):
    """With a ``rows`` sink the statistics come in consecutive blocks (several, with small batches),
    bit for bit the gathered result's, and nothing of them is kept in the result."""
    from fpend.backends import ensemble

    monkeypatch.setattr(ensemble, "BATCH_ROWS_BYTES", 16 * 2 * 8 * 40)  # 40 rows a batch at 8 paths, n = 2
    run = _run(config_text("ou_below", 8, t_end=2.0, seed=5, dt=1e-2, output_dt=1e-2))
    gathered = run_ensemble(run.model, stepper_options(run), 8)
    blocks = []
    streamed = run_ensemble(run.model, stepper_options(run), 8, rows=blocks.append)
    assert len(blocks) > 3
    assert [b.start for b in blocks] == list(np.cumsum([0] + [b.time.size for b in blocks[:-1]]))
    for name in ("time", "mean", "mean_square", "mean_square_stderr", "first_angle", "first_velocity"):
        joined = np.concatenate([getattr(b, name) for b in blocks])
        assert np.array_equal(joined, getattr(gathered, name)), name
    assert streamed.mean.size == 0 and streamed.first_angle.size == 0
    assert np.array_equal(streamed.time, gathered.time) and streamed.steps == gathered.steps


def test_simulate_streams_the_ensemble_to_the_file(tmp_path, monkeypatch):
    """`fpend simulate` of an ensemble writes /ensemble and /trajectory block by block, with the
    values of the gathered run, and never asks for whole-run arrays."""
    import h5py

    from fpend import api
    from fpend.backends import ensemble

    monkeypatch.setattr(ensemble, "BATCH_ROWS_BYTES", 16 * 2 * 8 * 40)
    run = _run(config_text("ou_below", 8, t_end=2.0, seed=5, dt=1e-2, output_dt=1e-2))
    gathered = run_ensemble(run.model, stepper_options(run), 8)
    api.simulate(run, tmp_path / "e.h5")
    with h5py.File(tmp_path / "e.h5") as f:
        assert np.array_equal(f["ensemble/time"][()], gathered.time)
        assert np.array_equal(f["ensemble/angle_mean_square"][()], gathered.mean_square)
        assert np.array_equal(f["ensemble/angle_mean_square_stderr"][()], gathered.mean_square_stderr)
        assert np.array_equal(f["trajectory/angle"][()], gathered.first_angle)
        assert f["ensemble"].attrs["paths"] == 8
