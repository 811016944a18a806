"""The SOE kernel choice (fpend/backends/kernel_choice.py, docs/NUMERICS.md "Fractional memory"):
the compressed kernel when its predicted saving exceeds its predicted fit time."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fpend import memory
from fpend.backends import kernel_choice as rule
from fpend.backends.step_plan import StepperOptions, compress_memory


@pytest.mark.parametrize(("alpha", "elements", "steps", "ratio", "tolerance", "expected"), [
    # the finest level of A_r9_al0.90 at accuracy 1e-10: one element, a kernel over 5.5e11 at 1e-12, whose
    # fit took 0.9 .. 2 s against a saving of about 71 nodes x 1e6 steps x 0.3 ns = 21 ms
    (0.9, 1, 1.0e6, 5.5e11, 1e-12, False),
    # the 20-pendulum creep chain over t_end = 300 at dt = 1e-3 (benchmarks/sweep.py CHAIN_20): 21 elements,
    # 3e5 steps; its fit takes about 20 ms, the compressed kernel saved 64 ms (benchmarks/kernel_fit.py)
    (0.5, 21, 3.0e5, 4.8e7, 1e-8, True),
    # a short run: 1e4 element-steps save well under a millisecond
    (0.5, 1, 1.0e4, 1e5, 1e-8, False),
    # 1000 elements over 1e4 steps at the default tolerance: the old threshold's case, still compressed
    (0.5, 999, 1.0e4, 1.6e6, 1e-8, True),
    # at 1e-14 the fit is erratic and costs up to seconds: compressed only for far longer runs
    (0.5, 21, 3.0e5, 1e3, 1e-14, False),
    (0.5, 1000, 1.0e6, 1e3, 1e-14, True),
])
def test_decisions_at_points_of_the_measured_table(alpha, elements, steps, ratio, tolerance, expected):
    assert rule.compress_pays(alpha, elements, steps, ratio, tolerance) is expected


@pytest.mark.parametrize(("alpha", "ratio", "tolerance"),
                         list(itertools.product((0.1, 0.5, 0.9), (1e2, 1e5, 1e8, 1e12), (1e-6, 1e-10, 1e-14))))
def test_decision_is_monotone_in_steps_and_elements(alpha, ratio, tolerance):
    steps = np.geomspace(1.0, 1e12, 97)
    by_steps = [rule.compress_pays(alpha, 1, s, ratio, tolerance) for s in steps]
    by_elements = [rule.compress_pays(alpha, int(e), 1e3, ratio, tolerance) for e in np.geomspace(1, 1e9, 61)]
    for decisions in (by_steps, by_elements):
        assert decisions[0] is False and decisions[-1] is True
        flips = sum(a != b for a, b in itertools.pairwise(decisions))
        assert flips == 1  # trapezoidal up to a threshold, compressed from it on


def test_fit_time_model_grows_with_span_tolerance_and_alpha():
    base = rule.predicted_fit_seconds(0.5, 1e6, 1e-8)
    assert rule.predicted_fit_seconds(0.5, 1e8, 1e-8) > base
    assert rule.predicted_fit_seconds(0.5, 1e6, 1e-10) > base
    assert rule.predicted_fit_seconds(0.9, 1e6, 1e-8) > base
    # below FINE_TOLERANCE the extra safety factor applies
    just_above = rule.predicted_fit_seconds(0.5, 1e6, rule.FINE_TOLERANCE)
    just_below = rule.predicted_fit_seconds(0.5, 1e6, rule.FINE_TOLERANCE * (1 - 1e-9))
    assert just_below == pytest.approx(just_above * rule.FINE_TOLERANCE_SAFETY, rel=1e-6)


@pytest.mark.parametrize(("alpha", "ratio", "tolerance"), [(0.5, 1e3, 1e-8), (0.9, 1e5, 1e-8), (0.1, 1e4, 1e-10),
                                                            (0.5, 1e6, 1e-6)])
def test_predicted_saving_matches_the_kernels_built(alpha, ratio, tolerance):
    """The nodes saved as predicted from the config against those of the two kernels actually built."""
    compressed = memory.compressed_soe(alpha, 1.0, ratio, tolerance)
    trapezoidal = memory.trapezoidal_soe(alpha, 1.0, ratio, tolerance)
    assert compressed is not None
    assert len(compressed.rates) >= memory.compressed_first_count(ratio, tolerance) - 2  # zero weights dropped
    actual = len(trapezoidal.rates) - len(compressed.rates)
    assert abs(rule.nodes_saved(ratio, tolerance) - actual) <= 8
    assert len(trapezoidal.rates) >= memory.trapezoidal_first_count(ratio, tolerance)


def test_levels_sharing_a_kernel_decide_alike_and_the_cache_does_not_matter():
    """The accuracy controller's levels 1, 2, 4, 8 share one kernel (memory_refine = 8) and so must take
    the same one; a fit built before (kept in the process's cache) changes nothing."""
    delta, horizon = 1e-6, 30.0
    levels = [StepperOptions(t_end=horizon, dt=1e-3, output_dt=1e-2, refine=r, memory_refine=8, memory_delta=delta)
              for r in (1, 2, 4, 8)]
    decisions = {compress_memory(0.5, 40, options, delta) for options in levels}
    assert len(decisions) == 1
    memory.compressed_soe(0.5, delta, horizon, 1e-8)  # fills the fit's cache
    assert {compress_memory(0.5, 40, options, delta) for options in levels} == decisions
