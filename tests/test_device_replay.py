"""sim.analysis.device_replay: a force history commanded through the device the closed loop runs (the
bound's fairness check, ``device_*`` in a bound's summary)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from activebelt.__main__ import main
from rt.enums import TICK_S
from rt.errors import InputError
from sim.analysis.device_replay import replay_on_device
from sim.crash.pulses import parse_pulse
from sim.crash.simulate import webbing_speed_mps
from sim.devices.actuator_kinds import default_spec
from sim.injury.metrics import trace_injury_summary

SPEC = "halfsine:dv_kph=40,duration_ms=80"
T_START_S = 0.01
#: a command far above what the occupant's load needs: the motor reels the webbing in at once
F_CMD_N = 8000.0
EPS = np.finfo(float).eps


def _replay(plant, kind):
    return replay_on_device(parse_pulse(SPEC), plant, default_spec(kind), [0.0, 1.0], [F_CMD_N, F_CMD_N],
                            T_START_S)


@pytest.fixture(scope="module")
def electric(plant):
    return _replay(plant, "electric")


def test_the_motor_reels_in_within_its_power_where_the_ideal_source_does_not(plant, electric):
    """Outside the pretensioner's stroke (the retractor locked, not the motor), every tick end with the
    webbing going in has force x speed <= p_max: the motor takes ``min(demand, p_max / |v|)`` at each
    part's end state, so the product is p_max at most up to two roundings (4 eps relative here). The
    same command on the ideal source reels in at over ten times that power, so the check bites."""
    spec = default_spec("electric")
    t, f, v = electric.time_s, electric.f_belt_n, webbing_speed_mps(electric.states)
    fired = electric.meta["pyro_fired_s"]
    assert fired == pytest.approx(T_START_S, abs=1e-12)  # fired at the start tick, as on detection
    motor = (t > fired + spec.pyro_time_s + TICK_S / 2) & (v < 0.0)  # the stroke's last row left out
    assert motor.sum() > 100
    assert np.max(-(f * v)[motor]) <= spec.p_max_w * (1.0 + 4.0 * EPS)
    assert np.all(f[motor] <= [spec.force_max_n(x) * (1.0 + 4.0 * EPS) for x in v[motor]])
    ideal = _replay(plant, "ideal")
    v_i = webbing_speed_mps(ideal.states)
    assert ideal.meta["pyro_fired_s"] is None  # the paper's source has no pretensioner
    assert np.max(-(ideal.f_belt_n * v_i)[v_i < 0.0]) > 10.0 * spec.p_max_w


def test_before_the_start_the_device_holds_the_standby_force(plant, electric):
    """Before the start tick the command is the standby force the device already holds: the lag's
    fixed point, exact up to one rounding per tick (1 ulp of 50 N is 7e-15 N); 1e-9 N is far above
    that and far below any force the command would bring."""
    f0 = float(plant.equilibrium().f_belt_n)
    before = electric.time_s <= T_START_S
    assert np.max(np.abs(electric.f_belt_n[before] - f0)) <= 1e-9
    assert np.max(electric.f_belt_n) > 10.0 * f0  # and from it on, the command acts


def test_on_an_instantaneous_source_the_replay_is_the_open_loop_run_bit_for_bit(plant):
    """The replay's timing is the open-loop run's: over [t_k, t_k+1) the device aims at the history's
    force at t_k, from the start tick on. On an ideal source with no lag (alpha = exp(-2 pi 1e9 Hz x
    100 us) is 0.0 in floating point) and no rate limit, its force, states and chest acceleration are
    ``simulate(OpenLoop)``'s exactly (the same plant steps with the same inputs); a tick early or late
    would differ by the force's change over a tick (up to 14.75 N on this history's ramps)."""
    from sim.crash.restraint import OpenLoop
    from sim.crash.simulate import simulate
    from sim.devices.actuator_kinds import ActuatorSpec

    pulse = parse_pulse(SPEC)
    f0 = float(plant.equilibrium().f_belt_n)
    t = np.array([0.0, T_START_S, 0.03, 0.05, 0.08, 0.12])
    f = np.array([f0, f0, 3000.0, 1500.0, 2500.0, 500.0])  # the standby force until the start
    instant = ActuatorSpec(kind="ideal", f_min_n=0.0, f_max_n=16000.0, bandwidth_hz=1e9,
                           f_rate_max_n_per_s=1e15)
    tr = replay_on_device(pulse, plant, instant, t, f, T_START_S)
    ref = simulate(pulse, OpenLoop(path="test", time_s=t, f_belt_n=f), plant=plant)
    assert np.array_equal(tr.f_belt_n, ref.f_belt_n)
    assert np.array_equal(tr.states, ref.states) and np.array_equal(tr.a_chest_mps2, ref.a_chest_mps2)
    assert np.max(np.abs(np.diff(ref.f_belt_n))) > 10.0  # a one-tick shift would show (14.75 N here)


@pytest.mark.parametrize("t_cmd, f_cmd, t_start, match", [
    ([0.0, 0.0], [1.0, 1.0], T_START_S, "time increasing"),
    ([0.0, 1.0], [1.0, np.nan], T_START_S, "time increasing"),
    ([0.0, 1.0], [1.0, 1.0], 5.0, "outside the pulse"),
    ([0.0, 1.0], [1.0, 1.0], float("nan"), "outside the pulse"),
])
def test_bad_input_is_an_input_error(plant, t_cmd, f_cmd, t_start, match):
    with pytest.raises(InputError, match=match):
        replay_on_device(parse_pulse(SPEC), plant, default_spec("electric"), t_cmd, f_cmd, t_start)


def test_a_bound_reports_its_force_replayed_on_the_device(tmp_path, capsys, plant):
    """``activebelt bound`` gives the figures of its force commanded through the device; replaying
    its force file gives them again (rel 1e-9: the file's 9 significant digits, as
    tests/test_force_bound.py's replay of a bound)."""
    out = tmp_path / "b"
    assert main(["bound", "--pulse", SPEC, "--objective", "cti", "--actuator", "electric", "--warm",
                 "passive", "--start", "firmware", "--knot-s", "0.02", "--max-evals", "8",
                 "--out", str(out)]) == 0
    assert "device_cti" in capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    t, f = np.loadtxt(out / "force.csv", delimiter=",", skiprows=1).T
    tr = replay_on_device(parse_pulse(SPEC), plant, default_spec("electric"), t, f, s["t_start_s"])
    again = trace_injury_summary(tr, intercepts=plant.occupant.intercepts)
    for key in ("cti", "chest_a3ms_g", "chest_deflection_max_mm", "chest_excursion_max_m"):
        assert s[f"device_{key}"] == pytest.approx(again[key], rel=1e-9), key


def test_a_bound_searched_through_the_device_is_the_devices_own(tmp_path, capsys):
    """``bound --search device``: every crash run of the search commands the force through the device,
    so the bound's own run is a device run: its reel-in power stays within p_max outside the
    pretensioner's stroke (trace.csv's 9 significant digits: 1e-8 relative covers their rounding),
    and its device figures are its own (the same run)."""
    import csv

    out = tmp_path / "b"
    assert main(["bound", "--pulse", SPEC, "--objective", "cti", "--actuator", "electric", "--warm",
                 "passive", "--start", "firmware", "--search", "device", "--knot-s", "0.02",
                 "--max-evals", "8", "--out", str(out)]) == 0
    capsys.readouterr()
    s = json.loads((out / "summary.json").read_text())
    assert s["search"] == "device"
    for key in ("cti", "chest_a3ms_g", "chest_deflection_max_mm", "chest_excursion_max_m"):
        assert s[f"device_{key}"] == s[key], key
    # force.csv is the force the device held (what open-loop takes), command.csv what it was asked
    held = np.loadtxt(out / "force.csv", delimiter=",", skiprows=1)
    cmd = np.loadtxt(out / "command.csv", delimiter=",", skiprows=1)
    assert held.shape[0] == len(parse_pulse(SPEC).t_s) - 1 and cmd.shape[0] < held.shape[0]
    spec = default_spec("electric")
    with open(out / "trace.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["time_s"]) for r in rows])
    p = np.array([float(r["actuator_power_w"]) for r in rows])
    f = np.array([float(r["f_belt_n"]) for r in rows])
    motor = t > s["t_start_s"] + spec.pyro_time_s + TICK_S / 2  # the 9-digit times: half a tick clear
    reel_in = motor & (p > 0.0)  # the power the device puts in: > 0 while it reels in
    assert reel_in.any() and np.max(f[motor]) > 0.0
    assert np.max(p[reel_in]) <= spec.p_max_w * (1.0 + 1e-8)
