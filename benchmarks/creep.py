"""Benchmark of fractional creep elements: accuracy, steps/s, peak memory, acceptance checks.

    python benchmarks/creep.py            # default, about 7-10 minutes
    python benchmarks/creep.py --quick    # smoke run, about 1 minute, fewer repeats and cases
    python benchmarks/creep.py --full     # every combination, no time budget (hours)

1. Reference cases (tests/data/reference: C_n3, C_n5, C_n10, A_*, B_*, plus AC_* and C_n5C):
   dt = 1e-3, output_dt = the reference grid spacing, error = max |q - q_ref| / max |q_ref|.
2. Scaling: a creep chain (spring + creep element alpha = 0.5, linear gravity) with
   n = 1, 100, 1000, 10000 pendula and N = 1e4, 1e5, 1e6 steps through fpend's SOE mode (the
   compiled path), the full-history mode (O(N^2)) for N <= 2e4 and n <= 100, and beside them a
   bare numpy SOE update loop of size (n, 50).
3. Acceptance runs of `fpend simulate` (n = 1000 chain, linear and exact gravity, 2e4 / 6e4 steps
   against the numpy loop), 4. cost per step at n = 10,000 against n = 1000, and the acceptance
   checks (PASS/FAIL lines; wall-time ratios, with CPU-time ratios beside them).

Times are medians of >= 3 runs (more when a run is short). Each case runs in a fresh
subprocess whose peak resident memory (VmHWM) is the "peak MiB" column.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

import _common as C  # noqa: E402

COMMON = Path(C.__file__).resolve()

FULL_HISTORY_MAX_STEPS = 20_000
FULL_HISTORY_MAX_N = 100
NUMPY_NODES = 50

SETTINGS = {
    # reference cases, scaling grid, per-case budget (s, for all runs of one case), acceptance repeats
    "quick": dict(refs=["C_n3", "A_r1_al0.50", "B_1"], ns=[1, 100, 1000], steps=[10_000], budget=15.0,
                  full_n=[1], accept_runs=1, memory_steps=60_000, extra_steps=[], deadline=40.0,
                  size_steps=2_000, size_runs=1),
    "default": dict(refs=["C_n3", "C_n5", "C_n10", "A_*", "B_*", "AC_*", "C_n5C"], ns=[1, 100, 1000, 10_000],
                    steps=[10_000, 100_000, 1_000_000], budget=120.0, full_n=[1, 100], accept_runs=3,
                    memory_steps=200_000, extra_steps=[], deadline=420.0, size_steps=10_000, size_runs=3),
    "full": dict(refs=["C_n3", "C_n5", "C_n10", "A_*", "B_*", "AC_*", "C_n5C"], ns=[1, 100, 1000, 10_000],
                 steps=[10_000, 100_000, 1_000_000], budget=float("inf"), full_n=[1, 100], accept_runs=5,
                 memory_steps=200_000, extra_steps=[FULL_HISTORY_MAX_STEPS], deadline=float("inf"),
                 size_steps=10_000, size_runs=5),
}


def numpy_steps(n: int) -> int:
    """Steps of the numpy baseline per size (its cost per step does not depend on N)."""
    return {1: 100_000, 100: 20_000, 1000: 20_000}.get(n, 1_000)


def reference_table(settings: dict, mode: str, work: Path) -> list[float]:
    table = C.Table("1. Reference cases (dt = 1e-3, output_dt = reference grid; error = max|q - q_ref| / max|q_ref|)",
                    [*C.STANDARD_COLUMNS, ("note", "note", "str")])
    colds = []
    for name, meta, config, res, error in C.measure_references(settings["refs"], mode, work, table):
        shared = res["shared_samples"]
        p = meta["parameters"]
        note = f"{meta.get('definition')}, alpha={p.get('alpha')}, {shared} samples"
        note += C.path_note(res["compiled"])
        colds.append(res["cold_seconds"])
        table.add(case=name, n=config["system"]["pendula"], steps=res["steps"], seconds=res["median"],
                  rate=res["steps"] / res["median"], error=error, peak=res["peak_mib"], note=note)
    table.print()
    return colds


def scaling_table(settings: dict, mode: str, work: Path, clock: C.Stopwatch) -> dict:
    columns = [("case", "case", "str"), ("n", "n", "int"), ("N", "N", "int"), ("steps", "steps", "int"),
               ("seconds", "median s", "s"), ("rate", "steps/s", "rate"), ("np_rate", "numpy steps/s", "rate"),
               ("error", "max error", "err"), ("peak", "peak MiB", "mib"), ("note", "note", "str")]
    budget = settings["budget"]
    table = C.Table(
        "2. Scaling: creep chain (spring + creep alpha = 0.5, linear gravity, dt = 1e-3, 100 output samples;\n"
        "   ends free, except n = 1: linked to the wall, since one free pendulum has no link to carry elements);\n"
        f"   soe = fpend's SOE mode (compiled path), full = history=\"full\" (O(N^2) reference);\n"
        f"   numpy = bare SOE update loop, U of shape (n, {NUMPY_NODES}), its steps/s beside fpend's;\n"
        "   max error of a soe row = max|q_soe - q_full| / max|q_full| at the same n, N (where a full run exists);\n"
        f"   a case whose 3 runs are predicted (from a probe run) to take > {budget:g} s is skipped",
        columns)
    numpy_rates: dict[int, float] = {}
    soe_peaks: dict[int, dict[int, float]] = {}
    for n in settings["ns"]:
        steps = numpy_steps(n) // (4 if mode == "quick" else 1)
        res = C.run_child(COMMON, "numpy_soe", timeout=1200, n=n, nodes=NUMPY_NODES, steps=steps,
                          repeats=3 if mode == "quick" or n >= 1000 else 5)
        numpy_rates[n] = steps / res["median"]
        table.add(case=f"numpy soe ({n} x {NUMPY_NODES})", n=n, N=steps, steps=steps, seconds=res["median"],
                  rate=numpy_rates[n], peak=res["peak_mib"], note=f"{len(res['seconds'])} runs")
    for n in settings["ns"]:
        grid = sorted(set(settings["steps"]) | (set(settings["extra_steps"]) if n in settings["full_n"] else set()))
        for N in grid:
            rows = []
            for history in ("full", "soe"):
                if history == "full" and (n not in settings["full_n"] or N > FULL_HISTORY_MAX_STEPS
                                          or n > FULL_HISTORY_MAX_N):
                    continue
                config = C.creep_chain(n, N, history=history)
                save = work / f"scale_{history}_{n}_{N}.npz"
                probe = 1000 if history == "full" else 2000
                left = settings["deadline"] - clock.seconds()
                case_budget = min(budget, max(left, 0.0))
                if case_budget < 3.0:
                    rows.append(dict(case=f"fpend {history}", n=n, N=N,
                                     note=f"skipped: the {mode} run's time budget for sections 1-2 is used up"))
                    continue
                try:
                    res = C.run_child(COMMON, "measure_case",
                                      timeout=None if case_budget == float("inf") else 4 * case_budget + 300,
                                      config=config, budget=None if case_budget == float("inf") else case_budget,
                                      probe_steps=probe, exponent=2.0 if history == "full" else 1.0,
                                      save=str(save), quick=mode == "quick")
                except C.ChildError as err:
                    rows.append(dict(case=history, n=n, N=N, note=f"FAILED: {str(err).splitlines()[-1]}"))
                    continue
                row = dict(case=f"fpend {history}", n=n, N=N, steps=res.get("steps"), peak=res["peak_mib"])
                if res.get("skipped"):
                    why = (f"> {budget:g} s" if case_budget >= budget else
                           f"> the {case_budget:.0f} s left of the {mode} run's budget")
                    row.update(note=f"skipped: predicted {3 * res['predicted']:.0f} s for 3 runs {why}")
                    rows.append(row)
                    continue
                row.update(seconds=res["median"], rate=res["steps"] / res["median"],
                           note=f"{len(res['seconds'])} runs" + ("" if history == "full"
                                                                 else C.path_note(res["compiled"])))
                if history == "soe":
                    soe_peaks.setdefault(n, {})[N] = res["peak_mib"]
                    row["np_rate"] = numpy_rates.get(n)
                    nodes = C.soe_nodes(config)
                    row["note"] += f", {nodes} SOE nodes"
                    full_file = work / f"scale_full_{n}_{N}.npz"
                    if full_file.exists():
                        with np.load(full_file) as f_data, np.load(save) as s_data:
                            row["error"] = C.relative_error(s_data["t"], s_data["q"], f_data["t"], f_data["q"])[0]
                else:
                    row["note"] += ", (reference for soe)"
                rows.append(row)
            for row in rows:
                table.add(**row)
    table.print()
    return {"soe_peaks": soe_peaks}


def acceptance(settings: dict, mode: str, work: Path, scaled: dict) -> list[str]:
    lines: list[str] = []
    runs = settings["accept_runs"]
    n = 1000
    # the chain of the scaling table with fpend's default output_dt (0.01 s), linear and exact gravity
    mem_steps = settings["memory_steps"]
    gravities = ("linear", "exact")
    configs = {(g, steps): C.creep_chain(n, steps, output_samples=None, gravity_model=g)
               for g in gravities for steps in (20_000, 60_000)}
    configs[("linear", mem_steps)] = C.creep_chain(n, mem_steps, output_samples=None)
    paths = {key: C.write_config(work, f"accept_{key[0]}_{key[1]}", cfg) for key, cfg in configs.items()}
    taken = {key: C.count_steps(cfg) for key, cfg in configs.items()}
    out = work / "accept.h5"
    for g in gravities:
        C.fpend_simulate(paths[(g, 20_000)], out)  # warm-up: numba cache load or compile, not timed

    table = C.Table("3. Acceptance runs: `fpend simulate CONFIG -o tmp.h5 --quiet` timed from outside "
                    f"(n = {n} creep chain, dt = 1e-3, output_dt = 0.01); cpu = user + system time of the process"
                    + (" - quick mode: 1 run each, indicative only" if mode == "quick" else ""),
                    [("case", "case", "str"), ("n", "n", "int"), ("steps", "steps", "int"),
                     ("seconds", "median s (whole)", "s"), ("cpu", "median cpu s", "s"),
                     ("solve", "median solve_seconds", "s"),
                     ("rate", "steps/s (solve)", "rate"), ("peak", "peak MiB", "mib"), ("note", "note", "str")])
    # rounds of (fpend linear 2e4, fpend exact 2e4, numpy 2e4, fpend linear 6e4, fpend exact 6e4):
    # interleaved, so that all of them see the same machine load
    results: dict[tuple[str, int], list[dict]] = {key: [] for key in configs if key[1] in (20_000, 60_000)}
    numpy_runs = []
    for _ in range(runs):
        for g in gravities:
            results[(g, 20_000)].append(C.fpend_simulate(paths[(g, 20_000)], out))
        numpy_runs.append(C.run_child(COMMON, "numpy_soe", n=1000, nodes=NUMPY_NODES, steps=20_000, repeats=1))
        for g in gravities:
            results[(g, 60_000)].append(C.fpend_simulate(paths[(g, 60_000)], out))

    def med(key: tuple[str, int], field: str) -> float:
        return C.median(r[field] for r in results[key])

    def add(label: str, key: tuple[str, int], found: list[dict]) -> None:
        solve = C.median(r["solve_seconds"] for r in found)
        table.add(case=label, n=n, steps=taken[key], seconds=C.median(r["seconds"] for r in found),
                  cpu=C.median(r["cpu_seconds"] for r in found), solve=solve, rate=taken[key] / solve,
                  peak=max(r["peak_mib"] for r in found), note=f"{len(found)} runs")

    for g in gravities:
        for steps in (20_000, 60_000):
            add(f"chain {g} gravity {steps:.0e}".replace("e+0", "e"), (g, steps), results[(g, steps)])
    if mem_steps not in (20_000, 60_000):
        r_mem = [C.fpend_simulate(paths[("linear", mem_steps)], out)]
        add(f"chain linear gravity {mem_steps:.0e} steps".replace("e+0", "e"), ("linear", mem_steps), r_mem)
    else:
        r_mem = results[("linear", mem_steps)]
    np_seconds = C.median(r["median"] for r in numpy_runs)
    np_cpu = C.median(r["cpu_median"] for r in numpy_runs)
    table.add(case="numpy soe (1000 x 50) 2e4", n=1000, steps=20_000, seconds=np_seconds, cpu=np_cpu,
              rate=20_000 / np_seconds, peak=max(r["peak_mib"] for r in numpy_runs),
              note=f"{len(numpy_runs)} runs, interleaved with the fpend runs (loop time alone)")

    # (a) whole process against the bare numpy update: exact gravity <= 1.0, linear <= 0.7
    for g, goal in (("exact", 1.0), ("linear", 0.7)):
        whole = med((g, 20_000), "seconds")
        cpu = med((g, 20_000), "cpu_seconds")
        lines.append(C.check_line(
            f"(a) 1000-pendulum creep chain, {g} gravity, 2e4 steps, whole process <= {goal:g} x bare numpy SOE "
            "update (1000 x 50, 2e4 steps)",
            whole <= goal * np_seconds,
            f"fpend {whole:.3f} s (median of {runs}, {taken[(g, 20_000)]} steps incl. the graded start) vs numpy "
            f"{np_seconds:.3f} s (median of {runs}); ratio {whole / np_seconds:.2f} (cpu time: {cpu:.3f} / "
            f"{np_cpu:.3f} s = {cpu / np_cpu:.2f})"))
    # (b) 3x the steps costs at most 3.3x the time
    for g in gravities:
        for field, what in (("solve_seconds", "solve_seconds"), ("seconds", "whole-process")):
            lo, hi = med((g, 20_000), field), med((g, 60_000), field)
            lines.append(C.check_line(f"(b) {g} gravity, 6e4 vs 2e4 steps: {what} ratio <= 3.3", hi / lo <= 3.3,
                                      f"{hi:.3f} / {lo:.3f} s = {hi / lo:.2f}"))
    # (c) peak memory does not grow with the steps
    peak20 = med(("linear", 20_000), "peak_mib")
    peak_mem = max(r["peak_mib"] for r in r_mem)
    label = f"{mem_steps:.0e}".replace("e+0", "e")
    lines.append(C.check_line(f"(c) peak memory of `fpend simulate`, {label} vs 2e4 steps (output_dt 0.01), within 10%",
                              peak_mem <= 1.10 * peak20,
                              f"{peak_mem:.1f} MiB vs {peak20:.1f} MiB ({100 * (peak_mem / peak20 - 1):+.1f}%)"))
    peaks = scaled.get("soe_peaks", {}).get(n, {})
    if len(peaks) >= 2:
        lo, hi = min(peaks), max(peaks)
        lines.append(f"      info: with a fixed 100 output samples (scaling table, in-process integrate) the n = {n} "
                     f"chain peaks at {peaks[lo]:.1f} MiB for N = {lo:.0e} and {peaks[hi]:.1f} MiB for N = {hi:.0e} "
                     f"({100 * (peaks[hi] / peaks[lo] - 1):+.1f}%)".replace("e+0", "e"))
    # (d) one creep pendulum (family A), 1e5 steps
    meta, ref = C.load_reference("A_r1_al0.50")
    cfg_a = C.reference_config(meta, dt=1e-3, t_end=100.0)
    path_a = C.write_config(work, "accept_family_a", cfg_a)
    out_a = work / "accept_a.h5"
    C.fpend_simulate(path_a, out_a)  # warm-up
    ra = [C.fpend_simulate(path_a, out_a) for _ in range(runs)]
    t, q = C.read_trajectory(out_a)
    err_a = C.relative_error(t, q, ref["t"], ref["q"])[0]
    warm = C.run_child(COMMON, "measure_case", config=cfg_a, quick=mode == "quick")
    solve_a = C.median(r["solve_seconds"] for r in ra)
    steps_a = C.count_steps(cfg_a)
    table.add(case="family A (A_r1_al0.50) 1e5", n=1, steps=steps_a, seconds=C.median(r["seconds"] for r in ra),
              solve=solve_a, rate=steps_a / solve_a, peak=max(r["peak_mib"] for r in ra),
              note=f"{runs} runs; error vs reference (t <= 50) {err_a:.2e}")
    table.print()
    lines.append(C.check_line(
        "(d) one creep pendulum (family A), 1e5 steps: solve_seconds well under 1 s (taken as < 0.5 s)",
        solve_a < 0.5,
        f"solve_seconds {solve_a:.3f} s in the output file (median of {runs} `fpend simulate` runs; "
        f"{steps_a} steps); in-process after a warm-up {warm['median']:.3f} s, first call in a process "
        f"{warm['cold_seconds']:.3f} s for 50 steps"))
    lines.extend(size_scaling(settings))
    return lines


def size_scaling(settings: dict) -> list[str]:
    """(e) cost per step at n = 10,000 against n = 1000: the same creep chain and N, in-process
    integrate() after a warm-up (each run a fresh child), rounds of (1000, 10000) interleaved."""
    steps = settings["size_steps"]
    lines: list[str] = []
    table = C.Table(f"4. Size scaling: creep chain, N = {steps:.0e} steps (dt = 1e-3, 100 output samples), "
                    "in-process integrate() after a warm-up; cpu = process time".replace("e+0", "e"),
                    [("case", "case", "str"), ("n", "n", "int"), ("steps", "steps", "int"),
                     ("seconds", "median s", "s"), ("per_step", "us/step", "g"), ("cpu", "median cpu s", "s"),
                     ("cpu_step", "cpu us/step", "g"), ("per_elem", "cpu ns/step/pendulum", "g"),
                     ("note", "note", "str")])
    for g in ("linear", "exact"):
        found: dict[int, list[dict]] = {1000: [], 10_000: []}
        for _ in range(settings["size_runs"]):
            for n in found:
                found[n].append(C.run_child(COMMON, "measure_case", timeout=3600,
                                            config=C.creep_chain(n, steps, gravity_model=g), repeats=1))
        per_step, per_cpu = {}, {}
        for n, results in found.items():
            taken = results[0]["steps"]
            wall = C.median(r["median"] for r in results)
            cpu = C.median(r["cpu_median"] for r in results)
            per_step[n], per_cpu[n] = wall / taken, cpu / taken
            table.add(case=f"chain, {g} gravity", n=n, steps=taken, seconds=wall, per_step=1e6 * per_step[n], cpu=cpu,
                      cpu_step=1e6 * per_cpu[n], per_elem=1e9 * per_cpu[n] / n,
                      note=f"{len(results)} runs (fresh processes), {C.soe_nodes(C.creep_chain(n, steps))} SOE nodes")
        ratio = per_step[10_000] / per_step[1000]
        lines.append(C.check_line(
            f"(e) {g} gravity: cost per step at n = 10,000 <= 12 x that at n = 1000", ratio <= 12.0,
            f"{1e6 * per_step[10_000]:.1f} / {1e6 * per_step[1000]:.1f} us per step = {ratio:.1f} "
            f"(cpu time {per_cpu[10_000] / per_cpu[1000]:.1f}); medians of {settings['size_runs']} runs"))
    table.print()
    return lines


def main() -> None:
    mode = C.parse_mode(description=__doc__.splitlines()[0])
    settings = SETTINGS[mode]
    clock = C.Stopwatch()
    C.header("benchmarks/creep.py", mode)
    with tempfile.TemporaryDirectory(prefix="fpend-bench-creep-") as tmp:
        work = Path(tmp)
        # one untimed run first, so that a stale numba cache is rebuilt outside any measurement
        C.run_child(COMMON, "measure_case", config=C.creep_chain(3, 100), repeats=1)
        colds = reference_table(settings, mode, work)
        if colds:
            print(f"first integrate() call in a fresh process (50 steps, numba cache load): median "
                  f"{C.median(colds):.3f} s over {len(colds)} processes - not in the table's times (they follow "
                  "a warm-up), but inside solve_seconds of every `fpend simulate`", flush=True)
            print(flush=True)
        scaled = scaling_table(settings, mode, work, clock)
        lines = acceptance(settings, mode, work, scaled)
    print("Acceptance checks")
    for line in lines:
        print(line)
    print(f"\ncreep.py finished in {clock}; {C.load_text()}")


if __name__ == "__main__":
    main()
