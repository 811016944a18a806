"""The compiled loops' shared helpers (backends/kernel_parts.py, history_blocks.py, kernel_cache.py)
against independent references: numpy/scipy linear algebra and the SOE recurrence written out in
numpy (docs/NUMERICS.md, "Fractional memory" and "Compiled loop")."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as la

from fpend.backends import kernel, kernel_cache
from fpend.backends.history_blocks import LANES, advance_histories, block_layout
from fpend.backends.kernel_parts import (
    cho_solve_banded,
    cholesky_banded,
    step_workspace,
    sym_band_matvec,
)

GROUP_SIZES = (2 * LANES + 6, 5, LANES, LANES + 1)


def _groups() -> np.ndarray:
    return np.concatenate([np.full(size, g, dtype=np.int64) for g, size in enumerate(GROUP_SIZES)])


def test_block_layout_takes_full_blocks_per_group_and_leaves_the_rest_in_the_tail():
    starts, tail = block_layout(_groups())
    # group 0: elements 0..69 (blocks at 0, 32; tail 64..69); group 1: 70..74 (tail);
    # group 2: 75..106 (block at 75); group 3: 107..139 (block at 107, tail 139)
    assert starts.tolist() == [0, LANES, 75, 107]
    assert tail.tolist() == [*range(64, 70), *range(70, 75), 139]


def _pack(logical: np.ndarray, starts: np.ndarray, tail: np.ndarray) -> np.ndarray:
    """[element][mode] -> the layout of history_blocks (a block's rows hold its [mode][lane] tile)."""
    count, nodes = logical.shape
    packed = np.zeros((count, nodes))
    for first in starts:
        packed[first:first + LANES] = logical[first:first + LANES].T.reshape((LANES, nodes))
    for e in tail:
        packed[e] = logical[e]
    return packed


def test_advance_histories_is_the_exponential_recurrence_for_every_element():
    rng = np.random.default_rng(7)
    groups = _groups()
    count, nodes, n_groups = len(groups), 37, len(GROUP_SIZES)
    starts, tail = block_layout(groups)
    decay = np.exp(-rng.uniform(0.0, 3.0, (n_groups, nodes)))
    w_old = rng.uniform(0.0, 1e-3, (n_groups, nodes))
    w_new = rng.uniform(0.0, 1e-3, (n_groups, nodes))
    weights = rng.uniform(0.0, 1.0, (n_groups, nodes))
    logical = rng.standard_normal((count, nodes))
    state = _pack(logical, starts, tail)
    total = np.zeros(count)
    for _ in range(3):
        x_old, x_new = rng.standard_normal(count), rng.standard_normal(count)
        logical = decay[groups] * (logical + w_old[groups] * x_old[:, None] + w_new[groups] * x_new[:, None])
        advance_histories(state, groups, starts, tail, decay, w_old, w_new, weights, x_old, x_new, total)
        expected = np.einsum("em,em->e", logical, weights[groups])
        np.testing.assert_allclose(total, expected, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(state, _pack(logical, starts, tail), rtol=1e-13, atol=1e-15)


def _spd_band(n: int, w: int, rng) -> tuple[np.ndarray, np.ndarray]:
    dense = np.zeros((n, n))
    for k in range(1, w + 1):
        off = rng.uniform(-1.0, 1.0, n - k)
        dense += np.diag(off, k) + np.diag(off, -k)
    dense += np.diag(2.0 * w + 1.0 + rng.uniform(0.0, 1.0, n))
    band = np.zeros((w + 1, n))
    for r in range(w + 1):
        k = w - r
        band[r, k:] = np.diag(dense, k)
    return dense, band


@pytest.mark.parametrize("w", [1, 2, 5])
def test_banded_cholesky_solve_and_matvec_match_scipy(w):
    rng = np.random.default_rng(w)
    n = 40
    dense, band = _spd_band(n, w, rng)
    u = step_workspace(n, w)[7]
    assert u.shape == (w + 2, n)
    assert cholesky_banded(band, w, u)
    np.testing.assert_allclose(u[w + 1], 1.0 / u[w], rtol=0, atol=0)
    np.testing.assert_allclose(u[: w + 1], la.cholesky_banded(band, lower=False), rtol=1e-13)
    b = rng.standard_normal(n)
    x = np.zeros(n)
    cho_solve_banded(u, w, b, x)
    np.testing.assert_allclose(x, la.solveh_banded(band, b), rtol=1e-12)
    y = np.zeros(n)
    sym_band_matvec(band, w, b, y)
    np.testing.assert_allclose(y, dense @ b, rtol=1e-13, atol=1e-13)


def test_cholesky_refuses_a_matrix_that_is_not_positive_definite():
    band = np.array([[0.0, 2.0], [1.0, 1.0]])  # [[1, 2], [2, 1]]: eigenvalues 3 and -1
    assert not cholesky_banded(band, 1, np.zeros((3, 2)))


def test_cached_loops_are_stamped_with_the_helper_modules(monkeypatch):
    locator = kernel.run_schedule._cache._impl.locator
    assert getattr(locator, "fpend_dependent", False)
    before = locator.get_source_stamp()
    monkeypatch.setattr(kernel_cache, "_helpers_stamp", lambda: "an edited helper module")
    after = locator.get_source_stamp()
    assert before[0] == after[0] and before[1] != after[1]


_RUN_LOOP = """
import hashlib, sys
from fpend.api import Run, simulate, solve_trajectory
from fpend.config import parse_config_text
from fpend.model import build_model

def run(path, *overrides):
    loaded = parse_config_text(open(path).read(), overrides=list(overrides))
    return Run(loaded, build_model(loaded.config))

if sys.argv[1] == "ensemble":  # the ensemble loops (exact gravity: with Newton's method)
    for gravity in ("linear", "exact"):
        simulate(run(sys.argv[2], "solve.t_end=0.1", f"system.gravity_model={gravity}"), f"e_{gravity}.h5")
else:
    result = solve_trajectory(run(sys.argv[2], "solve.backend=timestep", "solve.dt=1e-3"))
    print(hashlib.sha256(result.angle.tobytes()).hexdigest())
"""


@pytest.mark.slow
def test_the_loops_bits_do_not_depend_on_what_was_compiled_before(tmp_path):
    """Two cold numba caches: the step loop compiled first, and compiled after an earlier process
    had compiled the ensemble loops (which use the same helpers); its output over 4e4 steps is
    the same to the bit (helpers loaded from the disk cache were linked, not inlined: other last
    bits after about 5 s of this run)."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    ensemble = repo / "configs" / "thermo_random_white.toml"
    thermo = tmp_path / "thermo.toml"  # a harmonic temperature: the step loop
    case = json.loads((repo / "tests" / "data" / "reference" / "thermo" / "TH2_tongue_in.json").read_text())
    thermo.write_text(case["fpend"]["toml"])

    def run(cache: str, *args: str) -> str:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / cache), "PYTHONPATH": str(repo)}
        proc = subprocess.run([sys.executable, "-c", _RUN_LOOP, *args], capture_output=True, text=True, env=env,
                              cwd=tmp_path, check=True)
        return proc.stdout.strip()

    alone = run("alone", "loop", str(thermo))
    run("after", "ensemble", str(ensemble))
    after = run("after", "loop", str(thermo))
    assert alone and after == alone
