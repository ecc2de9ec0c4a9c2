"""Designs made once per inputs: :func:`sim.design.design_file.make_design`'s results kept on disk.

A design takes up to a minute (the gain rules evaluate the loop's margins about 70 times), and a design is
a function of its inputs only: the plant's numbers, the settings, the gains asked for, the pulse of
a per-pulse design, and the code and libraries that compute it (``sim.design.canonical`` makes it
the same file on every CPU). So a design is kept under the sha256 of all of these, in
``<cache>/designs/`` (``<cache>`` is the C build cache, ``$ACTIVEBELT_CACHE`` or
``~/.cache/activebelt``), and a second ``activebelt sil``, or the next test process, reads it back.
The loop part of a design (``control_design``: observer, K, Kp and their margins, most of the time)
is kept the same way under its own key, so that the per-pulse designs of many pulses, and designs
that differ only in their reference or force-limit settings, make it once; in front of its file, the
process keeps the object it was given under that key (:func:`cached_object`), so that the designs of
one process unpickle it once, and make it once where the folder cannot be written.

The key's code part is the bytes of every source file of ``sim/`` and ``rt/`` and of the CAN
database (``can_dbc/``: its worst-case response times set the design's delays), so any edit makes
new designs; the versions of Python, numpy, SciPy, python-control, sympy, mpmath and cantools; and
the C library's (the compiled plant's sin and cos enter the linearization). An entry is the
design's JSON text, written atomically; one that does not parse, or whose hash does not check, is
made anew. A lock per key makes processes that ask for the same design at once (parallel test
workers) wait for the first instead of designing it again.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import pickle
import platform
import sys
import tempfile
from collections.abc import Callable
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import TypeVar

__all__ = ["code_fingerprint", "design_key", "design_path", "loop_key", "cached", "cached_design",
           "cached_object"]

T = TypeVar("T")

#: the objects :func:`cached_object` gave in this process, by key (the memory in front of the files:
#: a key names every input, so an object kept here is the one a new call would load or make)
_IN_PROCESS: dict[str, object] = {}

_PACKAGES = ("sim", "rt", "can_dbc")  # can_dbc: the frames' timing analysis sets the design's delays
_SUFFIXES = (".py", ".c", ".h", ".toml", ".in", ".dbc")
_LIBRARIES = ("numpy", "scipy", "control", "sympy", "mpmath", "cantools")


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 of the sources of ``sim/``, ``rt/`` and ``can_dbc/`` (path and bytes) and of the
    library versions (Python's, the numerical libraries' and cantools', the C library's)."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256(sys.version.encode())
    # the linearization evaluates the compiled plant, whose sin and cos are the C library's
    h.update(repr(platform.libc_ver()).encode())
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


def _key(kind: str, plant, settings, k_n_per_mps, kp_n_per_mps2, pulse=None) -> str:
    h = hashlib.sha256(code_fingerprint().encode())
    h.update(kind.encode() + b"\0" + plant.params.sha256.encode())
    h.update(plant.p.tobytes() + plant.rp.tobytes())
    h.update(repr((settings, k_n_per_mps, kp_n_per_mps2)).encode())
    if pulse is not None:
        h.update(repr((pulse.name, pulse.impact_speed_mps)).encode())
        h.update(pulse.t_s.tobytes() + pulse.a_mps2.tobytes())
    return h.hexdigest()


def design_key(plant, settings, k_n_per_mps, kp_n_per_mps2, pulse) -> str:
    """The cache key of ``make_design(pulse, plant=plant, settings=settings, ...)``.

    ``plant`` enters by the numbers its step uses (``p``, ``rp``: the damping and friction switches
    included) and its parameter hash; ``settings`` by its ``repr`` (frozen dataclasses, floats
    written exactly); ``pulse`` (None: the one design) by its samples."""
    return _key("design", plant, settings, k_n_per_mps, kp_n_per_mps2, pulse)


def loop_key(plant, loop_settings, k_n_per_mps, kp_n_per_mps2) -> str:
    """The cache key of ``control_design`` (the observer and the gains: no pulse, and of the settings
    only those that enter the loop)."""
    return _key("control design", plant, loop_settings, k_n_per_mps, kp_n_per_mps2)


def design_path(folder: Path, key: str) -> Path:
    """The file of the design under ``key`` in ``folder``."""
    return folder / f"{key}.json"


def cached_design(key: str, make: Callable[[], dict], folder: Path, check: Callable[[dict], bool]) -> dict:
    """The design under ``key`` in ``folder``, else ``make()`` stored there; ``check(design)`` says
    whether a stored one is sound (its hash). A folder that cannot be written leaves the design
    uncached."""

    def dump(d: dict) -> bytes | None:
        text = json.dumps(d)
        return text.encode() if json.loads(text) == d else None  # only if the file gives back d

    def load(data: bytes) -> dict | None:
        d = json.loads(data)
        return d if isinstance(d, dict) and check(d) else None

    return cached(design_path(folder, key), make, dump, load)


def cached_object(key: str, make: Callable[[], T], folder: Path, kind: type) -> T:
    """As :func:`cached_design` for a Python object of class ``kind`` (pickled: the cache is the
    user's own folder, as trusted as the C libraries it holds beside it), kept in memory too: a
    second call in the process gives the same object (its callers must not change it)."""

    def load(data: bytes):
        obj = pickle.loads(data)
        return obj if isinstance(obj, kind) else None

    if key not in _IN_PROCESS:
        _IN_PROCESS[key] = cached(folder / f"{key}.pickle", make, lambda obj: pickle.dumps(obj), load)
    return _IN_PROCESS[key]


def cached(path: Path, make: Callable[[], T], dump: Callable[[T], bytes | None],
           load: Callable[[bytes], T | None]) -> T:
    """``load`` of the file at ``path``, else ``make()``, written there by ``dump`` (None: not kept).
    A lock beside the file makes a second process wait for the first's ``make``; an entry that does
    not load (``load`` raises or gives None) is made anew; a folder that cannot be written leaves
    the result uncached."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        lock = open(path.with_suffix(".lock"), "a+b")  # noqa: SIM115 (held across make)
    except OSError:
        return make()
    with lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX)
        except OSError:  # a file system without locks (some NFS): uncached
            return make()
        try:
            obj = load(path.read_bytes())
        except Exception:  # noqa: BLE001 (a missing, truncated or stale entry is made anew)
            obj = None
        if obj is not None:
            return obj
        obj = make()
        try:
            data = dump(obj)
        except Exception:  # noqa: BLE001 (pickle raises many kinds): not storable, kept in memory only
            data = None
        if data is not None:
            tmp = None
            try:
                with tempfile.NamedTemporaryFile("wb", dir=path.parent, suffix=".tmp", delete=False) as f:
                    tmp = Path(f.name)
                    f.write(data)
                os.replace(tmp, path)
            except OSError:
                if tmp is not None:
                    tmp.unlink(missing_ok=True)
        return obj
