"""Tune the one design's on-line reference over the training pulses: how its defaults were chosen.

For every combination of the knobs in the grid (``--grid`` JSON, keys of
``sim.design.settings.DesignSettings``, or ``noise.NAME`` for a field of its observer noise model
``sim.design.observer.NoiseModel``), the one design (``make_design(None)``) runs in the closed
loop (electric actuator, PreCrash on) on each of ``TRAINING_PULSES`` and the production passive belt
runs once per pulse. A combination scores ``max over pulses of CTI / CTI_production`` plus 10 per m
of excursion above the occupant's space (``--occupant``; 0.2 m for the 50th: the hard limit); the
table is printed best first, by the pulses on which every goal that the production belt, the low
limiter and the adaptive limiter can judge is met, then by the pulses on which the occupant leaves
the space, then by the score (``sim.design.tuning.online_score``). The evaluation pulses
(``sim.crash.pulses.EVALUATION_PULSES``) are not used here.

Usage::

    python benchmarks/tune_online.py                       # the default grid (~4 min on 2 cores)
    python benchmarks/tune_online.py --grid '{"s_plan_fraction": [1.1, 1.15]}'
    python benchmarks/tune_online.py --occupant h3-05f --grid '{"s_plan_fraction": [0.9, 1.0]}'
    python benchmarks/tune_online.py --occupant h3-95m --grid '{"hold_a_bar_g": [20, 25, 30, 40, 60]}'
    python benchmarks/tune_online.py --grid '{"plan": ["force"], "noise.sigma_bias_m": [0, 1e-3]}'
    python benchmarks/tune_online.py --occupant h3-95m --mass 1.1 --grid '{"plan_mass_exponent": [1, 1.25]}'

``--mass X`` runs the loops and the belts on the occupant with every body's mass times X, the design
still made for his nominal model (what the one design meets unprepared, and what the force plan's
mass rule is tuned at: docs/ARCHITECTURE.md, "The occupant's mass in the force plan").

The table gives each pulse's CTI and their mean (the pretensioner's hand-over was chosen on that
mean: docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from sim.crash.pulses import parse_pulse  # noqa: E402
from sim.design.settings import FORCE_PLAN_KEYS, TRAINING_PULSES, occupant_settings  # noqa: E402
from sim.design.tuning import baseline_summaries, online_score  # noqa: E402
from sim.model.occupants import DEFAULT_OCCUPANT, OCCUPANTS, body_mass_changes, occupant_params  # noqa: E402
from sim.model.plant import occupant_model  # noqa: E402
from sim.model.variation import varied_plant  # noqa: E402

GRID = {"s_plan_fraction": [1.05, 1.15, 1.25], "shape_factor": [0.55, 0.65, 0.8]}


def _with(settings, setting: dict):
    """``settings`` with the grid point ``setting``; a ``noise.NAME`` key sets the observer's noise model's
    field NAME (``sim.design.observer.NoiseModel``)."""
    noise = {k[len("noise."):]: v for k, v in setting.items() if k.startswith("noise.")}
    rest = {k: v for k, v in setting.items() if not k.startswith("noise.")}
    return replace(settings, **rest, **({"noise": replace(settings.noise, **noise)} if noise else {}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=json.loads, default=GRID, help="JSON object: setting -> list of values")
    ap.add_argument("--occupant", default=DEFAULT_OCCUPANT, choices=OCCUPANTS,
                    help="tune the one design made for this occupant (its space is the limit)")
    ap.add_argument("--mass", type=float, default=1.0,
                    help="run on the occupant with every body's mass times this (> 0; default 1), the "
                         "design made for his nominal mass")
    args = ap.parse_args(argv)
    if not 0.0 < args.mass < float("inf"):
        print(f"tune_online: error: --mass {args.mass}: expected a finite factor > 0", file=sys.stderr)
        return 2
    plant = occupant_model(args.occupant)
    settings = occupant_settings(plant.occupant)
    names = {f.name for f in fields(settings)} | {f"noise.{f.name}" for f in fields(settings.noise)}
    bad = sorted(set(args.grid) - names)  # to_dict drops a ride-down's plan keys
    if bad:
        print(f"tune_online: error: unknown setting {bad[0]!r}", file=sys.stderr)
        return 2
    plan_only = sorted(set(args.grid) & set(FORCE_PLAN_KEYS[1:]))
    if plan_only and settings.plan != "force" and "force" not in args.grid.get("plan", ()):
        print(f"tune_online: error: {plan_only[0]!r} is a force-plan setting: add \"plan\": [\"force\"] "
              "to the grid (a ride-down design does not have it)", file=sys.stderr)
        return 2
    pulses = [parse_pulse(p) for p in TRAINING_PULSES]
    runs = plant
    if args.mass != 1.0:
        runs, _ = varied_plant(body_mass_changes(args.mass), occupant_params(args.occupant))
    base = baseline_summaries(pulses, runs)
    cells = (f"{p.name} {s['cti']:.3f}" for p, s in zip(pulses, base.production, strict=True))
    print("production CTI: " + ", ".join(cells))
    rows = []
    t0 = time.time()
    keys = list(args.grid)
    for vals in itertools.product(*args.grid.values()):
        setting = dict(zip(keys, vals, strict=True))
        r = online_score(_with(settings, setting), plant, pulses, base, run_plant=runs)
        rows.append((r.key, setting, r.summaries))
        print(f"{len(rows)}: {setting} score {r.score:.3f}, {r.pulses_over_space} pulses beyond the space, "
              f"every goal on {r.goals_met} ({time.time() - t0:.0f} s)", flush=True)
    rows.sort(key=lambda r: r[0])
    print("\n| every goal | beyond the space | score | setting | mean CTI | "
          + " | ".join(p.name for p in pulses) + " |")
    print("| --- | --- | --- | --- | --- |" + " --- |" * len(pulses))
    for (n_met, n_over, score), setting, ss in rows[:15]:
        cells = [f"CTI {s['cti']:.3f}, {s['chest_a3ms_g']:.1f} g, {s['chest_excursion_max_m']:.3f} m"
                 for s in ss]
        mean = sum(s["cti"] for s in ss) / len(ss)
        print(f"| {-n_met} | {n_over} | {score:.3f} | {json.dumps(setting)} | {mean:.3f} | "
              + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
