"""Build the plant's C library on first use (``sim.common.cbuild``) and load it with ctypes.

The shared object is cached by the hash of its sources and compiler flags in the build cache
(``sim.common.cbuild.cache_dir()``), so a change to either rebuilds it.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from importlib import resources

from sim.common import cbuild

#: the plant's sources, in compile order: the generated equations of motion, then the hand-written step
SOURCES = ("eom.c", "plant_step.c")


def _sources() -> dict[str, bytes]:
    gen = resources.files("sim._generated").joinpath("eom.c")
    hand = resources.files("sim.model").joinpath("plant_step.c")
    return {"eom.c": gen.read_bytes(), "plant_step.c": hand.read_bytes()}


@lru_cache(maxsize=1)
def load() -> ctypes.CDLL:
    """Compile (if needed) and load the plant library.

    Raises
    ------
    InputError
        No C compiler, or the build failed (one line, ``sim.common.cbuild``).
    """
    out = cbuild.build_shared("the plant model", "libabplant", _sources(), SOURCES, cbuild.FP_CFLAGS,
                              ("-lm",))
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
