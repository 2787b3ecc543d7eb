"""The package's shape: no import cycles, contact/ free of physics, GPU code kept aside.

The import graph is read from the source (every ``import`` and ``from ... import``,
at module level or inside functions), so a lazy import that closes a cycle counts.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

import grainsim

PACKAGE = Path(grainsim.__file__).resolve().parent


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def import_graph() -> dict[str, set[str]]:
    """Module -> the grainsim modules it imports (resolved to modules that exist)."""
    modules = _modules()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[:len(base) - (node.level - 1)]
                    stem = ".".join(base + ([node.module] if node.module else []))
                else:
                    stem = node.module or ""
                targets = [stem] + [f"{stem}.{a.name}" for a in node.names]
            for target in targets:
                if target in modules and target != name:
                    graph[name].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _is_package_init(name: str) -> bool:
    return _modules()[name].name == "__init__.py"


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    # A package's __init__ re-exporting its submodules is not a cycle of code.
    trimmed = {m: {t for t in ts if not (_is_package_init(t) and m.startswith(t + "."))}
               for m, ts in graph.items()}
    assert _cycles(trimmed) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize("floor, forbidden", [
    ("grainsim.contact", ("grainsim.physics", "grainsim.engine", "grainsim.simulation",
                          "grainsim.boundaries", "grainsim.sources", "grainsim.sinks")),
    ("grainsim.physics", ("grainsim.engine", "grainsim.simulation", "grainsim.gpu")),
    ("grainsim.engine", ("grainsim.gpu", "grainsim.simulation", "grainsim.io")),
    ("grainsim.base", ("grainsim.engine", "grainsim.boundaries", "grainsim.sinks",
                       "grainsim.sources", "grainsim.physics", "grainsim.simulation",
                       "grainsim.io", "grainsim.gpu")),
    ("grainsim.boundaries", ("grainsim.engine", "grainsim.simulation", "grainsim.io")),
    ("grainsim.sinks", ("grainsim.engine", "grainsim.simulation", "grainsim.io")),
    ("grainsim.sources", ("grainsim.engine", "grainsim.simulation", "grainsim.io")),
    ("grainsim.gpu", ("grainsim.simulation",)),
])
def test_layers_import_only_downwards(floor, forbidden):
    graph = import_graph()
    bad = sorted((m, t) for m, ts in graph.items() if m == floor or m.startswith(floor + ".")
                 for t in ts if any(t == f or t.startswith(f + ".") for f in forbidden))
    assert bad == []


def test_only_the_facade_and_the_engine_touch_private_state_of_a_simulation():
    """Nothing outside simulation.py reaches ``sim._...`` (``sim.engine`` is the door)."""
    offenders = []
    roots = [PACKAGE, PACKAGE.parent / "tests", PACKAGE.parent / "benchmarks",
             PACKAGE.parent / "validation"]
    for root in roots:
        for path in root.rglob("*.py"):
            if path.name in ("simulation.py", "test_architecture.py"):
                continue
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Attribute) and node.attr.startswith("_") and \
                        not node.attr.startswith("__") and isinstance(node.value, ast.Name) \
                        and node.value.id in ("sim", "simulation", "again", "still"):
                    offenders.append(f"{path.name}:{node.lineno} {node.value.id}.{node.attr}")
    assert offenders == []


def test_simulation_stays_a_thin_facade():
    source = inspect.getsource(grainsim.simulation)
    assert len(source.splitlines()) <= 600


def test_the_constructor_signature_shows_the_documented_defaults():
    from grainsim.engine.options import DEFAULTS

    params = inspect.signature(grainsim.Simulation.__init__).parameters
    shown = {name: (None if p.default is inspect.Parameter.empty else p.default)
             for name, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY}
    assert shown == DEFAULTS
