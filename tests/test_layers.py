"""The import graph of shared/, services/<stage>/ and deltaplan/: no cycles, no upward imports.

Every module is parsed with :mod:`ast` (nothing is imported or executed); every import statement
counts, at the top of a module, inside a function (a lazy import) or under ``if TYPE_CHECKING``.
The layers, lowest first (docs/architecture.md, "Layers"):

* ``shared`` imports nothing of ``services`` or ``deltaplan``;
* ``services.<stage>`` imports only ``shared`` and its own stage;
* ``deltaplan`` may import anything below it.

The violations that exist today are listed in :data:`KNOWN_UPWARD` and :data:`KNOWN_CYCLES`,
each with why, while they are being removed (issue 18): a new violation fails, and so does a
listed one that no longer occurs (the lists only shrink).
"""
from __future__ import annotations

import ast
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
ROOTS = ("shared", "services", "deltaplan")

#: (importer, imported) module pairs that break the layer rule today, with why.  Remove a line
#: when its import goes; never add one.
KNOWN_UPWARD: dict[tuple[str, str], str] = {}

#: Import cycles today (the sorted modules of each strongly connected component), with why.
KNOWN_CYCLES: dict[tuple[str, ...], str] = {
}


@dataclass(frozen=True)
class Import:
    """One import of ``target`` (a module of ours) by ``source``, at ``line`` of its file."""

    source: str
    target: str
    line: int
    lazy: bool          # inside a function


def module_files(repo: Path = REPO) -> dict[str, Path]:
    """Every module of the three roots: dotted name -> file (a package is its ``__init__``)."""
    out: dict[str, Path] = {}
    for root in ROOTS:
        for path in sorted((repo / root).rglob("*.py")):
            parts = list(path.relative_to(repo).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _resolve(name: str, modules: Iterable[str]) -> str | None:
    """The module of ours that ``name`` (a dotted import target) is, or is in; None if not ours."""
    known = set(modules)
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in known:
            return candidate
        parts.pop()
    return None


def imports_of(module: str, path: Path, modules: set[str]) -> list[Import]:
    """The imports of our modules in one file (syntax errors fail with the file named)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: list[Import] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            targets: list[str] = []
            if isinstance(child, ast.Import):
                targets = [alias.name for alias in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package.split(".")[: len(package.split(".")) - (child.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                # ``from a import b``: the module a.b if there is one, else a
                targets = [f"{base}.{alias.name}" for alias in child.names] or [base]
            seen: set[str] = set()             # ``from a import b, c``: one import of a
            for name in targets:
                target = _resolve(name, modules)
                if target is not None and target != module and target not in seen:
                    seen.add(target)
                    found.append(Import(module, target, child.lineno, lazy))
            visit(child, inner)

    visit(tree, False)
    return found


def import_graph(repo: Path = REPO) -> list[Import]:
    files = module_files(repo)
    names = set(files)
    return [imp for mod, path in files.items() for imp in imports_of(mod, path, names)]


def layer(module: str) -> tuple[str, str]:
    """``("shared", "")``, ``("services", "<stage>")`` or ``("deltaplan", "")``."""
    parts = module.split(".")
    return (parts[0], parts[1] if parts[0] == "services" and len(parts) > 1 else "")


def is_upward(source: str, target: str) -> bool:
    """Whether ``source`` may not import ``target`` under the layer rule."""
    (src_root, src_stage), (dst_root, dst_stage) = layer(source), layer(target)
    if src_root == "deltaplan" or dst_root == "shared":
        return False
    if src_root == "shared":
        return True                                  # shared imports only shared
    return dst_root != "services" or dst_stage != src_stage   # a stage: only its own


def upward_imports(graph: list[Import]) -> dict[tuple[str, str], list[Import]]:
    out: dict[tuple[str, str], list[Import]] = {}
    for imp in graph:
        if is_upward(imp.source, imp.target):
            out.setdefault((imp.source, imp.target), []).append(imp)
    return out


def cycles(graph: list[Import]) -> list[tuple[str, ...]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    edges: dict[str, set[str]] = {}
    for imp in graph:
        edges.setdefault(imp.source, set()).add(imp.target)
        edges.setdefault(imp.target, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[tuple[str, ...]] = []

    def strongconnect(v: str) -> None:     # recursion depth <= number of modules (~200)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                strongconnect(w)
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
                out.append(tuple(sorted(component)))

    for v in sorted(edges):
        if v not in index:
            strongconnect(v)
    return sorted(out)


def _where(imps: list[Import]) -> str:
    return ", ".join(f"line {i.line}{' (lazy)' if i.lazy else ''}" for i in imps)


# ------------------------------------------------------------------------------------ the tests

GRAPH = import_graph()


def test_the_graph_sees_every_module_and_lazy_imports():
    files = module_files()
    assert {"shared.bus", "shared.bus.config", "shared.registry", "deltaplan.cli"} <= set(files)
    assert any(layer(m)[0] == "services" and layer(m)[1] for m in files)
    edges = {(i.source, i.target) for i in GRAPH}
    assert ("shared.bus.session", "shared.bus.config") in edges           # a top-level import
    assert ("shared.bus", "shared.bus.router") in edges                   # the facade
    lazy = {(i.source, i.target) for i in GRAPH if i.lazy}
    assert ("shared.bus.pubsub", "shared.registry") in lazy                # inside subscribe()


def test_no_new_upward_import():
    found = upward_imports(GRAPH)
    new = {pair: imps for pair, imps in found.items() if pair not in KNOWN_UPWARD}
    assert not new, "upward imports (shared < services.<stage> < deltaplan):\n" + "\n".join(
        f"  {src} imports {dst} ({_where(imps)})" for (src, dst), imps in sorted(new.items()))


def test_every_known_upward_import_still_occurs():
    found = upward_imports(GRAPH)
    gone = sorted(pair for pair in KNOWN_UPWARD if pair not in found)
    assert not gone, "remove from KNOWN_UPWARD, they no longer occur: " + ", ".join(
        f"{src} -> {dst}" for src, dst in gone)


def test_no_new_import_cycle():
    new = [c for c in cycles(GRAPH) if c not in KNOWN_CYCLES]
    assert not new, "import cycles:\n" + "\n".join(f"  {' <-> '.join(c)}" for c in new)


def test_every_known_cycle_still_occurs():
    found = cycles(GRAPH)
    gone = [c for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"remove from KNOWN_CYCLES, they no longer occur: {gone}"


# ------------------------------------------------------------- the checker on made-up trees

def _tree(tmp_path: Path, files: dict[str, str]) -> list[Import]:
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    for root in ROOTS:
        (tmp_path / root).mkdir(exist_ok=True)
    return import_graph(tmp_path)


def test_the_checker_finds_an_upward_import_a_lazy_one_and_a_relative_one(tmp_path):
    graph = _tree(tmp_path, {
        "shared/__init__.py": "",
        "shared/low.py": "def f():\n    from deltaplan import cli\n",
        "services/__init__.py": "",
        "services/a/__init__.py": "",
        "services/a/core.py": "from . import util\nfrom ..b.core import g\nimport shared.low\n",
        "services/a/util.py": "",
        "services/b/__init__.py": "",
        "services/b/core.py": "def g():\n    pass\n",
        "deltaplan/__init__.py": "",
        "deltaplan/cli.py": "from services.a import core\nfrom shared import low\n",
    })
    assert sorted(upward_imports(graph)) == [("services.a.core", "services.b.core"),
                                             ("shared.low", "deltaplan.cli")]
    assert [i.lazy for i in graph if i.source == "shared.low"] == [True]
    assert ("services.a.core", "services.a.util") in {(i.source, i.target) for i in graph}
    # the lazy upward import closes a cycle: shared.low -> deltaplan.cli -> services.a.core
    assert cycles(graph) == [("deltaplan.cli", "services.a.core", "shared.low")]


def test_the_checker_finds_a_cycle_through_three_modules(tmp_path):
    graph = _tree(tmp_path, {
        "shared/__init__.py": "",
        "shared/a.py": "from shared import b\n",
        "shared/b.py": "import shared.c\n",
        "shared/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from shared.a import X\n",
        "shared/d.py": "from shared import a\n",
    })
    assert cycles(graph) == [("shared.a", "shared.b", "shared.c")]
    assert upward_imports(graph) == {}


@pytest.mark.parametrize("source, target, upward", [
    ("shared.bus", "shared.keys", False),
    ("shared.keys", "services.segmenter.points", True),
    ("shared.keys", "deltaplan.cli", True),
    ("services.console.api", "deltaplan.pipeline", True),
    ("services.timescaler.service", "services.segmenter.wire", True),
    ("services.timescaler.service", "services.timescaler.core", False),
    ("services.timescaler.service", "shared.trajectory", False),
    ("services.timescaler.service", "services", True),
    ("deltaplan.cli", "services.kinematics.core", False),
])
def test_the_layer_rule(source, target, upward):
    assert is_upward(source, target) is upward
