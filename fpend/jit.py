"""numba on first use: ``@lazy_njit(cache=True)`` compiles (or loads from numba's disk cache) a
function the first time it is called, so that importing a module that holds compiled helpers
does not import numba (about 0.2 s) nor start its compiler (about 0.3 s) in a command that never
calls them (docs/ARCHITECTURE.md, "Start-up").

Only for functions called from Python: a compiled function that calls another one needs the
callee compiled already (use ``numba.njit`` directly in kernel modules, which are imported lazily).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any


def lazy_njit(**options: Any) -> Callable[[Callable], Callable]:
    """Like ``numba.njit(**options)``, compiled at the first call; ``.py_func`` is the Python original."""

    def decorate(function: Callable) -> Callable:
        compiled: Callable | None = None

        @functools.wraps(function)
        def call(*args: Any) -> Any:
            nonlocal compiled
            if compiled is None:
                from numba import njit

                compiled = njit(**options)(function)
            return compiled(*args)

        call.py_func = function  # type: ignore[attr-defined]
        return call

    return decorate
