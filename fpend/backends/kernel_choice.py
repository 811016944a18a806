"""Which SOE kernel a creep group takes: the compressed one when its predicted saving in the step
loop exceeds the predicted time of its fit (docs/NUMERICS.md, "Fractional memory").

Both predictions are made from the config alone (the group's alpha and element count, the run's
steps, the kernel's span ``horizon/delta`` and tolerance), never from what this process has built
or cached before: the same config takes the same kernel in every process, so its bits repeat.
The constants are measured (benchmarks/kernel_fit.py prints the table they were fitted to).
"""

from __future__ import annotations

import math

from ..memory import compressed_first_count, trapezoidal_first_count

# the compiled loop's cost of one exponential history per element and step: creep chains of 20, 100 and
# 1000 pendula run with each kernel (benchmarks/kernel_fit.py section 2), 0.25 .. 0.48 ns over eight
# such measurements in two runs, median 0.30
NODE_STEP_SECONDS = 0.30e-9
# the compressed fit's time on [1, ratio] (memory._compressed_normalized, one process, no cache):
#   FIT_SCALE (1 + log10 ratio)^FIT_RATIO_EXPONENT ln(1/tol)^FIT_TOLERANCE_EXPONENT exp(FIT_ALPHA_FACTOR alpha^2),
# least squares on ln(time) of alpha = 0.1, 0.5, 0.9, tol = 1e-6 .. 1e-12, ratio = 1e2 .. 1e12
# (residual sd 0.47 in ln: a factor 1.6; 85 % of the fits within FIT_SAFETY of it, all within 3.3x)
FIT_SCALE = math.exp(-15.53)
FIT_RATIO_EXPONENT = 2.68
FIT_TOLERANCE_EXPONENT = 2.12
FIT_ALPHA_FACTOR = 1.44
# the smallest fits (ratio 1e2 .. 1e3 at tol 1e-6 .. 1e-8) take 2 .. 6 ms whatever the power law says: one
# least-squares solve on 1000 points and one check on 2000 points at least
FIT_MIN_SECONDS = 3e-3
FIT_SAFETY = 1.5  # the fit is taken only where it saves at least 1.5 times its predicted time
# below this tolerance the fit is erratic (at 1e-14 up to 9x the model, one 1.3 s fit at ratio 1e2, one that
# fails after 2 s): the predicted time is multiplied by FINE_TOLERANCE_SAFETY more
FINE_TOLERANCE = 1e-12
FINE_TOLERANCE_SAFETY = 10.0


def predicted_fit_seconds(alpha: float, ratio: float, tolerance: float) -> float:
    """The model of the compressed fit's time on ``[1, ratio]`` at ``tolerance`` (module constants:
    a power law, at least FIT_MIN_SECONDS), its safety factors included."""
    seconds = max(FIT_MIN_SECONDS, FIT_SCALE * (1.0 + math.log10(max(ratio, 1.0))) ** FIT_RATIO_EXPONENT
                  * math.log(1.0 / tolerance) ** FIT_TOLERANCE_EXPONENT * math.exp(FIT_ALPHA_FACTOR * alpha**2))
    return seconds * FIT_SAFETY * (FINE_TOLERANCE_SAFETY if tolerance < FINE_TOLERANCE else 1.0)


def nodes_saved(ratio: float, tolerance: float) -> int:
    """Exponentials the compressed kernel saves on ``[1, ratio]``, from formulas (no kernel built): the
    trapezoidal rule's first node count less the count the fit tries first. Against the kernels
    built (benchmarks/kernel_fit.py) it is 10 below to 5 above the measured difference at tolerances
    down to 1e-12 (the fit keeps a few more nodes than it first tries; the trapezoidal rule sometimes
    refines its spacing), 8 below to 19 above at 1e-14."""
    return max(0, trapezoidal_first_count(ratio, tolerance) - compressed_first_count(ratio, tolerance))


def predicted_saving_seconds(elements: int, steps: float, ratio: float, tolerance: float) -> float:
    """Step-loop time the compressed kernel saves: nodes saved x element-steps x NODE_STEP_SECONDS."""
    return nodes_saved(ratio, tolerance) * elements * steps * NODE_STEP_SECONDS


def compress_pays(alpha: float, elements: int, steps: float, ratio: float, tolerance: float) -> bool:
    """Whether a group of ``elements`` creep elements of order ``alpha``, run for ``steps`` steps with
    a kernel on ``[delta, ratio delta]`` at ``tolerance``, takes the compressed kernel: its predicted
    saving exceeds its predicted fit time (docs/NUMERICS.md, "Fractional memory"). The fit is cached
    per process, but a run is not credited with fits an earlier run made (that would make its kernel,
    hence its bits, depend on the process's history)."""
    saving = predicted_saving_seconds(elements, steps, ratio, tolerance)
    return bool(saving > predicted_fit_seconds(alpha, ratio, tolerance))
