"""The Python API behind the CLI: load, describe, simulate, modes.

    >>> from fpend.api import load, simulate
    >>> run = load("configs/three_pendula.toml", overrides=["solve.t_end=5"])
    >>> summary = simulate(run, "out.h5")
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .backends import choose_backend
from .backends.modal import elastic_modes
from .backends.timestep import StepperOptions
from .config import LoadedConfig, load_config
from .hdf5 import OutputFile
from .model import Model, build_model
from .result import Modes, Trajectory


@dataclass
class Run:
    """A loaded config and its assembled model."""

    loaded: LoadedConfig
    model: Model

    @property
    def config(self):
        return self.loaded.config


@dataclass
class Summary:
    """What a command did, for the closing line and `--json`."""

    command: str
    output: str | None
    backend: str
    solve_seconds: float
    note: str = ""
    counters: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {
            "command": self.command,
            "output": self.output,
            "backend": self.backend,
            "solve_seconds": self.solve_seconds,
            "note": self.note,
            **self.counters,
        }


def load(path: str | os.PathLike, overrides: Sequence[str] = ()) -> Run:
    """Read and validate a config, apply overrides, assemble the model (raises ConfigError)."""
    loaded = load_config(path, overrides)
    return Run(loaded, build_model(loaded.config))


def default_output(run: Run, output: str | os.PathLike | None) -> Path:
    """-o wins; then `[output].file` (relative to the config's folder); else CONFIG.h5."""
    if output is not None:
        return Path(output)
    source = Path(run.loaded.source)
    if run.config.output.file:
        return source.parent / run.config.output.file
    return source.with_suffix(".h5")


def stepper_options(run: Run) -> StepperOptions:
    solve = run.config.solve
    return StepperOptions(
        t_end=solve.t_end,
        dt=solve.dt,
        output_dt=solve.output_step,
        tolerance=solve.tolerance,
        history=solve.history,
        extrapolate=solve.extrapolate,
    )


def simulate(
    run: Run,
    output: str | os.PathLike | None = None,
    progress: Callable[[float], None] | None = None,
) -> Summary:
    """Solve the motion and write `/trajectory` (INTERFACE.md); returns what was done."""
    backend_class, note = choose_backend(run.config.solve.backend, run.model)
    if backend_class is None:
        raise run.loaded.error("solve.backend", note)
    path = default_output(run, output)
    backend = backend_class(run.model, stepper_options(run))
    with OutputFile(path, run.loaded.text) as out:
        writer = out.trajectory_writer(run.model.n)
        # the sink's I/O time is measured and taken off, so solve_seconds is the solve alone
        io_seconds = 0.0

        def sink(t: np.ndarray, q: np.ndarray, v: np.ndarray) -> None:
            nonlocal io_seconds
            start = time.perf_counter()
            writer.append(t, q, v)
            io_seconds += time.perf_counter() - start

        start = time.perf_counter()
        counters = backend.simulate(sink, progress)
        solve_seconds = time.perf_counter() - start - io_seconds
        extra = {"estimated_error": counters["estimated_error"]} if "estimated_error" in counters else {}
        out.set_attrs(backend=backend.name, solve_seconds=solve_seconds, steps=int(counters.get("steps", 0)), **extra)
    return Summary("simulate", str(path), backend.name, solve_seconds, note, counters)


def solve_trajectory(run: Run, progress: Callable[[float], None] | None = None) -> Trajectory:
    """Solve the motion and return it in memory (no file)."""
    backend_class, note = choose_backend(run.config.solve.backend, run.model)
    if backend_class is None:
        raise run.loaded.error("solve.backend", note)
    chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    backend_class(run.model, stepper_options(run)).simulate(
        lambda t, q, v: chunks.append((t, q, v)), progress
    )
    return Trajectory(*(np.concatenate([c[i] for c in chunks]) for i in range(3)))


def compute_modes(run: Run) -> Modes:
    """Elastic modes of the linearized model (MODEL.md §3-4)."""
    return elastic_modes(run.model)


def modes(run: Run, output: str | os.PathLike | None = None) -> Summary:
    """Modal analysis, written to `/modes`."""
    path = default_output(run, output)
    start = time.perf_counter()
    result = compute_modes(run)
    solve_seconds = time.perf_counter() - start
    with OutputFile(path, run.loaded.text) as out:
        out.write_modes(result)
        out.set_attrs(backend="modal", solve_seconds=solve_seconds)
    return Summary("modes", str(path), "modal", solve_seconds, counters={"modes": float(len(result.frequency))})
