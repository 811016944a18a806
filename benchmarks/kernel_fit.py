"""Benchmark of the SOE kernel choice (docs/NUMERICS.md, "Fractional memory"): what the compressed
kernel's fit costs, what it saves in the compiled loop, and which kernel the rule
(fpend/backends/kernel_choice.py) picks.

    PYTHONPATH=. python benchmarks/kernel_fit.py            # the table the constants were fitted to, about 5 minutes
    PYTHONPATH=. python benchmarks/kernel_fit.py --quick    # fewer points, about 1 minute
    PYTHONPATH=. python benchmarks/kernel_fit.py --section 2  # only the cost per node and element-step

1. Fit time of memory._compressed_normalized (the fit on [1, ratio], its cache cleared before each
   fit: a fresh process), median of --repeats, for alpha 0.1, 0.5, 0.9, tolerance 1e-6 .. 1e-14 and
   ratio = horizon/delta 1e2 .. 1e12; nodes of the compressed and trapezoidal kernels (measured) and
   the nodes saved as the rule predicts them; the rule's fit-time model (without its safety
   factors); the element-steps from which the rule compresses; and the quantiles of measured / model.
2. The compiled loop's cost of one exponential per element and step: creep chains (benchmarks/_common.py
   creep_chain, alpha 0.5) run with each kernel forced, interleaved, medians of 5 runs after a warm-up
   that builds both kernels: (trapezoidal - compressed seconds) / (steps x elements x node difference).
Timings on a loaded machine are inflated alike for both kernels; the ratios are what the rule uses.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

ALPHAS = (0.1, 0.5, 0.9)
TOLERANCES = (1e-6, 1e-8, 1e-10, 1e-12, 1e-14)
RATIOS = (1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e10, 1e12)
QUICK_TOLERANCES = (1e-8, 1e-12)
QUICK_RATIOS = (1e3, 1e6, 1e10)
CHAINS = ((20, 300_000, 1e-8), (100, 100_000, 1e-8), (1000, 10_000, 1e-8), (100, 100_000, 1e-12))
QUICK_CHAINS = ((100, 30_000, 1e-8),)


def fit_seconds(alpha: float, ratio: float, tolerance: float, repeats: int) -> tuple[float, int | None]:
    """Median time of the compressed fit on [1, ratio] with an empty cache, and the nodes it keeps."""
    from fpend import memory

    times, nodes = [], None
    for _ in range(repeats):
        memory._compressed_normalized.cache_clear()
        start = time.perf_counter()
        fit = memory._compressed_normalized(alpha, ratio, tolerance)
        times.append(time.perf_counter() - start)
        nodes = None if fit is None else len(fit[0])
    return statistics.median(times), nodes


def fit_table(tolerances, ratios, repeats: int) -> None:
    from fpend import memory
    from fpend.backends import kernel_choice as rule

    safety = rule.FIT_SAFETY
    print(f"1. Compressed fit: time (median of {repeats}), nodes, the rule's model and decision")
    print(f"{'tol':>6s} {'ratio':>6s} {'alpha':>5s} {'fit ms':>8s} {'model ms':>8s} {'meas/model':>10s} "
          f"{'comp':>5s} {'trap':>5s} {'saved':>5s} {'pred':>5s} {'compress from el-steps':>22s}")
    memory._compressed_normalized(0.5, 1e3, 1e-6)  # imports (scipy.optimize) outside the timings
    quotients = []
    for tol in tolerances:
        for ratio in ratios:
            for alpha in ALPHAS:
                seconds, comp = fit_seconds(alpha, ratio, tol, repeats)
                trap = len(memory.trapezoidal_soe(alpha, 1.0, ratio, tol).rates)
                factors = safety * (rule.FINE_TOLERANCE_SAFETY if tol < rule.FINE_TOLERANCE else 1.0)
                model = rule.predicted_fit_seconds(alpha, ratio, tol) / factors
                predicted = rule.nodes_saved(ratio, tol)
                threshold = rule.predicted_fit_seconds(alpha, ratio, tol) / (max(predicted, 1) * rule.NODE_STEP_SECONDS)
                if tol >= rule.FINE_TOLERANCE:
                    quotients.append(seconds / model)
                saved = "-" if comp is None else str(trap - comp)
                print(f"{tol:6.0e} {ratio:6.0e} {alpha:5.1f} {1e3 * seconds:8.1f} {1e3 * model:8.1f} "
                      f"{seconds / model:10.2f} {comp if comp is not None else 'fail':>5} {trap:5d} {saved:>5s} "
                      f"{predicted:5d} {threshold:22.3g}", flush=True)
    if quotients:
        q = np.quantile(quotients, [0.5, 0.75, 0.9, 1.0])
        share = np.mean(np.array(quotients) <= safety)
        print(f"measured/model at tol >= {rule.FINE_TOLERANCE:g}: median {q[0]:.2f}, 75 % {q[1]:.2f}, 90 % {q[2]:.2f}, "
              f"max {q[3]:.2f}; {100 * share:.0f} % of the fits within the safety factor {safety:g}")


def node_cost(chains) -> None:
    import _common as C

    from fpend import memory
    from fpend.backends import step_plan
    from fpend.backends.kernel_choice import NODE_STEP_SECONDS

    print("\n2. Compiled loop: cost of one exponential per element and step (creep chain, alpha 0.5, medians of 5)")
    print(f"{'n':>5s} {'steps':>7s} {'tol':>6s} {'ratio':>8s} {'trap s':>7s} {'comp s':>7s} {'trap M':>6s} "
          f"{'comp M':>6s} {'ns/node/el-step':>15s}")
    chosen = step_plan.compress_memory
    per_node = []
    try:
        for n, steps, tol in chains:
            config = C.creep_chain(n, steps)
            config["solve"]["tolerance"] = tol
            model, options = C.build(config)
            _, _, min_step = step_plan.plan_steps(model, options)
            times: dict[bool, list[float]] = {False: [], True: []}
            nodes = {}
            for compress in (False, True):  # warm-up: compiles, builds and keeps the kernel
                step_plan.compress_memory = lambda *args, c=compress: c
                C.integrate_once(model, options)
                nodes[compress] = len(memory.soe_kernel(0.5, min_step, options.t_end, tol, compress).rates)
            for _ in range(5):
                for compress in (False, True):
                    step_plan.compress_memory = lambda *args, c=compress: c
                    times[compress].append(C.integrate_once(model, options)[0])
            taken = C.count_steps(config)
            trap, comp = statistics.median(times[False]), statistics.median(times[True])
            cost = (trap - comp) / (taken * (n - 1) * (nodes[False] - nodes[True]))
            per_node.append(cost)
            print(f"{n:5d} {taken:7d} {tol:6.0e} {options.t_end / min_step:8.2g} {trap:7.3f} {comp:7.3f} "
                  f"{nodes[False]:6d} {nodes[True]:6d} {1e9 * cost:15.2f}", flush=True)
    finally:
        step_plan.compress_memory = chosen
    print(f"median {1e9 * statistics.median(per_node):.2f} ns; "
          f"the rule takes NODE_STEP_SECONDS = {1e9 * NODE_STEP_SECONDS:.2f} ns")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--section", type=int, choices=(1, 2), default=None)
    args = parser.parse_args()
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {time.strftime('%Y-%m-%d %H:%M:%S')}")
    if args.section in (None, 1):
        fit_table(QUICK_TOLERANCES if args.quick else TOLERANCES, QUICK_RATIOS if args.quick else RATIOS,
                  args.repeats or (1 if args.quick else 3))
    if args.section in (None, 2):
        node_cost(QUICK_CHAINS if args.quick else CHAINS)


if __name__ == "__main__":
    main()
