"""Peak memory of a long run against a short one, per back end and for `fpend surface` (issue 14:
output is streamed, so the peak must not grow with the number of output rows).

    PYTHONPATH=. python benchmarks/memory.py [--rows-small 2e5] [--rows-large 2e7] [--cases timestep,modal,series,surface]

Each case is a fresh `python -m fpend simulate` (or `surface`) child; its peak resident set comes
from getrusage(RUSAGE_CHILDREN).ru_maxrss of a one-child wrapper. The models are small so that
rows dominate: one linear pendulum with a spring to the wall (timestep, modal; output_dt = dt, so
the stepper takes one step per row), one creep pendulum (series, and its creep-mode surface at
one alpha). For the series and the surface t_end is fixed (2 s) and output_dt shrinks with the
rows, so the series' own work is the same for both sizes and only the rows differ. A run of
1,000 rows before each case warms the compiled kernel's cache (else the first measured run also
holds the compiler). Prints peak
MiB for both sizes, the ratio, the wall time of each child, and PASS when the large run stays
within 1.3x of the small one.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SPRING = '[[element]]\nkind = "spring"\narm = 1.0\nstiffness = 4.0\n'
CREEP = '[[element]]\nkind = "creep"\narm = 1.0\nc_alpha = 1.0\nalpha = 0.5\n'
SERIES_T_END = 2.0


def config(case: str, rows: float) -> tuple[str, str]:
    """(command, config text) of ``case`` with ``rows`` output rows."""
    if case in ("timestep", "modal"):
        dt = 1e-2
        t_end, output_dt, element, backend = (rows - 1) * dt, dt, SPRING, case
    else:
        dt = output_dt = SERIES_T_END / (rows - 1)
        t_end, element, backend = SERIES_T_END, CREEP, "series"
    text = (f'[system]\npendula = 1\ngravity_model = "linear"\nends = "fixed"\n\n{element}\n'
            f'[initial]\nangle = [0.1]\n\n[solve]\nbackend = "{backend}"\nt_end = {t_end!r}\n'
            f"dt = {dt!r}\noutput_dt = {output_dt!r}\n\n[limits]\nmemory_bytes = 1e11\n")
    if case == "surface":
        text += "\n[surface]\nalphas = [0.5]\n"
    return ("surface" if case == "surface" else "simulate"), text


def peak_mib(command: str, text: str, folder: Path) -> tuple[float, int, float]:
    """(peak MiB, exit status, wall seconds) of one child run."""
    cfg = folder / "run.toml"
    cfg.write_text(text)
    wrapper = ("import resource, subprocess, sys; "
               "rc = subprocess.call([sys.executable, '-m', 'fpend', sys.argv[3], sys.argv[1], '-q', '-o', sys.argv[2]]); "
               "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, rc)")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", wrapper, str(cfg), str(folder / "run.h5"), command],
                         capture_output=True, text=True, env=env, check=True)
    seconds = time.perf_counter() - start
    kib, rc = out.stdout.split()
    (folder / "run.h5").unlink(missing_ok=True)
    return int(kib) / 1024, int(rc), seconds


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rows-small", type=float, default=2e5)
    parser.add_argument("--rows-large", type=float, default=2e7)
    parser.add_argument("--cases", "--backends", default="timestep,modal,series,surface")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        print(f"{'case':10s} {'rows':>10s} {'peak MiB':>9s} {'rows':>10s} {'peak MiB':>9s} {'ratio':>6s}")
        for case in args.cases.split(","):
            # untimed: a first run fills the compiled kernel's cache (numba's, keyed by the source
            # path), so that neither measured run pays for compiling
            peak_mib(*config(case, 1e3), folder)
            small, rc_small, s_small = peak_mib(*config(case, args.rows_small), folder)
            large, rc_large, s_large = peak_mib(*config(case, args.rows_large), folder)
            ratio = large / small
            verdict = "PASS" if ratio <= 1.3 and rc_small == rc_large == 0 else "FAIL"
            print(f"{case:10s} {args.rows_small:10.3g} {small:9.0f} {args.rows_large:10.3g} {large:9.0f} "
                  f"{ratio:6.2f}  {verdict} (exit {rc_small}, {rc_large}; {s_small:.0f} s, {s_large:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
