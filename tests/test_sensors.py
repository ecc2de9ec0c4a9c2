"""Tests for sim.devices.sensors: the crash sensor's anti-alias filter, sampling, noise and rounding."""

import math

import numpy as np
import pytest
from scipy.signal import freqz, group_delay

from rt.enums import TICK_S, TICKS_PER_S
from rt.errors import InputError
from sim.crash.pulses import parse_pulse
from sim.devices.sensors import AA_CUTOFF_HZ, ACCEL_PERIOD_TICKS, Accelerometer, SensorSet

G0 = 9.80665  # standard gravity (m/s^2), written out: the spike's closed form is checked independently


def raw(cutoff_hz=AA_CUTOFF_HZ, period_ticks=1, **kw) -> Accelerometer:
    """A noise-free, unrounded sensor: its readings are the filter's output on the sampling ticks."""
    return Accelerometer(noise_mps2=0.0, period_ticks=period_ticks, lsb_mps2=0.0, aa_cutoff_hz=cutoff_hz,
                         **kw)


def run(acc: Accelerometer, a_mps2) -> list:
    return [acc.step(k, float(a)) for k, a in enumerate(a_mps2)]


def butterworth_gain(f_hz: float, fc_hz: float) -> float:
    """|H| of a 2-pole Butterworth by the bilinear transform with the cutoff pre-warped: the analog
    response at the warped frequency, 1 / sqrt(1 + (tan(pi f/fs) / tan(pi fc/fs))^4)."""
    x = math.tan(math.pi * f_hz / TICKS_PER_S) / math.tan(math.pi * fc_hz / TICKS_PER_S)
    return 1.0 / math.sqrt(1.0 + x**4)


def test_cutoff_within_what_the_sample_stream_needs():
    # the cutoff lies below the 1 kHz stream's Nyquist frequency, far below the tick's
    sample_hz = TICKS_PER_S / ACCEL_PERIOD_TICKS
    assert sample_hz == 1000.0 and 0 < AA_CUTOFF_HZ < sample_hz / 2


def test_step_response_settles_to_one():
    acc = raw()
    y = run(acc, np.ones(3000))
    assert y[-1] == pytest.approx(1.0, abs=1e-12)
    assert acc.aa_dc_gain == pytest.approx(1.0, abs=1e-12)
    # a 2-pole Butterworth overshoots by 4.3 % (damping 1/sqrt(2)): the filter is really there
    assert max(y) == pytest.approx(1 + math.exp(-math.pi), abs=2e-3)


def measured_gain(acc_factory, f_hz: float, n: int = 4000) -> float:
    """|H(f)| of the running filter: cos and sin inputs; after the transient the outputs are the real
    and imaginary parts of H e^{j w k}, so |H| = |y_cos + j y_sin| at any late tick."""
    k = np.arange(n)
    w = 2 * math.pi * f_hz * TICK_S
    yc = run(acc_factory(), np.cos(w * k))[-1]
    ys = run(acc_factory(), np.sin(w * k))[-1]
    return abs(complex(yc, ys))


@pytest.mark.parametrize("f_hz", [500.0, 100.0, AA_CUTOFF_HZ, 1000.0])
def test_magnitude_against_freqz(f_hz):
    acc = raw()
    b, a = acc.aa_ba
    _, h = freqz(b, a, worN=[f_hz], fs=TICKS_PER_S)
    gain = measured_gain(raw, f_hz)
    assert gain == pytest.approx(abs(h[0]), rel=1e-9)
    assert gain == pytest.approx(butterworth_gain(f_hz, AA_CUTOFF_HZ), rel=1e-9)


def test_nyquist_of_the_sample_stream_is_12_db_down():
    assert 20 * math.log10(measured_gain(raw, 500.0)) <= -12.0
    assert measured_gain(raw, AA_CUTOFF_HZ) == pytest.approx(1 / math.sqrt(2), rel=1e-9)  # -3 dB at fc


def test_group_delay_at_dc():
    acc = raw()
    _, gd_ticks = group_delay(acc.aa_ba, w=[1e-3], fs=TICKS_PER_S)
    assert acc.aa_group_delay_s == pytest.approx(gd_ticks[0] * TICK_S, rel=1e-6)
    # sqrt(2) / omega_c of the 2-pole Butterworth, omega_c pre-warped by the bilinear transform
    omega_c = 2 * TICKS_PER_S * math.tan(math.pi * AA_CUTOFF_HZ / TICKS_PER_S)
    assert acc.aa_group_delay_s == pytest.approx(math.sqrt(2) / omega_c, rel=1e-9)
    # a ramp comes out late by the group delay
    t = np.arange(4000) * TICK_S
    y = run(raw(), 100.0 * t)
    assert t[-1] - y[-1] / 100.0 == pytest.approx(acc.aa_group_delay_s, rel=1e-6)


def sampled_dv(acc: Accelerometer, a_mps2) -> float:
    """Riemann sum of the readings: sum * sample period (s)."""
    return sum(y for y in run(acc, a_mps2) if y is not None) * acc.period_ticks * TICK_S


@pytest.mark.parametrize("phase_ticks", range(ACCEL_PERIOD_TICKS))
def test_hammer_spike_velocity_change_whatever_the_phase(phase_ticks):
    # 50 g, 0.5 ms half-sine starting phase_ticks ticks after a sampling tick
    p = parse_pulse(f"bump:peak_g=50,duration_ms=0.5,delay_ms={10 + phase_ticks * TICK_S * 1e3:.4f}")
    dv = 2 * 50 * G0 * 0.5e-3 / math.pi
    assert -float(np.trapezoid(p.a_mps2, p.t_s)) == pytest.approx(dv, rel=1e-9)
    # the default sensor: DBC period, LSB rounding and clipping on, noise off
    got = -sampled_dv(Accelerometer(noise_mps2=0.0), p.a_mps2)
    assert got == pytest.approx(dv, rel=0.05)


def test_without_the_filter_a_spike_is_seen_by_its_phase():
    # the same spike point-sampled at 1 kHz: missed at some phases, doubled at others
    errors = []
    for ph in range(ACCEL_PERIOD_TICKS):
        p = parse_pulse(f"bump:peak_g=50,duration_ms=0.5,delay_ms={10 + ph * TICK_S * 1e3:.4f}")
        errors.append(-sampled_dv(Accelerometer(noise_mps2=0.0, aa_cutoff_hz=None), p.a_mps2)
                      / (2 * 50 * G0 * 0.5e-3 / math.pi) - 1)
    assert min(errors) == pytest.approx(-1.0) and max(errors) > 0.5


def test_filter_runs_on_ticks_without_a_sample():
    # an impulse on a tick where no sample is due still reaches the next sample
    a = np.zeros(30)
    a[13] = 100.0
    y = run(raw(period_ticks=ACCEL_PERIOD_TICKS), a)
    assert all(v is None for k, v in enumerate(y) if k % ACCEL_PERIOD_TICKS)
    assert y[10] == 0.0 and y[20] > 0.0


@pytest.mark.parametrize("off", [None, 0, 0.0])
def test_no_filter_is_todays_sampler(off):
    rng = np.random.Generator(np.random.PCG64(5))
    a = rng.normal(0.0, 50.0, 200)
    acc = Accelerometer(noise_mps2=0.7, seed=3, aa_cutoff_hz=off)
    assert acc.aa_ba is None and acc.aa_dc_gain == 1.0 and acc.aa_group_delay_s == 0.0
    noise = np.random.Generator(np.random.PCG64(3))
    expected = []
    for k, x in enumerate(a):
        if k % ACCEL_PERIOD_TICKS == 0:
            v = round((x + 0.7 * float(noise.standard_normal())) / 0.05) * 0.05
            expected.append(min(max(v, -1000.0), 1000.0))
    assert [y for y in run(acc, a) if y is not None] == expected


def test_noise_and_seed_follow_the_filter():
    # equal seeds give equal readings; the noise is added after the filter, one draw per sample
    a = parse_pulse("ncap56").a_mps2[:1000]
    first, second = (run(Accelerometer(seed=9), a) for _ in range(2))
    assert first == second
    clean = [y for y in run(raw(period_ticks=ACCEL_PERIOD_TICKS), a) if y is not None]
    noisy = [y for y in first if y is not None]
    noise = np.random.Generator(np.random.PCG64(9)).standard_normal(len(clean))
    assert np.max(np.abs(np.array(noisy) - np.array(clean) - noise)) <= 0.025 + 1e-9  # LSB/2


def test_filter_state_does_not_leak_between_instances():
    spike = parse_pulse("bump:peak_g=50,duration_ms=0.5,delay_ms=1").a_mps2[:200]
    steady = np.full(200, -30.0)
    used = raw()
    run(used, spike)  # leaves its own state ringing
    fresh_after, fresh = raw(), raw()
    assert run(fresh_after, steady) == run(fresh, steady)
    # and the used one, fed the same, differs: it carries its own past
    assert run(used, steady) != run(raw(), steady)


def test_sensor_set_default_has_the_filter():
    s = SensorSet.default(seed=4, accel_noise_mps2=0.5)
    assert s.accel.aa_cutoff_hz == AA_CUTOFF_HZ and s.accel.noise_mps2 == 0.5


def test_readings_are_clipped_to_the_dbc_range():
    y = run(raw(), np.full(3000, 5000.0))
    assert y[-1] == 1000.0


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), 5000.0, 6000, True, "160"])
def test_bad_cutoff(bad):
    with pytest.raises(InputError, match="aa_cutoff_hz") as err:
        Accelerometer(aa_cutoff_hz=bad)
    assert "\n" not in str(err.value)


# ------------------------------------------------------------------------------ transport age


@pytest.mark.parametrize("age", [1, 2, 3, 5])
def test_encoder_reading_arrives_age_ticks_after_its_sample(age):
    from sim.devices.sensors import Encoder

    x = np.linspace(0.0, 0.01, 40)
    fresh, aged = Encoder(1e-5, 2), Encoder(1e-5, 2, age_ticks=age)
    now = [fresh.step(k, float(x[k])) for k in range(len(x))]
    late = [aged.step(k, float(x[k])) for k in range(len(x))]
    assert late[:age] == [None] * age  # nothing has arrived yet
    assert late[age:] == now[:len(x) - age]  # the same readings, age ticks later


def test_accelerometer_age_delays_the_readings_not_the_noise_or_filter():
    a = np.sin(np.linspace(0.0, 6.0, 300)) * 200.0
    fresh, aged = Accelerometer(0.7, 10, seed=3), Accelerometer(0.7, 10, seed=3, age_ticks=2)
    now = [fresh.step(k, float(a[k])) for k in range(len(a))]
    late = [aged.step(k, float(a[k])) for k in range(len(a))]
    assert late[:2] == [None, None] and late[2:] == now[:-2]


def test_sensor_set_for_design_takes_the_design_ages():
    from rt._generated import design_tables
    from rt.config import load_design

    s = load_design(design_tables).sensors
    ss = SensorSet.for_design(s, seed=2)
    assert (ss.encoder.age_ticks, ss.accel.age_ticks) == (s.encoder_age_ticks, s.accel_age_ticks)
    assert s.encoder_age_ticks >= 1  # the shipped schedule's BeltEncoder WCRT exceeds one tick


@pytest.mark.parametrize("bad", [-1, 101, 1.0, True, "2"])
def test_bad_age(bad):
    from sim.devices.sensors import Encoder

    for make in (lambda: Encoder(age_ticks=bad), lambda: Accelerometer(age_ticks=bad)):
        with pytest.raises(InputError, match="age_ticks") as err:
            make()
        assert "\n" not in str(err.value)
