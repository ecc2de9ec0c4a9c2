"""Build the plant's C library with the system gcc on first use and load it with ctypes.

The shared object is cached by the hash of its sources and compiler flags, in
``$ACTIVEBELT_CACHE`` (default ``~/.cache/activebelt``), so a change to either rebuilds it.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from importlib import resources
from pathlib import Path

CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off")


class BuildError(RuntimeError):
    """The plant library could not be compiled (no gcc, or a compiler error)."""


def _sources() -> list[Path]:
    gen = resources.files("sim._generated").joinpath("eom.c")
    hand = resources.files("sim.model").joinpath("plant_step.c")
    return [Path(str(gen)), Path(str(hand))]


def cache_dir() -> Path:
    root = os.environ.get("ACTIVEBELT_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "activebelt")
    return Path(root)


@lru_cache(maxsize=1)
def load() -> ctypes.CDLL:
    """Compile (if needed) and load the plant library; raises BuildError with the compiler output."""
    srcs = _sources()
    h = hashlib.sha256()
    for s in srcs:
        h.update(s.read_bytes())
    h.update(" ".join(CFLAGS).encode())
    out = cache_dir() / f"libabplant-{h.hexdigest()[:16]}.so"
    if not out.exists():
        cc = shutil.which(os.environ.get("CC", "gcc"))
        if cc is None:
            raise BuildError("gcc not found: install gcc (apt-get install gcc) to build the plant model")
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
            tmp_so = Path(tmp) / out.name
            proc = subprocess.run([cc, *CFLAGS, *map(str, srcs), "-o", str(tmp_so), "-lm"],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                raise BuildError(f"compiling the plant library failed:\n{proc.stderr}")
            os.replace(tmp_so, out)  # atomic: parallel test workers never see half a file
    lib = ctypes.CDLL(str(out))
    dp = ctypes.POINTER(ctypes.c_double)
    d, i = ctypes.c_double, ctypes.c_int
    sig = {
        "ab_mass": (None, [dp, dp, dp]),
        "ab_rhs": (None, [dp, dp, d, d, dp, dp]),
        "ab_energy": (None, [dp, dp, dp, dp]),
        "ab_belt": (None, [dp, dp, dp]),
        "ab_sensor": (None, [dp, dp, dp, dp]),
        "ab_points": (None, [dp, dp, dp]),
        "ab_jac": (None, [dp, dp, dp]),
        "ab_xdot": (i, [dp, d, d, dp, dp]),
        "ab_chest_accel": (d, [dp, dp, d, dp]),
        "ab_step": (i, [dp, d, d, i, i, d, d, d, dp, dp, dp, dp, dp]),
        "ab_run": (i, [dp, d, d, i, i, i, dp, dp, dp, dp, dp, dp, dp, dp, dp]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    return lib


def constants() -> dict[str, object]:
    """Names baked into the generated code: parameter and point order, source hash."""
    lib = load()
    get = lambda n: ctypes.c_char_p.in_dll(lib, n).value.decode()  # noqa: E731
    return {"param_names": tuple(get("ab_param_names").split(",")),
            "point_names": tuple(get("ab_point_names").split(",")),
            "source_hash": get("ab_source_hash")}
