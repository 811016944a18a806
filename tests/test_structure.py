"""The shape of the code (docs/ARCHITECTURE.md): small back-end modules and no import cycles.

Imports are read from the source with ``ast``, so nothing is imported: an import at module level
(also in a class body, a ``try`` or an ``if`` other than ``if TYPE_CHECKING:``) runs when the
module is imported; an import inside a function runs later and is not counted by the module-level
check. Importing ``a.b.c`` also runs the packages ``a`` and ``a.b``, so a module depends on the
packages of what it imports (except the packages it is itself inside, which are already running).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "fpend"
BACKEND_LINES_MAX = 550


def module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every module of fpend."""
    modules = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_nodes(body: list[ast.stmt], in_functions: bool) -> list[ast.Import | ast.ImportFrom]:
    """The import statements of ``body`` that run when it runs (and, if asked, those in functions)."""
    found: list[ast.Import | ast.ImportFrom] = []
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if in_functions:
                found += _import_nodes(node.body, in_functions)
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                found += _import_nodes(node.body, in_functions)
            found += _import_nodes(node.orelse, in_functions)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)):
                found += _import_nodes(block, in_functions)
        elif isinstance(node, (ast.With, ast.ClassDef, ast.For, ast.While)):
            found += _import_nodes(node.body, in_functions)
    return found


def _packages(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


def imports_of(name: str, path: Path, modules: dict[str, Path], in_functions: bool = False) -> set[str]:
    """The fpend modules that importing ``name`` runs (directly)."""
    is_package = path.name == "__init__.py"
    own_package = name if is_package else name.rpartition(".")[0]
    targets: set[str] = set()
    for node in _import_nodes(ast.parse(path.read_text(encoding="utf-8")).body, in_functions):
        if isinstance(node, ast.Import):
            wanted = [alias.name for alias in node.names]
        else:
            if node.level:
                base = own_package.split(".")
                base = base[: len(base) - (node.level - 1)]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module or ""
            wanted = [f"{origin}.{alias.name}" if f"{origin}.{alias.name}" in modules else origin
                      for alias in node.names]
        for target in wanted:
            while target and target not in modules:  # `import fpend.x.y` of a name: its module
                target = target.rpartition(".")[0]
            if not target.startswith("fpend"):
                continue
            running = set(_packages(name)) | {name}
            targets |= {t for t in (*_packages(target), target) if t not in running and t in modules}
    return targets


def import_graph(in_functions: bool = False) -> dict[str, set[str]]:
    modules = module_files()
    return {name: imports_of(name, path, modules, in_functions) for name, path in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1 or node in graph.get(node, ()):
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_the_graph_sees_imports() -> None:
    """The reader finds imports of every form (so that the checks below can fail)."""
    graph = import_graph()
    assert "fpend.config" in graph["fpend.api"]  # from .config import ...
    assert "fpend.backends.grid" in graph["fpend.backends.step_plan"]  # from .grid import (...)
    assert "fpend.outputs" in graph["fpend.hdf5.output_file"]  # from fpend import outputs
    assert "fpend.backends.kernel" in graph["fpend.backends.compiled"]  # from . import kernel
    assert "fpend.backends" in graph["fpend.api"]  # the package of fpend.backends.timestep runs too
    assert "fpend.backends.compiled" not in graph["fpend.backends.timestep"]  # imported in a function only
    assert "fpend.backends.compiled" in import_graph(in_functions=True)["fpend.backends.timestep"]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle_at_module_level() -> None:
    assert cycles(import_graph()) == []


def test_compiled_loop_and_python_stepper_do_not_import_each_other() -> None:
    """The shared step plan lives below both (backends/step_plan.py), so neither imports the
    other at module level, and the compiled loop never imports the Python stepper at all."""
    graph = import_graph(in_functions=True)
    assert "fpend.backends.timestep" not in graph["fpend.backends.compiled"]
    assert "fpend.backends.step_plan" in graph["fpend.backends.compiled"]
    assert "fpend.backends.step_plan" in graph["fpend.backends.timestep"]


@pytest.mark.parametrize("path", sorted((PACKAGE / "backends").rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_backend_modules_are_small(path: Path) -> None:
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines <= BACKEND_LINES_MAX, f"{path.relative_to(PACKAGE.parent)}: {lines} lines"
