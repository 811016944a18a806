"""step_plan.plan_run, the plan read once (docs/NUMERICS.md, "The step plan"): its smallest step is
plan_steps' to the bit and its blocks are plan_blocks', on plain, refined, thinned and regraded
plans (the accuracy controller's levels), with and without a graded layer."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from fpend import api
from fpend.backends.accuracy_levels import coarse_runs
from fpend.backends.plan_arrays import concatenate
from fpend.backends.step_plan import default_layer_end, plan_blocks, plan_run, plan_steps

REPO = Path(__file__).resolve().parents[1]


def variants(name: str):
    run = api.load(REPO / "configs" / f"{name}.toml")
    options = api.stepper_options(run)
    plain = [options, dataclasses.replace(options, refine=2), dataclasses.replace(options, dt=0.013, t_end=2.0),
             dataclasses.replace(options, t_end=0.05, output_dt=0.1),
             dataclasses.replace(options, dt=options.output_dt / 3, t_end=1.37)]
    layered = dataclasses.replace(options, layer_end=default_layer_end(run.model, options.t_end))
    levels = [level for first in (1, 2, 8) for base in (4 * options.output_dt, 4 * options.output_dt / 3)
              for level in coarse_runs(run.model, dataclasses.replace(layered, dt=base), first)]
    return run.model, plain + levels


@pytest.mark.parametrize("name", ["creep_double_pendulum", "three_pendula", "network_fig2_nodes", "surface_ratio_9",
                                  "thermo_main_resonance"])
def test_plan_run_is_plan_steps_and_plan_blocks(name: str) -> None:
    model, cases = variants(name)
    for options in cases:
        outputs, layer, smallest, blocks = plan_run(model, options)
        expected_outputs, expected_layer, expected = plan_steps(model, options)
        assert smallest == expected
        assert (layer is None) == (expected_layer is None)
        if layer is not None:
            assert np.array_equal(layer, expected_layer)
        got = concatenate(list(blocks))
        want = concatenate(list(plan_blocks(options, expected_outputs, expected_layer, model)))
        for a, b in zip(got, want, strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b)
