"""Reading an fpend output file back (refusing missing, foreign, damaged or inconsistent files),
and the HDF5 input tables of tabulated time functions."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fpend import outputs
from fpend.errors import UsageError
from fpend.result import ModeQuantity, Modes, Trajectory

from .values import MODES, SWEEP, TRAJECTORY, _decode


@dataclass
class FileContents:
    """What an fpend file holds, as plain numpy arrays.

    ``groups`` maps every other group (path without leading '/') to its datasets, coords
    included; ``group_dims`` and ``group_units`` give each such dataset's dims and units.
    """

    path: Path
    attrs: dict[str, Any] = field(default_factory=dict)
    trajectory: Trajectory | None = None
    modes: Modes | None = None
    groups: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    group_dims: dict[str, dict[str, tuple[str, ...]]] = field(default_factory=dict)
    group_units: dict[str, dict[str, str]] = field(default_factory=dict)
    trajectory_rows: int = 0  # rows /trajectory holds in the file
    trajectory_span: tuple[float, float] | None = None  # its first and last time
    trajectory_stride: int = 1  # every k-th row of the (windowed) rows was read



def _dims_of(ds: h5py.Dataset) -> tuple[str, ...]:
    if ds.is_scale:
        return (ds.name.rsplit("/", 1)[-1],)
    names = []
    for i, dim in enumerate(ds.dims):
        if len(dim) > 0:
            names.append(dim[0].name.rsplit("/", 1)[-1])
        else:
            names.append(dim.label or f"dim_{i}")
    return tuple(names)


def _require(group: h5py.Group, name: str, path: Path) -> h5py.Dataset:
    obj = group.get(name)
    if not isinstance(obj, h5py.Dataset):
        raise UsageError(f"{path}: not a valid fpend file: {group.name} lacks dataset {name!r}")
    return obj


def _read_array(ds: h5py.Dataset) -> np.ndarray:
    arr = ds[()]
    if isinstance(arr, np.ndarray) and arr.dtype.kind in "OS":
        arr = np.array(_decode(arr), dtype=str) if arr.size else arr.astype(str)
    return np.asarray(arr)


def _read_trajectory(
    group: h5py.Group,
    path: Path,
    max_time_samples: int | None,
    time_window: tuple[float | None, float | None],
    out: FileContents,
) -> Trajectory:
    time_ds = _require(group, "time", path)
    angle_ds = _require(group, "angle", path)
    velocity_ds = _require(group, "angular_velocity", path)
    _check_numeric(path, time_ds, angle_ds, velocity_ds)
    if len(time_ds.shape) != 1 or len(angle_ds.shape) != 2 or angle_ds.shape != velocity_ds.shape \
            or angle_ds.shape[0] != time_ds.shape[0]:
        raise UsageError(f"{path}: not a valid fpend file: /trajectory has inconsistent shapes (time "
                         f"{time_ds.shape}, angle {angle_ds.shape}, angular_velocity {velocity_ds.shape})")
    nt = time_ds.shape[0]
    out.trajectory_rows = nt
    lo, hi = 0, nt
    if nt:
        times = np.asarray(time_ds[()], dtype=float)
        out.trajectory_span = (float(times[0]), float(times[-1]))
        start, stop = time_window
        if start is not None:
            lo = int(np.searchsorted(times, start, side="left"))
        if stop is not None:
            hi = int(np.searchsorted(times, stop, side="right"))
        hi = max(hi, lo)
    step = 1
    if max_time_samples is not None and hi - lo > max_time_samples > 0:
        step = -(-(hi - lo) // max_time_samples)
    out.trajectory_stride = step
    sel = slice(lo, hi, step)
    arrays = [np.asarray(ds[sel], dtype=float) for ds in (time_ds, angle_ds, velocity_ds)]
    traj = Trajectory(*arrays)
    if isinstance(group.get("node_displacement"), h5py.Dataset) and isinstance(group.get("node"), h5py.Dataset):
        traj.node_displacement = np.asarray(group["node_displacement"][sel], dtype=float)
        traj.nodes = tuple(str(x) for x in _read_array(group["node"]))
    if isinstance(group.get("energy"), h5py.Dataset):
        traj.energy = np.asarray(group["energy"][sel], dtype=float)
    if isinstance(group.get("force"), h5py.Dataset) and isinstance(group.get("elongation"), h5py.Dataset):
        traj.elongation = np.asarray(group["elongation"][sel], dtype=float)
        traj.force = np.asarray(group["force"][sel], dtype=float)
        traj.element_kind = tuple(str(x) for x in _read_array(group["element_kind"]))
        traj.element_link = tuple(str(x) for x in _read_array(group["element_link"]))
        traj.element_table = np.asarray(group["element_table"][()], dtype=np.int64)
    if all(isinstance(group.get(name), h5py.Dataset) for name in ("azimuth", "azimuth_velocity", "direction")):
        traj.spherical = {name: np.asarray(group[name][sel], dtype=float) for name in ("azimuth", "azimuth_velocity", "direction")}
    return traj


def _check_numeric(path: Path, *datasets: h5py.Dataset) -> None:
    for ds in datasets:
        if ds.dtype.kind not in "iuf":
            raise UsageError(f"{path}: not a valid fpend file: {ds.name} holds {ds.dtype} values, not numbers")


def _read_modes(group: h5py.Group, path: Path) -> Modes:
    freq_ds, shape_ds = _require(group, "frequency", path), _require(group, "shape", path)
    _check_numeric(path, freq_ds, shape_ds)
    if len(freq_ds.shape) != 1 or len(shape_ds.shape) != 2 or shape_ds.shape[0] != freq_ds.shape[0]:
        raise UsageError(f"{path}: not a valid fpend file: /modes has inconsistent shapes (frequency "
                         f"{freq_ds.shape}, shape {shape_ds.shape})")
    freq = np.asarray(freq_ds[()], dtype=float)
    shape = np.asarray(shape_ds[()], dtype=float)
    extra: dict[str, ModeQuantity] = {}
    for name, ds in group.items():
        if name in ("mode", "pendulum", "frequency", "shape") or not isinstance(ds, h5py.Dataset):
            continue
        extra[name] = ModeQuantity(
            values=_read_array(ds),
            units=str(_decode(ds.attrs.get("units", ""))),
            description=str(_decode(ds.attrs.get("long_name", ""))),
        )
    return Modes(frequency=freq, shape=shape, extra=extra)


def read_file(
    path: str | os.PathLike[str],
    *,
    max_time_samples: int | None = None,
    time_window: tuple[float | None, float | None] = (None, None),
) -> FileContents:
    """Read an fpend output file; raises UsageError (one line) for a missing, foreign, damaged or
    inconsistent file, and for a temporary file left by an interrupted run.

    ``max_time_samples`` reads at most that many (evenly strided) trajectory rows, for plotting;
    ``time_window`` (start, stop) in seconds, either end None, reads only the rows inside it.
    """
    p = Path(path)
    if not p.exists():
        raise UsageError(f"{p}: no such file")
    if not p.is_file():
        raise UsageError(f"{p}: not a file")
    if outputs.is_temp_name(p.name):
        raise UsageError(f"{p}: a temporary file of an fpend run that did not finish (it holds no "
                         "complete result; delete it)")
    try:
        is_hdf5 = h5py.is_hdf5(p)
    except OSError:
        is_hdf5 = False
    if not is_hdf5:
        raise UsageError(f"{p}: not an HDF5 file")
    try:
        f = h5py.File(p, "r")
    except OSError as err:
        raise UsageError(f"{p}: cannot open as HDF5: {_first_line(err)}") from None
    try:
        with f:
            return _read_open(f, p, max_time_samples, time_window)
    except UsageError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError, UnicodeDecodeError) as err:
        # HDF5 reports a damaged file (a checksum, a bad object header) through these
        raise UsageError(f"{p}: damaged or not a valid fpend file ({type(err).__name__}: "
                         f"{_first_line(err)})") from None


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0][:200] if text else type(err).__name__


def _read_open(f: h5py.File, p: Path, max_time_samples: int | None,
               time_window: tuple[float | None, float | None]) -> FileContents:
    if "fpend_version" not in f.attrs:
        raise UsageError(f"{p}: not an fpend output file (no 'fpend_version' attribute)")
    out = FileContents(path=p, attrs={k: _decode(v) for k, v in f.attrs.items()})
    is_sweep = isinstance(f.get(SWEEP), h5py.Group) and "dims" in f[SWEEP].attrs
    if isinstance(f.get(TRAJECTORY), h5py.Group) and not is_sweep:
        out.trajectory = _read_trajectory(f[TRAJECTORY], p, max_time_samples, time_window, out)
    if isinstance(f.get(MODES), h5py.Group) and not is_sweep:
        out.modes = _read_modes(f[MODES], p)

    def visit(name: str, obj: h5py.HLObject) -> None:
        top = name.split("/", 1)[0]
        if (top in (TRAJECTORY, MODES) and not is_sweep) or not isinstance(obj, h5py.Group):
            return
        datasets = {k: v for k, v in obj.items() if isinstance(v, h5py.Dataset)}
        if not datasets:
            return
        out.groups[name] = {k: _read_array(v) for k, v in datasets.items()}
        out.group_dims[name] = {k: _dims_of(v) for k, v in datasets.items()}
        out.group_units[name] = {
            k: str(_decode(v.attrs.get("units", ""))) for k, v in datasets.items()
        }
        for k, v in datasets.items():
            dims = out.group_dims[name][k]
            if len(dims) != v.ndim:
                raise UsageError(f"{p}: not a valid fpend file: /{name}/{k} has {v.ndim} axes, {len(dims)} dims")
            for axis, dim in enumerate(dims):
                coord = datasets.get(dim)
                if coord is not None and coord.ndim == 1 and coord.shape[0] != v.shape[axis]:
                    raise UsageError(f"{p}: not a valid fpend file: /{name}/{k} axis {axis} has "
                                     f"{v.shape[axis]} entries, coord {dim!r} has {coord.shape[0]}")

    f.visititems(visit)
    return out


def read_time_table(path: str | os.PathLike[str], values_name: str = "temperature") -> tuple[np.ndarray, np.ndarray]:
    """Samples of a tabulated time function from an HDF5 input file: 1-D datasets ``time`` (s)
    and ``values_name`` (``temperature`` in K, ``moment`` in N m) at the root or in one group.
    Raises KeyError naming what is missing."""
    with h5py.File(path, "r") as f:
        groups = [f] + [f[k] for k in f if isinstance(f[k], h5py.Group)]
        for group in groups:
            if "time" in group and values_name in group:
                return (np.asarray(group["time"][()], dtype=float).ravel(),
                        np.asarray(group[values_name][()], dtype=float).ravel())
    raise KeyError(f"no datasets 'time' and '{values_name}' in {os.fspath(path)}")
