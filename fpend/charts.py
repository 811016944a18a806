"""Charts of a thermo chain over the frequency (and amplitude) of one harmonic temperature
(docs/MODEL.md §4): the Ince-Strutt stability chart and resonance curves.

* Stability chart: the growth rate ``max ln|rho| / period`` of the linearized unforced chain
  (:mod:`fpend.stability`) over a grid of temperature frequency x amplitude, every point's
  monodromy integrated side by side in one system; ``growth_rate = 0`` is the tongue boundary.
* Resonance curves: the steady amplitude ``max |phi_k|`` over the last part of the run, against the
  temperature frequency, every frequency one path of the compiled ensemble loop
  (:mod:`fpend.backends.ensemble`): the main resonance near omega_s, the parametric one near
  omega_s / 2, the principal tongue near 2 omega_s.

Each point is the config with ``[temperature.NAME]`` set to ``mean + amplitude cos(frequency t +
phase)``: a sweep command can take these over point by point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import timefunctions as tf
from .model import Model
from .stability import StabilityRefusal, monodromy, periodic_system


@dataclass(frozen=True)
class StabilityChart:
    frequency: np.ndarray  # (W,) rad/s
    amplitude: np.ndarray  # (A,) K
    growth_rate: np.ndarray  # (A, W) 1/s
    max_multiplier: np.ndarray  # (A, W) max |rho|
    liouville_error: float


@dataclass(frozen=True)
class ResonanceCurves:
    frequency: np.ndarray  # (W,)
    amplitude: np.ndarray  # (W, n) rad
    settle: float  # s: amplitudes are max |phi| over [settle, t_end]


def _swept(model: Model, name: str) -> tuple[int, tf.MultiHarmonic]:
    if name not in model.temperature_names:
        raise StabilityRefusal(f"unknown temperature {name!r} (defined: {', '.join(model.temperature_names) or 'none'})")
    index = model.temperature_names.index(name)
    function = model.temperatures[index]
    if not isinstance(function, tf.MultiHarmonic) or len(function.rows) != 1:
        raise StabilityRefusal(f"the swept temperature {name!r} must be of kind \"harmonic\"")
    return index, function


def stability_chart(model: Model, name: str, frequencies: np.ndarray, amplitudes: np.ndarray) -> StabilityChart:
    """Growth rates over (amplitude, frequency) of temperature ``name``; every other temperature
    that a thermo element sees must be constant (one period per point)."""
    index, swept = _swept(model, name)
    for k in set(model.thermo_temperature.tolist()) - {index}:
        if not model.temperatures[k].is_constant:
            raise StabilityRefusal("a stability chart sweeps one temperature: the others must be constant")
    system = periodic_system(model)
    means = np.array([f.mean for f in model.temperatures])
    offset, (_, _, phase) = swept.offset, swept.rows[0]
    w, a = np.meshgrid(np.asarray(frequencies, float), np.asarray(amplitudes, float))
    w, a = w.ravel(), a.ravel()

    def values(t: np.ndarray) -> np.ndarray:
        out = np.repeat(means[None, :], t.size, axis=0)
        out[:, index] = offset + a * np.cos(w * t + phase)
        return out

    periods = 2.0 * np.pi / w
    x = monodromy(system, values, periods)
    rho = np.linalg.eigvals(x)
    biggest = np.max(np.abs(rho), axis=1)
    growth = np.log(biggest) / periods
    liouville = np.abs(np.linalg.det(x) - np.exp(periods * np.trace(system.a0))) / np.exp(periods * np.trace(system.a0))
    shape = (len(amplitudes), len(frequencies))
    return StabilityChart(np.asarray(frequencies, float), np.asarray(amplitudes, float),
                          growth.reshape(shape), biggest.reshape(shape), float(np.max(liouville)))


def resonance_curves(model: Model, options, name: str, frequencies: np.ndarray, settle: float) -> ResonanceCurves:
    """Steady amplitudes over ``frequencies`` of temperature ``name`` (its other settings kept)."""
    from .backends.ensemble import PerPathFunctions, run_ensemble

    index, swept = _swept(model, name)
    if model.is_random:
        raise StabilityRefusal("resonance curves take deterministic temperatures and loads")
    amplitude, _, phase = swept.rows[0]
    functions = []
    for w in np.asarray(frequencies, float):
        path = list(model.functions)
        path[index] = tf.MultiHarmonic(swept.offset, ((amplitude, float(w), phase),), kind="harmonic")
        functions.append(path)
    result = run_ensemble(model, options, len(functions), excitation=PerPathFunctions(functions), peak_from=settle)
    return ResonanceCurves(np.asarray(frequencies, float), result.peak, settle)
