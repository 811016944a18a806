"""The Python API behind the CLI: load, describe, simulate, modes.

    >>> from fpend.api import load, simulate
    >>> run = load("configs/three_pendula.toml", overrides=["solve.t_end=5"])
    >>> summary = simulate(run, "out.h5")

Every command's ``output`` may also be a :class:`fpend.hdf5.MemoryOutput`: the same content is
then collected as arrays in memory, with no file (``output.snapshot()``; what a sweep point does).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Generator, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .backends import REGISTRY, choose_backend
from .errors import FpendError, NumericalError, UsageError
from .backends.accuracy import DEFAULT_ACCURACY, fixed_dt_warning, memory_tolerance
from .backends.timestep import StepperOptions
from .config import LoadedConfig, load_config, parse_config_data, parse_config_text
from . import resources
from .hdf5 import OutputFile
from .model import Model, ModelError, build_model
from .outputs import check_target
from .provenance import resolved_text, system_table
from .result import Modes, Streamed, Trajectory
from .energy import parts as energy_parts


@dataclass
class Run:
    """A loaded config and its assembled model."""

    loaded: LoadedConfig
    model: Model
    from_file: bool = True  # False: given as text or a dict (no folder for the default output)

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
    warnings: list[str] = field(default_factory=list)
    # the solve's CPU time in this thread (simulate; not in --json): what a sweep's timing sets
    # beside solve_seconds, which a loaded machine inflates (benchmarks/sweep.py)
    solve_cpu_seconds: float = 0.0

    def as_dict(self) -> dict:
        """The `--json` object: the fields above, then the back end's counters (counts as integers)."""
        return {
            "command": self.command,
            "output": self.output,
            "backend": self.backend,
            "solve_seconds": self.solve_seconds,
            "note": self.note,
            **{k: int(v) if k in _COUNTS and float(v).is_integer() else v for k, v in self.counters.items()},
            "warnings": list(self.warnings),
        }


SURFACE_CHUNK_ROWS = 65536  # output times per streamed piece of a surface row

_COUNTS = {"steps", "output_times", "modes", "alphas", "digits", "terms", "coefficients", "anchors",
           "newton_iterations", "jacobian_factorizations"}


def load(
    config: str | os.PathLike | Mapping[str, Any] | LoadedConfig, overrides: Sequence[str] = ()
) -> Run:
    """Read and validate a config, apply overrides, assemble the model (raises ConfigError).

    ``config`` is a file path (``str`` or ``os.PathLike``), TOML text (a ``str`` that spans
    more than one line), a dict shaped as the TOML (``{"system": {"pendula": 2}, ...}``), or an
    already parsed :class:`fpend.config.LoadedConfig`. ``overrides`` are ``KEY=VALUE`` strings
    as for ``--set``.
    """
    from_file = False
    if isinstance(config, LoadedConfig):
        if overrides:
            raise ValueError("overrides apply when loading; pass the text or path instead of a LoadedConfig")
        loaded, from_file = config, not config.source.startswith("<")
    elif isinstance(config, Mapping):
        loaded = parse_config_data(dict(config), overrides=overrides)
    elif isinstance(config, str) and "\n" in config:
        loaded = parse_config_text(config, overrides=overrides)
    else:
        loaded, from_file = load_config(config, overrides), True
    return Run(loaded, assemble_model(loaded), from_file=from_file)


def assemble_model(loaded: LoadedConfig) -> Model:
    """The model of a validated config (:func:`fpend.model.build_model`); a config it cannot
    assemble (a ModelError) is refused as a ConfigError at the key to blame, as ``--set`` refuses it."""
    try:
        return build_model(loaded.config)
    except ModelError as err:
        raise loaded.error(err.key, str(err)) from None


def default_output(run: Run, output: str | os.PathLike | None) -> Path:
    """-o wins; then `[output].file` (relative to the config's folder); else CONFIG.h5.

    A config given as text or a dict has no folder: `[output].file` is then relative to the
    working folder, and without either the call is refused (UsageError).
    """
    if _in_memory(output):
        return output
    if output is not None:
        return Path(output)
    if not run.from_file:
        if run.config.output.file:
            return Path(run.config.output.file)
        raise UsageError("no output file: the config was given as text or a dict, so pass output=... "
                         "or set [output] file")
    source = Path(run.loaded.source)
    if run.config.output.file:
        return source.parent / run.config.output.file
    return source.with_suffix(".h5")


def _in_memory(output: object) -> bool:
    """``output`` is a :class:`fpend.hdf5.MemoryOutput` (the run's output collected as arrays, no file)."""
    return getattr(output, "in_memory", False) is True


def _output_file(run: Run, path: Path) -> OutputFile:
    """The output file with the provenance every command stores: root attrs ``config`` (as run)
    and ``config_resolved`` (every default filled in), and the group ``/system``; it never
    replaces the config itself (fpend/outputs.py). A :class:`fpend.hdf5.MemoryOutput` given as
    the output gets the same provenance and collects the same content in memory."""
    if _in_memory(path):
        text = run.loaded.text if getattr(path, "keep_config_text", True) else None
        resolved = resolved_text(run.config) if getattr(path, "keep_config_resolved", True) else None
        return path.provenance(text, resolved, system_table(run.config))
    return OutputFile(path, run.loaded.text, resolved_text(run.config), system_table(run.config),
                      _protected(run))


def _protected(run: Run) -> list[tuple[str, str]]:
    """Files an output must never replace (fpend/outputs.py): the config itself."""
    return [("the config", run.loaded.source)]


def output_target(run: Run, output: str | os.PathLike | None) -> Path:
    """The output path, checked against the output policy before any work is done."""
    if _in_memory(output):
        return output
    # the raw string, not a Path: Path("out/") drops the slash that says "a folder"
    raw = os.fspath(output) if output is not None else default_output(run, None)
    return check_target(raw, _protected(run), create_folder=True)


def requested_accuracy(run: Run) -> float | None:
    """`solve.accuracy`; when neither dt nor accuracy is given, the default accuracy
    (docs/NUMERICS.md, "Accuracy on request"); None: a fixed dt, honoured as given."""
    solve = run.config.solve
    if solve.accuracy is not None:
        return float(solve.accuracy)
    if run.config.is_random:
        return None  # a random path is not smooth in h: its fixed dt (default 1e-3) is the scheme's
    return None if solve.dt_given else DEFAULT_ACCURACY


def stepper_options(run: Run) -> StepperOptions:
    solve = run.config.solve
    accuracy = requested_accuracy(run)
    return StepperOptions(
        t_end=solve.t_end,
        dt=solve.dt,
        output_dt=solve.output_step,
        tolerance=memory_tolerance(solve.tolerance, accuracy),
        history=solve.history,
        extrapolate=solve.extrapolate,
        accuracy=accuracy,
        dt_given=solve.dt_given,
        energy=run.config.output.energy,
        elements=_stepper_elements(run),
        seed=solve.seed,
    )


def _stepper_elements(run: Run) -> bool:
    """`[output] elements` on a model whose element forces need the stepper's history (memory
    elements, dampers at nodes); other models are sampled from the solution (fpend.element_output)."""
    if not run.config.output.elements:
        return False
    from .element_output import has_sampled_forces

    return not has_sampled_forces(run.model)


def step_warnings(run: Run, backend_name: str) -> tuple[list[str], dict[str, float]]:
    """The one-line warning on a user's fixed dt (time stepper only) and the a-priori estimate."""
    if backend_name != "timestep" or requested_accuracy(run) is not None:
        return [], {}
    solve = run.config.solve
    text, info = fixed_dt_warning(run.model, solve.dt, solve.t_end)
    return ([text] if text else []), info


def _backend_for(run: Run):
    """choose_backend, except that `[output] energy = true` needs the time stepper (it integrates
    the absorbed work along the steps)."""
    name = run.config.solve.backend
    if run.config.output.energy:
        if name not in ("auto", "timestep"):
            raise run.loaded.error("output.energy", f'the energy output needs backend = "timestep" (or "auto"), not "{name}"')
        return REGISTRY["timestep"], "timestep (output.energy integrates the absorbed work along the steps)"
    if _stepper_elements(run) and name != "timestep":
        if name != "auto":
            raise run.loaded.error("output.elements", "the forces of memory elements (and of dampers at nodes) need "
                                   f'backend = "timestep" (or "auto"), not "{name}"')
        return REGISTRY["timestep"], "auto chose timestep because output.elements takes memory-element forces from the steps"
    named = REGISTRY.get(name)
    if named is not None and named.takes_every_model:  # what choose_backend says of it, the model left unassembled
        return named, f"solve.backend = {name}"
    return choose_backend(name, run.model)


def simulate_checks(run: Run) -> None:
    """Every refusal of :func:`simulate` before it opens its file, as ConfigErrors at their keys:
    the back end (with what ``output.energy`` and ``output.elements`` need) and the resource
    limits, or an ensemble's own (:func:`_ensemble_options`). A sweep's
    validation runs the same function on every point (fpend/sweep/commands.py), so that a point is
    refused up front exactly where ``--set`` would refuse its single run."""
    if run.config.ensemble is not None:
        _ensemble_options(run)
        return
    backend_class, note = _backend_for(run)
    if backend_class is None:
        raise run.loaded.error("solve.backend", note)
    resources.check(run.loaded, "simulate", backend_class.name)


def preflight(run: Run, output: str | os.PathLike | None = None) -> Path:
    """Every check of :func:`simulate` that needs no solve (back end, resources, output policy),
    so that a caller can refuse before printing notes or a progress bar; returns the output path."""
    simulate_checks(run)
    return output_target(run, output)


def simulate(
    run: Run,
    output: str | os.PathLike | None = None,
    progress: Callable[[float], None] | None = None,
) -> Summary:
    """Solve the motion and write `/trajectory` (README.md, "Output layout"); returns what was done.

    With `backend = "auto"`, an exact route that fails numerically (see :mod:`.backends.laplace`,
    its limits) before writing anything hands over to the time stepper, and the note says so.
    """
    return run_stages(simulate_stages(run, output, progress))


def run_stages(stages: Generator[str, None, Summary]) -> Summary:
    """Run a command's stages (:func:`simulate_stages`) to the end: its Summary."""
    while True:
        try:
            next(stages)
        except StopIteration as done:
            return done.value


def simulate_stages(
    run: Run,
    output: str | os.PathLike | None = None,
    progress: Callable[[float], None] | None = None,
) -> Generator[str, None, Summary]:
    """:func:`simulate` in three stages, for a caller that runs several of them side by side (a
    sweep's worker: the same code then runs for a task's points one after the other, and finds
    the processor's caches warm from the point before): it yields ``"solve"`` when the output is
    open with its provenance, just before the solve, then ``"finish"`` after the solve, and
    returns the Summary when the output is complete. Stopped early (``close()``), its output is
    discarded, as by an exception."""
    clock = resources.wall_clock(run.loaded)  # limits.wall_seconds, checked in the sink and the progress
    if clock is not None:
        progress = clock.watch(progress)
    if run.config.ensemble is not None:
        return simulate_ensemble(run, output, progress)
    path = preflight(run, output)
    with _output_file(run, path) as out:
        writer = None
        io_seconds = 0.0  # the sink's I/O time is taken off, so solve_seconds is the solve alone

        n = run.model.n
        if _in_memory(out) and not (run.model.nodes or run.model.spherical is not None or run.config.output.energy
                                    or run.config.output.elements):
            # the rows of angle and angular_velocity, as many as output times (where they may lie)
            from .backends.grid import output_count

            out.expect_rows(output_count(run.config.solve.t_end, run.config.solve.output_step), 2 * n)

            def row_target(start: int, count: int):
                # the rows the compiled loop may write in place: the writer's own (backends/row_target.py)
                rows = open_writer().spare_rows(start, count)
                given[:] = rows or ()
                return rows
        else:
            row_target = None
        given: list[np.ndarray] = []  # the rows last given to the back end: handed back as they are, all finite
        spatial = None
        if run.model.spherical is not None:
            from .spherical import SphericalSamples  # spherical motion only

            spatial = SphericalSamples(n)
        with_energy = run.config.output.energy

        table = None
        if run.config.output.elements:
            from .element_output import element_table  # [output] elements only

            table = element_table(run.model)

        def open_writer():
            nonlocal io_seconds, writer
            if writer is None:  # (its time is the sink's I/O)
                start = time.perf_counter()
                writer = out.trajectory_writer(n, nodes=run.model.nodes, spherical=spatial is not None, energy=with_energy,
                                               elements=table)
                io_seconds += time.perf_counter() - start
            return writer

        def sink(t: np.ndarray, q: np.ndarray, v: np.ndarray) -> None:
            nonlocal io_seconds
            if clock is not None and len(t):
                clock.check(float(t[-1]))
            open_writer()
            start = time.perf_counter()
            # the very rows given to the back end, handed back: written in place and finite (backends/row_target.py)
            checked = bool(given) and q is given[0] and v is given[1]
            if checked:  # (a plain model, row_target: the rows are angle and angular_velocity whole, as handed out)
                writer.append(t, q, v, checked=True)
                io_seconds += time.perf_counter() - start
                return
            q, energy, elements = _split_columns(run, t, q, v)
            if spatial is not None:  # rows hold the directions u and rates u' (docs/MODEL.md §5)
                samples = spatial(q, v)
                writer.append(t, samples["angle"], samples["angular_velocity"], spherical=samples, energy=energy,
                              elements=elements)
            else:
                # columns past n are massless-node displacements (their rates are not state)
                writer.append(t, q[:, :n], v[:, :n], q[:, n:] if run.model.nodes else None, energy=energy,
                              elements=elements)
            io_seconds += time.perf_counter() - start

        def restart() -> None:
            if writer is not None:
                writer.rewind()

        def open_group(*args):
            nonlocal io_seconds
            start = time.perf_counter()
            group = out.write_group(*args)
            io_seconds += time.perf_counter() - start
            return group

        yield "solve"
        backend, counters, solve_seconds, note = _run_backend(run, sink, progress, restart, open_group, row_target)
        solve_seconds -= io_seconds
        yield "finish"
        for name, (coords, data_vars, attrs) in backend.groups.items():
            out.write_group(name, coords, data_vars, attrs)
        warnings, a_priori = step_warnings(run, backend.name)
        if a_priori:
            counters["a_priori_error"] = a_priori["error"]
        if backend.name == "timestep" and "dt_used" not in counters:
            counters["dt_used"] = run.config.solve.dt
        keys = ("estimated_error", "accuracy", "dt_used", "a_priori_error")
        extra = {key: counters[key] for key in keys if key in counters}
        if warnings:
            extra["warnings"] = "\n".join(warnings)
        out.set_attrs(backend=backend.name, solve_seconds=solve_seconds, steps=int(counters.get("steps", 0)), **extra)
    # the solve's CPU: the back end's minus the sink's I/O, taken as its wall time (writes that do
    # not wait; no CPU clock in the sink: a system call inside the timed solve)
    return Summary("simulate", str(path), backend.name, solve_seconds, note, counters, warnings,
                   getattr(backend, "solve_cpu_seconds", 0.0) - io_seconds)


def _run_backend(run: Run, sink, progress, restart=None, open_group=None, row_target=None):
    """Choose the back end of `solve.backend` and run it: (backend, counters, seconds, note).
    ``row_target``: where the back end may write the rows it hands ``sink`` (its ``row_target``).

    With `auto`, a NumericalError of the exact route (raised before any output) hands over to
    the time stepper; with an exact route asked for by name, the error says to use the stepper.
    """
    backend_class, note = _backend_for(run)
    if backend_class is None:
        raise run.loaded.error("solve.backend", note)
    delivered = False

    def counted(t: np.ndarray, q: np.ndarray, v: np.ndarray) -> None:
        nonlocal delivered
        delivered = True
        sink(t, q, v)

    try:
        backend, counters, seconds = _solve(backend_class, run, counted, progress, restart, open_group, row_target)
    except NumericalError as err:
        if backend_class.name == "timestep" or delivered:
            raise
        if run.config.solve.backend != "auto":
            raise NumericalError(f"{err}; solve.backend = \"timestep\" integrates any model"
                                 " (--set solve.backend=timestep)") from None
        note = (f"auto tried {backend_class.name}, which failed numerically: {err}; so auto fell back to timestep")
        resources.check(run.loaded, "simulate", "timestep")
        backend, counters, seconds = _solve(REGISTRY["timestep"], run, sink, progress, restart, open_group, row_target)
    return backend, counters, seconds, note


def _solve(backend_class, run: Run, sink, progress, restart=None, open_group=None, row_target=None):
    """Prepare (untimed) and run one back end: (backend, counters, seconds). ``restart`` clears
    what the sink received when an accuracy-controlled run is repeated at a smaller step;
    ``open_group`` opens a streamed output group (None: the back end writes no extra group)."""
    backend = backend_class(run.model, stepper_options(run))
    backend.restart = restart
    backend.open_group = open_group
    backend.row_target = row_target
    backend.prepare()
    cpu = time.thread_time()  # (the CPU clock, a system call, outside the timed span)
    start = time.perf_counter()
    try:
        counters = backend.simulate(sink, progress)
    except FpendError as err:
        from .backends.series.common import SeriesRefusal  # lazily: the series package is heavy

        if isinstance(err, SeriesRefusal):  # a refusal of the config (too costly here): at the key
            raise run.loaded.error("solve.backend", err.message) from None
        raise
    seconds = time.perf_counter() - start
    backend.solve_cpu_seconds = time.thread_time() - cpu
    return backend, counters, seconds


def solve_trajectory(run: Run, progress: Callable[[float], None] | None = None) -> Trajectory:
    """Solve the motion and return it in memory (no file); back end chosen (and `auto`'s fallback
    to the stepper) as for :func:`simulate`."""
    chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    _run_backend(run, lambda t, q, v: chunks.append((t, q, v)), progress, restart=chunks.clear)
    t, q, v = (np.concatenate([c[i] for c in chunks]) for i in range(3))
    n = run.model.n
    q, energy, elements = _split_columns(run, t, q, v)
    table = None
    if elements is not None:
        from .element_output import element_table

        table = element_table(run.model)
    if run.model.spherical is not None:
        from .spherical import SphericalSamples

        samples = SphericalSamples(n)(q, v)
        traj = Trajectory(t, samples["angle"], samples["angular_velocity"], spherical=samples, energy=energy)
    elif run.model.nodes:
        traj = Trajectory(t, q[:, :n], v[:, :n], q[:, n:], run.model.nodes, energy=energy)
    else:
        traj = Trajectory(t, q, v, energy=energy)
    if elements is not None:
        traj.elongation, traj.force = elements
        traj.element_kind, traj.element_link, traj.element_table = table.kind, table.link, table.table
    return traj


def _split_columns(run: Run, t: np.ndarray, q: np.ndarray, v: np.ndarray):
    """A back end's rows -> (coordinates, energy parts or None, (elongation, force) or None).

    The stepper appends the absorbed work (`[output] energy`) and, for models with memory
    elements, the elongations and tensions of every element instance; other models' element
    columns are sampled here from the solution (:mod:`fpend.element_output`)."""
    width = run.model.dof if run.model.spherical is None else 3 * run.model.n
    coordinates = q[:, :width]
    energy = None
    at = width
    if run.config.output.energy:
        energy = energy_parts(run.model, coordinates, v, q[:, at])
        at += 1
    elements = None
    if run.config.output.elements:
        if q.shape[1] > at:
            k = (q.shape[1] - at) // 2
            elements = (q[:, at : at + k], q[:, at + k : at + 2 * k])
        else:
            from .element_output import sample_memory_free  # [output] elements only

            elements = sample_memory_free(run.model, t, coordinates, v)
    return coordinates, energy, elements


def compute_modes(run: Run) -> Modes:
    """Modes of the model linearized about rest (docs/MODEL.md §3-4): elastic frequencies and shapes,
    and for dissipative models the damped frequency, decay rate, damping ratio and creeping part
    of each mode (see :func:`fpend.backends.modal.dissipative_modes`)."""
    return _modes_and_relaxation(run)[0]


def _modes_model(run: Run) -> Model:
    """The model whose modes are taken: temperatures at their means, loads off, exact geometry
    linearized about rest; a ConfigError where modes do not apply (spherical motion, an element
    stretched at rest)."""
    if run.model.motion == "spherical":
        raise run.loaded.error("system.motion", 'modes of spherical pendula are not implemented (use motion = "planar")')
    from .model import frozen, geometry_at_rest

    model = frozen(run.model)  # temperatures at their means, loads off
    if model.geometry == "exact":
        try:
            model = geometry_at_rest(model)
        except ModelError as err:
            raise run.loaded.error(err.key, str(err)) from None
    return model


def modes_checks(run: Run) -> Model:
    """Every refusal of :func:`modes` before its eigenproblem (the resource limits, then
    :func:`_modes_model`'s), run by a sweep's validation too; returns the model to analyse."""
    resources.check(run.loaded, "modes", "modal")
    return _modes_model(run)


def _modes_and_relaxation(run: Run, model: Model | None = None) -> tuple[Modes, np.ndarray]:
    """The modes (and real roots) of ``model``, by default :func:`_modes_model` of ``run``."""
    from .backends.modal import dissipative_modes, elastic_modes, is_dissipative  # scipy.linalg: not at import

    if model is None:
        model = _modes_model(run)
    try:
        if is_dissipative(model):
            return dissipative_modes(model, run.config.solve.tolerance)
        return elastic_modes(model), np.zeros(0)
    except np.linalg.LinAlgError as err:  # LAPACK gave up (ggev, SVD): a numerical failure, exit 3
        raise NumericalError(f"the eigenvalue problem of the modes could not be solved ({err}); "
                             "values that span many orders of magnitude can cause this") from None


def modes(run: Run, output: str | os.PathLike | None = None) -> Summary:
    """Modal analysis, written to `/modes` (and `/relaxation` for real roots)."""
    model = modes_checks(run)
    path = output_target(run, output)
    start = time.perf_counter()
    result, relaxation = _modes_and_relaxation(run, model)
    solve_seconds = time.perf_counter() - start
    with _output_file(run, path) as out:
        out.write_modes(result)
        if relaxation.size:
            out.write_group(
                "relaxation",
                {"root": (np.arange(1, relaxation.size + 1), "1")},
                {"rate": (("root",), relaxation, "1/s", {"long_name": "real principal-sheet roots p = -rate"})},
            )
        out.set_attrs(backend="modal", solve_seconds=solve_seconds)
    note = ("elastic frequencies and shapes, principal-sheet roots of the linearized model"
            if "damped_frequency" in result.extra else "elastic frequencies and shapes")
    return Summary("modes", str(path), "modal", solve_seconds, note, {"modes": float(len(result.frequency))})


def surface_checks(run: Run) -> tuple[Any, int]:
    """Every refusal of :func:`surface` before its rows, as ConfigErrors at their keys (no
    [surface] table, a nonlinear model, the resource limits, a model that does not decouple into
    creep modes, a mode without creep), run by a sweep's validation too; returns the series'
    decomposition (:func:`fpend.backends.series.decompose`) and the index of the mode."""
    from .backends import series

    settings = run.config.surface
    if settings is None:
        raise run.loaded.error("surface", "the config has no [surface] table (alpha_count = ..., mode = ...)")
    if not run.model.is_linear:
        raise _nonlinear_surface_error(run)
    resources.check(run.loaded, "surface", "series")
    try:
        plan = series.decompose(run.model)
    except series.SeriesRefusal as err:
        # the series' own advice names another back end, which does not make surfaces
        reason = err.message.removeprefix("series back end: ").split("; use backend", 1)[0]
        raise run.loaded.error("surface", f"the model does not decouple into creep modes: {reason}") from None
    creeping = [s for s in range(plan.n) if plan.a[s] > 0]
    if not creeping:
        raise run.loaded.error("surface", "no mode of this model has a creep term (no creep element stretches)")
    index = (settings.mode - 1) if settings.mode is not None else creeping[0]
    if index >= plan.n or plan.a[index] <= 0:
        raise run.loaded.error("surface.mode", f"mode {index + 1} has no creep term (creeping modes: "
                                                + ", ".join(str(s + 1) for s in creeping) + ")")
    return plan, index


def surface(run: Run, output: str | os.PathLike | None = None, workers: int | None = None) -> Summary:
    """Creep-mode surfaces T1(t, alpha), T1~(t, alpha) of one decoupled mode (docs/MODEL.md §4,
    [H1]'s Figs. 4-5), written to `/surface` with dims (alpha, time).

    The mode's coefficients a (creep) and b (elastic) come from the model, decoupled as the series
    back end does; alpha runs over `[surface]` (both ends allowed: alpha = 0 and 1 are the classical
    oscillators). The times are those of [solve].

    With ``workers`` > 1 each alpha is one sweep point (README.md, "Sweeps"): the run with
    ``surface.alphas = [alpha]`` on the sweep's local pool, so that `fpend surface` and
    `fpend sweep --command surface` share one mechanism. In one process (``workers`` None or 1)
    the rows are streamed alpha by alpha, chunk by chunk of the output times (README.md, "Limits"),
    by the same series function; ``solve_seconds`` is the sum of the rows' solve times.
    """
    from .backends import series
    from .backends.grid import OutputGrid

    plan, index = surface_checks(run)
    path = output_target(run, output)
    a, b = float(plan.a[index]), float(plan.b[index])
    settings = run.config.surface
    alphas = settings.alpha_values()
    # streamed (README.md, "Limits"): alpha by alpha, chunk by chunk of the output times
    grid = OutputGrid(run.config.solve.t_end, run.config.solve.output_step, SURFACE_CHUNK_ROWS)
    solve_seconds = 0.0
    clock = resources.wall_clock(run.loaded)
    pooled = workers is not None and workers > 1 and alphas.size > 1
    with _output_file(run, path) as out:
        group = out.write_group(
            "surface",
            {"alpha": (alphas, "1"), "time": (Streamed(len(grid)), "s")},
            {
                "T1": (("alpha", "time"), None, "1", {"long_name": "creeping mode T1(t, alpha): xi(0) = 1, xi'(0) = 0"}),
                "T1tilde": (("alpha", "time"), None, "s", {"long_name": "creeping mode T1~(t, alpha): xi(0) = 0, xi'(0) = 1"}),
            },
            {"kinetic_ratio": a / b, "a": a, "b": b, "mode": index + 1, "derivative": plan.derivative},
        )
        start = 0
        for times in grid.chunks():
            group.write("time", start, times)
            start += times.size
        if pooled:  # one sweep point per alpha on a pool; each row whole, written as its point ends
            for i, t1, t1tilde, seconds in _surface_rows(run, alphas, workers):
                group.write("T1", 0, t1, at=(i,))
                group.write("T1tilde", 0, t1tilde, at=(i,))
                solve_seconds += seconds
            rows = iter(())
        else:
            rows = series.creep_mode_surface_rows(alphas, a / b, grid, b, run.config.solve.tolerance,
                                                  derivative=plan.derivative)
        while True:
            began = time.perf_counter()
            piece = next(rows, None)
            solve_seconds += time.perf_counter() - began
            if piece is None:
                break
            i, start, t1, t1tilde = piece
            if clock is not None:  # the time reached in this alpha's row
                clock.check(min(run.config.solve.t_end, run.config.solve.output_step * (start + t1.size - 1)))
            group.write("T1", start, t1, at=(i,))
            group.write("T1tilde", start, t1tilde, at=(i,))
        out.set_attrs(backend="series", solve_seconds=solve_seconds)
    note = f"mode {index + 1}: a = {a:.6g}, b = {b:.6g}, a/b = {a / b:.6g}"
    return Summary("surface", str(path), "series", solve_seconds, note, {"alphas": float(len(alphas))})


def _surface_rows(run: Run, alphas: np.ndarray, workers: int) -> Iterator[tuple[int, np.ndarray, np.ndarray, float]]:
    """``(alpha index, T1 row, T1~ row, solve seconds)`` of each alpha as its sweep point ends, one
    point per alpha (:func:`fpend.sweep.executors.map_points`): the config as run with
    ``surface.alphas = [alpha]``. Only the rows of points in flight are held, never the surface."""
    from .sweep.executors import map_points
    from .sweep.worker import PointTask

    tasks = [PointTask(k, run.loaded.text, run.loaded.source, (f"surface.alphas=[{float(alpha)!r}]",), "surface")
             for k, alpha in enumerate(alphas)]
    for outcome in map_points(tasks, workers):
        if outcome.status != 0:  # the message is already the one line of the error
            message = f"{outcome.message} (surface alpha = {alphas[outcome.point]:g})"
            if outcome.status == NumericalError.exit_code:
                raise NumericalError(message)
            raise UsageError(message) if outcome.status == UsageError.exit_code else FpendError(message)
        group = outcome.snapshot.groups["surface"]
        yield (outcome.point, group.variables["T1"].values[0], group.variables["T1tilde"].values[0],
               float(outcome.snapshot.attrs.get("solve_seconds", 0.0)))


def _nonlinear_surface_error(run: Run) -> Exception:
    """The surfaces are of the linearized creep modes: say which key makes the model nonlinear."""
    why = "surfaces are those of the linear creep modes (docs/MODEL.md §4) and this model is nonlinear"
    if run.config.system.gravity_model != "linear" and run.config.system.gravity != 0.0:
        return run.loaded.error("system.gravity_model", f'{why}: set gravity_model = "linear"'
                                " (--set system.gravity_model=linear) for the linearized gravity of [H1]")
    for index, element in enumerate(run.config.element):
        if getattr(element, "cubic", 0.0):
            return run.loaded.error(f"element.{index}.cubic", f"{why}: the surfaces need cubic = 0")
    return run.loaded.error("surface", why)


def _stability_refusal(run: Run, err: Exception) -> FpendError:
    key = "element" if run.model.creep else "temperature"
    return run.loaded.error(key, f"fpend stability: {err}")


def stability_checks(run: Run) -> None:
    """Every refusal of :func:`stability` before its computation, as ConfigErrors: random
    temperatures need an ensemble on the time stepper (:func:`_ensemble_options`); Floquet theory
    a planar small-angle model without creep and with a common period
    (:func:`fpend.stability.refusal`). Run by a sweep's validation too."""
    from . import stability as floquet_theory

    if run.model.is_random:
        _ensemble_options(run)
        return
    try:
        floquet_theory.refusal(run.model)
    except floquet_theory.StabilityRefusal as err:
        raise _stability_refusal(run, err) from None


def stability(run: Run, output: str | os.PathLike | None = None) -> Summary:
    """Floquet multipliers of the linearized model over the period of its temperatures, written to
    `/stability` (README.md "Stability"; :mod:`fpend.stability`). Random temperatures: see
    :func:`stochastic_stability`."""
    from . import stability as floquet_theory

    if run.model.is_random:
        return stochastic_stability(run, output)
    stability_checks(run)
    start = time.perf_counter()
    try:
        result = floquet_theory.floquet(run.model)
    except floquet_theory.StabilityRefusal as err:
        raise _stability_refusal(run, err) from None
    solve_seconds = time.perf_counter() - start
    path = default_output(run, output)
    with _output_file(run, path) as out:
        out.write_stability(result.multipliers, result.period, result.growth_rate, result.stable,
                            liouville_error=result.liouville_error)
        out.set_attrs(backend="floquet", solve_seconds=solve_seconds)
    word = "stable" if result.stable else "unstable"
    note = (f"{result.multipliers.size} multipliers over the period {result.period:.6g} s, max |rho| = "
            f"{np.max(np.abs(result.multipliers)):.10g}, growth rate {result.growth_rate:.6g} 1/s: {word}")
    return Summary("stability", str(path), "floquet", solve_seconds, note,
                   {"growth_rate": result.growth_rate, "stable": float(result.stable),
                    "period": result.period, "liouville_error": result.liouville_error})


def _ensemble_options(run: Run) -> StepperOptions:
    """The stepper options of an `[ensemble]` run, once its config is checked (before any file)."""
    from .backends import ensemble

    if run.config.ensemble is None:
        raise run.loaded.error("ensemble", "random temperatures need [ensemble] paths = N for this command")
    if run.config.solve.backend not in ("auto", "timestep"):
        raise run.loaded.error("solve.backend", "ensembles run on the time stepper (backend = \"timestep\" or \"auto\")")
    reason = ensemble.refusal(run.model)
    if reason:
        raise run.loaded.error("ensemble", reason)
    return stepper_options(run)


def _ensemble(run: Run, keep_energy: bool, progress=None, rows=None):
    """Run `[ensemble] paths` sample paths (:mod:`fpend.backends.ensemble`, its rows to ``rows``
    when given); (result, seconds)."""
    from .backends import ensemble

    options = _ensemble_options(run)
    ensemble.run_ensemble(run.model, replace(options, t_end=min(options.t_end, options.dt)), 1)  # load the kernel
    start = time.perf_counter()
    result = ensemble.run_ensemble(run.model, options, run.config.ensemble.paths, keep_energy, progress, rows=rows)
    return result, time.perf_counter() - start


def simulate_ensemble(run: Run, output: str | os.PathLike | None = None, progress=None) -> Summary:
    """`[ensemble] paths = N`: N sample paths together; `/trajectory` holds the first, `/ensemble`
    the mean, mean square and its standard error over the paths (README.md "Ensembles"), both
    streamed to the file block by block of rows as the paths advance."""
    from .backends.grid import output_count

    options = _ensemble_options(run)  # refused before the file is opened
    paths, seed = run.config.ensemble.paths, run.config.solve.seed
    path = default_output(run, output)
    with _output_file(run, path) as out:
        writer = out.trajectory_writer(run.model.n)
        group = out.ensemble_group(output_count(options.t_end, options.output_dt), run.model.n, paths, seed)
        io_seconds = 0.0  # taken off, so solve_seconds is the solve alone

        def rows(block) -> None:
            nonlocal io_seconds
            began = time.perf_counter()
            writer.append(block.time, block.first_angle, block.first_velocity)
            group.write("time", block.start, block.time)
            for name in ("mean", "mean_square", "mean_square_stderr"):
                group.write(f"angle_{name}", block.start, getattr(block, name))
            io_seconds += time.perf_counter() - began

        result, solve_seconds = _ensemble(run, False, progress, rows)
        solve_seconds -= io_seconds
        out.set_attrs(backend="timestep", solve_seconds=solve_seconds, steps=int(result.steps))
    note = f"{paths} paths, seed {seed}, ensemble loop"
    return Summary("simulate", str(path), "timestep", solve_seconds, note, {"steps": float(result.steps), "paths": float(paths)})


def stochastic_stability(run: Run, output: str | os.PathLike | None = None) -> Summary:
    """Random temperatures: top Lyapunov exponent and mean-square growth rate of the linearized,
    unforced chain from `[ensemble]` paths started at `[initial]` (:func:`fpend.backends.ensemble.growth_rates`)."""
    from dataclasses import replace as dc_replace

    from .backends.ensemble import growth_rates
    from .model import linearized

    model = linearized(run.model)
    thermo = model.thermo
    params = dict(thermo.params)
    params["natural_length"] = np.zeros_like(params["natural_length"])  # the variational equation: no forcing
    model = dc_replace(model, thermo=dc_replace(thermo, params=params), loads=[], load_pendulum=np.zeros(0, dtype=int))
    stripped = Run(run.loaded, model)
    result, solve_seconds = _ensemble(stripped, True)
    try:
        rates = growth_rates(result.time, result.energy)
    except ValueError as err:
        raise run.loaded.error("initial", str(err)) from None
    path = default_output(run, output)
    with _output_file(run, path) as out:
        out.write_stochastic_stability(paths=run.config.ensemble.paths, seed=run.config.solve.seed, **rates)
        out.set_attrs(backend="ensemble", solve_seconds=solve_seconds)
    stable = rates["mean_square_growth_rate"] < 0
    note = (f"top Lyapunov {rates['top_lyapunov']:.5g} +- {rates['top_lyapunov_stderr']:.2g} 1/s, mean-square growth "
            f"{rates['mean_square_growth_rate']:.5g} +- {rates['mean_square_growth_rate_stderr']:.2g} 1/s "
            f"({run.config.ensemble.paths} paths; {'stable' if stable else 'unstable'} in the mean square)")
    return Summary("stability", str(path), "ensemble", solve_seconds, note, rates)


def chart(run: Run, output: str | os.PathLike | None = None) -> Summary:
    """`[chart]`: the Ince-Strutt stability chart (`/stability_chart`) or resonance curves
    (`/resonance`) over the frequency of one harmonic temperature (:mod:`fpend.charts`)."""
    from . import charts
    from .stability import StabilityRefusal

    settings = run.config.chart
    if settings is None:
        raise run.loaded.error("chart", "the config has no [chart] table (kind = \"stability\" or \"resonance\", ...)")
    start = time.perf_counter()
    try:
        if settings.kind == "stability":
            result = charts.stability_chart(run.model, settings.temperature, settings.frequencies(), settings.amplitudes())
        else:
            options = stepper_options(run)
            result = charts.resonance_curves(run.model, options, settings.temperature, settings.frequencies(),
                                             settings.settle * options.t_end)
    except StabilityRefusal as err:
        raise run.loaded.error("chart", str(err)) from None
    except ValueError as err:
        raise run.loaded.error("chart", str(err)) from None
    solve_seconds = time.perf_counter() - start
    path = default_output(run, output)
    with OutputFile(path, run.loaded.text) as out:
        if settings.kind == "stability":
            out.write_stability_chart(result.frequency, result.amplitude, result.growth_rate, result.max_multiplier,
                                      temperature=settings.temperature, liouville_error=result.liouville_error)
            note = (f"{result.growth_rate.size} points, {int(np.sum(result.max_multiplier > 1 + 1e-9))} unstable, "
                    f"Liouville error {result.liouville_error:.2g}")
        else:
            frequencies = compute_modes(run).frequency
            out.write_resonance(result.frequency, result.amplitude, frequencies, temperature=settings.temperature,
                                settle=result.settle)
            best = result.frequency[np.argmax(result.amplitude.max(axis=1))]
            note = f"{result.frequency.size} frequencies, largest steady amplitude at {best:.4g} rad/s"
        out.set_attrs(backend="chart", solve_seconds=solve_seconds)
    return Summary("chart", str(path), settings.kind, solve_seconds, note)
