"""The generated C step (double and float32, timed inside C, gcc -O2) and the Python core step
(``rt.core.Core.step``, its own timer, realistic frames on the DBC schedule), each with the on-line
reference against the per-pulse table, on the 28-state synthetic design (tests/designs.py).

Issue 11 asks: the on-line reference adds <= 30 % to the Python step's median and p99.9 (re-planning
ticks included) and the C step stays within 2x its time with the table. Prints figures and ratios;
runs a few seconds. Not a test (no wall-clock thresholds in tests). ``--quick``: 10,000 C steps and 2
Python episodes, for the test that keeps the script from going stale (its figures are then a smoke
run, not a measurement).
"""

import argparse
import ctypes
import gc
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1] / "tests"), str(Path(__file__).resolve().parents[1])]

from designs import make_design  # noqa: E402

from hil.budget import build_c_library, core_step_times  # noqa: E402

N_C = 100_000
#: Python core: episodes of this many ticks from the trigger (inside the plan, before te_max_s)
EPISODE_TICKS, EPISODES = 1500, 6

# each episode: trigger (controller and reference reset), then a 200 m/s^2, 100 ms half-sine of
# a_veh; the reference re-plans every AB_REF_REPLAN_TICKS of it (a table design reads its table)
HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "ab_design.h"

static long long now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long long)t.tv_sec * 1000000000LL + (long long)t.tv_nsec;
}

volatile double ab_sink;

long long ab_time_steps(long n, int single, const double *a_veh, long episode, long long *per_step)
{
    ab_state_t s;
    ab_state_f_t sf;
    long k;
    double f = AB_F_PRETENSION_N;
    long long t0, t1, start;
    ab_observer_reset(&s, f, 0.0);
    ab_observer_reset_f(&sf, (float)f, 0.0f);
    start = now_ns();
    t0 = start;
    for (k = 0; k < n; ++k) {
        long tick = k % episode;
        double y = (double)(k % 4096) * 1e-5;
        if (tick == 0) {
            ab_controller_reset(&s, f);
            ab_reference_reset(&s, -1.5);
            ab_reference_precrash(&s, 0.0, 0.0, 0);
            ab_controller_reset_f(&sf, (float)f);
            ab_reference_reset_f(&sf, -1.5f);
            ab_reference_precrash_f(&sf, 0.0f, 0.0f, 0);
        }
        if (single) {
            f = ab_step_f(&sf, (k % AB_ENCODER_PERIOD_TICKS) == 0, (float)y, (float)f, (float)a_veh[tick],
                          tick);
        } else {
            f = ab_step(&s, (k % AB_ENCODER_PERIOD_TICKS) == 0, y, f, a_veh[tick], tick);
        }
        t1 = now_ns();
        per_step[k] = t1 - t0;
        t0 = t1;
    }
    ab_sink = f;
    return t0 - start;
}
"""


def _stats(ns: np.ndarray) -> tuple[float, float]:
    """(median, p99.9) in us."""
    p50, p999 = np.percentile(np.asarray(ns, np.float64) / 1e3, [50.0, 99.9])
    return float(p50), float(p999)


def c_times(dd: dict, n_c: int = N_C) -> dict:
    episode = EPISODE_TICKS
    t = np.arange(episode) * 1e-4
    a_veh = np.where(t < 0.1, -200.0 * np.sin(np.pi * t / 0.1), 0.0)
    with tempfile.TemporaryDirectory() as tmp:
        so = ctypes.CDLL(str(build_c_library(dd, Path(tmp), HARNESS)))
        dp = np.ctypeslib.ndpointer(np.float64, flags="C")
        so.ab_time_steps.argtypes = [ctypes.c_long, ctypes.c_int, dp, ctypes.c_long,
                                     np.ctypeslib.ndpointer(np.int64, flags="C")]
        so.ab_time_steps.restype = ctypes.c_longlong
        res = {}
        for name, single in (("double", 0), ("float32", 1)):
            per = np.zeros(n_c, np.int64)
            so.ab_time_steps(n_c // 10, single, a_veh, episode, per)  # warm caches and branch predictors
            total = so.ab_time_steps(n_c, single, a_veh, episode, per)
            res[name] = (*_stats(per), total / n_c / 1e3)
    return res


def py_times(dd: dict, episodes: int = EPISODES) -> tuple[float, float]:
    gc.disable()  # a collection is not the step's time
    try:
        samples = [core_step_times(dd, EPISODE_TICKS)[0] for _ in range(episodes)]
    finally:
        gc.enable()
    return _stats(np.concatenate(samples))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="10,000 C steps, 2 Python episodes (a smoke run, not a measurement)")
    n_c, episodes = (10_000, 2) if ap.parse_args(argv).quick else (N_C, EPISODES)
    designs = {"table": make_design(14, "table"), "online": make_design(14, "online")}
    c = {k: c_times(dd, n_c) for k, dd in designs.items()}
    py = {k: py_times(dd, episodes) for k, dd in designs.items()}
    print(f"nx = 28; C: {n_c} steps in episodes of {EPISODE_TICKS} ticks from the trigger; "
          f"Python core: {episodes} x {EPISODE_TICKS} ticks")
    print(f"{'step':<30}{'reference':>10}{'median us':>11}{'p99.9 us':>10}{'loop mean us':>14}")
    for v in ("double", "float32"):
        for k in designs:
            med, p999, mean = c[k][v]
            print(f"{'C ' + v:<30}{k:>10}{med:11.3f}{p999:10.3f}{mean:14.3f}")
    for k in designs:
        print(f"{'Python Core.step':<30}{k:>10}{py[k][0]:11.2f}{py[k][1]:10.2f}")
    print("ratios online / table (issue 11: C <= 2x, Python <= 1.3x in median and p99.9):")
    for v in ("double", "float32"):
        print(f"  C {v:<8} median {c['online'][v][0] / c['table'][v][0]:.2f}x, "
              f"loop mean {c['online'][v][2] / c['table'][v][2]:.2f}x")
    print(f"  Python   median {py['online'][0] / py['table'][0]:.2f}x, "
          f"p99.9 {py['online'][1] / py['table'][1]:.2f}x")
    print("(C per-step samples include one clock_gettime; the loop mean is total / N)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
