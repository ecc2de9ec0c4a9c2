"""The generated C step (double and float32, timed inside C by hil.budget, -O2) and the Python core step
(``rt.core.Core.step``, its own timer, realistic frames on the DBC schedule), each with the on-line
reference against the per-pulse table, on the 28-state synthetic design (tests/designs.py).

Issue 11 asks: the on-line reference adds <= 30 % to the Python step's median and p99.9 (re-planning
ticks included) and the C step stays within 2x its time with the table. Prints figures and ratios;
runs a few seconds. Not a test (no wall-clock thresholds in tests). ``--quick``: 10,000 C steps and 2
Python episodes, for the test that keeps the script from going stale (its figures are then a smoke
run, not a measurement).
"""

import argparse
import gc
import sys
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1] / "tests"), str(Path(__file__).resolve().parents[1])]

from designs import make_design  # noqa: E402

from hil.budget import core_step_times, time_c_steps  # noqa: E402

N_C = 100_000
#: Python core: episodes of this many ticks from the trigger (inside the plan, before te_max_s)
EPISODE_TICKS, EPISODES = 1500, 6


def _stats(ns: np.ndarray) -> tuple[float, float]:
    """(median, p99.9) in us."""
    p50, p999 = np.percentile(np.asarray(ns, np.float64) / 1e3, [50.0, 99.9])
    return float(p50), float(p999)


def c_times(dd: dict, n_c: int = N_C) -> dict:
    """Per precision: (median us, p99.9 us, loop mean us) of ``n_c`` C steps in episodes of
    EPISODE_TICKS ticks: each starts with a trigger (controller and reference reset, timed with its
    step) and a 200 m/s^2, 100 ms half-sine of a_veh; the reference re-plans every
    AB_REF_REPLAN_TICKS of it (a table design reads its table)."""
    t = np.arange(EPISODE_TICKS) * 1e-4
    a_veh = np.where(t < 0.1, -200.0 * np.sin(np.pi * t / 0.1), 0.0)
    r = time_c_steps(dd, n_c, a_veh, episode_ticks=EPISODE_TICKS, each_episode=True, dv0_mps=-1.5,
                     warm_steps=n_c // 10)
    return {name: (*_stats(r[name][0]), r[name][1] / 1e3) for name in ("double", "float32")}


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
