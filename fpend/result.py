"""Plain dataclasses a back end returns (no file format knowledge here)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Trajectory:
    """Sampled motion held in memory: time (nt,), angle and angular_velocity (nt, n), and the
    displacements of massless nodes where the model has them."""

    time: np.ndarray
    angle: np.ndarray
    angular_velocity: np.ndarray
    node_displacement: np.ndarray | None = None  # (nt, nodes), m: massless nodes (docs/MODEL.md §5)
    nodes: tuple[str, ...] = ()
    # spherical motion: "azimuth", "azimuth_velocity" (nt, n), "direction" (nt, n, 3) and the rest
    spherical: dict[str, np.ndarray] | None = None
    # [output] energy: (nt, 5) kinetic, gravitational, elastic, absorbed, total (J), fpend.energy
    energy: np.ndarray | None = None
    # [output] elements: (nt, K) elongation (m) and tension (N) per element instance, fpend.element_output
    elongation: np.ndarray | None = None
    force: np.ndarray | None = None
    element_kind: tuple[str, ...] = ()
    element_link: tuple[str, ...] = ()
    element_table: np.ndarray | None = None

    @property
    def n_pendula(self) -> int:
        """Number of pendula (columns of ``angle``)."""
        return int(np.shape(self.angle)[1])

    def to_xarray(self):
        """An ``xarray.Dataset`` laid out as ``/trajectory`` of the output file (dims time, pendulum;
        ``units`` attributes). Needs xarray (``pip install 'fpend[xarray]'``)."""
        xr = _xarray()
        dims = ("time", "pendulum")
        return xr.Dataset(
            {
                "angle": (dims, np.asarray(self.angle, dtype=float), {"units": "rad", "long_name": "angle from the vertical"}),
                "angular_velocity": (dims, np.asarray(self.angular_velocity, dtype=float),
                                     {"units": "rad/s", "long_name": "angular velocity"}),
            },
            coords={
                "time": ("time", np.asarray(self.time, dtype=float), {"units": "s"}),
                "pendulum": ("pendulum", np.arange(1, self.n_pendula + 1), {"units": "1"}),
            },
        )


def _xarray():
    try:
        import xarray
    except ImportError:  # an optional extra
        raise ImportError("to_xarray() needs xarray: pip install 'fpend[xarray]'") from None
    return xarray


@dataclass
class ModeQuantity:
    """One extra per-mode quantity (dims: mode), e.g. a damped frequency or decay rate."""

    values: np.ndarray
    units: str
    description: str = ""


@dataclass
class Modes:
    """Modal analysis: frequency (n_modes,) in rad/s lowest first; shape (n_modes, n_pendula)."""

    frequency: np.ndarray
    shape: np.ndarray
    extra: dict[str, ModeQuantity] = field(default_factory=dict)

    def to_xarray(self):
        """An ``xarray.Dataset`` laid out as ``/modes`` of the output file (dims mode, pendulum;
        shapes normalized as stored; every extra quantity over mode). Needs xarray."""
        xr = _xarray()
        shape = normalize_shapes(np.asarray(self.shape, dtype=float))
        n_modes, n_pendula = shape.shape
        data = {
            "frequency": ("mode", np.asarray(self.frequency, dtype=float), {"units": "rad/s", "long_name": "undamped eigenfrequency"}),
            "shape": (("mode", "pendulum"), shape, {"units": "1", "long_name": "mode shape (unit norm)"}),
        }
        for name, q in self.extra.items():
            data[name] = ("mode", np.asarray(q.values), {"units": q.units, "long_name": q.description or name})
        return xr.Dataset(data, coords={
            "mode": ("mode", np.arange(1, n_modes + 1), {"units": "1"}),
            "pendulum": ("pendulum", np.arange(1, n_pendula + 1), {"units": "1"}),
        })


def normalize_shapes(shape: np.ndarray) -> np.ndarray:
    """Scale each row to unit Euclidean norm and make its first non-negligible entry positive.

    An entry counts as non-negligible when ``|v| > 1e-12 * max|v|`` within its row.
    All-zero rows are returned unchanged (as zeros).
    """
    s = np.array(shape, dtype=float, copy=True)
    if s.ndim == 1:
        return normalize_shapes(s[None, :])[0]
    for row in s:
        norm = np.linalg.norm(row)
        if norm == 0.0 or not np.isfinite(norm):
            continue
        row /= norm
        big = np.abs(row) > 1e-12 * np.max(np.abs(row))
        first = int(np.argmax(big))
        if row[first] < 0:
            row *= -1.0
    return s


@dataclass
class SystemTable:
    """The model as configured, flat (docs/MODEL.md §1-3): per pendulum, per element of the
    config (index as in ``element.K``), per link instance and per Prony term.

    ``element_parameters``: key -> (values (n_elements,), units), NaN where the key does not apply
    to the element's kind; ``element_labels``: string keys (e.g. ``derivative``), "" where not
    applicable. ``link_ends`` (n_links, 2): the two ends of each link instance (0 = the wall, -k the k-th massless node),
    ``link_element`` the element it belongs to; ``term_*`` the Prony terms of hereditary elements
    (the one-term form as its single term c - ct, n).
    """

    mass: np.ndarray
    length: np.ndarray
    initial_angle: np.ndarray
    initial_velocity: np.ndarray
    gravity: float
    gravity_model: str
    ends: str
    element_kind: list[str]
    element_arm: np.ndarray
    element_parameters: dict[str, tuple[np.ndarray, str]]
    element_labels: dict[str, list[str]]
    link_ends: np.ndarray
    link_element: np.ndarray
    term_element: np.ndarray
    term_stiffness: np.ndarray
    term_relaxation_time: np.ndarray


@dataclass(frozen=True)
class Streamed:
    """In place of a coord's values: ``length`` values that come in pieces (a long time axis).
    :meth:`fpend.hdf5.OutputFile.write_group` allocates it and returns the writer of the pieces."""

    length: int
