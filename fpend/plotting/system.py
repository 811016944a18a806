"""The chain a file was computed for, rebuilt from the config stored in the file.

The trajectory alone has no masses, lengths or element table; the root attribute ``config``
(the TOML as run) has them. Energy panels and the animation rebuild the model from it with
:func:`fpend.config.parse_config_text` and :func:`fpend.model.build_model` (docs/MODEL.md §1-3)
so they show the same chain the back end solved.
"""

from __future__ import annotations

import numpy as np

from fpend.errors import FpendError
from fpend.hdf5 import FileContents
from fpend.model import DENSE_LIMIT, Model

__all__ = ["mechanical_energy", "model_of"]


def model_of(contents: FileContents) -> Model:
    """The model of the file's stored config; ValueError (with the reason) when there is none."""
    from fpend.config import parse_config_text
    from fpend.model import build_model

    text = contents.attrs.get("config")
    if not isinstance(text, str) or not text.strip():
        raise ValueError("the file stores no config")
    try:
        loaded = parse_config_text(text, source=f"{contents.path.name}:config")
    except FpendError as err:
        raise ValueError(f"its stored config does not load ({err})") from None
    return build_model(loaded.config)


def mechanical_energy(model: Model, angle: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kinetic and conservative potential energy (gravity and springs) of every row.

    docs/MODEL.md §1-3: T = 1/2 sum m l^2 phi'^2 and V of the model's own ``potential_energy``;
    energy held by hereditary and creep elements, and what dampers dissipate, is not in V.
    """
    phi = np.asarray(angle, dtype=float)
    omega = np.asarray(velocity, dtype=float)
    kinetic = 0.5 * np.sum(model.inertia * omega**2, axis=1)
    dense = model.dof <= DENSE_LIMIT  # small chains: the dense B, no scipy.sparse to import for a plot
    potential = np.array([model.potential_energy(row, dense) for row in phi])
    return kinetic, potential
