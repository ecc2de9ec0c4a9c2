"""The two on-line plans of the one design against the belts a car can carry, case by case (issue 22).

Per case (a pulse x occupant: every body mass x0.9, x1, x1.1, ``bench_agnostic.occupant_plants``),
the CTI, chest a3ms (g) and chest excursion (m) of

* ``production`` (pyro 100 mm + 4 kN), ``low-limiter`` (pyro + 2 kN) and ``best-adaptive`` (the
  clairvoyant limiter: the level of 1-8 kN with the lowest CTI within 0.2 m), ``sim.crash.baselines``;
* ``ride-down``: the one design as shipped (``make_design(None)``: the on-line ride-down plan that
  the PI controller tracks);
* ``force plan``: the same design with ``plan = "force"`` (``rt.reference.ForcePlanReference``),

all with the electric actuator and the default pre-crash sensor, the designs made once for the
nominal occupant (as a car is flashed once). Then, per plan, how many cases meet each goal of issue
22's table that these baselines can judge: excursion <= 0.2 m; a3ms <= production's; CTI <= the low
limiter's where it keeps the space; CTI <= the clairvoyant limiter's. ``--set train`` runs the
pulses the plans were tuned on (``TRAINING_PULSES``), ``--set eval`` (default) the evaluation
pulses (``EVALUATION_PULSES``) that no tuning used.

Usage: ``.venv/bin/python benchmarks/bench_plans.py [--set eval|train] [--out FILE] [--quick]``;
``--quick``: ncap56 for the nominal occupant only (the test that keeps the script from going stale).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_agnostic import occupant_plants  # noqa: E402

S0_M = 0.2
KEYS = ("cti", "chest_a3ms_g", "chest_excursion_max_m")


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _keep(s: dict) -> dict:
    return {k: float(s[k]) for k in KEYS}


def run_case(pulse, plant, designs: dict) -> dict:
    """``{row: {cti, chest_a3ms_g, chest_excursion_max_m}}`` of one case (module docstring)."""
    from sim.crash.baselines import best_adaptive, low_limiter, production
    from sim.injury.metrics import trace_injury_summary
    from sim.loop.closed_loop import run_closed_loop

    rows = {"production": _keep(production(pulse, plant).summary),
            "low-limiter": _keep(low_limiter(pulse, plant).summary)}
    b = best_adaptive(pulse, plant)
    rows["best-adaptive"] = {**_keep(b.summary), "level_n": b.restraint.load_limit_n}
    for name, d in designs.items():
        tr = run_closed_loop(pulse, d, plant=plant, seed=1)
        rows[name] = _keep(trace_injury_summary(tr))
    return rows


def goals(rows: dict, plan: str) -> dict:
    """Issue 22's goals these baselines judge, for ``plan``'s row of a case: True met, None n/a."""
    r, low = rows[plan], rows["low-limiter"]
    return {"excursion <= 0.2 m": r["chest_excursion_max_m"] <= S0_M,
            "a3ms <= production": r["chest_a3ms_g"] <= rows["production"]["chest_a3ms_g"],
            "CTI <= low limiter (where it keeps the space)":
                r["cti"] <= low["cti"] if low["chest_excursion_max_m"] <= S0_M else None,
            "CTI <= clairvoyant limiter": r["cti"] <= rows["best-adaptive"]["cti"]}


def tables(results: list, plans: tuple) -> str:
    head = ["case", "production", "low-limiter", "best-adaptive (level)"] + list(plans)
    lines = ["CTI / a3ms (g) / excursion (m) per case; electric actuator, designs made once for the nominal "
             "occupant.", "", "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for case, rows in results:
        cells = [case]
        for k in head[1:]:
            name = "best-adaptive" if k.startswith("best-adaptive") else k
            r = rows[name]
            cell = f"{r['cti']:.3f} / {r['chest_a3ms_g']:.1f} / {r['chest_excursion_max_m']:.3f}"
            if name == "best-adaptive":
                cell += f" ({r['level_n'] / 1e3:.1f} kN)"
            cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Goals met (of the cases where the goal applies)", "",
              "| goal | " + " | ".join(plans) + " |", "|" + " --- |" * (len(plans) + 1)]
    names = list(goals(results[0][1], plans[0]))
    for g in names:
        cells = []
        for p in plans:
            v = [goals(rows, p)[g] for _, rows in results]
            n = [x for x in v if x is not None]
            cells.append(f"{sum(n)} of {len(n)}")
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    mean = [f"{statistics.mean(rows[p]['cti'] for _, rows in results):.3f}" for p in plans]
    lines.append("| mean CTI | " + " | ".join(mean) + " |")
    worst = [f"{max(rows[p]['chest_excursion_max_m'] for _, rows in results):.3f}" for p in plans]
    lines.append("| largest excursion (m) | " + " | ".join(worst) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", choices=("eval", "train"), default="eval")
    ap.add_argument("--out", default=None)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    from sim.crash.pulses import EVALUATION_PULSES, parse_pulse
    from sim.design.design_file import make_design
    from sim.design.settings import TRAINING_PULSES, DesignSettings

    t0 = time.time()
    _log("designs: the one design (ride-down) and its force-plan twin (up to a minute each when not cached)")
    designs = {"ride-down": make_design(None),
               "force plan": make_design(None, settings=DesignSettings(plan="force"))}
    occupants = occupant_plants()
    pulses = dict(EVALUATION_PULSES) if args.set == "eval" else {p: p for p in TRAINING_PULSES}
    if args.quick:
        pulses, occupants = {"ncap56": "ncap56"}, {"nominal": occupants["nominal"]}
    results = []
    n = len(pulses) * len(occupants)
    for name, spec in pulses.items():
        pulse = parse_pulse(spec)
        for label, plant in occupants.items():
            results.append((f"{name}, {label}", run_case(pulse, plant, designs)))
            _log(f"[{len(results)}/{n}] {name}, {label} ({time.time() - t0:.0f} s)")
    cmd = "python benchmarks/bench_plans.py " + " ".join(argv if argv is not None else sys.argv[1:])
    made = ", ".join(f"{k} {d['hash'][:12]}" for k, d in designs.items())
    text = (f"# The on-line plans against the belts a car can carry ({args.set} set"
            f"{', quick' if args.quick else ''})\n\nMade by `{cmd.strip()}` from the designs (sha256) "
            f"{made}.\n\n" + tables(results, tuple(designs)))
    print(text)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
