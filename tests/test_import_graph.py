"""No import cycle among the modules of ``sqp_tube`` and ``solvers``.

The graph is built statically from the sources (``ast``): an edge ``a → b`` for
every ``import`` / ``from … import`` in module ``a`` that names module ``b`` of the
two packages (``from pkg import name`` counts as an import of ``pkg.name`` if that
is a module, else of ``pkg``). Imports at module level and inside functions both
count — a lazy import defers a cycle, it does not remove it; only imports under
``if TYPE_CHECKING:`` are left out (they never run). The implicit import of a
parent package (``import a.b`` runs ``a/__init__``) is not an edge.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sqp_tube", "solvers")


def module_files() -> dict[str, Path]:
    """Module name → source file, for every module of the packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _resolve(name: str, modules) -> str | None:
    """The longest prefix of the dotted ``name`` that is one of ``modules``."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def _is_type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports_of(module: str, path: Path, modules) -> set[str]:
    """The package modules that ``module`` imports anywhere in its source."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    stack: list[ast.AST] = [ast.parse(path.read_text(encoding="utf-8"))]
    while stack:
        node = stack.pop()
        for child in ast.iter_child_nodes(node):
            if _is_type_checking(child):
                continue
            if isinstance(child, ast.Import):
                out |= {m for a in child.names if (m := _resolve(a.name, modules))}
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")[: len(package.split(".")) - child.level + 1]
                    source = ".".join(base + ([child.module] if child.module else []))
                else:
                    source = child.module or ""
                for a in child.names:
                    target = _resolve(f"{source}.{a.name}", modules) if a.name != "*" else None
                    if target is None:
                        target = _resolve(source, modules)
                    if target:
                        out.add(target)
            stack.append(child)
    out.discard(module)
    return out


def import_graph() -> dict[str, set[str]]:
    modules = module_files()
    return {m: imports_of(m, p, modules) for m, p in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of nodes (first = last), or None."""
    colour = dict.fromkeys(graph, 0)  # 0 new, 1 on the path, 2 done
    path: list[str] = []

    def visit(v: str) -> list[str] | None:
        colour[v] = 1
        path.append(v)
        for w in sorted(graph[v]):
            if colour[w] == 1:
                return path[path.index(w) :] + [w]
            if colour[w] == 0 and (cycle := visit(w)):
                return cycle
        path.pop()
        colour[v] = 2
        return None

    for v in sorted(graph):
        if colour[v] == 0 and (cycle := visit(v)):
            return cycle
    return None


def test_the_graph_sees_the_imports():
    graph = import_graph()
    assert len(graph) > 60
    assert {"sqp_tube.controller", "sqp_tube.control_base", "sqp_tube.registry", "solvers"} <= set(graph)
    assert "sqp_tube.control_base" in graph["sqp_tube.controller"]  # from … import at module level
    assert "sqp_tube.baselines.mpc1" in graph["sqp_tube.registry"]  # inside a function
    assert "solvers" in graph["sqp_tube.ocp.norms"]  # a plain ``import solvers`` in a function
    assert "sqp_tube.paths.base" in graph["sqp_tube.paths.waypoints"]


@pytest.mark.parametrize(
    ("graph", "has_cycle"),
    [({"a": {"b"}, "b": {"c"}, "c": {"a"}}, True), ({"a": {"b", "c"}, "b": {"c"}, "c": set()}, False)],
)
def test_find_cycle_finds_cycles_and_only_cycles(graph, has_cycle):
    cycle = find_cycle(graph)
    assert (cycle is not None) == has_cycle
    if cycle:
        assert cycle[0] == cycle[-1] and all(b in graph[a] for a, b in zip(cycle, cycle[1:], strict=False))


def test_no_import_cycle_among_the_modules():
    assert find_cycle(import_graph()) is None
