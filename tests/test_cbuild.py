"""``sim.common.cbuild``: the one compiler lookup (``$CC``), cache and artefact name of every C build.

A missing or failing compiler is one line naming what CC said; a warm cache needs no compiler; the
artefact's name follows its sources, compile order and flags; the install leaves no temporary files;
and no other module of the project looks a compiler up or runs one itself.
"""

from __future__ import annotations

import ctypes
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rt.errors import InputError
from sim.common import cbuild

REPO = Path(__file__).resolve().parents[1]
ACTIVEBELT = Path(sys.executable).parent / "activebelt"
SOURCE = {"answer.c": "#include \"answer.h\"\nint ab_answer(void) { return ANSWER; }\n",
          "answer.h": "#define ANSWER 42\n"}
PROGRAM = {"main.c": "#include <stdio.h>\nint main(void) { printf(\"%d\\n\", VALUE); return 0; }\n"}


needs_cc = pytest.mark.skipif(not cbuild.have_compiler(), reason="no C compiler")


def _shared(folder: Path, sources=SOURCE, cflags=("-O2",)) -> Path:
    return cbuild.build_shared("the test library", "libtest", sources, ("answer.c",), cflags, folder=folder)


def _script(folder: Path, name: str, body: str) -> Path:
    path = folder / name
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)
    return path


# ----------------------------------------------------------------------------------- the lookup


def test_a_cc_that_names_nothing_is_one_line_naming_it(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent")
    with pytest.raises(InputError) as err:
        _shared(tmp_path)
    msg = str(err.value)
    assert "\n" not in msg and "CC=/nonexistent: not found" in msg and "gcc" not in msg
    assert "the test library" in msg


def test_no_cc_and_no_gcc_names_gcc(tmp_path, monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty-bin"))
    with pytest.raises(InputError, match="gcc not found on PATH") as err:
        _shared(tmp_path)
    assert "\n" not in str(err.value)


def test_cc_is_looked_up_on_path_and_keeps_its_arguments(tmp_path, monkeypatch):
    _script(tmp_path, "mycc", "exit 0\n")
    monkeypatch.setenv("PATH", f"{tmp_path}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("CC", "mycc -DX='a b'")
    cc = cbuild.find_compiler("x")
    assert cc == cbuild.Compiler("CC=mycc -DX='a b'", (str(tmp_path / "mycc"), "-DX=a b"))


def test_a_compiler_that_writes_nothing_is_one_line(tmp_path, monkeypatch):
    """CC=true exits 0 and writes no file: said so, not a failed rename."""
    monkeypatch.setenv("CC", "true")
    with pytest.raises(InputError) as err:
        _shared(tmp_path / "cache")
    msg = str(err.value)
    assert "\n" not in msg and "CC=true" in msg and "wrote no libtest-" in msg


def test_a_failing_compiler_is_its_first_error_line(tmp_path, monkeypatch):
    cc = _script(tmp_path, "badcc", "echo 'note: first' >&2\necho 'answer.c:1: error: refused' >&2\n"
                                    "echo 'more' >&2\nexit 1\n")
    monkeypatch.setenv("CC", str(cc))
    with pytest.raises(InputError) as err:
        _shared(tmp_path / "cache")
    assert str(err.value) == f"compiling the test library with CC={cc} failed: answer.c:1: error: refused"


def test_a_compiler_that_cannot_run_is_one_line(tmp_path, monkeypatch):
    cc = tmp_path / "notexec"
    cc.write_text("#!/nonexistent-interpreter\n")
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    with pytest.raises(InputError, match="cannot run it") as err:
        _shared(tmp_path / "cache")
    assert "\n" not in str(err.value)


def test_explain_replaces_the_message_of_a_failure_it_recognises(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", str(_script(tmp_path, "badcc", "echo 'cannot find -lfoo' >&2\nexit 1\n")))
    with pytest.raises(InputError, match="^install foo$"):
        cbuild.build_shared("x", "libx", SOURCE, ("answer.c",), (), folder=tmp_path / "cache",
                            explain=lambda err: "install foo" if "-lfoo" in err else None)


# ------------------------------------------------------------------------------- build and cache


@needs_cc
def test_a_shared_object_is_built_once_and_then_needs_no_compiler(tmp_path, monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    so = _shared(tmp_path)
    assert so.parent == tmp_path and re.fullmatch(r"libtest-[0-9a-f]{16}\.so", so.name)
    assert ctypes.CDLL(str(so)).ab_answer() == 42  # the header was beside the source (-I)
    assert sorted(p.name for p in tmp_path.iterdir()) == [so.name]  # no temporary folder left behind
    monkeypatch.setenv("CC", "/nonexistent")
    assert _shared(tmp_path) == so


@needs_cc
def test_a_program_is_built_with_cc_arguments(tmp_path, monkeypatch):
    cc = cbuild.find_compiler("the tests").argv[0]
    monkeypatch.setenv("CC", f"{cc} -DVALUE=7")
    exe = cbuild.build_program("the test program", "prog", PROGRAM, ("main.c",), ("-O2",), folder=tmp_path)
    assert re.fullmatch(r"prog-[0-9a-f]{16}", exe.name)
    assert subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout == "7\n"


def test_a_failed_build_leaves_nothing_behind(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "true")
    with pytest.raises(InputError):
        _shared(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_have_compiler_follows_cc(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent")
    assert not cbuild.have_compiler()
    monkeypatch.setenv("CC", str(_script(tmp_path, "cc", "exit 1\n")))
    assert cbuild.have_compiler()


def test_the_cache_is_activebelt_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ACTIVEBELT_CACHE", str(tmp_path))
    assert cbuild.cache_dir() == tmp_path
    monkeypatch.delenv("ACTIVEBELT_CACHE")
    assert cbuild.cache_dir() == Path.home() / ".cache" / "activebelt"


def test_the_name_follows_sources_order_and_flags():
    name = cbuild.artefact_name
    base = name("a", {"x.c": "1", "y.c": "2"}, ("x.c", "y.c"), ("-O2",), ("-lm",))
    assert base == name("a", {"y.c": b"2", "x.c": b"1"}, ("x.c", "y.c"), ("-O2",), ("-lm",))  # same bytes
    others = [name("a", {"x.c": "1", "y.c": "3"}, ("x.c", "y.c"), ("-O2",), ("-lm",)),
              name("a", {"x.c": "1", "y.c": "2"}, ("y.c", "x.c"), ("-O2",), ("-lm",)),
              name("a", {"x.c": "1", "y.c": "2"}, ("x.c", "y.c"), ("-O3",), ("-lm",)),
              name("a", {"x.c": "1", "y.c": "2"}, ("x.c", "y.c"), ("-O2", "-lm"), ()),
              name("a", {"x.c": "1", "z.c": "2"}, ("x.c",), ("-O2",), ("-lm",))]
    assert len({base, *others}) == 1 + len(others)


# ------------------------------------------------------------------------------- every caller


def test_no_other_module_looks_up_or_runs_a_compiler():
    """The one lookup: outside sim/common/cbuild.py no module of the project names gcc or reads CC."""
    pattern = re.compile(r"""["']gcc["']|environ(\.get)?\(\s*["']CC["']|environ\[["']CC["']\]""")
    files = [p for d in ("rt", "sim", "hil", "activebelt", "benchmarks") for p in (REPO / d).rglob("*.py")]
    assert len(files) > 50
    bad = [f"{p.relative_to(REPO)}:{i}" for p in files if p != REPO / "sim/common/cbuild.py"
           for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if pattern.search(line)]
    assert not bad, bad
    assert pattern.search('cc = shutil.which("gcc")') and pattern.search('os.environ.get("CC", "")')


def test_the_cli_with_a_missing_cc_is_one_line_and_exit_2(tmp_path):
    """No plant library cached and CC naming nothing: ``simulate`` says so in one line, exit 2."""
    env = {**os.environ, "CC": "/nonexistent", "ACTIVEBELT_CACHE": str(tmp_path / "cache")}
    res = subprocess.run([str(ACTIVEBELT), "simulate", "--pulse", "ncap56", "--restraint", "passive",
                          "--out", str(tmp_path / "out")], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=300)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert "CC=/nonexistent: not found" in lines[0] and "gcc" not in lines[0]
