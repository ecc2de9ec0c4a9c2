"""Crash pulses: vehicle x acceleration on the 100 us simulation grid.

Sign and units follow the README: SI units, ``a_mps2`` is the vehicle x acceleration (SAE J211, x
forward), **negative in a frontal crash**; time 0 is the start of the pulse.

A pulse is given to :func:`parse_pulse` as one string:

* a built-in name (table below);
* a parametric spec ``shape:key=value,...`` with ``shape`` in :data:`PARAMETRIC_SHAPES`: the crash
  shapes :data:`CRASH_SHAPES` (``dv_kph``, ``duration_ms``, ...) and the misuse shapes
  :data:`MISUSE_SHAPES` (``bump``, ``roughroad``: events that must not fire a restraint);
* the path of a CSV file (``.csv``) or of an ISO-MME channel file (any other name, read by content).

Every pulse states :attr:`Pulse.impact_speed_mps`, the closing speed at contact (m/s): the barrier
speed of a built-in, ``dv_kph / 3.6`` of a parametric crash (its delta-v adds the rebound), the
net velocity drop of a misuse shape (0 for rough road), and for a file the velocity drop to the
minimum velocity (an upper bound when the file rebounds).

Built-in pulses are **synthetic** (no test data is copied): each is a sum of three haversine humps
(``sin^2``, so the pulse is 0 with zero slope at t = 0 and at its end) that stand for the early crush of
bumper and rails, the main structure, and the engine block reaching the firewall. The amplitudes are
scaled so that the integral is exactly the stated delta-v, which includes the rebound (the barrier
speed plus the rebound speed). Figures below are those of the generated arrays (a test checks them):

==========  ===========================================  =========  ========  ======  ========
name        stands for                                   delta-v    duration  peak    te
==========  ===========================================  =========  ========  ======  ========
``ncap56``  56 km/h full-width rigid barrier, small car  62.0 km/h  78 ms     42.1 g  78.0 ms
``odb64``   64 km/h offset deformable barrier (softer)   68.0 km/h  120 ms    32.8 g  120.0 ms
``fw50``    50 km/h full-width rigid barrier, small car  55.0 km/h  70 ms     41.0 g  70.0 ms
==========  ===========================================  =========  ========  ======  ========

The built-ins are never positive, so the vehicle velocity has its minimum (te) at the pulse end.
They were tuned into typical ranges that are engineering estimates, not figures of a named test:
Euro NCAP ODB 64 km/h, delta-v 66-72 km/h incl. rebound, 100-130 ms, peak 30-45 g; full width 56 km/h
(US NCAP), delta-v 60-66 km/h, 70-90 ms, peak 40-60 g.

Two catalogues of parametric specs (plain dicts name -> spec) hold the cases a crash-agnostic
firmware is judged on:

* :data:`EVALUATION_PULSES`: 17 crashes of 30-64 km/h that the one design was not tuned on (half-sine,
  haversine, bi-slope with a soft-stiff or stiff-soft front, two-peak offset-like), with and without
  a rebound of 10-15 %; the durations are engineering estimates for the speed and the front
  (30 km/h 100-110 ms; 64 km/h 125 ms for a soft front, 75 ms for a stiff one).
* :data:`MISUSE_PULSES`: events that must not fire, as restraint ECUs are tested for misuse (the
  figures are those of common misuse-test practice, engineering estimates rather than one named
  standard): road bumps, potholes and curb strikes are a few g for a few ms; a hammer blow on the
  sensor or a door slam is tens of g for under 1 ms; low-speed impacts below about 12-16 km/h must
  not fire a restraint; rough road is band-limited noise of about 1 g rms (peaks near 3 g).

Files are read by ``rt.files`` (regular files only, at most 64 MiB; CSV in UTF-8 with or without BOM,
ISO-MME also in the ISO-8859-1 its standard allows).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from rt.enums import TICK_S
from rt.errors import InputError
from rt.files import MAX_CSV_BYTES, MAX_MME_BYTES, decode_text, read_bytes
from sim.common.constants import G0  # standard gravity, m/s^2 (for g figures and g-unit files)
from sim.common.files import parse_number, read_series_csv

DT_S = TICK_S  # the grid of the firmware and the simulation
KPH = 1.0 / 3.6  # m/s per km/h
MIN_GRID_END_S = 0.2  # every pulse grid covers at least 0.2 s ...
PAD_S = 0.01  # ... and at least 10 ms of zeros after the pulse
MAX_GRID_SAMPLES = 20_000_000  # refuse grids that would not fit a sane amount of memory
MAX_ABS_ACCEL_MPS2 = 2000.0  # 200 g: beyond this a vehicle pulse is implausible (unit mix-up)
MAX_FILE_END_S = 2.0  # imported data may span at most 2 s
MAX_FILE_STEP_S = 2e-3  # imported data must be sampled at 500 Hz or faster
MIN_FILE_SAMPLES = 10
T_TOL_S = 1e-9  # time round-off tolerance for imported files

# name -> (stands for, barrier (impact) speed km/h, delta-v km/h incl. rebound,
#          humps as (start s, end s, relative amplitude), nominal duration ms, nominal peak g).
# The nominal figures are checked against the arrays.
_BUILTINS: dict[str, tuple[str, float, float, tuple[tuple[float, float, float], ...], float, float]] = {
    "ncap56": ("56 km/h full-width rigid barrier, small car", 56.0, 62.0,
               ((0.0, 0.026, 0.5), (0.010, 0.054, 1.0), (0.034, 0.078, 0.6)), 78.0, 42.1),
    "odb64": ("64 km/h offset deformable barrier, softer rise", 64.0, 68.0,
              ((0.0, 0.045, 0.3), (0.020, 0.085, 1.0), (0.055, 0.120, 0.6)), 120.0, 32.8),
    "fw50": ("50 km/h full-width rigid barrier, small car", 50.0, 55.0,
             ((0.0, 0.024, 0.5), (0.008, 0.048, 1.0), (0.030, 0.070, 0.6)), 70.0, 41.0),
}

BUILTIN_PULSES: dict[str, str] = {
    name: (f"synthetic {what} (sum of 3 haversine humps): delta-v {dv:.1f} km/h incl. rebound, "
           f"duration {dur:.0f} ms, peak {pk:.1f} g")
    for name, (what, _, dv, _, dur, pk) in _BUILTINS.items()
}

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

# Crashes the one design was not tuned on (issue 11): 30-64 km/h, four families, with and without a
# rebound of 10-15 %. Durations are engineering estimates for the speed and the front: 30 km/h
# 100-110 ms; soft fronts and offset-like two-peak pulses 110-125 ms; stiff (full-width, short
# crush) fronts 75-85 ms. Bi-slope "soft" is soft-stiff (a compliant front then the stiffer
# structure, ratio > 1), "stiff" is stiff-soft (rails first, then a softer collapse, ratio < 1).
# The two-peak pulses stand for an offset impact: rail and crash box, a dip, then the engine block
# and the firewall (second peak 1.3-1.5 x the first).
EVALUATION_PULSES: dict[str, str] = {
    "hs30": "halfsine:dv_kph=30,duration_ms=100",
    "hv30_rb": "haversine:dv_kph=30,duration_ms=110,rebound_pct=10",
    "hs40_rb": "halfsine:dv_kph=40,duration_ms=100,rebound_pct=12",
    "bs40_soft": "bislope:dv_kph=40,duration_ms=105,t1_ms=40,ratio=2.5",
    "tp40_offset": "twopeak:dv_kph=40,duration_ms=115,ratio=1.5,split_pct=40",
    "hv48": "haversine:dv_kph=48,duration_ms=100",
    "hv48_rb": "haversine:dv_kph=48,duration_ms=100,rebound_pct=15",
    "bs48_stiff": "bislope:dv_kph=48,duration_ms=85,t1_ms=30,ratio=0.4",
    "tp48_offset_rb": "twopeak:dv_kph=48,duration_ms=115,ratio=1.4,split_pct=40,rebound_pct=10",
    "hs56": "halfsine:dv_kph=56,duration_ms=95",
    "bs56_stiff_rb": "bislope:dv_kph=56,duration_ms=80,t1_ms=25,ratio=0.45,rebound_pct=12",
    "bs56_soft_rb": "bislope:dv_kph=56,duration_ms=110,t1_ms=45,ratio=2.5,rebound_pct=10",
    "tp56_offset": "twopeak:dv_kph=56,duration_ms=120,ratio=1.3,split_pct=45",
    "hs64_stiff_rb": "halfsine:dv_kph=64,duration_ms=75,rebound_pct=12",
    "hv64_soft": "haversine:dv_kph=64,duration_ms=125",
    "bs64_stiff": "bislope:dv_kph=64,duration_ms=75,t1_ms=25,ratio=0.5",
    "tp64_offset_rb": "twopeak:dv_kph=64,duration_ms=125,ratio=1.5,split_pct=40,rebound_pct=15",
}

# Events that must not fire (restraint-ECU misuse testing practice; engineering estimates, not the
# figures of one named standard). All decelerate (negative), the worst sign for a frontal detector.
# The short events start 10 ms into the run: the firmware has settled in standby, and a spike a few
# cells long does not begin in the grid's first cell (a half cell, which a sampler reads as a full one).
MISUSE_PULSES: dict[str, str] = {
    # road bumps, potholes and curb strikes: a few g for a few ms (2-10 g, 1-5 ms)
    "bump_2g_5ms": "bump:peak_g=2,duration_ms=5,delay_ms=10",
    "bump_5g_3ms": "bump:peak_g=5,duration_ms=3,delay_ms=10",
    "bump_10g_1ms": "bump:peak_g=10,duration_ms=1,delay_ms=10",
    "bump_10g_5ms": "bump:peak_g=10,duration_ms=5,delay_ms=10",
    # a hammer blow on the sensor or a door slam: tens of g for under 1 ms (50 g, 0.5 ms)
    "hammer_50g": "bump:peak_g=50,duration_ms=0.5,delay_ms=10",
    # low-speed (parking) impacts: below 12-16 km/h a restraint must not fire. 120 ms: a bumper and
    # crash box that act as a spring have a contact time that does not depend on speed, and low-speed
    # barrier impacts last about 100-150 ms; the haversine then peaks at 2.4 g (5 km/h) and 3.8 g
    # (8 km/h) with a stroke of v T / 2 = 0.08 m and 0.13 m.
    "parking_5kph": "haversine:dv_kph=5,duration_ms=120",
    "parking_8kph": "haversine:dv_kph=8,duration_ms=120",
    # rough road: 1 g rms up to 100 Hz over 0.2 s (peaks near +-3 g); two noise draws
    "roughroad_s1": "roughroad:rms_g=1,band_hz=100,duration_ms=200,seed=1",
    "roughroad_s2": "roughroad:rms_g=1,band_hz=100,duration_ms=200,seed=2",
}


@dataclass(frozen=True, eq=False)  # eq=False: arrays have no single truth value; identity compare
class Pulse:
    """A crash pulse on a uniform grid.

    Attributes
    ----------
    name : str
        Built-in name, parametric spec or file path.
    t_s : ndarray
        Uniform time grid from 0.0 (s), float64, read-only.
    a_mps2 : ndarray
        Vehicle x acceleration on that grid (m/s^2), negative in a frontal crash, read-only.
    description : str
        One line: synthetic/parametric/imported, delta-v, duration, peak.
    impact_speed_mps : float, optional
        Closing speed at contact (m/s), >= 0; > 0 for a crash. Built-ins: the barrier speed (their
        delta-v adds the rebound); parametric crashes: ``dv_kph / 3.6``; misuse shapes: their net
        velocity drop (0 for rough road). Not given (None): the velocity drop to the minimum velocity,
        ``max(0, -delta_v_mps)``, which is an upper bound when the pulse rebounds (imported files).
    """

    name: str
    t_s: np.ndarray
    a_mps2: np.ndarray
    description: str
    impact_speed_mps: float | None = None

    def __post_init__(self):
        t = np.array(self.t_s, dtype=np.float64)
        a = np.array(self.a_mps2, dtype=np.float64)
        if t.ndim != 1 or a.shape != t.shape or t.size < 2:
            raise InputError(f"pulse {self.name!r}: t_s and a_mps2 must be 1-D of equal length >= 2")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
            raise InputError(f"pulse {self.name!r}: t_s and a_mps2 must be finite")
        dt = t[1] - t[0]
        if t[0] != 0.0 or dt <= 0 or np.max(np.abs(np.diff(t) - dt)) > 1e-9 * max(1.0, t[-1]):
            raise InputError(f"pulse {self.name!r}: t_s must be a uniform grid starting at 0")
        t.flags.writeable = False
        a.flags.writeable = False
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "a_mps2", a)
        v0 = self.impact_speed_mps
        if v0 is None:
            v0 = max(0.0, -self.delta_v_mps)
        elif isinstance(v0, bool) or not isinstance(v0, int | float) or not (math.isfinite(v0) and v0 >= 0):
            raise InputError(f"pulse {self.name!r}: impact_speed_mps must be a finite number >= 0, "
                             f"got {v0!r}")
        object.__setattr__(self, "impact_speed_mps", float(v0))

    @property
    def dt_s(self) -> float:
        """Grid step (s)."""
        return float(self.t_s[1] - self.t_s[0])

    @property
    def v_mps(self) -> np.ndarray:
        """Vehicle velocity change from t = 0 (m/s), cumulative trapezoid; negative in a crash."""
        inc = 0.5 * self.dt_s * (self.a_mps2[1:] + self.a_mps2[:-1])
        return np.concatenate(([0.0], np.cumsum(inc)))

    @property
    def te_s(self) -> float:
        """Time of the minimum of :attr:`v_mps` (s), first occurrence."""
        return float(self.t_s[int(np.argmin(self.v_mps))])

    @property
    def delta_v_mps(self) -> float:
        """Velocity change at :attr:`te_s` (m/s), negative in a crash."""
        return float(np.min(self.v_mps))

    @property
    def peak_mps2(self) -> float:
        """Most negative acceleration (m/s^2)."""
        return float(np.min(self.a_mps2))

    def accel_at(self, t_s: float) -> float:
        """Acceleration at ``t_s`` (m/s^2) by linear interpolation; 0 outside [0, t_end]."""
        return float(np.interp(t_s, self.t_s, self.a_mps2, left=0.0, right=0.0))

    def with_duration(self, t_end_s: float) -> Pulse:
        """The same pulse on a grid from 0 to ``t_end_s`` (s): zero-padded or truncated."""
        n = _grid_samples(t_end_s, self.dt_s, f"pulse {self.name!r}")
        a = np.zeros(n)
        m = min(n, self.a_mps2.size)
        a[:m] = self.a_mps2[:m]
        return Pulse(self.name, np.arange(n) * self.dt_s, a, self.description, self.impact_speed_mps)


def parse_pulse(spec: str, *, dt_s: float = DT_S, t_end_s: float | None = None) -> Pulse:
    """Make a pulse from a built-in name, a parametric spec or a file path.

    Parameters
    ----------
    spec : str
        ``ncap56`` | ``halfsine:dv_kph=56,duration_ms=90`` | ``path/to/pulse.csv`` | ISO-MME channel path
        | a name of :data:`EVALUATION_PULSES` or :data:`MISUSE_PULSES` (``hs30``, ``hammer_50g``...).

        Crash shapes (:data:`CRASH_SHAPES`): ``dv_kph`` (> 0, the impact (closing) speed) and
        ``duration_ms`` (5..1000) are required; ``delay_ms`` (>= 0, default 0) and ``rebound_pct``
        (0..50, default 0: the vehicle rebounds at that % of its impact speed, so the velocity change
        is ``dv_kph * (1 + rebound_pct/100)``) are optional. ``triangle`` takes ``peak_ms`` (apex
        time, 0 < peak_ms < duration, default duration/2), ``trapezoid`` takes ``rise_ms`` (rise =
        fall time, 0 < rise_ms <= duration/2, default duration/4), ``bislope`` (two-step) takes
        ``t1_ms`` (end of the first level, default duration/2) and ``ratio`` (second level / first
        level, 0.01..100, default 2: a soft front followed by a stiffer structure), ``twopeak``
        (offset-like: two haversine humps, the first on [0, split], the second on [split, duration])
        takes ``split_pct`` (where the first hump ends and the second starts, % of the duration,
        10..90, default 40) and ``ratio`` (second peak / first peak, 0.1..10, default 1.5: the
        engine block and firewall after the rails). The amplitude is the closed form that makes the
        integral exactly -dv (1 + rebound) (half-sine A = pi dv/(2T), haversine and triangle 2 dv/T,
        trapezoid dv/(T - rise), square dv/T, bi-slope first level dv/(t1 + ratio (T - t1)),
        two-peak first peak 2 dv/(s + ratio (T - s))); each sample is the pulse's average over its
        100 us cell, so the grid integral is exact too (te lies within 1.5 steps after the end).
        Peaks above 200 g are rejected as implausible. A 5-8 km/h parking impact is an ordinary
        ``haversine:dv_kph=8,duration_ms=120`` (see :data:`MISUSE_PULSES` for the duration).

        Misuse shapes (:data:`MISUSE_SHAPES`, no ``dv_kph``): ``bump:peak_g=..,duration_ms=..`` is
        a half-sine deceleration of that peak (0 < peak_g <= 200) and length (0.1..100 ms; a road
        bump or pothole 2-10 g for 1-5 ms, a hammer blow or door slam 50 g for 0.5 ms), optional
        ``delay_ms``; its velocity change is 2 peak T / pi. ``roughroad`` is band-limited Gaussian
        noise: white noise (numpy PCG64, ``seed``, integer >= 0, default 1) through a
        Butterworth low-pass of order 4 at ``band_hz`` (default 100; >= 10 Hz, below the grid's
        Nyquist frequency and at least 2 cycles of the window), mean removed (no net velocity change) and
        scaled to exactly ``rms_g`` (default 1, at most 20) over the window of ``duration_ms``
        (5..1000, default 200) after ``delay_ms`` (the samples at delay < t <= delay + duration);
        equal seeds give equal pulses on equal grids.

        Files: ``.csv`` (header with ``time_s`` and ``accel_mps2``, extra columns ignored) or, for any
        other name, an ISO-MME channel file (unit m/s^2 or g). Time is kept as given: strictly
        increasing, first sample at t <= 0 (earlier samples only serve the interpolation at 0),
        last at most 2 s, steps at most 2 ms, at least 10 samples at t >= 0, |a| <= 200 g, and the
        velocity change must be negative. The data are linearly interpolated onto the grid and 0
        after the last sample.
    dt_s : float
        Grid step (s), 1e-6..1e-3.
    t_end_s : float, optional
        Grid end (s), padding with zeros or truncating. Default: at least 0.2 s and at least 10 ms
        past the end of the pulse (the end of the data for files).

    Raises
    ------
    InputError
        For every bad spec, file or value; the message is one line naming the problem.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise InputError(f"pulse spec {spec!r}: empty")
    if not (isinstance(dt_s, int | float) and math.isfinite(dt_s) and 1e-6 <= dt_s <= 1e-3):
        raise InputError(f"pulse {spec!r}: grid step dt_s={dt_s!r} must be within 1e-6..1e-3 s")
    spec = spec.strip()
    # a catalogue name stands for its spec (the spec is the pulse's name, so outputs show the shape)
    spec = EVALUATION_PULSES.get(spec, MISUSE_PULSES.get(spec, spec))
    head = spec.split(":", 1)[0].strip().lower()
    if spec in _BUILTINS:
        pulse = _builtin(spec, dt_s)
    elif ":" in spec and head in PARAMETRIC_SHAPES:
        pulse = _parametric(spec, head, dt_s)
    elif os.path.exists(spec):
        pulse = _from_file(spec, dt_s)
    elif spec.lower().endswith(".csv") or "/" in spec or os.sep in spec:
        raise InputError(f"pulse file {spec!r}: no such file")
    else:
        raise InputError(
            f"unknown pulse {spec!r}: expected one of {', '.join(_BUILTINS)}, a catalogue name "
            f"(sim.crash.pulses.EVALUATION_PULSES, MISUSE_PULSES), a parametric spec "
            f"shape:dv_kph=..,duration_ms=.. with shape in {', '.join(PARAMETRIC_SHAPES)}, "
            "or a CSV/ISO-MME file")
    return pulse if t_end_s is None else pulse.with_duration(t_end_s)


# ---------------------------------------------------------------------------------------------- grid

def _grid_samples(t_end_s, dt_s: float, where: str) -> int:
    if not (isinstance(t_end_s, int | float) and math.isfinite(t_end_s) and t_end_s >= dt_s):
        raise InputError(f"{where}: grid end t_end_s={t_end_s!r} must be a number >= one step")
    n = int(round(t_end_s / dt_s)) + 1
    if n > MAX_GRID_SAMPLES:
        raise InputError(f"{where}: grid end {t_end_s} s gives more than {MAX_GRID_SAMPLES} samples")
    return n


def _default_grid(end_s: float, dt_s: float) -> np.ndarray:
    """Grid from 0 covering ``end_s`` plus padding and at least 0.2 s (multiples of dt, not a cumsum)."""
    n = int(math.ceil(max(MIN_GRID_END_S, end_s + PAD_S) / dt_s - 1e-9)) + 1
    return np.arange(n) * dt_s


def _describe(kind: str, p: Pulse, duration_s: float | None = None) -> str:
    dur = "" if duration_s is None else f", duration {duration_s * 1e3:.1f} ms"
    return (f"{kind}: delta-v {-p.delta_v_mps / KPH:.1f} km/h at te {p.te_s * 1e3:.1f} ms{dur}, "
            f"peak {-p.peak_mps2 / G0:.1f} g")


# ------------------------------------------------------------------------------------------ built-in

def _builtin(name: str, dt_s: float) -> Pulse:
    _, v0_kph, dv_kph, humps, _, _ = _BUILTINS[name]
    t = _default_grid(max(h[1] for h in humps), dt_s)
    a = np.zeros_like(t)
    for t0, t1, rel in humps:
        x = (t - t0) / (t1 - t0)
        a += np.where((x > 0) & (x < 1), rel * np.sin(np.pi * x) ** 2, 0.0)
    area = sum(rel * (t1 - t0) / 2 for t0, t1, rel in humps)  # closed-form integral of the humps
    return Pulse(name, t, 0.0 - a * (dv_kph * KPH) / area, BUILTIN_PULSES[name],  # 0.0 -: no -0.0
                 v0_kph * KPH)


# ---------------------------------------------------------------------------------------- parametric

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


def _parametric(spec: str, shape: str, dt_s: float) -> Pulse:
    def bad(msg: str) -> InputError:
        return InputError(f"pulse spec {spec!r}: {msg}")

    allowed = _SHAPE_KEYS[shape] if shape in MISUSE_SHAPES else _CRASH_KEYS + _SHAPE_KEYS[shape]
    k = _read_keys(spec, shape, allowed, bad)
    if shape == "bump":
        return _bump(spec, k, dt_s, bad)
    if shape == "roughroad":
        return _roughroad(spec, k, dt_s, bad)
    return _crash(spec, shape, k, dt_s, bad)


def _crash(spec: str, shape: str, k: dict[str, float], dt_s: float, bad) -> Pulse:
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
    t = _default_grid(delay + T, dt_s)
    a = -amp * _cell_averages(shape, t, dt_s, delay, T, k)
    desc = _describe(f"parametric {shape}", Pulse(spec, t, a, ""), T)
    if rebound:
        desc += f", impact {k['dv_kph']:.1f} km/h, rebound {rebound:g} %"
    return Pulse(spec, t, a, desc, v0)


def _bump(spec: str, k: dict[str, float], dt_s: float, bad) -> Pulse:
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
    t = _default_grid(delay + T, dt_s)
    a = -peak_g * G0 * _cell_averages("bump", t, dt_s, delay, T, k)
    dv = 2 * peak_g * G0 * T / np.pi  # closed-form integral of the half-sine
    desc = (f"parametric bump (misuse): half-sine peak {peak_g:.1f} g, duration {T * 1e3:.2f} ms, "
            f"delta-v {dv / KPH:.2f} km/h")
    return Pulse(spec, t, a, desc, float(dv))


def _roughroad(spec: str, k: dict[str, float], dt_s: float, bad) -> Pulse:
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
    t = _default_grid((i0 + n) * dt_s, dt_s)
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
    return Pulse(spec, t, a, desc, 0.0)


# --------------------------------------------------------------------------------------------- files

def _from_file(path: str, dt_s: float) -> Pulse:
    where = f"pulse file {path}"
    csv = path.lower().endswith(".csv")
    raw = read_bytes(path, "pulse file", MAX_CSV_BYTES if csv else MAX_MME_BYTES)
    text = decode_text(raw, where, latin1=not csv)
    if not text.strip():
        raise InputError(f"{where}: empty")
    if csv:
        t, a, lines, kind = *_read_csv(text, where), "imported CSV"
    else:
        t, a, lines, kind = *_read_isomme(text, where), "imported ISO-MME"
    return _resample(path, where, kind, t, a, lines, dt_s)





def _read_csv(text: str, where: str):
    """CSV: a header naming ``time_s`` and ``accel_mps2``, then one row per sample
    (``sim.common.files.read_series_csv``). Time in s, acceleration in m/s^2 (SAE J211 sign)."""
    (t, a), lines = read_series_csv(text, where, ("time_s", "accel_mps2"))
    return t, a, lines


_UNITS = {"m/s**2": 1.0, "m/s^2": 1.0, "m/s2": 1.0, "m/(s*s)": 1.0, "m/s/s": 1.0, "m/s²": 1.0, "g": G0}


def _read_isomme(text: str, where: str):
    """ISO-MME (ISO/TS 13499) channel file: header lines ``Name<padding>:value`` (the header ends at
    the first line without ':'), then one value per line. Needs ``Unit`` (m/s**2, m/s^2, m/(s*s),
    g or G ...), ``Sampling interval`` (s), ``Time of first sample`` (s), ``Number of samples``
    (must equal the count of values); t_i = t0 + i dt. A 16-character ``Channel code`` must be an
    x acceleration (dimension AC, direction X)."""
    lines = text.splitlines()
    head: dict[str, str] = {}
    n_head = 0
    for ln in lines:
        if ":" not in ln:
            break
        key, _, value = ln.partition(":")
        head[" ".join(key.split()).lower()] = value.strip()
        n_head += 1
    if "sampling interval" not in head:
        raise InputError(f"{where}: neither a .csv file nor an ISO-MME channel file "
                         "(no 'Sampling interval' header line)")
    for key in ("unit", "time of first sample", "number of samples"):
        if head.get(key, "NOVALUE").upper() == "NOVALUE":
            raise InputError(f"{where}: ISO-MME header has no {key.capitalize()!r}")
    code = head.get("channel code", "")
    if len(code) == 16 and (code[12:14].upper() != "AC" or code[14].upper() != "X"):
        raise InputError(f"{where}: channel code {code!r} is not an x acceleration "
                         "(dimension AC, direction X)")
    scale = _UNITS.get(head["unit"].replace(" ", "").lower())
    if scale is None:
        raise InputError(f"{where}: unknown unit {head['unit'][:40]!r} (expected m/s**2, m/s^2 or g)")
    dt = parse_number(head["sampling interval"], where, "Sampling interval")
    t0 = parse_number(head["time of first sample"], where, "Time of first sample")
    n_decl = parse_number(head["number of samples"], where, "Number of samples")
    if dt <= 0 or dt > MAX_FILE_STEP_S:
        raise InputError(f"{where}: Sampling interval {dt:g} s outside (0, {MAX_FILE_STEP_S:g}] s")
    values, nums = [], []
    for i, ln in enumerate(lines[n_head:], n_head + 1):
        if ln.strip():
            values.append(parse_number(ln, f"{where} line {i}", "value") * scale)
            nums.append(i)
    if n_decl != len(values):
        raise InputError(f"{where}: {len(values)} values but 'Number of samples' is {n_decl:g}")
    return t0 + dt * np.arange(len(values)), np.array(values), nums


def _resample(name: str, where: str, kind: str, t, a, lines, dt_s: float) -> Pulse:
    """Check imported samples and interpolate them linearly onto the grid.

    Time is kept as given (t = 0 is the start of the crash): it must increase strictly, the first
    sample must be at t <= 0 (samples before 0, e.g. ISO-MME pre-trigger data, only serve the
    interpolation at t = 0 and are otherwise dropped) and the last at most 2 s; beyond the last
    sample the acceleration is 0. Linear interpolation does not low-pass: data sampled much faster
    than 10 kHz should be CFC-filtered first (point sampling).
    """
    if t.size and t[0] > T_TOL_S:
        raise InputError(f"{where}: first sample at t={t[0]:g} s; the data must start at t <= 0")
    if np.count_nonzero(t >= -T_TOL_S) < MIN_FILE_SAMPLES:
        raise InputError(f"{where}: fewer than {MIN_FILE_SAMPLES} samples at t >= 0")
    step = np.diff(t)
    if np.any(step <= 0):
        i = int(np.argmax(step <= 0)) + 1
        raise InputError(f"{where} line {lines[i]}: time {t[i]:g} s is not after the previous {t[i-1]:g} s")
    if np.max(step) > MAX_FILE_STEP_S + T_TOL_S:
        i = int(np.argmax(step)) + 1
        raise InputError(f"{where} line {lines[i]}: time step {step[i-1]:g} s above {MAX_FILE_STEP_S:g} s")
    if t[-1] > MAX_FILE_END_S:
        raise InputError(f"{where}: data ends at {t[-1]:g} s, after {MAX_FILE_END_S:g} s")
    big = np.abs(a) > MAX_ABS_ACCEL_MPS2
    if np.any(big):
        i = int(np.argmax(big))
        raise InputError(f"{where} line {lines[i]}: |acceleration| {abs(a[i]):g} m/s^2 exceeds "
                         "2000 m/s^2 (200 g): implausible (unit?)")
    grid = _default_grid(t[-1], dt_s)
    p = Pulse(name, grid, np.interp(grid, t, a, right=0.0), "")
    if p.delta_v_mps >= -1e-3:
        raise InputError(f"{where}: no negative velocity change; frontal-crash acceleration must be "
                         "negative (SAE J211) - flip the sign?")
    return Pulse(name, grid, p.a_mps2, _describe(kind, p))
