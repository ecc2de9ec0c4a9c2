"""The grid every crash pulse lies on, and the figures every source describes a pulse by.

Shared by the sources of :func:`sim.crash.pulses.parse_pulse` (``pulse_builtin``, ``pulse_shapes``,
``pulse_files``) and by :class:`sim.crash.pulses.Pulse`: a grid runs from 0 in multiples of the step,
covers at least 0.2 s and at least 10 ms of zeros after the pulse; the velocity is the cumulative
trapezoid of the acceleration; a description states delta-v (km/h) at te (ms) and the peak (g).
"""

from __future__ import annotations

import math

import numpy as np

from rt.errors import InputError
from sim.common.constants import G0  # standard gravity, m/s^2 (for g figures and g-unit files)

__all__ = ["KPH", "MAX_ABS_ACCEL_MPS2", "MAX_GRID_SAMPLES", "MIN_GRID_END_S", "PAD_S", "default_grid",
           "describe", "grid_samples", "velocity_mps"]

KPH = 1.0 / 3.6  # m/s per km/h
MIN_GRID_END_S = 0.2  # every pulse grid covers at least 0.2 s ...
PAD_S = 0.01  # ... and at least 10 ms of zeros after the pulse
MAX_GRID_SAMPLES = 20_000_000  # refuse grids that would not fit a sane amount of memory
MAX_ABS_ACCEL_MPS2 = 2000.0  # 200 g: beyond this a vehicle pulse is implausible (unit mix-up)


def grid_samples(t_end_s, dt_s: float, where: str) -> int:
    """Samples of a grid from 0 to ``t_end_s`` (s) in steps of ``dt_s`` (s); InputError naming
    ``where`` for an end that is not a number >= one step or that needs too many samples."""
    if not (isinstance(t_end_s, int | float) and math.isfinite(t_end_s) and t_end_s >= dt_s):
        raise InputError(f"{where}: grid end t_end_s={t_end_s!r} must be a number >= one step")
    n = int(round(t_end_s / dt_s)) + 1
    if n > MAX_GRID_SAMPLES:
        raise InputError(f"{where}: grid end {t_end_s} s gives more than {MAX_GRID_SAMPLES} samples")
    return n


def default_grid(end_s: float, dt_s: float) -> np.ndarray:
    """Grid from 0 covering ``end_s`` plus padding and at least 0.2 s (multiples of dt, not a cumsum)."""
    n = int(math.ceil(max(MIN_GRID_END_S, end_s + PAD_S) / dt_s - 1e-9)) + 1
    return np.arange(n) * dt_s


def velocity_mps(t_s: np.ndarray, a_mps2: np.ndarray) -> np.ndarray:
    """Velocity change from t = 0 (m/s) of the acceleration ``a_mps2`` (m/s^2) on the uniform grid
    ``t_s`` (s): the cumulative trapezoid, negative in a crash."""
    dt_s = float(t_s[1] - t_s[0])
    inc = 0.5 * dt_s * (a_mps2[1:] + a_mps2[:-1])
    return np.concatenate(([0.0], np.cumsum(inc)))


def describe(kind: str, t_s: np.ndarray, a_mps2: np.ndarray, duration_s: float | None = None) -> str:
    """One line ``KIND: delta-v .. km/h at te .. ms[, duration .. ms], peak .. g`` for the pulse
    ``a_mps2`` (m/s^2) on ``t_s`` (s); te is the first minimum of the velocity."""
    v = velocity_mps(t_s, a_mps2)
    delta_v_mps, te_s = float(np.min(v)), float(t_s[int(np.argmin(v))])
    dur = "" if duration_s is None else f", duration {duration_s * 1e3:.1f} ms"
    return (f"{kind}: delta-v {-delta_v_mps / KPH:.1f} km/h at te {te_s * 1e3:.1f} ms{dur}, "
            f"peak {-float(np.min(a_mps2)) / G0:.1f} g")
