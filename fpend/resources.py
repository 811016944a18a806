"""What a run will cost, from the config alone, checked before any work (README.md, "Limits").

:func:`estimate` counts the steps, output rows, bytes of the output file and the peak working
memory of a command on a back end; :func:`check` refuses (ConfigError, exit 2) an estimate beyond
the limits of ``[limits]`` (defaults :data:`DEFAULT_LIMITS`), naming the estimate and the config
keys that drive it. The counts are upper bounds up to small constant factors; they exist to stop
absurd runs (a petabyte of output, 1e15 steps), not to predict a run's cost to the percent.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from .config import LoadedConfig
from .errors import LimitExceeded

__all__ = ["DEFAULT_LIMITS", "FASTEST_STEP_SECONDS", "Estimate", "WallClock", "check", "estimate", "wall_clock"]

DEFAULT_LIMITS = {
    "steps": 1e10,  # time steps (Richardson counts both grids)
    "rows": 1e9,  # stored output rows (times)
    "file_bytes": 1e11,  # bytes of the output file
    "memory_bytes": 8 * 2**30,  # peak working memory beyond the interpreter's own
}  # limits.wall_seconds: off unless given (see WallClock)
_BASE_ROWS = 4096  # rows a streaming back end holds at once
_STREAM_ROWS = 65536  # output times per chunk of the series back end and the surface
_CHUNK_BYTES = 4 * 2**20  # bytes per array of one streamed chunk (backends/timestep.py)
FASTEST_STEP_SECONDS = 1e-7  # a lower bound on the time of one step of any stepper (10 million a second)
_SOE_NODES = 128  # upper bound on sum-of-exponentials nodes per creep link (fpend/memory.py)


@dataclass(frozen=True)
class Estimate:
    """Counts for one command; ``drivers`` maps each count to the keys that set it."""

    steps: float
    rows: float
    file_bytes: float
    memory_bytes: float
    drivers: dict[str, str]

    def describe(self) -> str:
        return (f"{self.steps:.3g} steps, {self.rows:.3g} output rows, {_size(self.file_bytes)} file, "
                f"{_size(self.memory_bytes)} memory")


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} B"  # pragma: no cover


def estimate(loaded: LoadedConfig, command: str, backend: str) -> Estimate:
    """The cost of ``command`` ("simulate", "modes", "surface") on ``backend`` (a resolved name)."""
    config = loaded.config
    solve = config.solve
    n = config.system.pendula
    links = sum(len(e.links) if e.links is not None else n + 1 for e in config.element)
    creep_links = sum(len(e.links) if e.links is not None else n + 1 for e in config.element if e.kind == "creep")
    rows = math.floor(solve.t_end / solve.output_step) + 2.0
    drivers = {"rows": "solve.t_end / solve.output_dt", "file_bytes": "solve.t_end / solve.output_dt, system.pendula",
               "memory_bytes": "system.pendula", "steps": "solve.t_end / solve.dt"}
    steps = 0.0
    dense = 16.0 * n * n * 6  # complex n x n matrices of the modal and eigen solves
    if command == "modes":
        return Estimate(0.0, 0.0, 8.0 * n * n + 64.0 * n, dense, drivers)
    if command == "surface":
        alphas = len(config.surface.alphas) if config.surface and config.surface.alphas else (
            config.surface.alpha_count if config.surface else 0)
        drivers["file_bytes"] = drivers["memory_bytes"] = "solve.t_end / solve.output_dt, surface.alpha_count"
        drivers["memory_bytes"] = "solve.t_end / solve.output_dt"
        values = 2.0 * alphas * rows
        # streamed alpha by alpha in chunks of output times: (T1, T1~, T1', T1~') and temporaries of one chunk
        return Estimate(0.0, rows, 8.0 * values, 8.0 * 8 * min(rows, _STREAM_ROWS), drivers)
    row_bytes = 8.0 * (1 + 2 * n)
    file_bytes = rows * row_bytes
    if backend == "timestep":
        steps = solve.t_end / solve.dt * (3.0 if solve.extrapolate == "richardson" else 1.0)
        history = _SOE_NODES if solve.history == "soe" else solve.t_end / solve.dt
        buffers = min(_BASE_ROWS * row_bytes, 3 * _CHUNK_BYTES) * 4  # chunks of at most 4 MiB per array
        memory = 8.0 * (64 * n * 8 + creep_links * history * 3 + links * 16) + buffers
        if solve.history == "full":
            drivers["memory_bytes"] = "solve.t_end / solve.dt (solve.history = \"full\"), system.pendula"
    elif backend == "modal":
        memory = dense + 16.0 * 2048 * (2 * n + 200) * 3 + min(_BASE_ROWS * row_bytes, 3 * _CHUNK_BYTES) * 4
    else:  # series: streamed, the mode functions, q, v, T1 and T1~ of one chunk of output times
        memory = 8.0 * min(rows, _STREAM_ROWS) * n * 12 + dense
        file_bytes += 16.0 * rows * n
    return Estimate(steps, rows, file_bytes, memory, drivers)


def limits(loaded: LoadedConfig) -> dict[str, float]:
    """The limits in force: ``[limits]`` of the config over :data:`DEFAULT_LIMITS`."""
    table = loaded.config.limits
    given = table.model_dump(exclude_none=True) if table is not None else {}
    return {**DEFAULT_LIMITS, **given}


def check(loaded: LoadedConfig, command: str, backend: str) -> Estimate:
    """Refuse (exit 2) a run whose estimate exceeds a limit; return the estimate.

    With ``limits.wall_seconds`` set, a run whose steps alone take longer at the fastest rate
    any stepper reaches (:data:`FASTEST_STEP_SECONDS` per step) is refused as well."""
    found = estimate(loaded, command, backend)
    bound = limits(loaded)
    wall = bound.get("wall_seconds")
    if wall is not None and found.steps * FASTEST_STEP_SECONDS > wall:
        keys = found.drivers["steps"]
        raise loaded.error(_first_key(keys), f"the run would need {found.steps:.3g} steps, at least "
                                             f"{found.steps * FASTEST_STEP_SECONDS:.3g} s (limit limits.wall_seconds = "
                                             f"{wall:.3g} s; set by {keys}); reduce them, or raise limits.wall_seconds")
    names = {"steps": "steps", "rows": "output rows", "file_bytes": "output file", "memory_bytes": "memory"}
    for key, label in names.items():
        value = getattr(found, key)
        if value > bound[key]:
            shown = _size(value) if key.endswith("bytes") else f"{value:.3g}"
            limit = _size(bound[key]) if key.endswith("bytes") else f"{bound[key]:.3g}"
            keys = found.drivers[key]
            raise loaded.error(_first_key(keys), f"the run would need {shown} {label} (limit {limit}; "
                                                 f"set by {keys}); reduce them, or raise limits.{key}")
    return found


class WallClock:
    """``limits.wall_seconds`` during a run: :meth:`check` (called with the time reached, from
    the sink and the progress callback) stops a run that has taken longer (LimitExceeded, exit 3;
    the output file is then not written)."""

    def __init__(self, limit: float, t_end: float) -> None:
        self.limit, self.t_end = float(limit), float(t_end)
        self.start = time.monotonic()

    def check(self, t: float) -> None:
        if time.monotonic() - self.start > self.limit:
            raise LimitExceeded(f"the run took longer than limits.wall_seconds = {self.limit:.3g} s and was stopped "
                                f"at t = {t:.6g} s of {self.t_end:.6g} s; nothing was written (raise limits.wall_seconds, "
                                "or shorten the run)")

    def watch(self, progress: Callable[[float], None] | None) -> Callable[[float], None]:
        """``progress`` (or nothing) with the check in front."""

        def watched(t: float) -> None:
            self.check(t)
            if progress is not None:
                progress(t)

        return watched


def wall_clock(loaded: LoadedConfig) -> WallClock | None:
    """The clock of ``limits.wall_seconds``, started now; None when the limit is not set."""
    limit = limits(loaded).get("wall_seconds")
    return None if limit is None else WallClock(limit, loaded.config.solve.t_end)


def _first_key(keys: str) -> str:
    """The config key a refusal is located at: the first named in ``keys``."""
    return keys.split(" ", 1)[0].rstrip(",")
