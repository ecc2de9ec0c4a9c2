"""Closed loop in one process: sensors, actuator, timeline, SAFE, and the crash criteria per pulse.

This file is the paper's setting: the ideal force source (``--actuator ideal``) and the chest
acceleration as the objective. The actuators a car can carry, the production belt and the thorax
objective (CTI) are judged in tests/test_compare.py.

Criteria (built-in pulses): chest excursion <= 0.2 m; peak chest acceleration (CFC 180) <= 1.15 a_opt;
belt force within [0, 16 kN]; chest a3ms (cumulative) at least 15 % below the best passive belt
(load limiter 2-10 kN in 0.5 kN steps, lowest a3ms with excursion <= 0.2 m, else the stiffest).

The firmware's PI controller (K by the margin rule of the pure integral loop, Kp by the gain-margin
rule, ``sim/design/controller.py``) meets all four on every built-in pulse, and on a half-sine
and a trapezoid not used for tuning. The paper's pure integral controller (Kp = 0) does not on
fw50 (a3ms and peak): the ablation test keeps that measured. Fed the plant's TRUE chest
acceleration instead of the estimate (``run_closed_loop(feedback="true")``, a diagnosis), the same
loop does worse on ncap56 and fw50 (strict xfails, they turn red when a change makes them pass, or
makes them more than 3 % worse than measured):
in the controlled run the estimate overstates the chest deceleration, so the loop pulls less than
it would on the truth, which happens to suit the a3ms; its tracking error against a_ref over
[t1, te] is within 3 % either way.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from rt._generated.frames import FRAMES
from rt.enums import TICK_S
from rt.errors import InputError
from sim.common.constants import G0
from sim.crash.pulses import parse_pulse
from sim.design.design_file import make_design
from sim.design.settings import DesignSettings
from sim.devices.actuator import SAFE, STANDBY, Actuator, lag_alpha
from sim.devices.actuator_kinds import default_spec
from sim.devices.sensors import Accelerometer, Encoder
from sim.injury.metrics import cfc_filter, trace_injury_summary
from sim.loop.closed_loop import plot_fig4, run_closed_loop
from sim.model.derive import NQ
from sim.model.plant import IDX, MODE_FORCE, MODE_LOCKED, Stepper

#: the paper's idealisation: a force source with the design model's lag and no envelope
IDEAL = DesignSettings(actuator=default_spec("ideal"))

warnings.filterwarnings("ignore", message=".*stability_margins.*")

BUILTIN = ("ncap56", "odb64", "fw50")
_TRUE_FEEDBACK = ("fed the TRUE chest acceleration the loop pulls harder than on the estimate (which "
                  "overstates the deceleration in the controlled run) and overshoots a_ref after the onset "
                  "(module docstring)")
# a3ms / best passive a3ms with the true chest acceleration fed back, measured (criterion <= 0.85), and
# the ceiling 3 % above it: a result worse than that is a regression, and pytest.fail (not an
# AssertionError) turns the strict xfail red
TRUE_FEEDBACK_RATIO = {"ncap56": 0.8557, "fw50": 0.8887}
CEILING = 1.03


def _known_miss(*names):
    """Built-in pulses with this criterion marked as a known miss (strict: a pass turns it red)."""
    def mark(n):
        r = TRUE_FEEDBACK_RATIO[n]
        return pytest.mark.xfail(strict=True, raises=AssertionError,
                                 reason=f"{_TRUE_FEEDBACK}; measured a3ms {r:.4f} x the best passive, "
                                        f"ceiling {CEILING * r:.4f}")
    return [pytest.param(n, marks=mark(n)) if n in names else n for n in BUILTIN]


def _summary(tr):
    return trace_injury_summary(tr)


@pytest.fixture(scope="module")
def results(plant, best_passive):
    """``results(name, feedback="estimate")``: (design, trace, best passive level in N, its summary,
    the controlled run's summary, a_opt in g) of the seed-1 closed loop on pulse ``name``, each run
    once per module (the best passive belt once per session)."""
    cache: dict = {}

    def get(name, feedback="estimate"):
        if (name, feedback) in cache:
            return cache[(name, feedback)]
        if feedback != "estimate":
            d, _, ll, sp, _, a_opt_g = get(name)
            tr = run_closed_loop(parse_pulse(name), d, plant=plant, seed=1, feedback=feedback)
            cache[(name, feedback)] = (d, tr, ll, sp, _summary(tr), a_opt_g)
            return cache[(name, feedback)]
        pulse = parse_pulse(name)
        d = make_design(pulse, plant=plant, settings=IDEAL)
        tr = run_closed_loop(pulse, d, plant=plant, seed=1)
        ll, _, sp = best_passive(name)
        sc = _summary(tr)
        a_opt_g = d["reference"]["a_opt_mps2"] / G0
        cache[(name, feedback)] = (d, tr, ll, sp, sc, a_opt_g)
        rows = [("chest a3ms [g]", "chest_a3ms_g", "{:.1f}"),
                ("peak chest [g]", "peak_chest_accel_g", "{:.1f}"),
                ("deflection [mm]", "chest_deflection_max_mm", "{:.1f}"),
                ("excursion [m]", "chest_excursion_max_m", "{:.3f}"), ("VC [m/s]", "vc_max_mps", "{:.3f}"),
                ("CTI [-]", "cti", "{:.3f}"), ("belt force max [N]", "belt_force_max_n", "{:.0f}")]
        print(f"\n{name}: a_opt = {a_opt_g:.1f} g, K = {d['controller']['k_n_per_mps']:.4g} N/(m/s), "
              f"Kp = {d['controller']['kp_n_per_mps2']:.4g} N/(m/s^2); "
              f"best passive = load limiter {ll / 1e3:.1f} kN")
        print(f"  {'':20s} {'passive':>9s} {'controlled':>11s}")
        for label, key, fmt in rows:
            print(f"  {label:20s} {fmt.format(sp[key]):>9s} {fmt.format(sc[key]):>11s}")
        return cache[(name, feedback)]

    return get


# ------------------------------------------------------------------------------ sensors, actuator


def test_encoder_quantizes_on_its_ticks_only():
    enc = Encoder(1e-5, 2)
    assert enc.step(1, 0.0123456) is None
    assert enc.step(2, 0.0123456) == pytest.approx(0.01235, abs=1e-12)
    assert enc.step(4, -3.4e-6) == pytest.approx(0.0, abs=1e-15)
    x = np.linspace(-0.01, 0.01, 10001)
    err = np.array([enc.step(0, v) for v in x]) - x
    assert np.max(np.abs(err)) <= 0.5e-5 + 1e-15
    assert enc.noise_var_m2 == pytest.approx(1e-10 / 12)
    with pytest.raises(InputError, match="resolution_m must be > 0"):
        Encoder(0.0)


def test_accelerometer_seeded_noise_and_schedule():
    # no anti-alias filter: its start-up transient is tests/test_sensors.py's
    a1, a2, a3 = (Accelerometer(1.0, 10, seed=s, aa_cutoff_hz=None) for s in (7, 7, 8))
    s1 = [a1.step(k, -100.0) for k in range(1000)]
    s2 = [a2.step(k, -100.0) for k in range(1000)]
    s3 = [a3.step(k, -100.0) for k in range(1000)]
    assert s1 == s2 != s3
    vals = np.array([v for v in s1 if v is not None])
    assert len(vals) == 100 and all(v is None for k, v in enumerate(s1) if k % 10)
    assert abs(np.mean(vals) + 100.0) < 0.35 and 0.8 < np.std(vals) < 1.2
    assert np.allclose(vals / 0.05, np.round(vals / 0.05), atol=1e-9)


def test_actuator_delay_lag_rate_and_range(plant):
    st = Stepper(plant)
    act = Actuator(bandwidth_hz=100.0, f_rate_max_n_per_s=2e6, f_max_n=16000.0, f0_n=50.0)
    al = lag_alpha(100.0, TICK_S)
    assert act.step(st) == (MODE_FORCE, pytest.approx(50.0))  # nothing commanded yet
    act.command(STANDBY, 150.0)  # core step k
    mode, f = act.step(st)  # tick k + 1: lag towards 150 N
    assert mode == MODE_FORCE and f == pytest.approx(al * 50.0 + (1 - al) * 150.0, rel=1e-12)
    act.command(STANDBY, 1e5)  # far above: rate limit 200 N per tick, then the range
    f1 = act.step(st)[1]
    assert f1 - f == pytest.approx(200.0)
    for _ in range(200):
        f2 = act.step(st)[1]
    assert f2 == 16000.0
    act.command(STANDBY, -50.0)
    for _ in range(2000):
        f3 = act.step(st)[1]
    assert f3 == 0.0


def test_actuator_safe_locks_without_a_jump(plant):
    st = Stepper(plant)
    act = Actuator(f_fallback_n=4000.0, f0_n=50.0)
    a = -150.0  # a steady 15 g deceleration loads the belt
    for k in range(300):
        act.command(STANDBY, 3000.0)
        mode, f = act.step(st)
        f_last = st.step(k * TICK_S, mode, f, a, a)
        act.after_step(f_last)
    assert st.x[NQ + IDX["x_s"]] != 0.0
    act.command(SAFE, 0.0)
    x_s, v_s = st.x[IDX["x_s"]], st.x[NQ + IDX["x_s"]]
    mode, _ = act.step(st)
    assert mode == MODE_LOCKED and act.locked and st.rp[2] == 4000.0
    # at the lock instant the lock's spring-damper force is the force held: no jump
    assert st.rp[0] * (x_s - st.rs[0]) + st.rp[1] * v_s == pytest.approx(f_last, rel=1e-9)
    f_locked = st.step(0.03, mode, 0.0, a, a)
    # one tick later it has moved by the spring rate times the pay-out, plus at most the damper's
    # share as the spool's own velocity dies out (the force does not jump to the fallback level)
    assert abs(f_locked - f_last) <= st.rp[0] * abs(v_s) * 1e-4 * 1.5 + st.rp[1] * abs(v_s) + 50.0
    assert abs(f_locked - f_last) < 0.5 * abs(4000.0 - 50.0)
    for k in range(300):
        act.step(st)
        f_end = st.step(0.03 + k * TICK_S, MODE_LOCKED, 0.0, a, a)
    assert 0.0 <= f_end <= 4000.0 + 1e-9


# ------------------------------------------------------------------------------ loop behaviour


def test_crash_detection_and_command_timeline(results):
    d, tr, *_ = results("ncap56")  # make_design and the seed-1 run
    k_det = d["meta"]["settings"]["detection_tick"]
    state = tr.extra["state"]
    assert state[k_det - 1] == 1 and state[k_det] == 2  # STANDBY -> ACTIVE at the predicted tick
    f_cmd = tr.extra["f_cmd_n"]
    assert np.all(f_cmd[:k_det] == d["controller"]["f_pretension_n"])
    # the first command that differs from the standby force reaches the belt 1 + delay_ticks later
    k1 = k_det + int(np.argmax(f_cmd[k_det:] != f_cmd[k_det - 1]))
    k_sent = k1 + (k1 % 2)  # sent on ActuatorCmd ticks
    k_acts = k_sent + 1 + d["actuator"]["delay_ticks"]
    al = lag_alpha(d["actuator"]["bandwidth_hz"], TICK_S)
    f_pre = d["controller"]["f_pretension_n"]
    assert tr.f_belt_n[k_acts] == pytest.approx(f_pre, abs=1e-9)  # force over [t_k, t_k+1) of tick k
    # the plant obeys the command as the ActuatorCmd frame carries it: rounded to the f_cmd_n LSB
    lsb = next(s[4] for f in FRAMES if f["name"] == "ActuatorCmd" for s in f["signals"] if s[0] == "f_cmd_n")
    f_sent = round(f_cmd[k_sent] / lsb) * lsb
    assert abs(f_sent - f_cmd[k_sent]) <= lsb / 2
    assert tr.f_belt_n[k_acts + 1] == pytest.approx(al * f_pre + (1 - al) * f_sent, rel=1e-12)
    assert np.all(tr.extra["a_ref_mps2"][:k_det] == 0.0)
    assert tr.extra["a_ref_mps2"][k_det + 1] < 0.0


def test_encoder_loss_goes_safe_with_continuous_force(plant):
    pulse = parse_pulse("ncap56")
    d = make_design(pulse, plant=plant, settings=IDEAL)
    tr = run_closed_loop(pulse, d, plant=plant, seed=1, faults={"encoder_lost_from_s": 0.03})
    state = tr.extra["state"]
    k_safe = int(np.argmax(state == 3))
    assert k_safe > 0 and np.all(state[k_safe:] == 3)
    t_timeout = 0.03 + d["safety"]["encoder_timeout_ticks"] * TICK_S
    assert tr.time_s[k_safe] == pytest.approx(t_timeout, abs=3e-4)
    assert np.max(np.abs(np.diff(tr.f_belt_n[k_safe - 20:k_safe + 1]))) < 300.0  # rate-limited before
    # ActuatorCmd goes out on even ticks and applies 1 + delay_ticks later: trace row k_cmd + 2 + delay on
    k_cmd = k_safe + (k_safe % 2)
    k_on = k_cmd + 2 + d["actuator"]["delay_ticks"]
    assert np.max(tr.f_belt_n[k_on:]) <= d["controller"]["f_fallback_n"] + 1e-6
    assert np.max(tr.f_belt_n[k_on - 1]) > d["controller"]["f_fallback_n"]  # not a tick earlier
    with pytest.raises(InputError, match="unknown fault key"):
        run_closed_loop(pulse, d, plant=plant, faults={"bogus": 1})


# ------------------------------------------------------------------------------ crash criteria

def _tracking_rms(d, tr):
    """RMS of CFC 180 chest acceleration minus a_ref over [t1, te] after detection (m/s^2)."""
    k0 = d["meta"]["settings"]["detection_tick"]
    r = d["reference"]
    k1, ke = k0 + int(round(r["t1_s"] / TICK_S)), k0 + int(round(r["te_s"] / TICK_S))
    e = cfc_filter(tr.a_chest_mps2, TICK_S, 180.0)[k1:ke] - tr.extra["a_ref_mps2"][k1:ke]
    return float(np.sqrt(np.mean(e * e)))


@pytest.mark.parametrize("name", BUILTIN)
def test_belt_force_within_limits(results, name):
    _, tr, *_ = results(name)
    assert np.min(tr.f_belt_n) >= 0.0 and np.max(tr.f_belt_n) <= 16000.0
    assert np.min(tr.extra["f_cmd_n"]) >= 0.0 and np.max(tr.extra["f_cmd_n"]) <= 16000.0


@pytest.mark.parametrize("name", BUILTIN)
def test_chest_excursion_within_space(results, name):
    *_, sc, _ = results(name)
    assert sc["chest_excursion_max_m"] <= 0.2


@pytest.mark.parametrize("name", BUILTIN)
def test_peak_chest_acceleration_near_a_opt(results, name):
    *_, sc, a_opt_g = results(name)
    assert sc["peak_chest_accel_g"] <= 1.15 * a_opt_g


@pytest.mark.parametrize("name", BUILTIN)
def test_a3ms_15_percent_below_best_passive(results, name):
    _, _, _, sp, sc, _ = results(name)
    assert sc["chest_a3ms_g"] <= 0.85 * sp["chest_a3ms_g"]


UNTUNED = ("halfsine:dv_kph=50,duration_ms=90", "trapezoid:dv_kph=56,duration_ms=100,rise_ms=20")


@pytest.mark.parametrize("name", UNTUNED)
def test_all_criteria_on_pulses_not_used_for_tuning(results, name):
    """The same four criteria on two pulse shapes that played no part in choosing the controller."""
    _, tr, _, sp, sc, a_opt_g = results(name)
    assert sc["chest_excursion_max_m"] <= 0.2
    assert np.min(tr.f_belt_n) >= 0.0 and np.max(tr.f_belt_n) <= 16000.0
    assert sc["peak_chest_accel_g"] <= 1.15 * a_opt_g
    assert sc["chest_a3ms_g"] <= 0.85 * sp["chest_a3ms_g"]


@pytest.mark.parametrize("name", BUILTIN)
def test_observer_is_not_what_limits_tracking(results, name):
    """Fed the true chest acceleration, the loop tracks a_ref no better than fed the estimate."""
    d, tr_est, *_ = results(name)
    _, tr_true, *_ = results(name, "true")
    assert tr_true.meta["feedback"] == "true" and tr_est.meta["feedback"] == "estimate"
    r_est, r_true = _tracking_rms(d, tr_est), _tracking_rms(d, tr_true)
    print(f"\n{name}: |a_chest - a_ref| RMS over [t1, te]: estimate fed back {r_est:.1f}, "
          f"true fed back {r_true:.1f} m/s^2")
    assert r_true >= 0.97 * r_est
    # and the two runs did differ (the switch is live): different forces
    assert np.max(np.abs(tr_true.f_belt_n - tr_est.f_belt_n)) > 100.0


@pytest.mark.parametrize("name", _known_miss(*TRUE_FEEDBACK_RATIO))
def test_a3ms_15_percent_below_best_passive_with_true_feedback(results, name):
    _, _, _, sp, sc, _ = results(name, "true")
    print(f"\n{name}, true chest acceleration fed back: a3ms {sc['chest_a3ms_g']:.2f} g "
          f"({sc['chest_a3ms_g'] / sp['chest_a3ms_g'] - 1:+.1%} against the best passive), "
          f"peak {sc['peak_chest_accel_g']:.2f} g")
    measured = TRUE_FEEDBACK_RATIO.get(name)
    ratio = sc["chest_a3ms_g"] / sp["chest_a3ms_g"]
    if measured is not None and ratio > CEILING * measured:
        pytest.fail(f"{name}, true feedback: a3ms {ratio:.4f} x the best passive, worse than the known "
                    f"miss's ceiling {CEILING * measured:.4f} (measured {measured:.4f})")
    assert sc["chest_a3ms_g"] <= 0.85 * sp["chest_a3ms_g"]


def test_proportional_term_is_what_meets_fw50(plant, results):
    """Ablation: the same design with Kp = 0 (the paper's pure integral controller) misses fw50's a3ms
    and peak criteria that the PI design meets (test_a3ms_15_percent_below_best_passive)."""
    d_pi, _, _, sp, sc_pi, a_opt_g = results("fw50")
    pulse = parse_pulse("fw50")
    d_i = make_design(pulse, plant=plant, settings=dataclasses.replace(IDEAL, proportional=False))
    assert d_i["controller"]["kp_n_per_mps2"] == 0.0
    assert d_i["controller"]["k_n_per_mps"] == d_pi["controller"]["k_n_per_mps"]
    sc_i = _summary(run_closed_loop(pulse, d_i, plant=plant, seed=1))
    print(f"\nfw50 a3ms / peak: PI {sc_pi['chest_a3ms_g']:.2f} / {sc_pi['peak_chest_accel_g']:.2f} g, pure "
          f"integral {sc_i['chest_a3ms_g']:.2f} / {sc_i['peak_chest_accel_g']:.2f} g; 0.85 x best passive "
          f"{0.85 * sp['chest_a3ms_g']:.2f} g, 1.15 a_opt {1.15 * a_opt_g:.2f} g")
    assert sc_i["chest_a3ms_g"] > 0.85 * sp["chest_a3ms_g"] >= sc_pi["chest_a3ms_g"]
    assert sc_i["peak_chest_accel_g"] > 1.15 * a_opt_g >= sc_pi["peak_chest_accel_g"]


def test_feedback_option_rejects_unknown_values(plant):
    pulse = parse_pulse("ncap56")
    with pytest.raises(InputError, match="feedback must be one of"):
        design = make_design(pulse, plant=plant, settings=IDEAL)
        run_closed_loop(pulse, design, plant=plant, feedback="oracle")


def test_fig4_plot(results, tmp_path):
    _, tr, *_ = results("ncap56")
    p = tmp_path / "fig4.png"
    plot_fig4(tr, p)
    assert p.stat().st_size > 10_000
    assert math.isfinite(float(np.max(np.abs(tr.extra["a_chest_est_mps2"]))))
