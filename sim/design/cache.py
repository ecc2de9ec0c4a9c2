"""Designs made once per inputs: :func:`sim.design.design_file.make_design`'s results kept on disk.

A design takes 30-60 s (the gain rules evaluate the loop's margins about 70 times), and a design is
a function of its inputs only: the plant's numbers, the settings, the gains asked for, the pulse of
a per-pulse design, and the code and libraries that compute it (``sim.design.canonical`` makes it
the same file on every CPU). So a design is kept under the sha256 of all of these, in
``<cache>/designs/`` (``<cache>`` is the C build cache, ``$ACTIVEBELT_CACHE`` or
``~/.cache/activebelt``), and a second ``activebelt sil``, or the next test process, reads it back.

The key's code part is the bytes of every source file of ``sim/`` and ``rt/`` (any edit makes new
designs) and the versions of Python, numpy, SciPy, python-control, sympy and mpmath. An entry is the
design's JSON text, written atomically; one that does not parse, or whose hash does not check, is
made anew. A lock per key makes processes that ask for the same design at once (parallel test
workers) wait for the first instead of designing it again.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Callable
from functools import lru_cache
from importlib import metadata
from pathlib import Path

__all__ = ["code_fingerprint", "design_key", "cached_design"]

_PACKAGES = ("sim", "rt")
_SUFFIXES = (".py", ".c", ".h", ".toml", ".in")
_LIBRARIES = ("numpy", "scipy", "control", "sympy", "mpmath")


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 of the sources of ``sim/`` and ``rt/`` (path and bytes) and of the library versions."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256(sys.version.encode())
    for lib in _LIBRARIES:
        try:
            h.update(f"{lib}={metadata.version(lib)};".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{lib}=none;".encode())
    for pkg in _PACKAGES:
        for path in sorted((root / pkg).rglob("*")):
            if path.suffix in _SUFFIXES and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def design_key(plant, settings, k_n_per_mps, kp_n_per_mps2, pulse) -> str:
    """The cache key of ``make_design(pulse, plant=plant, settings=settings, ...)``.

    ``plant`` enters by the numbers its step uses (``p``, ``rp``: the damping and friction switches
    included) and its parameter hash; ``settings`` by its ``repr`` (frozen dataclasses, floats
    written exactly); ``pulse`` by its samples."""
    h = hashlib.sha256(code_fingerprint().encode())
    h.update(plant.params.sha256.encode())
    h.update(plant.p.tobytes() + plant.rp.tobytes())
    h.update(repr((settings, k_n_per_mps, kp_n_per_mps2)).encode())
    if pulse is None:
        h.update(b"one design")
    else:
        h.update(repr((pulse.name, pulse.impact_speed_mps)).encode())
        h.update(pulse.t_s.tobytes() + pulse.a_mps2.tobytes())
    return h.hexdigest()


def cached_design(key: str, make: Callable[[], dict], folder: Path, check: Callable[[dict], bool]) -> dict:
    """The design under ``key`` in ``folder``, else ``make()`` stored there; ``check(design)`` says
    whether a stored one is sound (its hash). A folder that cannot be written leaves the design
    uncached."""
    path = folder / f"{key}.json"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        lock = open(folder / f"{key}.lock", "a+b")  # noqa: SIM115 (held across the design)
    except OSError:
        return make()
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        d = _read(path, check)
        if d is not None:
            return d
        d = make()
        text = json.dumps(d)
        if json.loads(text) == d:  # kept only if the file gives back exactly this dict
            try:
                with tempfile.NamedTemporaryFile("w", dir=folder, suffix=".tmp", delete=False) as f:
                    f.write(text)
                os.replace(f.name, path)
            except OSError:
                pass
        return d


def _read(path: Path, check) -> dict | None:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and check(d) else None
