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
    python benchmarks/tune_online.py --occupant h3-05f --mass 0.9,1,1.1 --grid '{"s_plan_fraction": [0.93]}'

``--mass X`` runs the loops and the belts on the occupant with every body's mass times X, the design
still made for his nominal model (what the one design meets unprepared, and what the force plan's
mass rule is tuned at: docs/ARCHITECTURE.md, "The occupant's mass in the force plan"). Several
factors, ``--mass 0.9,1,1.1`` (the evaluation's three), rank each setting on every mass: its pulses
meeting every goal, its pulses beyond the space and its score, each summed over the masses
(``sim.design.tuning.ranking_key``); the table then gives each mass's counts and mean CTI.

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

from rt.errors import InputError  # noqa: E402
from sim.crash.pulses import parse_pulse  # noqa: E402
from sim.design.design_file import make_design  # noqa: E402
from sim.design.settings import FORCE_PLAN_KEYS, TRAINING_PULSES, occupant_settings  # noqa: E402
from sim.design.tuning import baseline_summaries, online_score, ranking_key  # noqa: E402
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
    ap.add_argument("--mass", default="1",
                    help="run on the occupant with every body's mass times this (> 0; default 1), the "
                         "design made for his nominal mass; several, comma-separated (0.9,1,1.1): "
                         "ranked on all of them")
    args = ap.parse_args(argv)
    masses = _masses(args.mass)
    if isinstance(masses, str):
        print(f"tune_online: error: --mass {args.mass}: {masses}", file=sys.stderr)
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
    keys = list(args.grid)
    points = [dict(zip(keys, vals, strict=True)) for vals in itertools.product(*args.grid.values())]
    made = []  # each grid point's settings, made once: a point the settings refuse stops before any run
    for setting in points:
        try:
            made.append((setting, _with(settings, setting)))
        except InputError as exc:
            print(f"tune_online: error: grid point {json.dumps(setting)}: {exc}", file=sys.stderr)
            return 2
    pulses = [parse_pulse(p) for p in TRAINING_PULSES]
    runs, bases = [], []
    for m in masses:
        run_plant = plant
        if m != 1.0:
            run_plant, _ = varied_plant(body_mass_changes(m), occupant_params(args.occupant))
        runs.append(run_plant)
        bases.append(baseline_summaries(pulses, run_plant))
        cells = (f"{p.name} {s['cti']:.3f}" for p, s in zip(pulses, bases[-1].production, strict=True))
        print(f"production CTI{_at(m, masses)}: " + ", ".join(cells))
    rows = []
    t0 = time.time()
    for setting, st in made:
        design = make_design(None, plant=plant, settings=st)  # once: the masses run the same design
        scores = [online_score(st, plant, pulses, base, run_plant=run_plant, design=design)
                  for run_plant, base in zip(runs, bases, strict=True)]
        key = ranking_key(scores)
        rows.append((key, setting, scores))
        print(f"{len(rows)}: {setting} score {key[2]:.3f}, {key[1]} pulses beyond the space, "
              f"every goal on {-key[0]}{' (summed over the masses)' if len(masses) > 1 else ''} "
              f"({time.time() - t0:.0f} s)", flush=True)
    rows.sort(key=lambda r: r[0])
    if len(masses) == 1:
        _pulse_table(rows, pulses)
    else:
        _mass_table(rows, masses)
    return 0


def _masses(text: str) -> tuple[float, ...] | str:
    """The ``--mass`` factors (distinct, each finite and > 0), or what is wrong with them."""
    out = []
    for part in (p.strip() for p in text.split(",")):
        try:
            m = float(part)
        except ValueError:
            return f"{part!r} is not a number (expected factors > 0, comma-separated)"
        if not 0.0 < m < float("inf"):
            return f"{part} is not a finite factor > 0"
        if m in out:
            return f"{part} is given twice"
        out.append(m)
    return tuple(out)


def _at(m: float, masses) -> str:
    return f" at x{m:g}" if len(masses) > 1 or m != 1.0 else ""


def _pulse_table(rows, pulses) -> None:
    """Best first, each pulse's CTI, a3ms and excursion (one mass)."""
    print("\n| every goal | beyond the space | score | setting | mean CTI | "
          + " | ".join(p.name for p in pulses) + " |")
    print("| --- | --- | --- | --- | --- |" + " --- |" * len(pulses))
    for (n_met, n_over, score), setting, (r,) in rows[:15]:
        cells = [f"CTI {s['cti']:.3f}, {s['chest_a3ms_g']:.1f} g, {s['chest_excursion_max_m']:.3f} m"
                 for s in r.summaries]
        mean = sum(s["cti"] for s in r.summaries) / len(r.summaries)
        print(f"| {-n_met} | {n_over} | {score:.3f} | {json.dumps(setting)} | {mean:.3f} | "
              + " | ".join(cells) + " |")


def _mass_table(rows, masses) -> None:
    """Best first, each mass's pulses meeting every goal, pulses beyond the space and mean CTI."""
    print("\n| every goal | beyond the space | score | setting | "
          + " | ".join(f"x{m:g}: every goal, beyond, mean CTI" for m in masses) + " |")
    print("| --- | --- | --- | --- |" + " --- |" * len(masses))
    for (n_met, n_over, score), setting, scores in rows[:15]:
        cells = [f"{r.goals_met}, {r.pulses_over_space}, "
                 f"{sum(s['cti'] for s in r.summaries) / len(r.summaries):.3f}" for r in scores]
        print(f"| {-n_met} | {n_over} | {score:.3f} | {json.dumps(setting)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    raise SystemExit(main())
