"""SAE J211 / ISO 6487 channel filter (CFC) and occupant injury metrics, for reporting.

Sign conventions follow docs/REFERENCE.md: accelerations keep the SAE J211 sign (negative when the chest
decelerates); the acceleration metrics here use the magnitude ``|a|``, so they are positive figures in
g. Deflection is positive in compression. Sources of the formulas and constants:

* CFC filter: SAE J211-1 / ISO 6487, a second-order Butterworth section run forward then backward
  (phaseless, 4-pole), design frequency 2.0775 CFC.
* Chest 3 ms: FMVSS 208 S6.3 (49 CFR 571.208), "shall not exceed 60 g except for intervals whose
  cumulative duration is not more than 3 ms" (cumulative); the continuous "3 ms clip" is
  ``max_t min_[t, t+3 ms) |a|``. Both are computed, each named.
* Viscous criterion: VC(t) = 1.3 V(t) D(t) / 0.229 m, V by the 5-point difference
  ``[8 (D[i+1] - D[i-1]) - (D[i+2] - D[i-2])] / (12 dt)``; 0.229 m is the Hybrid III 50th chest
  depth of the Euro NCAP assessment protocol.
* Combined Thoracic Index: Kleinberger et al., NHTSA 1998, CTI = A3ms / 85 g + Dmax / 102 mm
  (Hybrid III 50th).
* Standard gravity g0 = 9.80665 m/s^2: defined by the 3rd CGPM (1901), ISO 80000-3.

The CFC filter is phaseless (non-causal): it is for reports, never for the real-time controller.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter, lfilter_zi

from rt.errors import InputError
from sim.common.constants import G0

CFC_DESIGN_RATIO = 2.0775  # J211: design frequency of each 2-pole pass = 2.0775 * CFC
MIN_FILTER_SAMPLES = 10
CHEST_DEPTH_M = 0.229  # Hybrid III 50th chest depth for VC (Euro NCAP)
VC_SCALE = 1.3
CTI_A_INT_G = 85.0  # CTI intercepts for the Hybrid III 50th (Kleinberger 1998)
CTI_D_INT_M = 0.102
WINDOW_3MS_S = 3e-3


def _signal(x, name: str, n_min: int) -> np.ndarray:
    try:
        x = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: not an array of numbers") from None
    if x.ndim != 1:
        raise InputError(f"{name}: must be 1-D, got shape {x.shape}")
    if x.size < n_min:
        raise InputError(f"{name}: {x.size} samples, need at least {n_min}")
    if not np.all(np.isfinite(x)):
        raise InputError(f"{name}: contains NaN or inf at sample {int(np.argmin(np.isfinite(x)))}")
    return x


def _positive(value, name: str) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise InputError(f"{name}={value!r} must be a finite number > 0")
    return float(value)


def _cfc_coefficients(dt_s: float, cfc: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of one pass in scipy's lfilter form, exactly the J211 recursion
    y[n] = a0 x[n] + a1 x[n-1] + a2 x[n-2] + b1 y[n-1] + b2 y[n-2]."""
    dt_s, cfc = _positive(dt_s, "dt_s"), _positive(cfc, "cfc")
    if CFC_DESIGN_RATIO * cfc >= 0.5 / dt_s:
        raise InputError(f"cfc={cfc:g}: above Nyquist/{CFC_DESIGN_RATIO} = {0.5 / dt_s / CFC_DESIGN_RATIO:g} "
                         f"for dt_s={dt_s:g}")
    wd = 2 * np.pi * cfc * CFC_DESIGN_RATIO
    wa = np.tan(wd * dt_s / 2)
    d = 1 + np.sqrt(2) * wa + wa**2
    a0 = wa**2 / d
    b1 = -2 * (wa**2 - 1) / d
    b2 = (-1 + np.sqrt(2) * wa - wa**2) / d
    return np.array([a0, 2 * a0, a0]), np.array([1.0, -b1, -b2])


def cfc_filter(x: np.ndarray, dt_s: float, cfc: float) -> np.ndarray:
    """Filter a channel with SAE J211 / ISO 6487 channel frequency class ``cfc``.

    The 2-pole Butterworth section of the notes runs forward, then backward (phaseless, 4 poles).
    Start-up: each end is extended by an odd reflection about the end value (``2 x[0] - x[k]``,
    about 2/CFC seconds long, at most the signal length) and each pass starts from the filter's
    steady state for its first input value. This keeps value and slope continuous at both ends so
    the result has no start-up transient from an offset or a ramp (as scipy's ``filtfilt`` with
    ``padtype='odd'``). For a signal that is zero for the padding length before and after, this is
    identical to the plain zero-initial recursion.

    Parameters
    ----------
    x : ndarray
        Samples (any unit), at least 10, finite.
    dt_s : float
        Sampling interval (s).
    cfc : float
        Channel frequency class (Hz), 0 < cfc < Nyquist / 2.0775.

    Returns
    -------
    ndarray
        Filtered samples, same length and unit.
    """
    x = _signal(x, "cfc_filter input", MIN_FILTER_SAMPLES)
    b, a = _cfc_coefficients(dt_s, cfc)
    npad = min(x.size - 1, int(math.ceil(2.0 / (cfc * dt_s))))
    xp = np.concatenate((2 * x[0] - x[npad:0:-1], x, 2 * x[-1] - x[-2:-npad - 2:-1]))
    zi = lfilter_zi(b, a)
    y, _ = lfilter(b, a, xp, zi=zi * xp[0])
    y, _ = lfilter(b, a, y[::-1], zi=zi * y[-1])
    return y[::-1][npad:npad + x.size]


def cfc_gain(freq_hz, dt_s: float, cfc: float) -> np.ndarray:
    """Magnitude response of :func:`cfc_filter` (forward + backward pass): ``|H(e^jw)|^2``.

    ``H`` is the bilinear-transformed 2-pole Butterworth of one pass, ``w = 2 pi f dt``.
    Equal to ``1 / (1 + (tan(pi f dt) / tan(pi 2.0775 CFC dt))^4)``: about -0.45 dB at CFC and -3 dB
    at 5/3 CFC (J211's F_H), as 20 log10 of this amplitude ratio.
    """
    f = np.asarray(freq_hz, dtype=np.float64)
    if not np.all(np.isfinite(f)):
        raise InputError("cfc_gain: frequencies must be finite")
    b, a = _cfc_coefficients(dt_s, cfc)
    zinv = np.exp(-2j * np.pi * f * dt_s)
    h = (b[0] + b[1] * zinv + b[2] * zinv**2) / (a[0] + a[1] * zinv + a[2] * zinv**2)
    return np.abs(h) ** 2


def _window_samples(dt_s: float, n: int, name: str) -> int:
    dt_s = _positive(dt_s, "dt_s")
    k = int(math.ceil(WINDOW_3MS_S / dt_s - 1e-9))
    if n < k:
        raise InputError(f"{name}: {n} samples span less than 3 ms at dt_s={dt_s:g}")
    return k


def a3ms_cumulative_g(a_mps2: np.ndarray, dt_s: float) -> float:
    """Chest 3 ms value, cumulative (FMVSS 208 S6.3), in g.

    The largest level that ``|a|`` reaches or exceeds for a cumulative duration of at least 3 ms,
    counting each sample as lasting dt (so, with k = ceil(3 ms / dt) samples, the k-th largest |a|).
    """
    x = np.abs(_signal(a_mps2, "a_mps2", 1))
    k = _window_samples(dt_s, x.size, "a_mps2")
    return float(np.sort(x)[::-1][k - 1] / G0)


def a3ms_continuous_g(a_mps2: np.ndarray, dt_s: float) -> float:
    """Chest 3 ms "clip", continuous, in g: max over t of min over [t, t + 3 ms) of ``|a|``.

    The window is k = ceil(3 ms / dt) consecutive samples (each lasting dt). Never above
    :func:`a3ms_cumulative_g`.
    """
    x = np.abs(_signal(a_mps2, "a_mps2", 1))
    k = _window_samples(dt_s, x.size, "a_mps2")
    return float(np.lib.stride_tricks.sliding_window_view(x, k).min(axis=1).max() / G0)


def viscous_criterion(deflection_m: np.ndarray, dt_s: float) -> np.ndarray:
    """Viscous criterion VC(t) = 1.3 V(t) D(t) / 0.229 m (m/s).

    ``deflection_m`` (D, m, positive in compression) must already be CFC 180 filtered (as
    :func:`injury_summary` does). V = dD/dt by the 5-point difference
    [8(D[i+1]-D[i-1]) - (D[i+2]-D[i-2])] / (12 dt); at the two samples next to each end the central
    3-point difference, at the end samples the one-sided 2-point difference.
    """
    d = _signal(deflection_m, "deflection_m", 5)
    dt_s = _positive(dt_s, "dt_s")
    v = np.empty_like(d)
    v[2:-2] = (8 * (d[3:-1] - d[1:-3]) - (d[4:] - d[:-4])) / (12 * dt_s)
    v[1], v[-2] = (d[2] - d[0]) / (2 * dt_s), (d[-1] - d[-3]) / (2 * dt_s)
    v[0], v[-1] = (d[1] - d[0]) / dt_s, (d[-1] - d[-2]) / dt_s
    return VC_SCALE * v * d / CHEST_DEPTH_M


def cti(a3ms_g: float, d_max_m: float, intercepts: tuple[float, float] | None = None) -> float:
    """Combined Thoracic Index: A3ms / A_int + Dmax / D_int (dimensionless).

    ``intercepts`` is ``(A_int_g, D_int_m)``, the occupant's (``sim.model.occupants.Occupant``);
    default the Hybrid III 50th's, 85 g and 102 mm.
    """
    a_int, d_int = (CTI_A_INT_G, CTI_D_INT_M) if intercepts is None else intercepts
    for value, name in ((a3ms_g, "a3ms_g"), (d_max_m, "d_max_m")):
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise InputError(f"cti: {name}={value!r} must be a finite number")
    if a3ms_g < 0:
        raise InputError(f"cti: a3ms_g={a3ms_g!r} must be >= 0 (a magnitude)")
    return float(a3ms_g / a_int + d_max_m / d_int)


def injury_summary(t_s, a_chest_mps2, chest_deflection_m, chest_excursion_m, x_belt_m, f_belt_n,
                   intercepts: tuple[float, float] | None = None) -> dict:
    """Report figures of one crash run (docs/REFERENCE.md conventions for every input).

    Chest acceleration and chest deflection are filtered CFC 180 (49 CFR 572.36(i)); excursion,
    belt pay-out and belt force are reported raw (simulation outputs, noise-free). Acceleration
    figures use ``|a|``. ``intercepts``: the occupant's CTI intercepts (:func:`cti`).

    Returns
    -------
    dict
        ``peak_chest_accel_g`` (max |a|, CFC 180), ``chest_a3ms_g`` (cumulative, FMVSS 208 S6.3),
        ``chest_a3ms_continuous_g`` (3 ms clip), ``chest_deflection_max_mm``, ``chest_excursion_max_m``,
        ``belt_payout_max_mm``, ``belt_force_max_n``, ``vc_max_mps``, ``cti`` (from ``chest_a3ms_g``
        and ``chest_deflection_max_mm``), ``a3ms_definition``, ``filter``.
    """
    t = _signal(t_s, "t_s", MIN_FILTER_SAMPLES)
    dt = t[1] - t[0]
    if dt <= 0 or np.max(np.abs(np.diff(t) - dt)) > 1e-6 * dt:
        raise InputError("t_s: must be uniformly spaced and increasing")
    named = {"a_chest_mps2": a_chest_mps2, "chest_deflection_m": chest_deflection_m,
             "chest_excursion_m": chest_excursion_m, "x_belt_m": x_belt_m, "f_belt_n": f_belt_n}
    sig = {k: _signal(v, k, 1) for k, v in named.items()}
    for k, v in sig.items():
        if v.size != t.size:
            raise InputError(f"{k}: {v.size} samples but t_s has {t.size}")
    a = cfc_filter(sig["a_chest_mps2"], float(dt), 180.0)
    d = cfc_filter(sig["chest_deflection_m"], float(dt), 180.0)
    a3ms = a3ms_cumulative_g(a, float(dt))
    d_max = float(np.max(d))
    return {
        "peak_chest_accel_g": float(np.max(np.abs(a)) / G0),
        "chest_a3ms_g": a3ms,
        "chest_a3ms_continuous_g": a3ms_continuous_g(a, float(dt)),
        "chest_deflection_max_mm": d_max * 1e3,
        "chest_excursion_max_m": float(np.max(sig["chest_excursion_m"])),
        "belt_payout_max_mm": float(np.max(sig["x_belt_m"]) * 1e3),
        "belt_force_max_n": float(np.max(sig["f_belt_n"])),
        "vc_max_mps": float(np.max(viscous_criterion(d, float(dt)))),
        "cti": cti(a3ms, d_max, intercepts),
        "a3ms_definition": "cumulative (FMVSS 208 S6.3)",
        "filter": "CFC 180 on chest acceleration and deflection; other channels raw",
    }


def trace_injury_summary(trace, intercepts: tuple[float, float] | None = None) -> dict:
    """Report figures of one crash run, from its trace.

    Exactly :func:`injury_summary` of the trace's ``time_s``, ``a_chest_mps2``, ``chest_deflection_m``,
    ``chest_excursion_m``, ``x_belt_m`` and ``f_belt_n``.

    Parameters
    ----------
    trace : object
        Any trace with the attributes ``time_s`` (s), ``a_chest_mps2`` (m/s^2), ``chest_deflection_m``,
        ``chest_excursion_m``, ``x_belt_m`` (m) and ``f_belt_n`` (N), in the units and sign conventions
        of docs/REFERENCE.md (e.g. ``sim.crash.trace.Trace``).
    intercepts : tuple of float, optional
        The occupant's CTI intercepts (:func:`cti`); None: the Hybrid III 50th's.

    Returns
    -------
    dict
        As :func:`injury_summary`.
    """
    return injury_summary(trace.time_s, trace.a_chest_mps2, trace.chest_deflection_m, trace.chest_excursion_m,
                          trace.x_belt_m, trace.f_belt_n, intercepts=intercepts)


def actuator_power_w(f_belt_n, v_payout_mps) -> np.ndarray:
    """Power the actuator puts into the webbing (W): belt force times the speed of the webbing going
    IN, ``f_belt_n * (-v_payout_mps)``; positive while it reels in (work done on the occupant),
    negative while the webbing pays out against it (work it absorbs, as a load limiter does)."""
    return np.asarray(f_belt_n, dtype=float) * -np.asarray(v_payout_mps, dtype=float)


def actuator_summary(t_s, x_belt_m, f_belt_n, v_payout_mps) -> dict:
    """Webbing and actuator figures of one run (raw channels; docs/REFERENCE.md conventions).

    Returns
    -------
    dict
        ``webbing_retraction_max_mm`` (most webbing in below the pre-crash position, >= 0),
        ``webbing_speed_max_mps`` (largest |pay-out speed|), ``actuator_power_max_w`` (largest
        power into the webbing, :func:`actuator_power_w`, >= 0) and ``actuator_energy_j`` (the work
        put into the webbing while reeling in: the time integral of the positive power, J).
    """
    t = _signal(t_s, "t_s", 2)
    x, f, v = (_signal(s, n, 1) for s, n in ((x_belt_m, "x_belt_m"), (f_belt_n, "f_belt_n"),
                                            (v_payout_mps, "v_payout_mps")))
    for name, s in (("x_belt_m", x), ("f_belt_n", f), ("v_payout_mps", v)):
        if s.size != t.size:
            raise InputError(f"{name}: {s.size} samples but t_s has {t.size}")
    p = actuator_power_w(f, v)
    p_in = np.maximum(p, 0.0)
    return {
        "webbing_retraction_max_mm": float(max(-np.min(x), 0.0) * 1e3),
        "webbing_speed_max_mps": float(np.max(np.abs(v))),
        "actuator_power_max_w": float(max(np.max(p), 0.0)),
        "actuator_energy_j": float(np.sum(0.5 * (p_in[1:] + p_in[:-1]) * np.diff(t))),
    }
