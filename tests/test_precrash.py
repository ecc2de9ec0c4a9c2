"""The pre-crash sensor model (sim.devices.precrash): its spec grammar and what it reports, tick by tick."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from rt._generated.frames import FRAMES
from rt.enums import PRECRASH_NO_TARGET, PRECRASH_VALID, TICK_S, TICKS_PER_S
from rt.errors import InputError
from sim.crash.pulses import Pulse
from sim.devices.precrash import (
    CONTACT_ACCEL_MPS2,
    CYCLE_TICKS,
    DEFAULT,
    OFF,
    PreCrashRadar,
    PreCrashSpec,
    contact_tick,
    parse_precrash,
    true_closing_speed_mps,
)

PRECRASH_FRAME = next(f for f in FRAMES if f["name"] == "PreCrash")


def _pulse(a_mps2, name="test", impact_speed_mps=None):
    """A pulse on the 100 us grid; ``impact_speed_mps`` given only where the Pulse type takes it."""
    a = np.asarray(a_mps2, dtype=float)
    p = Pulse(name, np.arange(a.size) * TICK_S, a, "test pulse")
    if impact_speed_mps is not None:
        object.__setattr__(p, "impact_speed_mps", impact_speed_mps)
    return p


def _crash(onset_tick=30, n=1200, peak_mps2=-300.0, dur_ticks=800):
    """Zero, then a half-sine deceleration from ``onset_tick`` on (cut at ``n`` samples)."""
    a = np.zeros(n)
    k = np.arange(min(dur_ticks, n - onset_tick))
    a[onset_tick:onset_tick + k.size] = peak_mps2 * np.sin(np.pi * (k + 0.5) / dur_ticks)
    return a


def _reports(radar, n):
    return {k: r for k in range(n) if (r := radar.step(k)) is not None}


# ------------------------------------------------------------------------------------ the grammar
def test_default_is_on_with_the_stated_values():
    assert parse_precrash("on") == DEFAULT == PreCrashSpec()
    d = DEFAULT
    assert (d.enabled, d.scale, d.sigma_mps, d.lost_after_contact_ms) == (True, 1.0, 0.5, 5.0)
    assert parse_precrash(" off ") == OFF and not OFF.enabled


@pytest.mark.parametrize("text", ["off", "on", "on:scale=0.7", "on:scale=1.3,sigma_mps=0.25",
                                  "on:lost_after_contact_ms=2.5,sigma_mps=0", "on:scale=0.1234567891"])
def test_text_parses_back_to_the_same_spec(text):
    spec = parse_precrash(text)
    assert parse_precrash(spec.text) == spec
    assert spec.text == "off" or spec.text.startswith("on:scale=")


def test_keys_set_their_fields():
    s = parse_precrash("on:scale=1.3,sigma_mps=0.2,lost_after_contact_ms=12")
    assert (s.scale, s.sigma_mps, s.lost_after_contact_ms) == (1.3, 0.2, 12.0)
    assert s.lost_after_contact_ticks == 12 * TICKS_PER_S // 1000


@pytest.mark.parametrize("text,match", [
    ("", "empty precrash spec"),
    ("radar", "unknown mode 'radar'"),
    ("off:scale=1", "'off' takes no keys"),
    ("on:speed=3", "unknown key 'speed'"),
    ("on:scale=1,scale=2", "scale given twice"),
    ("on:scale", "scale needs a value"),
    ("on:scale=", "scale needs a value"),
    ("on:scale=fast", "scale=fast is not a number"),
    ("on:scale=0", "scale must be > 0"),
    ("on:scale=-0.7", "scale must be > 0"),
    ("on:scale=nan", "scale must be a finite number"),
    ("on:sigma_mps=-0.1", "sigma_mps must be >= 0"),
    ("on:sigma_mps=13", r"sigma_mps must be >= 0 and <= 12.75"),
    ("on:lost_after_contact_ms=inf", "lost_after_contact_ms must be a finite number"),
    ("on:lost_after_contact_ms=-1", "lost_after_contact_ms must be >= 0"),
])
def test_bad_specs_are_one_line_errors_naming_the_key(text, match):
    with pytest.raises(InputError, match=match) as exc:
        parse_precrash(text)
    assert "\n" not in str(exc.value)


def test_sigma_limit_is_the_dbc_range():
    sig = next(s for s in PRECRASH_FRAME["signals"] if s[0] == "v_close_sigma_mps")
    assert PreCrashSpec(sigma_mps=sig[7]).sigma_mps == sig[7]
    with pytest.raises(InputError, match="sigma_mps"):
        PreCrashSpec(sigma_mps=sig[7] + sig[4])


# -------------------------------------------------------------------------------- what it reports
def test_truth_from_the_pulse():
    a = _crash(onset_tick=30)
    p = _pulse(a)
    assert contact_tick(p) == int(np.flatnonzero(np.abs(a) > CONTACT_ACCEL_MPS2)[0])
    # a pulse type without impact_speed_mps: the velocity drop to the minimum velocity
    bare = types.SimpleNamespace(a_mps2=p.a_mps2, v_mps=p.v_mps)
    assert true_closing_speed_mps(bare) == -np.min(p.v_mps) > 0
    assert true_closing_speed_mps(_pulse(a, impact_speed_mps=17.5)) == 17.5
    assert contact_tick(_pulse(np.full(100, 0.4))) is None


def test_schedule_valid_before_contact_then_no_target():
    onset = 30
    p = _pulse(_crash(onset_tick=onset), impact_speed_mps=15.0)
    spec = PreCrashSpec(sigma_mps=0.0, lost_after_contact_ms=12.0)
    radar = PreCrashRadar(spec, p)
    k_contact = contact_tick(p)
    lost = k_contact + spec.lost_after_contact_ticks
    assert k_contact >= onset and radar.lost_tick == lost
    rep = _reports(radar, 1200)
    assert sorted(rep) == list(range(0, 1200, CYCLE_TICKS))  # every 10 ms, nothing in between
    assert CYCLE_TICKS * 100 == PRECRASH_FRAME["cycle_time_us"] == 10_000
    for k, (status, v, sigma) in rep.items():
        if k < lost:
            assert (status, v, sigma) == (PRECRASH_VALID, 15.0, 0.0), k
        else:
            assert (status, v, sigma) == (PRECRASH_NO_TARGET, 0.0, 0.0), k
    assert {s for s, _, _ in rep.values()} == {PRECRASH_VALID, PRECRASH_NO_TARGET}


def test_lost_delay_is_rounded_up_to_whole_ticks():
    p = _pulse(_crash(onset_tick=0), impact_speed_mps=10.0)
    assert PreCrashRadar(PreCrashSpec(lost_after_contact_ms=0.0), p).lost_tick == contact_tick(p)
    r = PreCrashRadar(PreCrashSpec(lost_after_contact_ms=5.05), p)
    assert r.lost_tick == contact_tick(p) + 51
    # 5 ms after contact at tick 0: the frame at tick 0 is VALID, the next (tick 100) NO_TARGET
    rep = _reports(PreCrashRadar(DEFAULT, p), 300)
    assert [rep[k][0] for k in (0, 100, 200)] == [PRECRASH_VALID, PRECRASH_NO_TARGET, PRECRASH_NO_TARGET]


@pytest.mark.parametrize("scale", [0.7, 1.3])
def test_scale_is_applied(scale):
    p = _pulse(_crash(onset_tick=900, n=2000), impact_speed_mps=16.0)
    rep = _reports(PreCrashRadar(PreCrashSpec(scale=scale, sigma_mps=0.0), p), 900)
    assert len(rep) == 9 and all(r == (PRECRASH_VALID, scale * 16.0, 0.0) for r in rep.values())


def test_noise_is_seeded_and_has_the_stated_sigma():
    p = _pulse(_crash(onset_tick=0, n=200), impact_speed_mps=20.0)
    spec = PreCrashSpec(sigma_mps=0.5, lost_after_contact_ms=1e6)  # never lost: many samples

    def values(seed, n=400_000):
        r = PreCrashRadar(spec, p, seed=seed)
        return np.array([r.step(k)[1] for k in range(0, n, CYCLE_TICKS)])

    a, b, c = values(7), values(7), values(8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # 4000 samples of N(20, 0.5): mean within 4 standard errors, sample sigma within 10 %
    assert abs(a.mean() - 20.0) < 4 * 0.5 / math.sqrt(a.size)
    assert a.std(ddof=1) == pytest.approx(0.5, rel=0.1)
    first = PreCrashRadar(spec, p, seed=3).step(0)
    assert first[0] == PRECRASH_VALID and first[2] == 0.5 and first[1] != 20.0


def test_noise_differs_from_the_accelerometer_stream():
    from sim.devices.sensors import Accelerometer

    acc = Accelerometer(noise_mps2=1.0, period_ticks=1, seed=5, lsb_mps2=0.0)
    r = PreCrashRadar(PreCrashSpec(sigma_mps=1.0), _pulse(_crash(onset_tick=500, n=600),
                                                          impact_speed_mps=10.0), seed=5)
    z_acc = acc.step(0, 0.0)
    z_pre = r.step(0)[1] - 10.0
    assert z_acc != pytest.approx(z_pre)


def test_reported_speed_is_clipped_to_the_dbc_range():
    p = _pulse(_crash(onset_tick=500, n=600), impact_speed_mps=90.0)
    assert PreCrashRadar(PreCrashSpec(scale=1.3, sigma_mps=0.0), p).step(0)[1] == 100.0
    # a closing speed of 0.09 m/s under 5 m/s of noise: about half the reports would be negative
    low = PreCrashRadar(PreCrashSpec(scale=1e-3, sigma_mps=5.0, lost_after_contact_ms=1e6), p, seed=1)
    v = np.array([low.step(k)[1] for k in range(0, 100 * CYCLE_TICKS, CYCLE_TICKS)])
    assert v.min() == 0.0 and np.count_nonzero(v == 0.0) > 20 and v.max() > 1.0


def test_no_contact_or_no_closing_speed_means_no_target():
    for p in (_pulse(np.zeros(500)), _pulse(_crash(onset_tick=10, n=500), impact_speed_mps=0.0)):
        radar = PreCrashRadar(DEFAULT, p)
        assert radar.contact_tick is None and radar.lost_tick is None
        assert set(_reports(radar, 500).values()) == {(PRECRASH_NO_TARGET, 0.0, 0.0)}


def test_off_reports_nothing():
    radar = PreCrashRadar(OFF, _pulse(_crash(onset_tick=300), impact_speed_mps=15.0))
    assert _reports(radar, 1200) == {}
