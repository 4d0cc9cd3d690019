"""The import graph of ``jaxloc`` and ``experiments``: no cycles, arrows one way.

The graph is read from the source (every ``import`` statement, including those inside
functions, since a lazy import only hides a cycle), so the test needs no imports of its
own and runs in milliseconds.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("jaxloc", "experiments")


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, pathlib.Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            found[_module_name(path)] = path
    return found


def _imported(module: str, path: pathlib.Path, known: set[str]) -> set[str]:
    """The project modules that ``module`` imports.

    ``from package import name`` points at ``package.name`` when that is a module, else at
    ``package`` (a name re-exported by its ``__init__``). Parent packages that Python
    imports on the way are not edges: they are not a dependency the code chose.
    """
    is_package = path.name == "__init__.py"
    targets = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            for alias in node.names:
                candidate = f"{source}.{alias.name}"
                targets.add(candidate if candidate in known else source)
    return {t for t in targets if t in known and t != module}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = _modules()
    known = set(modules)
    return {name: _imported(name, path, known) for name, path in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on_stack, components = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph.get(node, ())):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return components


def _package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """Modules collapsed to their package (``jaxloc.filters``, ``experiments.bench``, ...)."""

    def package(name: str) -> str:
        parts = name.split(".")
        return ".".join(parts[:2]) if (ROOT / "/".join(parts[:2])).is_dir() else name

    collapsed: dict[str, set[str]] = {}
    for source, targets in graph.items():
        edges = collapsed.setdefault(package(source), set())
        edges.update(package(t) for t in targets if package(t) != package(source))
    return collapsed


def test_finder_sees_a_cycle():
    """The cycle finder itself: a two-module loop and a three-module loop are found."""
    toy = {"a": {"b"}, "b": {"a"}, "c": {"d"}, "d": {"e"}, "e": {"c"}, "f": {"a"}}
    assert _cycles(toy) == [["a", "b"], ["c", "d", "e"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_relative_and_reexported_imports_are_edges(tmp_path):
    source = tmp_path / "mod.py"
    source.write_text("from . import b\nfrom .c import thing\nfrom pkg import d\n")
    known = {"pkg", "pkg.b", "pkg.c", "pkg.d", "pkg.mod"}
    assert _imported("pkg.mod", source, known) == {"pkg.b", "pkg.c", "pkg.d"}


def test_no_module_cycles(graph):
    assert _cycles(graph) == []


def test_no_package_cycles(graph):
    assert _cycles(_package_graph(graph)) == []


def test_library_never_imports_experiments(graph):
    offenders = {
        source: sorted(t for t in targets if t.startswith("experiments"))
        for source, targets in graph.items()
        if source.startswith("jaxloc")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_geometry_imports_nothing_of_jaxloc(graph):
    assert graph["jaxloc.geometry"] == set()


@pytest.mark.parametrize("forbidden", ["hydra", "omegaconf", "matplotlib", "tqdm"])
def test_library_imports_no_experiment_dependency_at_module_level(forbidden):
    """``import jaxloc`` needs only the core dependencies: hydra, matplotlib and tqdm are
    the ``experiments`` extra's (``jaxloc.plotting`` is the one module allowed matplotlib,
    and a progress bar may import tqdm inside the function that draws it)."""
    offenders = []
    for path in sorted((ROOT / "jaxloc").rglob("*.py")):
        if path.name == "plotting.py" and forbidden == "matplotlib":
            continue
        for node in ast.parse(path.read_text()).body:
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module or ""]
            if any(n == forbidden or n.startswith(forbidden + ".") for n in names):
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []
