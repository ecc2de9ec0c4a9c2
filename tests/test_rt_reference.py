"""Tests of rt.reference (the on-line ride-down plan) and of the velocity-change crash detection that
starts it, against closed forms and independent computations, on the synthetic online design of
tests/rt_rig.py (ONLINE_REF, DETECTION).

- the plan ``A = (W + v_rel)^2 / (2 (W^2 / (2 a_bar) + S))`` against the ride-down problem solved
  numerically (relative travel integrated with scipy's quad, A found with brentq), and its clipping;
- the jerk limit, the end of the pulse, ``done``, ``te_max_s``;
- the PreCrash closing speed: used, contradicted, ignored when invalid, stale or broken, and what
  CtrlStatus_RefSource says about it (decoded with the codec);
- the detection window against the closed-form sum of a sampled half-sine, spikes, no drift;
- no allocation through STANDBY -> ACTIVE with re-plans; the step never raises on PreCrash garbage.
"""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rt_rig import DETECTION, ONLINE_REF, TS, Rig, least_step_peak, make_design
from scipy.integrate import quad
from scipy.optimize import brentq

from rt import state_machine as smm
from rt.codec import FrameCodec
from rt.config import load_design
from rt.enums import (
    ACTIVE,
    PRECRASH_NO_TARGET,
    PRECRASH_VALID,
    REF_CRASH_SENSOR,
    REF_NONE,
    REF_PRECRASH,
    STANDBY,
)
from rt.reference import OnlineReference

R = ONLINE_REF
N_MASS = 3
I_X, I_V = 1, N_MASS + 1  # the chest's position and velocity in the chain's state (rt_rig.excursion_rows)


def _x_obs(x_rel=0.0, v_rel=0.0):
    x = np.zeros(2 * N_MASS)
    x[I_X], x[I_V] = x_rel, v_rel
    return x


def _vc_precrash(v, sigma):
    return (1.0 + R["restitution"]) * (v + R["precrash_k_sigma"] * sigma)


# ------------------------------------------------------------------------------- the plan


def ride_down_decel(w, u, a_bar, s):
    """The constant occupant deceleration (m/s^2) at which an occupant ``u`` (m/s) faster than the
    vehicle's final speed, ``s`` (m) from the end of its space, ends exactly there, the vehicle
    losing its ``w`` (m/s) at ``a_bar`` (m/s^2): the relative travel integrated, not the formula."""

    def rel_travel(a):
        t_occ, t_veh = u / a, w / a_bar
        t_end = max(t_occ, t_veh)
        kinks = [t for t in (t_occ, t_veh) if 0.0 < t < t_end]
        val, _ = quad(lambda t: max(u - a * t, 0.0) - max(w - a_bar * t, 0.0), 0.0, t_end,
                      points=kinks or None, epsabs=1e-14, epsrel=1e-13, limit=200)
        return val

    return brentq(lambda a: rel_travel(a) - s, 1e-3, 1e8, xtol=1e-12, rtol=1e-13, maxiter=500)


def _plan_once(design, w, v_rel, x_rel, decel, pc=None):
    """An OnlineReference after one (re-planning) tick in the given state: ``w`` m/s still to lose
    (from the design's v_design or the PreCrash ``pc`` = (v, sigma)), the chest at ``x_rel`` moving
    at ``v_rel``, the vehicle decelerating at ``decel``."""
    ref = OnlineReference(design)
    vc = R["v_design_mps"]
    if pc is not None:
        ref.precrash(pc[0], pc[1], True)
        vc = _vc_precrash(*pc)
    ref.reset(w - vc + decel * TS)  # the tick below takes decel * TS off
    ref.step(0, -decel, _x_obs(x_rel, v_rel))
    return ref


PLAN_GRID = [(w, v, x, dec) for w in (0.0, 2.0, 8.0, 15.0) for v in (-0.5, 0.0, 1.5, 4.0)
             for x in (0.0, 0.06, 0.14) for dec in (0.0, 150.0, 400.0)]


def test_plan_is_the_ride_down_deceleration(design):
    seen = {"zero": 0, "interior": 0, "a_max": 0}
    for w, v_rel, x_rel, decel in PLAN_GRID:
        ref = _plan_once(design, w, v_rel, x_rel, decel)
        assert ref.source == REF_CRASH_SENSOR and ref.w_mps == pytest.approx(w, abs=1e-12)
        a_bar = max(R["a_floor_mps2"], R["shape_factor"] * decel)
        assert ref.a_bar_mps2 == a_bar
        u, s = w + v_rel, R["s_plan_m"] - x_rel
        if u <= 0.0:
            expect, seen["zero"] = 0.0, seen["zero"] + 1
        else:
            a = ride_down_decel(w, u, a_bar, s)
            expect = min(a, R["a_max_mps2"])
            seen["a_max" if a >= R["a_max_mps2"] else "interior"] += 1
        assert ref.a_target_mps2 == pytest.approx(expect, rel=1e-9, abs=1e-12), (w, v_rel, x_rel, decel)
        # the first tick moves a_ref by at most the jerk limit towards -A
        assert ref.a_ref_mps2 == pytest.approx(-min(expect, R["jerk_max_mps3"] * TS), rel=1e-12)
    assert all(n >= 3 for n in seen.values()), seen  # each branch exercised


def test_the_longest_rest_of_a_pulse_floors_the_mean_deceleration_ahead():
    """With ``t_rest_max_s`` the vehicle's mean deceleration ahead is at least W / t_rest_max_s, and
    the plan is the ride-down deceleration for that mean (solved numerically, as above); without it
    (the shared design) ``a_mean`` is ``a_bar``."""
    t_rest = 0.05  # W / t_rest spans 0-300 m/s^2 on the grid: the floor both binds and does not
    ref_design = load_design(make_design(reference__t_rest_max_s=t_rest))
    seen = {"floor": 0, "peak": 0}
    for w, v_rel, x_rel, decel in PLAN_GRID:
        ref = _plan_once(ref_design, w, v_rel, x_rel, decel)
        a_bar = max(R["a_floor_mps2"], R["shape_factor"] * decel)
        assert ref.a_bar_mps2 == a_bar  # the peak's term is kept apart
        a_mean = max(a_bar, ref.w_mps / t_rest)
        # w * (1 / t) against w / t: three roundings of at most 2^-53 each (1 / t, the product, the
        # quotient), within 4 * 2^-53
        assert ref.a_mean_mps2 == pytest.approx(a_mean, rel=4 * 2.0 ** -53, abs=0.0)
        seen["floor" if ref.w_mps / t_rest > a_bar else "peak"] += 1
        u, s = w + v_rel, R["s_plan_m"] - x_rel
        if u > 0.0 and s > 0.0:
            expect = min(ride_down_decel(w, u, a_mean, s), R["a_max_mps2"])
            assert ref.a_target_mps2 == pytest.approx(expect, rel=1e-9, abs=1e-12), (w, v_rel, x_rel, decel)
    assert min(seen.values()) >= 10, seen
    plain = _plan_once(load_design(make_design()), 15.0, 1.5, 0.06, 0.0)
    assert plain.a_mean_mps2 == plain.a_bar_mps2 == R["a_floor_mps2"]


@pytest.mark.parametrize("pc", [(10.0, 0.5), (4.0, 0.0), (20.0, 2.0)])
def test_plan_with_a_precrash_speed(design, pc):
    for w, v_rel, x_rel in ((1.0, 1.0, 0.02), (3.0, 0.5, 0.1), (0.5, 2.0, 0.0)):
        ref = _plan_once(design, w, v_rel, x_rel, 200.0, pc=pc)
        assert ref.source == REF_PRECRASH and ref.w_mps == pytest.approx(w, abs=1e-12)
        a_bar = R["shape_factor"] * 200.0
        expect = min(ride_down_decel(w, w + v_rel, a_bar, R["s_plan_m"] - x_rel), R["a_max_mps2"])
        assert ref.a_target_mps2 == pytest.approx(expect, rel=1e-9)


@pytest.mark.parametrize("x_rel", [R["s_plan_m"], R["s_plan_m"] + 0.05])
def test_no_space_left_asks_for_a_max(design, x_rel):
    for w, v_rel in ((0.0, 0.1), (5.0, -1.0), (15.0, 2.0)):
        assert _plan_once(design, w, v_rel, x_rel, 100.0).a_target_mps2 == R["a_max_mps2"]
    # an occupant already at or below the vehicle's final speed needs nothing, space or not
    assert _plan_once(design, 0.0, -0.1, x_rel, 100.0).a_target_mps2 == 0.0


def test_jerk_limit_ramps_to_the_target_and_back(design):
    ref = OnlineReference(design)
    ref.reset(0.0)
    da = R["jerk_max_mps3"] * TS
    a, tgt = [], []
    for n in range(600):
        v_rel = 3.0 if n < 300 else -20.0  # from n = 300 W + v_rel < 0, nothing is needed: target 0
        a.append(ref.step(n, -200.0, _x_obs(0.02, v_rel)))
        tgt.append(ref.a_target_mps2)
    a, tgt = np.array(a), np.array(tgt)
    assert np.max(np.abs(np.diff(np.concatenate([[0.0], a])))) <= da * (1.0 + 1e-12)
    # onset: a straight ramp at the limit, then on the target at every tick (re-plans included)
    n_on = int(np.argmax(a == -tgt))
    assert 5 < n_on < 300 and np.all(a[n_on:300] == -tgt[n_on:300])
    assert a[:n_on] == pytest.approx(-da * np.arange(1, n_on + 1), rel=1e-9)
    assert tgt[n_on - 1] > da * n_on > tgt[n_on - 1] - da
    # release: the target drops to 0 at the re-plan at 300; a_ref climbs back at the limit
    assert tgt[300] == 0.0
    n_off = int(np.argmax(a[300:] == 0.0)) + 300
    assert n_off - 300 == math.ceil(-a[299] / da - 1e-9) - 1
    assert a[300:n_off] == pytest.approx(a[299] + da * np.arange(1, n_off - 299), rel=1e-9, abs=1e-9)
    assert np.all(a[n_off:] == 0.0)


# ------------------------------------------------------------------------------- end of the pulse


def _run(ref, decel_of_n, v_rel_of_n, n_ticks):
    """Step ``ref`` and return per tick (a_ref, done, pulse_over, w)."""
    out = []
    for n in range(n_ticks):
        a = ref.step(n, -decel_of_n(n), _x_obs(0.03, v_rel_of_n(n)))
        out.append((a, ref.done, ref.pulse_over, ref.w_mps))
    return out


def test_a_quiet_spell_ends_the_pulse_then_done_when_the_occupant_stopped(design):
    ref = OnlineReference(design)
    ref.reset(0.0)
    q0, rp = 300, R["replan_ticks"]
    out = _run(ref, lambda n: 200.0 if n < q0 else 0.0, lambda n: 1.0 if n < 400 else -0.1, 600)
    over = q0 + R["end_ticks"] - 1  # the end_ticks-th quiet tick
    assert not any(o[2] for o in out[:over]) and all(o[2] for o in out[over:])
    first_replan = -(-over // rp) * rp
    assert out[first_replan][3] == 0.0 and out[first_replan - rp][3] > 0.0  # W = 0 once over
    # the occupant still moves forward until 400: not done; done at the first re-plan after
    assert not any(o[1] for o in out[:400]) and all(o[1] and o[0] == 0.0 for o in out[400:])
    assert ref.done and ref.source == REF_CRASH_SENSOR


def test_a_precrash_speed_still_to_lose_makes_the_quiet_spell_a_pause(design):
    ref = OnlineReference(design)
    pc = (15.0, 0.5)
    ref.precrash(*pc, True)
    ref.reset(0.0)
    out = _run(ref, lambda n: 200.0 if n < 300 or n >= 1500 else 0.0, lambda n: 1.0, 2000)
    # 6 m/s lost of (1 + e) (v + k sigma) = 17.6 m/s: a quiet 120 ms is a pause between two humps
    assert not any(o[2] or o[1] for o in out)
    assert ref.source == REF_PRECRASH
    assert out[1000][3] == pytest.approx(_vc_precrash(*pc) - 200.0 * 300 * TS, rel=1e-9)
    # the same run without it: the pulse is over in the pause
    ref2 = OnlineReference(design)
    ref2.reset(0.0)
    out2 = _run(ref2, lambda n: 200.0 if n < 300 or n >= 1500 else 0.0, lambda n: 1.0, 2000)
    assert out2[349][2] and out2[1000][3] == 0.0


def test_renewed_deceleration_reopens_the_pulse(design):
    ref = OnlineReference(design)
    ref.reset(0.0)
    hump2 = 800
    low = R["a_floor_mps2"] - 1.0  # above the end criterion, below a_floor: does not reopen
    out = _run(ref, lambda n: 200.0 if n < 300 or n >= hump2 else (low if n >= 700 else 0.0),
               lambda n: 1.0, 1000)
    assert out[hump2 - 1][2] and out[hump2 - 1][3] == 0.0  # over
    assert not out[hump2][2]  # the first tick at or above a_floor reopens it
    w = out[hump2][3]  # planned at this re-plan tick with the speed still to lose
    expect = R["v_design_mps"] - 200.0 * TS * (300 + 1) - (R["a_floor_mps2"] - 1.0) * TS * 100
    assert hump2 % R["replan_ticks"] == 0 and w == pytest.approx(expect, rel=1e-9)
    assert not ref.done and out[-1][0] < 0.0


def test_te_max_ends_the_reference(design):
    ref = OnlineReference(design)
    ref.reset(0.0)
    n_max = round(R["te_max_s"] / TS)
    out = _run(ref, lambda n: 100.0, lambda n: 1.0, n_max + 50)
    assert not any(o[1] for o in out[:n_max]) and out[n_max - 1][0] < 0.0
    assert all(o[1] and o[0] == 0.0 for o in out[n_max:])


# ------------------------------------------------------------------------------- PreCrash


def test_precrash_is_used_until_contradicted(design):
    pc, decel = (5.0, 0.5), 320.0
    vc = _vc_precrash(*pc)
    ref = OnlineReference(design)
    ref.precrash(*pc, True)
    ref.reset(0.0)
    # after tick n the vehicle has lost decel * TS * (n + 1): contradicted from the first re-plan at
    # or after the tick where that exceeds vc
    n_cross = vc / (decel * TS) - 1.0
    assert abs(n_cross - round(n_cross)) > 0.1  # not on a rounding edge
    rp = R["replan_ticks"]
    first = -(-math.ceil(n_cross) // rp) * rp
    for n in range(first + 3 * rp):
        ref.step(n, -decel, _x_obs(0.0, 1.0))
        lost = decel * TS * (n + 1)
        if n < first:
            assert ref.source == REF_PRECRASH
            if n % rp == 0:
                assert ref.w_mps == pytest.approx(vc - lost, rel=1e-9)
        else:
            assert ref.source == REF_CRASH_SENSOR, n
            if n % rp == 0:
                assert ref.w_mps == pytest.approx(R["v_design_mps"] - lost, rel=1e-9)


def test_precrash_not_valid_is_not_used(design):
    ref = OnlineReference(design)
    ref.precrash(5.0, 0.5, False)
    ref.reset(-0.3)
    ref.step(0, -100.0, _x_obs())
    assert ref.source == REF_CRASH_SENSOR
    assert ref.w_mps == pytest.approx(R["v_design_mps"] - 0.3 - 100.0 * TS, rel=1e-12)


def _crash_rig(design, pc_status=PRECRASH_VALID, v_close=15.0, sigma=0.5, pc_until=None, corrupt_pc=False,
               a_veh=-300.0, n_ticks=1400, t_crash=1000):
    """A rig with the PreCrash sensor on (until ``pc_until``) and a crash from ``t_crash``."""
    r = Rig(design)
    r.core.activate(0)
    r.send["PreCrash"] = True
    r.v_close, r.v_sigma, r.pc_status = v_close, sigma, pc_status
    if corrupt_pc:
        r.corrupt.add("PreCrash")
    log = []
    for k in range(n_ticks):
        if pc_until is not None and k > pc_until:
            r.send["PreCrash"] = False
        r.a_veh = a_veh if k >= t_crash else 0.0
        r.step()
        ref = r.core.reference
        log.append((r.core.state, ref.source, ref.dv_mps))
    return r, log


def _sources_sent(r, state=ACTIVE):
    return [src for _, stt, src in r.status if stt == state]


def test_core_uses_a_fresh_valid_precrash_and_says_so(design):
    r, log = _crash_rig(design)
    tt = r.core.trigger_tick
    # 2 samples of -300 m/s^2 (0.6 m/s) reach the 0.5 m/s threshold at the sample at 1010
    assert tt == 1010 + DETECTION["crash_detect_delay_ticks"]
    assert r.core.precrash_mps[2] == 1300 and r.core.faults == 0  # the last frame, every 100 ticks
    assert _sources_sent(r, STANDBY) and set(_sources_sent(r, STANDBY)) == {REF_NONE}
    sent = _sources_sent(r)
    assert len(sent) >= 3 and set(sent) == {REF_PRECRASH}
    # the plan starts from the window's velocity change at the trigger (the samples at 1000..1030:
    # the speed lost before detection), then integrates every tick's a_veh
    assert log[tt][2] == pytest.approx(-4 * 300.0 * 1e-3 - 300.0 * TS, rel=1e-12)
    assert log[-1][2] == pytest.approx(log[tt][2] - 300.0 * TS * (len(log) - 1 - tt), rel=1e-12)
    last_replan = tt + (len(log) - 1 - tt) // R["replan_ticks"] * R["replan_ticks"]
    assert r.core.reference.w_mps == pytest.approx(_vc_precrash(15.0, 0.5) + log[last_replan][2], rel=1e-12)


def test_core_drops_a_contradicted_precrash(design):
    vc = _vc_precrash(3.0, 1.0)
    r, log = _crash_rig(design, v_close=3.0, sigma=1.0, n_ticks=1600)
    tt = r.core.trigger_tick
    rp = R["replan_ticks"]
    replans = [(src, dv) for k, (stt, src, dv) in enumerate(log) if stt == ACTIVE and (k - tt) % rp == 0]
    assert replans and all((src == REF_PRECRASH) == (-dv < vc) for src, dv in replans)
    assert {s for s, _ in replans} == {REF_PRECRASH, REF_CRASH_SENSOR}
    sent = _sources_sent(r)
    assert sent[0] == REF_PRECRASH and sent[-1] == REF_CRASH_SENSOR  # CtrlStatus shows the switch


@pytest.mark.parametrize("case", ["no_target", "stale", "bad_e2e", "sigma_out_of_range"])
def test_core_ignores_an_unusable_precrash(design, case):
    kw = {"no_target": {"pc_status": PRECRASH_NO_TARGET}, "stale": {"pc_until": 400},
          "bad_e2e": {"corrupt_pc": True}, "sigma_out_of_range": {"sigma": 11.0}}[case]
    r, _ = _crash_rig(design, **kw)
    assert r.core.state == ACTIVE and r.core.faults == 0  # an optional sensor: never a fault
    sent = _sources_sent(r)
    assert len(sent) >= 3 and set(sent) == {REF_CRASH_SENSOR}
    if case in ("bad_e2e", "sigma_out_of_range"):
        assert r.core.precrash_rejected == 14  # one per frame: ticks 0, 100, ..., 1300
    if case == "bad_e2e":
        assert r.core.rx_e2e_errors == 14


@pytest.mark.parametrize("age,used", [(R["precrash_max_age_ticks"], True),
                                      (R["precrash_max_age_ticks"] + 1, False)])
def test_precrash_age_limit_at_the_trigger(design, age, used):
    r = Rig(design)
    r.core.activate(0)
    r.send["PreCrash"] = True
    r.v_close, r.v_sigma, r.pc_status = 12.0, 0.4, PRECRASH_VALID
    r.step(201)  # frames at 0, 100, 200
    r.send["PreCrash"] = False
    r.step(200 + age - r.tick)
    assert r.core.precrash_mps[2] == 200 and r.core.trigger(200 + age)
    r.step(300)
    assert r.core.state == ACTIVE and r.core.trigger_tick == 200 + age
    assert set(_sources_sent(r)) == {REF_PRECRASH if used else REF_CRASH_SENSOR}


class PreCrashFuzzCodec(FrameCodec):
    """Real codec that replaces the decoded PreCrash values with the test's (NaN, inf, huge...)."""

    values = (0.0, 0.0, 0.0)

    def decode(self, frame_id, data, length, out):
        stt = super().decode(frame_id, data, length, out)
        if stt in (0, 2) and self.names[self.index_of(frame_id)] == "PreCrash":
            names = self.signal_names(self.index_of(frame_id))
            for name, v in zip(("v_close_mps", "v_close_sigma_mps", "PreCrash_Status"), self.values,
                               strict=True):
                out[names.index(name)] = v
        return stt


_wild = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                  st.sampled_from([1e308, -1e308, 100.0, 10.0]))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(v=_wild, sigma=_wild, status=st.one_of(_wild, st.sampled_from([0.0, 1.0])),
       corrupt=st.booleans(), junk=st.binary(min_size=0, max_size=64))
def test_step_never_raises_on_precrash_garbage(design, v, sigma, status, corrupt, junk):
    codec = PreCrashFuzzCodec()
    codec.values = (v, sigma, status)
    r = Rig(design, codec=codec)
    r.core.activate(0)
    r.send["PreCrash"] = True
    r.pc_status = PRECRASH_VALID
    if corrupt:
        r.corrupt.add("PreCrash")
    for k in range(260):
        if k == 150:
            r.rx.push(r.ids["PreCrash"], junk, len(junk))  # a frame of any bytes and length
        r.a_veh = -300.0 if k >= 100 else 0.0
        stt = r.step()
        assert isinstance(stt, int)
        assert 0.0 <= r.core.f_cmd_n <= 16000.0 and math.isfinite(r.core.reference.a_ref_mps2)
    assert r.core.state == ACTIVE and r.core.faults & ~smm.FAULT_OVERRUN == 0
    plausible = (not corrupt and status == PRECRASH_VALID and 0.0 <= v <= 100.0 and 0.0 <= sigma <= 10.0)
    assert r.core.reference.source in (REF_PRECRASH, REF_CRASH_SENSOR)
    if not plausible:
        assert r.core.reference.source == REF_CRASH_SENSOR


# ------------------------------------------------------------------------------- detection window


def window_sums(peak, dur_ticks, t0_tick, n_samples, period=10, n_win=10):
    """Closed-form window velocity change (m/s, <= 0) at each sample ``m`` (tick ``period m``) of a
    half-sine ``-peak sin(pi (t - t0) / T)`` sampled at the sample ticks: the sum of a run of sines
    is ``sin(L b / 2) sin(a + (L - 1) b / 2) / sin(b / 2)``."""
    tp = period * TS
    b = math.pi * period / dur_ticks
    j_lo = -(-t0_tick // period)  # first sample in the pulse
    j_hi = (t0_tick + dur_ticks) // period  # last sample in it
    out = []
    for m in range(n_samples):
        lo, hi = max(j_lo, m - n_win + 1), min(j_hi, m)
        n = hi - lo + 1
        if n <= 0:
            out.append(0.0)
            continue
        a = math.pi * (lo * period - t0_tick) / dur_ticks
        out.append(-peak * tp * math.sin(n * b / 2) * math.sin(a + (n - 1) * b / 2) / math.sin(b / 2))
    return out


def _half_sine(peak, dur_ticks, t0_tick):
    def a(k):
        x = (k - t0_tick) / dur_ticks
        return -peak * math.sin(math.pi * x) if 0.0 <= x <= 1.0 else 0.0
    return a


def _sm_fire_tick(design, accel_of_tick, n_ticks):
    """Tick at which the state machine goes ACTIVE, fed a sample every accel period (or None)."""
    sm = smm.StateMachine(design)
    sm.activate(0)
    p = design.sensors.accel_period_ticks
    for k in range(n_ticks):
        if k % p == 0:
            sm.accel_sample(accel_of_tick(k), k)
        sm.last_encoder_tick = sm.last_accel_tick = sm.last_actuator_tick = k
        if sm.update(k, 0) == ACTIVE:
            return sm.trigger_tick
    return None


# (dv of the pulse m/s, duration ticks, start tick): crashes, bumps, a pothole, parking
HALF_SINES = [(15.6, 800, 203), (8.3, 1100, 207), (2.0, 600, 100), (1.5, 50, 95), (0.6, 20, 101),
              (0.31, 50, 100), (1.2, 100, 104), (0.9, 300, 100)]


@pytest.mark.parametrize("dv,dur,t0", HALF_SINES)
@pytest.mark.parametrize("scale", [None, 0.98, 1.02])
def test_detection_fires_iff_the_window_velocity_change_reaches_the_threshold(design, dv, dur, t0, scale):
    thr, delay = DETECTION["crash_detect_dv_mps"], DETECTION["crash_detect_delay_ticks"]
    peak = dv * math.pi / (2.0 * dur * TS)
    n_s = (t0 + dur) // 10 + 20
    if scale is not None:  # put the pulse just below / above the threshold
        peak *= scale * thr / -min(window_sums(peak, dur, t0, n_s))
    sums = window_sums(peak, dur, t0, n_s)
    m_fire = next((m for m, s in enumerate(sums) if -s >= thr), None)
    if m_fire is not None:  # clear of the threshold by more than rounding, so the tick is the closed form's
        assert -sums[m_fire] - thr > 1e-9 and (m_fire == 0 or thr + sums[m_fire - 1] > 1e-9)
    got = _sm_fire_tick(design, _half_sine(peak, dur, t0), 10 * n_s + delay + 10)
    assert got == (None if m_fire is None else 10 * m_fire + delay)
    if scale is not None:
        assert (got is None) == (scale < 1.0)


def test_detection_through_the_core_at_the_closed_form_tick(design):
    dv, dur, t0 = 4.0, 400, 1003  # a 14 km/h, 40 ms pulse starting between two samples
    peak = dv * math.pi / (2.0 * dur * TS)
    sums = window_sums(peak, dur, t0, 200)
    thr = DETECTION["crash_detect_dv_mps"]
    m_fire = next(m for m, s in enumerate(sums) if -s >= thr)
    # the sensor frame quantizes a_veh to 0.05 m/s^2: at most 10 x 0.025 x 1 ms off the closed form
    assert -sums[m_fire] - thr > 2.5e-4 and thr + sums[m_fire - 1] > 2.5e-4
    r = Rig(design)
    r.core.activate(0)
    a = _half_sine(peak, dur, t0)
    while r.core.state != ACTIVE and r.tick < 3000:
        r.a_veh = a(r.tick)
        r.step()
    assert r.core.trigger_tick == 10 * m_fire + DETECTION["crash_detect_delay_ticks"] == r.tick - 1


@pytest.mark.parametrize("sampling", ["instantaneous", "averaging"])
def test_a_door_slam_spike_never_fires(design, sampling):
    """A 50 g, 0.5 ms half-sine (0.16 m/s): whatever its phase against the 1 ms samples, raw (worst
    case: one sample at the peak, 0.49 m/s) or averaged over the sample period (as the crash sensor's
    anti-alias filter keeps its velocity change, 0.16 m/s)."""
    g = 9.80665
    peak, dur = 50.0 * g, 5
    assert peak * 2.0 * dur * TS / math.pi == pytest.approx(0.156, abs=1e-3)
    sub = 100  # sub-tick phases
    def a_inst(t, t0):
        x = (t - t0) / dur
        return -peak * math.sin(math.pi * x) if 0.0 <= x <= 1.0 else 0.0

    def a_mean(k, t0):  # mean over the sample period ending at tick k, exact for the half-sine
        lo, hi = max(k - 10.0, t0), min(float(k), t0 + dur)
        if hi <= lo:
            return 0.0
        w = math.pi / dur
        return peak / w * (math.cos(w * (hi - t0)) - math.cos(w * (lo - t0))) / 10.0

    f = a_inst if sampling == "instantaneous" else a_mean
    for phase in range(0, 10 * sub, 7):
        t0 = 100.0 + phase / sub
        assert _sm_fire_tick(design, lambda k, t0=t0: f(k, t0), 400) is None, phase
    # the check could fail: the same 50 g for ten times as long (1.6 m/s) is a crash
    assert _sm_fire_tick(design, _half_sine(peak, 10 * dur, 103), 600) is not None


def test_window_sum_does_not_drift(design):
    sm = smm.StateMachine(design)
    sm.activate(0)
    n_win = DETECTION["crash_detect_window_ticks"] // design.sensors.accel_period_ticks
    tp = design.sensors.accel_period_ticks * TS
    rng = np.random.default_rng(7)
    # large values of both signs with a small mean: the sum is a small difference of big numbers
    samples = (rng.uniform(-900.0, 900.0, 10**6) + 0.37).tolist()
    last = []
    worst = 0.0
    for i, a in enumerate(samples):
        sm.accel_sample(a, 10 * i)
        if i % 9973 == 0 or i == len(samples) - 1:
            last = samples[max(0, i - n_win + 1): i + 1]
            fresh = math.fsum(last) * tp
            worst = max(worst, abs(sm.dv_window_mps - fresh))
    # a fresh sum of 10 terms of <= 900 errs by < 10 eps 9000; a running sum that never re-summed
    # would carry 10^6 roundings
    assert worst <= 10 * np.finfo(float).eps * 9000.0 * tp * n_win, worst
    assert len(last) == n_win


# ------------------------------------------------------------------------------- real-time contract


def test_core_step_does_not_allocate_through_detection_and_replans():
    """STANDBY -> detection -> ACTIVE with the on-line plan re-planning every 1 ms and PreCrash
    frames: the second of two identical crashes is measured (the first warms the pools)."""
    des = load_design(make_design(N_MASS, kind="online"))
    r = Rig(des)
    length, t_crash = 1500, 400
    frames = []
    for k in range(4 * length):
        r.tick = k  # each frame signed with its own tick (SecOC freshness), as the plant would
        kk = k % length
        a_veh = -300.0 if kk >= t_crash else 0.0
        x_belt = 0.01 + 1e-5 * max(0, kk - t_crash)
        if k % 2 == 0:
            r.frame("BeltEncoder", {"x_belt_m": x_belt})
        if k % 10 == 0:
            r.frame("CrashSensor", {"a_veh_mps2": a_veh})
        if k % 10 == 5:
            r.frame("ActuatorStatus", {"f_meas_n": 500.0, "ActuatorStatus_Mode": 2})
        if k % 100 == 0:
            r.frame("PreCrash", {"v_close_mps": 15.0, "v_close_sigma_mps": 0.5,
                                 "PreCrash_Status": PRECRASH_VALID})
        frames.append([r.rx.frame(i) for i in range(r.rx.count)])
        r.rx.clear()
    rx, tx, core = r.rx, r.tx, r.core

    def run(k0, measure):
        worst = 0
        for k in range(k0, k0 + length):
            for fid, data in frames[k]:
                rx.push(fid, data, len(data))
            cur = tracemalloc.get_traced_memory()[0] if measure else 0
            if measure:
                tracemalloc.reset_peak()
            core.step(k, rx, tx)
            if measure:
                worst = max(worst, tracemalloc.get_traced_memory()[1] - cur)
        return worst

    core.activate(0)
    run(0, False)
    assert core.state == ACTIVE
    crashes = iter(range(1, 4))  # the frames hold four crashes: the warm-up and three attempts

    def measure():
        i = next(crashes)
        core.deactivate()
        core.activate(i * length)
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        peak = run(i * length, True)
        after = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        return peak, (after - before, i)

    bound, worst, (growth, i) = least_step_peak(measure)
    assert core.state == ACTIVE and core.faults_active == 0 and core.trigger_tick > i * length + t_crash
    assert core.reference.source == REF_CRASH_SENSOR  # 15 m/s + margin lost by the end: re-planned on
    assert core.reference.a_ref_mps2 < 0.0 and not core.reference.done
    assert growth < 1024, growth
    assert worst < bound, worst  # as tests/test_rt_core.py

