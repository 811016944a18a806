"""Benchmark of accuracy on request (`solve.accuracy`, docs/NUMERICS.md "Accuracy on request"):
true error, estimate and cost against the cheapest fixed dt that meets the same bound.

    python benchmarks/accuracy.py [--full]        # chain + thermo reference cases, double pendulum
    python benchmarks/accuracy.py --quick         # one chain case per family + the double pendulum
    python benchmarks/accuracy.py --only D_1,B_2  # these cases
    python benchmarks/accuracy.py --breakdown     # the controlled runs only, run by run (no fixed dt)

For each case and accuracy 1e-6, 1e-8, 1e-10: the controlled run's step D, its steps (all runs:
probe, rungs and repeats included), estimate, true error (against tests/data/reference, or for the
large-swing nonlinear double pendulum over 4 s against a Richardson run at dt = 1e-5) and wall
time; then the cheapest fixed dt meeting the bound, found by bisection over the steps per output
interval m (dt = output_dt/m, the grids a fixed dt can take) for the Richardson pair and for the
plain scheme (searched only where it could take fewer steps than the pair), its steps and time,
and the ratios controlled / cheapest in steps (the robust measure on a loaded machine) and in
time (one run each, after a warm-up: noisy under load). PASS when every true error is below the
bound and every step ratio is at most 2.

With --breakdown only the controlled runs are made, each printed run by run (the probe, the rungs
of the ladder, the final run and its repeats: steps per output interval m, steps, wall time and
estimate of each), then the shares of steps and wall time of each role over all rows.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from accuracy_cases import chain_case, double_pendulum, solve, thermo_case, thermo_names  # noqa: E402
from reference import case_names  # noqa: E402

ACCURACIES = (1e-6, 1e-8, 1e-10)
QUICK = ["A_r1by16_al0.10", "AC_r1by16_al0.90", "B_2", "C_n3", "D_5_fast", "CH_n3"]
RATIO_LIMIT = 2.0
DOUBLE_PENDULUM_T_END = 4.0
MAX_M = 1 << 16  # steps per output interval searched at most


def timed(text: str, **overrides):
    """A run timed as a fresh process would see it: the memory kernels kept by earlier runs of this
    process (fpend.memory's cache, which the bisection's runs fill) are forgotten first."""
    from fpend.memory import clear_soe_cache

    clear_soe_cache()
    start = time.perf_counter()
    solution = solve(text, **overrides)
    return solution, time.perf_counter() - start


def smallest_m(meets, upper: int) -> int | None:
    """The smallest m in [1, upper] with meets(m) (None if none): doubling from m = 1 to the first m
    that meets the bound, then bisection between it and the last that did not. The fine end is not
    asked first: near the error floor (about 4e-11 rad, docs/NUMERICS.md) a finer m can fail again."""
    low, m = 0, 1
    while not meets(m):  # doubling, then bisection between the last two
        if m >= upper:
            return None
        low, m = m, min(2 * m, upper)
    high = m
    while high - low > 1:
        middle = (low + high) // 2
        if meets(middle):
            high = middle
        else:
            low = middle
    return high


def cheapest_fixed(text_of, error_of, accuracy: float, output_dt: float, t_end: float, controlled_steps: float):
    """(dt, steps, seconds, kind) of the cheapest fixed dt meeting the bound: the pair and the plain
    scheme, each at the smallest m = output_dt/dt that meets it."""
    def error(m: int, kind: str) -> float:
        solution = solve(text_of(dt=output_dt / m), extrapolate=kind)
        return error_of(solution.t, solution.q)

    # the pair (3 t_end m / output_dt steps): searched up to 4x the controlled run's steps
    pair_cap = int(min(MAX_M, max(2, math.ceil(4.0 * controlled_steps * output_dt / (3.0 * t_end)))))
    m_pair = smallest_m(lambda m: error(m, "richardson") <= accuracy, pair_cap)
    best = None
    if m_pair is not None:
        solution, seconds = timed(text_of(dt=output_dt / m_pair), extrapolate="richardson")
        best = (output_dt / m_pair, solution.counters["steps"], seconds, "pair")
    # plain: a candidate only below the pair's steps (about 3x per m)
    plain_cap = 3 * m_pair if m_pair is not None else pair_cap
    m_plain = smallest_m(lambda m: error(m, "none") <= accuracy, min(MAX_M, plain_cap))
    if m_plain is not None:
        solution, seconds = timed(text_of(dt=output_dt / m_plain))
        if best is None or solution.counters["steps"] < best[1]:
            best = (output_dt / m_plain, solution.counters["steps"], seconds, "plain")
    return best


def cases(quick: bool, only: list[str] | None):
    chains = QUICK if quick else case_names(("A", "AC", "B", "C", "D", "CH"))
    thermo = [] if quick else thermo_names()
    if only is not None:
        chains = [n for n in chains + case_names(("A", "AC", "B", "C", "D", "CH")) if n in only]
        chains = list(dict.fromkeys(chains))
        thermo = [n for n in thermo_names() if n in only]
    if only is None or "double_pendulum" in only:
        yield ("double_pendulum", *double_pendulum_case())
    for name in chains:
        yield (name, *chain_case(name))
    for name in thermo:
        yield (name, *thermo_case(name))


def double_pendulum_case():
    reference = solve(double_pendulum(DOUBLE_PENDULUM_T_END, "dt = 1e-5\n"), extrapolate="richardson")

    def text(accuracy=None, dt=None):
        return double_pendulum(DOUBLE_PENDULUM_T_END, f"accuracy = {accuracy!r}\n" if accuracy is not None
                               else f"dt = {dt!r}\n")

    def error(t, q):
        return float(np.max(np.abs(q - reference.q)))

    return text, error, 0.01


def traced_runs() -> list[dict]:
    """Record every run of the levels the controller makes (wrapping accuracy.run_levels): the
    list is cleared by the caller before each controlled run."""
    from fpend.backends import accuracy

    runs: list[dict] = []
    run_levels = accuracy.run_levels

    def traced(model, options, step, probe_m, progress, compiled, sink, abandon, recorded, rung, *args, **kwargs):
        start = time.perf_counter()
        attempt = run_levels(model, options, step, probe_m, progress, compiled, sink, abandon, recorded, rung,
                             *args, **kwargs)
        runs.append({"m": step, "rung": rung, "steps": attempt.steps, "seconds": time.perf_counter() - start,
                     "estimate": attempt.worst, "abandoned": attempt.outcome != "done"})
        return attempt

    accuracy.run_levels = traced
    return runs


def roles(runs: list[dict]) -> list[str]:
    """probe (the first run; output probe when it is the output), rung (of the ladder, not the
    output), output rung, run (the final one), repeat (a final run abandoned or missed, repeated)."""
    names = []
    for i, run in enumerate(runs):
        last = i == len(runs) - 1
        if i == 0:
            names.append("output probe" if last else "probe")
        elif run["rung"]:
            names.append("output rung" if last else "rung")
        else:
            names.append("run" if last else "repeat")
    return names


def breakdown(quick: bool, only: list[str] | None) -> int:
    """The controlled runs only, run by run, and the shares of each role (module docstring)."""
    runs = traced_runs()
    totals: dict[str, list[float]] = {}
    probe_shares = []
    warmed = False
    for name, text_of, _, _ in cases(quick, only):
        for accuracy in ACCURACIES:
            if not warmed:
                solve(text_of(accuracy=accuracy))
                warmed = True
            runs.clear()
            solution, seconds = timed(text_of(accuracy=accuracy))
            parts = []
            for role, run in zip(roles(runs), runs):
                parts.append(f"{role} m={run['m']} {run['steps']:.0f} steps {1e3 * run['seconds']:.0f} ms"
                             f" est {run['estimate']:.2e}{' abandoned' if run['abandoned'] else ''}")
                slot = totals.setdefault(role, [0.0, 0.0])
                slot[0] += run["steps"]
                slot[1] += run["seconds"]
            steps = sum(run["steps"] for run in runs)
            probe_shares.append((runs[0]["steps"] / steps, runs[0]["seconds"] / sum(r["seconds"] for r in runs)))
            print(f"{name:18s} {accuracy:8.0e} {solution.counters['steps']:9.0f} steps {seconds * 1e3:6.0f} ms: "
                  + "; ".join(parts), flush=True)
    all_steps = sum(v[0] for v in totals.values())
    all_seconds = sum(v[1] for v in totals.values())
    for role, (steps, seconds) in totals.items():
        print(f"{role:12s} {steps / all_steps:6.1%} of the steps, {seconds / all_seconds:6.1%} of the wall time,"
              f" {1e6 * seconds / max(steps, 1.0):.2f} us per step")
    print(f"the probe per row (median): {np.median([p[0] for p in probe_shares]):.1%} of the steps,"
          f" {np.median([p[1] for p in probe_shares]):.1%} of the wall time")
    return 0


def main() -> int:
    quick = "--quick" in sys.argv
    only = sys.argv[sys.argv.index("--only") + 1].split(",") if "--only" in sys.argv else None
    if "--breakdown" in sys.argv:
        return breakdown(quick, only)
    header = (f"{'case':18s} {'accuracy':>8s} {'D':>9s} {'steps':>9s} {'estimate':>9s} {'error':>9s} {'time s':>7s}"
              f" | {'fixed dt':>9s} {'kind':>5s} {'steps':>9s} {'time s':>7s} | {'steps x':>7s} {'time x':>6s}")
    print(header)
    print("-" * len(header), flush=True)
    failures, under, ratios, walls, honesty = 0, 0, [], [], []
    warmed = False
    for name, text_of, error_of, output_dt in cases(quick, only):
        for accuracy in ACCURACIES:
            if not warmed:
                solve(text_of(accuracy=accuracy))  # compiled kernel loaded once before any timing
                warmed = True
            try:
                solution, seconds = timed(text_of(accuracy=accuracy))
            except Exception as err:  # a refused request is a failed row, not a crash
                print(f"{name:18s} {accuracy:8.0e} failed: {err}", flush=True)
                failures += 1
                continue
            counters = solution.counters
            error = error_of(solution.t, solution.q)
            fixed = cheapest_fixed(text_of, error_of, accuracy, output_dt, float(solution.t[-1]), counters["steps"])
            if fixed is None:
                print(f"{name:18s} {accuracy:8.0e} {counters['dt_used']:9.3g} {counters['steps']:9.0f}"
                      f" {counters['estimated_error']:9.2e} {error:9.2e} {seconds:7.2f} | no fixed dt up to"
                      " 4x its steps meets the bound", flush=True)
                failures += error > accuracy
                continue
            dt, steps, fixed_seconds, kind = fixed
            ratio = counters["steps"] / steps
            ratios.append(ratio)
            walls.append(seconds / fixed_seconds)
            honesty.append(counters["estimated_error"] / error if error > 0 else math.inf)
            ok = error <= accuracy and ratio <= RATIO_LIMIT
            failures += not ok
            under += error > counters["estimated_error"]
            note = "" if error <= counters["estimated_error"] else "  (estimate < error)"
            print(f"{name:18s} {accuracy:8.0e} {counters['dt_used']:9.3g} {counters['steps']:9.0f}"
                  f" {counters['estimated_error']:9.2e} {error:9.2e} {seconds:7.2f} | {dt:9.3g} {kind:>5s}"
                  f" {steps:9.0f} {fixed_seconds:7.2f} | {ratio:7.2f} {seconds / fixed_seconds:6.2f}"
                  f"{'' if ok else '  FAIL'}{note}", flush=True)
    if ratios:
        print(f"step ratio: median {np.median(ratios):.2f}, max {max(ratios):.2f} over {len(ratios)} rows,"
              f" at most {RATIO_LIMIT:g} on {sum(r <= RATIO_LIMIT for r in ratios)}; wall-time ratio median"
              f" {np.median(walls):.2f}; estimate / true error: min {min(honesty):.3f}, median"
              f" {np.median(honesty):.2f}, below 1 on {under} rows")
    print(("PASS" if failures == 0 else f"FAIL ({failures} rows)")
          + f": error <= accuracy and steps <= {RATIO_LIMIT:g} x the cheapest fixed dt")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
