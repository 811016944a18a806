"""``/trajectory``: rows appended in chunks (datasets resizable and chunked along time)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import h5py
import numpy as np

from .values import _CHUNK_BYTES, _refuse_non_finite


def _element_datasets(group: h5py.Group, table: Any, time: h5py.Dataset, rows: int) -> list[h5py.Dataset]:
    """`[output] elements`: coordinate ``element`` (1..K) with ``element_kind``, ``element_link``,
    ``element_table`` over it, and the resizable ``elongation`` (m) and ``force`` (N) (time, element)."""
    count = int(table.count)
    element = group.create_dataset("element", data=np.arange(1, count + 1, dtype=np.int64))
    element.attrs["units"] = "1"
    element.attrs["long_name"] = "element instance (an [[element]] table placed on one link), in config order"
    element.make_scale("element")
    for name, data, long_name in (
        ("element_kind", np.array(list(table.kind), dtype=h5py.string_dtype()), "element kind"),
        ("element_link", np.array(list(table.link), dtype=h5py.string_dtype()), "link i-j (pendula 1..n, wall 0, node names)"),
        ("element_table", np.asarray(table.table, dtype=np.int64), "index of its [[element]] table (1 = first)"),
    ):
        ds = group.create_dataset(name, data=data)
        ds.attrs["units"], ds.attrs["long_name"] = "1", long_name
        ds.dims[0].attach_scale(element)
    out = []
    width = max(count, 1)
    for name, units, long_name in (
        ("elongation", "m", "elongation x of the element (h (phi_j - phi_i) in small geometry)"),
        ("force", "N", "tension -P of the element (positive pulling its ends together; spring: c (x + cubic x^3))"),
    ):
        ds = group.create_dataset(name, shape=(0, count), maxshape=(None, count),
                                  chunks=(max(1, min(rows, _CHUNK_BYTES // (8 * width))), width), dtype="f8")
        ds.attrs["units"], ds.attrs["long_name"] = units, long_name
        ds.dims[0].attach_scale(time)
        ds.dims[1].attach_scale(element)
        out.append(ds)
    return out


class TrajectoryWriter:
    """Appends rows to ``/trajectory`` (datasets resizable and chunked along time)."""

    def __init__(
        self, group: h5py.Group, n_pendula: int, chunk_rows: int = 4096, nodes: Sequence[str] = (),
        spherical: bool = False, energy: bool = False, elements: Any = None,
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
        self._elements = _element_datasets(group, elements, self._time, rows) if elements is not None else []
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

    def spare_rows(self, start: int, count: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Writable storage of the next ``count`` rows of ``angle`` and of ``angular_velocity``
        (``start``: the rows written so far), where rows written and then appended as they lie
        are stored without a copy (checked all the same: nothing non-finite is stored); None
        when the datasets have no such rows (a file, rows past those held, another start)."""
        if start != self.rows:
            return None
        rows = []
        for ds in self._vars:
            spare = getattr(ds, "spare_rows", None)  # (a dataset in memory, .memory.MemoryDataset)
            view = spare(start, count) if spare is not None else None
            if view is None:
                return None
            rows.append(view)
        return rows[0], rows[1]

    def rewind(self) -> None:
        """Drop every row written so far (a run repeated at a smaller step starts over)."""
        self._time.resize((0,))
        for ds in self._vars:
            ds.resize((0, self.n_pendula))
        for ds in [self._nodes, self._energy, *self._elements, *self._spherical.values()]:
            if ds is not None:
                ds.resize((0, *ds.shape[1:]))

    def append(
        self, time: np.ndarray, angle: np.ndarray, angular_velocity: np.ndarray,
        node_displacement: np.ndarray | None = None, spherical: Mapping[str, np.ndarray] | None = None,
        energy: np.ndarray | None = None, elements: tuple[np.ndarray, np.ndarray] | None = None,
        checked: bool = False,
    ) -> None:
        """Append k rows: ``time`` (k,), ``angle`` and ``angular_velocity`` (k, n), and for a writer
        made with nodes ``node_displacement`` (k, nodes); with elements (elongation, force) (k, K) each.
        ``checked``: the caller vouches that ``angle`` and ``angular_velocity`` are finite; rows
        that lie where they go (:meth:`spare_rows`) are then stored without a pass over them
        (any other rows are checked all the same)."""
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
        start = self.rows
        if getattr(self._time, "write_rows", None) is None:  # a file: nothing is written unless all is finite
            _refuse_non_finite("/trajectory", t, blocks)
            self._time.resize((start + k,))
            self._time[start:] = t
            for ds, arr in zip(self._vars, blocks, strict=True):
                ds.resize((start + k, self.n_pendula))
                ds[start:, :] = arr
        else:  # in memory: copied and checked in one pass; not finite, the rows are taken back and refused
            self._time.resize((start + k,))
            finite = self._time.write_rows(start, t)
            for ds, arr in zip(self._vars, blocks, strict=True):
                ds.resize((start + k, self.n_pendula))
                finite = ds.write_rows(start, arr, checked) and finite
            if not finite:
                self._time.resize((start,))
                for ds in self._vars:
                    ds.resize((start, self.n_pendula))
                _refuse_non_finite("/trajectory", t, blocks)
        if self._nodes is not None:
            self._nodes.resize((start + k, self.n_nodes))
            self._nodes[start:, :] = nodes
        if self._energy is not None:
            if energy is None:
                raise ValueError("energy: required (the writer was made with energy)")
            self._energy.resize((start + k, self._energy.shape[1]))
            self._energy[start:] = np.asarray(energy, dtype=float).reshape(k, -1)
        if self._elements:
            if elements is None:
                raise ValueError("elements: required (the writer was made with elements)")
            for ds, values in zip(self._elements, elements, strict=True):
                ds.resize((start + k, ds.shape[1]))
                ds[start:] = np.asarray(values, dtype=float).reshape(k, ds.shape[1])
        for name, ds in self._spherical.items():
            if spherical is None or name not in spherical:
                raise ValueError(f"{name}: required (the writer was made for spherical motion)")
            values = np.asarray(spherical[name], dtype=float)
            ds.resize((start + k, *ds.shape[1:]))
            ds[start:] = values.reshape((k, *ds.shape[1:]))
