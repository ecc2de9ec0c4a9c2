"""The occupant family's goal table from a campaign of ``examples/family.toml`` (issue 23).

Reads the campaign folder's ``results.parquet`` (``activebelt campaign``) and judges every crash
(pulse x occupant x mass) of the controlled belt against the goals of the issue, per occupant:

* production (``passive:load_limit_kn=4,pretensioner_mm=100``): a3ms never above it; CTI at least 15 %
  below it from 30 km/h closing speed, never above it below;
* the fixed low limiter (2 kN with the pretensioner): CTI never above it wherever that belt keeps the
  occupant within its space;
* the adaptive limiter a car can carry (``adaptive``): CTI never above it;
* the clairvoyant best adaptive limiter (the lowest CTI of the 1-8 kN levels that keeps the occupant
  within its space): CTI never above it where the bound is at least 5 % below it (without a bound
  campaign every case is counted);
* with ``--bound FOLDER`` (a campaign of ``examples/family_bound.toml``: ``runner = "bound"``, the CTI
  bound from the firmware's own detection tick for each crash): CTI <= 1.10 x the bound; and where the
  bound itself is above 0.85 x production's CTI (from 30 km/h) and the one design misses that goal,
  it is one the bound shows cannot be reached: listed with the bound's figure instead of being
  counted. A bound counts only as the CTI bound from the firmware's detection, warm-started from the
  very design the controlled run ran (the hashes); a crash without such a bound row counts as not
  shown (``--bounded-only`` judges only the crashes the bound campaign has); each bounded crash is
  listed with the bound's force commanded through the device (``device_cti``: how fair the bound is
  to the device);
* not here: the frame absent / stale / wrong (tests/test_family.py, on ncap56) and misuse
  (tests/test_family.py, every class). The controlled runs are each occupant's own one design, which
  the family's design set runs bit for bit with a valid frame (tests/test_family.py);
* the occupant's own limits: excursion within its space, chest deflection at most its design limit
  + 1 mm.

Prints (and with ``--out`` writes) a Markdown report: the counts per occupant and goal, the goals the
bound shows cannot be reached, then every miss with its margin. ``--quick`` makes a two-crash campaign
and its bound campaign first (for the test of the benchmarks).
"""

from __future__ import annotations

import argparse
import functools
import math
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# the goal rules (sim.injury.goals); tests/test_family.py reads margins through this module
from sim.injury.goals import (  # noqa: E402
    ADAPTIVE,
    GOALS,
    LOW,
    PRODUCTION,
    REDUCTION,
    UNREACHABLE,
    V_GOAL_KPH,
    margins,
)

CONTROLLED = "controlled"


@functools.cache
def closing_kph(pulse_spec: str) -> float:
    """The closing (impact) speed of a pulse (km/h): what the 30 km/h rule of the goal is stated in
    (not the velocity change, which holds the rebound)."""
    from sim.crash.pulses import parse_pulse
    from sim.devices.precrash import true_closing_speed_mps

    return true_closing_speed_mps(parse_pulse(pulse_spec)) * 3.6


def crash_of(r: dict) -> tuple:
    """A row's crash ``(pulse, occupant, mass)`` (a campaign without the occupant factors: the 50th
    male at x1)."""
    return (r["factor.pulse"], r.get("factor.occupant") or r.get("occupant") or "h3-50m",
            r.get("factor.occupant_mass", 1.0))


def bound_rows(rows: list[dict]) -> tuple[dict, list[tuple]]:
    """The bound campaign's rows by crash (:func:`crash_of`), and its failed cases."""
    out, failed = {}, []
    for r in rows:
        key = crash_of(r)
        if r.get("status") != "ok":
            failed.append((*key, "bound", str(r.get("error", ""))[:80]))
        else:
            out[key] = r
    return out, failed


def judge(rows: list[dict], bounds: dict | None = None, bound_failed=()) -> tuple[list[dict], list[tuple]]:
    """One record per crash with a controlled row (its factors, the controlled figures and margins),
    and the crashes that cannot be judged: a failed case, a restraint missing, or (with ``bounds``,
    :func:`bound_rows`) its bound missing, not the CTI bound from the firmware's detection, or made
    from another design than the controlled run's. ``bound_failed``: the crashes whose bound case
    failed (listed by :func:`bound_rows` already)."""
    crashes: dict = {}
    failed = []
    for r in rows:
        key = crash_of(r)
        if r.get("status") != "ok":
            failed.append((*key, r["factor.restraint"], str(r.get("error", ""))[:80]))
            continue
        crashes.setdefault(key, {})[r["factor.restraint"]] = r
    out = []
    for (pulse, occ, mass), by in sorted(crashes.items()):
        missing = [k for k in (CONTROLLED, PRODUCTION, LOW, ADAPTIVE) if k not in by]
        if missing:
            failed.append((pulse, occ, mass, missing[0], "no run"))
            continue
        ctrl = by[CONTROLLED]
        bound = None
        if bounds is not None:
            bound = bounds.get((pulse, occ, mass))
            if bound is None:
                if (pulse, occ, mass) not in bound_failed:
                    failed.append((pulse, occ, mass, "bound", "no run"))
                continue
            if (bound.get("objective"), bound.get("start")) != ("cti", "firmware"):
                failed.append((pulse, occ, mass, "bound", f"a bound of {bound.get('objective')} from the "
                               f"{bound.get('start')} detection, not the CTI from the firmware's"))
                continue
            if bound.get("occupant_design_hash") is None or bound.get("occupant_design_hash") != \
                    ctrl.get("design_hash"):
                failed.append((pulse, occ, mass, "bound", "not warm-started from the design the "
                               "controlled run ran"))
                continue
        v_kph = closing_kph(pulse)
        out.append({"pulse": pulse, "occupant": occ, "mass": mass, "cti": ctrl["cti"],
                    "a3ms": ctrl["chest_a3ms_g"], "production_cti": by[PRODUCTION]["cti"],
                    "bound_cti": None if bound is None else bound["cti"],
                    "bound_device": None if bound is None else (bound.get("device_cti"),
                                                                bound.get("device_chest_excursion_max_m")),
                    "bound_search": None if bound is None else bound.get("search") or "ideal",
                    "excursion": ctrl["chest_excursion_max_m"], "space": ctrl["occupant_space_m"],
                    "margins": margins(ctrl, by, v_kph, bound)})
    return out, failed


def _allowed(margin) -> bool:
    """A goal met, or one the bound shows cannot be reached."""
    return margin is UNREACHABLE or margin >= 0.0


def report(records: list[dict], source: str, failed=()) -> str:
    occupants = sorted({r["occupant"] for r in records})
    lines = ["# The occupant family: the one design per occupant against the belts a car can carry", "",
             f"Made by `python benchmarks/family_report.py` from {source}. Each crash is a pulse x "
             "occupant x mass; a goal is met when its margin is >= 0 (sim/injury/goals.py states each "
             "goal).", "",
             "| goal | " + " | ".join(occupants) + " |", "| --- |" + " --- |" * len(occupants)]
    for g in GOALS:
        if all(r["margins"][g] == math.inf for r in records):
            continue  # e.g. the bound's goal without a bound campaign
        cells = []
        for o in occupants:
            rs = [r for r in records if r["occupant"] == o]
            applies = [r for r in rs if r["margins"][g] not in (math.inf, UNREACHABLE)]
            met = sum(r["margins"][g] >= 0.0 for r in applies)
            cells.append(f"{met} / {len(applies)}")
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    lines.append("| every goal (that the bound allows) | " + " | ".join(
        f"{sum(all(_allowed(m) for m in r['margins'].values()) for r in records if r['occupant'] == o)} / "
        f"{sum(r['occupant'] == o for r in records)}" for o in occupants) + " |")
    bounded = [r for r in records if r["bound_cti"] is not None]
    if bounded:
        lines += ["", "| occupant | mean CTI (one design) | mean CTI (the bound) | one design / bound, "
                  "worst |", "| --- | --- | --- | --- |"]
        for o in occupants:
            rs = [r for r in bounded if r["occupant"] == o]
            if rs:
                lines.append(f"| {o} | {sum(r['cti'] for r in rs) / len(rs):.3f} | "
                             f"{sum(r['bound_cti'] for r in rs) / len(rs):.3f} | "
                             f"{max(r['cti'] / r['bound_cti'] for r in rs):.3f} |")
        lines += ["", "Each bounded crash; the bound's force is an ideal source's within the device's range "
                  "and rate (marked \"device\": searched through the device itself), and \"on the device\" "
                  "is that force commanded through the device (lag, power, direction, pretensioner): where "
                  "that run keeps the space, the best the device allows lies between the two:",
                  "",
                  "| pulse | occupant | mass | one design: CTI / excursion (m) | the bound: CTI | "
                  "on the device: CTI / excursion (m) | space (m) | one design / bound |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in bounded:
            d_cti, d_exc = r["bound_device"]
            device = "not run" if d_cti is None else f"{d_cti:.3f} / {d_exc:.3f}"
            mark = " (device)" if r["bound_search"] == "device" else ""
            lines.append(f"| {r['pulse']} | {r['occupant']} | x{r['mass']:g} | {r['cti']:.3f} / "
                         f"{r['excursion']:.3f} | {r['bound_cti']:.3f}{mark} | {device} | {r['space']:.3f} | "
                         f"{r['cti'] / r['bound_cti']:.3f} |")
    unreachable = [r for r in records if r["margins"]["cti_vs_production"] is UNREACHABLE]
    if unreachable:
        lines += ["", "## Goals the bound shows cannot be reached", "",
                  f"CTI at least {REDUCTION:.0%} below production's from {V_GOAL_KPH:g} km/h, missed by the "
                  f"one design where the bound itself is above {1 - REDUCTION:.2f} x production's CTI:", "",
                  "| pulse | occupant | mass | bound CTI | production CTI | bound / production |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for r in unreachable:
            lines.append(f"| {r['pulse']} | {r['occupant']} | x{r['mass']:g} | {r['bound_cti']:.3f} | "
                         f"{r['production_cti']:.3f} | {r['bound_cti'] / r['production_cti']:.3f} |")
    lines += ["", "| occupant | mean CTI (one design) | mean CTI (production) |", "| --- | --- | --- |"]
    for o in occupants:
        rs = [r for r in records if r["occupant"] == o]
        lines.append(f"| {o} | {sum(r['cti'] for r in rs) / len(rs):.3f} | "
                     f"{sum(r['production_cti'] for r in rs) / len(rs):.3f} |")
    if failed:
        lines += ["", f"{len(failed)} runs could not be judged (failed or missing; every goal of their crash "
                  "counts as not shown):", ""] + [f"- {' / '.join(map(str, f))}" for f in failed[:20]]
    lines += ["", "## Misses", "", "| pulse | occupant | mass | goal | margin |",
              "| --- | --- | --- | --- | --- |"]
    for r in records:
        for g, m in r["margins"].items():
            if m is not UNREACHABLE and m < 0.0:
                lines.append(f"| {r['pulse']} | {r['occupant']} | x{r['mass']:g} | {g} | {m:+.4g} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", help="the campaign folder of examples/family.toml")
    ap.add_argument("--out", default=None, help="write the report here")
    ap.add_argument("--bound", default=None, metavar="FOLDER",
                    help="the campaign folder of examples/family_bound.toml (the bound of every crash)")
    ap.add_argument("--bounded-only", action="store_true",
                    help="judge only the crashes the bound campaign has (a part of the family's)")
    ap.add_argument("--quick", action="store_true",
                    help="make a two-crash campaign and its bound campaign (one crash run per warm start) "
                         "first and report them")
    args = ap.parse_args(argv)
    if args.bounded_only and args.bound is None and not args.quick:
        ap.error("--bounded-only needs --bound")
    if args.quick and args.bound is not None:
        ap.error("--quick makes its own bound campaign: leave --bound out")
    if not args.quick:
        if args.folder is None:
            ap.error("give the campaign folder (or --quick)")
        return _judge_and_report(args, Path(args.folder))
    with tempfile.TemporaryDirectory(prefix="family-quick-") as name:  # removed after the report
        tmp = Path(name)
        spec = tmp / "quick.toml"
        levels = ", ".join(f'"passive:load_limit_kn={v:g},pretensioner_mm=100"' for v in (2, 4, 6))
        spec.write_text('[campaign]\nname = "family-quick"\n[factors]\npulse = "hv48"\n'
                        'occupant = ["h3-50m", "h3-05f"]\noccupant_mass = 1.0\n'
                        f'restraint = ["controlled", "adaptive", {levels}]\n', encoding="utf-8")
        subprocess.run([sys.executable, "-m", "activebelt", "campaign", str(spec), "--out", str(tmp / "c"),
                        "--workers", "1", "--quiet"], check=True, cwd=ROOT)
        # the same crashes' bounds, one crash run per warm start
        (tmp / "bound.toml").write_text('[campaign]\nname = "family-quick-bound"\nrunner = "bound"\n'
                                        '[bound]\nmax_evals = 1\n[factors]\npulse = "hv48"\n'
                                        'occupant = ["h3-50m", "h3-05f"]\noccupant_mass = 1.0\n',
                                        encoding="utf-8")
        subprocess.run([sys.executable, "-m", "activebelt", "campaign", str(tmp / "bound.toml"), "--out",
                        str(tmp / "b"), "--workers", "1", "--quiet"], check=True, cwd=ROOT)
        args.bound = tmp / "b"
        return _judge_and_report(args, tmp / "c")


def _judge_and_report(args, folder: Path) -> int:
    """Judge the campaign in ``folder`` (and ``args.bound``), print the report, write ``args.out``."""
    import pyarrow.parquet as pq

    rows = pq.read_table(Path(folder) / "results.parquet").to_pylist()
    bounds, bound_failed = (None, []) if args.bound is None else bound_rows(
        pq.read_table(Path(args.bound) / "results.parquet").to_pylist())
    failed_keys = {f[:3] for f in bound_failed}
    if args.bounded_only:
        rows = [r for r in rows if crash_of(r) in set(bounds) | failed_keys]
    records, failed = judge(rows, bounds, failed_keys)
    failed = bound_failed + failed
    source = f"the campaign in {Path(folder).name}" + (
        "" if args.bound is None else f" and the bound campaign in {Path(args.bound).name}") + (
        " (only the crashes the bound campaign has)" if args.bounded_only else "")
    text = report(records, source + (" (quick)" if args.quick else ""), failed)
    print(text)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
