"""Where the one design's CTI goes: from the design the car carries towards the yardsticks, one piece
swapped at a time for its ideal counterpart (issue 22, item 2).

Per pulse (nominal occupant, electric actuator, seed 1), the CTI of each step, every step keeping the
swaps before it:

1. ``one design``: the firmware's detection (1.5 m/s in 20 ms), the on-line plan, the observer's
   estimate, the electric device (``make_design(None)``);
2. ``+ detection at contact``: the one design with the per-pulse rule (0.04 m/s in 2 ms: it fires
   within a few ms of contact, and on misuse too, so no car could carry it);
3. ``+ true chest``: the controller fed the plant's true chest acceleration (``feedback="true"``);
4. ``+ ideal force source``: the design made for the ``ideal`` actuator (0-16 kN, no lag, no
   envelope, no pretensioner), objective CTI as the device's, still with the on-line plan;
5. ``per-pulse design``: the clairvoyant plan (the paper's reference from the whole pulse, the
   per-pulse detection), electric device (``make_design(pulse)``: 30-40 s per pulse);
6. with ``--bound``: ``bound (firmware detection)`` and ``bound (per-pulse detection)``,
   ``sim.analysis.force_bound``, electric range, objective CTI, 35 mm (minutes per pulse).

Each step's change against the one before is the share of that piece in the gap. Only where the
steps move the CTI down is the piece a loss; a step that raises it says the ideal piece does not
suit the rest of this design (the plan was tuned with the device and the estimate it has).

Usage: ``.venv/bin/python benchmarks/bench_decompose.py [--set train|eval] [--pulse SPEC ...]
[--bound] [--bound-evals N] [--out FILE] [--quick]``; ``--quick``: ncap56, steps 1-4 (the test
that keeps the script from going stale).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _cti(tr) -> float:
    from sim.injury.metrics import trace_injury_summary

    return float(trace_injury_summary(tr)["cti"])


def designs() -> dict:
    """The pulse-independent designs of steps 1, 2 and 4."""
    from sim.design.design_file import make_design
    from sim.design.settings import DesignSettings
    from sim.devices.actuator_kinds import default_spec

    st = DesignSettings()
    # detection at contact needs no arming (and its 2 ms window is shorter than the armed rule's)
    contact = replace(st, crash_detect_dv_mps=st.per_pulse_detect_dv_mps,
                      crash_detect_window_ticks=st.per_pulse_detect_window_ticks, precrash_arm_kph=None)
    return {"one": make_design(None), "contact": make_design(None, settings=contact),
            # the CTI objective as the device's design (the ideal kind's default would be a3ms)
            "ideal": make_design(None, settings=replace(contact, actuator=default_spec("ideal"),
                                                        objective="cti"))}


def steps(pulse, plant, des: dict, *, per_pulse: bool, bound: bool, bound_evals: int) -> dict:
    """``{step: CTI}`` of one pulse (module docstring)."""
    from sim.loop.closed_loop import run_closed_loop

    out = {"one design": _cti(run_closed_loop(pulse, des["one"], plant=plant, seed=1)),
           "+ detection at contact": _cti(run_closed_loop(pulse, des["contact"], plant=plant, seed=1)),
           "+ true chest": _cti(run_closed_loop(pulse, des["contact"], plant=plant, seed=1, feedback="true")),
           "+ ideal force source": _cti(run_closed_loop(pulse, des["ideal"], plant=plant, seed=1,
                                                       feedback="true"))}
    if per_pulse:
        from sim.design.design_file import make_design

        per = make_design(pulse, plant=plant)
        out["per-pulse design"] = _cti(run_closed_loop(pulse, per, plant=plant, seed=1))
    if bound:
        from sim.analysis.compare import Row, bound_row
        from sim.crash.baselines import best_adaptive, low_limiter
        from sim.devices.actuator_kinds import ActuatorSpec

        one = des["one"]
        act = ActuatorSpec.from_design(one["actuator"])
        warm = [Row(b.name, "passive", b.trace)
                for b in (low_limiter(pulse, plant), best_adaptive(pulse, plant))]
        for start in ("firmware", "per-pulse"):
            name = f"bound ({start} detection)"
            r = bound_row(pulse, one, act, plant=plant, max_evals=bound_evals, warm=warm, start=start)
            out[name] = _cti(r.trace)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", choices=("train", "eval"), default="train")
    ap.add_argument("--pulse", action="append", default=None)
    ap.add_argument("--bound", action="store_true")
    ap.add_argument("--bound-evals", type=int, default=1500)
    ap.add_argument("--out", default=None)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    from sim.crash.pulses import EVALUATION_PULSES, parse_pulse
    from sim.design.settings import TRAINING_PULSES
    from sim.model.plant import DesignModel

    t0 = time.time()
    if args.pulse:
        pulses = {p: p for p in args.pulse}
    elif args.set == "eval":
        pulses = dict(EVALUATION_PULSES)
    else:
        pulses = {p: p for p in TRAINING_PULSES}
    if args.quick:
        pulses = {"ncap56": "ncap56"}
    _log("designs: the one design, with detection at contact, for the ideal source (a minute each if not "
         "cached)")
    des = designs()
    plant = DesignModel()
    rows = []
    for i, (name, spec) in enumerate(pulses.items()):
        rows.append((name, steps(parse_pulse(spec), plant, des, per_pulse=not args.quick, bound=args.bound,
                                 bound_evals=args.bound_evals)))
        _log(f"[{i + 1}/{len(pulses)}] {name} ({time.time() - t0:.0f} s)")
    names = list(rows[0][1])
    cmd = "python benchmarks/bench_decompose.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = ["# Where the one design's CTI goes", "",
             f"Made by `{cmd.strip()}`; nominal occupant, seed 1. Each cell: CTI (change against the step "
             "before).", "", "| pulse | " + " | ".join(names) + " |", "|" + " --- |" * (len(names) + 1)]
    for name, r in rows:
        cells, prev = [], None
        for k in names:
            cells.append(f"{r[k]:.3f}" + ("" if prev is None else f" ({r[k] - prev:+.3f})"))
            prev = r[k] if not k.startswith("bound") else prev
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
