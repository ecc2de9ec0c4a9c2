"""The pre-crash sensor of the plant side: a radar/camera's closing-speed estimate (DBC frame PreCrash).

A car's pre-crash sensor tracks the object ahead and reports the speed at which the car closes on it,
with its stated 1-sigma accuracy; at contact it loses the target (the object fills the field of
view, the front structure deforms). The firmware may use the estimate to plan its reference before
the crash sensor has seen much of the pulse, and must work without it.

Model (:class:`PreCrashRadar`, one frame per PreCrash cycle, ``tick % cycle_ticks == 0``):

* true closing speed: ``pulse.impact_speed_mps`` when the pulse has it, else the drop to the
  minimum velocity, ``-min(pulse.v_mps)`` (an upper bound for a pulse that rebounds);
* contact: the first tick with ``|a| > CONTACT_ACCEL_MPS2`` of the true pulse;
* before ``contact + lost_after_contact_ms``: VALID, ``v_close = scale * v_true + sigma * N(0, 1)``
  (seeded; clipped to the DBC range), ``v_close_sigma = sigma`` (the stated accuracy);
* from then on: NO_TARGET, both values 0 (as the DBC says);
* a pulse without contact, or without a positive closing speed (rough road, no object): NO_TARGET
  throughout.

``--precrash off`` (``PreCrashSpec(enabled=False)``) is a car without the sensor: no frame at all.

The CLI grammar (:func:`parse_precrash`)::

    off | on[:scale=..,sigma_mps=..,lost_after_contact_ms=..]

``scale`` multiplies the true closing speed (0.7 and 1.3 are a 30 % low or high estimate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from rt._generated.frames import FRAMES
from rt.enums import PRECRASH_NO_TARGET, PRECRASH_VALID, TICKS_PER_S
from rt.errors import InputError

_FRAME = next(f for f in FRAMES if f["name"] == "PreCrash")
_SIG = {s[0]: s for s in _FRAME["signals"]}
#: PreCrash cycle in 100 us ticks (the DBC's GenMsgCycleTimeUs)
CYCLE_TICKS = _FRAME["cycle_ticks"]
#: the DBC range of v_close_mps (m/s): what the frame can carry
V_CLOSE_RANGE_MPS = (float(_SIG["v_close_mps"][6]), float(_SIG["v_close_mps"][7]))
#: the largest stated accuracy the frame can carry (m/s): the DBC maximum of v_close_sigma_mps
SIGMA_MAX_MPS = float(_SIG["v_close_sigma_mps"][7])
#: [E] |a_veh| above this (m/s^2, about 0.05 g) marks contact: above the pulses' numerical floor,
#: far below any crash's onset
CONTACT_ACCEL_MPS2 = 0.5
#: added to the run's seed so the radar's noise stream is not the accelerometer's
_SEED_STREAM = 0x50524543  # "PREC"


@dataclass(frozen=True)
class PreCrashSpec:
    """The simulated pre-crash sensor.

    Attributes
    ----------
    enabled : bool
        False: the car has no pre-crash sensor (no PreCrash frame is sent).
    scale : float
        Factor on the true closing speed (> 0): 1 is a correct estimate, 0.7 / 1.3 a 30 % error.
    sigma_mps : float
        The stated 1-sigma accuracy (m/s), sent in v_close_sigma_mps, and the standard deviation of
        the Gaussian noise on each reported value; 0 .. the DBC maximum (12.75 m/s).
    lost_after_contact_ms : float
        The target is lost this long after contact (ms, >= 0): NO_TARGET from then on.
    """

    enabled: bool = True
    scale: float = 1.0
    sigma_mps: float = 0.5
    lost_after_contact_ms: float = 5.0

    def __post_init__(self) -> None:
        where = "precrash"
        if not isinstance(self.enabled, bool):
            raise InputError(f"{where}: enabled must be True or False, got {self.enabled!r}")
        for key, lo, lo_open, hi in (("scale", 0.0, True, math.inf), ("sigma_mps", 0.0, False, SIGMA_MAX_MPS),
                                     ("lost_after_contact_ms", 0.0, False, math.inf)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"{where}: {key} must be a finite number, got {v!r}")
            if (v <= lo if lo_open else v < lo) or v > hi:
                bound = f"> {lo:g}" if lo_open else f">= {lo:g}"
                rng = bound if math.isinf(hi) else f"{bound} and <= {hi:g} (the DBC range)"
                raise InputError(f"{where}: {key} must be {rng}, got {v:g}")
            object.__setattr__(self, key, float(v))

    @property
    def text(self) -> str:
        """The spec as ``--precrash`` takes it, every key given: ``off`` or
        ``on:scale=..,sigma_mps=..,lost_after_contact_ms=..`` (parsing it gives this spec back)."""
        if not self.enabled:
            return "off"
        keys = [f.name for f in fields(self) if f.name != "enabled"]
        return "on:" + ",".join(f"{k}={_number_text(getattr(self, k))}" for k in keys)

    @property
    def lost_after_contact_ticks(self) -> int:
        """``lost_after_contact_ms`` in whole ticks (rounded up: the target is never lost early)."""
        return math.ceil(self.lost_after_contact_ms * TICKS_PER_S / 1000.0 - 1e-9)


#: no pre-crash sensor
OFF = PreCrashSpec(enabled=False)
#: the default sensor (``--precrash on``)
DEFAULT = PreCrashSpec()


def _number_text(x: float) -> str:
    """Short text of ``x`` that parses back to exactly ``x``."""
    s = f"{x:g}"
    return s if float(s) == x else repr(x)


def parse_precrash(text: str) -> PreCrashSpec:
    """Parse ``off`` | ``on[:scale=..,sigma_mps=..,lost_after_contact_ms=..]``.

    Raises
    ------
    InputError
        Empty or unknown mode, keys after ``off``, an unknown key, a key given twice or without a
        value, a value that is not a finite number or out of its range; one line naming the key.
    """
    grammar = "off | on[:scale=..,sigma_mps=..,lost_after_contact_ms=..]"
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"empty precrash spec: expected {grammar}")
    t = text.strip()
    mode, colon, rest = t.partition(":")
    mode = mode.strip()
    if mode == "off":
        if colon:
            raise InputError(f"precrash '{t}': 'off' takes no keys")
        return OFF
    if mode != "on":
        raise InputError(f"precrash '{t}': unknown mode '{mode}' (expected {grammar})")
    allowed = [f.name for f in fields(PreCrashSpec) if f.name != "enabled"]
    values: dict[str, float] = {}
    for item in rest.split(",") if rest.strip() else ():
        key, eq, val = item.partition("=")
        key = key.strip()
        if key not in allowed:
            raise InputError(f"precrash '{t}': unknown key '{key}' (expected {', '.join(allowed)})")
        if key in values:
            raise InputError(f"precrash '{t}': {key} given twice")
        if not eq or not val.strip():
            raise InputError(f"precrash '{t}': {key} needs a value")
        try:
            v = float(val)
        except ValueError:
            raise InputError(f"precrash '{t}': {key}={val.strip()} is not a number") from None
        values[key] = v
    try:
        return PreCrashSpec(enabled=True, **values)
    except InputError as exc:
        raise InputError(f"precrash '{t}': {str(exc).removeprefix('precrash: ')}") from None


def true_closing_speed_mps(pulse) -> float:
    """The closing speed at contact (m/s): ``pulse.impact_speed_mps`` when the pulse gives it, else
    the velocity drop to the pulse's minimum velocity."""
    v = getattr(pulse, "impact_speed_mps", None)
    if v is None:
        v = -float(np.min(pulse.v_mps))
    return float(v)


def contact_tick(pulse) -> int | None:
    """The first tick with ``|a| > CONTACT_ACCEL_MPS2`` (None: the pulse never makes contact)."""
    hit = np.flatnonzero(np.abs(np.asarray(pulse.a_mps2)) > CONTACT_ACCEL_MPS2)
    return int(hit[0]) if hit.size else None


class PreCrashRadar:
    """The pre-crash sensor over one pulse (see the module docstring).

    Parameters
    ----------
    spec : PreCrashSpec
        The sensor; a disabled one sends nothing.
    pulse : sim.crash.pulses.Pulse
        The true crash pulse (100 us grid).
    seed : int
        Noise seed (>= 0): equal seeds give equal reports.

    Attributes
    ----------
    v_true_mps : float
        The true closing speed (m/s).
    contact_tick : int or None
        Tick of contact (None: no contact, or no positive closing speed: no target at all).
    lost_tick : int or None
        First tick whose frame says NO_TARGET after a track (``contact_tick`` + the lost delay).
    """

    def __init__(self, spec: PreCrashSpec, pulse, seed: int = 1) -> None:
        self.spec = spec
        self.v_true_mps = true_closing_speed_mps(pulse)
        k = contact_tick(pulse)
        self.contact_tick = k if k is not None and self.v_true_mps > 0.0 else None
        k = self.contact_tick
        self.lost_tick = None if k is None else k + spec.lost_after_contact_ticks
        self._rng = np.random.Generator(np.random.PCG64([int(seed), _SEED_STREAM]))

    def step(self, tick: int) -> tuple[int, float, float] | None:
        """The report due at ``tick``: ``(status, v_close_mps, v_close_sigma_mps)``, or None when no
        frame is due (or the sensor is disabled)."""
        if not self.spec.enabled or tick % CYCLE_TICKS:
            return None
        if self.lost_tick is None or tick >= self.lost_tick:
            return PRECRASH_NO_TARGET, 0.0, 0.0
        s = self.spec
        v = s.scale * self.v_true_mps + s.sigma_mps * float(self._rng.standard_normal())
        lo, hi = V_CLOSE_RANGE_MPS
        return PRECRASH_VALID, min(max(v, lo), hi), s.sigma_mps


__all__ = ["CONTACT_ACCEL_MPS2", "CYCLE_TICKS", "DEFAULT", "OFF", "PreCrashRadar", "PreCrashSpec",
           "contact_tick", "parse_precrash", "true_closing_speed_mps"]
