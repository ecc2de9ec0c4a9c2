"""Tests for sim.crash.pulses: built-in, parametric, CSV and ISO-MME crash pulses."""

import math
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import cumulative_trapezoid

import sim.crash.pulses as pulses
from rt.errors import InputError
from sim.crash.pulse_builtin import BUILTIN_PULSES
from sim.crash.pulse_shapes import CRASH_SHAPES, MISUSE_SHAPES, PARAMETRIC_SHAPES
from sim.crash.pulses import (
    DT_S,
    EVALUATION_PULSES,
    MISUSE_PULSES,
    Pulse,
    parse_pulse,
)

# standard gravity (3rd CGPM 1901, ISO 80000-3), written out here rather than taken from sim.injury.metrics:
# the g-unit import and the g figures in the descriptions are checked against an independent value
G0 = 9.80665
KPH = 1 / 3.6
DATA = Path(__file__).parent / "data" / "pulses"


def integral(p: Pulse) -> float:
    return float(np.trapezoid(p.a_mps2, p.t_s))


# ------------------------------------------------------------------------------------ parametric

# spec, dv (km/h), end of the pulse (s), closed-form peak magnitude (m/s^2), peak tolerance (relative).
# Samples are cell averages on the 100 us grid: a smooth crest between grid points reads low by at
# most about (pi dt/T)^2/2, a triangle's apex by dt/(2 T_side); flat levels are exact.
SMOOTH_90 = (math.pi * 1e-4 / 0.090) ** 2 / 2
PARAMETRIC = [
    ("halfsine:dv_kph=56,duration_ms=90", 56, 0.090, math.pi * 56 * KPH / (2 * 0.090), SMOOTH_90),
    ("haversine:dv_kph=64,duration_ms=110,delay_ms=2.55", 64, 0.1125, 2 * 64 * KPH / 0.110, 2 * SMOOTH_90),
    ("triangle:dv_kph=50,duration_ms=80", 50, 0.080, 2 * 50 * KPH / 0.080, 1e-4 / 0.080),
    ("triangle:dv_kph=50,duration_ms=80,peak_ms=20.03", 50, 0.080, 2 * 50 * KPH / 0.080, 1e-4 / 0.020),
    ("trapezoid:dv_kph=48,duration_ms=100", 48, 0.100, 48 * KPH / (0.100 - 0.025), 1e-9),
    ("trapezoid:dv_kph=48,duration_ms=77.77,rise_ms=10.05", 48, 0.07777,
     48 * KPH / (0.07777 - 0.01005), 1e-9),
    ("bislope:dv_kph=60,duration_ms=100,t1_ms=33.33,ratio=3", 60, 0.100,
     3 * 60 * KPH / (0.03333 + 3 * (0.100 - 0.03333)), 1e-9),
    ("bislope:dv_kph=60,duration_ms=100,ratio=0.5", 60, 0.100, 60 * KPH / (0.05 + 0.5 * 0.05), 1e-9),
    ("bislope:dv_kph=60,duration_ms=100", 60, 0.100, 2 * 60 * KPH / (0.05 + 2 * 0.05), 1e-9),
    ("square:dv_kph=30,duration_ms=77.77,delay_ms=1.234", 30, 0.079004, 30 * KPH / 0.07777, 1e-9),
    (" HalfSine : dv_kph = 20 , duration_ms = 5 ", 20, 0.005, math.pi * 20 * KPH / (2 * 0.005), 2e-3),
]


@pytest.mark.parametrize("spec,dv_kph,end_s,peak,tol", PARAMETRIC)
def test_parametric_integral_peak_te(spec, dv_kph, end_s, peak, tol):
    p = parse_pulse(spec)
    dv = dv_kph * KPH
    assert p.t_s[0] == 0.0 and p.t_s[1] == DT_S and p.t_s[-1] >= max(0.2, end_s)
    assert integral(p) == pytest.approx(-dv, rel=1e-6)
    assert p.delta_v_mps == pytest.approx(-dv, rel=1e-6)
    assert -p.peak_mps2 == pytest.approx(peak, rel=tol)
    assert -p.peak_mps2 <= peak * (1 + 1e-12)  # an average never exceeds the crest
    # te: the grid point after the last non-zero sample (whose cell holds the end): < end + 1.5 dt
    assert end_s - DT_S <= p.te_s <= end_s + 1.5 * DT_S
    assert np.all(p.a_mps2 <= 0)
    assert np.all(p.a_mps2[p.t_s > end_s + DT_S] == 0)
    assert f"{dv_kph:.1f} km/h" in p.description and "parametric" in p.description


def test_parametric_delay_keeps_zero_before_start():
    p = parse_pulse("haversine:dv_kph=64,duration_ms=110,delay_ms=20")
    assert np.all(p.a_mps2[p.t_s < 0.020 - DT_S / 2] == 0)
    assert p.a_mps2[p.t_s > 0.021][0] < 0


def test_parametric_other_grid_and_end():
    p = parse_pulse("square:dv_kph=40,duration_ms=60", dt_s=5e-5, t_end_s=0.3)
    assert p.dt_s == 5e-5 and p.t_s[-1] == pytest.approx(0.3)
    assert integral(p) == pytest.approx(-40 * KPH, rel=1e-9)


BAD_SPECS = [
    ("halfsine:dv_kph=abc,duration_ms=90",
     "pulse spec 'halfsine:dv_kph=abc,duration_ms=90': dv_kph is not a number"),
    ("halfsine:duration_ms=90", "missing required key dv_kph"),
    ("haversine:dv_kph=56", "missing required key duration_ms"),
    ("halfsine:dv_kph=56,duration_ms=90,foo=1", "unknown key 'foo'"),
    ("halfsine:dv_kph=56,duration_ms=90,ratio=2", "unknown key 'ratio'"),
    ("halfsine:dv_kph=-5,duration_ms=90", "dv_kph is negative"),
    ("halfsine:dv_kph=0,duration_ms=90", "dv_kph must be positive"),
    ("halfsine:dv_kph=nan,duration_ms=90", "dv_kph is not finite"),
    ("halfsine:dv_kph=56,duration_ms=inf", "duration_ms is not finite"),
    ("halfsine:dv_kph=56,duration_ms=1001", "outside 5..1000"),
    ("halfsine:dv_kph=56,duration_ms=4.9", "outside 5..1000"),
    ("halfsine:dv_kph=56,duration_ms=90,delay_ms=1500", "delay_ms"),
    ("halfsine:dv_kph=56,duration_ms=90,delay_ms=-1", "delay_ms is negative"),
    ("halfsine:dv_kph=56,dv_kph=50,duration_ms=90", "dv_kph given twice"),
    ("halfsine:", "is not key=value"),
    ("halfsine:dv_kph=56,,duration_ms=90", "is not key=value"),
    ("halfsine:dv_kph 56,duration_ms=90", "is not key=value"),
    ("trapezoid:dv_kph=56,duration_ms=90,rise_ms=50", "rise_ms"),
    ("triangle:dv_kph=56,duration_ms=90,peak_ms=90", "peak_ms"),
    ("bislope:dv_kph=56,duration_ms=90,ratio=0", "ratio"),
    ("bislope:dv_kph=56,duration_ms=90,t1_ms=95", "t1_ms"),
    ("square:dv_kph=100,duration_ms=5", "exceeds 200 g"),
    ("blob:dv_kph=56,duration_ms=90", "unknown pulse 'blob:dv_kph=56,duration_ms=90'"),
    ("xyz", "unknown pulse 'xyz': expected one of ncap56, odb64"),
    ("NCAP56", "unknown pulse"),
    ("", "empty"),
    ("   ", "empty"),
    ("no/such/dir/pulse.csv", "no such file"),
    ("missing.csv", "no such file"),
]


@pytest.mark.parametrize("spec,message", BAD_SPECS)
def test_bad_specs(spec, message):
    with pytest.raises(InputError, match=re.escape(message)) as err:
        parse_pulse(spec)
    assert "\n" not in str(err.value)


def test_bad_grid_arguments():
    with pytest.raises(InputError, match="dt_s"):
        parse_pulse("ncap56", dt_s=0.0)
    with pytest.raises(InputError, match="dt_s"):
        parse_pulse("ncap56", dt_s=float("nan"))
    with pytest.raises(InputError, match="t_end_s"):
        parse_pulse("ncap56", t_end_s=-1.0)
    with pytest.raises(InputError, match="samples"):
        parse_pulse("ncap56", t_end_s=1e6)


# ----------------------------------------------------------------- two-peak, rebound, misuse shapes

def fine(spec: str) -> Pulse:
    """The pulse on a 1 us grid, where a cell average differs from the crest by ~(pi dt/T)^2/24."""
    return parse_pulse(spec, dt_s=1e-6)


def crest_tol(hump_s: float, dt_s: float = 1e-6) -> float:
    """Relative amount by which a cell-averaged crest of a hump of length hump_s can read low."""
    return (math.pi * dt_s / hump_s) ** 2 / 2


# spec, impact speed (km/h), rebound (%), closed-form magnitude of the velocity change (m/s)
REBOUND = [
    ("halfsine:dv_kph=56,duration_ms=90,rebound_pct=12", 56, 12),
    ("haversine:dv_kph=48,duration_ms=100,rebound_pct=15,delay_ms=3.33", 48, 15),
    ("bislope:dv_kph=56,duration_ms=80,t1_ms=25,ratio=0.45,rebound_pct=10", 56, 10),
    ("twopeak:dv_kph=64,duration_ms=125,rebound_pct=15", 64, 15),
    ("twopeak:dv_kph=40,duration_ms=115,ratio=0.5,split_pct=62.5", 40, 0),
    ("square:dv_kph=30,duration_ms=60,rebound_pct=0", 30, 0),
]


@pytest.mark.parametrize("spec,v0_kph,rebound_pct", REBOUND)
def test_rebound_and_twopeak_velocity_change(spec, v0_kph, rebound_pct):
    p = parse_pulse(spec)
    dv = v0_kph * KPH * (1 + rebound_pct / 100)
    assert integral(p) == pytest.approx(-dv, rel=1e-9)
    assert p.delta_v_mps == pytest.approx(-dv, rel=1e-9)
    assert p.impact_speed_mps == pytest.approx(v0_kph * KPH, rel=1e-12)
    assert np.all(p.a_mps2 <= 0)
    if rebound_pct:
        assert f"impact {v0_kph:.1f} km/h, rebound {rebound_pct:g} %" in p.description
    assert f"delta-v {dv / KPH:.1f} km/h" in p.description


@pytest.mark.parametrize("ratio,split_pct", [(None, None), (1.5, 40), (0.5, 62.5), (3.0, 20)])
def test_twopeak_peaks_and_dip(ratio, split_pct):
    keys = "".join(f",{k}={v}" for k, v in (("ratio", ratio), ("split_pct", split_pct)) if v is not None)
    p = fine(f"twopeak:dv_kph=56,duration_ms=120{keys}")
    rho, s = (1.5 if ratio is None else ratio), (0.4 if split_pct is None else split_pct / 100) * 0.120
    h1 = 2 * 56 * KPH / (s + rho * (0.120 - s))  # closed form: the humps' areas are h s/2, rho h (T-s)/2
    first, second = -p.a_mps2[p.t_s < s].min(), -p.a_mps2[p.t_s > s].min()
    assert first == pytest.approx(h1, rel=crest_tol(s)) and first <= h1 * (1 + 1e-12)
    assert second == pytest.approx(rho * h1, rel=crest_tol(0.120 - s)) and second <= rho * h1 * (1 + 1e-12)
    # the humps meet at the split with zero acceleration (the dip between the two peaks)
    assert abs(p.accel_at(s)) <= 1e-3 * h1
    assert integral(p) == pytest.approx(-56 * KPH, rel=1e-9)


@pytest.mark.parametrize("peak_g,duration_ms,delay_ms", [(2, 5, 0), (5, 3, 10), (10, 1, 0.05), (50, 0.5, 10),
                                                         (10, 5, 1.234)])
def test_bump_closed_form(peak_g, duration_ms, delay_ms):
    spec = f"bump:peak_g={peak_g},duration_ms={duration_ms},delay_ms={delay_ms}"
    T, t0 = duration_ms * 1e-3, delay_ms * 1e-3
    dv = 2 * peak_g * G0 * T / math.pi  # integral of the half-sine
    for p in (parse_pulse(spec), fine(spec)):
        assert integral(p) == pytest.approx(-dv, rel=1e-9)
        assert p.impact_speed_mps == pytest.approx(dv, rel=1e-12)
        assert np.all(p.a_mps2 <= 0) and -p.peak_mps2 <= peak_g * G0 * (1 + 1e-12)
        outside = (p.t_s < t0 - p.dt_s) | (p.t_s > t0 + T + p.dt_s)
        assert np.all(p.a_mps2[outside] == 0)
    assert -fine(spec).peak_mps2 == pytest.approx(peak_g * G0, rel=crest_tol(T))
    assert f"peak {peak_g:.1f} g" in parse_pulse(spec).description


ROUGH = "roughroad:rms_g=1,band_hz=100,duration_ms=200,seed=7"


@pytest.mark.parametrize("spec,rms_g,band_hz,duration_ms,delay_ms", [
    (ROUGH, 1, 100, 200, 0),
    ("roughroad:seed=1", 1, 100, 200, 0),  # the defaults of the others
    ("roughroad:rms_g=2.5,band_hz=300,duration_ms=50,delay_ms=5,seed=3", 2.5, 300, 50, 5),
])
def test_roughroad_rms_mean_band(spec, rms_g, band_hz, duration_ms, delay_ms):
    p = parse_pulse(spec)
    t0, T = delay_ms * 1e-3, duration_ms * 1e-3
    inside = (p.t_s > t0 + DT_S / 2) & (p.t_s < t0 + T + DT_S / 2)  # delay < t <= delay + duration
    w = p.a_mps2[inside]
    assert w.size == round(T / DT_S) and np.all(p.a_mps2[~inside] == 0)
    assert math.sqrt(np.mean(w**2)) == pytest.approx(rms_g * G0, rel=1e-12)
    assert abs(np.mean(w)) <= 1e-12 * rms_g * G0
    assert abs(integral(p)) <= 1e-12 * rms_g * G0 * T  # no net velocity change
    assert p.impact_speed_mps == 0.0 and p.v_mps[-1] == pytest.approx(0.0, abs=1e-12 * rms_g * G0 * T)
    # band-limited: white noise would put (1 - 3 band/Nyquist) of its power above 3 band; the
    # 4th-order low-pass leaves about (1/3)^8 of it there (a Hann taper keeps the window's edges
    # from leaking power across the spectrum)
    spec_pow = np.abs(np.fft.rfft(w * np.hanning(w.size))) ** 2
    f_hz = np.fft.rfftfreq(w.size, DT_S)
    assert spec_pow[f_hz > 3 * band_hz].sum() < 1e-3 * spec_pow.sum()
    assert "no net velocity change" in p.description


def test_roughroad_reproducible_by_seed():
    a, b = parse_pulse(ROUGH), parse_pulse(ROUGH)
    other = parse_pulse(ROUGH.replace("seed=7", "seed=8"))
    assert np.array_equal(a.a_mps2, b.a_mps2)
    assert not np.allclose(a.a_mps2, other.a_mps2)
    # a Gaussian of 1 g rms: peaks of 2-5 g over 2000 samples, not a clipped or uniform signal
    assert 2.0 * G0 < np.max(np.abs(a.a_mps2)) < 5.0 * G0


BARRIER_KPH = {"ncap56": 56.0, "odb64": 64.0, "fw50": 50.0}  # the tests the built-ins stand for


@pytest.mark.parametrize("name", sorted(BUILTIN_PULSES))
def test_builtin_impact_speed_is_the_barrier_speed(name):
    p = parse_pulse(name)
    assert p.impact_speed_mps == pytest.approx(BARRIER_KPH[name] * KPH, rel=1e-12)
    assert -p.delta_v_mps > p.impact_speed_mps  # their delta-v includes the rebound
    assert p.with_duration(0.3).impact_speed_mps == p.impact_speed_mps


def test_impact_speed_of_files_and_bare_pulses(tmp_path):
    # a file: the velocity drop to the minimum velocity (an upper bound when it rebounds)
    t = np.arange(130) * 1e-3
    p = parse_pulse(write_csv(tmp_path / "p.csv", t, haversine(t)))
    assert p.impact_speed_mps == pytest.approx(-p.delta_v_mps, rel=1e-12)
    assert p.impact_speed_mps == pytest.approx(A_HV * T_HV / 2, rel=2e-3)
    # a bare Pulse without the figure: the same rule, never negative
    grid = np.arange(5) * DT_S
    assert Pulse("q", grid, np.array([0.0, 1.0, 2.0, 1.0, 0.0]), "").impact_speed_mps == 0.0
    drop = Pulse("q", grid, -np.array([0.0, 1.0, 2.0, 1.0, 0.0]), "").impact_speed_mps
    assert drop == pytest.approx(4 * DT_S)
    for bad in (-1.0, float("nan"), "1", True):
        with pytest.raises(InputError, match="impact_speed_mps"):
            Pulse("q", grid, np.zeros(5), "", bad)


BAD_NEW_SPECS = [
    ("haversine:dv_kph=48,duration_ms=100,rebound_pct=60", "rebound_pct=60 above 50"),
    ("haversine:dv_kph=48,duration_ms=100,rebound_pct=-5", "rebound_pct is negative"),
    ("twopeak:dv_kph=48,duration_ms=100,split_pct=95", "split_pct=95 outside 10..90"),
    ("twopeak:dv_kph=48,duration_ms=100,split_pct=5", "split_pct=5 outside 10..90"),
    ("twopeak:dv_kph=48,duration_ms=100,ratio=20", "ratio=20 outside 0.1..10"),
    ("twopeak:dv_kph=48,duration_ms=100,t1_ms=20", "unknown key 't1_ms' for twopeak"),
    ("twopeak:dv_kph=100,duration_ms=10", "exceeds 200 g"),
    ("halfsine:dv_kph=56,duration_ms=90,split_pct=40", "unknown key 'split_pct'"),
    ("bump:duration_ms=5", "missing required key peak_g"),
    ("bump:peak_g=5", "missing required key duration_ms"),
    ("bump:peak_g=5,duration_ms=", "duration_ms is not a number"),
    ("bump:peak_g=5,duration_ms=-1", "duration_ms is negative"),
    ("bump:peak_g=5,duration_ms=0", "duration_ms=0 outside 0.1..100"),
    ("bump:peak_g=5,duration_ms=150", "duration_ms=150 outside 0.1..100"),
    ("bump:peak_g=0,duration_ms=5", "peak_g must be positive"),
    ("bump:peak_g=250,duration_ms=5", "peak_g=250 exceeds 200 g"),
    ("bump:peak_g=5,duration_ms=5,delay_ms=2000", "delay_ms=2000 above 1000"),
    ("bump:peak_g=5,duration_ms=5,dv_kph=3", "unknown key 'dv_kph' for bump"),
    ("roughroad:rms_g=0", "rms_g=0 must be within (0, 20]"),
    ("roughroad:rms_g=-1", "rms_g is negative"),
    ("roughroad:rms_g=25", "rms_g=25 must be within"),
    ("roughroad:band_hz=5000", "band_hz=5000 must be below the grid's Nyquist frequency 5000 Hz"),
    ("roughroad:band_hz=8000", "band_hz=8000 must be below"),
    ("roughroad:band_hz=5", "band_hz=5 must be >= 10 Hz"),
    ("roughroad:band_hz=10,duration_ms=100", "span at least 2 cycles"),
    ("roughroad:duration_ms=", "duration_ms is not a number"),
    ("roughroad:duration_ms=2", "duration_ms=2 outside 5..1000"),
    ("roughroad:seed=1.5", "seed=1.5 must be an integer >= 0"),
    ("roughroad:seed=-1", "seed is negative"),
    ("roughroad:seed=1,seed=2", "seed given twice"),
    ("roughroad:peak_g=3", "unknown key 'peak_g' for roughroad"),
]


@pytest.mark.parametrize("spec,message", BAD_NEW_SPECS)
def test_bad_new_specs(spec, message):
    with pytest.raises(InputError, match=re.escape(message)) as err:
        parse_pulse(spec)
    assert str(err.value).startswith(f"pulse spec {spec!r}: ") and "\n" not in str(err.value)


def test_roughroad_band_limit_follows_the_grid():
    # at a 1 ms grid the Nyquist frequency is 500 Hz: 400 Hz is fine, 500 Hz is not
    assert parse_pulse("roughroad:band_hz=400", dt_s=1e-3).dt_s == 1e-3
    with pytest.raises(InputError, match=re.escape("band_hz=500 must be below the grid's Nyquist frequency")):
        parse_pulse("roughroad:band_hz=500", dt_s=1e-3)


# --------------------------------------------------------------------------------------- catalogues

FAMILIES = {"halfsine": "hs", "haversine": "hv", "bislope": "bs", "twopeak": "tp"}


@pytest.mark.parametrize("name", sorted(EVALUATION_PULSES))
def test_evaluation_pulse(name):
    spec = EVALUATION_PULSES[name]
    p = parse_pulse(spec)
    shape = spec.split(":")[0]
    keys = dict(item.split("=") for item in spec.split(":")[1].split(","))
    v0_kph = float(keys["dv_kph"])
    assert v0_kph in (30, 40, 48, 56, 64) and p.impact_speed_mps == pytest.approx(v0_kph * KPH)
    # the name says what it holds: family prefix, speed, rebound flag
    assert name.startswith(f"{FAMILIES[shape]}{v0_kph:.0f}")
    rebound = float(keys.get("rebound_pct", 0))
    assert name.endswith("_rb") == (rebound > 0) and (rebound == 0 or 10 <= rebound <= 15)
    assert -p.delta_v_mps == pytest.approx(v0_kph * KPH * (1 + rebound / 100), rel=1e-9)
    # durations plausible for the speed: 30 km/h 90-110 ms, 64 km/h 70-80 ms stiff, 100-130 ms soft
    T_ms = float(keys["duration_ms"])
    assert 70 <= T_ms <= 130
    if v0_kph == 30:
        assert 90 <= T_ms <= 110
    if v0_kph == 64:
        assert 70 <= T_ms <= 80 or 100 <= T_ms <= 130
    if shape == "bislope":  # soft-stiff front has a stiffer second level, stiff-soft a softer one
        ratio = float(keys["ratio"])
        assert ("soft" in name) == (ratio > 1) and ("stiff" in name) == (ratio < 1)
    assert -p.peak_mps2 < 50 * G0


def test_evaluation_catalogue_spread():
    assert 14 <= len(EVALUATION_PULSES) <= 18 and "ncap56" not in EVALUATION_PULSES
    shapes_rb = {(s.split(":")[0], "rebound_pct" in s) for s in EVALUATION_PULSES.values()}
    assert shapes_rb == {(f, rb) for f in FAMILIES for rb in (False, True)}
    speeds = {parse_pulse(s).impact_speed_mps / KPH for s in EVALUATION_PULSES.values()}
    assert {round(v) for v in speeds} == {30, 40, 48, 56, 64}
    bislope = [n for n, s in EVALUATION_PULSES.items() if s.startswith("bislope")]
    assert any("soft" in n for n in bislope) and any("stiff" in n for n in bislope)


@pytest.mark.parametrize("name", sorted(MISUSE_PULSES))
def test_misuse_pulse(name):
    p = parse_pulse(MISUSE_PULSES[name])
    # nothing here is a crash: the closing speed stays below the 12-16 km/h no-fire limit
    assert p.impact_speed_mps < 12 * KPH
    assert np.max(np.abs(p.a_mps2)) <= 50 * G0 * (1 + 1e-12)


def test_misuse_catalogue_figures():
    def figures(name):
        keys = dict(item.split("=") for item in MISUSE_PULSES[name].split(":")[1].split(","))
        return {k: float(v) for k, v in keys.items()}

    bumps = {(f["peak_g"], f["duration_ms"]) for n in MISUSE_PULSES
             if MISUSE_PULSES[n].startswith("bump:") for f in [figures(n)]}
    assert bumps == {(2, 5), (5, 3), (10, 1), (10, 5), (50, 0.5)}
    parking = sorted(parse_pulse(s).impact_speed_mps / KPH for s in MISUSE_PULSES.values()
                     if s.startswith("haversine:"))
    assert parking == pytest.approx([5, 8])
    rough = [figures(n) for n in MISUSE_PULSES if MISUSE_PULSES[n].startswith("roughroad:")]
    assert len(rough) == 2 and len({r["seed"] for r in rough}) == 2
    assert all((r["rms_g"], r["band_hz"], r["duration_ms"]) == (1, 100, 200) for r in rough)


def test_shape_tuples():
    assert set(PARAMETRIC_SHAPES) == set(CRASH_SHAPES) | set(MISUSE_SHAPES)
    assert not set(CRASH_SHAPES) & set(MISUSE_SHAPES)


# -------------------------------------------------------------------------------------- built-in

# delta-v incl. rebound (km/h), duration (ms), peak (g). The typical figures of these crash tests are
# engineering estimates, not figures of a named test or standard (as sim.crash.pulses says): US NCAP 56 km/h
# full width, 60-66 km/h, 70-90 ms, 40-60 g; Euro NCAP 64 km/h offset deformable barrier, 66-72 km/h,
# 100-130 ms, 30-45 g. The ranges below are the tighter ones the synthetic pulses were specified to;
# fw50 (50 km/h full width) has no typical figures of its own to cite: its range is the project's.
RANGES = {"ncap56": ((60, 66), (75, 80), (40, 50)),
          "odb64": ((66, 72), (110, 130), (30, 35)),
          "fw50": ((52, 58), (65, 80), (35, 48))}


@pytest.mark.parametrize("name", sorted(BUILTIN_PULSES))
def test_builtin_figures_match_description_and_ranges(name):
    p = parse_pulse(name)
    desc = p.description
    assert desc == BUILTIN_PULSES[name] and desc.startswith("synthetic")
    dv_kph = float(re.search(r"delta-v ([\d.]+) km/h", desc).group(1))
    dur_ms = float(re.search(r"duration ([\d.]+) ms", desc).group(1))
    peak_g = float(re.search(r"peak ([\d.]+) g", desc).group(1))
    last = p.t_s[np.nonzero(p.a_mps2)[0][-1] + 1]  # first zero sample after the pulse
    assert -p.delta_v_mps / KPH == pytest.approx(dv_kph, abs=0.05)
    assert integral(p) == pytest.approx(-dv_kph * KPH, rel=1e-9)
    assert last * 1e3 == pytest.approx(dur_ms, abs=0.5)
    assert p.te_s * 1e3 == pytest.approx(dur_ms, abs=0.5)
    assert -p.peak_mps2 / G0 == pytest.approx(peak_g, abs=0.05)
    (dv_lo, dv_hi), (d_lo, d_hi), (pk_lo, pk_hi) = RANGES[name]
    assert dv_lo <= dv_kph <= dv_hi and d_lo <= dur_ms <= d_hi and pk_lo <= peak_g <= pk_hi
    # the module docstring's table row states the same figures
    row = next(ln for ln in pulses.__doc__.splitlines() if ln.startswith(f"``{name}``"))
    assert f"{dv_kph:.1f} km/h" in row and f"{dur_ms:.0f} ms" in row and f"{peak_g:.1f} g" in row
    assert f"{p.te_s * 1e3:.1f} ms" in row


@pytest.mark.parametrize("name", sorted(BUILTIN_PULSES))
def test_builtin_shape_is_smooth_and_not_a_half_sine(name):
    p = parse_pulse(name)
    a = p.a_mps2
    assert a[0] == 0.0 and a[-1] == 0.0 and np.all(a <= 0)
    assert p.t_s[-1] >= 0.2
    # continuous: no step between 100 us samples larger than 1 % of the peak (a half-sine of the same
    # duration would have steps of about pi*dt/T ~ 0.4 %)
    assert np.max(np.abs(np.diff(a))) < 0.01 * abs(p.peak_mps2)
    # multi-hump: clearly different from the half-sine with the same delta-v and duration
    T = p.te_s
    hs = np.where(p.t_s < T, p.delta_v_mps * math.pi / (2 * T) * np.sin(math.pi * p.t_s / T), 0.0)
    assert np.max(np.abs(a - hs)) > 0.05 * abs(p.peak_mps2)


# ------------------------------------------------------------------------------------ Pulse API

def test_pulse_properties_and_methods():
    p = parse_pulse("halfsine:dv_kph=56,duration_ms=90")
    np.testing.assert_allclose(p.v_mps, cumulative_trapezoid(p.a_mps2, p.t_s, initial=0.0), atol=1e-12)
    assert p.te_s == p.t_s[np.argmin(p.v_mps)]
    assert p.peak_mps2 == p.a_mps2.min()
    i = 300
    assert p.accel_at(p.t_s[i]) == p.a_mps2[i]
    assert p.accel_at(p.t_s[i] + DT_S / 2) == pytest.approx((p.a_mps2[i] + p.a_mps2[i + 1]) / 2)
    assert p.accel_at(-1e-3) == 0.0 and p.accel_at(p.t_s[-1] + 1.0) == 0.0
    longer, shorter = p.with_duration(0.5), p.with_duration(0.05)
    assert longer.t_s.size == 5001 and np.all(longer.a_mps2[p.t_s.size:] == 0)
    np.testing.assert_array_equal(longer.a_mps2[: p.t_s.size], p.a_mps2)
    assert shorter.t_s.size == 501 and shorter.t_s[-1] == pytest.approx(0.05)
    np.testing.assert_array_equal(shorter.a_mps2, p.a_mps2[:501])
    with pytest.raises(ValueError):
        p.a_mps2[0] = 1.0  # read-only: the frozen pulse cannot be changed behind its back
    with pytest.raises(InputError, match="t_end_s"):
        p.with_duration(float("nan"))


def test_pulse_constructor_checks_grid():
    with pytest.raises(InputError, match="uniform grid"):
        Pulse("x", np.array([0.0, 1e-4, 3e-4]), np.zeros(3), "")
    with pytest.raises(InputError, match="equal length"):
        Pulse("x", np.arange(3) * 1e-4, np.zeros(2), "")
    with pytest.raises(InputError, match="finite"):
        Pulse("x", np.arange(3) * 1e-4, np.array([0.0, np.nan, 0.0]), "")


# -------------------------------------------------------------------------------- CSV / ISO-MME

A_HV = 300.0  # m/s^2, haversine amplitude used for the round trips
T_HV = 0.080


def haversine(t):
    return np.where((t > 0) & (t < T_HV), -A_HV * np.sin(np.pi * t / T_HV) ** 2, 0.0)


def interp_bound(h):
    """Linear interpolation error bound max|a''| h^2 / 8 for the haversine (plus round-off)."""
    return 2 * A_HV * (np.pi / T_HV) ** 2 * h**2 / 8 + 1e-9


def write_csv(path, t, a, header="time_s,accel_mps2"):
    rows = (f"{float(ti)!r},{float(ai)!r}\n" for ti, ai in zip(t, a, strict=True))
    path.write_text(header + "\n" + "".join(rows))
    return str(path)


def write_mme(path, t0, dt, values, unit="m/s**2", n=None, code="10VEHCCG0000ACXD", extra=()):
    head = [("Data format edition number", "1.6"), ("Channel code", code), ("Unit", unit),
            ("Sampling interval", repr(dt)), ("Time of first sample", repr(t0)),
            ("Number of samples", str(len(values) if n is None else n)), *extra]
    cells = [v if isinstance(v, str) else repr(float(v)) for v in values]  # str: a bad cell as is
    path.write_text("".join(f"{k:<28}:{v}\n" for k, v in head) + "".join(c + "\n" for c in cells))
    return str(path)


@pytest.mark.parametrize("rate_hz", [1000, 20000])
def test_csv_round_trip(tmp_path, rate_hz):
    h = 1.0 / rate_hz
    t = np.arange(int(round(0.12 * rate_hz)) + 1) * h
    p = parse_pulse(write_csv(tmp_path / "p.csv", t, haversine(t)))
    assert p.t_s[1] == DT_S and p.t_s[-1] >= 0.2
    assert np.max(np.abs(p.a_mps2 - haversine(p.t_s))) <= interp_bound(h)
    assert p.delta_v_mps == pytest.approx(-A_HV * T_HV / 2, rel=2e-3)
    assert p.description.startswith("imported CSV")


@pytest.mark.parametrize("rate_hz,unit,scale", [(1000, "g", G0), (20000, "m/s^2", 1.0), (1000, "G", G0),
                                                (20000, "m/(s*s)", 1.0)])
def test_isomme_round_trip(tmp_path, rate_hz, unit, scale):
    h = 1.0 / rate_hz
    t0 = -0.01  # pre-trigger samples, as in real ISO-MME data
    t = t0 + np.arange(int(round(0.13 * rate_hz))) * h
    p = parse_pulse(write_mme(tmp_path / "TEST.001", t0, h, list(haversine(t) / scale), unit=unit))
    assert np.max(np.abs(p.a_mps2 - haversine(p.t_s))) <= interp_bound(h) + 1e-9 * A_HV
    assert p.description.startswith("imported ISO-MME")


def test_fixtures():
    # HAVERSINE50.001: haversine 50 km/h over 100 ms from t=0, in g, 1 kHz, first sample at -0.01 s
    p = parse_pulse(str(DATA / "HAVERSINE50.001"))
    t = p.t_s
    expected = np.where(t < 0.1, -(2 * 50 * KPH / 0.1) * np.sin(np.pi * t / 0.1) ** 2, 0.0)
    bound = 2 * (2 * 50 * KPH / 0.1) * (np.pi / 0.1) ** 2 * 1e-3**2 / 8  # linear interpolation at 1 kHz
    assert np.max(np.abs(p.a_mps2 - expected)) <= bound + 1e-6
    assert p.delta_v_mps == pytest.approx(-50 * KPH, rel=1e-3)
    # halfsine56_1khz.csv: half-sine 56 km/h over 90 ms with an extra text column (allowed, ignored)
    q = parse_pulse(str(DATA / "halfsine56_1khz.csv"))
    assert q.delta_v_mps == pytest.approx(-56 * KPH, rel=1e-3)
    assert -q.peak_mps2 == pytest.approx(math.pi * 56 * KPH / (2 * 0.09), rel=1e-3)


def test_csv_negative_times_are_dropped(tmp_path):
    t = -0.005 + np.arange(130) * 1e-3
    p = parse_pulse(write_csv(tmp_path / "p.csv", t, haversine(t)))
    assert p.a_mps2[0] == 0.0
    assert np.max(np.abs(p.a_mps2 - haversine(p.t_s))) <= interp_bound(1e-3)


T10 = np.arange(20) * 1e-3
A10 = haversine(T10 * 4)


def csv_text(rows, header="time_s,accel_mps2"):
    return header + "\n" + "".join(r + "\n" for r in rows)


GOOD_ROWS = [f"{float(t)!r},{float(a)!r}" for t, a in zip(T10, A10, strict=True)]

BAD_CSV = [
    ("", "empty"),
    ("\n \n", "empty"),
    ("time_s,accel_mps2\n", "fewer than 10 samples"),
    (csv_text(GOOD_ROWS[:9]), "fewer than 10 samples"),
    (csv_text(GOOD_ROWS, header="t,a"), "header needs exactly one column 'time_s'"),
    (csv_text(GOOD_ROWS, header="time_s,accel_g"), "column 'accel_mps2'"),
    (csv_text(GOOD_ROWS, header="time_s,time_s"), "column 'time_s'"),
    (csv_text(GOOD_ROWS[:3] + ["0.003"] + GOOD_ROWS[4:]), "line 5: 1 columns, header has 2"),
    (csv_text(GOOD_ROWS[:5] + ["0.005,abc"] + GOOD_ROWS[6:]), "line 7: accel_mps2 'abc' is not a number"),
    (csv_text(GOOD_ROWS[:2] + ["x,-1"] + GOOD_ROWS[3:]), "line 4: time_s 'x' is not a number"),
    (csv_text(GOOD_ROWS[:2] + ["0.002,nan"] + GOOD_ROWS[3:]), "line 4: accel_mps2 is not finite"),
    (csv_text(GOOD_ROWS[:2] + ["inf,-1"] + GOOD_ROWS[3:]), "line 4: time_s is not finite"),
    (csv_text(GOOD_ROWS[:4] + ["0.002,-1"] + GOOD_ROWS[5:]), "line 6: time 0.002 s is not after"),
    (csv_text(GOOD_ROWS[:4] + ["0.003,-1"] + GOOD_ROWS[5:]), "line 6: time 0.003 s is not after"),
    (csv_text([f"{t + 0.01},{a}" for t, a in zip(T10, A10, strict=True)]), "must start at t <= 0"),
    (csv_text(GOOD_ROWS[:4] + ["0.004,-2500"] + GOOD_ROWS[5:]), "line 6: |acceleration| 2500 m/s^2 exceeds"),
    (csv_text([f"{t},{-a}" for t, a in zip(T10, A10, strict=True)]), "flip the sign"),
    (csv_text([f"{5e-3 * i!r},-1" for i in range(20)]), "time step 0.005 s above"),
    (csv_text([f"{0.5 * i!r},-1" if i else "0,-1" for i in range(10)]), "time step"),
    (csv_text(GOOD_ROWS) + "99,-1\n", "time step"),
]


@pytest.mark.parametrize("text,message", BAD_CSV)
def test_bad_csv(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=re.escape(message)) as err:
        parse_pulse(str(path))
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_csv_extra_columns_comments_and_blank_lines_are_accepted(tmp_path):
    rows = [f"x{i}, {r.split(',')[1]} ,{r.split(',')[0]}" for i, r in enumerate(GOOD_ROWS)]
    path = tmp_path / "ok.csv"
    path.write_text("# exported by a test\n\n" + csv_text(rows, header='id,"accel_mps2", time_s') + "\n\n")
    p = parse_pulse(str(path))
    assert p.accel_at(T10[5]) == pytest.approx(A10[5])


def test_directory_is_rejected(tmp_path):
    with pytest.raises(InputError, match="not a regular file"):
        parse_pulse(str(tmp_path))


T_MME = -0.01 + np.arange(150) * 1e-3
V_MME = list(haversine(T_MME) / G0)

BAD_MME = [
    (dict(n=151), "150 values but 'Number of samples' is 151"),
    (dict(n="NOVALUE"), "no 'Number of samples'"),
    (dict(unit="km/h"), "unknown unit 'km/h'"),
    (dict(unit="NOVALUE"), "no 'Unit'"),
    (dict(code="10VEHCCG0000FOXD"), "channel code '10VEHCCG0000FOXD' is not an x acceleration"),
    (dict(code="10VEHCCG0000ACYD"), "is not an x acceleration"),
    (dict(dt=0.0), "Sampling interval 0 s outside"),
    (dict(dt=0.01), "Sampling interval 0.01 s outside"),
    (dict(t0=0.02), "must start at t <= 0"),
    (dict(values=V_MME[:20] + ["1.0x"] + V_MME[21:]), "line 27: value '1.0x' is not a number"),
    (dict(values=V_MME[:8]), "fewer than 10 samples"),
]


@pytest.mark.parametrize("change,message", BAD_MME)
def test_bad_isomme(tmp_path, change, message):
    args = dict(t0=-0.01, dt=1e-3, values=V_MME, unit="g")
    args.update(change)
    values = args.pop("values")
    path = tmp_path / "TEST.001"
    write_mme(path, args.pop("t0"), args.pop("dt"), values, **args)
    with pytest.raises(InputError, match=re.escape(message)):
        parse_pulse(str(path))


def test_not_an_isomme_file(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("hello\nworld\n")
    with pytest.raises(InputError, match="neither a .csv file nor an ISO-MME channel file"):
        parse_pulse(str(path))


def test_isomme_missing_sampling_interval(tmp_path):
    path = tmp_path / "TEST.002"
    path.write_text("Channel code                :10VEHCCG0000ACXD\nUnit     :g\n1.0\n")
    with pytest.raises(InputError, match="no 'Sampling interval' header"):
        parse_pulse(str(path))


# ------------------------------------------------------------------------------ fuzz: InputError only
# No deadline and no too-slow health check: both time the run on the wall clock, and a loaded machine
# must not fail the suite.

def only_input_error(spec: str) -> None:
    try:
        p = parse_pulse(spec)
    except InputError as e:
        assert "\n" not in str(e)
        return
    assert isinstance(p, Pulse) and np.all(np.isfinite(p.a_mps2))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=60))
def test_fuzz_any_text(spec):
    only_input_error(spec)


KEYS = ("dv_kph", "duration_ms", "delay_ms", "rise_ms", "t1_ms", "ratio", "peak_ms", "x")
VALUES = st.one_of(st.floats(), st.floats(0, 1200), st.text(max_size=6), st.integers(-5, 2000).map(str))


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(CRASH_SHAPES), st.dictionaries(st.sampled_from(KEYS + ("rebound_pct", "split_pct")),
                                                     VALUES, max_size=6))
def test_fuzz_parametric(shape, kv):
    spec = f"{shape}:" + ",".join(f"{k}={v}" for k, v in kv.items())
    try:
        p = parse_pulse(spec)
    except InputError as e:
        assert str(e).startswith("pulse spec ")
        return
    # whatever is accepted keeps the defining property: the integral is exactly -dv (1 + rebound)
    dv = float(kv["dv_kph"]) * KPH * (1 + float(kv.get("rebound_pct", 0)) / 100)
    assert integral(p) == pytest.approx(-dv, rel=1e-6)
    assert p.impact_speed_mps == pytest.approx(float(kv["dv_kph"]) * KPH, rel=1e-12)


MISUSE_KEYS = ("peak_g", "duration_ms", "delay_ms", "rms_g", "band_hz", "seed", "dv_kph")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(MISUSE_SHAPES), st.dictionaries(st.sampled_from(MISUSE_KEYS), VALUES, max_size=5))
def test_fuzz_misuse(shape, kv):
    spec = f"{shape}:" + ",".join(f"{k}={v}" for k, v in kv.items())
    try:
        p = parse_pulse(spec)
    except InputError as e:
        assert str(e).startswith("pulse spec ") and "\n" not in str(e)
        return
    assert np.all(np.isfinite(p.a_mps2)) and np.max(np.abs(p.a_mps2)) <= 200 * G0
    if shape == "roughroad":
        assert p.impact_speed_mps == 0.0 and abs(integral(p)) <= 1e-9 * np.sum(np.abs(p.a_mps2)) * p.dt_s
    else:
        assert integral(p) == pytest.approx(-p.impact_speed_mps, rel=1e-9)


HEADERS = st.sampled_from([b"", b"time_s,accel_mps2\n", b"time_s,accel_mps2\n0,0\n0.001,-1\n"])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(HEADERS, st.binary(max_size=400), st.sampled_from(["p.csv", "TEST.001"]))
def test_fuzz_file_bytes(head, body, name):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / name
        path.write_bytes(head + body)
        only_input_error(str(path))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.text(alphabet="0123456789.-e,:naifG \n", max_size=20), max_size=30))
def test_fuzz_isomme_body(lines):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "TEST.001"
        head = "Unit     :g\nSampling interval   :0.001\nTime of first sample :0\nNumber of samples :20\n"
        path.write_text(head + "\n".join(lines))
        only_input_error(str(path))
