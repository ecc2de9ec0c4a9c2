"""Tune the adaptive load limiter a car can carry: its levels and its choice per class and severity.

Every training pulse (``sim.design.settings.TRAINING_PULSES``) runs with every candidate level
(``sim.crash.baselines.ADAPTIVE_LEVELS_N``: 1-8 kN in 0.5 kN steps, the production pretensioner) for
each occupant (``sim.model.occupants.OCCUPANTS``); ``sim.crash.adaptive.tune`` then picks the
device's levels and the choice per (occupant class, severity band). The evaluation pulses are not
used. Writes ``sim/params/adaptive_limiter.toml`` with ``--write``; prints the table, each run's
CTI at its chosen level beside the clairvoyant best level's, and the largest belt force before the
firmware's detection tick against the lowest level (the level is switched at detection: a force
above the chosen level before then would make the held-from-start model wrong).

Usage::

    python benchmarks/tune_adaptive.py            # ~2-4 min on 2 cores
    python benchmarks/tune_adaptive.py --write    # and write the table
    python benchmarks/tune_adaptive.py --check    # exit 1 if the committed table is not what it tunes
    python benchmarks/tune_adaptive.py --quick    # one pulse, two levels, two occupants: it runs
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SPLIT_KPH = 45.0  # between the 30-44 km/h training pulses and the 50-64 km/h ones
N_LEVELS = 3


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write sim/params/adaptive_limiter.toml")
    ap.add_argument("--check", action="store_true",
                    help="exit 1 if sim/params/adaptive_limiter.toml differs from the table tuned now")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    import numpy as np

    from sim.crash.adaptive import TABLE_FILE, severity_band, table_toml, tune
    from sim.crash.baselines import ADAPTIVE_LEVELS_N, _run
    from sim.crash.pulses import parse_pulse
    from sim.crash.restraint import PRODUCTION, Passive
    from sim.design.detection import firmware_detection_tick
    from sim.design.settings import TRAINING_PULSES, occupant_settings
    from sim.model.occupants import OCCUPANTS
    from sim.model.plant import occupant_model

    pulses, levels, occupants, n_levels = TRAINING_PULSES, ADAPTIVE_LEVELS_N, OCCUPANTS, N_LEVELS
    if args.quick:
        pulses, levels, occupants, n_levels = ("ncap56",), (2000.0, 4000.0), OCCUPANTS[:2], 1
    t0 = time.time()
    runs, spaces, before = {}, {}, {}
    for occ_name in occupants:
        plant = occupant_model(occ_name)
        occ = plant.occupant
        spaces[occ.class_id] = occ.space_m
        for spec in pulses:
            pulse = parse_pulse(spec)
            band = severity_band(pulse, SPLIT_KPH)
            k_det = firmware_detection_tick(pulse, occupant_settings(occ))
            by = {}
            for lv in levels:
                belt = Passive(load_limit_n=lv, pretensioner_m=PRODUCTION.pretensioner_m)
                _tr, s = _run(pulse, belt, plant)
                by[lv] = s
                before[(occ.class_id, spec, lv)] = float(np.max(_tr.f_belt_n[: k_det + 1]))
            runs[(occ.class_id, band, spec)] = by
            _log(f"{occ_name} {spec}: {band} band ({time.time() - t0:.0f} s)")
    chosen, choice, total, over = tune(runs, spaces, n_levels=n_levels)
    source = (f"tuned on {len(pulses)} training pulses x {len(occupants)} occupants, levels from "
              f"{len(levels)} candidates, split {SPLIT_KPH:g} km/h, total CTI {total:.4f}")
    text = table_toml(chosen, SPLIT_KPH, choice, source)
    print("# The adaptive load limiter, tuned" + (" (quick: not a tuning)" if args.quick else ""))
    print()
    print(f"levels: {', '.join(f'{v / 1e3:g} kN' for v in chosen)}; split {SPLIT_KPH:g} km/h closing speed")
    print()
    print("| class | band | pulse | level | CTI | excursion (m) | best level | best CTI | "
          "force before detection (N) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for (cid, band, spec), by in sorted(runs.items()):
        lv = choice[(cid, band)]
        ok = {v: s for v, s in by.items() if s["chest_excursion_max_m"] <= spaces[cid]} or by
        best = min(ok, key=lambda v, ok=ok: ok[v]["cti"])
        print(f"| {cid} | {band} | {spec} | {lv:.0f} | {by[lv]['cti']:.3f} | "
              f"{by[lv]['chest_excursion_max_m']:.3f} | {best:.0f} | {by[best]['cti']:.3f} | "
              f"{before[(cid, spec, lv)]:.0f} |")
    print()
    print(f"total CTI {total:.4f} over {len(runs)} runs, excursion beyond the space where a level "
          f"keeps it {over:.4f} m ({time.time() - t0:.0f} s)")
    path = ROOT / "sim" / "params" / TABLE_FILE
    if args.write and over > 0.0:
        _log("not written: the table leaves runs beyond their space that a level keeps within it")
        return 1
    if args.write and not args.quick:
        path.write_text(text, encoding="utf-8")
        _log(f"wrote {path}")
    if args.check and not args.quick and path.read_text(encoding="utf-8") != text:
        _log(f"{path} is not the table tuned now: run benchmarks/tune_adaptive.py --write")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
