"""Package attributes loaded on first use (PEP 562 module ``__getattr__``): a package names the
submodule each public name lives in, and importing the package does not import those submodules
(docs/ARCHITECTURE.md, "Start-up": the Laplace and series solvers pull scipy)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_attributes(package: str, namespace: dict[str, Any], table: Mapping[str, str]) -> Callable[[str], Any]:
    """The ``__getattr__`` of ``package`` (its ``globals()`` as ``namespace``): ``table`` maps a
    name to the submodule that defines it. Loading a submodule binds every name it serves at once:
    importing ``package.solve`` sets the package attribute ``solve`` to that submodule, and the
    function of that name must replace it."""

    def __getattr__(name: str) -> Any:
        if name not in table:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = importlib.import_module(f"{package}.{table[name]}")
        namespace.update({key: getattr(module, key) for key, source in table.items() if source == table[name]})
        return namespace[name]

    return __getattr__
