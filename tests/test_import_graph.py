"""The import graph of rt, sim, hil and activebelt: no cycles, the layers rt <- sim <- hil <- activebelt,
the rooms of sim in their order, and no private name used outside its module.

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
#: the rooms of sim, lowest first: a module may import its own room and those before it
#: (docs/REFERENCE.md, "Map of the packages"); _generated and params hold code and data of the model
SIM_ROOMS = ("common", "model", "devices", "injury", "crash", "loop", "design", "analysis", "codegen")
SIM_ROOM_OF = {"_generated": "model", "params": "model"}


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
    text = ("import numpy\nfrom . import controller\nfrom ..injury import metrics\n"
            "from ..model.plant import X\n"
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


def _sim_room(module: str) -> str | None:
    """The room of a sim module (``sim.loop.closed_loop`` -> ``loop``); None for the package itself."""
    parts = module.split(".")
    if parts[0] != "sim" or len(parts) < 2:
        return None
    return SIM_ROOM_OF.get(parts[1], parts[1])


def test_every_sim_module_lives_in_a_room():
    loose = [m for m in map(_module_name, source_files())
             if m.startswith("sim.") and _sim_room(m) not in SIM_ROOMS]
    assert not loose, f"sim modules outside the rooms {', '.join(SIM_ROOMS)}: {', '.join(sorted(loose))}"


def test_sim_rooms_import_only_their_own_room_and_those_before_it():
    rank = {r: k for k, r in enumerate(SIM_ROOMS)}
    bad = [f"{i.where}: {i.source} ({_sim_room(i.source)}) imports {i.target} ({_sim_room(i.target)})"
           for i in all_imports() if i.kind != "string"
           and _sim_room(i.source) in rank and _sim_room(i.target) in rank
           and rank[_sim_room(i.target)] > rank[_sim_room(i.source)]]
    assert not bad, ("imports against the order of sim's rooms " + " < ".join(SIM_ROOMS) + ":\n"
                     + "\n".join(bad))


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(path: Path, text: str | None = None) -> list[str]:
    """Every use in ``path`` of another project module's private (``_``) name: ``from m import _x``, and
    ``m._x`` where ``m`` is bound to a project module by an import."""
    module = _module_name(path)
    rel = path.relative_to(ROOT)
    tree = ast.parse(path.read_text(encoding="utf-8") if text is None else text, filename=str(rel))
    bound: dict[str, str] = {}  # local name -> project module it is bound to
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _internal(a.name):
                    bound[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and _internal(node.module or ""):
            for a in node.names:
                full = f"{node.module}.{a.name}"
                if full in known_modules():
                    bound[a.asname or a.name] = full
                elif _private(a.name) and node.module != module:
                    out.append(f"{rel}:{node.lineno}: from {node.module} import {a.name}")
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound
                and _private(node.attr) and bound[node.value.id] != module):
            out.append(f"{rel}:{node.lineno}: {bound[node.value.id]}.{node.attr}")
    return out


def test_the_private_name_reader_sees_both_forms():
    text = ("from rt.codec import _raw, encode\nfrom sim.codegen import c_firmware as cf\nimport rt.core\n"
            "x = cf._Out, cf.CCore, rt._private, c_firmware._not_bound\nclass A:\n    _fields_ = 1\n"
            "    def __init__(self):\n        self._y = rt.__name__\n")
    found = private_uses(ROOT / "sim" / "codegen" / "c_main.py", text)
    assert [f.split(": ", 1)[1] for f in found] == [
        "from rt.codec import _raw", "sim.codegen.c_firmware._Out", "rt._private"]


def test_no_private_names_used_across_modules():
    """A name with a leading underscore is its module's own: another module that needs it needs a
    public name (tests may reach into internals; the packages may not)."""
    bad = [u for p in source_files() for u in private_uses(p)]
    assert not bad, "private names used outside their module:\n" + "\n".join(bad)


def test_pyproject_lists_every_package_and_no_other():
    """A room added or moved without its line in pyproject.toml would be missing from an installed
    (non-editable) copy; a stale line would break the build."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {_module_name(p.parent / "__init__.py") for pkg in PACKAGES
             for p in (ROOT / pkg).rglob("__init__.py")} | {"can_dbc"}
    assert listed == found, f"missing: {sorted(found - listed)}; not packages: {sorted(listed - found)}"
