"""The plant side with each actuator kind: the device gives only the force its envelope allows, shown
from the run's trace; the firmware fires the pretensioner on crash detection (kinds that have one)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from rt.config import load_design
from rt.enums import MODE_SAFE, STANDBY, TICK_S
from sim.crash.pulses import parse_pulse
from sim.crash.simulate import webbing_speed_mps
from sim.design.design_file import make_design
from sim.devices.actuator import EnvelopeActuator
from sim.devices.actuator_kinds import parse_actuator
from sim.loop.firmware_side import FirmwareSide
from sim.loop.frame_loop import build_trace, run_frame_loop
from sim.loop.plant_side import PlantSide
from sim.model.plant import DesignModel, Stepper

PLANT = DesignModel()
F_REWIND_N = float(PLANT.equilibrium().f_belt_n)


@functools.cache
def _run(kind: str):
    """One controlled ncap56 crash with the kind's own design: (spec, side, trace), made once."""
    pulse = parse_pulse("ncap56")
    spec = parse_actuator(kind)
    des = load_design(make_design(pulse, plant=PLANT, actuator=spec))
    side = PlantSide(pulse, des, plant=PLANT)
    fw = FirmwareSide(des, record_ticks=side.n_ticks)
    run_frame_loop(side, fw)
    assert side.failed_at is None
    return spec, side, build_trace(side.truth(), fw.records(), PLANT, {})


@pytest.fixture(params=["ideal", "semi-active", "electric"])
def run(request):
    """The run of each kind (for the checks every kind must pass)."""
    return _run(request.param)


def _outside_pyro(spec, side, n):
    """Rows k whose force (held just before t_k, over tick k-1) is not the pretensioner's nor SAFE's."""
    ok = np.ones(n, dtype=bool)
    ok[0] = False
    t_prev = (np.arange(n) - 1) * TICK_S
    fired = side.actuator.fired_at_s
    if fired is not None:
        ok &= ~((t_prev >= fired - 1e-12) & (t_prev < fired + spec.pyro_time_s - 1e-12))
    ok[1:] &= side.mode_applied[:-1] != MODE_SAFE
    return ok


def test_force_range_from_the_trace(run):
    spec, _side, tr = run
    f = tr.f_belt_n
    assert np.all(np.isfinite(f))
    assert f.min() >= 0.0
    assert f.max() <= spec.f_max_n * (1 + 1e-9)
    assert tr.f_belt_n.max() > 0.3 * spec.f_max_n  # the run used the device: a check that can fail


def test_pretensioner_fired_on_detection(run):
    spec, side, tr = run
    state = tr.extra["state"]
    k_trig = int(np.argmax(state == 2))  # ACTIVE
    fired = side.actuator.fired_at_s
    if spec.has_pyro:
        assert fired is not None
        # sent with the next ActuatorCmd (even ticks), applied one tick later
        assert k_trig * TICK_S < fired <= (k_trig + 3) * TICK_S + 1e-12
    else:
        assert fired is None


def test_semi_active_envelope_from_the_trace():
    spec, side, tr = _run("semi-active")
    x, v, f = tr.x_belt_m, webbing_speed_mps(tr.states), tr.f_belt_n
    # webbing in only by the pretensioner's stroke and the rewind spring taking up slack
    assert -x.min() <= spec.pyro_stroke_m + 1e-6
    assert -x.min() > 0.5 * spec.pyro_stroke_m  # the pretensioner did pull
    ok = _outside_pyro(spec, side, len(f))
    going_in = ok & (v < -1e-3)
    assert going_in.sum() > 10
    # a brake cannot pull: going in, the belt has only the rewind spring's force, or the held
    # spool's lock compliance springs back (the force falls: the brake gives nothing new)
    k = np.flatnonzero(going_in & (f > F_REWIND_N * (1 + 1e-9)))
    c_lock = PLANT.rp[1]
    assert np.all(f[k] <= f[k - 1] + c_lock * np.abs(v[k] - v[k - 1]) + 1e-6)


def test_electric_envelope_from_the_trace():
    spec, side, tr = _run("electric")
    v, f, p = webbing_speed_mps(tr.states), tr.f_belt_n, tr.extra["actuator_power_w"]
    ok = _outside_pyro(spec, side, len(f))
    assert np.all(p[ok] <= spec.p_max_w * (1 + 1e-9))
    fast_in = ok & (-v >= spec.v_max_mps)
    assert np.all(f[fast_in] == 0.0)  # no pull at or above v_max
    reel = ok & (v < 0) & (-v < spec.v_max_mps)
    assert np.all(f[reel] <= np.minimum(spec.f_max_n, spec.p_max_w / -v[reel]) * (1 + 1e-9))
    assert p[ok].max() > 0.5 * spec.p_max_w  # the motor did reel in against its limit


def test_ideal_is_unlimited():
    _spec, _side, tr = _run("ideal")
    # the paper's force source reels in far beyond any pretensioner, at power no car supplies
    assert tr.extra["actuator_power_w"].max() > 10 * parse_actuator("electric").p_max_w


def test_pyro_latched_once():
    spec = parse_actuator("semi-active")
    act = EnvelopeActuator(spec, f0_n=spec.f_min_n, f_start_n=F_REWIND_N)
    st = Stepper(PLANT)
    for k in range(3):
        act.command(STANDBY, spec.f_min_n, pyro=(k == 1))
        act.tick(st, k * TICK_S, 0.0, 0.0)
    assert act.fired_at_s == pytest.approx(1 * TICK_S)
    for k in range(3, 6):  # set again later, and cleared: the charge fired once
        act.command(STANDBY, spec.f_min_n, pyro=(k == 4))
        act.tick(st, k * TICK_S, 0.0, 0.0)
    assert act.fired_at_s == pytest.approx(1 * TICK_S)
    assert act.pyro_active(5 * TICK_S) and not act.pyro_active(1 * TICK_S + spec.pyro_time_s)


def test_electric_constant_pull_power_limited():
    """A motor asked for its full force on a slack belt (no crash) reels in at most P_max: every
    quarter-tick end inside the envelope, so every tick end is too."""
    spec = parse_actuator("electric:p_max_kw=1")
    act = EnvelopeActuator(spec, f0_n=F_REWIND_N, f_start_n=F_REWIND_N)
    st = Stepper(PLANT)
    iv = 14 + 13
    seen = []
    for k in range(400):
        act.command(STANDBY, spec.f_max_n)
        f = act.tick(st, k * TICK_S, 0.0, 0.0)
        v = float(st.x[iv])
        seen.append(f * -v)
        assert math.isfinite(f) and f <= spec.force_max_n(v) * (1 + 1e-12)
    assert max(seen) <= spec.p_max_w * (1 + 1e-9)
    assert max(seen) > 0.5 * spec.p_max_w


# ---------------------------------------------------------------------------- the pre-crash sensor
def _precrash_pulse(onset_ticks: int = 120, n: int = 600):
    """Quiet for ``onset_ticks``, then a 60 ms, 300 m/s^2 half-sine: contact well after tick 0."""
    from sim.crash.pulses import Pulse

    a = np.zeros(n)
    k = np.arange(n - onset_ticks)
    a[onset_ticks:] = -300.0 * np.sin(np.pi * (k + 0.5) / 600)
    return Pulse("precrash-test", np.arange(n) * TICK_S, a, "test pulse: quiet, then a half-sine")


def _plant_frames(design, plant, pulse, precrash, seed=1):
    """Every frame a PlantSide sends over the pulse without a controller: {tick: [(id, bytes)]}."""
    side = PlantSide(pulse, design, plant=plant, seed=seed, precrash=precrash)
    return {k: side.step(k, ()) for k in range(side.n_ticks)}


def _precrash_decoded(frames):
    import cantools

    from sim.codegen.frames import DBC_PATH

    m = cantools.database.load_file(str(DBC_PATH)).get_message_by_name("PreCrash")
    return {k: m.decode(d, decode_choices=False) for k, fr in frames.items() for fid, d in fr
            if fid == m.frame_id}


def test_precrash_schedule_status_and_scale(design, plant):
    from rt.enums import PRECRASH_NO_TARGET, PRECRASH_VALID
    from sim.devices.precrash import CYCLE_TICKS, PreCrashSpec, contact_tick, true_closing_speed_mps

    pulse = _precrash_pulse()
    spec = PreCrashSpec(scale=1.3, sigma_mps=0.0, lost_after_contact_ms=5.0)
    got = _precrash_decoded(_plant_frames(design, plant, pulse, spec))
    assert sorted(got) == list(range(0, pulse.t_s.size, CYCLE_TICKS))  # every 10 ms, from tick 0
    lost = contact_tick(pulse) + round(5.0e-3 / TICK_S)
    v_expect = round(1.3 * true_closing_speed_mps(pulse) / 0.01) * 0.01  # the frame's LSB
    before = [k for k in got if k < lost]
    assert before and len(before) < len(got)  # both phases are in the run
    for k, s in got.items():
        if k < lost:
            assert s["PreCrash_Status"] == PRECRASH_VALID, k
            assert s["v_close_mps"] == pytest.approx(v_expect, abs=1e-9)
            assert s["v_close_sigma_mps"] == 0.0
        else:
            assert s["PreCrash_Status"] == PRECRASH_NO_TARGET, k
            assert s["v_close_mps"] == s["v_close_sigma_mps"] == 0


def test_precrash_noise_seeded_and_stated(design, plant):
    from sim.devices.precrash import PreCrashSpec, true_closing_speed_mps

    pulse = _precrash_pulse(onset_ticks=450)  # five VALID frames
    spec = PreCrashSpec(sigma_mps=0.5)

    def valid(seed):
        return [s for s in _precrash_decoded(_plant_frames(design, plant, pulse, spec, seed)).values()
                if s["PreCrash_Status"] == 1]

    a, b, c = valid(4), valid(4), valid(5)
    assert len(a) == 5 and a == b and a != c
    v_true = true_closing_speed_mps(pulse)
    assert all(s["v_close_sigma_mps"] == 0.5 for s in a)
    assert len({s["v_close_mps"] for s in a}) > 1  # noisy, not a constant
    assert all(abs(s["v_close_mps"] - v_true) < 5 * 0.5 for s in a)


def test_precrash_off_sends_none_and_changes_nothing_else(design, plant):
    from sim.devices.precrash import DEFAULT, OFF

    pulse = _precrash_pulse()
    on, off = _plant_frames(design, plant, pulse, DEFAULT), _plant_frames(design, plant, pulse, OFF)
    pre_id = _frame_id("PreCrash")
    assert not any(fid == pre_id for fr in off.values() for fid, _ in fr)
    assert sum(fid == pre_id for fr in on.values() for fid, _ in fr) == len(range(0, pulse.t_s.size, 100))
    # the radar's noise has its own stream: the other frames are the same bytes with or without it
    assert {k: [f for f in fr if f[0] != pre_id] for k, fr in on.items()} == off
    # and a side made without the argument has the default sensor
    side = PlantSide(pulse, design, plant=plant)
    assert side.precrash.spec == DEFAULT


def _frame_id(name: str) -> int:
    from rt._generated.frames import FRAMES

    return next(f["frame_id"] for f in FRAMES if f["name"] == name)
