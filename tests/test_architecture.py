"""The layering of docs/architecture.md ("The layers"), enforced: the import-linter contracts and
no module-level cycle.

The contracts live in ``pyproject.toml`` (``[tool.importlinter]``); ``docs/architecture.md``
describes them. One of them (``acyclic_siblings``) keeps the modules of every package free of
import cycles, counting every import (inside functions and under ``if TYPE_CHECKING`` too). The
cycle check here reads every module's top-level imports only, which is what runs when a module
is imported, across packages as well.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from package_imports import uascma_imports

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"


def test_import_linter_contracts_are_kept():
    lint = Path(sys.executable).with_name("lint-imports")
    assert lint.exists(), "import-linter is in the test extra (pip install -e '.[test]')"
    out = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert " 0 broken" in out.stdout  # every contract of pyproject.toml was checked and kept
    # the contract against cycles inside a package is one of them
    assert "no import cycle between the modules of a package KEPT" in " ".join(out.stdout.split())


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_level_graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in (SRC / "uascma").rglob("*.py")}
    modules = set(files)
    return {m: uascma_imports(p, modules, top_level_only=True) - {m} for m, p in files.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (a list of nodes, first == last), or None (iterative DFS)."""
    state: dict[str, int] = {}
    for start in sorted(graph):
        if state.get(start):
            continue
        stack = [(start, iter(sorted(graph[start])))]
        path = [start]
        state[start] = 1
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                state[node] = 2
                stack.pop()
                path.pop()
            elif state.get(child) == 1:
                return [*path[path.index(child):], child]
            elif not state.get(child):
                state[child] = 1
                path.append(child)
                stack.append((child, iter(sorted(graph.get(child, ())))))
    return None


def test_find_cycle_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_no_import_cycle_at_module_level():
    graph = module_level_graph()
    assert len(graph) > 100  # the whole package was read
    assert find_cycle(graph) is None, f"module-level import cycle: {find_cycle(graph)}"
