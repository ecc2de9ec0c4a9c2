"""Execution times against the 100 us tick (the claims the test suite no longer asserts, since a loaded
machine must not fail it): ``hil.budget`` on the 28-state synthetic design of tests/designs.py.

Targets (a step must leave the tick room for bus I/O; p99.9 of the node cycle sets the command delay
in ``latency_chain``):

* Python ``Core.step`` (realistic frames, ACTIVE): median <= 20 us (20 % of the tick), p99 <= 50 us;
* controller-node cycle over python-can virtual buses: median <= 100 us, and above the step's median
  (it contains the step);
* generated C step, double: median and loop mean <= 10 us; float32 delta form: median <= 10 us.

Prints each figure, its target and figure / target; not a test. ``--steps N`` (default 100000).
``--quick``: 2,000 Python steps and 10,000 C steps, for the test that keeps the script from going stale
(its figures are then a smoke run, not a measurement).
"""

import argparse
import sys
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[1] / "tests"), str(Path(__file__).resolve().parents[1])]

from designs import make_design  # noqa: E402

from hil.budget import run_budget  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--quick", action="store_true",
                    help="2,000 Python and 10,000 C steps (a smoke run, not a measurement)")
    args = ap.parse_args(argv)
    steps, c_steps = (2_000, 10_000) if args.quick else (args.steps, max(args.steps, 100_000))
    r = run_budget(steps, design=(make_design(14), "tests/designs.py"), c_steps=c_steps)
    s, n, c, c32 = r["step_time_us"], r["node_cycle_us"], r["c_step_us"], r["c_step_f32_us"]
    rows = [("Python Core.step median", s["median"], 20.0),
            ("Python Core.step p99", s["p99"], 50.0),
            ("node cycle (virtual CAN) median", n["median"], 100.0),
            ("C step (double) median", c["median"], 10.0),
            ("C step (double) loop mean", c["loop_mean"], 10.0),
            ("C step (float32) median", c32["median"], 10.0)]
    print(f"nx = {r['nx']}, {s['n']} Python steps, {c['n']} C steps, period {r['period_us']} us")
    print(f"{'figure':<36}{'us':>10}{'target':>10}{'ratio':>8}")
    missed = []
    for name, v, target in rows:
        print(f"{name:<36}{v:10.3f}{target:10.1f}{v / target:8.2f}")
        if v > target:
            missed.append(name)
    ratio = n["median"] / s["median"]
    print(f"{'node cycle / Core.step (medians)':<36}{ratio:10.2f}{'> 1':>10}")
    if ratio <= 1.0:
        missed.append("node cycle above the step")
    lc = r["latency_chain"]
    print(f"command delay {lc['command_delay_ticks']} ticks (design assumes "
          f"{lc['assumed_command_delay_ticks']}): {'ok' if lc['command_delay_ok'] else 'EXCEEDED'}")
    print("targets: " + ("all met" if not missed else "NOT met: " + ", ".join(missed)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
