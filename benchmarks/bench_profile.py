"""Speed of ``sim.design.profile.optimal_profile`` on its largest search: a 0.2 s half-sine (56 km/h) on the
100 us grid with te = 0.2 s (2000 plateau lengths x 2001 samples), at S0 = 0.2 m and 0.05 m.

Target: each search well under 5 s (measured 0.05-0.25 s on a 2-core machine; the reference is
designed once per pulse, not in the loop). Prints the best of 3 runs; not a test. ``--quick``: one
run per S0, for the test that keeps the script from going stale (its figures are then a smoke run,
not a measurement).
"""

import argparse
import math
import time

import numpy as np

from rt.enums import TICK_S
from sim.design.profile import optimal_profile

TARGET_S = 5.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one run per S0 (a smoke run, not a measurement)")
    n_runs = 1 if ap.parse_args(argv).quick else 3
    t = np.arange(0.0, 0.2 + TICK_S / 2, TICK_S)
    a = -(56 / 3.6) * math.pi / (2 * 0.2) * np.sin(math.pi * t / 0.2)
    print(f"{'S0 [m]':>8}{f'best of {n_runs} [ms]':>16}{'target [ms]':>13}{'ratio':>8}")
    for s0 in (0.2, 0.05):
        runs = []
        for _ in range(n_runs):
            t0 = time.perf_counter()
            optimal_profile(t, a, s0_m=s0, te_s=0.2)
            runs.append(time.perf_counter() - t0)
        best = min(runs)
        print(f"{s0:8.2f}{best * 1e3:16.1f}{TARGET_S * 1e3:13.0f}{best / TARGET_S:8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
