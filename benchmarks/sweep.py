"""Sweeps and start-up: how well `fpend sweep` uses the cores, what a point costs beyond its
solve, and what each command costs to start (beside `python -c pass`).

    python benchmarks/sweep.py [--quick | --full]

1. Scaling: the same sweep (--full: 200 points of a 20-pendulum creep chain over 3e4 steps, the
   point of section 2, and for information the same over 5000 steps;
   default 8 points over 1e5 steps; --quick 4) on --workers 1 and 2, runs interleaved, wall time
   of the whole `fpend sweep` process (pool start-up included) and CPU time of its processes;
   goal: the 2-worker time at most 0.6 x the 1-worker time on 2 idle cores (the load average is
   printed beside: on a shared machine the second core may not be free).
2. Per-point overhead: a 20-pendulum creep chain over 3e4 steps, swept over the spring's
   stiffness (which leaves the solve's cost alone) on 1 worker, in sweeps of 3 and 3 + P points.
   Inside: the sweep's own timers, each part's growth from the small sweep to the large one per
   point added (so that what is paid once per sweep drops out): the up-front validation of the
   point in the parent, the point's wall time in the worker minus its solve_seconds, the worker's
   CPU between points (the pool's transfer), the parent's main-thread CPU (decoding, journal,
   file; not the file's layout, made once per sweep whatever its size) and its other threads'
   CPU (the pool's). From outside: the marginal wall and CPU time of the whole process per
   point, minus the median solve. Goal: the inside sum below 5 % of the solve.
   Printed beside (not the goal): the same sum with the worker's part as CPU time (its CPU in a
   point minus the solve's CPU) over the solve's CPU time, which a loaded machine inflates less.
3. Start-up: wall and CPU time of `fpend CMD` per command (validate, modes, simulate, plot,
   sweep --help) on configs/three_pendula.toml, beside `python -c pass` and as a multiple of it
   (the ratio is what survives a loaded machine), beside a bare import of the libraries simulate
   needs (numpy, h5py, typer, pydantic: the floor), per config in a batch of 10 in one process,
   and simulate once more without a bytecode cache (every run compiles fpend's sources).
"""

from __future__ import annotations

import _common  # noqa: F401  (threads = 1 before numpy)

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from _common import REPO, parse_mode

PYTHON = sys.executable

CHAIN_20 = """\
title = "20-pendulum creep chain"
[system]
pendula = 20
gravity = 9.81
gravity_model = "linear"
ends = "fixed"
[[element]]
kind = "spring"
arm = 0.5
stiffness = 2.0
[[element]]
kind = "creep"
arm = 0.5
c0 = 0.5
c_alpha = 1.0
alpha = 0.5
[initial]
angle = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.1]
[solve]
backend = "timestep"
t_end = 30.0
dt = 1e-3
output_dt = 1e-2
"""


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def timed(args: list[str], cwd: Path) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall s, CPU s of the process and its children, completed process)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(args, cwd=cwd, capture_output=True, text=True, env={**os.environ, "MPLBACKEND": "Agg"})
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"failed: {' '.join(args)}\n{proc.stderr}")
    return wall, cpu, proc


def scaling(folder: Path, repeats: int, points: int, t_end: float = 100.0) -> bool:
    (folder / "chain20.toml").write_text(CHAIN_20)
    grid = ["--grid", f"element.1.alpha=0.2:0.8:{points}", "--set", f"solve.t_end={t_end}", "--set", "solve.output_dt=0.1"]
    times: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
    split: dict[int, list[tuple[float, float, float]]] = {1: [], 2: []}  # parent CPU, workers' CPU in points, run_sweep wall
    loads = []
    for _ in range(repeats):
        for workers in (1, 2):
            loads.append(os.getloadavg()[0])
            wall, cpu, proc = timed([PYTHON, "-m", "fpend", "sweep", "chain20.toml", *grid, "--workers", str(workers),
                                     "--json", "-o", f"w{workers}.h5"], folder)
            times[workers].append((wall, cpu))
            timing = json.loads(proc.stdout)["timing"]
            split[workers].append((timing.get("parent_cpu_seconds", float("nan")), timing.get("worker_cpu_seconds", float("nan")),
                                   json.loads(proc.stdout)["wall_seconds"]))
    one, two = (statistics.median(w for w, _ in times[k]) for k in (1, 2))
    cpu_one, cpu_two = (statistics.median(c for _, c in times[k]) for k in (1, 2))
    with h5py.File(folder / "w1.h5", "r") as f:
        solve = float(np.median(f["sweep/solve_seconds"][()]))
    steps = round(t_end / 1e-3)
    print(f"\n1. scaling: {points} points (20-pendulum creep chain over {steps} steps, median solve {solve:.3g} s),"
          f" median of {repeats}; load average during the runs {min(loads):.1f}-{max(loads):.1f}")
    print(f"   --workers 1: {one:7.2f} s wall, {cpu_one:7.2f} s CPU   --workers 2: {two:7.2f} s wall, {cpu_two:7.2f} s CPU"
          f"   ratio {two / one:.3f}  (goal <= 0.6)")
    # where the CPU went (robust on a shared machine, where a second core may not be free): the
    # parent's own process, the workers' points, and the rest of the workers' CPU (their start-up)
    for workers in (1, 2):
        parent, points_cpu, sweep_wall = (statistics.median(r[i] for r in split[workers]) for i in range(3))
        total = statistics.median(c for _, c in times[workers])
        print(f"   --workers {workers}: CPU {total:.2f} s: the parent in run_sweep {parent:.2f} s (busy {parent / sweep_wall:.0%}"
              f" of its wall {sweep_wall:.2f} s), the workers' points {points_cpu:.2f} s ({1e3 * points_cpu / points:.1f} ms"
              f" a point), the rest {total - parent - points_cpu:.2f} s (start-up and exit of the parent and the workers)")
    ok = two / one <= 0.6
    print(f"   {'PASS' if ok else 'FAIL'}: 2 workers / 1 worker = {two / one:.3f}")
    return ok


OVERHEAD_KEY = "element.0.stiffness"  # the spring's stiffness: the same steps and Newton work at every value


def _overhead_sweep(folder: Path, points: int) -> dict:
    """One `fpend sweep` of ``points`` points over the spring stiffness on 1 worker: wall and CPU
    of the whole process (its workers included), its --json timing and the points' solve times."""
    out = f"over{points}.h5"
    wall, cpu, proc = timed([PYTHON, "-m", "fpend", "sweep", "chain20.toml", "--grid", f"{OVERHEAD_KEY}=1.5:2.5:{points}",
                             "--workers", "1", "--json", "-o", out], folder)
    summary = json.loads(proc.stdout)
    with h5py.File(folder / out, "r") as f:
        solve = f["sweep/solve_seconds"][()].reshape(-1)
        steps = int(f["sweep/steps"][()].reshape(-1)[0])
    (folder / out).unlink()
    return {"wall": wall, "cpu": cpu, "summary": summary, "solve": solve, "steps": steps}


def _totals(run: dict) -> dict[str, float]:
    """The sweep's own timers summed over its points (seconds), by part of the per-point overhead."""
    timing, solve = run["summary"]["timing"], run["solve"]
    cpu = "validate_cpu_seconds" in timing  # (versions without the CPU timers: wall time)
    validation = (timing["validate_cpu_seconds"] - timing["validate_first_cpu_seconds"] if cpu
                  else timing["validate_seconds"] - timing["validate_first_seconds"])
    parent_main = timing["parent_main_cpu_seconds"] - (timing["validate_cpu_seconds"] if cpu else timing["validate_seconds"])
    # the file's layout is made once per sweep, whatever its size (45-70 ms of CPU for 3, 27 or 75
    # points alike, printed below for both sweeps): its run-to-run spread of some 25 ms, over 24
    # points added, would add or take off 1 ms a point at random
    parent_main -= timing.get("layout_cpu_seconds", 0.0)
    return {
        # parse, validation, model and the command's own checks of every point, in the parent before
        # any runs (its first check, which carries the imports of fpend.api, left out), CPU time
        "validation": validation,
        # the worker: each point's wall time minus its solve (parse, model, provenance, the
        # in-memory output, encoding the outcome); its first point (with the imports) left out
        "worker": timing["worker_seconds"] - float(solve.sum() - solve[0]),  # point 0: the first (one worker, in order)
        # (for information, not in the sum: the same as CPU time, each point's CPU minus its
        # solve's CPU, which a loaded machine that preempts the worker does not inflate)
        "worker CPU": timing.get("worker_overhead_cpu_seconds", float("nan")),
        # the worker's CPU between two of its points: the executor sending the result back and
        # handing over the next task
        "worker transfer": timing["worker_between_seconds"],
        # the parent's main thread besides the validation and the file's layout, all of its CPU
        # time: decoding, journal and file, and handing tasks to the executor and waiting for its
        # results (CPU time: the
        # parent works beside the worker, and a loaded machine that preempts it inflates its
        # wall time, not its cost)
        "parent": parent_main,
        # the parent's other threads (the executor's: sending tasks, receiving results)
        "parent transfer": timing["parent_cpu_seconds"] - timing["parent_main_cpu_seconds"],
    }


def _layouts(runs: list[dict]) -> str:
    """The CPU time of each sweep's file layout, ms."""
    return ", ".join(f"{1e3 * r['summary']['timing'].get('layout_cpu_seconds', 0.0):.0f}" for r in runs)


def _inside(small: dict, large: dict) -> dict[str, float]:
    """The per-point overhead by part (seconds a point): the growth of each part's total from the
    small sweep to the large one over the points added, so that what a sweep pays once (thread
    and pool start-up, the first point held for the layout) drops out."""
    added = large["summary"]["points"] - small["summary"]["points"]
    a, b = _totals(small), _totals(large)
    return {name: (b[name] - a[name]) / added for name in a}


def overhead(folder: Path, points: int, repeats: int = 3) -> bool:
    """Per-point overhead of a sweep: inside (the sweep's own timers, by part) and from outside
    (the marginal wall and CPU time of a point between two sweep sizes, minus its solve)."""
    (folder / "chain20.toml").write_text(CHAIN_20)
    small, large = 3, 3 + points
    load_start = load()
    runs: dict[int, list[dict]] = {small: [], large: []}
    for _ in range(repeats):  # interleaved: the load drifts alike over both sizes
        for size in (small, large):
            runs[size].append(_overhead_sweep(folder, size))
    inside = [_inside(a, b) for a, b in zip(runs[small], runs[large])]
    parts = {name: statistics.median(i[name] for i in inside) for name in inside[0]}
    solve = statistics.median(float(np.median(r["solve"][1:])) for r in runs[large])
    total = statistics.median(sum(v for k, v in i.items() if k != "worker CPU") for i in inside)
    total_cpu = statistics.median(sum(v for k, v in i.items() if k != "worker") for i in inside)
    share = total / solve
    first = runs[large][0]
    print(f"\n2. per-point overhead: 20-pendulum creep chain, {first['steps']} steps a point, swept over {OVERHEAD_KEY}"
          f" (the same solve cost at every value) on 1 worker; sweeps of {small} and {large} points, medians of"
          f" {repeats}; load average {load_start} at start, {load()} at end")
    print(f"   median solve {1e3 * solve:.1f} ms a point (spread over one sweep {1e3 * float(np.min(first['solve'][1:])):.1f}"
          f"-{1e3 * float(np.max(first['solve'][1:])):.1f} ms)")
    print("   inside (the sweep's own timers, growth from the small sweep to the large one, ms a point): "
          + ", ".join(f"{name} {1e3 * v:.2f}" for name, v in parts.items()))
    writes = [((b["summary"]["timing"].get("write_cpu_seconds", 0.0) - b["summary"]["timing"].get("layout_cpu_seconds", 0.0))
               - (a["summary"]["timing"].get("write_cpu_seconds", 0.0) - a["summary"]["timing"].get("layout_cpu_seconds", 0.0))) / points
              for a, b in zip(runs[small], runs[large])]
    print(f"   inside total {1e3 * total:.2f} ms a point = {100 * share:.2f} % of the solve (of the parent's main"
          f" thread, decoding, journal and file {1e3 * statistics.median(writes):.2f} ms; not in the sum: worker CPU)")
    solve_cpu = statistics.median(
        (b["summary"]["timing"].get("worker_solve_cpu_seconds", float("nan"))
         - a["summary"]["timing"].get("worker_solve_cpu_seconds", float("nan"))) / points
        for a, b in zip(runs[small], runs[large], strict=True))
    print(f"   (as CPU time, which a loaded machine inflates less: the worker's CPU besides its solve's instead of"
          f" its wall time, {1e3 * total_cpu:.2f} ms a point = {100 * total_cpu / solve_cpu:.2f} % of the solve's CPU"
          f" {1e3 * solve_cpu:.1f} ms)")
    wall = [(b["wall"] - a["wall"]) / points for a, b in zip(runs[small], runs[large])]
    cpu = [(b["cpu"] - a["cpu"]) / points for a, b in zip(runs[small], runs[large])]
    marginal_wall, marginal_cpu = statistics.median(wall), statistics.median(cpu)
    print(f"   from outside: marginal wall {1e3 * marginal_wall:.1f} ms a point - solve {1e3 * solve:.1f} ms = overhead"
          f" {1e3 * (marginal_wall - solve):.1f} ms ({100 * (marginal_wall - solve) / solve:.1f} %; the parent's share"
          " runs beside the worker on the second core)")
    print(f"                 marginal CPU (parent and worker) {1e3 * marginal_cpu:.1f} ms a point - solve = overhead"
          f" {1e3 * (marginal_cpu - solve):.1f} ms ({100 * (marginal_cpu - solve) / solve:.1f} %)")
    print(f"   once per sweep: the file's layout {1e3 * statistics.median(r['summary']['timing'].get('layout_seconds', 0.0) for r in runs[large]):.0f} ms"
          f" (CPU, {small} points: {_layouts(runs[small])} ms; {large} points: {_layouts(runs[large])} ms; left out of the parent's part)"
          f" in the parent, the worker's first point {statistics.median(r['summary']['timing']['worker_first_seconds'] for r in runs[large]):.2f} s"
          f" (its imports and kernels), the first check {1e3 * statistics.median(r['summary']['timing']['validate_first_seconds'] for r in runs[large]):.0f} ms"
          f"; the whole {large}-point sweep {statistics.median(r['wall'] for r in runs[large]):.2f} s")
    ok = share < 0.05
    print(f"   {'PASS' if ok else 'FAIL'}: overhead / solve = {100 * share:.2f} % inside  (goal < 5 %)")
    return ok


def startup_env(folder: Path, bytecode: bool = True) -> dict[str, str]:
    """The environment of a start-up run: this repository's fpend first on the path and, with
    ``bytecode``, a bytecode cache (in ``folder``) that the first run fills, as an installed package
    has its .pyc files; without, every run compiles fpend's sources again (PYTHONDONTWRITEBYTECODE,
    as this machine's sessions set it, and no __pycache__ in the source tree)."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
    if bytecode:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(folder / "bytecode")
    else:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env.pop("PYTHONPYCACHEPREFIX", None)
    return env


def timed_in(args: list[str], cwd: Path, env: dict[str, str]) -> tuple[float, float]:
    """(wall s, CPU s) of one run of ``args``; the run must succeed (exit 0)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(args, check=False, cwd=cwd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"failed: {' '.join(args)}\n{proc.stderr}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def startup(folder: Path, repeats: int) -> bool:
    config = REPO / "configs" / "three_pendula.toml"
    cached, uncached = startup_env(folder), startup_env(folder, bytecode=False)
    load_start = load()
    fpend = [PYTHON, "-m", "fpend"]
    cases = {
        "python -c pass": [PYTHON, "-c", "pass"],
        # the libraries every simulate needs, imported and nothing else: the floor of its start-up
        "import numpy h5py typer pydantic": [PYTHON, "-c", "import numpy, h5py, typer, typer._adapters, pydantic.main"],
        "fpend --help": [*fpend, "--help"],
        "fpend validate": [*fpend, "validate", str(config)],
        "fpend modes": [*fpend, "modes", str(config), "-q", "-o", "m.h5"],
        "fpend simulate": [*fpend, "simulate", str(config), "-q", "-o", "s.h5"],
        "fpend plot": [*fpend, "plot", "p.h5", "-q", "-o", "p.png"],
        "fpend sweep --help": [*fpend, "sweep", "--help"],
    }
    batch = [folder / f"b{i}.toml" for i in range(10)]
    for path in batch:
        path.write_text(config.read_text())
    cases["fpend simulate x10 (batch)"] = [*fpend, "simulate", *map(str, batch), "-q"]
    runs = {name: (args, cached) for name, args in cases.items()}
    runs["fpend simulate, no .pyc"] = (cases["fpend simulate"], uncached)
    subprocess.run([*fpend, "simulate", str(config), "-q", "-o", "p.h5"], cwd=folder, check=True, env=cached)
    for args, env in runs.values():  # fill the bytecode cache: every timed run then reads .pyc files
        timed_in(args, folder, env)
    for output in ("s.h5", "m.h5", "p.png"):
        (folder / output).unlink(missing_ok=True)
    results: dict[str, list[tuple[float, float]]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, (args, env) in runs.items():
            results[name].append(timed_in(args, folder, env))
        if not (folder / "s.h5").stat().st_size:
            raise SystemExit("fpend simulate wrote no file")
    print(f"\n3. start-up: median of {repeats} (wall = elapsed, CPU = user + sys of the process); fpend from"
          f" {REPO}, bytecode cached (an installed package's .pyc) unless marked; load average"
          f" {load_start} at start, {load()} at end")
    base = statistics.median(r[0] for r in results["python -c pass"])
    print(f"   {'command':30s} {'wall s':>8s} {'CPU s':>8s} {'x pass':>8s}")
    for name, timings in results.items():
        wall = statistics.median(r[0] for r in timings)
        cpu = statistics.median(r[1] for r in timings)
        print(f"   {name:30s} {wall:8.3f} {cpu:8.3f} {wall / base:8.1f}")
    sim = statistics.median(r[0] for r in results["fpend simulate"])
    floor = "import numpy h5py typer pydantic"
    share_wall = sim - statistics.median(r[0] for r in results[floor])
    share_cpu = (statistics.median(r[1] for r in results["fpend simulate"])
                 - statistics.median(r[1] for r in results[floor]))
    print(f"   fpend's share of simulate (its time beyond the bare import of the libraries): {share_wall:.3f} s wall,"
          f" {share_cpu:.3f} s CPU")
    per_config = statistics.median(r[0] for r in results["fpend simulate x10 (batch)"]) / 10
    print(f"   batch: {per_config:.3f} s per config when 10 run in one process")
    ok = sim <= 0.5
    print(f"   {'PASS' if ok else 'FAIL'}: fpend simulate configs/three_pendula.toml {sim:.3f} s wall (goal <= 0.5 s)")
    return ok


def main() -> None:
    mode = parse_mode(description=__doc__)
    quick = mode == "quick"
    print(f"fpend sweep benchmark ({mode}); cores {os.cpu_count()}; load average at start {load()}")
    with tempfile.TemporaryDirectory(prefix="fpend-bench-sweep-") as tmp:
        folder = Path(tmp)
        if mode == "full":
            # the goal on the reference point (3e4 steps, as in section 2); short points
            # (5000 steps, 20 ms) are printed beside: there the ~1.5 s of start-up of the parent and
            # the workers, which no worker count shares out, is a quarter of the 1-worker run
            scaling_ok = scaling(folder, 1, 200, t_end=30.0)
            print("   (short points, for information: the same sweep over 5000 steps a point)")
            scaling(folder, 1, 200, t_end=5.0)
        else:
            scaling_ok = scaling(folder, 1 if quick else 3, 4 if quick else 8)
        # section 2 grows the sweep by 72 points (3 -> 75): what a sweep pays once (the pool's start
        # and stop, its threads) spreads by some 10 ms from run to run, +-0.4 ms a point over 24
        # points added but +-0.14 over 72 (benchmarks/README.md, section 2)
        ok = [scaling_ok, overhead(folder, 8 if quick else 72, 1 if quick else 3), startup(folder, 3 if quick else 7)]
    print(f"\nload average at end {load()}; {sum(ok)} of {len(ok)} goals met")


if __name__ == "__main__":
    main()
