"""The code base's shape: no import cycle among the project's modules, no oversized module.

docs/architecture.md describes the layers these tests keep honest.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# Source folders and the import name each installs as (pyproject's package-dir).
PACKAGES = {
    "mcabench": "mcabench",
    "algorithms": "mcabench.algorithms",
    "scenarios": "mcabench.scenarios",
}

MAX_LINES = 500
LONG_MODULE_REASON = "over 500 lines because"
"""A module may be longer when its docstring says why, with these words."""


def _modules() -> dict[str, Path]:
    mods = {}
    for folder, package in PACKAGES.items():
        for path in (ROOT / folder).rglob("*.py"):
            parts = [p for p in path.relative_to(ROOT / folder).with_suffix("").parts]
            parts = [p for p in parts if p != "__init__"]
            mods[".".join([package, *parts])] = path
    return mods


def _under_type_checking(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> bool:
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return True
    return False


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports, top-level and inside functions alike
    (a lazy import is still a dependency); imports for type checking only are left out."""
    mods = _modules()

    def resolve(name: str) -> str | None:
        while name:
            if name in mods:
                return name
            name = name.rpartition(".")[0]
        return None

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        parents = {c: p for p in ast.walk(tree) for c in ast.iter_child_nodes(p)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = ".".join([*anchor, base] if base else anchor)
                # `from pkg import sub` imports the submodule when there is one.
                names = [f"{base}.{a.name}" for a in node.names] + [base]
            else:
                continue
            if _under_type_checking(node, parents):
                continue
            for name in names:
                target = resolve(name)
                if target is not None and target != mod:
                    graph[mod].add(target)
                    break
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_among_the_projects_modules() -> None:
    graph = import_graph()
    assert "mcabench.board" in graph and "mcabench.executors.process" in graph
    assert cycles(graph) == []


def test_the_framework_imports_no_algorithm_and_no_scenario() -> None:
    graph = import_graph()
    for mod, targets in graph.items():
        if mod.startswith(("mcabench.algorithms", "mcabench.scenarios")):
            continue
        bad = {t for t in targets if t.startswith(("mcabench.algorithms", "mcabench.scenarios"))}
        assert not bad, f"{mod} imports {sorted(bad)}"


def test_executors_know_nothing_of_boards() -> None:
    graph = import_graph()
    for mod in (m for m in graph if m.startswith("mcabench.executors")):
        assert all(t.startswith("mcabench.executors") for t in graph[mod]), (mod, graph[mod])


@pytest.mark.parametrize("mod", sorted(_modules()))
def test_no_module_over_500_lines_without_a_reason(mod: str) -> None:
    path = _modules()[mod]
    text = path.read_text(encoding="utf-8")
    lines = len(text.splitlines())
    if lines <= MAX_LINES:
        return
    doc = ast.get_docstring(ast.parse(text)) or ""
    assert LONG_MODULE_REASON in doc, (
        f"{path.relative_to(ROOT)} has {lines} lines: split it, or say at its top why not "
        f"('{LONG_MODULE_REASON} ...')"
    )


def _documented_layers() -> dict[str, int]:
    """Framework module (or package) -> its layer, from docs/architecture.md's table."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    layers = {}
    for number, cells in re.findall(r"^\| (\d+)\. [^|]+\| ([^|]+) \|", text, flags=re.M):
        for name in re.findall(r"`([a-z_]+)/?`", cells):
            layers[name] = int(number)
    return layers


def test_framework_modules_import_only_their_layer_and_below() -> None:
    layers = _documented_layers()
    assert layers["cli"] > layers["board"] > layers["leaderboard"] > layers["tasks"]
    assert layers["tasks"] > layers["executors"] > layers["runner"] > layers["types"]

    def layer(module: str) -> int | None:
        parts = module.split(".")
        if parts[0] != "mcabench" or len(parts) < 2 or parts[1] in ("algorithms", "scenarios"):
            return None
        if parts[1] == "__main__":
            return max(layers.values())
        assert parts[1] in layers, f"docs/architecture.md does not place mcabench.{parts[1]}"
        return layers[parts[1]]

    for module, targets in import_graph().items():
        own = layer(module)
        if own is None:
            continue
        for target in targets:
            other = layer(target)
            assert other is None or other <= own, f"{module} (layer {own}) imports {target}"
