"""Shared helpers of the fpend benchmarks (not part of the fpend package).

* thread pinning (BLAS/OpenMP threads = 1, set before numpy is imported),
* fresh-subprocess runs of one case (:func:`run_child`) so that each case's peak memory
  (``VmHWM`` of the child) is its own,
* whole-process timing of a command from outside (:func:`timed_command`, peak memory from
  ``RUSAGE_CHILDREN`` of a one-child wrapper process),
* configs built as TOML text, the shipped reference solutions, plain-text tables.

Run as ``python _common.py --child SCRIPT FUNC ARGS.json`` it is the child side of
:func:`run_child`: it imports SCRIPT, calls ``FUNC(**ARGS)`` and prints the result (a dict) as
one JSON line, with the child's peak resident memory added as ``peak_mib``.
"""

from __future__ import annotations

import os

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
for _name in THREAD_VARS:
    os.environ[_name] = "1"

import importlib.util  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
REFERENCE_DIR = Path(os.environ.get("FPEND_REFERENCE", REPO / "tests" / "data" / "reference"))
RESULT_MARK = "@@fpend-bench-result@@ "
MIB = 1024.0 * 1024.0


# ---- modes and repeats ----------------------------------------------------------------------


def parse_mode(argv: list[str] | None = None, description: str = "") -> str:
    """``default`` | ``quick`` | ``full`` from ``--quick`` / ``--full``."""
    import argparse

    parser = argparse.ArgumentParser(description=description)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--quick", action="store_true", help="smoke run, about 1 minute, fewer repeats")
    group.add_argument("--full", action="store_true", help="every case, no time budget (long)")
    args = parser.parse_args(argv)
    return "quick" if args.quick else "full" if args.full else "default"


def repeats_for(seconds: float, quick: bool = False) -> int:
    """How many timed runs a case of this single-run duration gets (median taken): >= 3."""
    if quick:
        return 3
    if seconds < 0.2:
        return 9
    if seconds < 2.0:
        return 5
    return 3


def median(values) -> float:
    values = [float(v) for v in values]
    return statistics.median(values) if values else float("nan")


# ---- environment of children ----------------------------------------------------------------


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    for name in THREAD_VARS:
        env[name] = "1"
    env.setdefault("MPLBACKEND", "Agg")
    return env


def fpend_command() -> list[str]:
    """The ``fpend`` console script of this interpreter's environment (else ``python -m fpend``)."""
    script = Path(sys.executable).with_name("fpend")
    if script.exists():
        return [str(script)]
    found = shutil.which("fpend")
    return [found] if found else [sys.executable, "-m", "fpend"]


def peak_mib_self() -> float:
    """Peak resident memory of this process (VmHWM; ru_maxrss as a fallback), MiB."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class ChildError(RuntimeError):
    pass


def run_child(script: str | Path, func: str, timeout: float | None = None, **kwargs) -> dict:
    """Run ``func(**kwargs)`` of ``script`` in a fresh interpreter; its dict result plus ``peak_mib``."""
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".json", prefix="fpend-bench-args-", delete=False) as args:
        json.dump(kwargs, args)  # a file, not argv: configs of 10000 pendula are long
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(Path(script).resolve()), func, args.name]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=child_env())
    except subprocess.TimeoutExpired as err:
        raise ChildError(f"{func}: timed out after {timeout:.0f} s") from err
    finally:
        os.unlink(args.name)
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith(RESULT_MARK):
            return json.loads(line[len(RESULT_MARK):])
    tail = "\n".join((proc.stderr or "").strip().splitlines()[-15:])
    raise ChildError(f"{func} failed (exit {proc.returncode}):\n{tail}")


def _child_main(argv: list[str]) -> None:
    script, func, args_file = argv
    payload = Path(args_file).read_text()
    spec = importlib.util.spec_from_file_location(Path(script).stem + "_bench_child", script)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    result = getattr(module, func)(**json.loads(payload))
    result["peak_mib"] = peak_mib_self()
    sys.stdout.flush()
    print(RESULT_MARK + json.dumps(result), flush=True)


_WRAPPER = r"""
import json, resource, subprocess, sys, time
start = time.perf_counter()
proc = subprocess.run(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
seconds = time.perf_counter() - start
usage = resource.getrusage(resource.RUSAGE_CHILDREN)
peak = usage.ru_maxrss
print(json.dumps({"seconds": seconds, "peak_kib": peak, "returncode": proc.returncode,
                  "cpu_seconds": usage.ru_utime + usage.ru_stime,
                  "stdout": proc.stdout.decode(errors="replace")[-4000:],
                  "stderr": proc.stderr.decode(errors="replace")[-4000:]}))
"""


def timed_command(cmd: list[str], timeout: float | None = None) -> dict:
    """Wall time of ``cmd`` as a whole process, timed from outside, its CPU time (user + system,
    ``cpu_seconds``: less sensitive than wall time to other processes sharing the cores) and its
    peak memory (MiB).

    A fresh wrapper interpreter starts ``cmd`` as its only child, so ``RUSAGE_CHILDREN`` is the
    peak of that one process. Raises ChildError when the command fails.
    """
    wrapper = subprocess.run([sys.executable, "-c", _WRAPPER, *cmd], capture_output=True, text=True,
                             timeout=timeout, env=child_env())
    if wrapper.returncode != 0:
        raise ChildError(f"wrapper failed: {wrapper.stderr.strip()[-2000:]}")
    out = json.loads(wrapper.stdout.strip().splitlines()[-1])
    if out["returncode"] != 0:
        raise ChildError(f"{' '.join(cmd)} exited {out['returncode']}: {out['stderr'].strip()[-2000:]}")
    out["peak_mib"] = out["peak_kib"] / 1024.0
    return out


def fpend_simulate(config: Path, output: Path, timeout: float | None = None) -> dict:
    """``fpend simulate CONFIG -o OUTPUT --quiet`` as a whole process (:func:`timed_command`),
    plus ``solve_seconds``, the root attribute of the file it wrote."""
    result = timed_command([*fpend_command(), "simulate", str(config), "-o", str(output), "--quiet"],
                           timeout=timeout)
    result["solve_seconds"] = read_solve_seconds(output)
    return result


def count_steps(config: dict) -> int:
    """The number of steps fpend's stepper takes for a config (its own step plan, not run)."""
    from fpend.backends.grid import step_segments
    from fpend.backends.timestep import plan_steps

    model, options = build(config)
    outputs, layer, _ = plan_steps(model, options)
    return int(sum(seg[2] for seg in step_segments(options.t_end, options.dt, outputs, layer)))


def soe_nodes(config: dict) -> int:
    """How many exponentials fpend's SOE kernel uses for a creep config (0 without creep)."""
    from fpend.backends.step_plan import compress_memory, kernel_delta, plan_steps
    from fpend.memory import soe_kernel

    model, options = build(config)
    if not model.creep:
        return 0
    _, _, min_step = plan_steps(model, options)
    delta = kernel_delta(options, min_step)
    return max(len(soe_kernel(g.alpha, delta, options.t_end, options.tolerance,
                              compress_memory(g.alpha, g.elements.count, options, delta)).rates) for g in model.creep)


def read_solve_seconds(path: Path) -> float:
    import h5py

    with h5py.File(path, "r") as f:
        return float(f.attrs["solve_seconds"])


def read_trajectory(path: Path):
    import h5py
    import numpy as np

    with h5py.File(path, "r") as f:
        return np.asarray(f["trajectory/time"]), np.asarray(f["trajectory/angle"])


# ---- configs --------------------------------------------------------------------------------


def toml_text(config: dict) -> str:
    import tomli_w

    return tomli_w.dumps(config)


def write_config(folder: Path, name: str, config: dict) -> Path:
    path = Path(folder) / f"{name}.toml"
    path.write_text(toml_text(config))
    return path


def chain_angles(n: int, amplitude: float = 0.1) -> list[float]:
    """A deterministic, non-modal initial shape: amplitude * sin(0.7 k + 1), k = 0..n-1."""
    return [round(amplitude * math.sin(0.7 * k + 1.0), 9) for k in range(n)]


def creep_chain(n: int, steps: int, *, dt: float = 1e-3, history: str = "soe", output_samples: int | None = 100,
                output_dt: float | None = None, alpha: float = 0.5, gravity_model: str = "linear") -> dict:
    """The scaling chain: n pendula, unit mass/length/arm, gravity g = 1 (``gravity_model``
    linear, or exact: a Newton solve every step), a spring (c = 0.5) and a Riemann-Liouville
    creep element (c_alpha = 0.6, alpha) on every link, t_end = steps * dt. A free chain; n = 1
    has no pendulum-pendulum link, so it is linked to the wall (``ends = "fixed-free"``) to carry
    the elements at all."""
    t_end = steps * dt
    solve: dict = {"backend": "timestep", "t_end": t_end, "dt": dt, "history": history}
    if output_dt is not None:
        solve["output_dt"] = output_dt
    elif output_samples:
        solve["output_dt"] = max(dt, t_end / output_samples)
    return {
        "title": f"benchmark creep chain n={n}",
        "system": {"pendula": n, "mass": 1.0, "length": 1.0, "gravity": 1.0, "gravity_model": gravity_model,
                   "ends": "free" if n > 1 else "fixed-free"},
        "element": [
            {"kind": "spring", "arm": 1.0, "stiffness": 0.5},
            {"kind": "creep", "arm": 1.0, "c0": 0.0, "c_alpha": 0.6, "alpha": alpha},
        ],
        "initial": {"angle": chain_angles(n), "velocity": [0.0] * n},
        "solve": solve,
    }


# ---- reference solutions (tests/data/reference) ------------------------------------------------


def reference_names(patterns: list[str]) -> list[str]:
    names: list[str] = []
    for pattern in patterns:
        for path in sorted(REFERENCE_DIR.glob(pattern + ".json")):
            if path.stem not in names and path.with_suffix(".npz").exists():
                names.append(path.stem)
    return names


def load_reference(name: str):
    import numpy as np

    meta = json.loads((REFERENCE_DIR / f"{name}.json").read_text())
    with np.load(REFERENCE_DIR / f"{name}.npz") as data:
        arrays = {key: np.asarray(data[key]) for key in data.files}
    return meta, arrays


def reference_config(meta: dict, *, dt: float = 1e-3, t_end: float | None = None,
                     output_dt: float | None = None) -> dict:
    """The fpend config of a reference case (tests/data/reference/README.md, 'Families')."""
    p = meta["parameters"]
    family = meta["family"]
    ic = meta["initial_conditions"]
    grid = meta["time_grid"]
    derivative = "caputo" if meta.get("definition") == "Caputo" else "riemann-liouville"
    if family == "A":
        n, ends, gravity = 1, "fixed-free", p["omega0tilde2"]
        elements = [{"kind": "creep", "arm": 1.0, "c0": p["omega002"], "c_alpha": p["a"], "alpha": p["alpha"],
                     "derivative": derivative}]
    elif family == "B":
        n, ends, gravity = 2, "free", p["w2"]
        elements = [{"kind": "spring", "arm": 1.0, "stiffness": p["omega002"]},
                    {"kind": "creep", "arm": 1.0, "c0": 0.0, "c_alpha": p["a"], "alpha": p["alpha"],
                     "derivative": derivative}]
    elif family == "C":
        n, ends, gravity = int(p["n"]), "free", p["w2"]
        elements = [{"kind": "spring", "arm": 1.0, "stiffness": p["wc2"]},
                    {"kind": "creep", "arm": 1.0, "c0": 0.0, "c_alpha": p["a"], "alpha": p["alpha"],
                     "derivative": derivative}]
    elif family in ("D", "CH"):
        n = 1 if family == "D" else int(p["n"])
        ends = "fixed-free" if family == "D" else "free"
        gravity = p["w2"]
        elements = [{"kind": "hereditary", "arm": 1.0, "stiffness": p["wh2"],
                     "stiffness_long": p["wh2"] * p["ctilde"] / p["c"], "relaxation_time": p["nrel"]}]
    else:
        raise ValueError(f"unknown family {family!r}")
    return {
        "title": f"reference case {meta['name']}",
        "system": {"pendula": n, "mass": 1.0, "length": 1.0, "gravity": float(gravity),
                   "gravity_model": "linear", "ends": ends},
        "element": elements,
        "initial": {"angle": [float(x) for x in ic["q0"]], "velocity": [float(x) for x in ic["v0"]]},
        "solve": {"backend": "timestep", "t_end": float(t_end if t_end is not None else grid["T"]),
                  "dt": dt, "output_dt": float(output_dt if output_dt is not None else grid["dt"])},
    }


def relative_error(t, q, t_ref, q_ref, tol: float = 1e-9) -> tuple[float, int]:
    """max |q - q_ref| / max |q_ref| over the times the two grids share; (error, shared count)."""
    import numpy as np

    t, q, t_ref, q_ref = (np.asarray(a, dtype=float) for a in (t, q, t_ref, q_ref))
    if q.ndim == 1:
        q = q[:, None]
    if q_ref.ndim == 1:
        q_ref = q_ref[:, None]
    idx = np.clip(np.searchsorted(t, t_ref - tol), 0, len(t) - 1)
    match = np.abs(t[idx] - t_ref) <= tol * max(1.0, float(np.max(np.abs(t_ref))))
    if not np.any(match):
        return float("nan"), 0
    diff = np.max(np.abs(q[idx[match]] - q_ref[match]))
    return float(diff / np.max(np.abs(q_ref[match]))), int(match.sum())


# ---- in-process timing of fpend's integrate (used inside children) -------------------------


def build(config: dict):
    """(model, options) of a config dict through fpend's own parser and model assembly."""
    from fpend.api import Run, stepper_options
    from fpend.config import parse_config_text
    from fpend.model import build_model

    loaded = parse_config_text(toml_text(config), source="<benchmark>")
    model = build_model(loaded.config)
    return model, stepper_options(Run(loaded, model))


def integrate_once(model, options, compiled: bool = True):
    """One integrate() run with a sink keeping the output; (seconds, counters, t, q); the run's
    CPU time (process time) is in ``counters["cpu_seconds"]``."""
    import numpy as np

    from fpend.backends.timestep import integrate

    chunks: list = []
    start = time.perf_counter()
    cpu_start = time.process_time()
    counters = integrate(model, options, lambda t, q, v: chunks.append((t, q)), compiled=compiled)
    seconds = time.perf_counter() - start
    counters = {**counters, "cpu_seconds": time.process_time() - cpu_start}
    t = np.concatenate([c[0] for c in chunks])
    q = np.concatenate([c[1] for c in chunks])
    return seconds, counters, t, q


def compiled_path_applies(model, options) -> bool | None:
    """fpend's own test of whether the compiled step loop serves this model (None: unknown)."""
    for name in ("fpend.backends.compiled", "fpend.backends.timestep"):
        try:
            module = importlib.import_module(name)
            return bool(module.compiled_applies(model, options))
        except (ImportError, AttributeError):
            continue
    return None


def measure_case(config: dict, budget: float | None = None, probe_steps: int | None = None,
                 exponent: float = 1.0, save: str | None = None, quick: bool = False,
                 repeats: int | None = None, compiled: bool = True) -> dict:
    """Child side of one timed case: time fpend's integrate() on ``config``.

    1. a short warm-up run (its time is returned as ``cold_seconds``: the first call in a
       process pays numba's cache load or compile);
    2. with ``probe_steps``, a probe run of that many steps whose time, scaled by
       ``(steps/probe)^exponent``, predicts one full run; if ``3 x`` that exceeds ``budget`` the
       case is skipped (``skipped`` = True, ``predicted`` = seconds);
    3. the timed runs (>= 3, more when short), the first one's output saved to ``save`` (npz).
    """
    import dataclasses

    import numpy as np

    model, options = build(config)
    uses_compiled = compiled_path_applies(model, options) if compiled else False
    nominal = int(round(options.t_end / options.dt))
    short = min(options.t_end, 50 * options.dt)
    warm = dataclasses.replace(options, t_end=short, output_dt=min(options.output_dt, short))
    cold_seconds, _, _, _ = integrate_once(model, warm, compiled)
    result: dict = {"compiled": uses_compiled, "cold_seconds": cold_seconds, "nominal_steps": nominal}
    if probe_steps and nominal > probe_steps:
        # probe runs; exponent 1: t = b s from one probe; exponent 2: t = b s + c s^2 fitted to two
        points = []
        for size in ([probe_steps] if exponent == 1.0 or nominal <= 2 * probe_steps
                     else [probe_steps, 2 * probe_steps]):
            span = size * options.dt
            probe = dataclasses.replace(options, t_end=span, output_dt=min(options.output_dt, span))
            p_seconds, p_counters, _, _ = integrate_once(model, probe, compiled)
            points.append((size, p_counters["steps"], p_seconds))
        size, p_steps, p_seconds = points[-1]
        estimate = nominal + (p_steps - size)
        if len(points) == 2:
            (_, s1, t1), (_, s2, t2) = points
            c = max((t2 / s2 - t1 / s1) / (s2 - s1), 0.0)
            b = max(t1 / s1 - c * s1, 0.0)
            predicted = b * estimate + c * estimate**2
        else:
            predicted = p_seconds * (estimate / p_steps) ** exponent
        result["predicted"] = predicted
        if budget is not None and 3 * predicted > budget:
            result.update(skipped=True, steps=estimate)
            return result
    seconds, counters, t, q = integrate_once(model, options, compiled)
    times = [seconds]
    cpu = [counters["cpu_seconds"]]
    if save:
        np.savez(save, t=t, q=q)
    del t, q
    count = repeats or repeats_for(seconds, quick)
    if budget is not None and repeats is None:
        count = max(3, min(count, int(budget // max(seconds, 1e-9))))
    for _ in range(count - 1):
        seconds, more, _, _ = integrate_once(model, options, compiled)
        times.append(seconds)
        cpu.append(more["cpu_seconds"])
    result.update(skipped=False, seconds=times, median=median(times), steps=counters["steps"],
                  min_step=counters.get("min_step"), cpu_seconds=cpu, cpu_median=median(cpu))
    return result


def numpy_soe(n: int, nodes: int, steps: int, repeats: int = 3) -> dict:
    """The bare numpy SOE update loop, U of shape (n, nodes), timed ``repeats`` times.

    ``U = decay * U + w_old * x_old[:, None] + w_new * x_new[:, None]; hist = U @ weights``
    """
    import numpy as np

    rng = np.random.default_rng(1)
    rates = np.geomspace(1e-4, 1e5, nodes)
    h = 1e-3
    decay = np.exp(-rates * h)
    w_old = w_new = 0.5 * h * decay
    weights = rng.random(nodes)
    x_old, x_new = rng.standard_normal(n), rng.standard_normal(n)
    times, cpu = [], []
    for _ in range(repeats):
        U = np.zeros((n, nodes))
        start = time.perf_counter()
        cpu_start = time.process_time()
        for _ in range(steps):
            U = decay * U + w_old * x_old[:, None] + w_new * x_new[:, None]
            hist = U @ weights
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - cpu_start)
    assert np.all(np.isfinite(hist))
    return {"seconds": times, "median": median(times), "steps": steps, "cpu_seconds": cpu, "cpu_median": median(cpu)}


# ---- output ---------------------------------------------------------------------------------


def fmt(value, kind: str = "g") -> str:
    if value is None:
        return "-"
    if isinstance(value, str):
        return value
    if isinstance(value, float) and not math.isfinite(value):
        return "-"
    if kind == "int":
        return f"{int(value):d}"
    if kind == "s":
        return f"{value:.4g}"
    if kind == "rate":
        return f"{value:.4g}"
    if kind == "err":
        return f"{value:.2e}"
    if kind == "mib":
        return f"{value:.1f}"
    return f"{value:g}"


class Table:
    """A plain text table; rows are added as dicts, printed as aligned columns."""

    def __init__(self, title: str, columns: list[tuple[str, str, str]]) -> None:
        # columns: (key, header, kind)
        self.title = title
        self.columns = columns
        self.rows: list[list[str]] = []

    def add(self, **values) -> None:
        self.rows.append([fmt(values.get(key), kind) for key, _, kind in self.columns])

    def render(self) -> str:
        headers = [header for _, header, _ in self.columns]
        widths = [max(len(h), *(len(r[i]) for r in self.rows)) if self.rows else len(h)
                  for i, h in enumerate(headers)]
        lines = [self.title, "  ".join(h.ljust(w) if i == 0 else h.rjust(w) for i, (h, w) in enumerate(zip(headers, widths)))]
        lines.append("  ".join("-" * w for w in widths))
        for row in self.rows:
            lines.append("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths))))
        return "\n".join(lines)

    def print(self) -> None:
        print(self.render(), flush=True)
        print(flush=True)


STANDARD_COLUMNS = [
    ("case", "case", "str"),
    ("n", "n", "int"),
    ("steps", "steps", "int"),
    ("seconds", "median s", "s"),
    ("rate", "steps/s", "rate"),
    ("error", "max error", "err"),
    ("peak", "peak MiB", "mib"),
]


def path_note(compiled) -> str:
    return "" if compiled else (", NOT the compiled path" if compiled is False else ", path unknown")


def check_line(name: str, ok: bool, detail: str) -> str:
    return f"{'PASS' if ok else 'FAIL'}  {name}: {detail}"


def load_text() -> str:
    try:
        one, five, _ = os.getloadavg()
        return f"load average {one:.2f} (1 min), {five:.2f} (5 min)"
    except OSError:
        return "load average unknown"


def header(script: str, mode: str) -> None:
    import numpy as np

    try:
        import fpend

        version = getattr(fpend, "__version__", "?")
    except Exception:  # pragma: no cover - reported, not fatal
        version = "not importable"
    print(f"{script} ({mode} mode) - fpend {version}, numpy {np.__version__}, python {sys.version.split()[0]}, "
          f"{os.cpu_count()} cpus, BLAS/OpenMP threads pinned to 1; {load_text()}", flush=True)
    print(flush=True)


class Stopwatch:
    def __init__(self) -> None:
        self.start = time.perf_counter()

    def seconds(self) -> float:
        return time.perf_counter() - self.start

    def __str__(self) -> str:
        return f"{time.perf_counter() - self.start:.0f} s"


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "--child":
        _child_main(sys.argv[2:])
    else:
        print(__doc__)


def measure_references(patterns: list[str], mode: str, work: Path, table: "Table"):
    """Run every matching reference case at dt = 1e-3 in a child process; yield
    ``(name, meta, config, result, error)`` per case that ran (a failed one is added to ``table``
    as a FAILED row), with error = max|q - q_ref| / max|q_ref| on the shared samples."""
    import numpy as np

    for name in reference_names(patterns):
        meta, ref = load_reference(name)
        config = reference_config(meta, dt=1e-3)
        save = work / f"ref_{name}.npz"
        try:
            res = run_child(Path(__file__).resolve(), "measure_case", timeout=600, config=config, save=str(save),
                            quick=mode == "quick")
        except ChildError as err:
            table.add(case=name, n=config["system"]["pendula"], note=f"FAILED: {str(err).splitlines()[-1]}")
            continue
        with np.load(save) as data:
            error, shared = relative_error(data["t"], data["q"], ref["t"], ref["q"])
        res["shared_samples"] = shared
        yield name, meta, config, res, error
