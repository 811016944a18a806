"""One figure per file: a stack of panels for what the file holds, saved atomically."""

from __future__ import annotations

import os
import textwrap
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

import numpy as np

from fpend.errors import UsageError
from fpend.outputs import atomic_write, check_target
from fpend.hdf5 import FileContents, read_file
from fpend.plotting.common import (
    MAX_TIME_SAMPLES,
    RC,
    SUFFIXES,
    WIDTH,
    _Panel,
    _title,
    ordinal,
)
from fpend.plotting.groups import group_panels, modes_panels
from fpend.plotting.options import PlotOptions, check_pendula
from fpend.plotting.system import mechanical_energy, model_of
from fpend.plotting.trajectory import MAX_ENERGY_ROWS, TrajectoryView, default_panels, trajectory_panels
from fpend.result import Modes

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["figure_for", "plot_file", "read_for_plot"]


def read_for_plot(path_in: str | os.PathLike[str], options: PlotOptions | None = None) -> FileContents:
    """The file's contents as drawn: the time window only, at most MAX_TIME_SAMPLES rows."""
    options = options or PlotOptions()
    return read_file(path_in, max_time_samples=MAX_TIME_SAMPLES, time_window=options.time)


def _companion_modes(contents: FileContents, options: PlotOptions) -> tuple[Modes | None, str]:
    """/modes of the file itself, of --modes FILE, or of the sibling NAME_modes.h5."""
    if contents.modes is not None:
        return contents.modes, "/modes of this file"
    candidates = [Path(options.modes_file)] if options.modes_file else []
    sibling = contents.path.with_name(contents.path.stem + "_modes.h5")
    candidates.append(sibling)
    for path in candidates:
        if path.is_file():
            other = read_file(path)
            if other.modes is not None:
                return other.modes, f"/modes of {path.name}"
            if options.modes_file and path == Path(options.modes_file):
                raise UsageError(f"--modes: {path} holds no /modes (write one with `fpend modes`)")
        elif options.modes_file and path == Path(options.modes_file):
            raise UsageError(f"--modes: {path}: no such file")
    return None, f"no /modes in the file or in {sibling.name} (run `fpend modes CONFIG -o {sibling.name}`)"


def _view(contents: FileContents, options: PlotOptions, panels: tuple[str, ...]) -> TrajectoryView:
    traj = contents.trajectory
    assert traj is not None
    t = np.asarray(traj.time, dtype=float)
    phi = np.asarray(traj.angle, dtype=float).reshape(len(t), -1)
    omega = np.asarray(traj.angular_velocity, dtype=float).reshape(len(t), -1)
    notes: list[str] = []
    start, stop = options.time
    if (start is not None or stop is not None) and contents.trajectory_span is not None:
        first, last = contents.trajectory_span
        shown = f"{t[0]:.4g} to {t[-1]:.4g} s" if t.size else "nothing"
        notes.append(f"time window {shown} of the run's {first:.4g} to {last:.4g} s")
    if contents.trajectory_stride > 1:
        notes.append(f"every {ordinal(contents.trajectory_stride)} of {contents.trajectory_rows} stored samples read")
    view = TrajectoryView(t, phi, omega, check_pendula(options.pendula, phi.shape[1]),
                          log_time=options.log_time, log_amplitude=options.log_amplitude, notes=notes)
    if "spectrum" in panels:
        view.modes, view.modes_source = _companion_modes(contents, options)
    try:
        model = model_of(contents)
    except ValueError as err:
        model, reason = None, str(err)
    if model is not None and model.n == phi.shape[1]:
        view.creep_orders = [group.alpha for group in model.creep]
    stored = contents.trajectory.energy if contents.trajectory is not None else None
    if "energy" in panels and stored is not None and len(stored) == t.size:
        # /trajectory/energy ([output] energy = true): the balance the stepper integrated
        step = max(1, -(-t.size // MAX_ENERGY_ROWS))
        view.energy = (stored[::step, 0], stored[::step, 1] + stored[::step, 2])
        view.energy_absorbed = stored[::step, 3]
        view.energy_note = "from /trajectory/energy; W = work absorbed by dampers, hereditary and creep elements"
    elif "energy" in panels:
        if model is None:
            view.energy = reason
        elif model.nodes or model.geometry != "small" or model.motion != "planar":
            view.energy = "this model's energy is written with [output] energy = true"
        else:
            if model.n != phi.shape[1]:
                view.energy = f"the stored config has {model.n} pendula, the trajectory {phi.shape[1]}"
            else:
                step = max(1, -(-t.size // MAX_ENERGY_ROWS))
                view.energy = mechanical_energy(model, phi[::step], omega[::step])
                left_out = [name for name, present in (("hereditary elements", model.hereditary.count),
                                                       ("creep elements", bool(model.creep)),
                                                       ("dampers", model.dampers.count)) if present]
                if left_out:
                    view.energy_note = ("not included: energy held or dissipated by "
                                        + ", ".join(left_out))
    return view


def _panels(contents: FileContents, options: PlotOptions) -> tuple[list[_Panel], list[str]]:
    from fpend.plotting.sweep import is_sweep, sweep_panels

    if is_sweep(contents):  # swept dims first: families of curves and heat maps over them
        return sweep_panels(contents), []
    panels: list[_Panel] = []
    skipped: list[str] = []
    traj = contents.trajectory
    if traj is not None and np.size(traj.time) > 0:
        n = int(np.shape(traj.angle)[1])
        names = options.panels or default_panels(n)
        view = _view(contents, options, names)
        if options.panels is None and isinstance(view.energy, str):
            names = tuple(p for p in names if p != "energy")  # a default panel that cannot be drawn
            skipped.append(f"no energy panel: {view.energy}")
        panels.extend(trajectory_panels(view, names))
        skipped = view.notes + skipped
    elif traj is not None and contents.trajectory_rows:
        raise UsageError(f"--time: no trajectory samples between {options.time[0]} and {options.time[1]} s")
    if contents.modes is not None and np.size(contents.modes.frequency) > 0:
        panels.extend(modes_panels(contents))
    panels.extend(group_panels(contents))
    return panels, skipped


@contextmanager
def _style(options: PlotOptions) -> Iterator[None]:
    import matplotlib as mpl
    import matplotlib.style as mstyle

    with mpl.rc_context():
        if options.style:
            if options.style not in mstyle.available and not Path(options.style).is_file():
                raise UsageError(f"--style: unknown matplotlib style {options.style!r}"
                                 f" (available: {', '.join(sorted(mstyle.available))})")
            mstyle.use(options.style)
        mpl.rcParams.update(RC)
        yield


def figure_for(contents: FileContents, options: PlotOptions | None = None) -> Figure:
    """The figure of what ``contents`` holds (drawn under fpend's fonts and the chosen style)."""
    options = options or PlotOptions()
    with _style(options):
        return _figure(contents, options)


def _figure(contents: FileContents, options: PlotOptions) -> Figure:
    from matplotlib.figure import Figure

    panels, skipped = _panels(contents, options)
    if not panels:
        raise UsageError(f"{contents.path}: holds nothing to plot")
    heights = [p.height for p in panels]
    title = textwrap.fill(_title(contents), 100)
    top = 0.25 + 0.15 * title.count("\n") + 0.12 * len(skipped)
    fig = Figure(figsize=(WIDTH, sum(heights) + top), dpi=options.dpi, layout="constrained")
    subfigs = fig.subfigures(len(panels), 1, height_ratios=heights, squeeze=False).ravel()
    for panel, sf in zip(panels, subfigs, strict=True):
        panel.draw(sf)
    fig.suptitle("\n".join([title, *skipped]), fontsize=9.0)
    return fig


def plot_file(path_in: str | os.PathLike[str], path_out: str | os.PathLike[str],
              options: PlotOptions | None = None) -> Path:
    """Draw what the fpend file ``path_in`` holds and save it to ``path_out`` (.png/.pdf/.svg).

    The target passes the output policy of :mod:`fpend.outputs` (never the input itself); the
    figure is written to a temporary file in the same folder and renamed into place.
    """
    options = options or PlotOptions()
    out = check_target(path_out, [("the input file", path_in)])  # the output policy (fpend/outputs.py)
    suffix = out.suffix.lower()
    if suffix not in SUFFIXES:
        raise UsageError(
            f"{out}: unknown figure suffix {out.suffix or '(none)'!r}; use .png, .pdf or .svg"
        )
    if options.dpi < 10 or options.dpi > 2400:
        raise UsageError(f"--dpi: {options.dpi} is outside 10..2400")
    contents = read_for_plot(path_in, options)
    with _style(options):
        fig = _figure(contents, options)
        with atomic_write(out) as tmp, open(tmp, "wb") as fh:
            fig.savefig(fh, format=suffix[1:], dpi=options.dpi)
    return out


