"""Tests of rt.core.Core itself on the synthetic design (tests/rt_rig.py): the inputs the observer is
fed, NaN and garbage frames, no allocation per step, the frame batches, tick slips and gaps."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rt_rig import Rig, least_step_peak, make_design, reference_observer

from rt import state_machine as smm
from rt.codec import FrameCodec
from rt.config import load_design
from rt.core import MAX_CATCHUP_TICKS, ST_ENCODER_FRESH, ST_TICK_SLIP, RxBatch


def test_core_feeds_observer_with_delayed_held_force(design):
    """The core's estimate equals the reference observer fed with the documented inputs:
    force = ActuatorCmd force held 1 + delay_ticks ticks ago, a_veh = last valid sample."""
    r = Rig(design)
    r.core.activate(0)
    log = []
    for k in range(600):
        r.x_belt = 0.02 * math.sin(k / 40.0)
        r.a_veh = -200.0 * math.sin(math.pi * k / 600.0)
        if k == 50:
            r.core.trigger(50)
        st = r.step(1)
        log.append((bool(st & ST_ENCODER_FRESH), r.core.x_belt_m, r.core.a_veh_mps2, r.core.f_held_n,
                    r.core.x_hat.copy(), r.core.a_chest_est_mps2))
    nd = 1 + design.actuator.delay_ticks
    held = [200.0] * nd + [e[3] for e in log]  # held[k + nd] = held after step k
    fresh = [e[0] for e in log]
    y = [e[1] for e in log]
    u = np.array([[held[k], log[k][2]] for k in range(len(log))])
    # u_{-1} at activation is [f_pretension, 0]
    u_ext = np.vstack([[200.0, 0.0], u])
    xr, zr = reference_observer(design, [False] + fresh, [0.0] + y, u_ext)
    xs = np.array([e[4] for e in log])
    assert np.max(np.abs(xs - xr[1:])) <= 1e-12 * max(1.0, np.max(np.abs(xr)))
    assert max(abs(e[5] - z) for e, z in zip(log, zr[1:, 0], strict=True)) < 1e-9
    assert any(f != 200.0 for f in held)  # the force did move


# ------------------------------------------------------------------------------- robustness


class NaNCodec(FrameCodec):
    """Real codec that writes NaN into every decoded physical value (a broken sensor path)."""

    def decode(self, frame_id, data, length, out):
        st = super().decode(frame_id, data, length, out)
        if st in (0, 2):
            names = self.signal_names(self.index_of(frame_id))
            for k, s in enumerate(names):
                if not s.endswith(("_CRC", "_Counter")):
                    out[k] = math.nan
        return st


@pytest.mark.parametrize("when", ["standby", "active"])
def test_nan_inputs_never_leave_the_core(design, when):
    r = Rig(design, codec=NaNCodec())
    r.core.activate(0)
    if when == "active":
        r.core.trigger(0)
    r.step(300)  # check_tx asserts finite, in-range outputs on every frame
    assert r.core.state == smm.SAFE and r.core.faults & (smm.FAULT_SENSOR | smm.FAULT_RANGE)
    assert math.isfinite(r.core.a_chest_est_mps2) and 0.0 <= r.core.f_cmd_n <= 16000.0
    assert np.all(np.isfinite(r.core.x_hat))


@pytest.mark.parametrize("kind", ["online", "table"])
def test_step_does_not_allocate(kind):
    def measure():
        r = Rig(load_design(make_design(3, kind=kind)))
        r.core.activate(0)
        r.core.trigger(0)
        r.a_veh = -300.0
        r.step(200)
        # pre-encode the sensor frames of ticks 200..1199 on the DBC schedule (valid CRCs and counters)
        frames = []
        for k in range(200, 1200):
            r.tick = k  # each frame signed with its own tick (SecOC freshness), as the plant would
            r.x_belt = 0.01 + 1e-6 * k
            if k % 2 == 0:
                r.frame("BeltEncoder", {"x_belt_m": r.x_belt})
            if k % 10 == 0:
                r.frame("CrashSensor", {"a_veh_mps2": r.a_veh})
            if k % 10 == 5:
                r.frame("ActuatorStatus", {"f_meas_n": 500.0, "ActuatorStatus_Mode": 2})
            frames.append([r.rx.frame(i) for i in range(r.rx.count)])
            r.rx.clear()
        rx, tx, core = r.rx, r.tx, r.core
        for k in range(200, 400):  # warm up (first decodes of each frame, small-int and float pools)
            for fid, data in frames[k - 200]:
                rx.push(fid, data, len(data))
            core.step(k, rx, tx)
        worst = 0
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        for k in range(400, 1200):
            for fid, data in frames[k - 200]:
                rx.push(fid, data, len(data))  # glue code, outside the measured step
            cur = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            core.step(k, rx, tx)
            worst = max(worst, tracemalloc.get_traced_memory()[1] - cur)  # transient allocations too
        after = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        return worst, (after - before, core)

    bound, worst, (growth, core) = least_step_peak(measure)
    assert core.state == smm.ACTIVE and core.faults_active == 0
    assert core.x_belt_m == pytest.approx(0.01 + 1e-6 * 1198, abs=1e-5)  # the receive path really ran
    assert growth < 1024, growth  # no growth over 800 steps
    # short-lived ints and floats, and one product's numpy bookkeeping; an array temporary (a
    # 29-vector alone is 344 bytes) or buffer would push the per-step peak past this bound
    assert worst < bound, worst


_frame_ids = st.one_of(st.sampled_from([0x10, 0x20, 0x30, 0x40, 0x50]), st.integers(-(2**40), 2**40))


# no deadline and no too-slow health check: both time the run on the wall clock
@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(frames=st.lists(st.tuples(_frame_ids, st.integers(0, 64), st.binary(min_size=0, max_size=64)),
                       max_size=20),
       raw_count=st.one_of(st.none(), st.integers(-5, 40)),
       raw_len=st.one_of(st.none(), st.integers(-(2**62), 2**62)),
       trigger=st.booleans())
def test_step_never_raises_on_garbage(design, frames, raw_count, raw_len, trigger):
    r = Rig(design)
    r.core.activate(0)
    if trigger:
        r.core.trigger(0)
    for k in range(3):
        for fid, ln, data in frames:
            r.rx.push(fid, data, ln)  # may refuse (bad id, short data): must not raise
        if raw_len is not None and r.rx.count:
            r.rx.lengths[0] = raw_len
            r.rx.ids[0] = raw_len
        if raw_count is not None:
            r.rx.count = raw_count
        st_ = r.core.step(k, r.rx, r.tx)
        assert isinstance(st_, int)
        r.check_tx()
        assert 0.0 <= r.core.f_cmd_n <= 16000.0 and math.isfinite(r.core.a_chest_est_mps2)


def test_batch_push_limits():
    b = RxBatch(2)
    assert b.push(0x20, b"\x01\x02\x03", 3) and b.push(0x20, np.zeros(8, np.uint8), 8)
    assert not b.push(0x20, b"", 0) and b.dropped == 1
    b.clear()
    assert not b.push(0x20, b"\x01", 2) and not b.push(-1, b"", 0) and not b.push(0x20, b"", 65)
    assert not b.push(0x20, [1, 2], 2) and not b.push(0x20, np.zeros(8), 8) and b.rejected == 5
    assert b.push(0x21, memoryview(b"abcd"), 4) and b.frame(0) == (0x21, b"abcd")


# ------------------------------------------------------------------------------- tick slips and gaps


def test_a_short_tick_slip_is_predicted_across(design):
    r, ref = Rig(design), Rig(design)
    for rg in (r, ref):
        rg.core.activate(0)
        rg.x_belt = 0.002  # STANDBY with a moving belt: the held force is the same in both
        rg.step(41)
    # ref steps every tick (no sensor frames on 41..43); r skips ticks 41..43
    for rg in (r, ref):
        rg.send = {k: False for k in rg.send}
    ref.step(3)
    r.tick += 3
    for rg in (r, ref):
        rg.send = {k: True for k in rg.send}
    st = r.step()
    ref.step()
    assert st & ST_TICK_SLIP and r.core.tick_slips == 1
    np.testing.assert_allclose(r.core.x_hat, ref.core.x_hat, rtol=0, atol=1e-12)
    assert r.core.state == ref.core.state == smm.STANDBY
    assert np.max(np.abs(r.core.x_hat)) > 1e-4  # the states really moved


def test_a_long_tick_gap_is_a_clock_fault(design):
    r = Rig(design)
    r.core.activate(0)
    r.step(20)
    r.tick += MAX_CATCHUP_TICKS + 1
    r.step()
    assert r.core.state == smm.SAFE and r.core.faults & smm.FAULT_CLOCK
