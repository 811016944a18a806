"""Hostile configs for the fuzz test (tests/test_fuzz.py) and the long fuzz (benchmarks/fuzz.py).

A config is drawn valid (1-4 pendula, every element kind, every back end), then up to three keys
anywhere in the schema are replaced by hostile values (extremes of float64, huge integers, wrong
types, deep nesting, NUL and long names) or removed. Every run goes through the real CLI in process
and :func:`check_run` asserts the contract of README.md ("Exit status", "Limits"): exit 0, 2 or 3
only; on 2 and 3 only error lines on stderr (one per error) and no file; no NaN or inf in a file written with exit 0.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import tomli_w
from cli_in_process import invoke
from hypothesis import strategies as st

FLOATS = [0.0, -0.0, -1.0, 1e-308, 5e-324, 1e308, -1e308, 1e-12, 1e12, 1e-3, 0.5, 0.999, 0.9999999999999999,
          1.0, 2.0, 1e6, -1e6, 1e-9, 1e9, 1e300, 1e-300, math.nan, math.inf, -math.inf]
INTS = [0, 1, -1, 2, 3, 7, 10**30, 10**31, 2**63, 10**400, 10**7]
OTHERS: list[Any] = ["x", "", True, [], [1.0], {"a": 1}, "a\0b", "y" * 300, "dir/", [[1]], [[1, 2, 3]]]

ELEMENT_KEYS = ["kind", "arm", "stiffness", "cubic", "coefficient", "c0", "c_alpha", "alpha", "derivative",
                "stiffness_long", "relaxation_time", "terms", "links", "extra"]
TOP_KEYS = {
    "system": ["pendula", "mass", "length", "gravity", "gravity_model", "ends"],
    "initial": ["angle", "velocity"],
    "solve": ["backend", "t_end", "dt", "output_dt", "tolerance", "history", "extrapolate"],
    "output": ["file"],
    "surface": ["alpha_count", "alphas", "mode"],
}
# a fuzzed run must stay small: the limits themselves are tested elsewhere (tests/test_resources.py)
LIMITS = {"steps": 2e5, "rows": 2e4, "file_bytes": 2e7, "memory_bytes": 5e8}


def _deep(depth: int) -> Any:
    value: Any = 1.0
    for _ in range(depth):
        value = [value]
    return value


hostile = st.one_of(
    st.sampled_from(FLOATS), st.sampled_from(INTS), st.sampled_from(OTHERS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**40), max_value=10**40),
    st.builds(_deep, st.integers(min_value=2, max_value=40)),
    st.lists(st.sampled_from(FLOATS), max_size=6),
)


@st.composite
def element(draw: st.DrawFn, n: int) -> dict[str, Any]:
    kind = draw(st.sampled_from(["spring", "damper", "creep", "hereditary", "hereditary-prony"]))
    out: dict[str, Any] = {"arm": draw(st.sampled_from([0.3, 0.5, 1.0]))}
    if kind == "spring":
        out.update(kind="spring", stiffness=draw(st.sampled_from([0.0, 1.0, 4.0])),
                   cubic=draw(st.sampled_from([0.0, 0.5, -0.2])))
    elif kind == "damper":
        out.update(kind="damper", coefficient=draw(st.sampled_from([0.1, 1.0])))
    elif kind == "creep":
        out.update(kind="creep", c_alpha=draw(st.sampled_from([0.5, 1.0])), c0=draw(st.sampled_from([0.0, 1.0])),
                   alpha=draw(st.sampled_from([0.25, 0.5, 0.8])),
                   derivative=draw(st.sampled_from(["riemann-liouville", "caputo"])))
    elif kind == "hereditary":
        out.update(kind="hereditary", stiffness=2.0, stiffness_long=1.0, relaxation_time=0.5)
    else:
        out.update(kind="hereditary", stiffness_long=1.0, terms=[{"stiffness": 1.0, "relaxation_time": 0.3},
                                                                {"stiffness": 0.5, "relaxation_time": 2.0}])
    if draw(st.booleans()) and n >= 2:
        out["links"] = [[0, 1], [1, 2]] if n >= 2 else [[0, 1]]
    return out


@st.composite
def config(draw: st.DrawFn) -> dict[str, Any]:
    """A valid config, then up to three hostile edits."""
    n = draw(st.integers(min_value=1, max_value=4))
    data: dict[str, Any] = {
        "system": {"pendula": n, "gravity_model": draw(st.sampled_from(["exact", "linear"])),
                   "ends": draw(st.sampled_from(["free", "fixed", "fixed-free"]))},
        "element": draw(st.lists(element(n), min_size=0, max_size=3)),
        "initial": {"angle": [0.1 * (k + 1) for k in range(n)]},
        "solve": {"backend": draw(st.sampled_from(["auto", "timestep", "modal", "series"])),
                  "t_end": draw(st.sampled_from([0.05, 0.3, 1.0])), "dt": draw(st.sampled_from([1e-3, 1e-2])),
                  "output_dt": 0.05},
        "limits": dict(LIMITS),
    }
    if draw(st.booleans()):
        data["surface"] = {"alpha_count": draw(st.sampled_from([2, 3, 5]))}
    for _ in range(draw(st.integers(min_value=0, max_value=3))):
        table = draw(st.sampled_from([*TOP_KEYS, "element", "top"]))
        value = draw(hostile)
        remove = draw(st.integers(min_value=0, max_value=5)) == 0
        if table == "top":
            data[draw(st.sampled_from(["title", "system", "solve", "initial", "nope"]))] = value
        elif table == "element":
            if not data["element"]:
                data["element"].append({"kind": "spring", "arm": 1.0, "stiffness": 1.0})
            item = draw(st.sampled_from(data["element"]))
            key = draw(st.sampled_from(ELEMENT_KEYS))
            item.pop(key, None) if remove else item.__setitem__(key, value)
        else:
            if not isinstance(data.get(table), dict):
                data[table] = {}
            key = draw(st.sampled_from(TOP_KEYS[table]))
            data[table].pop(key, None) if remove else data[table].__setitem__(key, value)
    return data


commands = st.sampled_from(["validate", "simulate", "simulate", "modes", "surface"])


def to_toml(data: dict[str, Any]) -> str | None:
    """TOML text of ``data``; None when TOML cannot hold it (NUL in a key, say)."""
    try:
        return tomli_w.dumps(data)
    except (TypeError, ValueError, RecursionError):
        return None


def check_run(text: str, command: str) -> int:
    """Run ``fpend COMMAND cfg.toml -o out.h5`` in a scratch folder and assert the contract."""
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        (folder / "cfg.toml").write_text(text)
        argv = [command, str(folder / "cfg.toml")]
        if command != "validate":
            argv += ["-o", str(folder / "out.h5")]
        old = os.environ.pop("FPEND_DEBUG", None)
        try:
            result = invoke(argv, catch_exceptions=True)  # the click command built once (cli_in_process)
        finally:
            if old is not None:
                os.environ["FPEND_DEBUG"] = old
        stderr = result.stderr
        code = result.exit_code
        where = f"fpend {command} on\n{text}\nexit {code}, stderr:\n{stderr}\n{result.exception!r}"
        assert code in (0, 2, 3), where
        assert "Traceback" not in stderr, where
        files = {p.name for p in folder.iterdir()}
        if code in (2, 3):
            lines = stderr.splitlines()
            # one line per error (a config may have several, each located), nothing else
            assert lines and all(line.startswith("fpend: error: ") for line in lines), where
            assert len(lines) == 1 or code == 2, where
            assert files == {"cfg.toml"}, where
        elif command != "validate":
            assert files == {"cfg.toml", "out.h5"}, where
            with h5py.File(folder / "out.h5", "r") as f:
                for name in ("trajectory/angle", "trajectory/angular_velocity", "trajectory/time",
                             "surface/T1", "surface/T1tilde", "series/T1", "series/T1tilde"):
                    if name in f:
                        assert np.all(np.isfinite(f[name][()])), where + f"\nnot finite: {name}"
        return code
