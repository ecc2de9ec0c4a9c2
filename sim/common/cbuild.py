"""Building C on this machine: one compiler lookup, one cache, one artefact name per sources and flags.

Every compiled artefact of the project goes through :func:`build_shared` (a shared object for ctypes)
or :func:`build_program` (an executable): the plant library (``sim.model.clib``), the C core
(``sim.codegen.c_firmware``), the static firmware program (``sim.codegen.c_main``), the budget's C
step timing (``hil.budget``) and the benchmarks' helper programs.

* The compiler is ``$CC`` (a name on PATH or a path, optionally with arguments: ``ccache gcc``),
  default ``gcc``: :func:`find_compiler`. It is looked up only when an artefact is not in the cache,
  so a warm cache runs where no compiler is installed (the SIL guest's read-only root).
* The cache is ``$ACTIVEBELT_CACHE``, default ``~/.cache/activebelt``: :func:`cache_dir` (the
  design cache lives under it too, ``sim.design.design_file``).
* An artefact's name is its stem and the hash of its sources (names and bytes), the order they are
  compiled in and the flags (:func:`artefact_name`): a change to any of them builds a new one.
* The sources are written into a temporary folder inside the cache folder and compiled there
  (``-I`` that folder); the result is moved into place with ``os.replace``, so parallel builds (test
  workers, two runs) never see half a file.

Every failure is a one-line ``InputError`` naming the artefact and what ``CC`` said: not found, could
not run, exited with an error (its first error line), or exited 0 without writing the artefact.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

from rt.errors import InputError

__all__ = ["DEFAULT_CC", "FP_CFLAGS", "SHARED_CFLAGS", "TIMEOUT_S", "Compiler", "artefact_name",
           "build_program", "build_shared", "cache_dir", "find_compiler", "have_compiler"]

DEFAULT_CC = "gcc"
#: the flags of every artefact whose floating point must match the Python side's double rounding:
#: no fused multiply-add contraction (gcc contracts by default outside ISO mode), C99, -O2
FP_CFLAGS = ("-O2", "-std=c99", "-ffp-contract=off")
#: what makes a shared object loadable by ctypes; added by :func:`build_shared`
SHARED_CFLAGS = ("-fPIC", "-shared")
#: a compiler that has not finished by then is reported (a static link with libcrypto takes seconds)
TIMEOUT_S = 300.0
_ERROR_CHARS = 300  # of the compiler's first error line in the one-line message


class Compiler(NamedTuple):
    """The C compiler to run: ``label`` names it in messages (``gcc``, or ``CC=<what CC said>``),
    ``argv`` is the command (resolved executable, then CC's own arguments)."""

    label: str
    argv: tuple[str, ...]


def cache_dir() -> Path:
    """The build cache: ``$ACTIVEBELT_CACHE``, default ``~/.cache/activebelt``."""
    root = os.environ.get("ACTIVEBELT_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "activebelt")
    return Path(root)


def find_compiler(what: str) -> Compiler:
    """The C compiler: ``$CC`` (name on PATH, path, or command line), default gcc.

    Parameters
    ----------
    what : str
        The artefact that needs it, for the message (``the plant model``, ``--controller c``).

    Raises
    ------
    InputError
        ``CC`` names no executable (``CC=/x: not found``), or CC is unset and gcc is not on PATH.
    """
    said = os.environ.get("CC", "")
    if not said.strip():  # unset or empty (``CC= cmd``): the default
        path = shutil.which(DEFAULT_CC)
        if path is None:
            raise InputError(f"{what} needs a C compiler: {DEFAULT_CC} not found on PATH "
                             f"(install {DEFAULT_CC}, or set CC)")
        return Compiler(DEFAULT_CC, (path,))
    label = f"CC={said}"
    try:
        words = shlex.split(said)
    except ValueError as exc:
        raise InputError(f"{what} needs a C compiler: {label}: not a command line ({exc})") from None
    path = shutil.which(words[0])
    if path is None:
        raise InputError(f"{what} needs a C compiler: {label}: not found")
    return Compiler(label, (path, *words[1:]))


def have_compiler() -> bool:
    """Whether :func:`find_compiler` finds one (for what runs only with a compiler: tests, benchmarks)."""
    try:
        find_compiler("")
    except InputError:
        return False
    return True


def artefact_name(stem: str, sources: Mapping[str, str | bytes], compile_order: Sequence[str],
                  cflags: Sequence[str], ldlibs: Sequence[str], suffix: str = "") -> str:
    """``<stem>-<16 hex digits><suffix>``: the digits hash every source (name and bytes), the files
    compiled (in order) and the flags, so equal inputs share one artefact and any change makes another."""
    h = hashlib.sha256()
    for name in sorted(sources):
        h.update(name.encode() + b"\0" + _bytes(sources[name]) + b"\0")
    for part in (compile_order, cflags, ldlibs):
        h.update("\0".join(part).encode() + b"\0\0")
    return f"{stem}-{h.hexdigest()[:16]}{suffix}"


def build_shared(what: str, stem: str, sources: Mapping[str, str | bytes], compile_order: Sequence[str],
                 cflags: Sequence[str], ldlibs: Sequence[str] = (), *, folder: Path | None = None,
                 explain: Callable[[str], str | None] | None = None) -> Path:
    """Compile (or take from the cache) the shared object ``<stem>-<hash>.so``; its path.

    ``cflags`` are the artefact's own (:data:`SHARED_CFLAGS` are added); ``ldlibs`` follow the sources.
    See :func:`build_program` for the parameters and errors.
    """
    return _build(what, stem, ".so", sources, compile_order, (*cflags, *SHARED_CFLAGS), ldlibs, folder,
                  explain)


def build_program(what: str, stem: str, sources: Mapping[str, str | bytes], compile_order: Sequence[str],
                  cflags: Sequence[str], ldlibs: Sequence[str] = (), *, folder: Path | None = None,
                  explain: Callable[[str], str | None] | None = None) -> Path:
    """Compile (or take from the cache) the executable ``<stem>-<hash>``; its path.

    Parameters
    ----------
    what : str
        The artefact, for messages (``the plant model``, ``the C firmware``).
    stem : str
        File name before the hash.
    sources : mapping of str to str or bytes
        Every file the build reads (sources and headers), by file name.
    compile_order : sequence of str
        The names of ``sources`` given to the compiler, in this order.
    cflags, ldlibs : sequence of str
        Flags before the sources; libraries after them.
    folder : Path, optional
        Where the artefact is kept (default :func:`cache_dir`).
    explain : callable, optional
        ``explain(stderr)``: a message for a failure the caller recognises (a missing library), or
        None for the default one.

    Raises
    ------
    InputError
        One line: no compiler (:func:`find_compiler`), the cache folder cannot be written, or the
        compiler could not run, failed, timed out or wrote nothing.
    """
    return _build(what, stem, "", sources, compile_order, tuple(cflags), ldlibs, folder, explain)


def _bytes(text: str | bytes) -> bytes:
    return text if isinstance(text, bytes) else text.encode("utf-8")


def _build(what: str, stem: str, suffix: str, sources: Mapping[str, str | bytes],
           compile_order: Sequence[str], cflags: tuple[str, ...], ldlibs: Sequence[str],
           folder: Path | None, explain: Callable[[str], str | None] | None) -> Path:
    missing = [n for n in compile_order if n not in sources]
    if missing:
        raise ValueError(f"{what}: compile order names files not among the sources: {missing}")
    name = artefact_name(stem, sources, compile_order, cflags, ldlibs, suffix)
    out = Path(folder if folder is not None else cache_dir()) / name
    if out.exists():
        return out
    cc = find_compiler(what)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out.parent, prefix=f".{stem}-") as tmp:
            for src, text in sources.items():
                (Path(tmp) / src).write_bytes(_bytes(text))
            tmp_out = Path(tmp) / name
            _run(what, cc, [*cc.argv, *cflags, "-I", tmp, *(str(Path(tmp) / s) for s in compile_order),
                            "-o", str(tmp_out), *ldlibs], explain)
            if not tmp_out.is_file():
                raise InputError(f"compiling {what} with {cc.label} wrote no {name} (it exited 0): "
                                 "is it a C compiler?")
            os.replace(tmp_out, out)  # atomic: parallel builds never see half a file
    except OSError as exc:
        raise InputError(f"building {what} in {out.parent}: {exc.strerror or exc}") from None
    return out


def _run(what: str, cc: Compiler, argv: list[str], explain: Callable[[str], str | None] | None) -> None:
    try:
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise InputError(f"compiling {what} with {cc.label} failed: no result after "
                         f"{TIMEOUT_S:.0f} s") from None
    except OSError as exc:
        raise InputError(f"compiling {what} with {cc.label} failed: cannot run it: "
                         f"{exc.strerror or exc}") from None
    if proc.returncode == 0:
        return
    special = explain(proc.stderr) if explain is not None else None
    if special:
        raise InputError(special)
    lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
    first = next((ln for ln in lines if "error" in ln), lines[0] if lines else f"exit {proc.returncode}")
    raise InputError(f"compiling {what} with {cc.label} failed: {first[:_ERROR_CHARS]}")
