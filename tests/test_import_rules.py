"""The layering of the package, read from its source: nothing outside ``cli/`` imports
``selseg.cli``; ``evaluation/`` and ``model/`` import nothing from ``training/``; no module
imports itself through other modules."""

import ast
from pathlib import Path

import selseg

PACKAGE = Path(selseg.__file__).parent


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every selseg module ``path`` imports, at the top or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("selseg")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("selseg") and node.level == 0:
            found.add(node.module)
    return found


GRAPH = {module_name(p): imports_of(p) for p in PACKAGE.rglob("*.py")}


def resolve(name: str) -> str:
    """An imported name as a module of the graph (``from selseg.api import train`` -> selseg.api)."""
    while name not in GRAPH and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


def test_the_graph_is_read_from_the_package():
    assert "selseg.cli.main" in GRAPH and "selseg.cli.evaluate" in GRAPH["selseg.cli.main"]
    assert len(GRAPH) > 60


def test_nothing_outside_cli_imports_the_cli():
    offenders = {m: sorted(i for i in deps if i.startswith("selseg.cli")) for m, deps in GRAPH.items()
                 if not m.startswith("selseg.cli")}
    assert {m: d for m, d in offenders.items() if d} == {}


def test_evaluation_and_model_import_nothing_from_training():
    for layer in ("selseg.evaluation", "selseg.model"):
        offenders = {m: sorted(i for i in deps if i.startswith("selseg.training")) for m, deps in GRAPH.items()
                     if m.startswith(layer)}
        assert {m: d for m, d in offenders.items() if d} == {}, layer


def find_cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    cycles, state = [], {}

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = "done"

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    return cycles


def test_the_cycle_finder_finds_cycles():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []


def test_no_import_cycles():
    """Edges to a package's ``__init__`` that re-exports are edges to that package; the root
    package (which re-exports the public API) is left out, as every module's parent."""
    edges = {m: {resolve(i) for i in deps} - {"selseg", m} for m, deps in GRAPH.items() if m != "selseg"}
    assert find_cycles(edges) == []
