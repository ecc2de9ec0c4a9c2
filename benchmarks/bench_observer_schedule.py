"""How well a gain-scheduled observer would read the crash: against the firmware's one linear filter.

For each occupant, the one design (``make_design(None)``) runs in the closed loop (electric actuator,
seed 1) on each pulse; on that trace three estimates of the chest acceleration, the chest deflection
and the excursion are held to the plant's truth over ``[0, te]``:

1. ``firmware``: the design's own observer in the loop (``rt.observer``: one steady-state filter on the
   equilibrium's linear model, with the firmware's sensing: frame ages, the commanded force through the
   actuator's lag);
2. ``equilibrium``: the same kind of filter (``sim.design.observer_schedule`` with one model) with the
   study's sensing (``sim.design.observer_schedule.Sensing``: the load cell's force every 1 ms, no
   encoder age), the peer of the next line;
3. ``scheduled``: the filter over the local linearizations along the training pulses' closed loops
   (``schedule_points``, ``--per-pulse`` points per pulse and the equilibrium), the same sensing;
4. ``scheduled, force each tick``: the same filter given the belt force every tick (``Sensing(
   force_period_ticks=1, force_age_ticks=0)``): what a force input at the tick rate would add (the
   chest acceleration follows the belt force directly, so a force held for 1 ms, as the pyrotechnic
   pretensioner steps it by 2 kN, is most of the rest of the error).

Printed per case: |e|_inf and RMSE of the chest acceleration (m/s^2; the paper's bounds 20 / 10), the
largest deflection error (mm; issue 22 asks 2 mm) and the excursion error's range (mm), and per
occupant the ratio of the equilibrium filter's RMSE to the scheduled one's. The schedule's points come
from the study's training pulses (``sim.design.observer_schedule.SCHEDULE_PULSES``) only; the evaluation
and held-out pulses are the test.

Usage: ``.venv/bin/python benchmarks/bench_observer_schedule.py [--occupant NAME ...] [--set
train|eval|held-out|all] [--per-pulse N] [--quick]``; ``--quick``: the 50th on ncap56 with 2 points per
training pulse (the test that keeps the script from going stale: a smoke run, not a measurement).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.crash.pulses import EVALUATION_PULSES, HELD_OUT_PULSES, parse_pulse  # noqa: E402
from sim.design.design_file import make_design  # noqa: E402
from sim.design.observer_schedule import (  # noqa: E402
    SCHEDULE_PULSES,
    Sensing,
    estimate_errors,
    replay,
    schedule_points,
)
from sim.loop.closed_loop import run_closed_loop  # noqa: E402
from sim.model.occupants import OCCUPANTS  # noqa: E402
from sim.model.plant import occupant_model  # noqa: E402

SETS = {"train": list(SCHEDULE_PULSES), "eval": list(EVALUATION_PULSES.values()),
        "held-out": list(HELD_OUT_PULSES.values())}
SETS["all"] = SETS["train"] + SETS["eval"] + SETS["held-out"]


def _row(case: str, what: str, e) -> str:
    exc = "(not estimated)" if e[3] is None else f"{e[3][0]:+.0f} .. {e[3][1]:+.0f}"
    return f"| {case} | {what} | {e[0]:.1f} | {e[1]:.1f} | {e[2]:.1f} | {exc} |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--occupant", nargs="+", default=list(OCCUPANTS), choices=OCCUPANTS)
    ap.add_argument("--set", default="all", choices=sorted(SETS))
    ap.add_argument("--per-pulse", type=int, default=8, help="schedule points per training pulse (>= 1)")
    ap.add_argument("--quick", action="store_true", help="the 50th on ncap56, 2 points per pulse")
    args = ap.parse_args(argv)
    if args.per_pulse < 1:
        print("bench_observer_schedule: error: --per-pulse must be >= 1", file=sys.stderr)
        return 2
    occupants, pulses, per = args.occupant, SETS[args.set], args.per_pulse
    if args.quick:
        occupants, pulses, per = ["h3-50m"], ["ncap56"], 2
    print("| case | estimate | a_chest abs max (m/s^2) | a_chest RMSE (m/s^2) | deflection abs max (mm) "
          "| excursion error (mm) |")
    print("|---|---|---|---|---|---|")
    for occ in occupants:
        t0 = time.time()
        plant = occupant_model(occ)
        design = make_design(None, plant=plant)
        models = schedule_points(plant, design, [parse_pulse(p) for p in SCHEDULE_PULSES], per_pulse=per)
        print(f"bench_observer_schedule: {occ}: {len(models)} points in {time.time() - t0:.0f} s",
              file=sys.stderr, flush=True)
        rms = {"equilibrium": [], "scheduled": [], "scheduled, force each tick": []}
        for spec in pulses:
            pulse = parse_pulse(spec)
            tr = run_closed_loop(pulse, design, plant=plant)
            te = int(round(pulse.te_s / tr.dt_s))
            case = f"{occ} {pulse.name}"
            print(_row(case, "firmware", estimate_errors(tr.extra["a_chest_est_mps2"],
                                                         tr.extra["deflection_est_m"], None, tr, te)))
            each_tick = Sensing(force_period_ticks=1, force_age_ticks=0)
            estimates = (("equilibrium", models[:1], Sensing()), ("scheduled", models, Sensing()),
                         ("scheduled, force each tick", models, each_tick))
            for name, ms, sensing in estimates:
                r = replay(tr, ms, plant, sensing)
                e = estimate_errors(r["a_chest_mps2"], r["deflection_m"], r["excursion_m"], tr, te)
                rms[name].append(e[1])
                print(_row(case, name, e))
        ratio = np.mean(rms["equilibrium"]) / np.mean(rms["scheduled"])
        print(f"| {occ} | mean RMSE equilibrium / scheduled | {ratio:.1f}x | | | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
