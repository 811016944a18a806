"""Plain dataclasses a back end returns (no file format knowledge here)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Trajectory:
    """Sampled motion held in memory: time (nt,), angle and angular_velocity (nt, n)."""

    time: np.ndarray
    angle: np.ndarray
    angular_velocity: np.ndarray

    @property
    def n_pendula(self) -> int:
        """Number of pendula (columns of ``angle``)."""
        return int(np.shape(self.angle)[1])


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
