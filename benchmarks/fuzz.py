"""Long fuzz of the CLI over the whole schema (issue 14): N hostile configs (default 10,000).

    PYTHONPATH=. MPLBACKEND=Agg python benchmarks/fuzz.py [N] [SEED]

The same property as tests/test_fuzz.py (tests/fuzz_configs.py: exit 0, 2 or 3 only; one stderr
line and no file on 2 and 3; no NaN/inf in a file written with exit 0), run in process. A run
that takes over 120 s counts as a hang: faulthandler prints where it is and the fuzz stops
(FPEND_FUZZ_HANG=SECONDS sets another bound: on a machine loaded many times over its cores, a
first call that compiles a kernel can take minutes of wall time without hanging). Prints the
running counts every 250 configs, then the exit-status counts, the commands, and the wall time.
"""

from __future__ import annotations

import collections
import faulthandler
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from hypothesis import HealthCheck, given, seed, settings  # noqa: E402

from fuzz_configs import check_run, commands, config, to_toml  # noqa: E402

HANG_SECONDS = float(os.environ.get("FPEND_FUZZ_HANG", "120"))


def main() -> None:
    count = int(sys.argv[1]) if len(sys.argv) > 1 else 10_000
    rng_seed = int(sys.argv[2]) if len(sys.argv) > 2 else 2026
    codes: collections.Counter = collections.Counter()
    per_command: collections.Counter = collections.Counter()
    slowest = [0.0, ""]

    @seed(rng_seed)
    @settings(max_examples=count, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(data=config(), command=commands)
    def run(data, command):
        text = to_toml(data)
        if text is None:
            codes["not TOML"] += 1
            return
        faulthandler.dump_traceback_later(HANG_SECONDS, exit=True)
        start = time.perf_counter()
        try:
            code = check_run(text, command)
        finally:
            faulthandler.cancel_dump_traceback_later()
        took = time.perf_counter() - start
        if took > slowest[0]:
            slowest[:] = [took, f"{command}: {text!r}"[:300]]
        codes[code] += 1
        per_command[(command, code)] += 1
        if sum(codes.values()) % 250 == 0:
            print(f"... {sum(codes.values())} configs, exit statuses {dict(sorted(codes.items(), key=str))}, "
                  f"slowest {slowest[0]:.1f} s", flush=True)

    start = time.perf_counter()
    run()
    total = sum(codes.values())
    print(f"fuzz: {total} configs (seed {rng_seed}) in {time.perf_counter() - start:.0f} s; "
          f"exit statuses {dict(sorted(codes.items(), key=str))}; zero exit 1, zero hangs, zero tracebacks")
    print("by command:", dict(sorted(per_command.items())))
    print(f"slowest run {slowest[0]:.1f} s: {slowest[1]}")


if __name__ == "__main__":
    main()
