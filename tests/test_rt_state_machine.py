"""Tests of rt.state_machine, mostly through the core (tests/rt_rig.py): the lifecycle, crash
detection (velocity change in a sliding window; tests/test_rt_reference.py checks it against closed
forms), every fault going SAFE in its stated number of ticks, the E2E error window, latching and
recovery."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rt_rig import Rig

from rt import state_machine as smm
from rt.core import ST_BAD_TICK, ST_NOT_CONFIGURED, ST_TRIGGERED, Core, RxBatch, TxBatch


def test_lifecycle_and_standby_frames(design):
    core = Core()
    assert core.step(0, RxBatch(), TxBatch()) == ST_NOT_CONFIGURED
    r = Rig(design)
    r.step(4)
    assert r.core.state == smm.INIT and r.sent[-1][2] == 0 and r.sent[-1][1] == 0.0
    r.core.activate(r.tick)
    r.step(4)
    assert r.core.state == smm.STANDBY and r.sent[-1][1:] == (200.0, 1)
    assert r.core.faults == 0
    r.core.deactivate()
    r.step(2)
    assert r.core.state == smm.INIT and r.sent[-1][2] == 0


def test_crash_detection_is_a_velocity_change_in_a_sliding_window(rig):
    """0.5 m/s lost within the last 10 samples (10 ms), ACTIVE 20 ticks after the sample that reached it."""
    thr = rig.core.design.safety.crash_detect_dv_mps
    delay = rig.core.design.safety.crash_detect_delay_ticks
    n_win = rig.core.design.safety.crash_detect_window_ticks // rig.core.design.sensors.accel_period_ticks
    assert (thr, delay, n_win) == (0.5, 20, 10)
    rig.step(100)
    # a sustained 4 g (which a 3 g acceleration threshold would call a crash) loses only 0.4 m/s in
    # any 10 ms: never a crash
    rig.a_veh = -40.0
    rig.step(2000)
    assert rig.core.state == smm.STANDBY and rig.core._sm.dv_window_mps == pytest.approx(-0.4)
    rig.a_veh = 0.0
    rig.step(100)
    assert rig.core._sm.dv_window_mps == 0.0
    # two 0.3 m/s blows 10 samples apart: never both in the window
    for _ in range(2):
        rig.a_veh = -300.0
        rig.step(10)
        rig.a_veh = 0.0
        rig.step(90)
    assert rig.core.state == smm.STANDBY
    # 9 samples apart: both in the window, 0.6 m/s, the crash is decided at the second one
    rig.a_veh = -300.0
    rig.step(10)
    rig.a_veh = 0.0
    rig.step(80)
    start = rig.tick
    assert start % 10 == 0 and rig.core._sm.detect_tick == smm._NEVER
    rig.a_veh = -300.0
    rig.step(1)
    rig.a_veh = 0.0
    assert rig.core._sm.detect_tick == start and rig.core._sm.dv_window_mps == pytest.approx(-0.6)
    # ... and confirmed delay ticks later, whatever the samples do in between
    rig.step(delay - 1)
    assert rig.core.state == smm.STANDBY
    st = rig.step(1)
    assert rig.core.state == smm.ACTIVE and st & ST_TRIGGERED and rig.core.trigger_tick == start + delay
    rig.step(2)
    assert rig.sent[-1][2] == 2


def test_crash_detection_threshold_edge(design):
    """A constant deceleration fires after the number of samples its velocity change per sample says."""
    for a, n_need in ((-60.0, 9), (-100.0, 5), (-51.0, 10), (-49.0, None), (-501.0, 1)):
        sm = smm.StateMachine(design)
        sm.activate(0)
        fired = None
        for i in range(30):
            sm.accel_sample(a, 10 * i)
            if fired is None and sm.detect_tick != smm._NEVER:
                fired = i + 1
        # the rule written out: the first n with n * |a| * 1 ms >= 0.5 m/s, n <= 10 samples
        expect = next((n for n in range(1, 11) if n * -a * 1e-3 >= 0.5 - 1e-12), None)
        assert fired == expect == n_need, (a, fired, expect)


def test_recovery_clears_the_detection_window(design):
    sm = smm.StateMachine(design)
    sm.activate(0)
    for i in range(4):
        sm.accel_sample(-100.0, 10 * i)  # 0.4 m/s in the window
    assert sm.dv_window_mps == pytest.approx(-0.4)
    sm.last_encoder_tick = sm.last_accel_tick = sm.last_actuator_tick = 39
    assert sm.update(39, smm.FAULT_ACTUATOR) == smm.SAFE and not sm.safe_latched  # recoverable
    for t in range(40, 40 + sm.recovery_ticks + 1):
        sm.last_encoder_tick = sm.last_accel_tick = sm.last_actuator_tick = t
        sm.update(t, 0)
    assert sm.state == smm.STANDBY and sm.dv_window_mps == 0.0
    sm.accel_sample(-100.0, 2000)  # 0.1 m/s, not 0.5: the old samples are gone
    assert sm.detect_tick == smm._NEVER


def test_explicit_trigger(rig):
    rig.step(50)
    assert rig.core.trigger(48)
    rig.step(1)
    assert rig.core.state == smm.ACTIVE and rig.core.trigger_tick == 48
    assert not rig.core.trigger(60)  # already active


def _fault_case(rig, fault, expect_tick, make):
    """Run until SAFE; check the fault bit and that SAFE came exactly at expect_tick."""
    rig.step(100)
    make(rig)
    start = rig.tick
    while rig.core.state != smm.SAFE and rig.tick < start + 200:
        rig.step(1)
    assert rig.core.state == smm.SAFE
    assert rig.tick - 1 == expect_tick(start), (rig.tick - 1, start)
    assert rig.core.faults & fault
    rig.step(2)
    assert rig.sent[-1][1:] == (4500.0, 3)


def _stop(name):
    def f(r):
        r.send[name] = False
    return f


FAULT_CASES = {
    # last valid encoder frame at start-2, timeout 10 -> SAFE at start - 2 + 11
    "encoder_stale": (smm.FAULT_ENCODER_STALE, lambda s: s - 2 + 11, _stop("BeltEncoder")),
    "accel_stale": (smm.FAULT_ACCEL_STALE, lambda s: s - 10 + 51, _stop("CrashSensor")),
    "actuator_stale": (smm.FAULT_ACTUATOR_STALE, lambda s: s - 5 + 51, _stop("ActuatorStatus")),
    "actuator_fault": (smm.FAULT_ACTUATOR, lambda s: s + 5, lambda r: setattr(r, "fault", 4)),
    "encoder_range": (smm.FAULT_RANGE, lambda s: s, lambda r: setattr(r, "x_belt", 0.45)),
    "accel_range": (smm.FAULT_RANGE, lambda s: s, lambda r: setattr(r, "a_veh", -950.0)),
    "sensor_status": (smm.FAULT_SENSOR, lambda s: s, lambda r: setattr(r, "enc_status", 1)),
    # budget 3: the 4th corrupted encoder frame (every 2 ticks) trips it
    "encoder_e2e": (smm.FAULT_ENCODER_E2E, lambda s: s + 6, lambda r: r.corrupt.add("BeltEncoder")),
    "accel_e2e": (smm.FAULT_ACCEL_E2E, lambda s: s + 30, lambda r: r.corrupt.add("CrashSensor")),
}


@pytest.mark.parametrize("case", sorted(FAULT_CASES))
def test_fault_goes_safe_in_stated_ticks(rig, case):
    fault, expect, make = FAULT_CASES[case]
    _fault_case(rig, fault, expect, make)


def test_e2e_budget_is_a_sliding_window(rig):
    rig.step(100)
    for _ in range(3):  # three errors (the budget) spread out, then one more outside the window
        rig.corrupt.add("CrashSensor")
        rig.step(10)
        rig.corrupt.clear()
        rig.step(400)
    assert rig.core.state == smm.STANDBY
    rig.corrupt.add("CrashSensor")
    rig.step(10)  # 4th error, but the first is > 1000 ticks old
    assert rig.core.state == smm.STANDBY
    rig.corrupt.clear()


def test_e2e_window_edges_on_the_state_machine(design):
    sm = smm.StateMachine(design)
    sm.activate(0)
    ok = {"last_encoder_tick", "last_accel_tick", "last_actuator_tick"}
    for t in (100, 101, 102):
        sm.e2e_error(smm.STREAM_ENCODER, t)
    for a in ok:
        setattr(sm, a, 102)
    assert sm.update(102, 0) == smm.STANDBY  # 3 errors = the budget: fine
    sm.e2e_error(smm.STREAM_ENCODER, 103)
    sm.update(103, 0)
    assert sm.state == smm.SAFE and sm.faults_active == smm.FAULT_ENCODER_E2E
    for t in (1099, 1100):  # the error at 100 leaves the 1000-tick window after tick 1099
        for a in ok:
            setattr(sm, a, t)
        sm.update(t, 0)
        assert bool(sm.faults_active & smm.FAULT_ENCODER_E2E) == (t == 1099), t


def test_estimate_clock_and_command_faults(rig, monkeypatch):
    rig.step(100)
    rig.core._obs._vb[rig.core._obs._cur][1] = math.nan
    rig.step(1)
    assert rig.core.state == smm.SAFE and rig.core.faults & smm.FAULT_ESTIMATE
    assert np.all(np.isfinite(rig.core.x_hat))

    r2 = Rig(rig.core.design)
    r2.core.activate(0)
    r2.step(10)
    st = r2.core.step(5, r2.rx, r2.tx)
    assert st & ST_BAD_TICK and r2.core.state == smm.SAFE and r2.core.faults & smm.FAULT_CLOCK
    r2.check_tx()
    assert r2.sent[-1][1:] == (4500.0, 3)

    r3 = Rig(rig.core.design)
    r3.core.activate(0)
    r3.step(10)
    r3.core.trigger(10)
    monkeypatch.setattr(r3.core._ctrl, "step",
                        lambda n, ar, done, a, deflection_m=0.0, f_plan_n=0.0, f_hold_n=0.0: math.nan)
    r3.step(2)
    assert r3.core.state == smm.SAFE and r3.core.faults & smm.FAULT_COMMAND
    assert r3.core.f_cmd_n == 4500.0 and r3.sent[-1][1:] == (4500.0, 3)


def test_safe_in_active_is_latched(rig):
    rig.step(100)
    rig.core.trigger(100)
    rig.step(50)
    assert rig.core.state == smm.ACTIVE
    rig.send["BeltEncoder"] = False
    rig.step(20)
    assert rig.core.state == smm.SAFE
    rig.send["BeltEncoder"] = True
    rig.step(5000)
    assert rig.core.state == smm.SAFE and rig.core.faults_active == 0
    assert rig.core.faults & smm.FAULT_ENCODER_STALE
    rig.core.deactivate()
    rig.core.activate(rig.tick)
    rig.step(10)
    assert rig.core.state == smm.STANDBY


def test_safe_in_standby_recovers_after_clear_time(rig):
    rig.step(100)
    rig.fault = 1
    rig.step(10)
    assert rig.core.state == smm.SAFE
    rig.fault = 0
    rig.step(6)  # the next status frame (fault 0) clears the condition at tick 115
    clear_at = 115
    assert rig.core.faults_active == 0
    n_rec = rig.core._sm.recovery_ticks
    assert n_rec == 1000
    while rig.core.state == smm.SAFE and rig.tick < 3000:
        rig.step(1)
    assert rig.core.state == smm.STANDBY
    assert rig.tick - 1 == clear_at + n_rec - 1
    # OVERRUN is informational and may show up on a busy machine
    assert rig.core.faults & ~smm.FAULT_OVERRUN == 0 and rig.core.faults_seen & smm.FAULT_ACTUATOR


def test_crash_during_standby_safe_latches(rig):
    rig.step(100)
    rig.fault = 1
    rig.step(10)
    assert rig.core.state == smm.SAFE
    rig.a_veh = -100.0
    rig.step(60)  # 6 samples: 0.6 m/s within the window, a crash
    assert rig.core._sm.detect_tick != smm._NEVER
    rig.fault = 0
    rig.step(3000)
    assert rig.core.state == smm.SAFE and rig.core._sm.safe_latched
