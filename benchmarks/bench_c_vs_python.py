"""The generated reference C step (double and float32 delta form, timed inside C, gcc -O2) against
the Python rt Observer + Controller step, on the 28-state synthetic design. Prints a table; not a test."""

import ctypes
import gc
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1] / "tests"), str(Path(__file__).resolve().parents[1])]

from designs import make_design  # noqa: E402

from hil.budget import build_c_library  # noqa: E402
from rt.config import load_design  # noqa: E402
from rt.controller import Controller  # noqa: E402
from rt.observer import Observer  # noqa: E402

N = 100_000


def main() -> int:
    dd = make_design(14)
    des = load_design(dd)
    obs, ctrl = Observer(des), Controller(des)
    obs.reset(200.0)
    ctrl.reset(200.0)
    t = np.zeros(N, np.int64)
    pc = time.perf_counter_ns
    gc.disable()
    for k in range(N):
        t0 = pc()
        obs.step(k % 2 == 0, (k % 4096) * 1e-5, 500.0, -200.0 + k % 200)
        ctrl.step(k % 1400, obs.a_chest_mps2)
        t[k] = pc() - t0
    gc.enable()
    py = float(np.median(t[N // 10:])) / 1e3
    with tempfile.TemporaryDirectory() as tmp:
        so = ctypes.CDLL(str(build_c_library(dd, Path(tmp))))
        so.ab_time_steps.argtypes = [ctypes.c_long, ctypes.c_int, np.ctypeslib.ndpointer(np.int64, flags="C")]
        so.ab_time_steps.restype = ctypes.c_longlong
        res = {}
        for name, single in (("C double", 0), ("C float32 (delta form)", 1)):
            per = np.zeros(N, np.int64)
            so.ab_time_steps(N, single, per)
            total = so.ab_time_steps(N, single, per)
            res[name] = (float(np.median(per)) / 1e3, total / N / 1e3)
    print(f"nx = {des.nx}, {N} steps")
    print(f"{'step':<28}{'median us':>10}{'loop mean us':>14}{'Python / this':>15}")
    print(f"{'Python Observer+Controller':<28}{py:10.3f}{'':>14}{1.0:14.1f}x")
    for name, (med, mean) in res.items():
        print(f"{name:<28}{med:10.3f}{mean:14.3f}{py / med:14.1f}x")
    print("(C per-step samples include one clock_gettime; the loop mean is total / N)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
