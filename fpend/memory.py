"""Hereditary memory: exponential histories and the fractional integral I^(1-alpha).

This module owns the history of an element's elongation and nothing else: it knows neither
elements nor back ends. Everything here assumes the signal ``x`` is piecewise linear between
the step points (the interpolant a second-order scheme uses), and integrates that interpolant
exactly.

* :class:`ExponentialHistory` holds ``U_m(t) = int_0^t exp(-rate_m (t-s)) x(s) ds`` for a set of
  rates and advances it by its exact recurrence. It serves the Prony terms of hereditary
  elements (docs/MODEL.md §2, relaxation form: rate = 1/relaxation_time) and the nodes of the
  sum-of-exponentials (SOE) kernel below.
* :func:`soe_kernel` builds ``t^-alpha / Gamma(1-alpha) ~= sum_j w_j exp(-lambda_j t)`` on
  ``[delta, T]`` to a relative tolerance: a compressed node set fitted by nonnegative least
  squares (:func:`compressed_soe`), else the trapezoidal rule in log-rate (:func:`trapezoidal_soe`).
* :class:`FractionalIntegral` evaluates ``J(t) = I^(1-alpha)[x](t)`` (docs/MODEL.md §2: the
  Riemann-Liouville derivative is ``d/dt I^(1-alpha)``) at the end of each step: the last step by
  exact product integration, the older history by the SOE (``history="soe"``, O(M) per step) or
  by exact product integration over every past step (``history="full"``, O(N) per step, the
  reference).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ExponentialHistory",
    "FractionalIntegral",
    "SOEKernel",
    "exponential_step_weights",
    "fractional_step_weights",
    "compressed_first_count",
    "compressed_soe",
    "soe_kernel",
    "trapezoidal_first_count",
    "trapezoidal_soe",
]


def gamma_fn(x):
    """Euler's Gamma (scipy.special.gamma, imported at the first use: scipy.special costs start-up)."""
    from scipy.special import gamma

    return gamma(x)


def exponential_step_weights(
    rates: np.ndarray, step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact one-step recurrence of ``U(t) = int_0^t exp(-r (t-s)) x(s) ds`` for linear x.

    Returns ``(decay, w_old, w_new)`` with ``U(t+h) = decay U(t) + w_old x(t) + w_new x(t+h)``:
    ``decay = e^{-rh}``, ``w_old = int_0^h e^{-r(h-s)} (1 - s/h) ds``,
    ``w_new = int_0^h e^{-r(h-s)} s/h ds``. Evaluated without cancellation for every ``r h``
    (r = 0 gives the trapezoidal weights h/2, h/2; r h >> 1 gives ~ 0, 1/r).
    """
    rates = np.asarray(rates, dtype=float)
    z = rates * step
    # flushed to 0 below e^-460 ~ 1e-200 (as the compiled loop does): no subnormal numbers in the histories
    decay = np.where(z < 460.0, np.exp(-np.minimum(z, 460.0)), 0.0)
    small = z < 1e-3
    zs = np.where(small, 0.0, z)
    with np.errstate(divide="ignore", invalid="ignore"):
        # (1 - e^-z)/z and (z - 1 + e^-z)/z^2, stable for z not small
        e1 = -np.expm1(-zs) / zs
        e2 = (zs + np.expm1(-zs)) / zs**2
    zz = np.where(small, z, 0.0)
    e1 = np.where(small, 1 - zz / 2 + zz**2 / 6 - zz**3 / 24, e1)
    e2 = np.where(small, 0.5 - zz / 6 + zz**2 / 24 - zz**3 / 120, e2)
    w_new = step * e2
    w_old = step * e1 - w_new
    return decay, w_old, w_new


class ExponentialHistory:
    """Exponential memories ``U[k, m] = int_0^t exp(-rates[k, m] (t-s)) x_k(s) ds``.

    ``rates`` has shape ``(M,)`` (shared by all signals) or ``(K, M)``. The state starts at zero
    (no history before t = 0, docs/MODEL.md §2). A step is split in two so an implicit solver can
    treat the new value as unknown: :meth:`predict` gives ``U(t+h) = base + w_new * x(t+h)``,
    :meth:`commit` stores it once ``x(t+h)`` is known.
    """

    def __init__(self, rates: np.ndarray, n_signals: int) -> None:
        self.rates = np.asarray(rates, dtype=float)
        shape = (n_signals, self.rates.shape[-1])
        self.state = np.zeros(shape)
        self._cached_step: float | None = None
        self._weights: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def weights(self, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(decay, w_old, w_new) for this step, cached while the step size repeats."""
        if step != self._cached_step:
            self._weights = exponential_step_weights(self.rates, step)
            self._cached_step = step
        assert self._weights is not None
        return self._weights

    def predict(self, x_old: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
        """``(base, w_new)`` with ``U(t+h) = base + w_new * x_new[:, None]``."""
        decay, w_old, w_new = self.weights(step)
        base = decay * self.state + w_old * x_old[:, None]
        return base, w_new

    def commit(self, base: np.ndarray, x_new: np.ndarray, step: float) -> None:
        """Store ``U(t+h)`` given the base from :meth:`predict` and the new signal."""
        _, _, w_new = self.weights(step)
        self.state = base + w_new * x_new[:, None]


# --------------------------------------------------------------------------------------------
# Sum-of-exponentials kernel


@dataclass(frozen=True)
class SOEKernel:
    """``t^-alpha/Gamma(1-alpha) ~= sum_j weights[j] exp(-rates[j] t)`` on ``[delta, horizon]``."""

    alpha: float
    rates: np.ndarray
    weights: np.ndarray
    delta: float
    horizon: float
    max_relative_error: float

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.exp(-np.multiply.outer(t, self.rates)) @ self.weights


def fractional_kernel(alpha: float, t: np.ndarray) -> np.ndarray:
    """The kernel ``t^-alpha / Gamma(1-alpha)`` of I^(1-alpha) (docs/MODEL.md §2)."""
    return np.asarray(t, dtype=float) ** (-alpha) / gamma_fn(1.0 - alpha)


def soe_nodes(delta: float, horizon: float, tolerance: float) -> tuple[np.ndarray, float, float]:
    """Shared SOE node set: ``rates = exp(u_j)`` on a uniform grid in ``u`` plus a zero rate.

    The kernel is ``sin(pi a)/pi int_R exp(a u - t e^u) du``; the trapezoidal rule in u
    converges geometrically (integrand analytic in |Im u| < pi/2), its aliasing error is about
    ``exp(-pi^2/du)``. Nodes above ``u_hi`` are negligible for t >= delta; those below
    ``u_lo`` are nearly constant on [0, horizon] and are lumped into the zero rate.
    Returns ``(u, du, u_lo)`` with ``u`` the grid.
    """
    log_tol = math.log(1.0 / tolerance)
    du = math.pi**2 / (log_tol + 3.0)
    u_hi = math.log((log_tol + 6.0) / delta)
    u_lo = math.log(tolerance**0.8 / horizon)
    count = int(math.ceil((u_hi - u_lo) / du)) + 1
    return u_lo + du * np.arange(count), du, u_lo


def _soe_weights(alpha: float, u: np.ndarray, du: float) -> tuple[np.ndarray, np.ndarray]:
    """Rates and weights of the SOE for one alpha on the node grid ``u`` (zero rate first)."""
    scale = math.sin(math.pi * alpha) / math.pi
    weights = scale * du * np.exp(alpha * u)
    # the nodes below u[0], u[0] - du, u[0] - 2du, ... summed as a geometric series at rate 0
    lumped = scale * du * math.exp(alpha * (u[0] - du)) / (-math.expm1(-alpha * du))
    rates = np.concatenate(([0.0], np.exp(u)))
    return rates, np.concatenate(([lumped], weights))


def decay_matrix(t: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """``exp(-t[i] rates[j])``, formed in place in one array: the numbers of
    ``np.exp(-np.multiply.outer(t, rates))`` (negation is exact) without its two temporaries of
    the same size (a kernel's checks take 2000 and up to some 20 000 times M of them)."""
    decays = np.multiply.outer(t, rates)
    np.negative(decays, out=decays)
    np.exp(decays, out=decays)
    return decays


def trapezoidal_soe(alpha: float, delta: float, horizon: float, tolerance: float) -> SOEKernel:
    """SOE of ``t^-alpha/Gamma(1-alpha)`` on ``[delta, horizon]`` by the trapezoidal rule in ``u``.

    The relative error is measured on a dense logarithmic grid and the node spacing refined
    until it is below ``tolerance`` (a ValueError if that fails, which it does not for
    tolerances down to 1e-14). Analytic weights, provably convergent; the fallback of
    :func:`compressed_soe`.
    """
    horizon = max(horizon, delta * (1 + 1e-12))
    samples = np.geomspace(delta, horizon, 2000)
    exact = fractional_kernel(alpha, samples)
    target = tolerance
    for _ in range(12):
        u, du, _ = soe_nodes(delta, horizon, target)
        rates, weights = _soe_weights(alpha, u, du)
        approx = decay_matrix(samples, rates) @ weights
        error = float(np.max(np.abs(approx - exact) / exact))
        if error <= tolerance:
            return SOEKernel(alpha, rates, weights, delta, horizon, error)
        target /= 3.0
    raise ValueError(f"SOE kernel did not reach tolerance {tolerance:g} (got {error:.2e})")


def _nnls_fit(alpha: float, ratio: float, count: int, log_tol: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Nonnegative least-squares weights of ``s^-alpha/Gamma(1-alpha)`` on ``[1, ratio]``.

    Rates: zero plus ``count - 1`` geometric ones from ``0.3/ratio`` (slower ones are constant
    on the interval, the zero rate carries them) to ``ln(1/tol)`` (faster ones have decayed
    below the tolerance by s = 1). The residual is weighted by 1/kernel (relative error).
    Returns the rates and weights kept (weight > 0) and the largest relative error on the
    fitting grid (400 points per decade).
    """
    from scipy.optimize import nnls

    rates = np.concatenate(([0.0], np.geomspace(0.3 / ratio, max(log_tol, 3.0), count - 1)))
    samples = np.geomspace(1.0, ratio, max(1000, int(400 * math.log10(ratio)) + 1))
    exact = fractional_kernel(alpha, samples)
    design = decay_matrix(samples, rates)
    np.divide(design, exact[:, None], out=design)
    weights, _ = nnls(design, np.ones_like(samples), maxiter=50 * count)
    on_grid = float(np.max(np.abs(design @ weights - 1.0)))
    keep = weights > 0.0
    return rates[keep], weights[keep], on_grid


def _relative_error(alpha: float, ratio: float, rates: np.ndarray, weights: np.ndarray, per_decade: int) -> float:
    """Largest relative error of the SOE on a log grid of ``per_decade`` points per decade of [1, ratio]."""
    check = np.geomspace(1.0, ratio, max(2000, int(per_decade * math.log10(ratio))))
    exact = fractional_kernel(alpha, check)
    return float(np.max(np.abs(decay_matrix(check, rates) @ weights - exact) / exact))


def compressed_first_count(ratio: float, tolerance: float) -> int:
    """The node count the compressed fit on ``[1, ratio]`` tries first (:func:`_compressed_normalized`),
    a close lower bound of the count it keeps (docs/NUMERICS.md, "Fractional memory"): the
    trapezoidal rule's node density per decade over the span, less its two tails (about
    0.5 ln(1/tol) nodes)."""
    log_tol = math.log(1.0 / tolerance)
    density = (log_tol + 3.0) * math.log(10.0) / math.pi**2
    return max(8, int(math.log10(ratio) * density + 0.5 * log_tol) - 2)


def trapezoidal_first_count(ratio: float, tolerance: float) -> int:
    """The node count of :func:`trapezoidal_soe`'s first node set on ``[1, ratio]`` (zero rate
    included): the count it keeps unless its check refines the spacing."""
    return len(soe_nodes(1.0, max(ratio, 1.0 + 1e-12), tolerance)[0]) + 1


@functools.lru_cache(maxsize=256)
def _compressed_normalized(alpha: float, ratio: float, tolerance: float) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Rates, weights and measured relative error of the compressed SOE on ``[1, ratio]``, or None.

    The count is raised until the fit's own grid shows at most 0.7 tol; that candidate is then
    checked on a grid of 2500 points per decade (the stated error), and rejected if above tol.
    """
    log_tol = math.log(1.0 / tolerance)
    ceiling = int(math.ceil((math.log(ratio) + 1.8 * log_tol + 3.2) * (log_tol + 3.0) / math.pi**2)) + 2
    count = compressed_first_count(ratio, tolerance)
    while count <= ceiling:
        rates, weights, on_grid = _nnls_fit(alpha, ratio, count, log_tol)
        if on_grid <= 0.7 * tolerance:
            error = _relative_error(alpha, ratio, rates, weights, 2500)
            if error <= tolerance:
                return rates, weights, error
        count += 2
    return None


def compressed_soe(alpha: float, delta: float, horizon: float, tolerance: float) -> SOEKernel | None:
    """SOE of ``t^-alpha/Gamma(1-alpha)`` on ``[delta, horizon]`` with about half the nodes of
    :func:`trapezoidal_soe` at the same relative error, or None when the fit cannot reach it.

    The kernel is self-similar: with ``t = delta s`` it is ``delta^-alpha s^-alpha/Gamma(1-alpha)``,
    so the fit is made once on ``[1, horizon/delta]`` (cached) and scaled: rates / delta, weights
    * delta^-alpha. Weights are nonnegative (a completely monotone kernel keeps a completely
    monotone, hence passive, approximation). The relative error is measured on a grid of 2500
    points per decade and is at most ``tolerance``.
    """
    horizon = max(horizon, delta * (1 + 1e-12))
    fit = _compressed_normalized(float(alpha), float(horizon / delta), float(tolerance))
    if fit is None:
        return None
    rates, weights, error = fit
    return SOEKernel(alpha, rates / delta, weights * delta ** (-alpha), delta, horizon, error)


def soe_kernel(alpha: float, delta: float, horizon: float, tolerance: float, compress: bool = True) -> SOEKernel:
    """SOE approximation of ``t^-alpha/Gamma(1-alpha)`` on ``[delta, horizon]`` to relative ``tolerance``.

    With ``compress``, the compressed (nonnegative least-squares) node set when its fit reaches
    the tolerance (about half the nodes; 2 ms to 2 s to build, growing with horizon/delta and
    1/tolerance); else, or without ``compress``, the trapezoidal one (1-20 ms). docs/NUMERICS.md,
    "Fractional memory", says which a run takes (:mod:`fpend.backends.kernel_choice`).
    The last SOE_CACHE_SIZE kernels are kept, keyed on the exact inputs: a process that builds the
    same kernel again (repeated runs, sweep points sharing alpha and the step) takes the kept one,
    whose arrays are read-only (it is shared).
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError("alpha must lie in (0, 1)")
    return _kept_kernel(float(alpha), float(delta), float(horizon), float(tolerance), bool(compress))


SOE_CACHE_SIZE = 32


@functools.lru_cache(maxsize=SOE_CACHE_SIZE)
def _kept_kernel(alpha: float, delta: float, horizon: float, tolerance: float, compress: bool) -> SOEKernel:
    """:func:`soe_kernel` built once per exact inputs, the last SOE_CACHE_SIZE kept; its arrays
    read-only, since the kernel is shared."""
    kernel = (compressed_soe(alpha, delta, horizon, tolerance) if compress else None) or trapezoidal_soe(
        alpha, delta, horizon, tolerance)
    kernel.rates.flags.writeable = False
    kernel.weights.flags.writeable = False
    return kernel


def clear_soe_cache() -> None:
    """Forget the kept SOE kernels (:func:`soe_kernel`): a benchmark timing a run as a fresh
    process would see it, after a warm-up run that built the same kernels."""
    _kept_kernel.cache_clear()


# --------------------------------------------------------------------------------------------
# Fractional integral I^(1-alpha) of a piecewise-linear signal


def fractional_step_weights(alpha: float, step: float) -> tuple[float, float]:
    """Exact weights of the last step: ``int_0^h k(tau) x(t+h-tau) dtau = a_old x(t) + a_new x(t+h)``.

    With ``k = tau^-alpha/Gamma(1-alpha)`` and x linear on the step:
    ``a_old = (1-alpha) h^(1-alpha) / Gamma(3-alpha)``, ``a_new = h^(1-alpha) / Gamma(3-alpha)``.
    """
    base = step ** (1.0 - alpha) / _gamma_of_three_minus(alpha)
    return (1.0 - alpha) * base, base


@functools.lru_cache(maxsize=64)
def _gamma_of_three_minus(alpha: float) -> float:
    """Gamma(3 - alpha), the same value as :func:`gamma_fn` gives, computed once per alpha (the
    Python stepper asks for it twice a step)."""
    return float(gamma_fn(3.0 - alpha))


def _ramp_integrals(alpha: float, lag_near: np.ndarray, lag_far: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact weights of x at the two ends of each past interval (full-history product integration).

    For an interval whose lags (t_now - s) run from ``lag_near`` to ``lag_far`` and x linear on it,
    returns (weight of x at its far end, the older point; weight of x at its near end).
    """
    width = lag_far - lag_near
    g2 = gamma_fn(2.0 - alpha)
    g3 = gamma_fn(3.0 - alpha)
    total = (lag_far ** (1 - alpha) - lag_near ** (1 - alpha)) / g2
    # int k(lag) * (lag - lag_near)/width  over the interval: weight of the older end
    moment = (1 - alpha) * (lag_far ** (2 - alpha) - lag_near ** (2 - alpha)) / g3 - lag_near * total
    w_far = moment / width
    return w_far, total - w_far


class FractionalIntegral:
    """``J(t) = I^(1-alpha)[x](t) = int_0^t k(t-s) x(s) ds`` at the step points, k as above.

    ``mode="soe"``: ``J(t+h) = sum_j w_j e^{-l_j h} U_j(t) + a_old x(t) + a_new x(t+h)`` with the
    exponential histories U advanced exactly (O(M) per step and signal). ``mode="full"``: every
    past interval product-integrated exactly (O(N) per step), the reference.
    """

    def __init__(
        self,
        alpha: float,
        n_signals: int,
        *,
        mode: str = "soe",
        delta: float = 1e-3,
        horizon: float = 1.0,
        tolerance: float = 1e-10,
        compress: bool = True,
    ) -> None:
        self.alpha = alpha
        self.mode = mode
        self.n_signals = n_signals
        self.value = np.zeros(n_signals)
        if mode == "soe":
            self.kernel: SOEKernel | None = soe_kernel(alpha, delta, horizon, tolerance, compress)
            self.history: ExponentialHistory | None = ExponentialHistory(self.kernel.rates, n_signals)
        elif mode == "full":
            self.kernel = None
            self.history = None
            self._times: list[float] = [0.0]
            self._signals: list[np.ndarray] = []
        else:
            raise ValueError(f"unknown history mode {mode!r}")
        self._time = 0.0

    def predict(self, x_old: np.ndarray, step: float) -> tuple[np.ndarray, float]:
        """``(base, a_new)`` with ``J(t+h) = base + a_new * x(t+h)``; then call :meth:`commit`."""
        a_old, a_new = fractional_step_weights(self.alpha, step)
        if self.mode == "soe":
            assert self.history is not None and self.kernel is not None
            decay, w_old, _ = self.history.weights(step)
            decayed = decay * self.history.state
            base = decayed @ self.kernel.weights + a_old * x_old
            self._pending = (step, base, decayed + w_old * x_old[:, None])
            return base, a_new
        if not self._signals:
            self._signals.append(np.array(x_old, dtype=float))
        t_new = self._time + step
        times = np.asarray(self._times)
        base = a_old * np.asarray(x_old, dtype=float)
        if len(times) > 1:
            w_far, w_near = _ramp_integrals(self.alpha, t_new - times[1:], t_new - times[:-1])
            signals = np.asarray(self._signals)  # x at times[0..k]
            base = base + w_far @ signals[:-1] + w_near @ signals[1:]
        self._pending = (step, base, None)
        return base, a_new

    def commit(self, x_new: np.ndarray) -> np.ndarray:
        """Advance to t+h with the now known ``x(t+h)``; stores and returns J(t+h)."""
        step, base, state = self._pending
        _, a_new = fractional_step_weights(self.alpha, step)
        if self.mode == "soe":
            assert self.history is not None
            _, _, w_new = self.history.weights(step)
            self.history.state = state + w_new * x_new[:, None]
        else:
            self._times.append(self._time + step)
            self._signals.append(np.array(x_new, dtype=float))
        self._time += step
        self.value = base + a_new * x_new
        return self.value
