"""`fpend export`: a group of an fpend file as a wide CSV table, or the whole file as NetCDF-4.

CSV: one row per entry of the group's row dimension (``time`` when the group has it, else the
first dimension of its first variable), one column per 1-D variable on that dimension and one
column per entry of the other dimension of a 2-D variable (``angle[3]`` = pendulum 3,
``T1[alpha=0.25]``). The header line names every column with its units, ``name (units)``; lines
above it start with ``#`` and say where the numbers came from. Values are printed with
``precision`` significant digits (17 by default: float64 values read back exactly).

NetCDF-4: every group as an xarray Dataset (dims, coords and units as in the file) through
h5netcdf; xarray and h5netcdf are optional (``pip install 'fpend[netcdf]'``).
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import fpend
from fpend.errors import UsageError
from fpend.outputs import atomic_write, check_target
from fpend.hdf5 import FileContents, read_file

__all__ = ["Table", "export_csv", "export_netcdf", "group_names", "table_of"]

FORMATS = ("csv", "netcdf")


@dataclass
class Table:
    """A wide table: column names with units and the values (rows x columns)."""

    group: str
    row_dim: str
    columns: list[str]
    units: list[str]
    values: np.ndarray
    skipped: list[str]


def group_names(contents: FileContents) -> list[str]:
    names = []
    if contents.trajectory is not None:
        names.append("trajectory")
    if contents.modes is not None:
        names.append("modes")
    return names + list(contents.groups)


def _group_arrays(contents: FileContents, group: str) -> tuple[dict, dict, dict]:
    """(data, dims, units) of one group, the trajectory and modes included."""
    if group == "trajectory" and contents.trajectory is not None:
        traj = contents.trajectory
        n = np.shape(traj.angle)[1]
        data = {"time": np.asarray(traj.time), "pendulum": np.arange(1, n + 1),
                "angle": np.asarray(traj.angle), "angular_velocity": np.asarray(traj.angular_velocity)}
        dims = {"time": ("time",), "pendulum": ("pendulum",), "angle": ("time", "pendulum"),
                "angular_velocity": ("time", "pendulum")}
        units = {"time": "s", "pendulum": "1", "angle": "rad", "angular_velocity": "rad/s"}
        # general discrete systems (docs/MODEL.md §5) and the energy balance, where stored
        if traj.node_displacement is not None:
            data["node"], dims["node"], units["node"] = np.array(traj.nodes, dtype=str), ("node",), "1"
            data["node_displacement"], dims["node_displacement"] = np.asarray(traj.node_displacement), ("time", "node")
            units["node_displacement"] = "m"
        if traj.spherical is not None:
            for name, unit in (("azimuth", "rad"), ("azimuth_velocity", "rad/s"), ("direction", "1")):
                data[name], units[name] = np.asarray(traj.spherical[name]), unit
                dims[name] = ("time", "pendulum", "axis") if name == "direction" else ("time", "pendulum")
        if traj.energy is not None:
            from .energy import TERMS

            data["term"], dims["term"], units["term"] = np.array(TERMS, dtype=str), ("term",), "1"
            data["energy"], dims["energy"], units["energy"] = np.asarray(traj.energy), ("time", "term"), "J"
        return data, dims, units
    if group == "modes" and contents.modes is not None:
        modes = contents.modes
        n_modes, n = np.shape(modes.shape)
        data = {"mode": np.arange(1, n_modes + 1), "pendulum": np.arange(1, n + 1),
                "frequency": np.asarray(modes.frequency), "shape": np.asarray(modes.shape)}
        dims = {"mode": ("mode",), "pendulum": ("pendulum",), "frequency": ("mode",), "shape": ("mode", "pendulum")}
        units = {"mode": "1", "pendulum": "1", "frequency": "rad/s", "shape": "1"}
        for name, q in modes.extra.items():
            data[name], dims[name], units[name] = np.asarray(q.values), ("mode",), q.units
        return data, dims, units
    if group in contents.groups:
        return contents.groups[group], contents.group_dims[group], contents.group_units[group]
    raise UsageError(f"--group: {contents.path.name} has no group {group!r}"
                     f" (it has: {', '.join(group_names(contents)) or 'none'})")


def _label(value: float | str) -> str:
    if isinstance(value, (str, np.str_)):
        return str(value)
    v = float(value)
    return str(int(v)) if v == int(v) and abs(v) < 1e15 else f"{v:.6g}"


def table_of(contents: FileContents, group: str) -> Table:
    """The wide table of one group (see the module docstring)."""
    data, dims, units = _group_arrays(contents, group)
    variables = [v for v in data if dims[v] != (v,) and np.asarray(data[v]).dtype.kind in "iuf"]
    row_dim = "time" if "time" in data else next((dims[v][0] for v in variables), None)
    if row_dim is None:
        raise UsageError(f"/{group}: no numeric variables to export")
    columns: list[str] = []
    column_units: list[str] = []
    blocks: list[np.ndarray] = []
    skipped: list[str] = []
    if row_dim in data:
        columns.append(row_dim)
        column_units.append(units.get(row_dim, ""))
        blocks.append(np.asarray(data[row_dim], dtype=float)[:, None])
    for var in variables:
        values = np.asarray(data[var], dtype=float)
        var_dims = dims[var]
        if row_dim not in var_dims or values.ndim > 2:
            skipped.append(var)
            continue
        if values.ndim == 1:
            columns.append(var)
            blocks.append(values[:, None])
        else:
            other = var_dims[1] if var_dims[0] == row_dim else var_dims[0]
            if var_dims[0] != row_dim:
                values = values.T
            labels = data.get(other, np.arange(1, values.shape[1] + 1))
            key = "" if other == "pendulum" else f"{other}="
            columns.extend(f"{var}[{key}{_label(x)}]" for x in labels)
            blocks.append(values)
        column_units.extend([units.get(var, "")] * blocks[-1].shape[1])
    return Table(group, row_dim, columns, column_units, np.hstack(blocks), skipped)


def _atomic_write_text(path: Path, text: str) -> None:
    with atomic_write(path) as tmp, open(tmp, "w", newline="") as fh:
        fh.write(text)


def csv_text(contents: FileContents, table: Table, precision: int = 17) -> str:
    out = io.StringIO()
    out.write(f"# fpend {fpend.__version__} export of {contents.path.name} /{table.group}"
              f" (one row per {table.row_dim})\n")
    if contents.attrs.get("backend"):
        out.write(f"# backend: {contents.attrs['backend']}\n")
    if table.skipped:
        out.write(f"# not in this table (not on the {table.row_dim} dimension): {', '.join(table.skipped)}\n")
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([f"{c} ({u})" if u else c for c, u in zip(table.columns, table.units, strict=True)])
    fmt = f"{{:.{precision}g}}"
    for row in table.values:
        writer.writerow([fmt.format(x) for x in row])
    return out.getvalue()


def export_csv(path_in: str | os.PathLike[str], output: str | os.PathLike[str] | None = None,
               groups: list[str] | None = None, precision: int = 17) -> list[Path]:
    """Write one CSV per group (default: every group; ``output`` names the file when one group
    is written, else FILE_GROUP.csv beside the input). Returns the paths written."""
    if not 1 <= precision <= 17:
        raise UsageError(f"--precision: {precision} is outside 1..17 significant digits")
    contents = read_file(path_in)
    chosen = groups or group_names(contents)
    if not chosen:
        raise UsageError(f"{contents.path}: holds no group to export")
    if output is not None and len(chosen) > 1:
        raise UsageError(f"-o names one file but {len(chosen)} groups would be written"
                         f" ({', '.join(chosen)}); pick one with --group")
    tables = [table_of(contents, g) for g in chosen]  # every group checked before anything is written
    written = []
    targets = []
    for table in tables:  # every target checked (fpend/outputs.py) before anything is written
        target = check_target(output if output is not None else contents.path.with_name(
            f"{contents.path.stem}_{table.group.replace('/', '_')}.csv"), [("the input file", path_in)])
        if target.suffix.lower() != ".csv":
            raise UsageError(f"{target}: a CSV export needs the suffix .csv")
        targets.append(target)
    for table, target in zip(tables, targets, strict=True):
        _atomic_write_text(target, csv_text(contents, table, precision))
        written.append(target)
    return written


def export_netcdf(path_in: str | os.PathLike[str], output: str | os.PathLike[str] | None = None) -> Path:
    """Copy every group into a NetCDF-4 file (one netCDF group per fpend group)."""
    try:
        import xarray as xr
        import h5netcdf  # noqa: F401
    except ImportError:
        raise UsageError("--format netcdf needs xarray and h5netcdf: pip install 'fpend[netcdf]'") from None
    contents = read_file(path_in)
    target = check_target(output if output is not None else contents.path.with_suffix(".nc"),
                          [("the input file", path_in)])
    names = group_names(contents)
    if not names:
        raise UsageError(f"{contents.path}: holds no group to export")
    with atomic_write(target, suffix=".nc") as tmp:
        root_attrs = {k: v for k, v in contents.attrs.items() if isinstance(v, (str, int, float))}
        xr.Dataset(attrs=root_attrs).to_netcdf(tmp, mode="w", engine="h5netcdf")
        for group in names:
            data, dims, units = _group_arrays(contents, group)
            coords = {d: (d, np.asarray(data[d]), {"units": units.get(d, "")}) for d in data if dims[d] == (d,)}
            variables = {v: (dims[v], np.asarray(data[v]), {"units": units.get(v, "")})
                         for v in data if dims[v] != (v,)}
            xr.Dataset(variables, coords=coords).to_netcdf(tmp, mode="a", group=group, engine="h5netcdf")
    return target
