"""What may be stored and how (the layout rules of the package docstring): group names, attribute
and dataset values, coord/data-var specs, and the refusal of non-finite results."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fpend.errors import NumericalError

TRAJECTORY = "trajectory"
MODES = "modes"
SYSTEM = "system"
SWEEP = "sweep"
_CHUNK_BYTES = 1 << 20  # upper bound on the bytes of one chunk of a 2-D trajectory dataset
_CHUNK_CACHE_BYTES = 1 << 18  # HDF5 chunk cache per dataset (appends fill whole chunks anyway)
# attributes of dimension scales (HDF5's and netCDF's own): not read back into a snapshot
_SCALE_ATTRS = ("CLASS", "NAME", "DIMENSION_LIST", "REFERENCE_LIST", "_Netcdf4Dimid", "_Netcdf4Coordinates")


def _attr_value(key: str, value: Any) -> Any:
    """An attribute value HDF5/netCDF readers agree on: bools -> 0/1, complex refused."""
    if type(value) is str:  # the most common kind (units, long_name), first
        return value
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



def _unpack(name: str, spec: tuple, n: int) -> tuple:
    """Split a coord/data-var spec of ``n`` items plus an optional attrs dict."""
    spec = tuple(spec)
    if len(spec) == n:
        return (*spec, {})
    if len(spec) == n + 1 and (type(spec[-1]) is dict or isinstance(spec[-1], Mapping)):
        return spec
    raise ValueError(f"{name}: expected a tuple of {n} items (plus optional attrs dict)")



def _decode(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.generic):
        return _decode(value.item())
    if isinstance(value, np.ndarray) and value.dtype.kind in "OS":
        return [_decode(v) for v in value.tolist()]
    return value
