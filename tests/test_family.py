"""The one design for the occupant family (``sim.design.family``): a design set the firmware picks
from by the OccupantClass frame, and what it does without a valid frame or with a wrong class."""

from __future__ import annotations

import numpy as np
import pytest

from sim.crash.baselines import production
from sim.crash.pulses import parse_pulse
from sim.design.design_file import make_design
from sim.design.family import FALLBACK_CLASS, family_design_set
from sim.injury.metrics import trace_injury_summary
from sim.loop.closed_loop import run_closed_loop
from sim.model.occupants import OCCUPANTS
from sim.model.plant import occupant_model

PULSE = "ncap56"


@pytest.fixture(scope="module")
def family():
    return family_design_set()


def test_the_set_holds_each_occupants_one_design_and_the_small_ones_as_fallback(family):
    assert family["fallback_class"] == FALLBACK_CLASS == occupant_model("h3-05f").occupant.class_id
    for name in OCCUPANTS:
        plant = occupant_model(name)
        member = family["classes"][str(plant.occupant.class_id)]
        assert member["hash"] == make_design(None, plant=plant)["hash"]
        assert family["meta"]["occupants"][str(plant.occupant.class_id)] == name


@pytest.mark.parametrize("name", OCCUPANTS)
def test_with_a_valid_frame_the_set_runs_the_occupants_own_design_bit_for_bit(family, name):
    plant = occupant_model(name)
    pulse = parse_pulse(PULSE)
    a = run_closed_loop(pulse, family, plant=plant)
    b = run_closed_loop(pulse, make_design(None, plant=plant), plant=plant)
    assert np.array_equal(a.f_belt_n, b.f_belt_n) and np.array_equal(a.a_chest_mps2, b.a_chest_mps2)
    assert a.meta["occupant_class_used"] == plant.occupant.class_id
    assert a.meta["occupant_class_source"] == "frame" and a.meta["occupant_design"] == "set"


#: (occupant, class the frame reports; 0: EMPTY_OR_UNKNOWN, which the firmware treats as no valid
#: frame) -> the goals the run misses, measured on ncap56 with the electric actuator: the issue asks
#: that every such case stays within the occupant's space and no worse than production on CTI. The
#: small occupant's design (the fallback) keeps the larger ones in their space but loads them more
#: than production (CTI 0.869 against 0.851 for the 50th, 0.807 against 0.804 for the 95th); a
#: larger occupant's design on the 5th female uses space she does not have (0.190 m with the 50th's,
#: 0.115 m with the 95th's, of her 0.104 m); her own design misses her space too (0.113 m: her
#: deflection limit cuts the force and the electric motor cannot give the 4 kN asked for late in the
#: pulse, docs/ARCHITECTURE.md, "The planned space per occupant"). The 50th's design on the 95th male
#: keeps his space at a CTI below production's (0.769 against 0.804) since the pretensioner's
#: hand-over (rt.controller), and the 95th's (the force plan with the pay-out bias state) on the 50th
#: keeps his at CTI 0.662 against 0.851.
KNOWN_MISSES = {
    ("h3-05f", 0): {"excursion"},
    ("h3-05f", 2): {"excursion"},
    ("h3-05f", 3): {"excursion"},
    ("h3-50m", 0): {"cti"},
    ("h3-50m", 1): {"cti"},
    ("h3-95m", 0): {"cti"},
    ("h3-95m", 1): {"cti"},
}


def _wrong_cases():
    out = []
    for name in OCCUPANTS:
        own = occupant_model(name).occupant.class_id
        for cls in (0, 1, 2, 3):
            if cls == own:
                continue
            marks = [pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured miss")] \
                if (name, cls) in KNOWN_MISSES else []
            out.append(pytest.param(name, cls, marks=marks, id=f"{name}-class{cls}"))
    return out


@pytest.mark.parametrize("name,cls", _wrong_cases())
def test_a_wrong_or_missing_class_keeps_the_space_and_production_cti(family, name, cls):
    plant = occupant_model(name)
    pulse = parse_pulse(PULSE)
    tr = run_closed_loop(pulse, family, plant=plant, occupant_class=cls)
    s = trace_injury_summary(tr, intercepts=plant.occupant.intercepts)
    prod = production(pulse, plant).summary
    used = FALLBACK_CLASS if cls == 0 else cls
    assert tr.meta["occupant_class_used"] == used  # and the summary says what it used
    assert tr.meta["occupant_class_source"] == ("unknown_class" if cls == 0 else "frame")
    print(f"\n{name} frame class {cls}: CTI {s['cti']:.3f} (production {prod['cti']:.3f}), excursion "
          f"{s['chest_excursion_max_m']:.3f} m (space {plant.occupant.space_m:.3f} m)")
    misses = {k for k, ok in (("excursion", s["chest_excursion_max_m"] <= plant.occupant.space_m),
                              ("cti", s["cti"] <= prod["cti"])) if not ok}
    if (name, cls) in KNOWN_MISSES and misses != KNOWN_MISSES[name, cls]:
        # not an AssertionError: the strict xfail records these misses, not others
        raise RuntimeError(f"misses {sorted(misses)}, recorded {sorted(KNOWN_MISSES[name, cls])}")
    assert not misses, misses


@pytest.mark.parametrize("name", OCCUPANTS)
def test_every_misuse_case_stays_at_standby_for_every_class(family, name):
    """tests/test_misuse.py's check with the family's set, for each occupant and the class its seat
    reports: the core never leaves STANDBY and commands the standby force of that class's design."""
    from rt.enums import ACTIVE, STANDBY
    from sim.crash.pulses import MISUSE_PULSES

    plant = occupant_model(name)
    member = family["classes"][str(plant.occupant.class_id)]
    for case, spec in MISUSE_PULSES.items():
        tr = run_closed_loop(parse_pulse(spec), family, plant=plant)
        state, f_cmd = tr.extra["state"], tr.extra["f_cmd_n"]
        k0 = int(np.argmax(state == STANDBY))
        assert k0 < 20 and np.all(state[k0:] == STANDBY) and not np.any(state == ACTIVE), case
        assert np.all(f_cmd[k0:] == member["controller"]["f_pretension_n"]), case
        assert tr.meta["occupant_class_used"] == plant.occupant.class_id


def test_the_family_report_judges_a_campaign_against_its_bound_campaign():
    """benchmarks/family_report.py on a two-crash campaign of its own and the same crashes' bound
    campaign (--quick: ``runner = "bound"``, one crash run per warm start): its goal table
    with the bound's row, from results.parquet as the campaigns wrote them; every crash is judged, so
    each bound was warm-started from the very design its controlled run ran (the report refuses
    another)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, str(root / "benchmarks" / "family_report.py"), "--quick"],
                          cwd=root, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-1500:]
    out = proc.stdout
    assert "| goal | h3-05f | h3-50m |" in out and "| every goal (that the bound allows) |" in out
    assert "| cti_vs_adaptive_limiter |" in out and "## Misses" in out
    assert "| cti_vs_bound |" in out and "mean CTI (the bound)" in out
    assert "could not be judged" not in out


def test_the_goals_against_the_bound():
    """The report's rules with a bound (family_report.margins): CTI <= 1.10 x the bound; the 15 %
    goal is one the bound shows unreachable (NaN) where the bound itself is above 0.85 x production;
    the clairvoyant limiter's goal applies only where the bound is at least 5 % below it."""
    import math
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import family_report as fr

    def belt(cti, exc=0.1):
        return {"cti": cti, "chest_a3ms_g": 30.0, "chest_excursion_max_m": exc}

    ctrl = {"cti": 0.60, "chest_a3ms_g": 29.0, "chest_excursion_max_m": 0.15, "occupant_space_m": 0.2,
            "occupant_deflection_design_mm": 35.0, "chest_deflection_max_mm": 30.0}
    belts = {fr.PRODUCTION: belt(0.80), fr.LOW: belt(0.62), fr.ADAPTIVE: belt(0.61),
             "passive:load_limit_kn=1,pretensioner_mm=100": belt(0.58, 0.25)}
    # no bound: its goal does not apply, the 15 % goal is judged (0.85 x 0.80 = 0.68 >= 0.60)
    m = fr.margins(ctrl, belts, 56.0)
    assert m["cti_vs_bound"] == math.inf and m["cti_vs_production"] == pytest.approx(0.08)
    assert m["cti_vs_best_adaptive"] == pytest.approx(0.62 - 0.60)  # the best level inside the space
    # a bound 5 % or more below the best limiter: its goal applies; 1.10 x 0.55 - 0.60 = 0.005
    m = fr.margins(ctrl, belts, 56.0, {"cti": 0.55})
    assert m["cti_vs_bound"] == pytest.approx(0.005) and m["cti_vs_best_adaptive"] == pytest.approx(0.02)
    # a bound less than 5 % below the best limiter: that goal does not apply
    assert fr.margins(ctrl, belts, 56.0, {"cti": 0.60})["cti_vs_best_adaptive"] == math.inf
    # a bound above 0.85 x production: a missed 15 % goal is one the bound cannot reach either;
    # below 30 km/h the goal is "never above production" and is judged as it is
    missed = dict(ctrl, cti=0.72)  # above 0.85 x 0.80 = 0.68
    assert fr.margins(missed, belts, 56.0, {"cti": 0.70})["cti_vs_production"] is fr.UNREACHABLE
    assert fr.margins(missed, belts, 56.0, {"cti": 0.60})["cti_vs_production"] == pytest.approx(-0.04)
    # ... but a goal the one design meets stays met, whatever the bound says
    assert fr.margins(ctrl, belts, 56.0, {"cti": 0.70})["cti_vs_production"] == pytest.approx(0.08)
    assert fr.margins(missed, belts, 25.0, {"cti": 0.70})["cti_vs_production"] == pytest.approx(0.08)


def test_the_report_judges_a_crash_only_against_its_own_cti_bound():
    """family_report.judge with a bound campaign: a crash is judged against the CTI bound from the
    firmware's detection that was warm-started from the very design its controlled run ran; any other
    bound row (another design, another objective, no hash) or a failed one is listed, once, as a
    crash that could not be judged; the counts treat a goal the bound shows unreachable as neither
    met nor missed."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import family_report as fr

    def row(restraint, **kw):
        base = {"factor.pulse": "hv48", "factor.occupant": "h3-50m", "factor.occupant_mass": 1.0,
                "factor.restraint": restraint, "status": "ok", "cti": 0.80, "chest_a3ms_g": 30.0,
                "chest_excursion_max_m": 0.1}
        return {**base, **kw}

    rows = [row(fr.CONTROLLED, cti=0.60, design_hash="d1", occupant_space_m=0.2,
                occupant_deflection_design_mm=35.0, chest_deflection_max_mm=30.0, chest_a3ms_g=29.0,
                chest_excursion_max_m=0.15),
            row(fr.PRODUCTION, cti=0.66), row(fr.LOW, cti=0.62), row(fr.ADAPTIVE, cti=0.61)]
    key = ("hv48", "h3-50m", 1.0)
    good = {"cti": 0.58, "objective": "cti", "start": "firmware", "occupant_design_hash": "d1"}
    (rec,), failed = fr.judge(rows, {key: good})
    assert failed == [] and rec["bound_cti"] == 0.58
    assert rec["margins"]["cti_vs_bound"] == pytest.approx(1.10 * 0.58 - 0.60)
    assert rec["margins"]["cti_vs_production"] is fr.UNREACHABLE  # 0.58 > 0.85 x 0.66
    text = fr.report([rec], "test")
    assert "| cti_vs_production | 0 / 0 |" in text
    assert "| every goal (that the bound allows) | 1 / 1 |" in text
    assert "## Goals the bound shows cannot be reached" in text and "| hv48 | h3-50m | x1 | 0.580 |" in text
    assert "| hv48 | h3-50m | x1 | 0.600 / 0.150 | 0.580 | not run | 0.200 | 1.034 |" in text
    # the bound's force replayed on the device, beside it
    (rec,), _ = fr.judge(rows, {key: {**good, "device_cti": 0.59, "device_chest_excursion_max_m": 0.201}})
    assert "| 0.600 / 0.150 | 0.580 | 0.590 / 0.201 | 0.200 | 1.034 |" in fr.report([rec], "test")
    for bad in ({**good, "occupant_design_hash": "d2"}, {**good, "occupant_design_hash": None},
                {**good, "objective": "a3ms"}, {**good, "start": "per-pulse"}):
        records, failed = fr.judge(rows, {key: bad})
        assert records == [] and len(failed) == 1 and failed[0][:4] == (*key, "bound")
    bounds, bound_failed = fr.bound_rows([{**row("x"), "status": "failed", "error": "boom"}])
    assert bounds == {} and bound_failed == [(*key, "bound", "boom")]
    records, failed = fr.judge(rows, bounds, {f[:3] for f in bound_failed})
    assert records == [] and failed == []  # listed once, by bound_rows
