"""The `fpend` command line: a thin layer over :mod:`fpend.api` (README.md, "Commands")."""

from __future__ import annotations

import copy
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Optional

import typer

from . import collector
from .errors import EXIT_INTERNAL, EXIT_INTERRUPTED, FpendError, UsageError

app = typer.Typer(
    add_completion=True,
    rich_markup_mode=None,  # help texts name TOML tables like [surface]: no Rich markup to swallow them
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Dynamics of pendulum chains with elastic, viscous, hereditary and fractional creep links.",
)

def _version(value: bool) -> None:
    if value:
        from . import __version__

        print(f"fpend {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """Dynamics of pendulum chains with elastic, viscous, hereditary and fractional creep links."""


ConfigArg = Annotated[Path, typer.Argument(help="TOML config file.", show_default=False)]
ConfigsArg = Annotated[list[Path], typer.Argument(
    help="TOML config file(s); several run one after another in this one process.", show_default=False)]
OutputOpt = Annotated[Optional[str], typer.Option("-o", "--output", help="Output HDF5 file (default: CONFIG.h5).")]
SetOpt = Annotated[
    Optional[list[str]],
    typer.Option("--set", help="Override a config key: --set solve.dt=1e-4 (value parsed as TOML).", metavar="KEY=VALUE"),
]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar, notes or summary line (errors still print).")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print a machine-readable summary on stdout, nothing else.")]


def _json_text(value) -> str:
    """One JSON line (``--json``); the json module is imported only by the runs that print one."""
    import json

    return json.dumps(value)


def _count(number: int, singular: str, plural: str | None = None) -> str:
    """'1 pendulum', '2 pendula'."""
    return f"{number} {singular if number == 1 else (plural or singular + 's')}"


def _say(message: str, quiet: bool) -> None:
    if not quiet:
        print(message, file=sys.stderr)


@contextmanager
def _reported(json_output: bool = False, quiet: bool = False) -> Iterator[None]:
    """Turn fpend's errors into one line on stderr and the exit codes of README.md ("Exit status").

    numpy's RuntimeWarnings (overflow, invalid value) are held back: every result is checked
    finite before it is written (exit 3 otherwise), so they become one note after a successful
    command (none under --quiet or --json) and nothing beside an error line.
    """
    import warnings

    from .outputs import Terminated, acknowledge_termination, signals_as_exceptions

    collector.resume_after_startup()  # the command's modules are loaded: its work collects as usual

    try:
        with signals_as_exceptions(), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            yield
        numeric = sorted({str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)})
        if numeric:
            _say(f"fpend: note: numpy reported {'; '.join(numeric)} in intermediate values; "
                 "the results written were checked finite", quiet or json_output)
    except FpendError as err:
        _fail(str(err), err.exit_code, json_output)
    except KeyboardInterrupt:
        _stopped_by_signal(EXIT_INTERRUPTED)
        _fail("interrupted; no output file was written", EXIT_INTERRUPTED, json_output)
    except Terminated as err:  # SIGTERM/SIGHUP: the temporary file is gone already
        acknowledge_termination()
        _stopped_by_signal(128 + err.signum)
        _fail(f"terminated ({err.name}); no output file was written", 128 + err.signum, json_output)
    except (typer.Exit, typer.Abort):
        raise
    except Exception as err:  # a bug: say so briefly; FPEND_DEBUG=1 shows the traceback
        if os.environ.get("FPEND_DEBUG"):
            raise
        _fail(f"internal error ({type(err).__name__}: {err}); rerun with FPEND_DEBUG=1 for a traceback",
              EXIT_INTERNAL, json_output)


_signal_exit: int | None = None  # the exit status of a command a signal stopped (see main)


def _stopped_by_signal(code: int) -> None:
    global _signal_exit
    _signal_exit = code


def _exit_at_once(code: int) -> None:
    """End the process now, without the interpreter's teardown: after a signal stopped a command,
    an object the signal's exception interrupted half-built (an llvmlite reference while numba
    compiles, say) can fail in its finalizer at exit and print a traceback after the one-line
    error. The command's files are closed or removed by then; only the standard streams remain."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def _fail(message: str, code: int, json_output: bool) -> None:
    """One line per error on stderr (a config may have several); with --json, also on stdout."""
    lines = message.splitlines() or [message]
    for line in lines:
        print(f"fpend: error: {line}", file=sys.stderr)
    if json_output:
        _print_stdout(_json_text({"error": lines[0], "errors": lines, "exit_status": code}))
    raise typer.Exit(code)


def _print_stdout(text: str) -> None:
    """Print on stdout; a full or closed stdout is a one-line error (exit 3), not a traceback."""
    try:
        print(text)
        sys.stdout.flush()
    except OSError as err:
        try:
            sys.stdout = open(os.devnull, "w")  # nothing more reaches the broken stream
        except OSError:
            pass
        print(f"fpend: error: cannot write to stdout: {err.strerror or err}", file=sys.stderr)
        raise typer.Exit(3) from None


@contextmanager
def _progress(t_end: float, quiet: bool) -> Iterator[Callable[[float], None] | None]:
    """A Rich progress bar over simulated time, on a terminal only."""
    if quiet or not sys.stderr.isatty():
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    columns = (
        TextColumn("simulating"),
        BarColumn(),
        TextColumn("t = {task.completed:.4g} / {task.total:.4g} s"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("run", total=t_end)
        yield lambda t: bar.update(task, completed=t)


def _notes(run, quiet: bool) -> None:
    from .describe import warnings

    for text in warnings(run.config, run.model):
        _say(f"fpend: note: {text}", quiet)


def _finish(summary, json_output: bool, quiet: bool, text: str) -> None:
    if json_output:
        _print_stdout(_json_text(summary.as_dict()))
    else:
        _say(text, quiet)


def _for_each(configs: list[Path], output: Path | None, json_output: bool, body: Callable[[Path], None]) -> None:
    """Batch shell runs: run ``body`` for each config in turn, paying start-up once. A failing
    config does not stop the others; the exit status is that of the first failure (130 stops all).
    With --json each config prints its own summary line (JSON Lines)."""
    if len(configs) > 1 and output is not None:
        with _reported(json_output):
            raise UsageError("-o names one output file; with several configs each output goes next to its"
                             " config (or to its [output].file)")
    status = 0
    for config in configs:
        try:
            body(config)
        except typer.Exit as stop:
            if len(configs) == 1 or stop.exit_code == EXIT_INTERRUPTED:
                raise
            status = status or stop.exit_code
    if status:
        raise typer.Exit(status)


@app.command()
def simulate(configs: ConfigsArg, output: OutputOpt = None, set_: SetOpt = None, quiet: QuietOpt = False,
             json_output: JsonOpt = False) -> None:
    """Solve the motion; writes group /trajectory."""
    from . import api

    def batch_prefix(config: Path) -> str:
        return f"{config}: " if len(configs) > 1 else ""  # in a batch, say which config's result it is

    def one(config: Path) -> None:
        with _reported(json_output, quiet):
            run = api.load(config, set_ or ())
            if run.config.ensemble is None:
                api.preflight(run, output)  # a refusal is the only line: no notes before it
            _notes(run, quiet or json_output)
            with _progress(run.config.solve.t_end, quiet or json_output) as progress:
                summary = api.simulate(run, output, progress)
            for text in summary.warnings:  # shown even under --quiet and --json: the result may be wrong
                print(f"fpend: warning: {batch_prefix(config)}{text}", file=sys.stderr)
            steps = int(summary.counters.get("steps", 0))
            work = f"{_count(steps, 'step')}, " if steps else ""
            accuracy = _accuracy_text(summary.counters)
            _finish(summary, json_output, quiet,
                    f"simulate: {_count(run.model.n, 'pendulum', 'pendula')} to t = {run.config.solve.t_end:g} s"
                    f" with {summary.backend}, {work}solve {summary.solve_seconds:.3g} s{accuracy}; wrote {summary.output}"
                    + ("" if summary.note.startswith("solve.backend") else f"; {summary.note}"))

    _for_each(configs, output, json_output, one)


def _accuracy_text(counters: dict) -> str:
    """The error estimate of a time-stepper run for the closing line."""
    estimate = counters.get("estimated_error")
    if "accuracy" in counters:
        return (f", dt = {counters['dt_used']:.3g} s with Richardson extrapolation, estimated max angle error"
                f" {estimate:.2g} rad <= accuracy {counters['accuracy']:.2g} rad")
    if estimate is not None:
        return f", estimated max angle error {estimate:.2g} rad (Richardson)"
    if "a_priori_error" in counters:
        return f", a-priori angle error ~{counters['a_priori_error']:.2g} rad (fixed dt)"
    return ""


@app.command()
def modes(configs: ConfigsArg, output: OutputOpt = None, set_: SetOpt = None, quiet: QuietOpt = False,
          json_output: JsonOpt = False) -> None:
    """Modal analysis; writes group /modes."""
    from . import api

    def one(config: Path) -> None:
        with _reported(json_output, quiet):
            run = api.load(config, set_ or ())
            summary = api.modes(run, output)
            _finish(summary, json_output, quiet,
                    f"modes: {_count(run.model.n, 'mode')}, {summary.note}; wrote {summary.output}")

    _for_each(configs, output, json_output, one)


@app.command()
def surface(configs: ConfigsArg, output: OutputOpt = None, set_: SetOpt = None, quiet: QuietOpt = False,
            json_output: JsonOpt = False,
            workers: Annotated[Optional[int], typer.Option("--workers", help="Worker processes for the alphas (default 1: in this process).")] = None) -> None:
    """Creep-mode surfaces of one mode; writes group /surface.

    T1(t, alpha) and T1~(t, alpha) of one decoupled creep mode over the [surface] alphas,
    at the [solve] times ([H1]'s Figs. 4-5, docs/MODEL.md §4). Each alpha is one point of the
    sweep machinery (as `fpend sweep`), in this process or on --workers processes.
    """
    from . import api

    def one(config: Path) -> None:
        with _reported(json_output, quiet):
            if workers is not None and workers < 1:
                raise UsageError(f"--workers must be >= 1, got {workers}")
            run = api.load(config, set_ or ())
            summary = api.surface(run, output, workers)
            _finish(summary, json_output, quiet,
                    f"surface: {_count(int(summary.counters['alphas']), 'alpha')} to t = {run.config.solve.t_end:g} s"
                    f" for {summary.note}, solve {summary.solve_seconds:.3g} s; wrote {summary.output}")

    _for_each(configs, output, json_output, one)


class _ArgsInOrder(typer.core.TyperCommand):
    """Keeps the raw arguments, so that `sweep` knows the order of --grid and --values."""

    def parse_args(self, ctx, args: list[str]) -> list[str]:
        ctx.meta["fpend_raw_args"] = list(args)
        return super().parse_args(ctx, args)


def _dims_in_order(raw: list[str], grids: list[str], values: list[str]):
    """The swept dims in command-line order (--grid and --values interleaved as given)."""
    from .sweep import spec

    order: list[tuple[str, str]] = []
    tokens = iter(raw)
    for token in tokens:
        for flag in ("--grid", "--values"):
            if token == flag:
                order.append((flag, next(tokens, "")))
            elif token.startswith(flag + "="):
                order.append((flag, token[len(flag) + 1:]))
    expected = [("--grid", g) for g in grids] + [("--values", v) for v in values]
    if sorted(order) != sorted(expected):  # not recoverable from the raw tokens: grids first
        order = expected
    return [spec.grid_dim(item) if flag == "--grid" else spec.values_dim(item) for flag, item in order]


@contextmanager
def _points_progress(quiet: bool) -> Iterator[Callable[[int, int, int], None] | None]:
    """A Rich progress bar over sweep points (done, failed, rate, time left), on a terminal only."""
    if quiet or not sys.stderr.isatty():
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    columns = (
        TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[failed]} failed"),
        TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TimeRemainingColumn(),
    )
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("points", total=None, failed=0, rate="")
        started: list[float] = []

        def update(done: int, failed: int, total: int) -> None:
            import time

            now = time.monotonic()
            if not started:
                started.extend((now, done))
            rate = (done - started[1]) / (now - started[0]) if now > started[0] else 0.0
            bar.update(task, completed=done, total=total, failed=failed, rate=f"{rate:.3g} points/s" if rate else "")

        yield update


@app.command(cls=_ArgsInOrder)
def sweep(
    ctx: typer.Context,
    config: ConfigArg,
    grid: Annotated[Optional[list[str]], typer.Option("--grid", metavar="KEY=START:STOP:NUM",
                    help="Sweep KEY over NUM values from START to STOP (log:START:STOP:NUM: geometric).")] = None,
    values: Annotated[Optional[list[str]], typer.Option("--values", metavar="KEY=V1,V2,...",
                      help="Sweep KEY over the values given (each parsed as by --set).")] = None,
    command: Annotated[Optional[str], typer.Option("--command", help="The run of each point: simulate, modes, surface, stability (default: sweep.command of the config, else simulate).")] = None,
    executor: Annotated[str, typer.Option("--executor", help="local (process pool) or dask (dask.distributed).")] = "local",
    workers: Annotated[Optional[int], typer.Option("--workers", help="Worker processes (default: the cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Address (or scheduler file) of a running Dask scheduler.")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Finish only the points an interrupted sweep left.")] = False,
    reduce: Annotated[Optional[bool], typer.Option("--reduce/--no-reduce", help="Keep only final values and max |value| over time per point.")] = None,
    max_output: Annotated[Optional[str], typer.Option("--max-output", metavar="SIZE", help="Refuse a sweep whose output would exceed SIZE (default 4GiB).")] = None,
    output: Annotated[Optional[str], typer.Option("-o", "--output", help="Output HDF5 file (default: CONFIG.sweep.h5).")] = None,
    set_: SetOpt = None,
    quiet: QuietOpt = False,
    json_output: JsonOpt = False,
) -> None:
    """Run a command over the product grid of overrides; writes one file with the swept dims first."""
    from .sweep.runner import SweepRequest, run_sweep
    from .sweep.worker import keep_large_blocks

    keep_large_blocks()  # this process receives, journals and writes a point's megabytes many times
    with _reported(json_output, quiet):
        dims = _dims_in_order(ctx.meta.get("fpend_raw_args", []), grid or [], values or [])
        request = SweepRequest(Path(config), dims, command, executor, workers, scheduler, resume, output,
                               tuple(set_ or ()), reduce, max_output)
        with _points_progress(quiet or json_output) as progress:
            summary = run_sweep(request, progress)
        for text in summary.warnings:  # shown even under --quiet and --json, as for a single run
            print(f"fpend: warning: {text}", file=sys.stderr)
        if summary.warnings_dropped:
            print(f"fpend: warning: {summary.warnings_dropped} more warnings ({summary.warned_points} points with"
                  f" warnings in all); each point's are in /sweep/warnings of {summary.output}", file=sys.stderr)
        if json_output:
            print(_json_text(summary.as_dict()))
        else:
            info = summary.as_dict()
            failed = ", ".join(f"{v} with status {k}" for k, v in info["failures_by_status"].items()) or "none failed"
            resumed = f" ({summary.already_done} done before)" if summary.already_done else ""
            _say(f"sweep: {summary.points} points of {summary.command} over {' x '.join(summary.dims)}{resumed};"
                 f" ran {summary.ran} in {summary.wall_seconds:.3g} s ({info['points_per_second']:.3g} points/s,"
                 f" {summary.executor} x {summary.workers}); {failed}; wrote {summary.output}", quiet)


@app.command()
def stability(config: ConfigArg, output: OutputOpt = None, set_: SetOpt = None, quiet: QuietOpt = False,
              json_output: JsonOpt = False) -> None:
    """Floquet multipliers (periodic temperature) or ensemble growth rates (random); writes group /stability."""
    from . import api

    with _reported(json_output, quiet):
        run = api.load(config, set_ or ())
        summary = api.stability(run, output)
        _finish(summary, json_output, quiet, f"stability: {summary.note}; wrote {summary.output}")


@app.command()
def chart(config: ConfigArg, output: OutputOpt = None, set_: SetOpt = None, quiet: QuietOpt = False,
          json_output: JsonOpt = False) -> None:
    """Stability chart or resonance curves over [chart]; writes /stability_chart or /resonance."""
    from . import api

    with _reported(json_output, quiet):
        run = api.load(config, set_ or ())
        summary = api.chart(run, output)
        _finish(summary, json_output, quiet, f"chart ({summary.backend}): {summary.note}, solve "
                f"{summary.solve_seconds:.3g} s; wrote {summary.output}")


@app.command()
def plot(
    file: Annotated[Path, typer.Argument(help="An fpend HDF5 output file.", show_default=False)],
    output: Annotated[Optional[str], typer.Option("-o", "--output", help="Figure file: .png, .pdf or .svg (default: FILE.png).")] = None,
    time: Annotated[Optional[str], typer.Option("--time", help="Time window START:STOP in s (either end may be empty).", metavar="START:STOP")] = None,
    pendula: Annotated[Optional[str], typer.Option("--pendula", help="Pendula to draw: 1,3,5 or ranges 1-4,7 (default: all).")] = None,
    log_time: Annotated[bool, typer.Option("--log-time", help="Logarithmic time axis (creep tails).")] = False,
    log_amplitude: Annotated[bool, typer.Option("--log-amplitude", help="Draw |value| on a logarithmic axis.")] = False,
    panels: Annotated[Optional[str], typer.Option("--panels", help="Trajectory panels, comma separated: angle,velocity,phase,energy,heatmap,spectrum (default by the number of pendula).")] = None,
    modes_file: Annotated[Optional[Path], typer.Option("--modes", help="File with /modes for the spectrum marks (default: FILE_modes.h5 when present).")] = None,
    dpi: Annotated[int, typer.Option("--dpi", help="Resolution of PNG figures.")] = 200,
    style: Annotated[Optional[str], typer.Option("--style", help="A matplotlib style name or file, applied under fpend's font sizes.")] = None,
    quiet: QuietOpt = False,
    json_output: JsonOpt = False,
) -> None:
    """Draw what an output file holds (time histories, phase portraits, spectra, energy, modes, surfaces)."""
    from .plotting import PlotOptions, parse_panels, parse_pendula, parse_time_window, plot_file

    with _reported(json_output, quiet):
        options = PlotOptions(
            time=parse_time_window(time), pendula=parse_pendula(pendula), log_time=log_time,
            log_amplitude=log_amplitude, panels=parse_panels(panels), dpi=dpi, style=style,
            modes_file=str(modes_file) if modes_file is not None else None,
        )
        target = output if output is not None else str(file.with_suffix(".png"))
        written = plot_file(file, target, options)
        if json_output:
            _print_stdout(_json_text({"command": "plot", "input": str(file), "output": str(written)}))
        else:
            _say(f"plot: wrote {written}", quiet)


@app.command()
def animate(
    file: Annotated[Path, typer.Argument(help="An fpend HDF5 output file with /trajectory.", show_default=False)],
    output: Annotated[Optional[str], typer.Option("-o", "--output", help="Animation: .gif (Pillow) or .mp4 (ffmpeg) (default: FILE.gif).")] = None,
    fps: Annotated[float, typer.Option("--fps", help="Frames per second of the animation.")] = 25.0,
    duration: Annotated[Optional[float], typer.Option("--duration", help="Length of the animation in s (default: the simulated span, at most 10 s).")] = None,
    time: Annotated[Optional[str], typer.Option("--time", help="Simulated window START:STOP in s.", metavar="START:STOP")] = None,
    trace: Annotated[float, typer.Option("--trace", help="Draw each bob's path over the last SECONDS of simulated time (0: none).", metavar="SECONDS")] = 0.0,
    dpi: Annotated[int, typer.Option("--dpi", help="Pixels per inch of the frames (6 in wide).")] = 100,
    quiet: QuietOpt = False,
    json_output: JsonOpt = False,
) -> None:
    """Animate the chain seen from the front: pivots, rods, bobs, elements, time stamp."""
    from .animate import AnimateOptions, animate_file
    from .plotting import parse_time_window

    with _reported(json_output, quiet):
        if trace < 0:
            raise UsageError(f"--trace: {trace:g} s must be 0 or positive")
        if not 10 <= dpi <= 600:
            raise UsageError(f"--dpi: {dpi} is outside 10..600")
        options = AnimateOptions(fps=fps, duration=duration, time=parse_time_window(time), trace=trace, dpi=dpi)
        result = animate_file(file, output if output is not None else file.with_suffix(".gif"), options)
        for text in result.notes:
            _say(f"fpend: note: {text}", quiet or json_output)
        if json_output:
            _print_stdout(_json_text({"command": "animate", "input": str(file), "output": str(result.output),
                              "frames": result.frames, "width": result.size[0], "height": result.size[1],
                              "writer": result.writer}))
        else:
            _say(f"animate: {result.frames} frames of {result.size[0]}x{result.size[1]} px at {fps:g} fps"
                 f" ({result.seconds_per_second:.3g} simulated s per s) through {result.writer}; wrote {result.output}",
                 quiet)


@app.command()
def export(
    file: Annotated[Path, typer.Argument(help="An fpend HDF5 output file.", show_default=False)],
    format_: Annotated[str, typer.Option("--format", help="csv (one wide table per group) or netcdf (a NetCDF-4 copy).")] = "csv",
    output: Annotated[Optional[str], typer.Option("-o", "--output", help="Output file (csv: only with one group; default FILE_GROUP.csv / FILE.nc).")] = None,
    group: Annotated[Optional[list[str]], typer.Option("--group", help="Group to write as CSV (repeatable; default: every group).")] = None,
    precision: Annotated[int, typer.Option("--precision", help="Significant digits of CSV numbers (17: exact float64).")] = 17,
    quiet: QuietOpt = False,
    json_output: JsonOpt = False,
) -> None:
    """Export groups as CSV tables (header: names and units) or the file as NetCDF-4."""
    from .export import FORMATS, export_csv, export_netcdf

    with _reported(json_output, quiet):
        fmt = format_.lower()
        if fmt not in FORMATS:
            raise UsageError(f"--format: {format_!r} is not one of {', '.join(FORMATS)}")
        if fmt == "csv":
            written = export_csv(file, output, list(group) if group else None, precision)
        else:
            if group:
                raise UsageError("--group: a NetCDF copy holds every group; --group is for csv")
            written = [export_netcdf(file, output)]
        if json_output:
            _print_stdout(_json_text({"command": "export", "input": str(file), "format": fmt,
                              "outputs": [str(p) for p in written]}))
        else:
            _say(f"export: wrote {', '.join(str(p) for p in written)}", quiet)


@app.command()
def validate(configs: ConfigsArg, set_: SetOpt = None, quiet: QuietOpt = False, json_output: JsonOpt = False) -> None:
    """Check a config and print the derived model."""
    from . import api
    from .describe import describe

    def one(config: Path) -> None:
        with _reported(json_output, quiet):
            run = api.load(config, set_ or ())
            lines = describe(run.config, run.model)
            if json_output:
                _print_stdout(_json_text({"command": "validate", "config": str(config), "valid": 1, "description": lines}))
            else:
                _print_stdout(f"{config}: valid\n" + "\n".join(lines))

    _for_each(configs, None, json_output, one)


def main() -> None:
    # pydantic plugins observe validation (tracing tools); finding them reads the entry points of
    # every installed package (importlib.metadata, ~25 ms of start-up) and the command line only
    # validates its own config: none are loaded unless PYDANTIC_DISABLE_PLUGINS is set otherwise
    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
    collector.pause_for_startup()  # until the command's work starts (_reported): fpend/collector.py
    try:
        _app_for(sys.argv[1:])(prog_name="fpend")
    finally:
        collector.freeze_for_exit()
        if _signal_exit is not None:  # Ctrl-C, SIGTERM, SIGHUP: the error line is out, nothing else
            _exit_at_once(_signal_exit)


def _app_for(args: list[str]) -> typer.Typer:
    """The app as typer builds it for these arguments: with only the command they name.

    typer turns every registered command into a click command (signatures, annotations, help)
    before it parses anything, about 5 ms a command; a run names one command, so the group built
    holds that one (its parsing, help and errors are those of the full app). Without a known
    command first (``--help``, ``--version``, a typo, shell completion) the full app runs.
    """
    if not args or "_FPEND_COMPLETE" in os.environ:
        return app
    picked = [info for info in app.registered_commands if _command_name(info) == args[0]]
    if len(picked) != 1:
        return app
    narrow = copy.copy(app)
    narrow.registered_commands = picked
    return narrow


def _command_name(info) -> str | None:
    """The name typer gives a registered command (its own, else the function's, dashed)."""
    if info.name:
        return info.name
    callback = info.callback
    return callback.__name__.lower().replace("_", "-") if callback is not None else None


if __name__ == "__main__":
    main()
