"""The result groups of an output file (``/modes``, ``/system``, ``/stability``, ``/stability_chart``,
``/resonance``, ``/ensemble``) and the generic xarray-style group they are written as."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import h5py
import numpy as np

from fpend.errors import NumericalError
from fpend.result import Modes, Streamed, SystemTable, Trajectory, normalize_shapes

from .streamed import STREAM_ROWS, StreamedGroup
from .trajectory import TrajectoryWriter
from .values import _CHUNK_BYTES, MODES, SYSTEM, TRAJECTORY, _data_array, _refuse_non_finite, _set_attrs, _unpack


class GroupWriters:
    """The group writers of :class:`fpend.hdf5.OutputFile` and :class:`fpend.hdf5.MemoryOutput`
    (a base class of both; ``h5`` is the open file, or the root of the tree in memory)."""

    h5: h5py.File

    def set_attrs(self, **attrs: Any) -> None:
        """Set root attributes (``backend``, ``solve_seconds``, ...); bools become 0/1."""
        _set_attrs(self.h5, attrs)

    def trajectory_writer(
        self, n_pendula: int, chunk_rows: int = 4096, nodes: Sequence[str] = (), spherical: bool = False,
        energy: bool = False, elements: Any = None,
    ) -> TrajectoryWriter:
        """Create ``/trajectory`` and return a writer that appends rows to it (with
        ``node_displacement`` when ``nodes`` names massless nodes)."""
        if TRAJECTORY in self.h5:
            raise ValueError("the file already holds /trajectory")
        group = self.h5.create_group(TRAJECTORY, track_order=True)
        return TrajectoryWriter(group, n_pendula, chunk_rows, nodes, spherical, energy, elements)

    def write_trajectory(self, traj: Trajectory) -> None:
        """Write a whole in-memory trajectory."""
        angle = np.asarray(traj.angle)
        nt = int(np.shape(traj.time)[0])
        n = angle.shape[1] if angle.ndim == 2 else 1
        nodes = tuple(traj.nodes) if traj.node_displacement is not None else ()
        writer = self.trajectory_writer(
            n, chunk_rows=min(4096, max(nt, 1)), nodes=nodes, spherical=traj.spherical is not None, energy=traj.energy is not None
        )
        writer.append(traj.time, traj.angle, traj.angular_velocity, traj.node_displacement, traj.spherical, traj.energy)

    def write_modes(self, modes: Modes) -> None:
        """Write ``/modes``: mode, pendulum, frequency, shape and every extra (dims: mode)."""
        shape = np.asarray(modes.shape)
        if shape.dtype.kind == "c" or np.asarray(modes.frequency).dtype.kind == "c":
            raise TypeError("modes: complex values are not stored (split into _real/_imag)")
        shape = normalize_shapes(shape)
        n_modes, n_pendula = shape.shape
        freq = np.asarray(modes.frequency, dtype=float)
        if freq.shape != (n_modes,):
            raise ValueError(f"modes.frequency: expected shape ({n_modes},), got {freq.shape}")
        data_vars: dict[str, tuple] = {
            "frequency": (("mode",), freq, "rad/s", {"long_name": "undamped eigenfrequency"}),
            "shape": (("mode", "pendulum"), shape, "1", {"long_name": "mode shape (unit norm)"}),
        }
        for name, q in modes.extra.items():
            if name in data_vars or name in ("mode", "pendulum"):
                raise ValueError(f"modes.extra: name {name!r} is reserved")
            values = np.asarray(q.values)
            if values.shape != (n_modes,):
                raise ValueError(
                    f"modes.extra[{name!r}]: expected shape ({n_modes},), got {values.shape}"
                )
            data_vars[name] = (("mode",), values, q.units, {"long_name": q.description or name})
        self.write_group(
            MODES,
            coords={
                "mode": (np.arange(1, n_modes + 1, dtype=np.int64), "1"),
                "pendulum": (np.arange(1, n_pendula + 1, dtype=np.int64), "1"),
            },
            data_vars=data_vars,
        )

    def write_system(self, table: SystemTable) -> None:
        """Write ``/system``: pendula (dim ``pendulum``), the config's elements (dim ``element``,
        0-based as in ``element.K``), their link instances (dims ``link``, ``end``) and Prony
        terms (dim ``term``); NaN or "" where a key does not apply to an element's kind."""
        self.write_group(SYSTEM, *system_group(table))

    def write_stability(self, multipliers: np.ndarray, period: float, growth_rate: float, stable: bool,
                        **attrs: Any) -> None:
        """Group ``/stability`` of `fpend stability` (README.md "Stability"), method "floquet":
        dim ``multiplier``; ``multiplier_real``, ``multiplier_imag``, ``exponent_real`` = ln|rho|/period."""
        rho = np.asarray(multipliers, dtype=complex)
        with np.errstate(divide="ignore"):
            exponent = np.log(np.abs(rho)) / period
        self.write_group(
            "stability",
            {"multiplier": (np.arange(1, rho.size + 1), "1")},
            {
                "multiplier_real": (("multiplier",), rho.real, "1", {"long_name": "Floquet multiplier rho, real part"}),
                "multiplier_imag": (("multiplier",), rho.imag, "1", {"long_name": "Floquet multiplier rho, imaginary part"}),
                "exponent_real": (("multiplier",), exponent, "1/s", {"long_name": "ln|rho| / period"}),
            },
            {"method": "floquet", "period": float(period), "growth_rate": float(growth_rate), "stable": int(stable), **attrs},
        )

    def write_stability_chart(self, frequency: np.ndarray, amplitude: np.ndarray, growth_rate: np.ndarray,
                              max_multiplier: np.ndarray, **attrs: Any) -> None:
        """Group ``/stability_chart`` (`fpend chart`, kind "stability"): dims (amplitude, frequency)."""
        self.write_group(
            "stability_chart",
            {"amplitude": (amplitude, "K"), "frequency": (frequency, "rad/s")},
            {
                "growth_rate": (("amplitude", "frequency"), growth_rate, "1/s",
                                {"long_name": "largest Floquet exponent ln|rho|/period (0: tongue boundary)"}),
                "max_multiplier": (("amplitude", "frequency"), max_multiplier, "1", {"long_name": "largest |rho|"}),
                "stable": (("amplitude", "frequency"), (max_multiplier <= 1.0 + 1e-9).astype(np.int8), "1",
                           {"long_name": "1 when no |rho| exceeds 1 + 1e-9"}),
            },
            attrs,
        )

    def write_resonance(self, frequency: np.ndarray, amplitude: np.ndarray, mode_frequency: np.ndarray,
                        **attrs: Any) -> None:
        """Group ``/resonance`` (`fpend chart`, kind "resonance"): dims (frequency, pendulum), plus
        the elastic eigenfrequencies (mode) that the resonances sit at, near or twice."""
        n = np.shape(amplitude)[1]
        self.write_group(
            "resonance",
            {"frequency": (frequency, "rad/s"), "pendulum": (np.arange(1, n + 1), "1"),
             "mode": (np.arange(1, len(mode_frequency) + 1), "1")},
            {
                "amplitude": (("frequency", "pendulum"), amplitude, "rad",
                              {"long_name": "steady amplitude: max |angle| over the settled part of the run"}),
                "mode_frequency": (("mode",), mode_frequency, "rad/s",
                                   {"long_name": "elastic eigenfrequencies at the mean temperature"}),
            },
            attrs,
        )

    def write_stochastic_stability(self, **attrs: Any) -> None:
        """Group ``/stability`` for random temperatures: attrs only, method "ensemble"
        (``top_lyapunov``, ``mean_square_growth_rate`` and their ``_stderr``, 1/s)."""
        group = self.h5.create_group("stability", track_order=True)
        _set_attrs(group, {"method": "ensemble", **attrs})

    def ensemble_group(self, rows: int, n: int, paths: int, seed: int, **attrs: Any) -> StreamedGroup:
        """Group ``/ensemble`` (README.md "Ensembles"): dims (time, pendulum), ``rows`` output
        times; the time and the statistics are filled row block by row block through the returned
        :class:`StreamedGroup` (``write("time", start, t)``, ``write("angle_mean", start, rows)``)."""
        return self.write_group(
            "ensemble",
            {"time": (Streamed(int(rows)), "s"), "pendulum": (np.arange(1, n + 1), "1")},
            {
                "angle_mean": (("time", "pendulum"), None, "rad", {"long_name": "mean angle over the paths"}),
                "angle_mean_square": (("time", "pendulum"), None, "rad^2", {"long_name": "mean of angle^2 over the paths"}),
                "angle_mean_square_stderr": (("time", "pendulum"), None, "rad^2",
                                             {"long_name": "standard error of angle_mean_square"}),
            },
            {"paths": int(paths), "seed": int(seed), **attrs},
        )

    def write_group(
        self,
        name: str,
        coords: Mapping[str, tuple],
        data_vars: Mapping[str, tuple],
        attrs: Mapping[str, Any] | None = None,
    ) -> StreamedGroup:
        """Write an xarray-style group.

        ``coords``: name -> ``(values, units)`` (1-D, the name is its dimension);
        ``data_vars``: name -> ``(dims, values, units)``; either may carry a 4th item, a dict of
        extra attributes (e.g. ``long_name``). Every dim of a data var must be a coord.
        Complex values are refused: store ``NAME_real`` and ``NAME_imag``.

        Values that come in pieces (README.md, "Limits": output is streamed) are left out: a
        coord given as :class:`Streamed` and a data var whose values are None (its last dim that
        coord) are allocated here and filled through the returned :class:`StreamedGroup`.
        """
        if name in self.h5:
            raise ValueError(f"the file already holds /{name}")
        return self._write_planned(name, plan_group(name, coords, data_vars), attrs)

    def _write_planned(self, name: str, plan: PlannedGroup, attrs: Mapping[str, Any] | None) -> StreamedGroup:
        """Write a group checked by :func:`plan_group` (the rest of :meth:`write_group`)."""
        group = self.h5.create_group(name, track_order=True)
        scales: dict[str, h5py.Dataset] = {}
        streamed: dict[str, h5py.Dataset] = {}
        leading: dict[str, bool] = {}  # streamed variables whose streamed axis is the first
        for entry in plan.coords:
            if entry.array is None:
                ds = group.create_dataset(entry.name, shape=entry.shape, dtype="f8", chunks=entry.chunks)
                streamed[entry.name] = ds
            else:
                ds = group.create_dataset(entry.name, data=entry.array)
            _set_attrs(ds, entry.attrs)
            ds.make_scale(entry.name)
            scales[entry.name] = ds
        for entry in plan.variables:
            if entry.array is None:  # filled later, through StreamedGroup.write
                ds = group.create_dataset(entry.name, shape=entry.shape, dtype="f8", chunks=entry.chunks)
                streamed[entry.name] = ds
                if entry.leading:
                    leading[entry.name] = True
            else:
                ds = group.create_dataset(entry.name, data=entry.array)
            _set_attrs(ds, entry.attrs)
            for axis, dim in enumerate(entry.dims):
                ds.dims[axis].attach_scale(scales[dim])
        if attrs:
            _set_attrs(group, attrs)
        return StreamedGroup(name, streamed, leading)


@dataclass
class PlannedDataset:
    """One dataset of a group :meth:`GroupWriters.write_group` writes, checked: its dims (a
    coord's is itself), values as stored (:func:`.values._data_array`; None: streamed, allocated
    as float64 of ``shape`` in ``chunks``), attributes (``units`` and the extras) and, for a
    streamed variable, whether its streamed axis is the first."""

    name: str
    dims: tuple[str, ...]
    array: np.ndarray | None
    attrs: dict[str, Any]
    shape: tuple[int, ...] = ()
    chunks: tuple[int, ...] | None = None
    leading: bool = False


@dataclass
class PlannedGroup:
    coords: list[PlannedDataset]
    variables: list[PlannedDataset]

    @property
    def streamed(self) -> bool:
        """Some of its values come in pieces (through :class:`StreamedGroup`)."""
        return any(entry.array is None for entry in (*self.coords, *self.variables))


def plan_group(name: str, coords: Mapping[str, tuple], data_vars: Mapping[str, tuple]) -> PlannedGroup:
    """Every check of :meth:`GroupWriters.write_group` (same errors, same order) and the values
    as they are stored, before anything is written."""
    planned = PlannedGroup([], [])
    lengths: dict[str, int] = {}  # coord -> its length
    streamed: set[str] = set()
    coord_values: dict[str, np.ndarray | None] = {}
    for cname, spec in coords.items():
        values, units, extra = _unpack(cname, spec, 2)
        attrs = {"units": str(units), **extra}
        if isinstance(values, Streamed):
            shape = (values.length,)
            planned.coords.append(PlannedDataset(cname, (cname,), None, attrs, shape, (max(1, min(values.length, STREAM_ROWS)),)))
            lengths[cname] = values.length
            streamed.add(cname)
            coord_values[cname] = None
            continue
        arr = _data_array(cname, values)
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise NumericalError(f"/{name}/{cname}: coordinate values are not finite; nothing was written")
        if arr.ndim != 1:
            raise ValueError(f"coord {name}/{cname}: must be 1-D, got shape {arr.shape}")
        planned.coords.append(PlannedDataset(cname, (cname,), arr, attrs))
        lengths[cname] = arr.shape[0]
        coord_values[cname] = arr
    for vname, spec in data_vars.items():
        if vname in lengths:
            raise ValueError(f"{name}/{vname}: name used by a coord")
        dims, values, units, extra = _unpack(vname, spec, 3)
        dims = (dims,) if isinstance(dims, str) else tuple(dims)
        attrs = {"units": str(units), **extra}
        if values is None:  # filled later, through StreamedGroup.write
            if not dims or any(d not in lengths for d in dims) or not (
                    dims[-1] in streamed or (len(dims) > 1 and dims[0] in streamed)):
                raise ValueError(f"{name}/{vname}: a streamed variable needs coords, the last or the first one streamed")
            shape = tuple(lengths[d] for d in dims)
            leading = False
            if dims[-1] in streamed:
                chunks = (*(1 for _ in shape[:-1]), max(1, min(shape[-1], STREAM_ROWS)))
            else:  # streamed along its first axis, e.g. (time, pendulum): whole rows per chunk
                width = max(1, int(np.prod(shape[1:])))
                chunks = (max(1, min(shape[0], STREAM_ROWS, _CHUNK_BYTES // (8 * width))), *shape[1:])
                leading = True
            planned.variables.append(PlannedDataset(vname, dims, None, attrs, shape, chunks, leading))
            continue
        arr = _data_array(vname, values)
        if arr.ndim != len(dims):
            raise ValueError(f"{name}/{vname}: {arr.ndim}-D values for dims {dims}")
        for axis, dim in enumerate(dims):
            if dim not in lengths:
                raise ValueError(f"{name}/{vname}: dim {dim!r} has no coord")
            if arr.shape[axis] != lengths[dim]:
                raise ValueError(
                    f"{name}/{vname}: axis {axis} has {arr.shape[axis]} entries, "
                    f"coord {dim!r} has {lengths[dim]}"
                )
        if "time" in dims and arr.dtype.kind == "f":  # a time history: finite or exit 3
            axis = dims.index("time")
            time = coord_values["time"]
            _refuse_non_finite(f"/{name}/{vname}", np.zeros(lengths["time"]) if time is None else time,
                               [np.moveaxis(arr, axis, 0)])
        planned.variables.append(PlannedDataset(vname, dims, arr, attrs))
    return planned


def system_values(table: SystemTable) -> dict[str, Any]:
    """The values of ``/system``'s data variables by name, in the group's order: the numbers as
    :func:`system_group` gives them, the text ones (``kind``, the element labels) as the lists
    of the table (:mod:`.system_group` checks the two against each other when it keeps a layout)."""
    values: dict[str, Any] = {"mass": table.mass, "length": table.length, "initial_angle": table.initial_angle,
                              "initial_velocity": table.initial_velocity, "gravity": np.float64(table.gravity),
                              "kind": table.element_kind, "arm": table.element_arm}
    for name, (column, _) in table.element_parameters.items():
        values[name] = column
    for name, labels in table.element_labels.items():
        values[name] = labels
    values["link_ends"] = table.link_ends.reshape(-1, 2)
    values["link_element"] = table.link_element
    values["term_element"] = table.term_element
    values["term_stiffness"] = table.term_stiffness
    values["term_relaxation_time"] = table.term_relaxation_time
    return values


def system_group(table: SystemTable) -> tuple[dict[str, tuple], dict[str, tuple], dict[str, Any]]:
    """``(coords, data_vars, attrs)`` of ``/system`` (:meth:`GroupWriters.write_system`), in the
    form of :meth:`GroupWriters.write_group`."""
    n = len(table.mass)
    k = len(table.element_kind)
    coords = {
        "pendulum": (np.arange(1, n + 1, dtype=np.int64), "1", {"long_name": "pendulum index (1 = first of the chain)"}),
        "element": (np.arange(k, dtype=np.int64), "1", {"long_name": "index of the [[element]] table (as in --set element.K)"}),
        "link": (np.arange(1, len(table.link_element) + 1, dtype=np.int64), "1", {"long_name": "link instance"}),
        "end": (np.array([1, 2], dtype=np.int64), "1", {"long_name": "end of a link"}),
        "term": (np.arange(1, len(table.term_element) + 1, dtype=np.int64), "1", {"long_name": "Prony term"}),
    }
    data_vars: dict[str, tuple] = {
        "mass": (("pendulum",), table.mass, "kg", {"long_name": "point mass m_k"}),
        "length": (("pendulum",), table.length, "m", {"long_name": "rod length l_k"}),
        "initial_angle": (("pendulum",), table.initial_angle, "rad", {"long_name": "angle at t = 0"}),
        "initial_velocity": (("pendulum",), table.initial_velocity, "rad/s", {"long_name": "angular velocity at t = 0"}),
        "gravity": ((), np.float64(table.gravity), "m/s^2", {"long_name": "gravitational acceleration g"}),
        "kind": (("element",), np.array(table.element_kind, dtype=str).reshape(k), "1", {"long_name": "element kind"}),
        "arm": (("element",), table.element_arm, "m", {"long_name": "lever arm h on both rods"}),
    }
    for name, (values, units) in table.element_parameters.items():
        data_vars[name] = (("element",), values, units, {"long_name": f"element key {name} (NaN: not of this kind)"})
    for name, values in table.element_labels.items():
        data_vars[name] = (("element",), np.array(values, dtype=str).reshape(k), "1",
                           {"long_name": f"element key {name} (empty: not of this kind)"})
    data_vars["link_ends"] = (("link", "end"), table.link_ends.reshape(-1, 2), "1",
                              {"long_name": "pendula joined by the link (0 = the wall, -k = the k-th massless node)"})
    data_vars["link_element"] = (("link",), table.link_element, "1", {"long_name": "element the link instance belongs to"})
    data_vars["term_element"] = (("term",), table.term_element, "1", {"long_name": "hereditary element of the Prony term"})
    data_vars["term_stiffness"] = (("term",), table.term_stiffness, "N/m", {"long_name": "Prony term stiffness c_k"})
    data_vars["term_relaxation_time"] = (("term",), table.term_relaxation_time, "s",
                                         {"long_name": "Prony term relaxation time n_k"})
    return coords, data_vars, system_attrs(table)


def system_attrs(table: SystemTable) -> dict[str, Any]:
    """The attributes of the group ``/system``."""
    return {"pendula": len(table.mass), "gravity_model": table.gravity_model, "ends": table.ends}
