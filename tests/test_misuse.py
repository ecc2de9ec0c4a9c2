"""Misuse: events a restraint ECU must not fire on (``sim.crash.pulses.MISUSE_PULSES``), with the one design.

Per case, the closed loop (plant side, frames, firmware core) with the firmware's one design
(``make_design(None)``): the core never leaves STANDBY, the command stays at the standby force on
every tick, and the pyrotechnic pretensioner is never fired. Then the fire / no-fire boundary of the
detection rule in km/h of a barrier-like pulse: a haversine of ``BOUNDARY_DURATION_MS`` (a bumper
and crash box act as a spring, so the contact time of a low-speed barrier impact hardly depends on
the speed; 120 ms as for the parking cases of ``MISUSE_PULSES``), bisected on
``sim.design.detection.detection_tick`` (the core's rule on the crash sensor's noise-free
samples) and checked on the core at both sides. Domain practice: low-speed impacts below about
12-16 km/h must not fire, barrier tests from about 25 km/h must; the boundary must lie in 12-20 km/h.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rt.config import load_design
from rt.enums import ACTIVE, STANDBY
from sim.crash.pulses import MISUSE_PULSES, parse_pulse
from sim.design.detection import BOUNDARY_DURATION_MS, fire_boundary_kph
from sim.design.settings import DesignSettings
from sim.loop.frame_loop import FirmwareSide, build_trace, run_frame_loop
from sim.loop.plant_side import PlantSide

#: the band the boundary must lie in (km/h)
BOUNDARY_BAND_KPH = (12.0, 20.0)


def _barrier(v_kph: float):
    return parse_pulse(f"haversine:dv_kph={v_kph:.4f},duration_ms={BOUNDARY_DURATION_MS:g}")


def _run(pulse, design, plant, seed=1):
    """The closed loop of ``sim.loop.closed_loop.run_closed_loop``, keeping the plant side's truth (it
    records when the pretensioner fired, which the Trace does not carry)."""
    des = load_design(design)
    side = PlantSide(pulse, des, plant=plant, seed=seed)
    fw = FirmwareSide(des, record_ticks=side.n_ticks)
    run_frame_loop(side, fw)
    assert side.failed_at is None
    truth = side.truth()
    return build_trace(truth, fw.records(), plant, {}), truth


@pytest.mark.parametrize("name", list(MISUSE_PULSES))
def test_misuse_case_stays_in_standby(one_design, plant, name):
    pulse = parse_pulse(MISUSE_PULSES[name])
    tr, truth = _run(pulse, one_design, plant)
    state = tr.extra["state"]
    f_cmd = tr.extra["f_cmd_n"]
    f_standby = one_design["controller"]["f_pretension_n"]
    k0 = int(np.argmax(state == STANDBY))  # INIT on the first ticks, until the first frames are in
    peak_g = float(np.max(np.abs(pulse.a_mps2))) / 9.80665
    print(f"\n{name}: peak {peak_g:.1f} g, states {sorted(set(state.astype(int).tolist()))}, "
          f"f_cmd {np.min(f_cmd[k0:]):.1f}..{np.max(f_cmd[k0:]):.1f} N (standby {f_standby:.1f} N)")
    assert state[k0] == STANDBY and k0 < 20
    assert np.all(state[k0:] == STANDBY)
    assert not np.any(state == ACTIVE)
    assert np.all(f_cmd[k0:] == f_standby)
    assert math.isnan(float(truth["pyro_fired_s"][0]))


def test_misuse_set_covers_the_issue_cases():
    """The set holds each kind of misuse the issue names (the pulses are checked in test_pulses.py)."""
    kinds = {n.split("_")[0] for n in MISUSE_PULSES}
    assert kinds == {"bump", "hammer", "parking", "roughroad"}


def test_fire_boundary_in_band(plant, one_design):
    st = DesignSettings()
    sf = one_design["safety"]
    # the rule bisected here is the one the design file carries
    assert (sf["crash_detect_dv_mps"], sf["crash_detect_window_ticks"], sf["crash_detect_delay_ticks"]) == \
        (st.crash_detect_dv_mps, st.crash_detect_window_ticks, st.crash_detect_delay_ticks)
    lo, hi = fire_boundary_kph(st)
    print(f"\nfire / no-fire boundary: {lo:.2f}..{hi:.2f} km/h (haversine, {BOUNDARY_DURATION_MS:g} ms)")
    assert BOUNDARY_BAND_KPH[0] <= lo < hi <= BOUNDARY_BAND_KPH[1]
    # the core agrees with the rule, with noise on the sensor, one km/h either side
    for v_kph, should_fire in ((lo - 1.0, False), (hi + 1.0, True)):
        tr, truth = _run(_barrier(v_kph), one_design, plant)
        assert bool(np.any(tr.extra["state"] == ACTIVE)) == should_fire, v_kph
        assert math.isnan(float(truth["pyro_fired_s"][0])) != should_fire, v_kph


#: a PreCrash estimate this many times the true closing speed: a radar that reports a fast-closing
#: object while the car only hits a pothole or a parking bump (a near miss, or a wrong estimate)
NEAR_MISS_SCALE = 100.0


@pytest.mark.parametrize("name", [n for n in MISUSE_PULSES if not n.startswith("roughroad")])
def test_misuse_with_a_fast_closing_target_stays_in_standby(one_design, plant, name):
    """Detection armed by PreCrash (``rt.state_machine``): with a valid closing speed above the arming
    speed the quicker rule (0.5 m/s in 10 ms) is live, and a misuse event must still not reach it.
    Rough road has no contact, so its radar reports no target: nothing to arm it with."""
    from sim.devices.precrash import parse_precrash

    des = load_design(one_design)
    assert des.safety.precrash_arm_mps > 0  # the one design arms its detection
    pulse = parse_pulse(MISUSE_PULSES[name])
    radar = parse_precrash(f"on:scale={NEAR_MISS_SCALE:g}")
    side = PlantSide(pulse, des, plant=plant, seed=1, precrash=radar)
    fw = FirmwareSide(des, record_ticks=side.n_ticks)
    run_frame_loop(side, fw)
    v_pc, _, _ = fw.core.precrash_mps
    assert v_pc >= des.safety.precrash_arm_mps  # armed indeed: the case tests the armed rule
    state = fw.records()["state"]
    assert not np.any(state == ACTIVE)
    assert math.isnan(float(side.truth()["pyro_fired_s"][0]))


@pytest.mark.parametrize("spec", ["ncap56", "odb64", "halfsine:dv_kph=30,duration_ms=100"])
def test_a_valid_precrash_detects_the_crash_sooner_and_the_rule_says_when(one_design, plant, spec):
    """The armed rule fires 5-12 ms sooner than the 1.5 m/s rule on these crashes (measured: 15.3 ->
    10.3 ms on ncap56), and ``sim.design.detection.detection_tick(armed=True)`` is the tick the core
    goes ACTIVE at (the noise-free samples and the core's agree to the tick here)."""
    from sim.design.detection import detection_tick
    from sim.devices.precrash import parse_precrash

    des = load_design(one_design)
    pulse = parse_pulse(spec)
    k = {}
    for pc in ("on", "off"):
        side = PlantSide(pulse, des, plant=plant, seed=1, precrash=parse_precrash(pc))
        fw = FirmwareSide(des, record_ticks=side.n_ticks)
        run_frame_loop(side, fw)
        state = fw.records()["state"]
        assert np.any(state == ACTIVE)
        k[pc] = int(np.argmax(state == ACTIVE))
    assert k["off"] - k["on"] >= 30  # at least 3 ms sooner
    assert k["on"] == detection_tick(pulse, DesignSettings(), armed=True)
    assert k["off"] == detection_tick(pulse, DesignSettings())
