"""Crash pulses: vehicle x acceleration on the 100 us simulation grid.

Sign and units follow the README: SI units, ``a_mps2`` is the vehicle x acceleration (SAE J211, x
forward), **negative in a frontal crash**; time 0 is the start of the pulse.

A pulse is given to :func:`parse_pulse` as one string:

* a built-in name (table below);
* a parametric spec ``shape:key=value,...`` with ``shape`` in :data:`PARAMETRIC_SHAPES`;
* the path of a CSV file (``.csv``) or of an ISO-MME channel file (any other name, read by content).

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

Files are read by ``rt.files`` (regular files only, at most 64 MiB; CSV in UTF-8 with or without BOM,
ISO-MME also in the ISO-8859-1 its standard allows).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from rt.enums import TICK_S
from rt.files import MAX_CSV_BYTES, MAX_MME_BYTES, decode_text, read_bytes
from sim.errors import InputError
from sim.files import parse_number, read_series_csv
from sim.metrics import G0  # standard gravity, m/s^2 (for g figures and g-unit files)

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

# name -> (stands for, delta-v km/h incl. rebound, humps as (start s, end s, relative amplitude),
#          nominal duration ms, nominal peak g). The nominal figures are checked against the arrays.
_BUILTINS: dict[str, tuple[str, float, tuple[tuple[float, float, float], ...], float, float]] = {
    "ncap56": ("56 km/h full-width rigid barrier, small car", 62.0,
               ((0.0, 0.026, 0.5), (0.010, 0.054, 1.0), (0.034, 0.078, 0.6)), 78.0, 42.1),
    "odb64": ("64 km/h offset deformable barrier, softer rise", 68.0,
              ((0.0, 0.045, 0.3), (0.020, 0.085, 1.0), (0.055, 0.120, 0.6)), 120.0, 32.8),
    "fw50": ("50 km/h full-width rigid barrier, small car", 55.0,
             ((0.0, 0.024, 0.5), (0.008, 0.048, 1.0), (0.030, 0.070, 0.6)), 70.0, 41.0),
}

BUILTIN_PULSES: dict[str, str] = {
    name: (f"synthetic {what} (sum of 3 haversine humps): delta-v {dv:.1f} km/h incl. rebound, "
           f"duration {dur:.0f} ms, peak {pk:.1f} g")
    for name, (what, dv, _, dur, pk) in _BUILTINS.items()
}

PARAMETRIC_SHAPES: tuple[str, ...] = ("halfsine", "haversine", "triangle", "trapezoid", "bislope", "square")

# optional keys per shape (besides the required dv_kph, duration_ms and the optional delay_ms)
_SHAPE_KEYS: dict[str, tuple[str, ...]] = {
    "halfsine": (), "haversine": (), "square": (),
    "triangle": ("peak_ms",), "trapezoid": ("rise_ms",), "bislope": ("t1_ms", "ratio"),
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
    """

    name: str
    t_s: np.ndarray
    a_mps2: np.ndarray
    description: str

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
        return Pulse(self.name, np.arange(n) * self.dt_s, a, self.description)


def parse_pulse(spec: str, *, dt_s: float = DT_S, t_end_s: float | None = None) -> Pulse:
    """Make a pulse from a built-in name, a parametric spec or a file path.

    Parameters
    ----------
    spec : str
        ``ncap56`` | ``halfsine:dv_kph=56,duration_ms=90`` | ``path/to/pulse.csv`` | ISO-MME channel path.
        Parametric keys: ``dv_kph`` (> 0, magnitude of the velocity change) and ``duration_ms``
        (5..1000) are required, ``delay_ms`` (>= 0, default 0) is optional; ``triangle`` takes
        ``peak_ms`` (apex time, 0 < peak_ms < duration, default duration/2), ``trapezoid`` takes
        ``rise_ms`` (rise = fall time, 0 < rise_ms <= duration/2, default duration/4), ``bislope``
        (two-step) takes ``t1_ms`` (end of the first level, default duration/2) and ``ratio`` (second
        level / first level, 0.01..100, default 2: a soft front followed by a stiffer structure).
        The amplitude is the closed form that makes the integral exactly -dv (half-sine
        A = pi dv/(2T), haversine and triangle 2 dv/T, trapezoid dv/(T - rise), square dv/T,
        bi-slope first level dv/(t1 + ratio (T - t1))); each sample is the pulse's average over its
        100 us cell, so the grid integral is exact too (te lies within 1.5 steps after the end).
        Peaks above 200 g are rejected as implausible.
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
            f"unknown pulse {spec!r}: expected one of {', '.join(_BUILTINS)}, a parametric spec "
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
    _, dv_kph, humps, _, _ = _BUILTINS[name]
    t = _default_grid(max(h[1] for h in humps), dt_s)
    a = np.zeros_like(t)
    for t0, t1, rel in humps:
        x = (t - t0) / (t1 - t0)
        a += np.where((x > 0) & (x < 1), rel * np.sin(np.pi * x) ** 2, 0.0)
    area = sum(rel * (t1 - t0) / 2 for t0, t1, rel in humps)  # closed-form integral of the humps
    return Pulse(name, t, 0.0 - a * (dv_kph * KPH) / area, BUILTIN_PULSES[name])  # 0.0 -: no -0.0


# ---------------------------------------------------------------------------------------- parametric

def _antiderivative(shape: str, tau: np.ndarray, T: float, k: dict[str, float]) -> np.ndarray:
    """Integral from 0 to tau (already clipped to [0, T]) of the unit shape (first level 1)."""
    if shape == "square":
        return tau
    if shape == "halfsine":
        return T / np.pi * (1 - np.cos(np.pi * tau / T))
    if shape == "haversine":
        return tau / 2 - T / (4 * np.pi) * np.sin(2 * np.pi * tau / T)
    if shape == "triangle":
        p = k["peak_ms"] * 1e-3
        return np.where(tau <= p, tau**2 / (2 * p), p / 2 + ((T - p) ** 2 - (T - tau) ** 2) / (2 * (T - p)))
    if shape == "trapezoid":
        r = k["rise_ms"] * 1e-3
        return np.where(tau < r, tau**2 / (2 * r),
                        np.where(tau <= T - r, tau - r / 2, (T - r) - (T - tau) ** 2 / (2 * r)))
    t1, rho = k["t1_ms"] * 1e-3, k["ratio"]  # bislope
    return np.where(tau <= t1, tau, t1 + rho * (tau - t1))


def _shape_area_peak(shape: str, duration_s: float, k: dict[str, float]) -> tuple[float, float]:
    """Closed-form integral and peak of the unit shape: amplitude = dv / area, peak = amplitude * peak.

    Half-sine sin(pi t/T): 2T/pi. Haversine sin^2(pi t/T): T/2. Triangle: T/2. Trapezoid with
    rise = fall = r: T - r. Square: T. Bi-slope (levels 1 then ratio from t1): t1 + ratio (T - t1).
    """
    T = duration_s
    area = {"square": T, "halfsine": 2 * T / np.pi, "haversine": T / 2, "triangle": T / 2}.get(shape)
    if shape == "trapezoid":
        area = T - k["rise_ms"] * 1e-3
    elif shape == "bislope":
        area = k["t1_ms"] * 1e-3 + k["ratio"] * (T - k["t1_ms"] * 1e-3)
    return float(area), (max(1.0, k["ratio"]) if shape == "bislope" else 1.0)


def _parametric(spec: str, shape: str, dt_s: float) -> Pulse:
    def bad(msg: str) -> InputError:
        return InputError(f"pulse spec {spec!r}: {msg}")

    allowed = ("dv_kph", "duration_ms", "delay_ms") + _SHAPE_KEYS[shape]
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
    for key in ("dv_kph", "duration_ms"):
        if key not in k:
            raise bad(f"missing required key {key}")
    T_ms = k["duration_ms"]
    if k["dv_kph"] <= 0:
        raise bad("dv_kph must be positive")
    if not 5.0 <= T_ms <= 1000.0:
        raise bad(f"duration_ms={T_ms:g} outside 5..1000 ms")
    k.setdefault("delay_ms", 0.0)
    if k["delay_ms"] > 1000.0:
        raise bad(f"delay_ms={k['delay_ms']:g} above 1000 ms")
    k.setdefault("peak_ms", T_ms / 2)
    k.setdefault("rise_ms", T_ms / 4)
    k.setdefault("t1_ms", T_ms / 2)
    k.setdefault("ratio", 2.0)
    if shape == "triangle" and not 0 < k["peak_ms"] < T_ms:
        raise bad("peak_ms must be within (0, duration_ms)")
    if shape == "trapezoid" and not 0 < k["rise_ms"] <= T_ms / 2:
        raise bad("rise_ms must be within (0, duration_ms/2]")
    if shape == "bislope" and not (0 < k["t1_ms"] < T_ms and 0.01 <= k["ratio"] <= 100):
        raise bad("t1_ms must be within (0, duration_ms) and ratio within 0.01..100")

    T, delay, dv = T_ms * 1e-3, k["delay_ms"] * 1e-3, k["dv_kph"] * KPH
    area, unit_peak = _shape_area_peak(shape, T, k)
    amp = dv / area  # closed form: the integral of the continuous pulse is exactly -dv
    if amp * unit_peak > MAX_ABS_ACCEL_MPS2:
        raise bad(f"peak {amp * unit_peak / G0:.0f} g exceeds 200 g (implausible vehicle pulse)")
    t = _default_grid(delay + T, dt_s)
    # Each sample is the average of the continuous pulse over its cell [t - dt/2, t + dt/2] (half
    # cell [0, dt/2] at t = 0, counted twice): steps that fall between grid points then keep the
    # trapezoid integral exact; smooth shapes differ from point samples by O(dt^2).
    lo = np.concatenate(([0.0], t[1:] - dt_s / 2))
    hi = t + dt_s / 2

    def G(x):
        return _antiderivative(shape, np.clip(x - delay, 0.0, T), T, k)

    a = -amp * (G(hi) - G(lo)) / (hi - lo)
    return Pulse(spec, t, a, _describe(f"parametric {shape}", Pulse(spec, t, a, ""), T))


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
    (``sim.files.read_series_csv``). Time in s, acceleration in m/s^2 (SAE J211 sign)."""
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
