"""Actuator kinds a car could carry: their envelopes and the ``--actuator KIND[:key=value,...]`` spec.

Three kinds (defaults and sources in ``sim/params/actuators.toml``):

* ``ideal``: the paper's force source, any force in ``[f_min_n, f_max_n]`` in or out at any speed;
* ``semi-active``: a pay-out brake on the spool: its force acts only against pay-out, in
  ``[f_min_n, f_max_n]`` (the floor is the released brake's drag); webbing comes in only through the
  rewind spring and a pyrotechnic pretensioner (``pyro_*``) that the firmware fires once;
* ``electric``: a motor on the spool: up to ``f_max_n`` while holding or paying out; reeling in, at
  most ``p_max_w / |v|`` and nothing at ``|v| >= v_max_mps``; plus the same pretensioner.

A spec is ``KIND`` or ``KIND:key=value,...`` with keys in the units people use (``f_max_kn``,
``f_min_kn``, ``bandwidth_hz``, ``p_max_kw``, ``v_max_mps``, ``pyro_stroke_mm``, ``pyro_time_ms``,
``pyro_stall_kn``), only those the kind has. The TOML values are the defaults and the bounds: a
spec may make a device weaker, never stronger (a brake floor may be raised, a pretensioner slowed,
everything else lowered). Errors are :class:`rt.errors.InputError` with one line.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from pathlib import Path

from rt.errors import InputError
from rt.files import read_toml

KINDS = ("ideal", "semi-active", "electric")
#: the kind a controlled run gets when none is given
DEFAULT_CONTROLLED = "electric"
#: the kinds with a pyrotechnic pretensioner the firmware fires
PYRO_KINDS = ("semi-active", "electric")

PARAMS_FILE = Path(__file__).resolve().parents[1] / "params" / "actuators.toml"

#: user key -> (field, factor from the user's unit to SI)
_USER_KEYS = {
    "f_max_kn": ("f_max_n", 1e3),
    "f_min_kn": ("f_min_n", 1e3),
    "bandwidth_hz": ("bandwidth_hz", 1.0),
    "p_max_kw": ("p_max_w", 1e3),
    "v_max_mps": ("v_max_mps", 1.0),
    "pyro_stroke_mm": ("pyro_stroke_m", 1e-3),
    "pyro_time_ms": ("pyro_time_s", 1e-3),
    "pyro_stall_kn": ("pyro_stall_n", 1e3),
}
_FIELD_TO_KEY = {f: k for k, (f, _) in _USER_KEYS.items()}
#: fields whose TOML value is a LOWER bound (a higher value is the weaker device)
_BOUND_BELOW = ("f_min_n", "pyro_time_s")
#: fields a spec may set, per kind (the others are fixed by the TOML)
_SETTABLE = {
    "ideal": ("f_max_n", "bandwidth_hz"),
    "semi-active": ("f_min_n", "f_max_n", "bandwidth_hz", "pyro_stroke_m", "pyro_time_s", "pyro_stall_n"),
    "electric": ("f_max_n", "bandwidth_hz", "p_max_w", "v_max_mps", "pyro_stroke_m", "pyro_time_s",
                 "pyro_stall_n"),
}
_PYRO_FIELDS = ("pyro_stroke_m", "pyro_time_s", "pyro_stall_n")
_MOTOR_FIELDS = ("p_max_w", "v_max_mps")


@dataclass(frozen=True)
class ActuatorSpec:
    """The envelope of one belt actuator (SI units).

    Attributes
    ----------
    kind : {"ideal", "semi-active", "electric"}
    f_min_n, f_max_n : float
        Force range (N): what a command may ask for; for the brake, the floor is its drag.
    bandwidth_hz : float
        First-order lag of the force (Hz).
    f_rate_max_n_per_s : float
        Force-rate limit (N/s).
    p_max_w, v_max_mps : float or None
        Electric only: the largest power while reeling in (W) and the webbing speed at which the
        motor's pull is gone (m/s). None: no such limit (ideal) or no reel-in at all (semi-active).
    pyro_stroke_m, pyro_time_s, pyro_stall_n : float or None
        Pyrotechnic pretensioner (semi-active, electric): webbing stroke (m), time for the stroke
        (s), stall force (N). None: the kind has none (ideal).
    """

    kind: str
    f_min_n: float
    f_max_n: float
    bandwidth_hz: float
    f_rate_max_n_per_s: float
    p_max_w: float | None = None
    v_max_mps: float | None = None
    pyro_stroke_m: float | None = None
    pyro_time_s: float | None = None
    pyro_stall_n: float | None = None

    @property
    def has_pyro(self) -> bool:
        return self.pyro_stroke_m is not None

    @property
    def label(self) -> str:
        """The name every output shows: the kind, and any value that differs from its default
        (in the spec's own units), e.g. ``electric`` or ``electric:p_max_kw=2``."""
        default = default_spec(self.kind)
        changed = []
        for f in _SETTABLE[self.kind]:
            v = getattr(self, f)
            if v != getattr(default, f):
                key = _FIELD_TO_KEY[f]
                changed.append(f"{key}={v / _USER_KEYS[key][1]:g}")
        return self.kind + (":" + ",".join(changed) if changed else "")

    def to_design(self) -> dict:
        """The envelope as the design file's ``actuator`` entries (SI; only the kind's own keys)."""
        d = {"kind": self.kind}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name != "kind" and v is not None:
                d[f.name] = float(v)
        return d

    @classmethod
    def from_design(cls, d: dict) -> ActuatorSpec:
        """The spec a design file's ``actuator`` section records (other keys, e.g. ``delay_ticks``,
        are ignored); checked as a spec is."""
        if not isinstance(d, dict) or d.get("kind") not in KINDS:
            kind = d.get("kind") if isinstance(d, dict) else None
            raise InputError(f"design actuator kind {kind!r} is not one of {', '.join(KINDS)}")
        kind = d["kind"]
        default = default_spec(kind)
        values = {}
        for f in fields(cls):
            if f.name == "kind":
                continue
            want = getattr(default, f.name) is not None
            if want != (f.name in d):
                raise InputError(f"design actuator ({kind}): key {f.name!r} "
                                 f"{'missing' if want else 'does not belong to this kind'}")
            if want:
                values[f.name] = d[f.name]
        spec = cls(kind=kind, **values)
        _check(spec, f"design actuator ({kind})")
        return spec

    # ----------------------------------------------------------------- the envelope
    def force_max_n(self, v_payout_mps: float) -> float:
        """The largest belt force (N) the device can hold while the webbing moves at
        ``v_payout_mps`` (m/s, positive paying out, the ``x_belt_m`` sign of docs/REFERENCE.md): the
        whole range while holding or paying out; reeling in, ``f_max_n`` for the ideal source, 0 for
        the brake (only the rewind spring pulls, which is not the actuator), and for the motor
        ``min(f_max_n, p_max_w / |v|)`` below ``v_max_mps`` and 0 at or above it."""
        if v_payout_mps >= 0.0 or self.kind == "ideal":
            return self.f_max_n
        if self.kind == "semi-active":
            return 0.0
        v_in = -v_payout_mps
        if v_in >= self.v_max_mps:
            return 0.0
        return min(self.f_max_n, self.p_max_w / v_in)


@functools.cache
def _defaults() -> dict[str, ActuatorSpec]:
    raw = read_toml(PARAMS_FILE, "actuator parameters")
    where = f"actuator parameters {PARAMS_FILE.name}"
    if raw.get("format") != "activebelt-actuators" or raw.get("version") != 1:
        raise InputError(f"{where}: not an activebelt-actuators version 1 file")
    out = {}
    for kind in KINDS:
        table = raw.get(kind)
        if not isinstance(table, dict):
            raise InputError(f"{where}: no table [{kind}]")
        values = {}
        for name, entry in table.items():
            if not (isinstance(entry, dict) and {"value", "unit", "source"} <= entry.keys()):
                raise InputError(f"{where}: [{kind}] {name} needs value, unit and source")
            v = entry["value"]
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise InputError(f"{where}: [{kind}] {name} is not a number")
            values[name] = float(v)
        try:
            spec = ActuatorSpec(kind=kind, **values)
        except TypeError:
            raise InputError(f"{where}: [{kind}] has an unknown or missing parameter") from None
        _check(spec, f"{where} [{kind}]", bounds=False)
        out[kind] = spec
    return out


def default_spec(kind: str = DEFAULT_CONTROLLED) -> ActuatorSpec:
    """The kind with its TOML defaults."""
    if kind not in KINDS:
        raise InputError(f"unknown actuator kind {kind!r}: expected {', '.join(KINDS)}")
    return _defaults()[kind]


def _check(spec: ActuatorSpec, where: str, *, bounds: bool = True) -> None:
    """Every value finite and > 0 (the floors >= 0), the floor below the maximum and, with
    ``bounds``, no value beyond its TOML default in the stronger direction."""
    for f in fields(spec):
        v = getattr(spec, f.name)
        if f.name == "kind" or v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise InputError(f"{where}: {f.name} must be a finite number, got {v!r}")
        if not (v >= 0.0 if f.name == "f_min_n" else v > 0.0):
            raise InputError(f"{where}: {f.name} must be > 0, got {v!r}")
    if not spec.f_min_n < spec.f_max_n:
        raise InputError(f"{where}: f_min_n = {spec.f_min_n:g} N must be below f_max_n = {spec.f_max_n:g} N")
    if bounds:
        d = default_spec(spec.kind)
        for f in fields(spec):
            v, lim = getattr(spec, f.name), getattr(d, f.name)
            if f.name == "kind" or v is None:
                continue
            below = f.name in _BOUND_BELOW
            if (v < lim) if below else (v > lim):
                raise InputError(f"{where}: {f.name} = {v:g} is {'below' if below else 'above'}"
                                 f" the {spec.kind} limit {lim:g} (sim/params/actuators.toml)")


def parse_actuator(spec: str) -> ActuatorSpec:
    """Parse ``KIND`` or ``KIND:key=value,...`` (see the module docstring).

    Raises
    ------
    InputError
        Unknown kind or key, a key given twice or without a value, a value that is not a finite
        number, zero or negative, or beyond the kind's limit; one line naming the problem.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise InputError(f"empty actuator spec: expected {' | '.join(KINDS)}[:key=value,...]")
    text = spec.strip()
    kind, _, rest = text.partition(":")
    kind = kind.strip()
    if kind not in KINDS:
        raise InputError(f"actuator '{text}': unknown kind '{kind}' (expected {', '.join(KINDS)})")
    base = default_spec(kind)
    allowed = {_FIELD_TO_KEY[f]: f for f in _SETTABLE[kind]}
    values: dict[str, float] = {}
    for item in rest.split(",") if rest.strip() else ():
        key, eq, val = item.partition("=")
        key = key.strip()
        if key not in allowed:
            raise InputError(f"actuator '{text}': unknown key '{key}' for {kind} "
                             f"(expected {', '.join(allowed)})")
        name = allowed[key]
        if name in values:
            raise InputError(f"actuator '{text}': {key} given twice")
        if not eq or not val.strip():
            raise InputError(f"actuator '{text}': {key} needs a value")
        try:
            v = float(val)
        except ValueError:
            raise InputError(f"actuator '{text}': {key}={val.strip()} is not a number") from None
        if not math.isfinite(v) or v <= 0.0:
            raise InputError(f"actuator '{text}': {key} must be a finite number > 0, got {val.strip()}")
        factor = _USER_KEYS[key][1]
        lim = getattr(base, name) / factor  # compared in the user's unit: 100 mm is the 0.1 m limit
        below = name in _BOUND_BELOW
        if (v < lim * (1 - 1e-12)) if below else (v > lim * (1 + 1e-12)):
            raise InputError(f"actuator '{text}': {key}={v:g} is {'below' if below else 'above'} the "
                             f"{kind} limit {lim:g} (sim/params/actuators.toml)")
        # the limit itself, given in the user's unit, is the default exactly (no rounding past it)
        values[name] = getattr(base, name) if abs(v - lim) <= 1e-12 * lim else v * factor
    out = ActuatorSpec(**{**{f.name: getattr(base, f.name) for f in fields(base)}, **values})
    _check(out, f"actuator '{text}'")
    return out


__all__ = ["ActuatorSpec", "DEFAULT_CONTROLLED", "KINDS", "PYRO_KINDS", "default_spec", "parse_actuator"]
