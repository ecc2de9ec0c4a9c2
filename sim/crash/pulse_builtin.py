"""The built-in pulses: three synthetic barrier pulses, each a sum of three haversine humps.

No test data is copied. The humps (``sin^2``: 0 with zero slope at t = 0 and at the end) stand for
the early crush of bumper and rails, the main structure, and the engine block reaching the firewall;
the amplitudes are scaled so that the integral is exactly the stated delta-v, which includes the
rebound (the barrier speed plus the rebound speed). The table of their figures, and the ranges they
were tuned into, are in :mod:`sim.crash.pulses` (a test checks the table against the arrays).
"""

from __future__ import annotations

import numpy as np

from sim.crash.pulse_grid import KPH, default_grid

__all__ = ["BUILTIN_PULSES", "builtin"]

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

#: name -> one-line description of every built-in pulse
BUILTIN_PULSES: dict[str, str] = {
    name: (f"synthetic {what} (sum of 3 haversine humps): delta-v {dv:.1f} km/h incl. rebound, "
           f"duration {dur:.0f} ms, peak {pk:.1f} g")
    for name, (what, _, dv, _, dur, pk) in _BUILTINS.items()
}


def builtin(name: str, dt_s: float) -> tuple[np.ndarray, np.ndarray, str, float]:
    """The built-in pulse ``name`` (a key of :data:`BUILTIN_PULSES`) on a grid of step ``dt_s`` (s).

    Returns
    -------
    t_s, a_mps2, description, impact_speed_mps
        The arguments of ``sim.crash.pulses.Pulse`` after its name: grid (s), acceleration (m/s^2,
        never positive), description and the barrier speed (m/s).
    """
    _, v0_kph, dv_kph, humps, _, _ = _BUILTINS[name]
    t = default_grid(max(h[1] for h in humps), dt_s)
    a = np.zeros_like(t)
    for t0, t1, rel in humps:
        x = (t - t0) / (t1 - t0)
        a += np.where((x > 0) & (x < 1), rel * np.sin(np.pi * x) ** 2, 0.0)
    area = sum(rel * (t1 - t0) / 2 for t0, t1, rel in humps)  # closed-form integral of the humps
    return t, 0.0 - a * (dv_kph * KPH) / area, BUILTIN_PULSES[name], v0_kph * KPH  # 0.0 -: no -0.0
