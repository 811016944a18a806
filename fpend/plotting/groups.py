"""Figures of the other groups: modes (with decay), relaxation roots, (alpha, time) surfaces,
/series, and any other 1-D or 2-D variable."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from fpend.hdf5 import FileContents
from fpend.plotting.common import (
    MAX_IMAGE_COLUMNS,
    MAX_LINES,
    MAX_MODE_PANELS,
    MAX_SURFACE_GRID,
    ROW,
    _label,
    _Panel,
    _representatives,
    _stride,
    blank,
    note,
    ordinal,
    units_text,
)
from fpend.plotting.thermo import THERMO_GROUPS
from fpend.result import Modes

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure, SubFigure

__all__ = ["group_panels", "modes_panels", "plot_creeping_modes", "plot_group_var", "plot_modes",
           "plot_roots", "plot_surface"]

MODE_COLUMNS = 3
SYMBOLS = {"T1": "$T_1$", "T1tilde": "$\\tilde T_1$"}  # the names [H1] gives the creeping modes (docs/MODEL.md §4)
STARTS = {"T1": "ξ(0) = 1, ξ'(0) = 0", "T1tilde": "ξ(0) = 0, ξ'(0) = 1"}


def _extra(modes: Modes, name: str) -> np.ndarray | None:
    q = modes.extra.get(name)
    if q is None or np.size(q.values) != np.size(modes.frequency):
        return None
    values = np.asarray(q.values, dtype=float).ravel()
    return values if np.any(np.isfinite(values)) else None


def _mode_label(modes: Modes, s: int) -> str:
    lines = [f"mode {s + 1}: ω = {float(modes.frequency[s]):#.4g} rad/s"]
    damped, decay, ratio = (_extra(modes, k) for k in ("damped_frequency", "decay_rate", "damping_ratio"))
    if damped is not None:
        lines.append(f"ω$_d$ = {damped[s]:#.4g} rad/s" if np.isfinite(damped[s]) else "overdamped")
    parts = []
    if decay is not None and np.isfinite(decay[s]):
        parts.append(f"σ = {decay[s]:.3g} 1/s")
    if ratio is not None and np.isfinite(ratio[s]):
        parts.append(f"ζ = {ratio[s]:.3g}")
    if parts:
        lines.append(", ".join(parts))
    return "\n".join(lines)


def plot_modes(fig: Figure | SubFigure, modes: Modes) -> None:
    """Mode shapes vs pendulum index (one panel per mode up to 12; a heat map beyond)."""
    shape = np.asarray(modes.shape, dtype=float)
    n_modes, n = shape.shape
    x = np.arange(1, n + 1)
    if n_modes > MAX_MODE_PANELS:
        ax = fig.add_subplot(1, 1, 1)
        m = np.arange(1, n_modes + 1)
        lim = float(np.max(np.abs(shape))) or 1.0
        mesh = ax.pcolormesh(x, m, shape, shading="nearest", cmap="RdBu_r", vmin=-lim, vmax=lim, rasterized=True)
        fig.colorbar(mesh, ax=ax, location="top", label="shape component (unit-norm modes)", shrink=0.6,
                     aspect=40, pad=0.02)
        ax.set_xlabel("pendulum")
        ax.set_ylabel("mode")
        ax.xaxis.get_major_locator().set_params(integer=True)
        ticks = np.array(_representatives(n_modes, 10)) + 1
        ax.set_yticks(ticks)
        right = ax.secondary_yaxis("right")
        right.set_yticks(ticks, [f"{float(modes.frequency[i - 1]):.3g}" for i in ticks])
        right.set_ylabel("ω (rad/s)")
        fig.suptitle(f"mode shapes ({n_modes} modes)", fontsize=8.0)
        return
    ncols = min(n_modes, MODE_COLUMNS)
    nrows = -(-n_modes // ncols)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharey=True)
    for s in range(nrows * ncols):
        ax = axes.flat[s]
        if s >= n_modes:
            ax.set_visible(False)
            continue
        ax.axhline(0.0, color="k", lw=0.6)
        ax.plot(x, shape[s], "-", lw=0.8, color="C0", alpha=0.5)
        if n <= 30:
            ax.plot(x, shape[s], "o", ms=3.5, color="C0")
            ax.vlines(x, 0.0, shape[s], color="C0", lw=1.0)
        ax.set_xlim(0.5, n + 0.5)
        ax.set_title(_mode_label(modes, s))
        if s // ncols == nrows - 1 or s + ncols >= n_modes:
            ax.set_xlabel("pendulum")
        if s % ncols == 0:
            ax.set_ylabel("shape (unit norm)")
        if n <= 12:
            ax.set_xticks(x)
        ax.grid(True, alpha=0.3)
        ax.set_ylim(-1.1, 1.1)
    fig.suptitle("mode shapes", fontsize=8.0)


def plot_roots(fig: Figure | SubFigure, modes: Modes | None, rates: np.ndarray | None) -> None:
    """Roots p of the linearized characteristic equation (docs/MODEL.md §4) as points, never joined:
    oscillating pairs p = -σ ± iω_d (upper half), real relaxation roots p = -rate, and the elastic ω
    (σ = 0) for reference. The abscissa is the decay rate σ = -Re p, on a log axis when the rates
    span more than two decades (then the elastic points, at σ = 0, are left to the mode titles)."""
    ax = fig.add_subplot(1, 1, 1)
    notes: list[str] = []
    sigma_all: list[float] = []
    damped = decay = None
    if modes is not None:
        damped, decay = _extra(modes, "damped_frequency"), _extra(modes, "decay_rate")
        if damped is not None and decay is not None:
            sigma_all += list(decay[np.isfinite(decay)])
    r = np.asarray(rates, dtype=float) if rates is not None and np.size(rates) else np.zeros(0)
    sigma_all += list(r)
    positive = np.array([x for x in sigma_all if x > 0])
    log = positive.size > 1 and np.log10(positive.max() / positive.min()) > 2 and positive.size == len(sigma_all)
    if modes is not None and not log:
        elastic = np.asarray(modes.frequency, dtype=float)
        ax.plot(np.zeros_like(elastic), elastic, "o", mfc="none", color="0.45", ms=5, label="elastic ω (σ = 0)")
    if damped is not None and decay is not None:
        ok = np.isfinite(damped) & np.isfinite(decay)
        ax.plot(decay[ok], damped[ok], "x", color="C3", ms=6, mew=1.3, label="oscillating root, mode number")
        for s in np.flatnonzero(ok):
            ax.annotate(f"{s + 1}", (decay[s], damped[s]), xytext=(4, 3), textcoords="offset points", fontsize=6.5)
        if not ok.all():
            notes.append(f"{int((~ok).sum())} overdamped mode(s) have no oscillating root")
    if r.size:
        ax.plot(r, np.zeros_like(r), "s", color="C0", ms=4, label="real (relaxation) root")
    ax.axhline(0.0, color="k", lw=0.6)
    if log:
        ax.set_xscale("log")
        ax.set_xlim(positive.min() / 2.0, positive.max() * 2.0)
        notes.append("log decay-rate axis (rates span more than two decades); elastic ω in the mode titles")
    else:
        ax.axvline(0.0, color="k", lw=0.6)
    ax.margins(y=0.12)
    ax.set_xlabel("decay rate σ = −Re p (1/s)")
    ax.set_ylabel("Im p (rad/s)")
    ax.grid(True, alpha=0.3)
    ax.set_title("roots p = −σ + iω$_d$ of the linearized chain (principal sheet, upper half plane)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False)
    note(fig, notes)


def plot_surface(
    fig: Figure | SubFigure,
    alpha: np.ndarray,
    time: np.ndarray,
    values: np.ndarray,
    *,
    name: str = "value",
    units: str = "",
    alpha_units: str = "1",
    time_units: str = "s",
) -> None:
    """A (alpha, time) field: a 3-D surface beside a heat map."""
    from matplotlib.ticker import MaxNLocator

    a = np.asarray(alpha, dtype=float)
    t = np.asarray(time, dtype=float)
    z = np.asarray(values, dtype=float)
    zlabel = _label(SYMBOLS.get(name, name), units)
    left, right = fig.subfigures(1, 2, width_ratios=[1.0, 1.15])
    ax3 = left.add_subplot(1, 1, 1, projection="3d")
    sa, st = _stride(len(a), MAX_SURFACE_GRID), _stride(len(t), MAX_SURFACE_GRID)
    tt, aa = np.meshgrid(t[::st], a[::sa])
    ax3.plot_surface(tt, aa, z[::sa, ::st], cmap="viridis", linewidth=0, rasterized=True)
    ax3.set_xlabel(_label("time t", time_units), labelpad=-4)
    ax3.set_ylabel(_label("α", alpha_units), labelpad=-4)
    ax3.set_zlabel(zlabel, labelpad=-2)
    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax3.tick_params(pad=-2, labelsize=6.5)
    ax3.set_box_aspect(None, zoom=0.9)
    ax = right.add_subplot(1, 1, 1)
    step = _stride(len(t), MAX_IMAGE_COLUMNS)
    mesh = ax.pcolormesh(t[::step], a, z[:, ::step], shading="nearest", cmap="viridis",
                         rasterized=True)
    right.colorbar(mesh, ax=ax, label=zlabel, pad=0.01)
    ax.set_xlabel(_label("time t", time_units))
    ax.set_ylabel(_label("α", alpha_units))
    notes = []
    if sa > 1 or st > 1:
        notes.append(f"surface drawn on every {ordinal(sa)} α and every {ordinal(st)} time of {len(a)} x {len(t)}")
    if step > 1:
        notes.append(f"heat map: every {ordinal(step)} of {len(t)} times")
    note(fig, notes)


def _is_index(values: np.ndarray) -> bool:
    v = np.asarray(values)
    return v.dtype.kind in "iu" or (v.dtype.kind == "f" and v.size < 200 and np.all(v == np.round(v)))


def plot_group_var(
    fig: Figure | SubFigure, contents: FileContents, group: str, var: str
) -> None:
    """Fallback drawer: a 1-D variable as a line over its coord (points over an index coord),
    a 2-D one as a heat map."""
    data = contents.groups[group]
    dims = contents.group_dims[group][var]
    units = contents.group_units[group]
    z = np.asarray(data[var], dtype=float)
    coord = [np.asarray(data[d], dtype=float) if d in data else np.arange(z.shape[i])
             for i, d in enumerate(dims)]
    ax = fig.add_subplot(1, 1, 1)
    ax.set_title(f"/{group}/{var}")
    if not np.any(np.isfinite(z)) or not np.any(z[np.isfinite(z)]):
        blank(ax, f"/{group}/{var}: every value is " + ("0" if np.any(np.isfinite(z)) else "NaN"))
        return
    if z.ndim == 1:
        if _is_index(coord[0]):
            ax.plot(coord[0], z, "o", ms=4)
            if coord[0].size <= 20:
                ax.set_xticks(coord[0])
        else:
            ax.plot(coord[0], z, lw=1.0)
        ax.set_ylabel(_label(var, units.get(var, "")))
        ax.grid(True, alpha=0.3)
    else:
        step = _stride(len(coord[1]), MAX_IMAGE_COLUMNS)
        mesh = ax.pcolormesh(coord[1][::step], coord[0], z[:, ::step], shading="nearest",
                             cmap="viridis", rasterized=True)
        fig.colorbar(mesh, ax=ax, label=_label(var, units.get(var, "")), pad=0.01)
        ax.set_ylabel(_label(dims[0], units.get(dims[0], "")))
        if step > 1:
            note(fig, [f"every {ordinal(step)} of {len(coord[1])} {dims[-1]} values drawn"])
    ax.set_xlabel(_label(dims[-1], units.get(dims[-1], "")))


def plot_creeping_modes(fig: Figure | SubFigure, data: dict[str, np.ndarray],
                        units: dict[str, str] | None = None) -> None:
    """`/series`: T1(t) and T1~(t) of each mode (docs/MODEL.md §4), lines labelled with a_s and b_s."""
    units = units or {}
    time = np.asarray(data["time"], dtype=float)
    axes = fig.subplots(1, 2, sharex=True)
    count = np.shape(data["T1"])[0]
    modes = range(min(count, MAX_LINES))
    ab_units = units_text(units.get("a", "s^-2"))
    for name, ax in (("T1", axes[0]), ("T1tilde", axes[1])):
        symbol, start, unit = SYMBOLS[name], STARTS[name], units.get(name, "1" if name == "T1" else "s")
        for s in modes:
            label = (f"mode {s + 1}: a = {data['a'][s]:.3g}, b = {data['b'][s]:.3g}"
                     + (f" ({ab_units})" if ab_units else "") if "a" in data and "b" in data else f"mode {s + 1}")
            ax.plot(time, data[name][s], lw=1.0, label=label)
        ax.set_xlabel(_label("time t", "s"))
        ax.set_ylabel(_label(symbol, unit))
        ax.set_title(f"creeping mode {symbol} ({start})")
        ax.grid(True, alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", frameon=False,
               ncols=min(len(modes), 3))
    if count > MAX_LINES:
        note(fig, [f"{MAX_LINES} of {count} creeping modes drawn"])


# --------------------------------------------------------------------------- dispatch


def modes_panels(contents: FileContents) -> list[_Panel]:
    """Mode shapes, and the root plane when the file has damped frequencies or relaxation roots."""
    modes = contents.modes
    assert modes is not None
    n_modes = np.shape(modes.shape)[0]
    if n_modes > MAX_MODE_PANELS:
        height = 3.2
    else:
        title_lines = 1 + sum(_extra(modes, k) is not None for k in ("damped_frequency", "decay_rate"))
        height = 0.4 + (1.7 + 0.15 * title_lines) * -(-n_modes // min(n_modes, MODE_COLUMNS))
    panels = [_Panel(height, lambda sf: plot_modes(sf, modes))]
    rates = contents.groups.get("relaxation", {}).get("rate")
    if _extra(modes, "damped_frequency") is not None or rates is not None:
        panels.append(_Panel(ROW + 0.3, lambda sf: plot_roots(sf, modes, rates)))
    return panels


def group_panels(contents: FileContents) -> list[_Panel]:
    """Panels of every group other than /trajectory and /modes."""
    panels: list[_Panel] = []
    for group, data in contents.groups.items():
        if group == "system":
            continue  # provenance (masses, element table), not a result to draw
        if group == "series" and {"T1", "T1tilde", "time"} <= set(data):
            panels.append(_Panel(ROW + 0.5, lambda sf, d=data, g=group: plot_creeping_modes(
                sf, d, contents.group_units[g])))
            continue
        if group in THERMO_GROUPS and THERMO_GROUPS[group][0] <= set(data):
            panels.append(_Panel(ROW + 0.8, lambda sf, d=data, draw=THERMO_GROUPS[group][1]: draw(sf, d)))
            continue
        if group == "stability" and not data:
            continue  # random-temperature stability: attributes only
        if group == "relaxation" and "rate" in data:
            if contents.modes is None:  # else drawn in the root plane of the modes
                panels.append(_Panel(ROW + 0.3, lambda sf, r=data["rate"]: plot_roots(sf, None, r)))
            continue
        dims_of = contents.group_dims[group]
        for var, dims in dims_of.items():
            values = data[var]
            if dims == (var,) or values.dtype.kind not in "iuf" or values.size == 0:
                continue  # a coord, strings, or empty
            if dims == ("alpha", "time"):
                def draw(sf: Any, g: str = group, v: str = var) -> None:
                    d, u = contents.groups[g], contents.group_units[g]
                    plot_surface(sf, d.get("alpha", np.arange(d[v].shape[0])),
                                 d.get("time", np.arange(d[v].shape[1])), d[v], name=v,
                                 units=u.get(v, ""), alpha_units=u.get("alpha", "1"),
                                 time_units=u.get("time", "s"))
                    what = f"creeping mode {SYMBOLS[v]}(t, α), {STARTS[v]}" if v in SYMBOLS else v
                    sf.suptitle(f"{what}  (/{g}/{v})", fontsize=8.0)
                panels.append(_Panel(3.2, draw))
            elif len(dims) in (1, 2):
                panels.append(_Panel(ROW if len(dims) == 1 else ROW + 0.4,
                                     lambda sf, g=group, v=var: plot_group_var(sf, contents, g, v)))
    return panels
