"""The crash detection a design is made for: when the core's rule fires on a pulse.

The core (``rt.state_machine``) fires when the vehicle lost ``crash_detect_dv_mps`` within the last
``crash_detect_window_ticks`` on the crash sensor's samples. A design's reference starts at the tick
:func:`detection_tick` finds on the noise-free samples; :func:`fire_boundary_kph` states the
fire / no-fire boundary of the rule; the per-pulse (clairvoyant) designs use a rule of their own
(:func:`per_pulse_rule`).
"""

from __future__ import annotations

from dataclasses import replace

from rt.errors import InputError
from sim.design.settings import TS_S, DesignSettings
from sim.devices.sensors import Accelerometer

__all__ = ["BOUNDARY_DURATION_MS", "detection_tick", "fire_boundary_kph", "firmware_detection_tick",
           "per_pulse_detection_tick", "per_pulse_rule"]


def detection_tick(pulse, settings: DesignSettings, armed: bool = False) -> int:
    """Tick at which the core's rule (``rt.state_machine``: the vehicle lost ``crash_detect_dv_mps``
    within ``crash_detect_window_ticks``) fires on the crash sensor's noise-free samples (its
    anti-alias filter, sampling and LSB as the plant has them, ``sim.devices.sensors.Accelerometer``), plus
    the confirmation delay. ``armed``: a valid PreCrash has armed the quicker rule throughout
    (``settings.crash_detect_armed_dv_mps`` within ``crash_detect_armed_window_ticks``; ignored when
    ``settings.precrash_arm_kph`` is None)."""
    p = settings.accel_period_ticks
    armed = armed and settings.precrash_arm_kph is not None
    m_win = settings.crash_detect_armed_window_ticks // p if armed else 0
    acc = Accelerometer(0.0, p, age_ticks=settings.delays.accel_age_ticks)  # the core sees it this late
    n = int(round(pulse.dt_s * (len(pulse.t_s) - 1) / TS_S))
    n_win = settings.crash_detect_window_ticks // p
    win = [0.0] * n_win
    i = 0
    for k in range(n + 1):
        a = acc.step(k, float(pulse.a_mps2[k]))
        if a is None:
            continue
        win[i % n_win] = a
        i += 1
        if -sum(win) * p * TS_S >= settings.crash_detect_dv_mps:
            return k + settings.crash_detect_delay_ticks
        if m_win and -sum(win[(i - 1 - j) % n_win] for j in range(m_win)) * p * TS_S \
                >= settings.crash_detect_armed_dv_mps:
            return k + settings.crash_detect_delay_ticks
    raise InputError(f"pulse {pulse.name!r} never loses {settings.crash_detect_dv_mps:g} m/s within "
                     f"{settings.crash_detect_window_ticks * TS_S * 1e3:g} ms: the crash detection "
                     f"does not fire on it")


#: the barrier-like pulse family in which the fire / no-fire boundary is stated: a haversine of this
#: length (a spring-like front whose contact time does not depend on speed, as for the parking cases
#: of ``sim.crash.pulses.MISUSE_PULSES``)
BOUNDARY_DURATION_MS = 120.0


def fire_boundary_kph(settings: DesignSettings, lo_kph: float = 2.0, hi_kph: float = 40.0,
                      tol_kph: float = 0.05) -> tuple[float, float]:
    """Fire / no-fire boundary of the crash detection (:func:`detection_tick`) in km/h of
    ``haversine:dv_kph=V,duration_ms=BOUNDARY_DURATION_MS``: (highest speed seen not to fire, lowest
    seen to fire), ``tol_kph`` apart, by bisection from a no-fire ``lo_kph`` and a fire ``hi_kph``.

    Raises
    ------
    InputError
        The boundary is not inside ``[lo_kph, hi_kph]``.
    """
    from sim.crash.pulses import parse_pulse

    def fires(v_kph: float) -> bool:
        try:
            detection_tick(parse_pulse(f"haversine:dv_kph={v_kph:.4f},duration_ms={BOUNDARY_DURATION_MS:g}"),
                           settings)
        except InputError:
            return False
        return True

    if fires(lo_kph) or not fires(hi_kph):
        raise InputError(f"the fire / no-fire boundary is not within {lo_kph:g}..{hi_kph:g} km/h")
    while hi_kph - lo_kph > tol_kph:
        mid = 0.5 * (lo_kph + hi_kph)
        lo_kph, hi_kph = (lo_kph, mid) if fires(mid) else (mid, hi_kph)
    return lo_kph, hi_kph


def per_pulse_rule(settings: DesignSettings) -> DesignSettings:
    """``settings`` with the per-pulse (clairvoyant) detection rule (``per_pulse_detect_*``) in force."""
    return replace(settings, crash_detect_dv_mps=settings.per_pulse_detect_dv_mps,
                   crash_detect_window_ticks=settings.per_pulse_detect_window_ticks)


def firmware_detection_tick(pulse, settings: DesignSettings | None = None) -> int:
    """Tick at which the one design's firmware detects ``pulse`` with the default pre-crash sensor
    (``sim.devices.precrash``: the true closing speed until contact), noise-free: the armed rule when
    that closing speed reaches ``settings.precrash_arm_kph``, else the plain one."""
    from sim.devices.precrash import true_closing_speed_mps

    st = settings if settings is not None else DesignSettings()
    armed = st.precrash_arm_kph is not None and true_closing_speed_mps(pulse) * 3.6 >= st.precrash_arm_kph
    return detection_tick(pulse, st, armed=armed)


def per_pulse_detection_tick(pulse, settings: DesignSettings | None = None) -> int:
    """:func:`detection_tick` with the per-pulse (clairvoyant) rule (``per_pulse_detect_*``): when the
    references and bounds that know the crash in advance start."""
    st = settings if settings is not None else DesignSettings()
    return detection_tick(pulse, per_pulse_rule(st))

