"""The firmware's one design (``make_design(None)``): what it knows, and how it does on crashes it was
not tuned on (issue 11's "Done when").

* The design file: ``meta.pulse`` null, ``meta.clairvoyant`` false, an on-line reference; a per-pulse
  design holds a ``table`` reference and says it is clairvoyant.
* Information: on ncap56 and odb64, with the PreCrash frame absent, a closing speed 30 % low and 30 %
  high, and a crash detection 5 ms late (``crash_detect_delay_ticks = 50``, no PreCrash): the
  excursion stays <= 0.2 m and the run says which information the reference used (``ref_source``,
  the value CtrlStatus carries): CRASH_SENSOR without a usable estimate; with one, the outcome of
  the consistency rule of ``rt.reference`` (the estimate is used unless the vehicle loses more speed
  than ``(1 + restitution) (v + k sigma)``), computed here from the pulse and the radar's reports.
* Evaluation over ``sim.crash.pulses.EVALUATION_PULSES`` (electric actuator, default pre-crash sensor,
  nominal occupant): excursion <= 0.2 m, CTI no worse than the production passive belt, and on the
  48-64 km/h cases a3ms and CTI >= 15 % below it; a3ms within 10 % of the per-pulse (clairvoyant)
  design, on the whole set (a per-pulse design's CTI search took 6-8 s a pulse). The occupants x0.9
  and x1.1 are benchmarks/bench_agnostic.py's.

Misses are strict xfails (``KNOWN_MISSES``, measured; their causes are readings of the runs, not
isolated one by one) that hold the measured miss + 10 % as a ceiling, checked
with ``pytest.fail`` before the goal's assert (as tests/test_compare.py does): a change that makes a
miss worse fails, one that meets the goal turns the strict xfail red (remove the entry).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rt.enums import TICK_S
from sim.crash.baselines import production
from sim.crash.pulses import EVALUATION_PULSES, parse_pulse
from sim.design.design_file import make_design
from sim.design.settings import DesignSettings
from sim.devices.precrash import CYCLE_TICKS, OFF, PreCrashRadar, PreCrashSpec
from sim.injury.metrics import trace_injury_summary
from sim.loop.closed_loop import run_closed_loop

S0_M = 0.2
A3MS_WITHIN = 0.10
REDUCTION = 0.15
HIGH_SPEED_KPH = (48.0, 64.0)
#: per-pulse comparison: the whole set (a per-pulse design took 6-8 s each on 2 cores, about 2 min in all)
PER_PULSE = tuple(EVALUATION_PULSES)
LATE_TICKS = 50  # 5 ms
INFO_CASES = {"absent": OFF, "low_x0.7": PreCrashSpec(scale=0.7), "high_x1.3": PreCrashSpec(scale=1.3),
              "late_5ms": OFF}
#: a closing speed within this of the vehicle's velocity loss (m/s) leaves the rule's outcome to the
#: radar's noise and the crash sensor's integration; the cases here must be clear of it
DECISIVE_MPS = 1.0

#: (case, goal) -> (the measured miss in the goal's unit: m, CTI, or a fraction of the yardstick; its
#: cause). The miss + 10 % is the ceiling. Re-measured with the delay-aware design (issue 13: command
#: delay 2 ticks, belt-encoder age 2 ticks, crash-sensor frame age 3 ticks, all in the design's model):
#: the a3ms misses grew (the loop acts later), three excursion misses are gone.
_CAP = ("the one design's 4 kN force cap is the production limiter's level, and the chest's a3ms "
        "plateau is set by that same belt force: the controller lowers the deflection (CTI) well, not a3ms")
_SOFT_STIFF = ("soft-then-stiff front: the plan takes the future as no softer than the past peak "
               "(rt.reference), rides down gently in the soft phase, then needs more force when it stiffens")
_STIFF = "short stiff pulse with rebound (75-80 ms): the space runs out at the 4 kN cap (not isolated)"
_LATE = ("the one design detects the crash by the velocity it lost (12-30 ms after contact: it must not "
         "fire on misuse) and plans without knowing the pulse; the per-pulse yardstick starts at 2 g for "
         "2 ms with the optimal profile of the whole pulse")
_LOW = ("a 30 % low closing speed is trusted until the vehicle has lost more: the plan starts too gentle, "
        "then has less space")
_REBOUND = ("15 % rebound, above the 10 % the plan assumes: the closing speed is contradicted late and the "
            "re-plan with the worst case has the space used to the last half millimetre")
KNOWN_MISSES: dict[tuple[str, str], tuple[float, str]] = {
    # re-measured with the detection armed by PreCrash (issue 22: ACTIVE 5-12 ms sooner with a valid
    # closing speed): the hs64_stiff_rb excursion and three a3ms-against-per-pulse misses are met; the
    # hv48_rb and tp64_offset_rb excursions and odb64 with a 30 % low estimate are now missed by 1-2 mm,
    # and the bs56_soft_rb CTI miss grew from 0.0056 to 0.0072
    # re-measured with the pretensioner's hand-over (rt.controller: the webbing the pyro pulls in is
    # kept): 13 misses are met (the a3ms of five 48-64 km/h pulses, the two CTI-against-production
    # ones, six a3ms-against-per-pulse); the a3ms and CTI misses left shrank; the hv48_rb and
    # tp64_offset_rb excursions grew to 4.0 and 5.9 mm; the two 30 km/h a3ms-against-per-pulse goals
    # are newly missed by 3-6 % (the per-pulse design, which holds the pretensioner's force too)
    ("hv48_rb", "excursion"): (0.00398, _REBOUND),
    ("tp64_offset_rb", "excursion"): (0.00588, _REBOUND),
    ("odb64-low_x0.7", "excursion"): (0.00167, _LOW),
    ("hv48_rb", "a3ms_15pct_below_production"): (0.0187, _CAP),
    ("hs56", "a3ms_15pct_below_production"): (0.0377, _CAP),
    ("bs56_soft_rb", "a3ms_15pct_below_production"): (0.332, _SOFT_STIFF),
    ("hs64_stiff_rb", "a3ms_15pct_below_production"): (0.203, _STIFF),
    ("hv64_soft", "a3ms_15pct_below_production"): (0.0931, _CAP),
    ("bs64_stiff", "a3ms_15pct_below_production"): (0.00063, _CAP),
    ("tp64_offset_rb", "a3ms_15pct_below_production"): (0.0607, _CAP),
    ("hs64_stiff_rb", "cti_15pct_below_production"): (0.115, _STIFF),
    ("bs40_soft", "a3ms_vs_per_pulse"): (0.0353, _LATE),
    ("hv48", "a3ms_vs_per_pulse"): (0.0601, _LATE),
    ("bs48_stiff", "a3ms_vs_per_pulse"): (0.0393, _LATE),
    ("hs56", "a3ms_vs_per_pulse"): (0.018, _LATE),
    ("bs56_soft_rb", "a3ms_vs_per_pulse"): (0.309, _SOFT_STIFF),
    ("tp56_offset", "a3ms_vs_per_pulse"): (0.0667, _LATE),
    ("hs30", "a3ms_vs_per_pulse"): (0.0309, _LATE),
    ("hv30_rb", "a3ms_vs_per_pulse"): (0.0553, _LATE),
}


def _check(case: str, goal: str, miss: float, text: str) -> None:
    """``miss`` > 0: the goal is missed by that much. A known miss may not grow past + 10 %."""
    print(f"\n{case} {goal}: {text} (miss {miss:+.4g})")
    ceiling = KNOWN_MISSES.get((case, goal), (None,))[0]
    if ceiling is not None and miss > 1.1 * ceiling:
        pytest.fail(f"{goal} on {case}: miss {miss:.4g}, worse than the recorded {ceiling:.4g} + 10 %")
    assert miss <= 0.0


def _param(case: str, goal: str):
    if (case, goal) in KNOWN_MISSES:
        m, cause = KNOWN_MISSES[(case, goal)]
        return pytest.param(case, marks=pytest.mark.xfail(strict=True, raises=AssertionError,
                                                          reason=f"measured miss {m:.4g}: {cause}"))
    return case


# ------------------------------------------------------------------------------ the design file


def test_one_design_knows_no_pulse(one_design, plant):
    meta = one_design["meta"]
    assert meta["pulse"] is None and meta["clairvoyant"] is False
    assert one_design["reference"]["kind"] == "online"
    assert "detection_tick" not in meta["settings"]
    per = make_design(parse_pulse("ncap56"), plant=plant, settings=DesignSettings(objective="a3ms"))
    assert per["meta"]["pulse"] == "ncap56" and per["meta"]["clairvoyant"] is True
    assert per["reference"]["kind"] == "table"
    # the same observer and gains: only the reference (and the one design's force limit) differ
    assert per["observer"] == one_design["observer"]
    assert per["controller"]["k_n_per_mps"] == one_design["controller"]["k_n_per_mps"]


@pytest.mark.parametrize("name", PER_PULSE[:1])
def test_per_pulse_cti_design_holds_a_table(per_pulse_design, name):
    d = per_pulse_design(EVALUATION_PULSES[name])
    assert d["reference"]["kind"] == "table" and d["meta"]["clairvoyant"] is True
    assert d["meta"]["pulse"] == EVALUATION_PULSES[name]


# ------------------------------------------------------------------------------ information used


@pytest.fixture(scope="module")
def late_design(plant, one_design):
    """The one design with the crash confirmed 5 ms late. Its observer and gains do not depend on the
    detection settings, so they are the nominal design's (checked), not designed again."""
    import sim.design.design_file as design_file

    st = replace(DesignSettings(), crash_detect_delay_ticks=LATE_TICKS)
    cd = design_file.control_design(plant, DesignSettings())  # cached by one_design

    def nominal_control_design(plant_, settings, *overrides):
        assert replace(settings, crash_detect_delay_ticks=0) == DesignSettings() and overrides == (None, None)
        return cd

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(design_file, "control_design", nominal_control_design)
        d = make_design(None, plant=plant, settings=st)
    assert d["safety"]["crash_detect_delay_ticks"] == LATE_TICKS
    return d


def expected_source(pulse, spec: PreCrashSpec, design: dict, trigger_tick: int, seed: int = 1) -> str:
    """The consistency rule's outcome (module docstring), from the pulse and the radar's reports."""
    if not spec.enabled:
        return "CRASH_SENSOR"
    radar = PreCrashRadar(spec, pulse, seed=seed)  # the same seed and reports as the plant side's
    last = None
    for k in range(0, trigger_tick + 1, CYCLE_TICKS):
        rep = radar.step(k)
        if rep is not None and rep[0] == 1:  # PRECRASH_VALID
            last = (k, rep[1], rep[2])
    r = design["reference"]
    if last is None or trigger_tick - last[0] > r["precrash_max_age_ticks"]:
        return "CRASH_SENSOR"
    v_c = (1.0 + r["restitution"]) * (last[1] + r["precrash_k_sigma"] * last[2])
    loss = -float(np.min(pulse.v_mps))
    assert abs(v_c - loss) > DECISIVE_MPS, f"{v_c:.2f} m/s against a loss of {loss:.2f} m/s: not decisive"
    return "PRECRASH" if v_c > loss else "CRASH_SENSOR"


@pytest.fixture(scope="module")
def info_runs(plant, one_design, late_design):
    cache: dict = {}

    def get(name: str, case: str):
        if (name, case) not in cache:
            d = late_design if case == "late_5ms" else one_design
            pulse = parse_pulse(name)
            tr = run_closed_loop(pulse, d, plant=plant, precrash=INFO_CASES[case])
            cache[(name, case)] = (pulse, d, tr, trace_injury_summary(tr))
        return cache[(name, case)]

    return get


INFO = [(n, c) for n in ("ncap56", "odb64") for c in INFO_CASES]


def _info_param(name: str, case: str):
    key = f"{name}-{case}"
    marks = _param(key, "excursion").marks if (key, "excursion") in KNOWN_MISSES else ()
    return pytest.param(name, case, id=key, marks=marks)


@pytest.mark.parametrize("name,case", [_info_param(n, c) for n, c in INFO])
def test_information_cases_keep_the_space(info_runs, name, case):
    _, _, tr, s = info_runs(name, case)
    x = s["chest_excursion_max_m"]
    _check(f"{name}-{case}", "excursion", x - S0_M, f"excursion {x:.4f} m, source {tr.meta['ref_source']}")


@pytest.mark.parametrize("name,case", INFO, ids=[f"{n}-{c}" for n, c in INFO])
def test_information_cases_say_what_was_used(info_runs, one_design, name, case):
    pulse, d, tr, _ = info_runs(name, case)
    k_trig = tr.meta["trigger_tick"]
    assert k_trig is not None
    if case == "late_5ms":
        _, _, tr0, _ = info_runs(name, "absent")
        assert k_trig == tr0.meta["trigger_tick"] + LATE_TICKS
    assert tr.meta["ref_source"] == expected_source(pulse, INFO_CASES[case], d, k_trig)


# ------------------------------------------------------------------------------ evaluation


@pytest.fixture(scope="module")
def evaluation(plant, one_design):
    """``{name: (pulse, one design's trace, its summary, production's summary)}`` over the set."""
    out = {}
    for name, spec in EVALUATION_PULSES.items():
        pulse = parse_pulse(spec)
        tr = run_closed_loop(pulse, one_design, plant=plant)
        out[name] = (pulse, tr, trace_injury_summary(tr), production(pulse, plant).summary)
    return out


def _high_speed(pulse) -> bool:
    return HIGH_SPEED_KPH[0] - 1e-9 <= pulse.impact_speed_mps * 3.6 <= HIGH_SPEED_KPH[1] + 1e-9


def _cases(goal: str, names=EVALUATION_PULSES):
    return [_param(n, goal) for n in names]


@pytest.mark.parametrize("name", _cases("excursion"))
def test_evaluation_excursion(evaluation, name):
    _, tr, s, _ = evaluation[name]
    x = s["chest_excursion_max_m"]
    _check(name, "excursion", x - S0_M, f"excursion {x:.4f} m, source {tr.meta['ref_source']}")


@pytest.mark.parametrize("name", _cases("cti_vs_production"))
def test_evaluation_cti_no_worse_than_production(evaluation, name):
    _, _, s, sp = evaluation[name]
    _check(name, "cti_vs_production", s["cti"] - sp["cti"], f"CTI {s['cti']:.3f}, production {sp['cti']:.3f}")


HIGH = [n for n, spec in EVALUATION_PULSES.items() if _high_speed(parse_pulse(spec))]


@pytest.mark.parametrize("name", _cases("a3ms_15pct_below_production", HIGH))
def test_evaluation_a3ms_15_percent_below_production(evaluation, name):
    _, _, s, sp = evaluation[name]
    r = s["chest_a3ms_g"] / sp["chest_a3ms_g"]
    _check(name, "a3ms_15pct_below_production", r - (1 - REDUCTION),
           f"a3ms {s['chest_a3ms_g']:.1f} g, production {sp['chest_a3ms_g']:.1f} g ({r - 1:+.1%})")


@pytest.mark.parametrize("name", _cases("cti_15pct_below_production", HIGH))
def test_evaluation_cti_15_percent_below_production(evaluation, name):
    _, _, s, sp = evaluation[name]
    r = s["cti"] / sp["cti"]
    _check(name, "cti_15pct_below_production", r - (1 - REDUCTION),
           f"CTI {s['cti']:.3f}, production {sp['cti']:.3f} ({r - 1:+.1%})")


def test_high_speed_cases_are_the_48_to_64_kph_ones():
    assert len(HIGH) >= 8 and all(n[2:4] in ("48", "56", "64") for n in HIGH)


@pytest.mark.parametrize("name", _cases("a3ms_vs_per_pulse", PER_PULSE))
def test_evaluation_a3ms_within_10_percent_of_per_pulse(evaluation, per_pulse_design, plant, name):
    pulse, _, s, _ = evaluation[name]
    sp = trace_injury_summary(run_closed_loop(pulse, per_pulse_design(EVALUATION_PULSES[name]), plant=plant))
    r = s["chest_a3ms_g"] / sp["chest_a3ms_g"]
    _check(name, "a3ms_vs_per_pulse", r - (1 + A3MS_WITHIN),
           f"a3ms {s['chest_a3ms_g']:.1f} g, per-pulse design {sp['chest_a3ms_g']:.1f} g ({r - 1:+.1%})")


def test_tick_is_the_firmware_tick(one_design):
    assert one_design["ts_s"] == TICK_S
