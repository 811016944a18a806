"""Values of a model's time functions (temperatures, loads) at the ends of every step (docs/NUMERICS.md)."""

from __future__ import annotations

import numpy as np

from ..model import Model


class Excitation:
    """Values of a model's time functions over each step, as (left, right) pairs such that the
    trapezoidal impulse ``h/2 (F(left) + F(right))`` is the scheme's (docs/NUMERICS.md): end-point
    values of deterministic and OU functions, ``left = right = mean + dW/h`` for white noise.
    ``paths`` sample paths side by side: arrays (functions, paths); ``paths = None`` gives (functions,).
    """

    def __init__(self, model: Model, seed: int = 0, paths: int | None = None) -> None:
        from ..timefunctions import PathSampler

        functions = model.functions
        self.count = len(functions)
        self.paths = paths
        self.deterministic = [k for k, f in enumerate(functions) if not f.random]
        self.random = [k for k, f in enumerate(functions) if f.random]
        self.functions = functions
        self.sampler = PathSampler([functions[k] for k in self.random], seed, paths or 1) if self.random else None

    def steps(self, t0: np.ndarray, hs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` for many steps at once: (left, right), each (steps, functions, paths)
        (paths = 1 when ``paths`` is None); the same values and draws as step by step."""
        t0 = np.asarray(t0, dtype=float)
        hs = np.asarray(hs, dtype=float)
        width = self.paths or 1
        if self.sampler is not None and not self.deterministic:
            return self.sampler.steps(hs)  # every function random: the sampler's arrays as they are
        left = np.empty((t0.size, self.count, width))
        right = np.empty((t0.size, self.count, width))
        for k in self.deterministic:
            left[:, k, :] = self.functions[k].value(t0)[:, None]
            right[:, k, :] = self.functions[k].value(t0 + hs)[:, None]
        if self.sampler is not None:
            rl, rr = self.sampler.steps(hs)
            left[:, self.random, :] = rl
            right[:, self.random, :] = rr
        return left, right

    def step(self, t0: float, h: float) -> tuple[np.ndarray, np.ndarray]:
        width = self.paths or 1
        left = np.empty((self.count, width))
        right = np.empty((self.count, width))
        for k in self.deterministic:
            left[k] = self.functions[k].value(t0)
            right[k] = self.functions[k].value(t0 + h)
        if self.sampler is not None:
            rl, rr = self.sampler.step(h)
            left[self.random] = rl
            right[self.random] = rr
        if self.paths is None:
            return left[:, 0], right[:, 0]
        return left, right
