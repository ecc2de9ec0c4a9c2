"""Pulses read from files: CSV (``time_s``, ``accel_mps2``) and ISO-MME (ISO/TS 13499) channel files.

Files are read by ``rt.files`` (regular files only, at most 64 MiB; CSV in UTF-8 with or without BOM,
ISO-MME also in the ISO-8859-1 its standard allows); the samples are checked and linearly
interpolated onto the pulse grid (:func:`_resample` states the checks).
"""

from __future__ import annotations

import numpy as np

from rt.errors import InputError
from rt.files import MAX_CSV_BYTES, MAX_MME_BYTES, decode_text, read_bytes
from sim.common.constants import G0  # standard gravity, m/s^2 (g-unit files)
from sim.common.files import parse_number, read_series_csv
from sim.crash.pulse_grid import MAX_ABS_ACCEL_MPS2, default_grid, describe, velocity_mps

__all__ = ["MAX_FILE_END_S", "MAX_FILE_STEP_S", "MIN_FILE_SAMPLES", "T_TOL_S", "from_file"]

MAX_FILE_END_S = 2.0  # imported data may span at most 2 s
MAX_FILE_STEP_S = 2e-3  # imported data must be sampled at 500 Hz or faster
MIN_FILE_SAMPLES = 10
T_TOL_S = 1e-9  # time round-off tolerance for imported files


def from_file(path: str, dt_s: float) -> tuple[np.ndarray, np.ndarray, str, None]:
    """The pulse of the CSV (``.csv``) or ISO-MME channel file (any other name) at ``path``, linearly
    interpolated onto a grid of step ``dt_s`` (s) (:func:`_resample` states the checks).

    Returns
    -------
    t_s, a_mps2, description, impact_speed_mps
        The arguments of ``sim.crash.pulses.Pulse`` after its name: grid (s), acceleration (m/s^2),
        description, and None (the impact speed is the velocity drop to the minimum velocity).

    Raises
    ------
    InputError
        One line naming the file (and the line) and the problem.
    """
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
    return _resample(where, kind, t, a, lines, dt_s)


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


def _resample(where: str, kind: str, t, a, lines, dt_s: float) -> tuple[np.ndarray, np.ndarray, str, None]:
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
    grid = default_grid(t[-1], dt_s)
    a_grid = np.interp(grid, t, a, right=0.0)
    if float(np.min(velocity_mps(grid, a_grid))) >= -1e-3:
        raise InputError(f"{where}: no negative velocity change; frontal-crash acceleration must be "
                         "negative (SAE J211) - flip the sign?")
    return grid, a_grid, describe(kind, grid, a_grid), None
