"""The parametric pulses: the crash shapes, the misuse bump and rough road (``shape:key=value,...``).

Each shape has a closed-form integral, so a crash's amplitude makes the integral exactly the stated
delta-v (rebound included) and each sample is the shape's average over its grid cell (the grid
integral is exact too); the bump is a half-sine of a stated peak; rough road is band-limited
Gaussian noise with no net velocity change. The keys, ranges and defaults of every shape are stated
by ``sim.crash.pulses.parse_pulse``.
"""

from __future__ import annotations

import math

import numpy as np

from rt.errors import InputError
from sim.common.constants import G0  # standard gravity, m/s^2 (g figures)
from sim.crash.pulse_grid import KPH, MAX_ABS_ACCEL_MPS2, default_grid, describe

__all__ = ["BUMP_DURATION_MS", "CRASH_SHAPES", "MAX_REBOUND_PCT", "MAX_ROUGHROAD_RMS_G", "MISUSE_SHAPES",
           "PARAMETRIC_SHAPES", "ROUGHROAD_ORDER", "parametric"]

#: grid (s), acceleration (m/s^2), description, impact speed (m/s): a Pulse's fields after its name
Samples = tuple[np.ndarray, np.ndarray, str, float]

#: crash shapes: ``dv_kph`` (impact speed) and ``duration_ms`` required
CRASH_SHAPES: tuple[str, ...] = ("halfsine", "haversine", "triangle", "trapezoid", "bislope", "square",
                                 "twopeak")
#: misuse shapes (must not fire): a short half-sine bump of a stated peak, and rough-road noise
MISUSE_SHAPES: tuple[str, ...] = ("bump", "roughroad")
PARAMETRIC_SHAPES: tuple[str, ...] = CRASH_SHAPES + MISUSE_SHAPES

# keys per shape; a crash shape also takes dv_kph, duration_ms (required), delay_ms and rebound_pct
_CRASH_KEYS = ("dv_kph", "duration_ms", "delay_ms", "rebound_pct")
_SHAPE_KEYS: dict[str, tuple[str, ...]] = {
    "halfsine": (), "haversine": (), "square": (),
    "triangle": ("peak_ms",), "trapezoid": ("rise_ms",), "bislope": ("t1_ms", "ratio"),
    "twopeak": ("ratio", "split_pct"),
    "bump": ("peak_g", "duration_ms", "delay_ms"),
    "roughroad": ("rms_g", "band_hz", "duration_ms", "delay_ms", "seed"),
}
MAX_REBOUND_PCT = 50.0  # cars rebound at 5-20 % of the impact speed; beyond 50 % is a typo
BUMP_DURATION_MS = (0.1, 100.0)  # a hammer blow lasts ~0.5 ms; a long bump is a crash shape's job
MAX_ROUGHROAD_RMS_G = 20.0  # Gaussian peaks reach ~5 rms: beyond 20 g rms the 200 g cap is hit
ROUGHROAD_ORDER = 4  # Butterworth order of the rough-road band limit (-24 dB/octave above band_hz)


def _haversine_integral(tau, L: float):
    """Integral from 0 to tau (within [0, L]) of sin^2(pi t / L)."""
    return tau / 2 - L / (4 * np.pi) * np.sin(2 * np.pi * tau / L)


def _antiderivative(shape: str, tau: np.ndarray, T: float, k: dict[str, float]) -> np.ndarray:
    """Integral from 0 to tau (already clipped to [0, T]) of the unit shape (first level 1)."""
    if shape == "square":
        return tau
    if shape in ("halfsine", "bump"):
        return T / np.pi * (1 - np.cos(np.pi * tau / T))
    if shape == "haversine":
        return _haversine_integral(tau, T)
    if shape == "triangle":
        p = k["peak_ms"] * 1e-3
        return np.where(tau <= p, tau**2 / (2 * p), p / 2 + ((T - p) ** 2 - (T - tau) ** 2) / (2 * (T - p)))
    if shape == "trapezoid":
        r = k["rise_ms"] * 1e-3
        return np.where(tau < r, tau**2 / (2 * r),
                        np.where(tau <= T - r, tau - r / 2, (T - r) - (T - tau) ** 2 / (2 * r)))
    if shape == "twopeak":
        s = k["split_pct"] / 100 * T
        return (_haversine_integral(np.minimum(tau, s), s)
                + k["ratio"] * _haversine_integral(np.clip(tau - s, 0.0, T - s), T - s))
    t1, rho = k["t1_ms"] * 1e-3, k["ratio"]  # bislope
    return np.where(tau <= t1, tau, t1 + rho * (tau - t1))


def _shape_area_peak(shape: str, duration_s: float, k: dict[str, float]) -> tuple[float, float]:
    """Closed-form integral and peak of the unit shape: amplitude = dv / area, peak = amplitude * peak.

    Half-sine sin(pi t/T): 2T/pi. Haversine sin^2(pi t/T): T/2. Triangle: T/2. Trapezoid with
    rise = fall = r: T - r. Square: T. Bi-slope (levels 1 then ratio from t1): t1 + ratio (T - t1).
    Two-peak (haversine humps of heights 1 on [0, s] and ratio on [s, T]): s/2 + ratio (T - s)/2.
    """
    T = duration_s
    area = {"square": T, "halfsine": 2 * T / np.pi, "haversine": T / 2, "triangle": T / 2}.get(shape)
    if shape == "trapezoid":
        area = T - k["rise_ms"] * 1e-3
    elif shape == "bislope":
        area = k["t1_ms"] * 1e-3 + k["ratio"] * (T - k["t1_ms"] * 1e-3)
    elif shape == "twopeak":
        s = k["split_pct"] / 100 * T
        area = s / 2 + k["ratio"] * (T - s) / 2
    return float(area), (max(1.0, k["ratio"]) if shape in ("bislope", "twopeak") else 1.0)


def _read_keys(spec: str, shape: str, allowed: tuple[str, ...], bad) -> dict[str, float]:
    """The ``key=value`` items of a spec as floats: allowed keys, each once, finite and >= 0."""
    k: dict[str, float] = {}
    for item in spec.split(":", 1)[1].split(","):
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise bad(f"item {item.strip()!r} is not key=value")
        if key not in allowed:
            raise bad(f"unknown key {key!r} for {shape} (allowed: {', '.join(allowed)})")
        if key in k:
            raise bad(f"{key} given twice")
        try:
            value = float(text.strip())
        except ValueError:
            raise bad(f"{key} is not a number") from None
        if not math.isfinite(value):
            raise bad(f"{key} is not finite")
        if value < 0:
            raise bad(f"{key} is negative")
        k[key] = value
    return k


def _check_timing(k: dict[str, float], lo_ms: float, hi_ms: float, bad) -> tuple[float, float]:
    """Duration and delay (s) of a parametric pulse, range-checked."""
    T_ms = k["duration_ms"]
    if not lo_ms <= T_ms <= hi_ms:
        raise bad(f"duration_ms={T_ms:g} outside {lo_ms:g}..{hi_ms:g} ms")
    delay_ms = k.setdefault("delay_ms", 0.0)
    if delay_ms > 1000.0:
        raise bad(f"delay_ms={delay_ms:g} above 1000 ms")
    return T_ms * 1e-3, delay_ms * 1e-3


def _cell_averages(shape: str, t: np.ndarray, dt_s: float, delay_s: float, T_s: float,
                   k: dict[str, float]) -> np.ndarray:
    """The unit shape averaged over each grid cell [t - dt/2, t + dt/2] (half cell [0, dt/2] at t = 0).

    Steps that fall between grid points then keep the trapezoid integral exact (the half cell at
    t = 0 is counted with half weight by the trapezoid rule); smooth shapes differ from point samples
    by O(dt^2).
    """
    lo = np.concatenate(([0.0], t[1:] - dt_s / 2))
    hi = t + dt_s / 2

    def G(x):
        return _antiderivative(shape, np.clip(x - delay_s, 0.0, T_s), T_s, k)

    return (G(hi) - G(lo)) / (hi - lo)


def parametric(spec: str, shape: str, dt_s: float) -> Samples:
    """The pulse of the parametric ``spec`` (``shape:key=value,...``, ``shape`` in
    :data:`PARAMETRIC_SHAPES`, its keys as ``sim.crash.pulses.parse_pulse`` states them) on a grid of
    step ``dt_s`` (s).

    Returns
    -------
    t_s, a_mps2, description, impact_speed_mps
        The arguments of ``sim.crash.pulses.Pulse`` after its name: grid (s), acceleration (m/s^2),
        description and closing speed at contact (m/s).

    Raises
    ------
    InputError
        One line naming the spec and the bad key or value.
    """
    def bad(msg: str) -> InputError:
        return InputError(f"pulse spec {spec!r}: {msg}")

    allowed = _SHAPE_KEYS[shape] if shape in MISUSE_SHAPES else _CRASH_KEYS + _SHAPE_KEYS[shape]
    k = _read_keys(spec, shape, allowed, bad)
    if shape == "bump":
        return _bump(k, dt_s, bad)
    if shape == "roughroad":
        return _roughroad(k, dt_s, bad)
    return _crash(shape, k, dt_s, bad)


def _crash(shape: str, k: dict[str, float], dt_s: float, bad) -> Samples:
    for key in ("dv_kph", "duration_ms"):
        if key not in k:
            raise bad(f"missing required key {key}")
    T_ms = k["duration_ms"]
    if k["dv_kph"] <= 0:
        raise bad("dv_kph must be positive")
    T, delay = _check_timing(k, 5.0, 1000.0, bad)
    rebound = k.setdefault("rebound_pct", 0.0)
    if rebound > MAX_REBOUND_PCT:
        raise bad(f"rebound_pct={rebound:g} above {MAX_REBOUND_PCT:g} %")
    k.setdefault("peak_ms", T_ms / 2)
    k.setdefault("rise_ms", T_ms / 4)
    k.setdefault("t1_ms", T_ms / 2)
    k.setdefault("split_pct", 40.0)
    k.setdefault("ratio", 1.5 if shape == "twopeak" else 2.0)
    if shape == "triangle" and not 0 < k["peak_ms"] < T_ms:
        raise bad("peak_ms must be within (0, duration_ms)")
    if shape == "trapezoid" and not 0 < k["rise_ms"] <= T_ms / 2:
        raise bad("rise_ms must be within (0, duration_ms/2]")
    if shape == "bislope" and not (0 < k["t1_ms"] < T_ms and 0.01 <= k["ratio"] <= 100):
        raise bad("t1_ms must be within (0, duration_ms) and ratio within 0.01..100")
    if shape == "twopeak" and not 10.0 <= k["split_pct"] <= 90.0:
        raise bad(f"split_pct={k['split_pct']:g} outside 10..90 %")
    if shape == "twopeak" and not 0.1 <= k["ratio"] <= 10.0:
        raise bad(f"ratio={k['ratio']:g} outside 0.1..10")

    v0 = k["dv_kph"] * KPH  # the impact (closing) speed; the rebound adds to the velocity change
    dv = v0 * (1 + rebound / 100)
    area, unit_peak = _shape_area_peak(shape, T, k)
    amp = dv / area  # closed form: the integral of the continuous pulse is exactly -dv
    if amp * unit_peak > MAX_ABS_ACCEL_MPS2:
        raise bad(f"peak {amp * unit_peak / G0:.0f} g exceeds 200 g (implausible vehicle pulse)")
    t = default_grid(delay + T, dt_s)
    a = -amp * _cell_averages(shape, t, dt_s, delay, T, k)
    desc = describe(f"parametric {shape}", t, a, T)
    if rebound:
        desc += f", impact {k['dv_kph']:.1f} km/h, rebound {rebound:g} %"
    return t, a, desc, v0


def _bump(k: dict[str, float], dt_s: float, bad) -> Samples:
    """A half-sine deceleration of a stated peak and length (road bump, pothole, hammer blow)."""
    for key in ("peak_g", "duration_ms"):
        if key not in k:
            raise bad(f"missing required key {key}")
    peak_g = k["peak_g"]
    if peak_g <= 0:
        raise bad("peak_g must be positive")
    if peak_g * G0 > MAX_ABS_ACCEL_MPS2:
        raise bad(f"peak_g={peak_g:g} exceeds 200 g (implausible vehicle pulse)")
    T, delay = _check_timing(k, *BUMP_DURATION_MS, bad)
    t = default_grid(delay + T, dt_s)
    a = -peak_g * G0 * _cell_averages("bump", t, dt_s, delay, T, k)
    dv = 2 * peak_g * G0 * T / np.pi  # closed-form integral of the half-sine
    desc = (f"parametric bump (misuse): half-sine peak {peak_g:.1f} g, duration {T * 1e3:.2f} ms, "
            f"delta-v {dv / KPH:.2f} km/h")
    return t, a, desc, float(dv)


def _roughroad(k: dict[str, float], dt_s: float, bad) -> Samples:
    """Band-limited Gaussian noise with no net velocity change (rough road)."""
    k.setdefault("duration_ms", 200.0)
    rms_g, band_hz, seed = k.get("rms_g", 1.0), k.get("band_hz", 100.0), k.get("seed", 1.0)
    if not 0 < rms_g <= MAX_ROUGHROAD_RMS_G:
        raise bad(f"rms_g={rms_g:g} must be within (0, {MAX_ROUGHROAD_RMS_G:g}] g")
    if not seed.is_integer() or seed >= 2**63:
        raise bad(f"seed={seed:g} must be an integer >= 0")
    T, delay = _check_timing(k, 5.0, 1000.0, bad)
    nyquist_hz = 0.5 / dt_s
    if not band_hz < nyquist_hz:
        raise bad(f"band_hz={band_hz:g} must be below the grid's Nyquist frequency {nyquist_hz:g} Hz")
    if band_hz < 10.0 or band_hz * T < 2.0:
        raise bad(f"band_hz={band_hz:g} must be >= 10 Hz and span at least 2 cycles of duration_ms")
    # the window: the n samples at delay < t <= delay + T, so never sample 0 (its half trapezoid
    # weight would break the zero integral); the grid runs on with zeros after it
    i0 = int(round(delay / dt_s)) + 1
    n = int(round(T / dt_s))
    t = default_grid((i0 + n) * dt_s, dt_s)
    # a lead-in of 10 / band_hz (some 40 time constants of the slowest pole) so the filter's start-up
    # transient is gone when the window begins: the noise is stationary over the window
    lead = int(math.ceil(10.0 / (band_hz * dt_s)))
    from scipy.signal import butter, sosfilt  # here: only a rough-road pulse pays for the import

    rng = np.random.Generator(np.random.PCG64(int(seed)))
    sos = butter(ROUGHROAD_ORDER, band_hz, fs=1.0 / dt_s, output="sos")
    w = sosfilt(sos, rng.standard_normal(lead + n))[lead:]
    w -= w.mean()  # no net velocity change over the window
    w *= rms_g * G0 / math.sqrt(float(np.mean(w * w)))  # exactly rms_g over the window
    if np.max(np.abs(w)) > MAX_ABS_ACCEL_MPS2:
        raise bad("a noise sample exceeds 200 g (lower rms_g)")
    a = np.zeros_like(t)
    a[i0:i0 + n] = w
    desc = (f"parametric roughroad (misuse): Gaussian noise {rms_g:.2f} g rms up to {band_hz:g} Hz "
            f"over {T * 1e3:.1f} ms (seed {int(seed)}), no net velocity change, "
            f"peak |a| {np.max(np.abs(w)) / G0:.1f} g")
    return t, a, desc, 0.0

