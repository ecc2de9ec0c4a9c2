"""Tests of rt.state_machine, mostly through the core (tests/rt_rig.py): the lifecycle, crash
detection, every fault going SAFE in its stated number of ticks, the E2E error window, latching and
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


def test_crash_detection_needs_consecutive_samples(rig):
    rig.step(100)
    rig.a_veh = -40.0
    rig.step(20)  # samples at 100, 110: two below
    rig.a_veh = 0.0
    rig.step(10)  # sample at 120 resets the count
    assert rig.core.state == smm.STANDBY
    rig.a_veh = -40.0
    rig.step(20)  # samples at 130, 140
    assert rig.core.state == smm.STANDBY
    st = rig.step(1)  # sample at 150 is the third in a row
    assert rig.core.state == smm.ACTIVE and st & ST_TRIGGERED and rig.core.trigger_tick == 150
    rig.step(2)
    assert rig.sent[-1][2] == 2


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
    monkeypatch.setattr(r3.core._ctrl, "step", lambda n, a, deflection_m=0.0: math.nan)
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
    rig.step(40)
    rig.fault = 0
    rig.step(3000)
    assert rig.core.state == smm.SAFE and rig.core._sm.safe_latched
