"""sim.analysis.force_bound: the optimal-control bound on the chest deceleration (a short search here;
the full
searches and their figures are in docs/REFERENCE.md, from ``activebelt bound``)."""

from __future__ import annotations

import numpy as np
import pytest

from activebelt.__main__ import main
from rt.errors import InputError
from sim.analysis.force_bound import force_bound
from sim.crash.pulses import parse_pulse
from sim.crash.restraint import parse_restraint
from sim.crash.simulate import simulate
from sim.design.detection import per_pulse_detection_tick
from sim.design.settings import TS_S
from sim.injury.metrics import trace_injury_summary

SPEC = "halfsine:dv_kph=40,duration_ms=80"


def _passive_start(best_passive):
    """The warm start force_bound takes by default (the best passive belt's force), from the cache."""
    _, tr, _ = best_passive(SPEC)
    return [(tr.time_s, tr.f_belt_n)]


@pytest.fixture(scope="module")
def bound(plant, best_passive):
    return force_bound(parse_pulse(SPEC), plant=plant, knot_s=0.008, max_evals=150,
                       warm_starts=_passive_start(best_passive))


def test_search_improves_on_the_passive_warm_start_within_the_limits(bound, best_passive):
    s = bound.summary
    print(f"\n{SPEC}: objective {bound.warm_objective_g:.2f} -> {bound.objective_g:.2f} g in "
          f"{bound.n_eval} runs; a3ms {s['chest_a3ms_g']:.2f} g, peak {s['peak_chest_accel_g']:.2f} g, "
          f"excursion {s['chest_excursion_max_m']:.3f} m")
    assert bound.objective_g < bound.warm_objective_g
    assert 1 <= bound.n_eval <= 150 + 2  # the budget, plus the warm start's and the final evaluation
    assert np.all(bound.f_belt_n >= 0.0) and np.all(bound.f_belt_n <= 16000.0)
    # the rate limit holds from the standby force on (first free knot included)
    assert np.all(np.abs(np.diff(bound.f_belt_n)) <= 1.05 * 2.0e6 * 0.008)
    assert s["chest_excursion_max_m"] <= 0.2
    # the peak itself came down from the best passive belt's (the warm start)
    _, _, sp = best_passive(SPEC)
    assert s["peak_chest_accel_g"] < sp["peak_chest_accel_g"]


def test_force_waits_for_crash_detection(plant, bound):
    """Before the per-pulse design's detection tick the belt holds the standby force: no foresight
    there (the bound knows the crash as that design does, so it starts when that design does)."""
    pulse = parse_pulse(SPEC)
    t_det = per_pulse_detection_tick(pulse) * TS_S
    f_pre = plant.equilibrium().f_belt_n
    assert t_det > 0.0
    head = bound.time_s <= t_det + 1e-12
    assert head.sum() == 2 and np.all(bound.f_belt_n[head] == f_pre)
    k_det = int(round(t_det / TS_S))
    assert np.allclose(bound.trace.f_belt_n[1:k_det + 1], f_pre, rtol=0, atol=1e-9)
    assert np.max(bound.f_belt_n) > 10 * f_pre  # and then it does act


def test_deflection_limit_is_honoured(plant, bound, best_passive):
    """A limit below the free result's deflection pulls it under (to the penalty's tolerance)."""
    d_free = bound.summary["chest_deflection_max_mm"] / 1e3
    cap = 0.8 * d_free
    b = force_bound(parse_pulse(SPEC), plant=plant, knot_s=0.008, max_evals=150, deflection_max_m=cap,
                    warm_starts=_passive_start(best_passive))
    print(f"\ndeflection free {d_free * 1e3:.1f} mm, limit {cap * 1e3:.1f} mm -> "
          f"{b.summary['chest_deflection_max_mm']:.1f} mm, peak {b.summary['peak_chest_accel_g']:.2f} g")
    assert b.summary["chest_deflection_max_mm"] / 1e3 <= cap + 0.002  # 2 mm over costs 0.4 g


def test_written_force_history_reproduces_the_result(bound, plant, tmp_path):
    """Independent path: the CSV through the open-loop restraint parser and a fresh run."""
    path = tmp_path / "force.csv"
    np.savetxt(path, np.column_stack([bound.time_s, bound.f_belt_n]), delimiter=",",
               header="time_s,f_belt_n", comments="", fmt="%.17g")
    tr = simulate(parse_pulse(SPEC), parse_restraint(f"open-loop:{path}"), plant=plant)
    s = trace_injury_summary(tr)
    assert s["chest_a3ms_g"] == pytest.approx(bound.summary["chest_a3ms_g"], rel=1e-9)
    assert np.max(np.abs(tr.a_chest_mps2 - bound.trace.a_chest_mps2)) <= 1e-6


@pytest.mark.parametrize("kw, match", [
    ({"s0_m": 0.0}, "s0_m must be in"),
    ({"s0_m": float("nan")}, "s0_m must be in"),
    ({"knot_s": 0.0}, "knot_s must be in"),
    ({"knot_s": 1.0}, "knot_s must be in"),
    ({"knot_s": 5e-5}, "knot_s must be >= the pulse step"),
    ({"knot_s": 1.2e-4}, "at most 500 knots"),
    ({"warm_starts": []}, "warm_starts is empty"),
    ({"t_start_s": -0.01}, "t_start_s must leave at least one knot"),
    ({"t_start_s": 10.0}, "t_start_s must leave at least one knot"),
    ({"f_start_n": -1.0}, "f_start_n must be in"),
    ({"warm_starts": [([0.0, 0.0], [1.0, 2.0])]}, "time increasing"),
    ({"max_evals": 0}, "max_evals must be an integer"),
    ({"max_evals": 10.0}, "max_evals must be an integer"),
    ({"max_evals": True}, "max_evals must be an integer"),
    ({"margin_m": 0.3}, "margin_m must be in"),
    ({"f_max_n": -1.0}, "f_min_n < f_max_n"),
    ({"f_rate_max_n_per_s": 0.0}, "f_rate_max_n_per_s must be in"),
    ({"deflection_max_m": -0.01}, "deflection_max_m must be in"),
    ({"objective": "vc"}, "objective must be one of"),
])
def test_bad_options_are_input_errors(plant, kw, match):
    with pytest.raises(InputError, match=match):
        force_bound(parse_pulse(SPEC), plant=plant, **kw)


def test_cli_rejects_bad_options_before_the_search(tmp_path, capsys):
    assert main(["bound", "--pulse", SPEC, "--knot-s", "0", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("activebelt: error: force bound: knot_s") and err.count("\n") == 1
    assert not (tmp_path / "b").exists()


def test_cli_writes_a_force_file_that_simulate_takes(tmp_path, capsys):
    import json

    out = tmp_path / "b"
    assert main(["bound", "--pulse", SPEC, "--knot-s", "0.02", "--max-evals", "8", "--out", str(out)]) == 0
    line = json.loads(capsys.readouterr().out)
    s = json.loads((out / "summary.json").read_text())
    assert line["chest_a3ms_g"] == s["chest_a3ms_g"] and s["n_eval"] >= 1
    assert {"best_passive_a3ms_g", "a_opt_g", "best_passive_load_limit_n"} <= set(s)
    assert (out / "plot.png").stat().st_size > 10_000
    assert main(["simulate", "--pulse", SPEC, "--restraint", f"open-loop:{out / 'force.csv'}",
                 "--out", str(tmp_path / "s")]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["chest_a3ms_g"] == pytest.approx(s["chest_a3ms_g"], rel=1e-6)


def test_pulse_without_crash_detection_is_an_input_error(plant):
    with pytest.raises(InputError, match="the crash detection does not fire"):
        force_bound(parse_pulse("halfsine:dv_kph=1,duration_ms=80"), plant=plant, max_evals=5)


def test_cti_objective_is_the_index_form(plant, best_passive):
    """objective="cti": the smooth peak over 85 g plus the peak deflection over 102 mm, never below the
    run's CTI (the smooth maximum is above the peak, the peak above a3ms), and searched down."""
    b = force_bound(parse_pulse(SPEC), plant=plant, knot_s=0.008, max_evals=60, objective="cti",
                    deflection_max_m=0.035, warm_starts=_passive_start(best_passive))
    assert b.objective == "cti"
    assert b.summary["cti"] <= b.objective_g <= b.warm_objective_g
    assert b.objective_g < 2.0  # the index's scale (about 1 is critical), not g


def test_cli_cti_bound_with_an_actuator_range(tmp_path, capsys):
    import json

    out = tmp_path / "b"
    assert main(["bound", "--pulse", SPEC, "--objective", "cti", "--actuator", "semi-active", "--warm",
                 "passive", "--knot-s", "0.02", "--max-evals", "8", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert (s["objective"], s["actuator"], s["deflection_max_m"]) == ("cti", "semi-active", 0.035)
    lo, hi = s["force_range_n"]
    assert (lo, hi) == (500.0, 8000.0)  # the brake's range (sim/params/actuators.toml)
    f = np.loadtxt(out / "force.csv", delimiter=",", skiprows=1)[:, 1]
    assert np.all(f[2:] >= lo) and np.all(f <= hi)  # the free knots are inside the range
    assert s["warm_start"] in ("passive", "production", "best-adaptive")
    capsys.readouterr()


def test_cli_bound_rejects_a_bad_actuator(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bound", "--pulse", SPEC, "--actuator", "electric:p_max_kw=9", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("activebelt: error: actuator") and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize("argv, message", [
    (["--plant-param", "nope_kg=3"], "unknown plant parameter 'nope_kg'"),
    (["--start", "firmware", "--pulse", "halfsine:dv_kph=8,duration_ms=100"], "does not fire on it"),
    (["--knot-s", "0.00001"], "knot_s must be >="),
])
def test_cli_bound_refuses_bad_input_in_one_line_before_any_search(tmp_path, capsys, argv, message):
    """A bad plant change, a pulse the start's detection never fires on, or knots finer than the
    pulse: one line, exit 2, nothing written (the spec is checked before the warm starts run)."""
    out = tmp_path / "b"
    pulse = [] if "--pulse" in argv else ["--pulse", SPEC]
    assert main(["bound", *pulse, *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("activebelt: error: ") and err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_cli_firmware_start_holds_the_force_until_the_firmwares_own_detection(tmp_path, capsys):
    """``--start firmware``: the yardstick of the one design, whose detection takes 10-30 ms where the
    per-pulse rule fires within a few: the force stays at standby until the firmware's own tick (the
    rule armed by PreCrash, as the firmware with the default radar has it)."""
    import json

    from rt.enums import TICK_S
    from sim.design.detection import firmware_detection_tick, per_pulse_detection_tick
    from sim.design.settings import DesignSettings

    out = tmp_path / "b"
    assert main(["bound", "--pulse", SPEC, "--objective", "cti", "--actuator", "electric",
                 "--warm", "passive", "--start", "firmware", "--knot-s", "0.02", "--max-evals", "8",
                 "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    pulse = parse_pulse(SPEC)
    k_fw = firmware_detection_tick(pulse, DesignSettings())
    assert k_fw > per_pulse_detection_tick(pulse) + 20  # a different start indeed (2 ms at least)
    assert s["start"] == "firmware" and s["t_start_s"] == pytest.approx(k_fw * TICK_S, abs=1e-12)
    assert s["warm_start"] in ("passive", "production", "best-adaptive", "low-limiter")
    t, f = np.loadtxt(out / "force.csv", delimiter=",", skiprows=1).T
    assert np.all(f[t <= s["t_start_s"] + 1e-12] == f[0])  # standby until the firmware detects
    capsys.readouterr()
