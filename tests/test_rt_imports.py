"""rt (the firmware core) depends on numpy, the standard library and itself only (docs/ARCHITECTURE.md).

Checked twice: statically, by parsing every rt/**/*.py for import statements (also ones inside
functions and ``importlib``/``__import__`` calls with a literal name), and dynamically, by importing
every rt module in a fresh interpreter and looking at what ended up in ``sys.modules``.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

RT = Path(__file__).resolve().parents[1] / "rt"
ALLOWED = {"numpy", "rt"}
FORBIDDEN = {"scipy", "control", "sim", "hil", "can", "cantools", "filterpy", "sympy", "matplotlib"}


def _imports(tree: ast.AST):
    """(line, top-level module name) of every absolute import in the tree."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                yield node.lineno, node.module.split(".")[0]
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else (f.id if isinstance(f, ast.Name) else "")
            if name in ("import_module", "__import__") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    yield node.lineno, arg.value.split(".")[0]
                else:
                    yield node.lineno, "<dynamic import>"


def test_rt_sources_import_only_numpy_stdlib_and_rt():
    files = sorted(RT.rglob("*.py"))
    assert len(files) >= 7  # the check must see the core's modules
    bad = []
    for p in files:
        for line, mod in _imports(ast.parse(p.read_text(encoding="utf-8"), filename=str(p))):
            if mod not in ALLOWED and mod not in sys.stdlib_module_names:
                bad.append(f"{p.relative_to(RT.parent)}:{line} imports {mod}")
    assert not bad, "\n".join(bad)


def test_the_static_check_catches_a_bad_import():
    src = "import os\nfrom scipy import linalg\ndef f():\n    import cantools\n    __import__('sim.x')\n"
    mods = {m for _, m in _imports(ast.parse(src))}
    assert {"scipy", "cantools", "sim"} <= mods


_PROBE = """
import importlib, json, pkgutil, sys
import rt
names = ["rt"] + [m.name for m in pkgutil.walk_packages(rt.__path__, "rt.")]
for n in names:
    importlib.import_module(n)
print(json.dumps({"imported": names, "modules": sorted(sys.modules)}))
"""


def test_importing_rt_loads_no_forbidden_package():
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True,
                         cwd=RT.parent)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert {"rt.config", "rt.core", "rt.observer", "rt.controller", "rt.reference", "rt.state_machine",
            "rt.timing"} <= set(res["imported"])
    tops = {m.split(".")[0] for m in res["modules"]}
    assert not tops & FORBIDDEN, tops & FORBIDDEN
    # anything else must be stdlib, numpy, rt, or interpreter/site plumbing (editable-install hooks)
    odd = {t for t in tops if t not in sys.stdlib_module_names and t not in ALLOWED
           and not t.startswith("_") and t not in ("cython_runtime", "sitecustomize", "usercustomize")}
    assert not odd, odd
