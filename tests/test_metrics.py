"""Tests for sim.injury.metrics: SAE J211 CFC filter, 3 ms values, VC, CTI and the injury summary."""

import math

import numpy as np
import pytest
from scipy import signal

from rt.enums import TICK_S
from rt.errors import InputError
from sim.injury.metrics import (
    G0,
    a3ms_continuous_g,
    a3ms_cumulative_g,
    cfc_filter,
    cfc_gain,
    cti,
    injury_summary,
    viscous_criterion,
)

DT = TICK_S  # the firmware tick and the simulation grid


# ------------------------------------------------------------------------ independent references

def j211_coefficients(dt, cfc):
    """SAE J211-1 (and ISO 6487) CFC filter coefficients, written out again here (not taken from the
    code under test): a 2nd-order Butterworth section, wd = 2 pi CFC 2.0775, prewarped wa."""
    wd = 2 * math.pi * cfc * 2.0775
    wa = math.tan(wd * dt / 2)
    d = 1 + math.sqrt(2) * wa + wa**2
    a0 = wa**2 / d
    return a0, 2 * a0, a0, -2 * (wa**2 - 1) / d, (-1 + math.sqrt(2) * wa - wa**2) / d


def j211_recursion(x, dt, cfc):
    """Plain loop of the J211 recursion from a zero state, forward then backward."""
    a0, a1, a2, b1, b2 = j211_coefficients(dt, cfc)

    def one_pass(u):
        y = [0.0] * len(u)
        for n in range(len(u)):
            y[n] = (a0 * u[n] + a1 * (u[n - 1] if n >= 1 else 0) + a2 * (u[n - 2] if n >= 2 else 0)
                    + b1 * (y[n - 1] if n >= 1 else 0) + b2 * (y[n - 2] if n >= 2 else 0))
        return y

    return np.array(one_pass(one_pass(list(x))[::-1])[::-1])


def scipy_gain(f, dt, cfc):
    """Analog 2-pole Butterworth at the prewarped cutoff, bilinear transform, |H|^2 (two passes)."""
    wa = math.tan(2 * math.pi * cfc * 2.0775 * dt / 2)
    b, a = signal.butter(2, 2 / dt * wa, analog=True)
    bz, az = signal.bilinear(b, a, fs=1 / dt)
    _, h = signal.freqz(bz, az, worN=f, fs=1 / dt)
    return np.abs(h) ** 2


# -------------------------------------------------------------------------------------- CFC gain

@pytest.mark.parametrize("cfc", [60, 180, 600, 1000])
def test_cfc_gain_matches_scipy_butterworth_and_closed_form(cfc):
    f = np.linspace(0, 4999, 700)
    g = cfc_gain(f, DT, cfc)
    np.testing.assert_allclose(g, scipy_gain(f, DT, cfc), rtol=0, atol=1e-9)
    closed = 1 / (1 + (np.tan(np.pi * f * DT) / math.tan(np.pi * 2.0775 * cfc * DT)) ** 4)
    np.testing.assert_allclose(g, closed, rtol=0, atol=1e-12)


@pytest.mark.parametrize("cfc", [60, 180, 600, 1000])
def test_cfc_gain_inside_j211_corridor(cfc):
    # |H|^2 of one pass is the amplitude gain of the forward + backward filter: 20 log10 for dB
    db = 20 * np.log10(cfc_gain(np.array([0.1, cfc, 5 / 3 * cfc]), DT, cfc))
    # J211 passband +0.5/-1 dB up to F_L = CFC; at F_H = 5/3 CFC (300 Hz for CFC 180) about -3 dB.
    # Analog values: -20 log10(1 + 2.0775^-4) = -0.45 dB at CFC, -3.0 dB at F_H; the bilinear
    # warping at 10 kHz raises them for the high classes (CFC 1000: -0.28 dB at CFC, -2.45 dB at F_H),
    # still inside the corridor (+0.5/-4 dB at F_H).
    assert abs(db[0]) < 1e-6
    assert -1.0 <= db[1] <= 0.5 and -4.0 <= db[2] <= 0.5
    if cfc <= 180:  # sampled at more than 30 F_H: practically the analog values
        assert db[1] == pytest.approx(-20 * math.log10(1 + 2.0775**-4), abs=0.01)
        assert db[2] == pytest.approx(-3.0, abs=0.02)


@pytest.mark.parametrize("freq", [10.0, 100.0, 300.0, 1000.0])
def test_cfc_filter_sine_gain_equals_cfc_gain(freq):
    t = np.arange(20000) * DT  # 2 s
    y = cfc_filter(np.sin(2 * np.pi * freq * t), DT, 180)
    mid = slice(5000, 15000)  # 1 s away from both edges: an integer number of periods at each freq
    s, c = np.sin(2 * np.pi * freq * t[mid]), np.cos(2 * np.pi * freq * t[mid])
    amp = math.hypot(2 * np.mean(y[mid] * s), 2 * np.mean(y[mid] * c))
    phase = math.atan2(2 * np.mean(y[mid] * c), 2 * np.mean(y[mid] * s))
    assert amp == pytest.approx(float(cfc_gain(freq, DT, 180)), abs=1e-3)
    assert abs(phase) < 1e-6  # forward + backward: no phase shift


def test_cfc_filter_is_the_j211_recursion():
    # zero for longer than the padding (2/CFC s) at both ends: start-up handling plays no role
    x = np.zeros(3000)
    x[400:2600] = np.sin(np.linspace(0, np.pi, 2200)) ** 2 + 0.3 * np.sin(np.linspace(0, 60 * np.pi, 2200))
    np.testing.assert_allclose(cfc_filter(x, DT, 180), j211_recursion(x, DT, 180), rtol=0, atol=1e-12)


def test_cfc_filter_start_up_has_no_transient_for_offset_and_ramp():
    t = np.arange(2000) * DT
    np.testing.assert_allclose(cfc_filter(np.full(2000, -3.5), DT, 60), -3.5, rtol=0, atol=1e-9)
    ramp = 2.0 + 40.0 * t
    np.testing.assert_allclose(cfc_filter(ramp, DT, 180), ramp, rtol=0, atol=1e-6)


BAD_FILTER = [
    (dict(x=[0.0] * 9), "need at least 10"),
    (dict(x=[0.0] * 5 + [float("nan")] * 5), "NaN or inf at sample 5"),
    (dict(x=np.zeros((10, 2))), "must be 1-D"),
    (dict(x=["a"] * 10), "not an array of numbers"),
    (dict(dt_s=0.0), "dt_s=0.0 must be"),
    (dict(dt_s=-1e-4), "dt_s"),
    (dict(dt_s=float("inf")), "dt_s"),
    (dict(cfc=0), "cfc=0 must be"),
    (dict(cfc=float("nan")), "cfc"),
    (dict(cfc=2500), "above Nyquist/2.0775"),
]


@pytest.mark.parametrize("change,message", BAD_FILTER)
def test_bad_filter_input(change, message):
    args = dict(x=np.zeros(100), dt_s=DT, cfc=180)
    args.update(change)
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        cfc_filter(args["x"], args["dt_s"], args["cfc"])
    if "x" not in change:
        with pytest.raises(InputError):
            cfc_gain([10.0], args["dt_s"], args["cfc"])


def test_cfc_gain_rejects_nan_frequency():
    with pytest.raises(InputError, match="finite"):
        cfc_gain([float("nan")], DT, 180)


# ------------------------------------------------------------------------------------- 3 ms values

def g_signal(*segments):
    """Concatenate (level g, duration ms) segments at 10 kHz; accelerations negative (J211 sign)."""
    return np.concatenate([np.full(int(round(ms * 10)), -g * G0) for g, ms in segments])


def test_a3ms_plateau_and_spike():
    # 50 g for 5 ms, later a 70 g spike for 2 ms: |a| >= 50 g lasts 7 ms, >= anything above 50 g only
    # 2 ms -> cumulative 50 g; the best 3 ms window lies in the plateau -> continuous 50 g too.
    a = g_signal((0, 10), (50, 5), (0, 10), (70, 2), (0, 10))
    assert a3ms_cumulative_g(a, DT) == pytest.approx(50.0)
    assert a3ms_continuous_g(a, DT) == pytest.approx(50.0)


def test_a3ms_two_separate_windows():
    # two 2 ms windows at 60 g on a 30 g base: cumulative counts 4 ms >= 60 g -> 60 g;
    # no 3 ms window stays above 30 g -> continuous 30 g.
    a = g_signal((30, 10), (60, 2), (30, 5), (60, 2), (30, 10))
    assert a3ms_cumulative_g(a, DT) == pytest.approx(60.0)
    assert a3ms_continuous_g(a, DT) == pytest.approx(30.0)


def test_a3ms_spike_on_plateau():
    # 1 ms at 90 g then 2 ms at 70 g then 40 g: exactly 3 ms >= 70 g (cumulative 70 g),
    # and the 3 ms window [90 g, 70 g] has min 70 g (continuous 70 g); 2.9 ms at 70 g would not do.
    a = g_signal((0, 5), (90, 1), (70, 2), (40, 10), (0, 5))
    assert a3ms_cumulative_g(a, DT) == pytest.approx(70.0)
    assert a3ms_continuous_g(a, DT) == pytest.approx(70.0)
    b = g_signal((0, 5), (90, 1), (70, 1.9), (40, 10), (0, 5))
    assert a3ms_cumulative_g(b, DT) == pytest.approx(40.0)
    assert a3ms_continuous_g(b, DT) == pytest.approx(40.0)


def test_a3ms_uses_magnitude_and_other_rates():
    a = g_signal((0, 5), (45, 4), (0, 5))
    assert a3ms_cumulative_g(-a, DT) == a3ms_cumulative_g(a, DT) == pytest.approx(45.0)
    # at 1 kHz: 3 samples make 3 ms
    a1k = -G0 * np.array([0, 0, 20, 50, 50, 50, 20, 0, 0.0])
    assert a3ms_cumulative_g(a1k, 1e-3) == pytest.approx(50.0)
    assert a3ms_continuous_g(a1k, 1e-3) == pytest.approx(50.0)


def test_a3ms_bad_input():
    with pytest.raises(InputError, match="less than 3 ms"):
        a3ms_cumulative_g(np.zeros(29), DT)
    with pytest.raises(InputError, match="less than 3 ms"):
        a3ms_continuous_g(np.zeros(29), DT)
    with pytest.raises(InputError, match="NaN"):
        a3ms_cumulative_g(np.full(40, np.nan), DT)
    with pytest.raises(InputError, match="dt_s"):
        a3ms_continuous_g(np.zeros(40), 0.0)


# ---------------------------------------------------------------------------------------- VC, CTI

def test_viscous_criterion_closed_form():
    w, d0 = 2 * np.pi * 10, 0.04  # D = D0 sin(w t), V = D0 w cos(w t)
    t = np.arange(1000) * DT
    d = d0 * np.sin(w * t)
    vc = viscous_criterion(d, DT)
    exact = 1.3 * d0 * w * np.cos(w * t) * d / 0.229
    np.testing.assert_allclose(vc[2:-2], exact[2:-2], rtol=0, atol=1e-9)  # 5-point: O(dt^4)
    np.testing.assert_allclose(vc, exact, rtol=0, atol=1e-3)  # ends: lower-order differences
    assert vc.max() == pytest.approx(1.3 * d0**2 * w / (2 * 0.229), rel=1e-5)


def test_viscous_criterion_bad_input():
    with pytest.raises(InputError, match="at least 5"):
        viscous_criterion(np.zeros(4), DT)
    with pytest.raises(InputError, match="dt_s"):
        viscous_criterion(np.zeros(10), -1.0)


def test_cti_hand_arithmetic():
    assert cti(60.0, 0.051) == pytest.approx(60 / 85 + 0.5)
    assert cti(42.5, 0.0) == pytest.approx(0.5)
    with pytest.raises(InputError, match="a3ms_g"):
        cti(float("nan"), 0.01)
    with pytest.raises(InputError, match="a3ms_g"):
        cti(-1.0, 0.01)
    with pytest.raises(InputError, match="d_max_m"):
        cti(40.0, float("inf"))


# ---------------------------------------------------------------------------------- injury summary

def run_signals(n=2001):
    t = np.arange(n) * DT
    hump = np.where(t < 0.1, np.sin(np.pi * t / 0.1) ** 2, 0.0)  # smooth: CFC 180 hardly changes it
    return dict(t_s=t, a_chest_mps2=-40 * G0 * hump, chest_deflection_m=0.035 * hump,
                chest_excursion_m=0.15 * hump, x_belt_m=0.08 * hump, f_belt_n=4000.0 * hump)


def test_injury_summary_figures():
    s = injury_summary(**run_signals())
    assert s["peak_chest_accel_g"] == pytest.approx(40.0, rel=2e-3)
    # |a| = 40 g sin^2(pi t/T) stays above L for 3 ms around the crest when L = 40 g cos^2(pi 1.5 ms/T)
    level = 40.0 * math.cos(math.pi * 0.0015 / 0.1) ** 2
    assert s["chest_a3ms_g"] == pytest.approx(level, rel=2e-3)
    assert s["chest_a3ms_continuous_g"] == pytest.approx(level, rel=2e-3)
    assert s["chest_deflection_max_mm"] == pytest.approx(35.0, rel=2e-3)
    assert s["chest_excursion_max_m"] == pytest.approx(0.15)
    assert s["belt_payout_max_mm"] == pytest.approx(80.0)
    assert s["belt_force_max_n"] == pytest.approx(4000.0)
    # D = Dm sin^2(u), u = pi t/T: D V = Dm^2 (pi/T) 2 sin^3(u) cos(u), largest at tan^2(u) = 3
    x = math.pi / 3
    vc = 1.3 * 0.035**2 * (math.pi / 0.1) * 2 * math.sin(x) ** 3 * math.cos(x) / 0.229
    assert s["vc_max_mps"] == pytest.approx(vc, rel=5e-3)
    assert s["cti"] == pytest.approx(s["chest_a3ms_g"] / 85 + s["chest_deflection_max_mm"] / 102)
    assert s["a3ms_definition"] == "cumulative (FMVSS 208 S6.3)"
    assert all(isinstance(v, float) for k, v in s.items() if k not in ("a3ms_definition", "filter"))


def test_injury_summary_filters_chest_channels():
    sig = run_signals()
    noise = 5 * G0 * np.sin(2 * np.pi * 2000 * sig["t_s"])  # 2 kHz: far above CFC 180
    sig["a_chest_mps2"] = sig["a_chest_mps2"] + noise
    assert injury_summary(**sig)["peak_chest_accel_g"] == pytest.approx(40.0, rel=3e-3)


@pytest.mark.parametrize("key,value,message", [
    ("x_belt_m", np.zeros(2000), "x_belt_m: 2000 samples but t_s has 2001"),
    ("f_belt_n", np.full(2001, np.nan), "f_belt_n: contains NaN"),
    ("a_chest_mps2", np.zeros((2001, 1)), "a_chest_mps2: must be 1-D"),
    ("t_s", np.r_[np.arange(2000) * DT, 1.0], "t_s: must be uniformly spaced"),
    ("t_s", np.arange(2001)[::-1] * DT, "t_s: must be uniformly spaced"),
])
def test_injury_summary_bad_input(key, value, message):
    sig = run_signals()
    sig[key] = value
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        injury_summary(**sig)


def test_injury_summary_too_short():
    with pytest.raises(InputError, match="at least 10"):
        injury_summary(**run_signals(5))
