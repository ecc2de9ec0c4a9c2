"""The plant side with each actuator kind: the device gives only the force its envelope allows, shown
from the run's trace; the firmware fires the pretensioner on crash detection (kinds that have one)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from rt.config import load_design
from rt.enums import MODE_SAFE, STANDBY, TICK_S
from sim.actuator import EnvelopeActuator
from sim.actuator_kinds import parse_actuator
from sim.design.design_file import make_design
from sim.firmware_side import FirmwareSide
from sim.frame_loop import build_trace, run_frame_loop
from sim.model.plant import DesignModel, Stepper
from sim.plant_side import PlantSide
from sim.pulses import parse_pulse
from sim.simulate import webbing_speed_mps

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
