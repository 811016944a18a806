"""Figures of sweep files (README.md, "Sweeps"): families of curves over one swept dim, heat
maps over two. Drawn from what :func:`fpend.hdf5.read_file` returns; called by :mod:`fpend.plotting.figure`.

Per dataset (swept dims first, then its own dims):
- one swept dim: a time history becomes a family of curves, one per swept value (the first
  index of any other dim, e.g. pendulum 1); anything else, a curve over the swept values per entry
  of its first own dim (e.g. one line per mode, at most a few);
- two or more swept dims: a heat map over the first two (the others at their first value), of the
  largest |value| over the second half of the time for a time history (past the start, whose
  amplitude is the initial one), else of the first entry of the own dims.
Failed points show as hatched cells / gaps; a panel lists how many failed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fpend.hdf5 import FileContents

MAX_PANELS = 12
MAX_CURVES = 24
MAX_LINES_PER_ENTRY = 6
_SKIP = {("sweep", "status"), ("sweep", "message"), ("sweep", "solve_seconds"), ("sweep", "steps")}


def is_sweep(contents: FileContents) -> bool:
    return "status" in contents.groups.get("sweep", {})


def _axis(ax: Any, values: np.ndarray, name: str, units: str, which: str = "x") -> np.ndarray:
    """Positions on the axis for the swept values (categories for text), log scale for a geometric grid."""
    if values.dtype.kind not in "iuf":
        pos = np.arange(values.size, dtype=float)
        getattr(ax, f"set_{which}ticks")(pos, [str(v) for v in values], fontsize="small")
    else:
        pos = values.astype(float)
        ratios = pos[1:] / pos[:-1] if pos.size > 2 and np.all(pos > 0) else np.array([])
        if ratios.size and np.allclose(ratios, ratios[0], rtol=1e-9) and abs(ratios[0] - 1) > 1e-9:
            getattr(ax, f"set_{which}scale")("log")
    label = f"{name} ({units})" if units and units not in ("1", "unknown") else name
    getattr(ax, f"set_{which}label")(label)
    return pos


def _panels_for(contents: FileContents, group: str, var: str, swept: tuple[str, ...]) -> list:
    from fpend.plotting.common import _Panel

    data, dims, units = contents.groups[group], contents.group_dims[group][var], contents.group_units[group]
    values = data[var]
    k = len(swept)
    own = dims[k:]
    coords = {d: data.get(d, np.arange(values.shape[i])) for i, d in enumerate(dims)}
    title = f"/{group}/{var}"
    ok = contents.groups["sweep"]["status"] == 0

    if k == 1 and len(own) > 1 and "time" not in own:
        return []  # e.g. mode shapes over a swept key: no readable family of curves
    if k == 1:
        def draw(sf: Any) -> None:
            import matplotlib as mpl

            ax = sf.subplots()
            x_name = swept[0]
            if "time" in own:
                t_axis = own.index("time")
                series = np.moveaxis(values, k + t_axis, -1)
                series = series.reshape(series.shape[:1] + (-1, series.shape[-1]))[:, 0, :]
                picks = np.unique(np.linspace(0, series.shape[0] - 1, min(series.shape[0], MAX_CURVES)).round().astype(int))
                colours = mpl.colormaps["viridis"](np.linspace(0, 1, max(len(picks), 2)))
                for colour, i in zip(colours, picks, strict=False):
                    if ok[i]:
                        ax.plot(coords["time"], series[i], color=colour, lw=1.0, label=f"{x_name} = {coords[x_name][i]:.4g}"
                                if coords[x_name].dtype.kind in "iuf" else f"{x_name} = {coords[x_name][i]}")
                ax.set_xlabel(f"time ({units.get('time', 's')})")
                ax.set_ylabel(f"{var} ({units.get(var, '')})")
                ax.legend(fontsize="x-small", ncol=2 + len(picks) // 8)
                first = [d for d in own if d != "time"]
                sf.suptitle(title + (f", {first[0]} {coords[first[0]][0]}" if first else ""), fontsize="medium")
                return
            x = _axis(ax, coords[x_name], x_name, units.get(x_name, ""))
            flat = values.reshape(values.shape[0], -1)
            entries = own[0] if own else None
            for j in range(min(flat.shape[1], MAX_LINES_PER_ENTRY)):
                y = np.where(ok, flat[:, j], np.nan)
                label = f"{entries} {coords[entries][j]}" if entries and values.ndim == 2 else None
                ax.plot(x, y, marker="o", ms=3, lw=1.0, label=label)
            ax.set_ylabel(f"{var} ({units.get(var, '')})")
            if own and values.ndim == 2:
                ax.legend(fontsize="x-small")
            sf.suptitle(title, fontsize="medium")
        return [_Panel(3.6, draw)]

    def draw2(sf: Any) -> None:
        ax = sf.subplots()
        rest = (0,) * (k - 2)
        block = values[(slice(None), slice(None)) + rest]
        good = ok[(slice(None), slice(None)) + rest]
        what = var
        if "time" in own:
            t_axis = 2 + own.index("time")
            series = np.moveaxis(block, t_axis, -1)
            series = series.reshape(series.shape[:2] + (-1, series.shape[-1]))[:, :, 0, :]
            late = series[:, :, series.shape[-1] // 2:]  # the second half: past the start's transient
            block = np.max(np.abs(late.astype(float)), axis=-1) if late.shape[-1] else late[..., 0]
            first = [d for d in own if d != "time"]
            what = f"max |{var}| over t >= t_end/2" + (f", {first[0]} {coords[first[0]][0]}" if first else "")
        else:
            block = block.reshape(block.shape[:2] + (-1,))[:, :, 0] if block.ndim > 2 else block
        z = np.where(good, block.astype(float), np.nan)
        y = _axis(ax, coords[swept[0]], swept[0], units.get(swept[0], ""), "y")
        x = _axis(ax, coords[swept[1]], swept[1], units.get(swept[1], ""), "x")
        mesh = ax.pcolormesh(x, y, np.ma.masked_invalid(z), shading="nearest", cmap="viridis", rasterized=True)
        sf.colorbar(mesh, ax=ax, label=f"{what} ({units.get(var, '')})", pad=0.01)
        fixed = ", ".join(f"{d} = {coords[d][0]}" for d in swept[2:])
        sf.suptitle(title + (f" at {fixed}" if fixed else ""), fontsize="medium")
    return [_Panel(4.2, draw2)]


def sweep_panels(contents: FileContents) -> list:
    """The panels of a sweep file (see the module docstring)."""
    from fpend.plotting.common import _Panel

    swept = contents.group_dims["sweep"]["status"]
    panels = []
    for group, data in contents.groups.items():
        for var, dims in contents.group_dims[group].items():
            if (group, var) in _SKIP or dims[: len(swept)] != swept or var in swept:
                continue
            if data[var].dtype.kind not in "iuf" or data[var].size == 0 or dims == (var,):
                continue
            if group == "trajectory" and var == "angular_velocity":
                continue  # the angle tells the story; the velocity doubles the figure
            panels.extend(_panels_for(contents, group, var, swept))
    status = contents.groups["sweep"]["status"]
    failed = int((status > 0).sum())
    undone = int((status < 0).sum())
    if failed or undone:
        def note(sf: Any) -> None:
            ax = sf.subplots()
            ax.axis("off")
            codes, counts = np.unique(status[status > 0], return_counts=True)
            text = ", ".join(f"{c} with exit status {s}" for s, c in zip(codes, counts, strict=True))
            ax.text(0.01, 0.5, f"{status.size} points: {failed} failed ({text or 'none'}), {undone} not done;"
                    " failed and undone points are left blank", va="center", fontsize="medium")
        panels.insert(0, _Panel(0.8, note))
    return panels[:MAX_PANELS]
