"""The firmware's one design on crashes it was not tuned on (issue 11's evaluation), as Markdown tables.

1. Evaluation: per case of ``sim.crash.pulses.EVALUATION_PULSES`` x occupant (nominal; every body mass
   x0.9 and x1.1, through ``--plant-param``'s mechanism, ``sim.model.variation.varied_plant``; the
   retractor's spool mass is the device's, not the occupant's, and stays) the chest a3ms (g), CTI,
   chest deflection (mm) and excursion (m) of the one design (``make_design(None)``, made once for the
   nominal occupant, as a car is flashed once), the per-pulse clairvoyant design
   (``make_design(pulse)``, made for the nominal occupant: 30-40 s per pulse, the CTI search) and the
   production passive belt (``sim.crash.baselines.production``: pyro pretensioner 100 mm + 4 kN limiter),
   all with the default (electric) actuator and the default pre-crash sensor. The goals (issue 11):
   excursion <= 0.2 m; CTI no worse than production; a3ms within 10 % of the per-pulse design; on the
   48-64 km/h cases a3ms and CTI >= 15 % below production. The last column names the goals missed
   and by how much.
2. Misuse (``sim.crash.pulses.MISUSE_PULSES``, nominal occupant, one design): fired (the core went ACTIVE)?,
   the largest command and belt force.
3. The fire / no-fire boundary of the detection rule in km/h of a barrier-like pulse (haversine,
   120 ms; ``sim.design.detection.detection_tick``, bisected to 0.05 km/h).

Runs serially and prints progress to stderr; the tables go to stdout and, with ``--out FILE``, to FILE.
Not a test: the asserted part is tests/test_agnostic.py and tests/test_misuse.py.

Usage: ``.venv/bin/python benchmarks/bench_agnostic.py [--out FILE] [--pulse NAME ...]
[--no-per-pulse] [--quick]``

``--quick``: the shipped one design (``rt._generated.design_tables``, ``benchmarks/quick_design.py``;
made now only if those tables are stale), one pulse (the first of ``EVALUATION_PULSES`` unless
``--pulse``), no per-pulse designs, three misuse cases; the occupants and the boundary as in full. For
the test that keeps the script from going stale: its tables are then a smoke run, not the evaluation.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

#: the occupant's body masses (the flattened parameter names, sim/params/hybrid3_50th.toml)
OCCUPANT_MASSES = ("pelvis_mass_kg", "thorax_mass_kg", "sternum_mass_kg", "clavicle_mass_kg", "neck_mass_kg",
                   "head_mass_kg", "upper_arm_mass_kg", "lower_arm_mass_kg", "thigh_mass_kg",
                   "lower_leg_mass_kg")
OCCUPANTS = {"nominal": 1.0, "masses x0.9": 0.9, "masses x1.1": 1.1}
S0_M = 0.2
A3MS_WITHIN = 0.10  # of the per-pulse design's
REDUCTION = 0.15  # below production, on the 48-64 km/h cases
HIGH_SPEED_KPH = (48.0, 64.0)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _summary(tr) -> dict:
    from sim.injury.metrics import trace_injury_summary

    return trace_injury_summary(tr)


def occupant_plants() -> dict:
    """``{label: DesignModel}`` of the occupants (module docstring)."""
    from sim.model.plant import DesignModel
    from sim.model.variation import varied_plant

    out = {}
    for label, f in OCCUPANTS.items():
        out[label] = DesignModel() if f == 1.0 else varied_plant([f"{n}=x{f:g}" for n in OCCUPANT_MASSES])[0]
    return out


def goals_missed(pulse, one: dict, per_pulse: dict | None, prod: dict) -> list[str]:
    """The issue's goals the one design misses on a case, each with its size."""
    miss = []
    if one["chest_excursion_max_m"] > S0_M:
        miss.append(f"excursion +{(one['chest_excursion_max_m'] - S0_M) * 1e3:.1f} mm")
    if one["cti"] > prod["cti"]:
        miss.append(f"CTI {one['cti'] / prod['cti'] - 1:+.1%} vs production")
    if per_pulse is not None and one["chest_a3ms_g"] > (1 + A3MS_WITHIN) * per_pulse["chest_a3ms_g"]:
        miss.append(f"a3ms {one['chest_a3ms_g'] / per_pulse['chest_a3ms_g'] - 1:+.1%} vs per-pulse")
    v_kph = pulse.impact_speed_mps * 3.6
    if HIGH_SPEED_KPH[0] - 1e-9 <= v_kph <= HIGH_SPEED_KPH[1] + 1e-9:
        for key, name in (("chest_a3ms_g", "a3ms"), ("cti", "CTI")):
            if one[key] > (1 - REDUCTION) * prod[key]:
                miss.append(f"{name} only {1 - one[key] / prod[key]:.1%} below production")
    return miss


def _fmt(s: dict | None) -> str:
    if s is None:
        return "- | - | - | -"
    return (f"{s['chest_a3ms_g']:.1f} | {s['cti']:.3f} | {s['chest_deflection_max_mm']:.1f} | "
            f"{s['chest_excursion_max_m']:.3f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="also write the Markdown to FILE")
    ap.add_argument("--pulse", action="append", default=None, help="an EVALUATION_PULSES name (repeatable)")
    ap.add_argument("--no-per-pulse", action="store_true", help="skip the per-pulse designs (30-40 s each)")
    ap.add_argument("--quick", action="store_true",
                    help="shipped one design, one pulse, no per-pulse designs, 3 misuse cases (a smoke run)")
    args = ap.parse_args(argv)
    if args.quick:
        args.no_per_pulse = True

    import numpy as np

    from rt.enums import ACTIVE
    from sim.crash.baselines import production
    from sim.crash.pulses import EVALUATION_PULSES, MISUSE_PULSES, parse_pulse
    from sim.design.design_file import make_design
    from sim.design.detection import BOUNDARY_DURATION_MS, fire_boundary_kph
    from sim.design.settings import DesignSettings
    from sim.loop.closed_loop import run_closed_loop

    names = args.pulse or list(EVALUATION_PULSES)[:1 if args.quick else None]
    unknown = [n for n in names if n not in EVALUATION_PULSES]
    if unknown:
        ap.error(f"unknown pulse {unknown[0]!r} (expected one of {', '.join(EVALUATION_PULSES)})")
    plants = occupant_plants()
    nominal = plants["nominal"]
    t0 = time.perf_counter()
    if args.quick:
        from quick_design import quick_one_design

        one, one_source = quick_one_design(nominal)
    else:
        one, one_source = make_design(None, plant=nominal), None
    t_one = time.perf_counter() - t0
    _log(f"one design: {t_one:.1f} s")
    import subprocess

    root = Path(__file__).parents[1]
    rev = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                         cwd=root).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                           text=True, cwd=root).stdout.strip()
    cmd = ("python benchmarks/bench_agnostic.py" + (" --quick" if args.quick else "")
           + (f" --out {args.out}" if args.out else ""))
    made = (f"One design made in {t_one:.0f} s" if one_source is None else
            f"One design: {one_source} (--quick: a smoke run, not the evaluation)")
    lines = ["# The one design on crashes it was not tuned on", "",
             f"Generated by `{cmd}` at git revision `{rev or 'unknown'}`"
             f"{' (with uncommitted changes)' if dirty else ''}; do not edit by hand.", "",
             f"{made}; electric actuator, default pre-crash sensor; "
             "a3ms g | CTI | chest deflection mm | excursion m per restraint. Per-pulse: the clairvoyant "
             "design made for the pulse and the nominal occupant.", "",
             "| pulse | occupant | one design | per-pulse design | production passive | ref source | "
             "goals missed (one design) |",
             "|---|---|---|---|---|---|---|"]
    t_pp = []
    n_cases = n_ok = 0
    for name in names:
        pulse = parse_pulse(EVALUATION_PULSES[name])
        pp = None
        if not args.no_per_pulse:
            t = time.perf_counter()
            pp = make_design(pulse, plant=nominal)
            t_pp.append(time.perf_counter() - t)
            _log(f"{name}: per-pulse design {t_pp[-1]:.1f} s")
        for occ, plant in plants.items():
            tr = run_closed_loop(pulse, one, plant=plant)
            s_one = _summary(tr)
            s_pp = None if pp is None else _summary(run_closed_loop(pulse, pp, plant=plant))
            s_prod = production(pulse, plant).summary
            miss = goals_missed(pulse, s_one, s_pp, s_prod)
            n_cases += 1
            n_ok += not miss
            lines.append(f"| {name} | {occ} | {_fmt(s_one)} | {_fmt(s_pp)} | {_fmt(s_prod)} | "
                         f"{tr.meta['ref_source']} | {'; '.join(miss) or 'none'} |")
            _log(lines[-1])
    lines += ["", f"{n_ok} of {n_cases} cases meet every goal"
              + ("" if args.no_per_pulse else " (the a3ms goal against the per-pulse design included)") + "."]
    if t_pp:
        lines.append(f"Per-pulse design: {np.median(t_pp):.0f} s median, {max(t_pp):.0f} s max per pulse.")
    lines += ["", "## Misuse (nominal occupant, one design)", "",
              "| case | fired | max command N | max belt force N |", "|---|---|---|---|"]
    for name, spec in list(MISUSE_PULSES.items())[::3 if args.quick else 1]:
        tr = run_closed_loop(parse_pulse(spec), one, plant=nominal)
        fired = bool(np.any(tr.extra["state"] == ACTIVE))
        lines.append(f"| {name} | {'yes' if fired else 'no'} | {np.max(tr.extra['f_cmd_n']):.1f} | "
                     f"{np.max(tr.f_belt_n):.1f} |")
        _log(lines[-1])
    lo, hi = fire_boundary_kph(DesignSettings())
    lines += ["", f"Standby force: {one['controller']['f_pretension_n']:.1f} N.", "",
              "## Fire / no-fire boundary", "",
              f"Haversine barrier-like pulse of {BOUNDARY_DURATION_MS:g} ms: no fire at {lo:.2f} km/h, "
              f"fire at {hi:.2f} km/h."]
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    if args.out is not None:
        tmp = args.out.with_name(f".tmp.{args.out.name}")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(args.out)
    _log(f"total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
