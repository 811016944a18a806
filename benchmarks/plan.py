"""Benchmark of the Python around the compiled step loop (docs/NUMERICS.md, "The step plan"):
per point of the 20-pendulum creep chain of benchmarks/sweep.py (30 000 steps, 3000 output rows)
run as a sweep worker runs it (`fpend.sweep.worker.run_point_packed`, one process, after a
warm-up at other creep orders so that no point finds its memory kernel already built), the wall
time of the point, of the compiled loop (`kernel.run_schedule`) and of everything else; then the
planning alone (`plan_steps` and every batch of the plan).

    python benchmarks/plan.py [--quick]

Medians over the points; on a loaded machine compare two trees in the same session (ratios).
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

import numpy as np  # noqa: E402
from sweep import CHAIN_20  # noqa: E402

from fpend import api  # noqa: E402
from fpend.backends import kernel  # noqa: E402
from fpend.sweep import worker  # noqa: E402


class TimedLoop:
    """kernel.run_schedule with the time spent inside it summed."""

    def __init__(self, loop) -> None:
        self.loop, self.seconds = loop, 0.0

    @property
    def signatures(self):
        return self.loop.signatures

    def __call__(self, *args):
        start = time.perf_counter()
        result = self.loop(*args)
        self.seconds += time.perf_counter() - start
        return result


def task(point: int, alpha: float) -> worker.PointTask:
    return worker.PointTask(point, CHAIN_20, "chain20.toml", (f"element.1.alpha={alpha!r}",), "simulate")


def per_point(points: int) -> tuple[float, float, float]:
    loop = TimedLoop(kernel.run_schedule)
    kernel.run_schedule = loop
    try:
        for alpha in (0.13, 0.87, 0.91):  # warm-up: imports, the compiled loop, caches of the process
            worker.run_point_packed(task(-1, alpha))
        totals, loops = [], []
        for point, alpha in enumerate(np.linspace(0.2, 0.8, points)):
            loop.seconds = 0.0
            start = time.perf_counter()
            outcome = worker.run_point_packed(task(point, float(alpha)))
            totals.append(time.perf_counter() - start)
            loops.append(loop.seconds)
            assert outcome.payload is not None or outcome.slot >= 0
    finally:
        kernel.run_schedule = loop.loop
    return (statistics.median(totals), statistics.median(loops),
            statistics.median(t - k for t, k in zip(totals, loops)))


def planning(repeats: int) -> float:
    from fpend.backends.plan_arrays import batches
    from fpend.backends.step_plan import plan_blocks, plan_steps

    run = api.load(CHAIN_20)
    options = api.stepper_options(run)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        outputs, layer, _ = plan_steps(run.model, options)
        for _ in batches(plan_blocks(options, outputs, layer, run.model), 50_000, 4096):
            pass
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    quick = "--quick" in sys.argv
    total, loop, other = per_point(5 if quick else 20)
    print(f"per point (20-pendulum creep chain, 30000 steps, 3000 rows; median of {5 if quick else 20}):"
          f" total {total * 1e3:.1f} ms, compiled loop {loop * 1e3:.1f} ms, everything else {other * 1e3:.1f} ms"
          f" ({other / loop:.0%} of the loop); load average {os.getloadavg()[0]:.2f}")
    print(f"planning a run (plan_steps and every batch): {planning(20 if quick else 100) * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
