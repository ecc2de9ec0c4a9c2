"""rt's fused observer + controller step against filterpy's steady-state Kalman filter on the same
28-state model (the synthetic chain design of tests/designs.py). Prints a table; not a test.

filterpy: ``KalmanFilter`` with ``K = M`` fixed and P never updated, per tick ``predict_steadystate(u)``
then, on encoder ticks, ``update_steadystate(z)`` (the equivalent of rt.observer's predict/correct;
it has no estimate z and no controller, so rt does strictly more work per step).
Goal: rt median <= 3 us and >= 4x faster. ``--quick``: 2,000 steps, for the test that keeps the
script from going stale (its figures are then no measurement).
"""

import argparse
import gc
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1] / "tests"), str(Path(__file__).resolve().parents[1])]

from designs import make_design  # noqa: E402
from filterpy.kalman import KalmanFilter  # noqa: E402

from rt.config import load_design  # noqa: E402
from rt.controller import Controller  # noqa: E402
from rt.observer import Observer  # noqa: E402

N = 50_000


def median_us(fn, n=N):
    t = np.zeros(n, np.int64)
    pc = time.perf_counter_ns
    gc.disable()
    try:
        for k in range(n):
            t0 = pc()
            fn(k)
            t[k] = pc() - t0
    finally:
        gc.enable()
    return float(np.median(t[n // 10:])) / 1e3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2,000 steps (a smoke run, not a measurement)")
    n = 2_000 if ap.parse_args(argv).quick else N
    des = load_design(make_design(14))
    m = des.model
    obs, ctrl = Observer(des), Controller(des)
    obs.reset(200.0)
    ctrl.reset(200.0)

    def rt_step(k):
        obs.step(k % 2 == 0, 0.001, 500.0, -200.0)
        ctrl.step(k % 1400, -250.0, False, obs.a_chest_mps2, obs.deflection_m)  # a_ref -250 m/s^2

    kf = KalmanFilter(dim_x=des.nx, dim_z=1, dim_u=2)
    kf.F, kf.B, kf.H = m.A.copy(), m.B.copy(), m.C.copy()
    kf.K = des.observer.M.copy()
    u = np.array([[300.0], [-200.0]])
    z = np.array([[0.001]])

    def fp_step(k):
        kf.predict_steadystate(u)
        if k % 2 == 0:
            kf.update_steadystate(z)

    def fp_predict(k):
        kf.predict_steadystate(u)

    def fp_update(k):
        kf.update_steadystate(z)

    rows = [("rt Observer.step + Controller.step", median_us(rt_step, n)),
            ("filterpy predict_steadystate (+ update every 2nd)", median_us(fp_step, n)),
            ("filterpy predict_steadystate only", median_us(fp_predict, n)),
            ("filterpy update_steadystate only", median_us(fp_update, n))]
    print(f"nx = {des.nx}, {n} steps, median per step")
    print(f"{'step':<52}{'median us':>10}")
    for name, v in rows:
        print(f"{name:<52}{v:10.3f}")
    ratio = rows[1][1] / rows[0][1]
    print(f"ratio filterpy / rt: {ratio:.1f}x  (goal >= 4x; rt median goal <= 3 us: "
          f"{'met' if rows[0][1] <= 3.0 and ratio >= 4.0 else 'NOT met'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
