"""sim.analysis.compare and ``activebelt compare``: issue 10's goals for the controlled belt with real
actuators.

On ncap56, odb64, fw50 and two pulses not used for tuning (a half-sine and a trapezoid), each with
the design made for that pulse and actuator kind (``sim.analysis.compare.design_for_kind``), with
``electric`` and ``semi-active``: CTI and a3ms >= 15 % below ``production``, chest deflection <=
production's, excursion <= 0.2 m, CTI <= ``best-adaptive``'s (``sim.analysis.compare.goal_margins``).

Goals the controller misses are strict xfails (``KNOWN_MISSES``): each holds the measured margin as a
ceiling, checked with ``pytest.fail`` before the goal's assert, so a change that makes the miss
WORSE fails the test, and one that meets the goal turns the strict xfail red (remove the entry).
Why they are missed, with the bound as yardstick: benchmarks/bench_compare.py and the report.
The long evaluations (the bound, the full table) are in the benchmark, not here.
"""

from __future__ import annotations

import json

import pytest

from activebelt.__main__ import main
from sim.analysis.compare import GOAL_REDUCTION, goal_margins

PULSES = ("ncap56", "odb64", "fw50", "halfsine:dv_kph=50,duration_ms=90",
          "trapezoid:dv_kph=56,duration_ms=100")
KINDS = ("electric", "semi-active")
GOALS = ("cti_vs_production", "a3ms_vs_production", "deflection_vs_production", "excursion",
         "cti_vs_best_adaptive", "cti_vs_low_limiter", "cti_vs_adaptive_limiter")

#: (pulse, kind, goal) -> the worst margin accepted (the measured one, rounded away from zero), in the
#: goal's unit (CTI, g, mm, m). The yardsticks (``activebelt bound``, electric range, 35 mm limit):
#: on ncap56 the CTI bound is 0.590 (best-adaptive 0.623) and the a3ms bound with the deflection
#: held is 27.2 g against the goal's 26.9 g, so the a3ms goal there is out of reach for any belt
#: force; the 2 kN adaptive limiter with pretensioner is within 6 % of the CTI bound, and the
#: controller, which follows an acceleration reference under a force cap, stays 0.08 above it.
#: Re-measured with the ECU crash sensor (issue 11: a 160 Hz anti-alias filter ahead of the 1 kHz
#: samples, its 1.4 ms made up for in the observer's input): the a3ms misses grew by 0.2-0.5 g, the
#: ncap56 semi-active excursion and the fw50 electric CTI-against-adaptive goals are now met.
#: Re-measured with the delay-aware design (issue 13: the loop's real command delay and measurement
#: ages): the ncap56 electric and odb64 semi-active excursion goals are met, the ncap56 semi-active
#: one is missed by 1.5 mm; most a3ms and CTI margins grew by 2-25 %.
KNOWN_MISSES: dict[tuple[str, str, str], float] = {
    ("ncap56", "electric", "a3ms_vs_production"): -0.751,
    ("ncap56", "electric", "cti_vs_best_adaptive"): -0.072,
    ("ncap56", "semi-active", "a3ms_vs_production"): -1.5,
    ("ncap56", "semi-active", "cti_vs_best_adaptive"): -0.0496,
    ("odb64", "electric", "cti_vs_production"): -0.052,
    ("odb64", "electric", "a3ms_vs_production"): -3.16,
    ("odb64", "electric", "excursion"): -0.000551,
    ("odb64", "electric", "cti_vs_best_adaptive"): -0.165,
    ("odb64", "semi-active", "cti_vs_production"): -0.0419,
    ("odb64", "semi-active", "a3ms_vs_production"): -4.12,
    ("odb64", "semi-active", "cti_vs_best_adaptive"): -0.155,
    ("fw50", "electric", "a3ms_vs_production"): -0.619,
    ("fw50", "semi-active", "a3ms_vs_production"): -2.79,
    ("trapezoid:dv_kph=56,duration_ms=100", "semi-active", "a3ms_vs_production"): -1.07,
    # issue 22's yardsticks: the fixed 2 kN low limiter with the pretensioner (on ncap56 and odb64 it
    # keeps the space and beats the per-pulse designs by as much as the clairvoyant limiter does), and
    # the clairvoyant limiter's grid from 1 kN (it now picks 1-1.5 kN on the half-sine and trapezoid)
    ("ncap56", "electric", "cti_vs_low_limiter"): -0.072,
    ("ncap56", "semi-active", "cti_vs_low_limiter"): -0.0496,
    ("odb64", "electric", "cti_vs_low_limiter"): -0.165,
    ("odb64", "semi-active", "cti_vs_low_limiter"): -0.155,
    ("halfsine:dv_kph=50,duration_ms=90", "electric", "cti_vs_best_adaptive"): -0.0547,
    ("halfsine:dv_kph=50,duration_ms=90", "semi-active", "cti_vs_best_adaptive"): -0.0487,
    ("trapezoid:dv_kph=56,duration_ms=100", "electric", "cti_vs_best_adaptive"): -0.00735,
    # issue 23's adaptive limiter a car can carry (sim/crash/adaptive.py): for the 50th male above
    # 45 km/h it picks its 2 kN level, the low limiter's, so it sets the same goal there
    ("ncap56", "electric", "cti_vs_adaptive_limiter"): -0.072,
    ("ncap56", "semi-active", "cti_vs_adaptive_limiter"): -0.0496,
    ("odb64", "electric", "cti_vs_adaptive_limiter"): -0.165,
    ("odb64", "semi-active", "cti_vs_adaptive_limiter"): -0.155,
    # the pretensioner's hand-over (rt.controller), on the per-pulse designs: the electric belt's
    # margins improved (ncap56 a3ms -2.83 -> -0.75 g); the semi-active belt lost on fw50 (a3ms -1.17 ->
    # -2.79 g, and these new misses) and now keeps its ncap56 excursion
    ("odb64", "semi-active", "excursion"): -0.00153,
    ("fw50", "semi-active", "excursion"): -0.00537,
    ("fw50", "semi-active", "cti_vs_best_adaptive"): -0.0766,
    ("fw50", "semi-active", "cti_vs_low_limiter"): -0.0766,
    ("fw50", "semi-active", "cti_vs_adaptive_limiter"): -0.0766,
    ("trapezoid:dv_kph=56,duration_ms=100", "semi-active", "cti_vs_best_adaptive"): -0.0239,
}


@pytest.fixture(scope="module")
def evaluation(plant):
    """``{pulse: {row label: summary}}`` of ``sim.analysis.compare.compare`` with both kinds."""
    from sim.analysis.compare import compare, summarize
    from sim.crash.pulses import parse_pulse
    from sim.devices.actuator_kinds import default_spec

    out = {}
    for spec in PULSES:
        rows = summarize(compare(parse_pulse(spec), plant=plant, actuators=[default_spec(k) for k in KINDS]))
        out[spec] = {(r.restraint, r.actuator): r for r in rows}
    return out


def _case(pulse, kind, goal):
    key = (pulse, kind, goal)
    marks = [pytest.mark.xfail(strict=True, raises=AssertionError, reason="measured miss")] \
        if key in KNOWN_MISSES else []
    return pytest.param(pulse, kind, goal, marks=marks, id=f"{pulse}-{kind}-{goal}")


@pytest.mark.parametrize("pulse,kind,goal", [_case(p, k, g) for p in PULSES for k in KINDS for g in GOALS])
def test_goal(evaluation, pulse, kind, goal):
    rows = evaluation[pulse]
    ctrl = rows[("controlled", kind)].summary
    margin = goal_margins(ctrl, rows[("production", "passive")].summary,
                          rows[("best-adaptive", "passive")].summary,
                          rows[("low-limiter", "passive")].summary,
                          adaptive_limiter=rows[("adaptive-limiter", "passive")].summary)[goal]
    print(f"\n{pulse} {kind} {goal}: margin {margin:+.4g} (CTI {ctrl['cti']:.3f}, a3ms "
          f"{ctrl['chest_a3ms_g']:.1f} g, D {ctrl['chest_deflection_max_mm']:.1f} mm, excursion "
          f"{ctrl['chest_excursion_max_m']:.3f} m)")
    ceiling = KNOWN_MISSES.get((pulse, kind, goal))
    if ceiling is not None and margin < ceiling:
        pytest.fail(f"{goal} on {pulse} with {kind}: margin {margin:.4g}, worse than the recorded miss "
                    f"{ceiling:.4g}")
    assert margin >= 0.0


def test_rows_and_their_settings(evaluation):
    rows = evaluation["ncap56"]
    assert list(rows) == [("production", "passive"), ("low-limiter", "passive"),
                          ("adaptive-limiter", "passive"), ("best-adaptive", "passive"),
                          ("controlled", "electric"), ("controlled", "semi-active")]
    prod = rows[("production", "passive")]
    assert prod.setting["load_limit_n"] == 4000.0 and prod.setting["pretensioner_m"] == 0.1
    for kind in KINDS:
        r = rows[("controlled", kind)]
        d = r.setting["design"]
        assert d["actuator"]["kind"] == kind  # each kind runs its own design
        assert r.trace.meta["design_hash"] == d["hash"]
        th = d["meta"]["thorax_design"]
        assert th["deflection_limit_m"] == d["thorax"]["deflection_limit_m"] == 0.035
        assert th["k_deflection_n_per_m"] == d["thorax"]["k_deflection_n_per_m"]


def test_goal_margins_are_signed_by_the_goal():
    prod = {"cti": 1.0, "chest_a3ms_g": 40.0, "chest_deflection_max_mm": 40.0, "chest_excursion_max_m": 0.1}
    adaptive = {**prod, "cti": 0.85}
    just = {"cti": 0.85, "chest_a3ms_g": 40.0 * (1 - GOAL_REDUCTION), "chest_deflection_max_mm": 40.0,
            "chest_excursion_max_m": 0.2}
    m = goal_margins(just, prod, adaptive, {**adaptive, "chest_excursion_max_m": 0.2})
    assert all(abs(v) < 1e-12 for v in m.values()) and "cti_vs_low_limiter" in m
    # a low limiter that runs out of space sets no goal
    assert goal_margins(just, prod, adaptive, {**adaptive, "chest_excursion_max_m": 0.21})[
        "cti_vs_low_limiter"] == float("inf")
    worse = {**just, "cti": 0.9, "chest_a3ms_g": 35.0, "chest_deflection_max_mm": 41.0,
             "chest_excursion_max_m": 0.21}
    assert all(v < 0 for v in goal_margins(worse, prod, adaptive, adaptive).values())


@pytest.mark.parametrize("argv,needle", [
    (["--pulse", "no-such-pulse"], "pulse"),
    (["--pulse", "ncap56", "--actuator", "warp"], "unknown kind"),
    (["--pulse", "ncap56", "--actuator", "electric:p_max_kw=nan"], "finite"),
    (["--pulse", "ncap56", "--bound-evals", "0"], "--bound-evals"),
    (["--pulse", "ncap56", "--design", "/no/such/design.json"], "design"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, needle):
    out = tmp_path / "out"
    assert main(["compare", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("activebelt: error:") and err.count("\n") == 1 and needle in err
    assert not out.exists()  # a failed check leaves nothing


def test_cli_writes_the_table_json_and_plot(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--pulse", "fw50", "--actuator", "electric", "--out", str(out)]) == 0
    rows = json.loads((out / "compare.json").read_text())
    assert [(r["restraint"], r["actuator"]) for r in rows] == [
        ("production", "passive"), ("low-limiter", "passive"), ("adaptive-limiter", "passive"),
        ("best-adaptive", "passive"), ("controlled", "electric")]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True
    for r in rows:  # every run's summary.json keys
        for key in ("cti", "chest_a3ms_g", "chest_deflection_max_mm", "chest_excursion_max_m", "vc_max_mps",
                    "pulse_delta_v_mps", "restraint", "actuator"):
            assert key in r
    md = (out / "compare.md").read_text()
    assert md.count("\n| ") == 2 + len(rows)  # header, its rule and one line per row
    assert (out / "compare.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [p["restraint"] for p in printed] == [r["restraint"] for r in rows]


def test_both_bounds_are_rows_and_the_firmwares_waits_for_its_detection(plant, one_design):
    """``compare(bound=True)``: the bound from the per-pulse detection and the one from the firmware's
    own (issue 22's yardstick of the one design), each warm-started from the rows; a tiny search
    budget, so only the wiring and the start are checked (the figures are the benchmark's)."""
    import numpy as np

    from rt.enums import TICK_S
    from sim.analysis.compare import compare
    from sim.crash.pulses import parse_pulse
    from sim.design.detection import firmware_detection_tick
    from sim.design.settings import DesignSettings
    from sim.devices.actuator_kinds import default_spec

    pulse = parse_pulse("fw50")
    rows = compare(pulse, plant=plant, actuators=[default_spec("electric")], designs=(one_design,),
                   bound=True, bound_evals=2)
    got = {(r.restraint, r.actuator): r for r in rows}
    bounds = [k for k in got if k[0].startswith("bound")]
    assert bounds == [("bound", "electric"), ("bound-firmware", "electric")]
    fw = got[("bound-firmware", "electric")]
    assert fw.setting["start"] == "firmware"
    t_det = firmware_detection_tick(pulse, DesignSettings()) * TICK_S
    f, t = np.asarray(fw.trace.f_belt_n), np.asarray(fw.trace.time_s)
    assert np.all(f[t < t_det - 1e-9] == f[0])  # standby until the firmware detects the crash
    assert fw.setting["objective"] <= fw.setting["warm_objective"]
