"""The import graph of rt, sim, hil and activebelt: no cycles, and the layers rt <- sim <- hil <- activebelt.

Read with the standard ``ast`` module only (nothing is imported): every ``import`` and ``from ...
import`` of every file, at module level and inside functions (and under ``TYPE_CHECKING``),
relative imports resolved against the file's package. ``from pkg import name`` is an import of
``pkg.name`` when that is a module (a file) and of ``pkg`` otherwise. Importing a module is not
counted as importing its parent packages. Generated code (``_generated``) is not read, but it is a
module that others may import.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rt", "sim", "hil", "activebelt")
SKIP_DIR = "_generated"
# what each package must not import (top-level names), docs/ARCHITECTURE.md
FORBIDDEN = {
    "rt": {"sim", "hil", "activebelt", "can", "cantools"},
    "sim": {"hil", "activebelt"},
    "hil": {"activebelt"},
    "activebelt": set(),
}


@dataclass(frozen=True)
class Import:
    source: str  # importing module
    target: str  # imported module (dotted)
    where: str  # file:line
    kind: str  # "import", "from" or "string" (importlib.import_module / __import__ with a literal)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def known_modules() -> frozenset[str]:
    """Every module and package of the four packages, generated ones included."""
    return frozenset(_module_name(p) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def source_files() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py") if SKIP_DIR not in p.parts)


def _package_of(path: Path, module: str) -> list[str]:
    """The package a relative import in ``path`` starts from (a package's __init__ is its own)."""
    parts = module.split(".")
    return parts if path.name == "__init__.py" else parts[:-1]


def _string_import(node: ast.Call) -> str | None:
    """The literal module name of ``importlib.import_module("x")`` / ``__import__("x")``; ``"<dynamic>"``
    for a computed one; None for any other call."""
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else (f.id if isinstance(f, ast.Name) else "")
    if name not in ("import_module", "__import__") or not node.args:
        return None
    arg = node.args[0]
    return arg.value if isinstance(arg, ast.Constant) and isinstance(arg.value, str) else "<dynamic>"


def imports_of(path: Path, text: str | None = None) -> list[Import]:
    """Every import in the file ``path`` of the tree (or in ``text`` as if it were that file)."""
    module = _module_name(path)
    rel = path.relative_to(ROOT)
    tree = ast.parse(path.read_text(encoding="utf-8") if text is None else text, filename=str(rel))
    out: list[Import] = []
    for node in ast.walk(tree):
        where = f"{rel}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.Import):
            out.extend(Import(module, a.name, where, "import") for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = _package_of(path, module)
                up = node.level - 1
                if up > len(pkg) - 1:
                    raise AssertionError(f"{where}: relative import beyond the top-level package")
                base_parts = pkg[: len(pkg) - up] + (node.module.split(".") if node.module else [])
                base = ".".join(base_parts)
            else:
                base = node.module or ""
            for a in node.names:
                sub = f"{base}.{a.name}"
                target = sub if a.name != "*" and sub in known_modules() else base
                out.append(Import(module, target, where, "from"))
        elif isinstance(node, ast.Call):
            name = _string_import(node)
            if name is not None:
                out.append(Import(module, name, where, "string"))
    return out


@cache
def all_imports() -> tuple[Import, ...]:
    return tuple(i for p in source_files() for i in imports_of(p))


def _internal(name: str) -> bool:
    return name.split(".")[0] in PACKAGES


def graph() -> dict[str, dict[str, str]]:
    """module -> {imported internal module: where (first occurrence)}, self-imports left out."""
    g: dict[str, dict[str, str]] = {m: {} for m in map(_module_name, source_files())}
    for i in all_imports():
        if i.kind != "string" and _internal(i.target) and i.target != i.source:
            g[i.source].setdefault(i.target, i.where)
    return g


def strongly_connected(g: dict[str, dict[str, str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module (iterative: no recursion limit)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    comps: list[list[str]] = []
    counter = 0
    for root in sorted(g):
        if root in index:
            continue
        work = [(root, iter(sorted(g.get(root, {}))))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(g.get(w, {})))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        comps.append(sorted(comp))
    return comps


def a_cycle(g: dict[str, dict[str, str]], comp: list[str]) -> list[str]:
    """One shortest cycle through the first module of a component: [m0, m1, ..., m0]."""
    members, start = set(comp), comp[0]
    prev: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(g.get(v, {})):
                if w not in members:
                    continue
                if w == start:  # close the cycle: walk back from v to the start
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    return [*reversed(path), start]
                if w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {start} in {comp}")


def _describe(g: dict[str, dict[str, str]], cycle: list[str]) -> str:
    hops = [f"{a} -> {b} ({g[a][b]})" for a, b in zip(cycle, cycle[1:], strict=False)]
    return "; ".join(hops)


# --------------------------------------------------------------------------------------------- tests


def test_the_graph_sees_every_kind_of_import():
    """The reader on made-up text: module level, in a function, relative, from-package-import-module."""
    text = ("import numpy\nfrom . import controller\nfrom ..injury import metrics\nfrom ..model.plant import X\n"
            "from sim.codegen import frames, write_or_check\n"
            "def f():\n    import hil.bus\n    import importlib\n"
            "    importlib.import_module('sim.analysis.plot')\n")
    # as if it were sim/design/observer.py: its package resolves the relative imports
    found = {(i.target, i.kind) for i in imports_of(ROOT / "sim" / "design" / "observer.py", text)}
    assert found == {("numpy", "import"), ("sim.design.controller", "from"), ("sim.injury.metrics", "from"),
                     ("sim.model.plant", "from"), ("sim.codegen.frames", "from"), ("sim.codegen", "from"),
                     ("hil.bus", "import"), ("importlib", "import"), ("sim.analysis.plot", "string")}
    g = {"a": {"b": "x:1"}, "b": {"c": "x:2"}, "c": {"a": "x:3", "d": "x:4"}, "d": {}}
    assert strongly_connected(g) == [["a", "b", "c"]]
    assert a_cycle(g, ["a", "b", "c"]) == ["a", "b", "c", "a"]


def test_no_import_cycles():
    g = graph()
    cycles = [f"{', '.join(comp)}; e.g. {_describe(g, a_cycle(g, comp))}" for comp in strongly_connected(g)]
    assert not cycles, "modules that import each other (module -> module (file:line)):\n" + "\n".join(cycles)


def test_layers_rt_sim_hil_activebelt():
    bad = [f"{i.where}: {i.source} imports {i.target}" for i in all_imports()
           if i.target.split(".")[0] in FORBIDDEN[i.source.split(".")[0]]]
    assert not bad, "imports against the layering rt <- sim <- hil <- activebelt:\n" + "\n".join(bad)


def test_no_string_imports_of_project_modules():
    """Imports by name string (importlib.import_module, __import__) hide dependencies from readers and
    from this test; none may name a project module, and none may be computed."""
    bad = [f"{i.where}: {i.source} imports {i.target!r} by string" for i in all_imports()
           if i.kind == "string" and (i.target == "<dynamic>" or _internal(i.target))]
    assert not bad, "\n".join(bad)


def test_every_project_import_names_an_existing_module():
    """A stale import (of a module moved or deleted) fails here, even inside a function never run."""
    bad = [f"{i.where}: {i.source} imports {i.target}, which is no module of {', '.join(PACKAGES)}"
           for i in all_imports()
           if i.kind != "string" and _internal(i.target) and i.target not in known_modules()]
    assert not bad, "\n".join(bad)
