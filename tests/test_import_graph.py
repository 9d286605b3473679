"""The house's layering, read from the source: planner <- fleet <- storage <- backend, and no import cycles
between the project's modules (counting imports under ``TYPE_CHECKING`` and inside functions too: a cycle
hidden from the interpreter is still two files that cannot change apart)."""

from __future__ import annotations

import ast
import functools
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planner", "fleet", "storage", "backend")
LAYER = {name: k for k, name in enumerate(PACKAGES)}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.cache
def import_graph() -> dict[str, set[str]]:
    """Project module -> the project modules it imports (``from a import b`` names ``a.b`` where that is one)."""
    files = {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [f"{node.module}.{a.name}" for a in node.names]
                targets = [t if t in files else node.module for t in targets]
            else:
                continue
            for target in targets:
                while target and target not in files:
                    target = target.rpartition(".")[0]
                if target and target != name and not name.startswith(target + "."):
                    graph[name].add(target)
    return graph


def test_no_module_imports_one_that_imports_it_back():
    try:
        TopologicalSorter(import_graph()).prepare()
    except CycleError as exc:
        pytest.fail("an import cycle: " + " -> ".join(exc.args[1]))


@pytest.mark.parametrize("package", PACKAGES)
def test_a_layer_imports_only_the_layers_below_it(package):
    graph = import_graph()
    upward = sorted(
        (a, b)
        for a, targets in graph.items()
        for b in targets
        if a.split(".")[0] == package and LAYER[b.split(".")[0]] > LAYER[package]
    )
    assert not upward, f"{package} imports a layer above it: {upward}"
