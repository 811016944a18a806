"""numba's on-disk cache for the compiled loops, made to notice edits of the helper modules.

numba keys a cached function on the source of its own file only: a step loop in ``kernel.py``
that calls (and so has compiled into it) the helpers of ``kernel_parts.py`` and
``history_blocks.py`` would keep loading its old machine code after those files change. The
locator registered here wraps the one numba would choose for the files in :data:`DEPENDENT` (same
cache folder, same names) and adds the content hashes of the modules they call to the freshness
stamp, so an edit of any of them recompiles every loop that uses it. Imported by those modules
before their ``@njit`` decorators run (the helpers themselves are not cached on disk, see
``kernel_parts``; the loops are). It leans on numba's cache-locator hook
(``numba.core.caching``); if that hook is missing the default behaviour stays (nothing breaks,
edits of the helper modules then need ``__pycache__/*.nbi`` removed by hand).
"""

from __future__ import annotations

import hashlib
import os

HERE = os.path.dirname(os.path.abspath(__file__))
HELPERS = ("kernel_parts.py", "history_blocks.py")  # the modules whose code is compiled into the loops
DEPENDENT = frozenset(os.path.join(HERE, name) for name in ("kernel.py", "ensemble_kernel.py", *HELPERS))


def _helpers_stamp() -> str:
    digest = hashlib.sha256()
    for name in HELPERS:
        with open(os.path.join(HERE, name), "rb") as source:
            digest.update(source.read())
    return digest.hexdigest()


def _register() -> None:
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba without the module: default caching
        return
    base = getattr(caching, "_CacheLocator", None)
    impl = getattr(caching, "CacheImpl", getattr(caching, "_CacheImpl", None))
    if base is None or impl is None or not isinstance(getattr(impl, "_locator_classes", None), list):
        return  # pragma: no cover - another numba layout: default caching
    if any(getattr(cls, "fpend_dependent", False) for cls in impl._locator_classes):
        return

    class DependentSourceLocator(base):
        """numba's own locator for the file, with the helper modules' hash in the stamp."""

        fpend_dependent = True

        def __init__(self, inner) -> None:
            self._inner = inner

        def ensure_cache_path(self) -> None:
            self._inner.ensure_cache_path()

        def get_cache_path(self) -> str:
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return (self._inner.get_source_stamp(), _helpers_stamp())

        def get_disambiguator(self) -> str:
            return self._inner.get_disambiguator()

        @classmethod
        def from_function(cls, py_func, py_file):
            if os.path.abspath(py_file) not in DEPENDENT:
                return None
            for other in impl._locator_classes:
                if other is cls:
                    continue
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner)
            return None

    impl._locator_classes.insert(0, DependentSourceLocator)


_register()
