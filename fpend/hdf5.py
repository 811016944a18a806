"""The one place the HDF5 output layout is written and read (README.md, "Output layout (HDF5)").

Layout rules kept here: every coordinate dataset is named after its dimension and made an HDF5
dimension scale, every axis of every data variable has a scale attached, every dataset has a
``units`` attribute, attributes hold no booleans (stored as 0/1) and nothing complex is stored.
Files are written to a temporary file in the target folder and renamed into place on success.
"""

from __future__ import annotations

import datetime as _dt
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

import fpend
from fpend import outputs
from fpend.errors import NumericalError, UsageError
from fpend.result import (
    ModeQuantity,
    Modes,
    Streamed,
    SystemTable,
    Trajectory,
    normalize_shapes,
)

__all__ = [
    "FileContents",
    "GroupSnapshot",
    "OutputFile",
    "Snapshot",
    "Streamed",
    "StreamedGroup",
    "SweepFile",
    "TrajectoryWriter",
    "read_file",
    "read_snapshot",
]

TRAJECTORY = "trajectory"
MODES = "modes"
SYSTEM = "system"
SWEEP = "sweep"
_CHUNK_BYTES = 1 << 20  # upper bound on the bytes of one chunk of a 2-D trajectory dataset
_CHUNK_CACHE_BYTES = 1 << 18  # HDF5 chunk cache per dataset (appends fill whole chunks anyway)


# --------------------------------------------------------------------------- value checks


def _attr_value(key: str, value: Any) -> Any:
    """An attribute value HDF5/netCDF readers agree on: bools -> 0/1, complex refused."""
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (str, bytes, int, float, np.integer, np.floating)):
        return value
    if isinstance(value, (complex, np.complexfloating)):
        raise TypeError(f"attribute {key!r}: complex values are not stored (split into _real/_imag)")
    if value is None or isinstance(value, Mapping):
        raise TypeError(f"attribute {key!r}: cannot store a value of type {type(value).__name__}")
    arr = np.asarray(value)
    if arr.dtype.kind == "b":
        return arr.astype(np.int8)
    if arr.dtype.kind == "c":
        raise TypeError(f"attribute {key!r}: complex values are not stored (split into _real/_imag)")
    if arr.dtype.kind in "US":
        return np.array([str(v) for v in arr.ravel()], dtype=h5py.string_dtype()).reshape(arr.shape)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"attribute {key!r}: cannot store an array of dtype {arr.dtype}")
    return arr


def _set_attrs(obj: h5py.HLObject, attrs: Mapping[str, Any]) -> None:
    for key, value in attrs.items():
        obj.attrs[key] = _attr_value(key, value)


def _data_array(name: str, values: Any) -> np.ndarray:
    """A dataset payload: bools -> int8, strings -> HDF5 strings, complex refused."""
    arr = np.asarray(values)
    if arr.dtype.kind == "c":
        raise TypeError(f"dataset {name!r}: complex values are not stored (split into _real/_imag)")
    if arr.dtype.kind == "b":
        return arr.astype(np.int8)
    if arr.dtype.kind in "US":
        return np.array([str(v) for v in arr.ravel()], dtype=h5py.string_dtype()).reshape(arr.shape)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"dataset {name!r}: cannot store an array of dtype {arr.dtype}")
    return arr


# --------------------------------------------------------------------------- writing


class TrajectoryWriter:
    """Appends rows to ``/trajectory`` (datasets resizable and chunked along time)."""

    def __init__(
        self, group: h5py.Group, n_pendula: int, chunk_rows: int = 4096, nodes: Sequence[str] = (),
        spherical: bool = False, energy: bool = False,
    ) -> None:
        if n_pendula < 1:
            raise ValueError(f"n_pendula must be >= 1, got {n_pendula}")
        self.n_pendula = int(n_pendula)
        rows = max(1, int(chunk_rows))
        rows2d = max(1, min(rows, _CHUNK_BYTES // (8 * self.n_pendula)))
        n = self.n_pendula
        self._time = group.create_dataset(
            "time", shape=(0,), maxshape=(None,), chunks=(rows,), dtype="f8"
        )
        self._time.attrs["units"] = "s"
        self._time.attrs["long_name"] = "time"
        self._time.make_scale("time")
        pendulum = group.create_dataset("pendulum", data=np.arange(1, n + 1, dtype=np.int64))
        pendulum.attrs["units"] = "1"
        pendulum.attrs["long_name"] = "pendulum index (1 = first of the chain)"
        pendulum.make_scale("pendulum")
        self._vars: list[h5py.Dataset] = []
        for name, units, long_name in (
            ("angle", "rad", "angle from the vertical"),
            ("angular_velocity", "rad/s", "angular velocity"),
        ):
            ds = group.create_dataset(
                name, shape=(0, n), maxshape=(None, n), chunks=(rows2d, n), dtype="f8"
            )
            ds.attrs["units"] = units
            ds.attrs["long_name"] = long_name
            ds.dims[0].attach_scale(self._time)
            ds.dims[1].attach_scale(pendulum)
            self._vars.append(ds)
        self.n_nodes = len(nodes)
        self._nodes: h5py.Dataset | None = None
        if self.n_nodes:
            # massless nodes (docs/MODEL.md §5): (time, node) with a coordinate of the names
            node = group.create_dataset("node", data=np.array(list(nodes), dtype=h5py.string_dtype()))
            node.attrs["units"] = "1"
            node.attrs["long_name"] = "massless node name"
            node.make_scale("node")
            m = self.n_nodes
            ds = group.create_dataset(
                "node_displacement", shape=(0, m), maxshape=(None, m), chunks=(max(1, min(rows, _CHUNK_BYTES // (8 * m))), m), dtype="f8"
            )
            ds.attrs["units"] = "m"
            ds.attrs["long_name"] = "node displacement along its link (positive as a pendulum attachment moves for a positive angle)"
            ds.dims[0].attach_scale(self._time)
            ds.dims[1].attach_scale(node)
            self._nodes = ds
        self._energy: h5py.Dataset | None = None
        if energy:
            from fpend.energy import TERMS

            term = group.create_dataset("term", data=np.array(TERMS, dtype=h5py.string_dtype()))
            term.attrs["units"] = "1"
            term.attrs["long_name"] = "energy term; absorbed = work absorbed so far by dampers, hereditary and creep elements"
            term.make_scale("term")
            ds = group.create_dataset("energy", shape=(0, len(TERMS)), maxshape=(None, len(TERMS)), chunks=(rows, len(TERMS)), dtype="f8")
            ds.attrs["units"] = "J"
            ds.attrs["long_name"] = "energy balance: kinetic + gravitational + elastic + absorbed = total (the initial energy)"
            ds.dims[0].attach_scale(self._time)
            ds.dims[1].attach_scale(term)
            self._energy = ds
        self._spherical: dict[str, h5py.Dataset] = {}
        if spherical:
            # pendula in space (docs/MODEL.md §5): azimuth psi unwrapped, and the unit directions
            axis = group.create_dataset("axis", data=np.arange(1, 4, dtype=np.int64))
            axis.attrs["units"] = "1"
            axis.attrs["long_name"] = "axis 1..3 = x, y, z (z up)"
            axis.make_scale("axis")
            for name, units, long_name in (
                ("azimuth", "rad", "azimuth psi about the vertical through the pivot (unwrapped)"),
                ("azimuth_velocity", "rad/s", "azimuth rate psi'"),
            ):
                ds = group.create_dataset(name, shape=(0, n), maxshape=(None, n), chunks=(rows2d, n), dtype="f8")
                ds.attrs["units"], ds.attrs["long_name"] = units, long_name
                ds.dims[0].attach_scale(self._time)
                ds.dims[1].attach_scale(pendulum)
                self._spherical[name] = ds
            rows3d = max(1, min(rows, _CHUNK_BYTES // (24 * n)))
            ds = group.create_dataset("direction", shape=(0, n, 3), maxshape=(None, n, 3), chunks=(rows3d, n, 3), dtype="f8")
            ds.attrs["units"], ds.attrs["long_name"] = "1", "unit vector pivot -> bob"
            ds.dims[0].attach_scale(self._time)
            ds.dims[1].attach_scale(pendulum)
            ds.dims[2].attach_scale(axis)
            self._spherical["direction"] = ds

    @property
    def rows(self) -> int:
        """Number of rows written so far."""
        return int(self._time.shape[0])

    def rewind(self) -> None:
        """Drop every row written so far (a run repeated at a smaller step starts over)."""
        self._time.resize((0,))
        for ds in self._vars:
            ds.resize((0, self.n_pendula))
        for ds in [self._nodes, self._energy, *self._spherical.values()]:
            if ds is not None:
                ds.resize((0, *ds.shape[1:]))

    def append(
        self, time: np.ndarray, angle: np.ndarray, angular_velocity: np.ndarray,
        node_displacement: np.ndarray | None = None, spherical: Mapping[str, np.ndarray] | None = None,
        energy: np.ndarray | None = None,
    ) -> None:
        """Append k rows: ``time`` (k,), ``angle`` and ``angular_velocity`` (k, n), and for a writer
        made with nodes ``node_displacement`` (k, nodes)."""
        t = np.asarray(time, dtype=float).reshape(-1)
        k = t.shape[0]
        blocks = []
        for name, values in (("angle", angle), ("angular_velocity", angular_velocity)):
            arr = np.asarray(values)
            if arr.dtype.kind == "c":
                raise TypeError(f"{name}: complex values are not stored")
            arr = arr.astype(float, copy=False)
            if arr.ndim == 1 and self.n_pendula == 1 and arr.shape[0] == k:
                arr = arr[:, None]
            if arr.shape != (k, self.n_pendula):
                raise ValueError(
                    f"{name}: expected shape ({k}, {self.n_pendula}), got {arr.shape}"
                )
            blocks.append(arr)
        if self.n_nodes:
            if node_displacement is None:
                raise ValueError("node_displacement: required (the writer was made with nodes)")
            nodes = np.asarray(node_displacement, dtype=float).reshape(k, self.n_nodes)
        elif node_displacement is not None and np.size(node_displacement):
            raise ValueError("node_displacement: the writer was made without nodes")
        if k == 0:
            return
        _refuse_non_finite("/trajectory", t, blocks)
        start = self.rows
        self._time.resize((start + k,))
        self._time[start:] = t
        for ds, arr in zip(self._vars, blocks):
            ds.resize((start + k, self.n_pendula))
            ds[start:, :] = arr
        if self._nodes is not None:
            self._nodes.resize((start + k, self.n_nodes))
            self._nodes[start:, :] = nodes
        if self._energy is not None:
            if energy is None:
                raise ValueError("energy: required (the writer was made with energy)")
            self._energy.resize((start + k, self._energy.shape[1]))
            self._energy[start:] = np.asarray(energy, dtype=float).reshape(k, -1)
        for name, ds in self._spherical.items():
            if spherical is None or name not in spherical:
                raise ValueError(f"{name}: required (the writer was made for spherical motion)")
            values = np.asarray(spherical[name], dtype=float)
            ds.resize((start + k, *ds.shape[1:]))
            ds[start:] = values.reshape((k, *ds.shape[1:]))


class OutputFile:
    """Context manager for one fpend output file, written atomically.

    ``config_resolved`` (root attribute) and ``system`` (group ``/system``) are the provenance
    of :mod:`fpend.provenance`. ``path`` must pass :func:`fpend.outputs.check_target` (not one of
    ``protected``, not a device, folder or read-only file). Writes into ``.NAME.tmp-PID-XXXX`` in
    the folder of ``path`` (created when missing); a clean exit renames it onto ``path``, any
    exception (KeyboardInterrupt, SIGTERM/SIGHUP included) deletes it, and the folders it created,
    and leaves ``path`` alone; an OSError (a full disk) becomes a one-line WriteError.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        config_text: str,
        config_resolved: str | None = None,
        system: SystemTable | None = None,
        protected: Sequence[tuple[str, str | os.PathLike[str]]] = (),
    ) -> None:
        self.path = Path(path)
        self.config_text = str(config_text)
        self.config_resolved = config_resolved
        self.system = system
        self.protected = tuple(protected)
        self._created: list[Path] = []  # output folders this file created (removed again on failure)
        self.tmp_path: Path | None = None
        self._file: h5py.File | None = None

    # -- context management

    def __enter__(self) -> OutputFile:
        # the output policy (fpend/outputs.py): refuse targets that would cost data, before any work
        outputs.check_target(self.path, self.protected, create_folder=True)
        folder = self.path.parent if str(self.path.parent) else Path(".")
        self._created = self._make_folder(folder)
        outputs.remove_stale_temps(folder)
        try:
            fd, tmp = tempfile.mkstemp(prefix=outputs.temp_prefix(self.path), dir=folder)
        except OSError as err:
            self._remove_created()
            raise UsageError(f"cannot write in {folder}: {err.strerror or err}") from None
        os.close(fd)
        self.tmp_path = Path(tmp)
        try:
            # a small chunk cache: on a full disk the close that must flush it then fits in the
            # space freed by truncating the temporary file (see _discard)
            self._file = h5py.File(tmp, "w", libver=("v108", "latest"), track_order=True,
                                   rdcc_nbytes=_CHUNK_CACHE_BYTES)
            _set_attrs(
                self._file,
                {
                    "fpend_version": fpend.__version__,
                    "config": self.config_text,
                    "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                    **({"config_resolved": self.config_resolved} if self.config_resolved is not None else {}),
                },
            )
            if self.system is not None:
                self.write_system(self.system)
        except OSError as err:
            self._discard()
            raise outputs.as_write_error(self.path, err) from None
        except BaseException:
            self._discard()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool:
        if exc_type is not None:
            if isinstance(exc, outputs.Terminated):
                outputs.acknowledge_termination()  # the cleanup below must not be interrupted again
            self._discard()
            if _write_failure(exc):  # a full disk or an I/O error while writing
                raise outputs.as_write_error(self.path, exc) from None
            return False
        try:
            assert self._file is not None and self.tmp_path is not None
            self._file.flush()  # fails (full disk) while the file can still be closed cleanly
            self._file.close()
            self._file = None
            outputs.apply_default_mode(self.tmp_path)
            os.replace(self.tmp_path, self.path)
            self.tmp_path = None
        except (OSError, RuntimeError) as err:
            self._discard()
            if not _write_failure(err):
                raise
            raise outputs.as_write_error(self.path, err) from None
        except BaseException:
            self._discard()
            raise
        return False

    @staticmethod
    def _make_folder(folder: Path) -> list[Path]:
        """Create a missing output folder (and its missing parents); the ones created, deepest first."""
        missing = []
        for candidate in (folder, *folder.parents):
            if candidate.exists():
                if not candidate.is_dir():
                    raise UsageError(f"cannot create folder {folder}: {candidate} is a file, not a folder")
                break
            missing.append(candidate)
        for candidate in reversed(missing):
            try:
                candidate.mkdir()
            except OSError as err:
                OutputFile._rmdirs([c for c in missing if c.exists()])
                raise UsageError(f"cannot create folder {candidate}: {err.strerror or err}") from None
        return missing

    @staticmethod
    def _rmdirs(folders: list[Path]) -> None:
        for candidate in folders:  # deepest first; only if still empty
            try:
                candidate.rmdir()
            except OSError:
                return

    def _remove_created(self) -> None:
        """A failed run leaves no trace: remove the folders this file created."""
        self._rmdirs(self._created)
        self._created = []

    def _discard(self) -> None:
        """Close and delete the temporary file (never touches ``path``).

        The file is truncated first: after a write failed for want of space, HDF5 must still flush
        its caches to close the file, and a file it cannot close crashes the process at exit.
        """
        if self._file is not None and self.tmp_path is not None:
            try:
                os.truncate(self.tmp_path, 0)
            except OSError:
                pass
        if self._file is not None:
            try:
                self._file.close()
            except Exception:  # noqa: BLE001 - best effort while unwinding (a full disk fails here)
                pass
            self._file = None
        if self.tmp_path is not None:
            try:
                self.tmp_path.unlink(missing_ok=True)
            except OSError:
                pass
            self.tmp_path = None
        self._remove_created()

    @property
    def h5(self) -> h5py.File:
        """The open h5py file (only inside the ``with`` block)."""
        if self._file is None:
            raise RuntimeError("OutputFile is not open; use it as a context manager")
        return self._file

    # -- content

    def set_attrs(self, **attrs: Any) -> None:
        """Set root attributes (``backend``, ``solve_seconds``, ...); bools become 0/1."""
        _set_attrs(self.h5, attrs)

    def trajectory_writer(
        self, n_pendula: int, chunk_rows: int = 4096, nodes: Sequence[str] = (), spherical: bool = False,
        energy: bool = False,
    ) -> TrajectoryWriter:
        """Create ``/trajectory`` and return a writer that appends rows to it (with
        ``node_displacement`` when ``nodes`` names massless nodes)."""
        if TRAJECTORY in self.h5:
            raise ValueError("the file already holds /trajectory")
        group = self.h5.create_group(TRAJECTORY, track_order=True)
        return TrajectoryWriter(group, n_pendula, chunk_rows, nodes, spherical, energy)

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
        self.write_group(SYSTEM, coords, data_vars,
                         {"pendula": n, "gravity_model": table.gravity_model, "ends": table.ends})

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

    def write_ensemble(self, time: np.ndarray, mean: np.ndarray, mean_square: np.ndarray,
                       mean_square_stderr: np.ndarray, paths: int, seed: int, **attrs: Any) -> None:
        """Group ``/ensemble`` (README.md "Ensembles"): dims (time, pendulum)."""
        n = np.shape(mean)[1]
        self.write_group(
            "ensemble",
            {"time": (np.asarray(time, dtype=float), "s"), "pendulum": (np.arange(1, n + 1), "1")},
            {
                "angle_mean": (("time", "pendulum"), mean, "rad", {"long_name": "mean angle over the paths"}),
                "angle_mean_square": (("time", "pendulum"), mean_square, "rad^2", {"long_name": "mean of angle^2 over the paths"}),
                "angle_mean_square_stderr": (("time", "pendulum"), mean_square_stderr, "rad^2",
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
        group = self.h5.create_group(name, track_order=True)
        scales: dict[str, h5py.Dataset] = {}
        streamed: dict[str, h5py.Dataset] = {}
        for cname, spec in coords.items():
            values, units, extra = _unpack(cname, spec, 2)
            if isinstance(values, Streamed):
                ds = group.create_dataset(cname, shape=(values.length,), dtype="f8",
                                          chunks=(max(1, min(values.length, STREAM_ROWS)),))
                _set_attrs(ds, {"units": str(units), **extra})
                ds.make_scale(cname)
                scales[cname] = streamed[cname] = ds
                continue
            arr = _data_array(cname, values)
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise NumericalError(f"/{name}/{cname}: coordinate values are not finite; nothing was written")
            if arr.ndim != 1:
                raise ValueError(f"coord {name}/{cname}: must be 1-D, got shape {arr.shape}")
            ds = group.create_dataset(cname, data=arr)
            _set_attrs(ds, {"units": str(units), **extra})
            ds.make_scale(cname)
            scales[cname] = ds
        for vname, spec in data_vars.items():
            if vname in scales:
                raise ValueError(f"{name}/{vname}: name used by a coord")
            dims, values, units, extra = _unpack(vname, spec, 3)
            dims = (dims,) if isinstance(dims, str) else tuple(dims)
            if values is None:  # filled later, through StreamedGroup.write
                if not dims or dims[-1] not in streamed or any(d not in scales for d in dims):
                    raise ValueError(f"{name}/{vname}: a streamed variable needs coords, the last one streamed")
                shape = tuple(scales[d].shape[0] for d in dims)
                ds = group.create_dataset(vname, shape=shape, dtype="f8",
                                          chunks=(*(1 for _ in shape[:-1]), max(1, min(shape[-1], STREAM_ROWS))))
                _set_attrs(ds, {"units": str(units), **extra})
                for axis, dim in enumerate(dims):
                    ds.dims[axis].attach_scale(scales[dim])
                streamed[vname] = ds
                continue
            arr = _data_array(vname, values)
            if arr.ndim != len(dims):
                raise ValueError(f"{name}/{vname}: {arr.ndim}-D values for dims {dims}")
            for axis, dim in enumerate(dims):
                if dim not in scales:
                    raise ValueError(f"{name}/{vname}: dim {dim!r} has no coord")
                if arr.shape[axis] != scales[dim].shape[0]:
                    raise ValueError(
                        f"{name}/{vname}: axis {axis} has {arr.shape[axis]} entries, "
                        f"coord {dim!r} has {scales[dim].shape[0]}"
                    )
            if "time" in dims and arr.dtype.kind == "f":  # a time history: finite or exit 3
                axis = dims.index("time")
                _refuse_non_finite(f"/{name}/{vname}", scales["time"][()], [np.moveaxis(arr, axis, 0)])
            ds = group.create_dataset(vname, data=arr)
            _set_attrs(ds, {"units": str(units), **extra})
            for axis, dim in enumerate(dims):
                ds.dims[axis].attach_scale(scales[dim])
        if attrs:
            _set_attrs(group, attrs)
        return StreamedGroup(name, streamed)


STREAM_ROWS = 8192  # entries along the streamed axis per HDF5 chunk (64 KiB: fits the chunk cache)


class StreamedGroup:
    """The streamed datasets of a group made by :meth:`OutputFile.write_group`: each piece is
    written in place, so no array of the whole axis is ever held (README.md, "Limits")."""

    def __init__(self, name: str, datasets: Mapping[str, h5py.Dataset]) -> None:
        self.name = name
        self._datasets = dict(datasets)

    def write(self, name: str, start: int, values: np.ndarray, at: tuple[int, ...] = (),
              time: str = "time") -> None:
        """Entries ``start:start + k`` of the streamed axis of ``name`` (``at`` fixes the leading
        axes; without it ``values`` spans them all). A time history must be finite (else
        NumericalError, exit 3, naming the time from the coord ``time``, written first)."""
        arr = np.asarray(values, dtype=float)
        ds = self._datasets[name]
        k = arr.shape[-1] if arr.ndim else 1
        if ds.ndim > 1 and not np.all(np.isfinite(arr)):
            times = self._datasets[time][start:start + k]
            _refuse_non_finite(f"/{self.name}/{name}", times, [np.moveaxis(arr.reshape(-1, k), -1, 0)])
        elif ds.ndim == 1 and not np.all(np.isfinite(arr)):
            raise NumericalError(f"/{self.name}/{name}: coordinate values are not finite; nothing was written")
        ds[(*at, slice(start, start + k)) if at else (Ellipsis, slice(start, start + k))] = arr


def _refuse_non_finite(where: str, time: np.ndarray, blocks: list[np.ndarray]) -> None:
    """No NaN or inf is ever written as a result (README.md, "Exit status"): NumericalError, exit 3,
    naming the first time at which a value is not finite."""
    if not np.all(np.isfinite(time)):
        raise NumericalError(f"{where}: the output times are not finite (check solve.t_end, solve.output_dt)")
    for arr in blocks:  # arrays with time on axis 0
        if arr.size and not np.all(np.isfinite(arr)):
            row = int(np.argmax(~np.all(np.isfinite(arr.reshape(arr.shape[0], -1)), axis=1)))
            raise NumericalError(f"the solution is not finite (NaN or inf) at t = {time[row]:.6g} s; "
                                 "nothing was written")


def _write_failure(exc: BaseException | None) -> bool:
    """An OSError, or the RuntimeError h5py raises when HDF5 cannot flush (a full disk)."""
    if isinstance(exc, OSError):
        return True
    return isinstance(exc, RuntimeError) and "write failed" in str(exc)


def _unpack(name: str, spec: tuple, n: int) -> tuple:
    """Split a coord/data-var spec of ``n`` items plus an optional attrs dict."""
    spec = tuple(spec)
    if len(spec) == n:
        return (*spec, {})
    if len(spec) == n + 1 and isinstance(spec[-1], Mapping):
        return spec
    raise ValueError(f"{name}: expected a tuple of {n} items (plus optional attrs dict)")


# --------------------------------------------------------------------------- reading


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


def _decode(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.generic):
        return _decode(value.item())
    if isinstance(value, np.ndarray) and value.dtype.kind in "OS":
        return [_decode(v) for v in value.tolist()]
    return value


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


# --------------------------------------------------------------------------- sweeps
#
# A sweep file holds every group and dataset of the single-run output with the swept dims first
# (README.md, "Sweeps"). It is written in place, point by point, and must stay readable when
# the process is killed at any instant. HDF5 corrupts a file when it dies while metadata is
# being written, so every dataset is created once, before any point is written, as a contiguous
# dataset allocated (and filled) at creation, and strings are fixed-length: after that, writing a
# point touches raw data only, never metadata. Status is written last, after the point's data, and
# the file is flushed after every batch; a point whose status is still -1 is not done.

_STATUS_UNDONE = -1
_MESSAGE_BYTES = 240
_TEXT_BYTES = 64
_PROVENANCE = ("fpend_version", "config", "created")
_SCALE_ATTRS = ("CLASS", "NAME", "DIMENSION_LIST", "REFERENCE_LIST", "_Netcdf4Dimid", "_Netcdf4Coordinates")
_SWEEP_LIBVER = ("v108", "v108")  # superblock v2: no write-in-progress flag to clear after a crash
# units of root and group attributes that become per-point datasets
_ATTR_UNITS = {
    "solve_seconds": "s", "steps": "1", "estimated_error": "rad", "backend": "1", "period": "s",
    "growth_rate": "1/s", "stable": "1", "top_lyapunov": "1/s", "top_lyapunov_stderr": "1/s",
    "mean_square_growth_rate": "1/s", "mean_square_growth_rate_stderr": "1/s", "a": "s^-2", "b": "s^-2",
    "kinetic_ratio": "1", "mode": "1", "alpha": "1", "paths": "1", "seed": "1",
}


@dataclass
class Variable:
    """One dataset of a snapshot: its dims, values and attributes (``units``, ``long_name``, ...)."""

    dims: tuple[str, ...]
    values: np.ndarray
    attrs: dict[str, Any] = field(default_factory=dict)


@dataclass
class GroupSnapshot:
    """One group: coords (dimension scales), data variables, attributes."""

    coords: dict[str, Variable] = field(default_factory=dict)
    variables: dict[str, Variable] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)


@dataclass
class Snapshot:
    """Every group and dataset of one single-run file as plain arrays (what a sweep point returns)."""

    attrs: dict[str, Any] = field(default_factory=dict)
    groups: dict[str, GroupSnapshot] = field(default_factory=dict)


def _plain_attrs(obj: h5py.HLObject) -> dict[str, Any]:
    return {k: _decode(obj.attrs[k]) for k in obj.attrs.keys() if k not in _SCALE_ATTRS}


def read_snapshot(path: str | os.PathLike[str]) -> Snapshot:
    """Read every group and dataset of a single-run file into a :class:`Snapshot`."""
    snap = Snapshot()
    with h5py.File(path, "r") as f:
        snap.attrs = _plain_attrs(f)

        def visit(name: str, obj: h5py.HLObject) -> None:
            if not isinstance(obj, h5py.Group):
                return
            group = GroupSnapshot(attrs=_plain_attrs(obj))
            for key, ds in obj.items():
                if isinstance(ds, h5py.Dataset):
                    var = Variable(_dims_of(ds), _read_array(ds), _plain_attrs(ds))
                    (group.coords if ds.is_scale else group.variables)[key] = var
            snap.groups[name] = group

        f.visititems(visit)
    return snap


def _text_dtype(length: int) -> np.dtype:
    return h5py.string_dtype("utf-8", length)


def _fixed_text(value: Any, length: int) -> bytes:
    """UTF-8 bytes of ``value`` cut to ``length`` bytes at a character boundary."""
    return str(value).encode("utf-8")[:length].decode("utf-8", "ignore").encode("utf-8")


def _preallocated(group: h5py.Group, name: str, shape: tuple[int, ...], dtype: Any, fill: Any) -> h5py.Dataset:
    """A contiguous dataset whose storage is allocated and filled now, so later writes touch no metadata."""
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
    return group.create_dataset(name, shape=shape, dtype=dtype, fillvalue=fill, dcpl=dcpl)


def _per_point_kind(value: Any) -> tuple[Any, Any] | None:
    """(dtype, fill) of a scalar attribute stored per point, or None when it is not a scalar."""
    if isinstance(value, (bool, np.bool_, int, np.integer)):
        return np.int64, 0
    if isinstance(value, (float, np.floating)):
        return np.float64, np.nan
    if isinstance(value, str):
        return _text_dtype(_TEXT_BYTES), b""
    return None


def _fill_for(dtype: np.dtype) -> tuple[Any, Any]:
    if dtype.kind == "f":
        return np.float64, np.nan
    if dtype.kind in "iub":
        return np.int64, 0
    return _text_dtype(_TEXT_BYTES), b""


class SweepFile:
    """The one output file of a sweep, written in place point by point (see the notes above).

    ``/sweep`` holds the swept coords, ``status`` (-1 until the point is done, then its exit
    status) and ``message``; every other group is the single-run group with the swept dims first.
    Scalar attributes of the single-run root (``backend``, ``solve_seconds``, ...) become datasets
    of ``/sweep``, scalar attributes of a group become datasets of that group (``NAME_attr`` where
    a dataset already has the name).
    """

    def __init__(self, path: Path, h5: h5py.File) -> None:
        self.path = path
        self.h5 = h5
        group = h5[SWEEP]
        self.dims = tuple(_decode(group.attrs["dims"]))
        self.shape = tuple(group["status"].shape)
        self._coords = {name: group[name][()] for name in self.dims}
        self._layout: dict[str, dict[str, tuple[str, str]]] = {}  # group -> dataset -> (source, kind)
        self._own_coords: dict[str, dict[str, np.ndarray]] = {}
        self._read_layout()

    # -- creating and opening

    @classmethod
    def create(cls, path: str | os.PathLike[str], config_text: str, dims: Sequence[tuple[str, np.ndarray, str]],
               attrs: Mapping[str, Any]) -> SweepFile:
        """Create the file with ``/sweep`` (status all -1), built in a temporary file and renamed into place."""
        path = Path(path)
        folder = path.parent if str(path.parent) else Path(".")
        if path.is_dir():
            raise UsageError(f"{path}: is a folder, not an output file name")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=folder)
        except OSError as err:
            raise UsageError(f"cannot write in {folder}: {err.strerror or err}") from None
        os.close(fd)
        try:
            with h5py.File(tmp, "w", libver=_SWEEP_LIBVER, track_order=True) as f:
                _set_attrs(f, {"fpend_version": fpend.__version__, "config": config_text,
                               "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), **attrs})
                group = f.create_group(SWEEP, track_order=True)
                group.attrs["dims"] = np.array([name for name, _, _ in dims], dtype=h5py.string_dtype())
                shape = tuple(len(values) for _, values, _ in dims)
                scales = _swept_coords(group, dims)
                status = _preallocated(group, "status", shape, np.int16, _STATUS_UNDONE)
                _set_attrs(status, {"units": "1", "long_name": "exit status of the point (0, 2, 3; 1 a bug; -1 not done yet)"})
                message = _preallocated(group, "message", shape, _text_dtype(_MESSAGE_BYTES), b"")
                _set_attrs(message, {"units": "1", "long_name": "one-line message of a failed point (empty on success)"})
                for ds in (status, message):
                    _attach(ds, scales, [name for name, _, _ in dims])
            outputs.apply_default_mode(Path(tmp))
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return cls.open(path)

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> SweepFile:
        """Open an existing sweep file to go on writing (raises UsageError if it is not one or unreadable)."""
        p = Path(path)
        try:
            # no lock: others may read the file while the sweep writes it (metadata never changes
            # after the layout, and a point's status is written after its data)
            f = h5py.File(p, "r+", libver=_SWEEP_LIBVER, locking=False)
        except OSError as err:
            raise UsageError(f"{p}: cannot open as HDF5: {err}") from None
        try:
            if not isinstance(f.get(SWEEP), h5py.Group) or "dims" not in f[SWEEP].attrs:
                raise UsageError(f"{p}: not an fpend sweep file (no /sweep group)")
            return cls(p, f)
        except BaseException:
            f.close()
            raise

    def close(self) -> None:
        if self.h5.id.valid:
            self.h5.close()

    def flush(self) -> None:
        self.h5.flush()

    @property
    def root_attrs(self) -> dict[str, Any]:
        return _plain_attrs(self.h5)

    def coordinate(self, name: str) -> np.ndarray:
        return self._coords[name]

    def status(self) -> np.ndarray:
        """Exit status of every point (flat, C order), -1 where not done."""
        return np.asarray(self.h5[SWEEP]["status"][()]).reshape(-1)

    @property
    def has_layout(self) -> bool:
        return "layout_point" in self.h5[SWEEP].attrs

    # -- layout

    def _read_layout(self) -> None:
        for gname, group in self.h5.items():
            if not isinstance(group, h5py.Group):
                continue
            entries = {}
            for key, ds in group.items():
                if key in self.dims or not isinstance(ds, h5py.Dataset):
                    continue
                if ds.is_scale:
                    self._own_coords.setdefault(gname, {})[key] = ds[()]
                elif gname != SWEEP or key not in ("status", "message"):
                    entries[key] = (str(_decode(ds.attrs.get("fpend_source", key))),
                                    str(_decode(ds.attrs.get("fpend_kind", "data"))))
            self._layout[gname] = entries

    @staticmethod
    def layout_bytes(snapshot: Snapshot, points: int) -> int:
        """Bytes the datasets of ``points`` points laid out like ``snapshot`` take."""
        per_point = 0
        for group in snapshot.groups.values():
            for var in group.variables.values():
                per_point += var.values.size * (8 if var.values.dtype.kind in "iufb" else _TEXT_BYTES)
            per_point += 8 * len(group.attrs)
        return per_point * points + points * (2 + _MESSAGE_BYTES + 8 * len(snapshot.attrs))

    def create_layout(self, snapshot: Snapshot, point: int) -> None:
        """Create every dataset of the single-run output of ``snapshot`` with the swept dims first."""
        dims_meta = [(name, self._coords[name], str(_decode(self.h5[SWEEP][name].attrs.get("units", "1"))))
                     for name in self.dims]
        for gname, group in snapshot.groups.items():
            target = self.h5.require_group(gname)
            if gname == SWEEP:
                raise ValueError("a single-run output holds a /sweep group")
            scales = _swept_coords(target, dims_meta)
            for cname, coord in group.coords.items():
                if cname in self.dims:
                    raise UsageError(f"swept key {cname} clashes with the dim {cname!r} of /{gname}")
                ds = target.create_dataset(cname, data=_data_array(cname, coord.values))
                _set_attrs(ds, {k: v for k, v in coord.attrs.items()})
                ds.make_scale(cname)
                scales[cname] = ds
            for vname, var in group.variables.items():
                for dim, size in zip(var.dims, var.values.shape):
                    if dim not in scales:  # an axis without a scale gets an index coordinate
                        ds = target.create_dataset(dim, data=np.arange(size, dtype=np.int64))
                        _set_attrs(ds, {"units": "1"})
                        ds.make_scale(dim)
                        scales[dim] = ds
                dtype, fill = _fill_for(var.values.dtype)
                ds = _preallocated(target, vname, self.shape + var.values.shape, dtype, fill)
                _set_attrs(ds, {**var.attrs, "fpend_kind": "data"})
                _attach(ds, scales, list(self.dims) + list(var.dims))
            for aname, value in group.attrs.items():
                kind = _per_point_kind(value)
                if kind is None:  # arrays: kept as the layout point's attribute
                    target.attrs[aname] = _attr_value(aname, value)
                    continue
                name = aname if aname not in group.variables and aname not in scales else f"{aname}_attr"
                self._per_point_dataset(target, name, aname, kind, scales)
        sweep = self.h5[SWEEP]
        sweep_scales = {name: sweep[name] for name in self.dims}
        for aname, value in snapshot.attrs.items():
            kind = _per_point_kind(value)
            if aname in _PROVENANCE or kind is None or aname in ("status", "message"):
                continue
            self._per_point_dataset(sweep, aname, aname, kind, sweep_scales, source_root=True)
        sweep.attrs["layout_point"] = int(point)
        self.h5.flush()
        self._layout.clear()
        self._own_coords.clear()
        self._read_layout()

    def _per_point_dataset(self, group: h5py.Group, name: str, attr: str, kind: tuple, scales: dict,
                           source_root: bool = False) -> None:
        ds = _preallocated(group, name, self.shape, *kind)
        where = "the root" if source_root else f"/{group.name.strip('/')}"
        _set_attrs(ds, {"units": _ATTR_UNITS.get(attr, "unknown"), "long_name": f"attribute {attr} of {where} of each point's run",
                        "fpend_source": attr, "fpend_kind": "root_attr" if source_root else "attr"})
        _attach(ds, scales, list(self.dims))

    # -- points

    def mismatch(self, snapshot: Snapshot) -> str | None:
        """Why a successful point's output does not fit the layout (None when it fits)."""
        for gname, coords in self._own_coords.items():
            group = snapshot.groups.get(gname)
            if group is None:
                continue
            for cname, values in coords.items():
                mine = group.coords.get(cname)
                if mine is not None and not (mine.values.shape == values.shape and np.array_equal(mine.values, values)):
                    return (f"its /{gname}/{cname} ({mine.values.size} values) differs from the sweep's"
                            f" ({values.size} values, from the first successful point): a key that changes the"
                            " output grid cannot be swept into one file")
            for vname, (source, kind) in self._layout.get(gname, {}).items():
                var = group.variables.get(vname) if kind == "data" else None
                if var is not None and var.values.shape != self.h5[gname][vname].shape[len(self.shape):]:
                    return f"its /{gname}/{vname} has shape {var.values.shape}, unlike the sweep's"
        return None

    def write_point(self, point: int, status: int, message: str, snapshot: Snapshot | None) -> None:
        """Write one point's datasets, then its message and status (call :meth:`flush` after a batch)."""
        index = tuple(int(i) for i in np.unravel_index(point, self.shape))
        if snapshot is not None and status == 0:
            for gname, entries in self._layout.items():
                group = snapshot.groups.get(gname)
                for vname, (source, kind) in entries.items():
                    if kind == "root_attr":
                        value = snapshot.attrs.get(source)
                    elif group is None:
                        continue
                    elif kind == "attr":
                        value = group.attrs.get(source)
                    else:
                        var = group.variables.get(vname)
                        value = None if var is None else var.values
                    if value is None:
                        continue  # not in this point's output: the fill value stays
                    ds = self.h5[gname][vname]
                    if ds.dtype.kind in "SOU" or h5py.check_string_dtype(ds.dtype) is not None:
                        value = _fixed_text(value, _TEXT_BYTES) if np.ndim(value) == 0 else np.array(
                            [_fixed_text(v, _TEXT_BYTES) for v in np.ravel(value)], dtype=ds.dtype).reshape(np.shape(value))
                    ds[index] = value
        sweep = self.h5[SWEEP]
        sweep["message"][index] = _fixed_text(message, _MESSAGE_BYTES)
        sweep["status"][index] = int(status)


def _swept_coords(group: h5py.Group, dims: Sequence[tuple[str, np.ndarray, str]]) -> dict[str, h5py.Dataset]:
    scales = {}
    for name, values, units in dims:
        arr = np.asarray(values)
        data = arr.astype(h5py.string_dtype()) if arr.dtype.kind in "US" else arr
        ds = group.create_dataset(name, data=data)
        _set_attrs(ds, {"units": units, "long_name": f"swept key {name}"})
        ds.make_scale(name)
        scales[name] = ds
    return scales


def _attach(ds: h5py.Dataset, scales: Mapping[str, h5py.Dataset], dims: Sequence[str]) -> None:
    for axis, dim in enumerate(dims):
        ds.dims[axis].attach_scale(scales[dim])
