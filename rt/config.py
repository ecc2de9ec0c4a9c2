"""Design file (``design.json``) schema, loader and hash for the firmware core.

The control-design work (``sim/design``) writes ``design.json``; the core reads it once, at configure
time, through :func:`load_design`, which checks everything so that the real-time step never has to.

Schema, version 6 (SI units; matrices are lists of rows; every number finite)::

    format: "activebelt-design"
    version: 6           # 2 added controller.kp_n_per_mps2; 3 the actuator's kind and envelope, thorax;
                         # 4 the on-line reference and velocity-change crash detection;
                         # 5 the schedule section and the sensors' transport ages;
                         # 6 the pretensioner's hand-over (reference.hold_a_bar_mps2)
    hash: str            # lowercase hex sha256, see design_hash()
    generator: str       # who made the file (free text)
    ts_s: 1e-4           # the tick; the model is discretized (ZOH) at this period
    sizes: {nx: int>=1, nu: 2, ny: 1, nz: 2}
    model:               # discrete, deviations from the pre-crash equilibrium
      A: nx x nx, B: nx x nu, C: ny x nx, D: ny x nu, Cz: nz x nx, Dz: nz x nu
      u_eq: [f_eq_n, 0.0]        # u = [f_belt_n, a_veh_mps2]; f_eq_n in [0, f_max_n] (the belt force
                                 # at equilibrium: below a brake's floor, the rewind spring holds it)
      y_eq: [x_belt_eq_m]        # y = [x_belt_m]
      z_eq: [a_chest_eq_mps2, chest_deflection_eq_m]   # z = [a_chest_mps2, chest_deflection_m]
    observer:
      M: nx x ny   # filter ("current") gain: x_post = x_prior + M (y - C x_prior - D u)
      L: nx x ny   # predictor gain, must equal A M (cross-check, not used at run time)
                 # stable: spectral radius of (I - M C) A and of (I - M C) A^p < 1,
                 # p = sensors.encoder_period_ticks (the core corrects only every p ticks)
    controller:
      k_n_per_mps: >0            # F = F_ff + K * integral(e) dt + Kp * e,  e = a_chest - a_ref
      kp_n_per_mps2: >=0         # Kp (0: the paper's pure integral controller)
      f_min_n: >=0, f_max_n: >f_min_n          # within the actuator's range
      f_rate_max_n_per_s: >0
      f_pretension_n: in [f_min_n, f_max_n]    # STANDBY command
      f_fallback_n: in [f_min_n, f_max_n]      # SAFE command (load-limiter level)
      feedforward: "none" | "pretension"       # F_ff = 0 or f_pretension_n
    reference:           # one of two kinds (rt/reference.py)
      kind: "online"     # the firmware's plan, re-made during the crash from what the sensors see
      s_plan_m: >0                     # space the plan may use, in the observer's excursion (m)
      v_design_mps: >0                 # total velocity change assumed without a usable PreCrash
      restitution: in [0, 1]           # rebound assumed on top of a PreCrash closing speed
      a_floor_mps2: >0                 # least vehicle deceleration the plan assumes ahead
      shape_factor: in (0, 1]          # mean over peak deceleration of the pulse assumed ahead
      jerk_max_mps3: >0                # reference rate limit
      a_max_mps2: >0                   # largest deceleration the plan asks for
      replan_ticks: int>=1             # re-plan period
      end_accel_mps2: in (0, a_floor]  # the pulse is over below this deceleration ...
      end_ticks: int>=1                # ... held this long
      te_max_s: in (0, 10]             # the reference ends at the latest here
      precrash_k_sigma: >=0            # closing speed taken as v + k sigma
      precrash_max_age_ticks: int>=1   # a PreCrash sample older than this is not used
      excursion_rows: 2 x nx           # chest excursion (m) and its rate (m/s) from the observer state
      hold_a_bar_mps2: >0              # the pretensioner's hand-over: the stiffest rest of a pulse
                                       # assumed (least mean deceleration) when it decides (rt.core)
      t_rest_max_s: >=1e-3 (optional)  # the longest the rest of a pulse may last: its mean
                                       # deceleration ahead is assumed at least (speed still to
                                       # lose) / t_rest_max_s (absent: no such floor)
    or
      kind: "force-plan" # the same plan's keys, and the belt force it sets (rt/reference.py)
      a_bar_min_mps2: >0               # least mean deceleration assumed for the rest of the pulse
      plan_step_ticks: int>=1          # the prediction's sample period
      plan_rows: n x nx                # e0 A^(i step), i = 1..n: excursion from the state
      plan_force_gain: n, each < 0     # excursion per newton held from now on (m/N)
      plan_vehicle_gain: n + 1, [0]=0  # excursion per m/s^2 of vehicle acceleration held (m s^2/m)
      rest_jerk_mps3: in [1, 1e7] (optional)  # the rest of the pulse assumed to build up from each re-plan at
                                       # this rate to a_bar_min (absent: a_bar_min at once)
      # optional, all three or none: the mass rule (rt/reference.py ForcePlanReference.occupant_mass)
      plan_mass_kg: in (0, 250]        # the model's occupant mass as the OccupantClass frame carries it
      plan_mass_exponent: in [0, 4]    # planned space / r**exponent, r = frame mass / plan_mass_kg
      plan_mass_ratio_max: in [1, 2]   # r is held in [1, plan_mass_ratio_max]
    or
      kind: "table"      # the per-pulse (clairvoyant) trapezoid a_ref(t) = -a_opt * shape(t)
      a_opt_mps2: >=0, t0_s <= t1_s <= t2_s <= te_s, 0 <= t0_s, t0_s < te_s <= 10
    safety:
      crash_detect_dv_mps: >0          # fire when the vehicle lost this much speed (m/s) ...
      crash_detect_window_ticks: int>=1   # ... within this window (a multiple of accel_period_ticks)
      crash_detect_delay_ticks: int>=0 # confirmation time between the decision and ACTIVE
      encoder_timeout_ticks, accel_timeout_ticks, actuator_timeout_ticks: int>=1
      e2e_error_budget: int in 0..1000, e2e_window_ticks: int>=1
      x_belt_range_m: [lo, hi], a_veh_range_mps2: [lo, hi]   # lo < hi
      # optional, all three or none: detection armed by a valid, fresh PreCrash (rt/state_machine.py)
      precrash_arm_mps: >0             # a closing speed at least this arms ...
      crash_detect_armed_dv_mps: >0    # ... the rule: this speed lost (m/s) ...
      crash_detect_armed_window_ticks: int>=1  # ... within this window (multiple of the accel
                                       # period, at most crash_detect_window_ticks)
    sensors:
      encoder_period_ticks: int>=1 (<= encoder_timeout_ticks)
      accel_period_ticks: int>=1 (<= accel_timeout_ticks)
      encoder_resolution_m: >0, accel_noise_mps2: >=0
      accel_delay_s: in [0, 10 accel periods]  # the crash sensor's stated delay (anti-alias filter
                                               # and frame age): >= accel_age_ticks ticks
      encoder_age_ticks: int>=0  # = ceil(schedule.encoder_wcrt_us / tick): the sample the core gets at
                                 # tick k was taken at k - age (the observer's model holds the age)
      accel_age_ticks: int>=0    # = ceil(schedule.accel_wcrt_us / tick)
    actuator:            # the device's kind and envelope (sim/devices/actuator_kinds.py, actuators.toml)
      kind: "ideal" | "semi-active" | "electric"
      bandwidth_hz: >0, delay_ticks: int in 0..1000            # the core adds 1 tick (see rt.core);
                         # 1 + delay_ticks = max(1, ceil((exec_budget_us + command_wcrt_us) / tick))
      f_min_n: >=0, f_max_n: >f_min_n, f_rate_max_n_per_s: >0  # the device's force range and rate
      pyro_stroke_m, pyro_time_s, pyro_stall_n: >0     # semi-active and electric only: pretensioner
      p_max_w, v_max_mps: >0                           # electric only: reel-in power and speed limits
    thorax: {deflection_limit_m: >0, k_deflection_n_per_m: >=0}   # chest-deflection limit and gain
    schedule:            # what the delays are derived from (sim/design/schedule.py), us
      exec_budget_us: in (0, one tick]   # the controller node's STATED execution budget per tick
      encoder_wcrt_us, accel_wcrt_us, command_wcrt_us: in [0, 10 ms]   # WCRTs of BeltEncoder,
                                         # CrashSensor, ActuatorCmd on the DBC schedule
    meta: {...}          # optional object, free-form inside, covered by the hash, ignored by the core

Design sets (an occupant-classified firmware: one design per OccupantClass class and a fallback
class) are :func:`load_design_set`'s, format ``activebelt-design-set`` (schema in its docstring);
:func:`make_design_set` builds one, :func:`load_design_or_set` takes either.

``load_design`` takes the dict, a path (str or Path) to the JSON file, or the generated table
module. Unknown keys are rejected (a typo must not silently drop a limit), except inside ``meta``.
Integers must be JSON integers (not 2.0, not true). This module uses only the standard library and
numpy, so ``sim`` may import :func:`design_hash` to stamp the files it writes.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, fields

import numpy as np

from rt.enums import OCCUPANT_CLASSES, OCCUPANT_MASS_MAX_KG, TICK_S, TICK_US
from rt.errors import InputError
from rt.files import MAX_JSON_BYTES, read_json

FORMAT = "activebelt-design"
VERSION = 6
#: the actuator kinds (sim/devices/actuator_kinds.py holds their envelopes) and the extra keys each one has
ACTUATOR_KINDS = ("ideal", "semi-active", "electric")
_PYRO_KEYS = ("pyro_stroke_m", "pyro_time_s", "pyro_stall_n")
_MOTOR_KEYS = ("p_max_w", "v_max_mps")
_ACTUATOR_EXTRA = {"ideal": (), "semi-active": _PYRO_KEYS, "electric": _PYRO_KEYS + _MOTOR_KEYS}
TS_S = TICK_S
#: longest reference (s); bounds the a_ref table the controller allocates at configure time
TE_MAX_S = 10.0
#: longest WCRT a schedule section may state (us)
WCRT_MAX_US = 10_000.0


class DesignError(InputError):
    """A design that the core must not run. The message is one line naming the problem.

    A subclass of :class:`rt.errors.InputError`, so a front end's ``except InputError`` catches it.
    """


# --------------------------------------------------------------------------------------------- data


@dataclass(frozen=True)
class Model:
    """Discrete deviation model (ZOH at ``ts_s``): the design file's ``model`` block, the one record of
    these arrays (``sim.design.observer.ObserverModel`` is this record and the design's bookkeeping of
    its states). :func:`load_design` gives read-only float64 arrays."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Cz: np.ndarray
    Dz: np.ndarray
    u_eq: np.ndarray
    y_eq: np.ndarray
    z_eq: np.ndarray


#: the ``model`` block's fields, in order: the design file's keys
MODEL_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(Model))


@dataclass(frozen=True)
class ObserverGains:
    """Steady-state Kalman gains: ``M`` filter (current) gain, ``L = A M`` predictor gain."""

    M: np.ndarray
    L: np.ndarray


@dataclass(frozen=True)
class ControllerParams:
    """Integral belt-force controller with an optional proportional term (N, N/(m/s), N/(m/s^2), N/s)."""

    k_n_per_mps: float
    kp_n_per_mps2: float
    f_min_n: float
    f_max_n: float
    f_rate_max_n_per_s: float
    f_pretension_n: float
    f_fallback_n: float
    feedforward: str


@dataclass(frozen=True)
class Reference:
    """Trapezoidal chest-acceleration reference (``kind = "table"``); ``a_opt_mps2`` is the magnitude."""

    a_opt_mps2: float
    t0_s: float
    t1_s: float
    t2_s: float
    te_s: float
    kind: str = "table"

    def a_ref_mps2(self, t_s: float) -> float:
        """Reference chest acceleration (m/s^2, <= 0) at ``t_s`` seconds after crash detection."""
        a = self.a_opt_mps2
        if t_s < self.t0_s or t_s >= self.te_s:
            return 0.0
        if t_s < self.t1_s:  # implies t1 > t0, no division by zero
            return -a * (t_s - self.t0_s) / (self.t1_s - self.t0_s)
        if t_s <= self.t2_s:
            return -a
        return -a * (self.te_s - t_s) / (self.te_s - self.t2_s)  # t2 < t < te


@dataclass(frozen=True)
class OnlineRef:
    """Parameters of the on-line reference (``reference.kind = "online"``, see :mod:`rt.reference`)."""

    s_plan_m: float
    v_design_mps: float
    restitution: float
    a_floor_mps2: float
    shape_factor: float
    jerk_max_mps3: float
    a_max_mps2: float
    replan_ticks: int
    end_accel_mps2: float
    end_ticks: int
    te_max_s: float
    precrash_k_sigma: float
    precrash_max_age_ticks: int
    excursion_rows: np.ndarray
    hold_a_bar_mps2: float
    t_rest_max_s: float | None = None
    kind: str = "online"


@dataclass(frozen=True)
class ForcePlanRef(OnlineRef):
    """The on-line plan that sets the belt force (``reference.kind = "force-plan"``, see
    :class:`rt.reference.ForcePlanReference`): the on-line plan's keys and the linear model's
    excursion prediction sampled every ``plan_step_ticks`` ticks.

    With the mass rule (``plan_mass_kg`` > 0; the three ``plan_mass_*`` keys are optional, all or
    none): at crash detection the occupant's mass estimate of the OccupantClass frame that chose
    the design sets ``r = m / plan_mass_kg``, held in ``[1, plan_mass_ratio_max]``; the plan then
    uses the space ``s_plan_m / r**plan_mass_exponent`` and asks ``r`` times the force increment
    (:meth:`rt.reference.ForcePlanReference.occupant_mass`). Without it (0) ``r`` is 1.

    With ``rest_jerk_mps3`` > 0 (optional) the stiffest rest the plan assumes (``a_bar_min_mps2``)
    builds up from each re-plan at that rate instead of starting at once (0: absent; the rising rest
    of :class:`rt.reference.ForcePlanReference`)."""

    a_bar_min_mps2: float = 0.0
    plan_step_ticks: int = 1
    plan_rows: np.ndarray = None
    plan_force_gain: np.ndarray = None
    plan_vehicle_gain: np.ndarray = None
    plan_mass_kg: float = 0.0
    plan_mass_exponent: float = 0.0
    plan_mass_ratio_max: float = 1.0
    rest_jerk_mps3: float = 0.0
    kind: str = "force-plan"


@dataclass(frozen=True)
class Safety:
    """Crash detection and fault thresholds (ticks of ``ts_s``)."""

    crash_detect_dv_mps: float
    crash_detect_window_ticks: int
    crash_detect_delay_ticks: int
    encoder_timeout_ticks: int
    accel_timeout_ticks: int
    actuator_timeout_ticks: int
    e2e_error_budget: int
    e2e_window_ticks: int
    x_belt_range_m: tuple[float, float]
    a_veh_range_mps2: tuple[float, float]
    #: detection armed by PreCrash (0: not armed, the design has none)
    precrash_arm_mps: float = 0.0
    crash_detect_armed_dv_mps: float = 0.0
    crash_detect_armed_window_ticks: int = 0


#: the safety section's optional keys: detection armed by PreCrash (all three or none)
_ARMED_KEYS = ("precrash_arm_mps", "crash_detect_armed_dv_mps", "crash_detect_armed_window_ticks")


@dataclass(frozen=True)
class Sensors:
    """Sensor rates and quality (informative for the core except the periods and the delay)."""

    encoder_period_ticks: int
    accel_period_ticks: int
    encoder_resolution_m: float
    accel_noise_mps2: float
    accel_delay_s: float
    encoder_age_ticks: int = 0
    accel_age_ticks: int = 0


@dataclass(frozen=True)
class Actuator:
    """The belt actuator: kind, lag (Hz), pure delay (ticks, used by the observer) and envelope.

    ``p_max_w`` / ``v_max_mps`` are ``inf`` where the kind has no such limit (ideal; the brake
    cannot reel in at all, see ``kind``); ``pyro_stroke_m`` is 0 without a pretensioner.
    """

    kind: str
    bandwidth_hz: float
    delay_ticks: int
    f_min_n: float
    f_max_n: float
    f_rate_max_n_per_s: float
    p_max_w: float = math.inf
    v_max_mps: float = math.inf
    pyro_stroke_m: float = 0.0
    pyro_time_s: float = 0.0
    pyro_stall_n: float = 0.0

    @property
    def has_pyro(self) -> bool:
        """The device has a pyrotechnic pretensioner the firmware fires on crash detection."""
        return self.pyro_stroke_m > 0.0


@dataclass(frozen=True)
class Thorax:
    """Chest-deflection design limit (m) and the controller's deflection gain (N/m, 0: none)."""

    deflection_limit_m: float
    k_deflection_n_per_m: float


@dataclass(frozen=True)
class Schedule:
    """What the design's delays come from (us): the controller node's stated execution budget and
    the worst-case response times of the frames the delays are made of."""

    exec_budget_us: float
    encoder_wcrt_us: float
    accel_wcrt_us: float
    command_wcrt_us: float


def ticks_for(time_us: float) -> int:
    """Whole ticks to cover ``time_us`` (>= 0): the first tick boundary at or after it (a float sum
    within 1e-9 tick of a boundary counts as the boundary; ``sim.design.schedule`` rounds the same way)."""
    return max(0, math.ceil(time_us / TICK_US - 1e-9))


@dataclass(frozen=True)
class Design:
    """A validated design. Build it with :func:`load_design` only."""

    hash: str
    generator: str
    ts_s: float
    nx: int
    nu: int
    ny: int
    nz: int
    model: Model
    observer: ObserverGains
    controller: ControllerParams
    reference: Reference | OnlineRef | ForcePlanRef
    safety: Safety
    sensors: Sensors
    actuator: Actuator
    thorax: Thorax
    schedule: Schedule


# ------------------------------------------------------------------------------------------ hashing


def _plain(obj):
    """Turn numpy containers/scalars into JSON types so a producer may hash what it is about to write."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    return obj


def design_hash(obj: dict) -> str:
    """sha256 (hex) of the canonical JSON of ``obj`` without its ``hash`` field.

    Canonical JSON: ``json.dumps(obj, sort_keys=True, separators=(',', ':'))`` (floats by Python
    ``repr``, which round-trips, so the hash survives a write/read of the file).
    """
    body = {k: v for k, v in _plain(obj).items() if k != "hash"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


# --------------------------------------------------------------------------------------- validation

_TOP = {"format", "version", "hash", "generator", "ts_s", "sizes", "model", "observer", "controller",
        "reference", "safety", "sensors", "actuator", "thorax", "schedule"}
_SECTIONS = {
    "sizes": {"nx", "nu", "ny", "nz"},
    "model": set(MODEL_FIELDS),
    "observer": {"M", "L"},
    "controller": {"k_n_per_mps", "kp_n_per_mps2", "f_min_n", "f_max_n", "f_rate_max_n_per_s",
                   "f_pretension_n", "f_fallback_n", "feedforward"},
    "safety": {"crash_detect_dv_mps", "crash_detect_window_ticks", "crash_detect_delay_ticks",
               "encoder_timeout_ticks",
               "accel_timeout_ticks", "actuator_timeout_ticks", "e2e_error_budget", "e2e_window_ticks",
               "x_belt_range_m", "a_veh_range_mps2"},
    "sensors": {"encoder_period_ticks", "accel_period_ticks", "encoder_resolution_m", "accel_noise_mps2",
                "accel_delay_s", "encoder_age_ticks", "accel_age_ticks"},
    "thorax": {"deflection_limit_m", "k_deflection_n_per_m"},
    "schedule": {f.name for f in fields(Schedule)},
}
_TABLE_KEYS = {"kind", "a_opt_mps2", "t0_s", "t1_s", "t2_s", "te_s"}
_ONLINE_INTS = ("replan_ticks", "end_ticks", "precrash_max_age_ticks")
#: the shortest rest of a pulse a plan may assume (s): a millisecond, the re-plan period of the
#: shipped designs; it also keeps 1 / t_rest_max_s a normal float32 in the generated C step
T_REST_MIN_S = 1e-3
#: the on-line plan's keys a design may leave out (absent: the plan has no such assumption)
_ONLINE_OPTIONAL = frozenset({"t_rest_max_s"})
_ONLINE_KEYS = {f.name for f in fields(OnlineRef)} - _ONLINE_OPTIONAL
#: the force plan's mass rule (ForcePlanRef): all three keys or none (none: no rule)
_PLAN_MASS_KEYS = ("plan_mass_kg", "plan_mass_exponent", "plan_mass_ratio_max")
#: the mass rule's largest exponent and ratio: r**p stays within 2**4 = 16, so the planned space it
#: divides is never 0 and pow never overflows (an estimate twice the model's mass is another occupant,
#: which the class tells)
PLAN_MASS_EXPONENT_MAX = 4.0
PLAN_MASS_RATIO_MAX = 2.0
#: the rising rest's range (m/s^3): below 1 m/s^3 it rises 0.2 mm/s^2 over a 0.2 s horizon (a float32
#: step would round its rise per sample to nothing), above 1e7 m/s^3 (about 1e6 g/s) it is the stiffest
#: rest at once within the first sample
REST_JERK_MIN_MPS3, REST_JERK_MAX_MPS3 = 1.0, 1e7
_PLAN_OPTIONAL = frozenset({"rest_jerk_mps3"})
_PLAN_KEYS = {f.name for f in fields(ForcePlanRef)} - _ONLINE_OPTIONAL - set(_PLAN_MASS_KEYS) - _PLAN_OPTIONAL
#: longest prediction a force plan may carry (samples): bounds the per-re-plan work
PLAN_MAX_SAMPLES = 1000
_ACTUATOR_KEYS = {"kind", "bandwidth_hz", "delay_ticks", "f_min_n", "f_max_n", "f_rate_max_n_per_s"}


def _name(where: str, key: str = "") -> str:
    """``design.where.key`` without empty parts (``where`` "" is the top level)."""
    return ".".join(["design", *(p for p in (where, key) if p)])


def _keys(d, expected: set, where: str, optional: frozenset = frozenset()) -> None:
    if not isinstance(d, dict):
        raise DesignError(f"{_name(where)} must be an object")
    missing = sorted(expected - d.keys())
    if missing:
        raise DesignError(f"{_name(where)} is missing key '{missing[0]}'")
    unknown = sorted(d.keys() - expected - optional)
    if unknown:
        raise DesignError(f"{_name(where)} has unknown key '{unknown[0]}'")


def _num(d: dict, key: str, where: str) -> float:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise DesignError(f"{_name(where, key)} must be a number")
    v = float(v)
    if not math.isfinite(v):
        raise DesignError(f"{_name(where, key)} is not finite")
    return v


def _int(d: dict, key: str, where: str, lo: int) -> int:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise DesignError(f"{_name(where, key)} must be an integer")
    if v < lo:
        raise DesignError(f"{_name(where, key)} = {v} must be >= {lo}")
    return v


def _mat(d: dict, key: str, where: str, shape: tuple[int, ...]) -> np.ndarray:
    v = d[key]
    ok = isinstance(v, list) and all(
        isinstance(e, (int, float)) and not isinstance(e, bool) for e in _flat(v, len(shape))
    )
    if not ok:
        raise DesignError(f"{_name(where, key)} must be a list of numbers with shape {shape}")
    a = np.array(v, dtype=np.float64)
    if a.shape != shape:
        raise DesignError(f"{_name(where, key)} has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise DesignError(f"{_name(where, key)} has non-finite entries")
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _flat(v, depth: int):
    """Leaves of a nested list of the given depth; a non-list where a list belongs yields None."""
    if depth == 0:
        yield v
        return
    if not isinstance(v, list):
        yield None
        return
    for e in v:
        yield from _flat(e, depth - 1)


def _range(d: dict, key: str, where: str) -> tuple[float, float]:
    v = d[key]
    if not (isinstance(v, list) and len(v) == 2):
        raise DesignError(f"{_name(where, key)} must be [lo, hi]")
    lo, hi = _num({"lo": v[0]}, "lo", f"{where}.{key}"), _num({"hi": v[1]}, "hi", f"{where}.{key}")
    if not lo < hi:
        raise DesignError(f"{_name(where, key)} = [{lo}, {hi}] needs lo < hi")
    return lo, hi


def read_design_json(path) -> dict:
    """The JSON object of a design file, not yet validated: the one reader of design files.

    Through :func:`rt.files.read_json`: a regular file of at most 16 MiB, UTF-8, nested at most 64
    levels, no key repeated in an object.

    Raises
    ------
    DesignError
        One line naming the file and the problem.
    """
    try:
        d = read_json(path, "design file", MAX_JSON_BYTES)
    except InputError as e:  # as a DesignError: the core's callers catch that
        raise DesignError(str(e)) from None
    if not isinstance(d, dict):
        raise DesignError(f"design file {os.fspath(path)} does not hold a JSON object")
    return d


def _read(obj) -> dict:
    if isinstance(obj, dict):
        return obj
    if isinstance(obj, (str, os.PathLike)):
        return read_design_json(obj)
    as_dict = getattr(obj, "as_dict", None)
    if callable(as_dict):  # a generated table module, e.g. rt._generated.design_tables
        d = as_dict()
        if isinstance(d, dict):
            return d
    raise DesignError(f"a design is a dict, a path or a generated table module, not {type(obj).__name__}")


def _check_version_and_hash(d: dict, version: int, file_what: str, hash_what: str, hint: str = "") -> str:
    """The ``hash`` of a design file or a design set, checked with its integer ``version``: it is
    :func:`design_hash` of the content; else a one-line DesignError naming ``file_what`` / ``hash_what``."""
    ver = d.get("version")
    if isinstance(ver, bool) or not isinstance(ver, int) or ver != version:
        raise DesignError(f"{file_what} version {ver} is not supported (expected {version}{hint})")
    h = d.get("hash")
    if not isinstance(h, str) or len(h) != 64 or any(c not in "0123456789abcdef" for c in h):
        raise DesignError(f"{hash_what} hash must be 64 lowercase hex digits (sha256)")
    actual = design_hash(d)
    if h != actual:
        raise DesignError(f"{hash_what} hash mismatch: file says {h}, content gives {actual}")
    return h


def load_design(obj) -> Design:
    """Validate a design and return it as a frozen :class:`Design`.

    ``obj`` is a dict, a path to ``design.json``, or the generated table module
    (``rt._generated.design_tables``, which has ``as_dict()``).

    Raises
    ------
    DesignError
        One line naming the first problem found: format/version, hash, missing/unknown keys, types,
        shapes, non-finite numbers, inconsistent limits, unstable observer.
    """
    d = _read(obj)
    if d.get("format") != FORMAT:
        raise DesignError(f"not an activebelt design (format {d.get('format')!r}, expected {FORMAT!r})")
    h = _check_version_and_hash(d, VERSION, "design file", "design",
                            "; regenerate it with 'activebelt design'")
    _keys(d, _TOP, "", optional=frozenset({"meta"}))
    if "meta" in d and not isinstance(d["meta"], dict):
        raise DesignError("design.meta must be an object")
    for name, keys in _SECTIONS.items():
        if name != "reference":
            _keys(d[name], keys, name, optional=frozenset(_ARMED_KEYS) if name == "safety" else frozenset())
    if not isinstance(d["generator"], str):
        raise DesignError("design.generator must be a string")
    ts = _num(d, "ts_s", "")
    if abs(ts - TS_S) > 1e-12:
        raise DesignError(f"design.ts_s = {ts} but the core ticks at {TS_S} s")

    s = d["sizes"]
    nx = _int(s, "nx", "sizes", 1)
    for k, n in (("nu", 2), ("ny", 1), ("nz", 2)):
        if _int(s, k, "sizes", 0) != n:
            raise DesignError(f"design.sizes.{k} = {s[k]}, the core needs {n}")
    nu, ny, nz = 2, 1, 2

    m = d["model"]
    model = Model(
        A=_mat(m, "A", "model", (nx, nx)), B=_mat(m, "B", "model", (nx, nu)),
        C=_mat(m, "C", "model", (ny, nx)), D=_mat(m, "D", "model", (ny, nu)),
        Cz=_mat(m, "Cz", "model", (nz, nx)), Dz=_mat(m, "Dz", "model", (nz, nu)),
        u_eq=_mat(m, "u_eq", "model", (nu,)), y_eq=_mat(m, "y_eq", "model", (ny,)),
        z_eq=_mat(m, "z_eq", "model", (nz,)),
    )
    if model.u_eq[1] != 0.0:
        raise DesignError(f"design.model.u_eq[1] (a_veh at equilibrium) = {model.u_eq[1]}, must be 0")

    sensors = _sensors(d["sensors"])
    o = d["observer"]
    obs = ObserverGains(M=_mat(o, "M", "observer", (nx, ny)), L=_mat(o, "L", "observer", (nx, ny)))
    _check_observer(model, obs, sensors.encoder_period_ticks)

    ctrl = _controller(d["controller"])
    if not 0.0 <= model.u_eq[0] <= ctrl.f_max_n:
        raise DesignError(f"design.model.u_eq[0] = {model.u_eq[0]} N is outside [0, f_max_n]")
    ref = _reference(d["reference"], nx)
    safety = _safety(d["safety"], sensors)
    act = _actuator(d["actuator"])
    if not (act.f_min_n <= ctrl.f_min_n and ctrl.f_max_n <= act.f_max_n):
        raise DesignError(f"design.controller force range [{ctrl.f_min_n}, {ctrl.f_max_n}] N is outside the "
                          f"{act.kind} actuator's [{act.f_min_n}, {act.f_max_n}] N")
    if ctrl.f_rate_max_n_per_s > act.f_rate_max_n_per_s:
        raise DesignError(f"design.controller.f_rate_max_n_per_s = {ctrl.f_rate_max_n_per_s} is above the "
                          f"actuator's {act.f_rate_max_n_per_s}")
    th = d["thorax"]
    thorax = Thorax(deflection_limit_m=_num(th, "deflection_limit_m", "thorax"),
                    k_deflection_n_per_m=_num(th, "k_deflection_n_per_m", "thorax"))
    if thorax.deflection_limit_m <= 0:
        raise DesignError(f"design.thorax.deflection_limit_m = {thorax.deflection_limit_m} must be > 0")
    if thorax.k_deflection_n_per_m < 0:
        raise DesignError(f"design.thorax.k_deflection_n_per_m = {thorax.k_deflection_n_per_m} must be >= 0")
    sched = _schedule(d["schedule"], sensors, act)
    return Design(hash=h, generator=d["generator"], ts_s=TS_S, nx=nx, nu=nu, ny=ny, nz=nz, model=model,
                  observer=obs, controller=ctrl, reference=ref, safety=safety, sensors=sensors,
                  actuator=act, thorax=thorax, schedule=sched)


def _schedule(s: dict, sensors: Sensors, act: Actuator) -> Schedule:
    """The schedule section, and the delays derived from it as the design file states them."""
    w = "schedule"
    p = Schedule(**{f.name: _num(s, f.name, w) for f in fields(Schedule)})
    if not 0.0 < p.exec_budget_us <= TICK_US:
        raise DesignError(f"design.schedule.exec_budget_us = {p.exec_budget_us} must be in (0, {TICK_US}] "
                          f"(one tick)")
    for k in ("encoder_wcrt_us", "accel_wcrt_us", "command_wcrt_us"):
        if not 0.0 <= getattr(p, k) <= WCRT_MAX_US:
            raise DesignError(f"design.schedule.{k} = {getattr(p, k)} must be in [0, {WCRT_MAX_US:g}] us")
    for k, wcrt in (("encoder_age_ticks", p.encoder_wcrt_us), ("accel_age_ticks", p.accel_wcrt_us)):
        if getattr(sensors, k) != ticks_for(wcrt):
            raise DesignError(f"design.sensors.{k} = {getattr(sensors, k)} but the schedule gives "
                              f"{ticks_for(wcrt)} (ceil of the WCRT over the tick)")
    cmd = max(1, ticks_for(p.exec_budget_us + p.command_wcrt_us))
    if act.delay_ticks + 1 != cmd:
        raise DesignError(f"design.actuator.delay_ticks = {act.delay_ticks} but the schedule gives a command "
                          f"delay of {cmd} ticks (delay_ticks {cmd - 1})")
    return p


def _actuator(a) -> Actuator:
    w = "actuator"
    if not isinstance(a, dict):
        raise DesignError("design.actuator must be an object")
    kind = a.get("kind")
    if kind not in ACTUATOR_KINDS:
        raise DesignError(f"design.actuator.kind = {kind!r}, expected one of {', '.join(ACTUATOR_KINDS)}")
    extra = _ACTUATOR_EXTRA[kind]
    _keys(a, _ACTUATOR_KEYS | set(extra), w)
    vals = {k: _num(a, k, w) for k in ("bandwidth_hz", "f_min_n", "f_max_n", "f_rate_max_n_per_s") + extra}
    for k, v in vals.items():
        if not (v >= 0 if k == "f_min_n" else v > 0):
            raise DesignError(f"design.actuator.{k} = {v} must be {'>= 0' if k == 'f_min_n' else '> 0'}")
    if not vals["f_max_n"] > vals["f_min_n"]:
        raise DesignError(f"design.actuator.f_max_n = {vals['f_max_n']} must be > "
                          f"f_min_n = {vals['f_min_n']}")
    act = Actuator(kind=kind, delay_ticks=_int(a, "delay_ticks", w, 0), **vals)
    if act.delay_ticks > 1000:
        raise DesignError(f"design.actuator.delay_ticks = {act.delay_ticks} is implausible (> 1000)")
    return act


def _check_observer(model: Model, obs: ObserverGains, period: int) -> None:
    am = model.A @ obs.M
    scale = max(1.0, float(np.max(np.abs(am))))
    if float(np.max(np.abs(obs.L - am))) > 1e-6 * scale:
        raise DesignError("design.observer.L is not A @ M (predictor and filter gains disagree)")
    nx = model.A.shape[0]
    f = (np.eye(nx) - obs.M @ model.C) @ model.A
    rho = float(np.max(np.abs(np.linalg.eigvals(f))))
    if not rho < 1.0:
        raise DesignError(f"observer is unstable: spectral radius of (I - M C) A is {rho:.6g} >= 1")
    if period > 1:
        # the core corrects only every encoder period: the error then evolves with (I - M C) A^p
        f = (np.eye(nx) - obs.M @ model.C) @ np.linalg.matrix_power(model.A, period)
        rho = float(np.max(np.abs(np.linalg.eigvals(f))))
        if not rho < 1.0:
            raise DesignError(f"observer is unstable at the encoder rate: spectral radius of "
                              f"(I - M C) A^{period} is {rho:.6g} >= 1")


def _controller(c: dict) -> ControllerParams:
    w = "controller"
    p = ControllerParams(
        k_n_per_mps=_num(c, "k_n_per_mps", w), kp_n_per_mps2=_num(c, "kp_n_per_mps2", w),
        f_min_n=_num(c, "f_min_n", w), f_max_n=_num(c, "f_max_n", w),
        f_rate_max_n_per_s=_num(c, "f_rate_max_n_per_s", w), f_pretension_n=_num(c, "f_pretension_n", w),
        f_fallback_n=_num(c, "f_fallback_n", w), feedforward=c["feedforward"],
    )
    if p.k_n_per_mps <= 0:
        raise DesignError(f"design.controller.k_n_per_mps = {p.k_n_per_mps} must be > 0 (J211 sign)")
    if p.kp_n_per_mps2 < 0:
        raise DesignError(f"design.controller.kp_n_per_mps2 = {p.kp_n_per_mps2} must be >= 0 (J211 sign)")
    if p.f_min_n < 0:
        raise DesignError(f"design.controller.f_min_n = {p.f_min_n} must be >= 0 (a belt cannot push)")
    if not p.f_max_n > p.f_min_n:
        raise DesignError(f"design.controller.f_max_n = {p.f_max_n} must be > f_min_n = {p.f_min_n}")
    if p.f_rate_max_n_per_s <= 0:
        raise DesignError("design.controller.f_rate_max_n_per_s must be > 0")
    for k in ("f_pretension_n", "f_fallback_n"):
        v = getattr(p, k)
        if not p.f_min_n <= v <= p.f_max_n:
            raise DesignError(f"design.controller.{k} = {v} is outside [f_min_n, f_max_n]")
    if p.feedforward not in ("none", "pretension"):
        raise DesignError(
            f"design.controller.feedforward = {p.feedforward!r}, expected 'none' or 'pretension'")
    return p


def _reference(r, nx: int) -> Reference | OnlineRef:
    w = "reference"
    kind = r.get("kind") if isinstance(r, dict) else None
    if kind == "online":
        return _online(r, nx)
    if kind == "force-plan":
        return _force_plan(r, nx)
    if kind != "table":
        raise DesignError(f"design.reference.kind = {kind!r}, expected 'online', 'force-plan' or 'table'")
    _keys(r, _TABLE_KEYS, w)
    p = Reference(*(_num(r, k, w) for k in ("a_opt_mps2", "t0_s", "t1_s", "t2_s", "te_s")))
    if p.a_opt_mps2 < 0:
        raise DesignError("design.reference.a_opt_mps2 must be >= 0 (it is a magnitude)")
    if not (0.0 <= p.t0_s <= p.t1_s <= p.t2_s <= p.te_s and p.t0_s < p.te_s):
        raise DesignError("design.reference needs 0 <= t0_s <= t1_s <= t2_s <= te_s and t0_s < te_s")
    if p.te_s > TE_MAX_S:
        raise DesignError(f"design.reference.te_s = {p.te_s} s is longer than {TE_MAX_S} s")
    return p


def _force_plan(r: dict, nx: int) -> ForcePlanRef:
    """The on-line plan's keys (:func:`_online`) and the force plan's own."""
    w = "reference"
    _keys(r, _PLAN_KEYS, w, _ONLINE_OPTIONAL | frozenset(_PLAN_MASS_KEYS) | _PLAN_OPTIONAL)
    p = _online(r, nx, check_keys=False)
    mass = {}
    given = [k for k in _PLAN_MASS_KEYS if k in r]
    if given:
        if len(given) != len(_PLAN_MASS_KEYS):
            missing = next(k for k in _PLAN_MASS_KEYS if k not in r)
            raise DesignError(f"design.reference has {given[0]} but not {missing} (the mass rule needs "
                              f"all of {', '.join(_PLAN_MASS_KEYS)}, or none)")
        mass = {k: _num(r, k, w) for k in _PLAN_MASS_KEYS}
        if not 0 < mass["plan_mass_kg"] <= OCCUPANT_MASS_MAX_KG:
            raise DesignError(f"design.reference.plan_mass_kg = {mass['plan_mass_kg']} must be in (0, "
                              f"{OCCUPANT_MASS_MAX_KG}] kg (the OccupantClass frame's range)")
        if not 0 <= mass["plan_mass_exponent"] <= PLAN_MASS_EXPONENT_MAX:
            raise DesignError(f"design.reference.plan_mass_exponent = {mass['plan_mass_exponent']} "
                              f"must be in [0, {PLAN_MASS_EXPONENT_MAX}]")
        if not 1 <= mass["plan_mass_ratio_max"] <= PLAN_MASS_RATIO_MAX:
            raise DesignError(f"design.reference.plan_mass_ratio_max = {mass['plan_mass_ratio_max']} "
                              f"must be in [1, {PLAN_MASS_RATIO_MAX}]")
    a_bar_min = _num(r, "a_bar_min_mps2", w)
    if not a_bar_min > 0:
        raise DesignError(f"design.reference.a_bar_min_mps2 = {a_bar_min} must be > 0")
    rows = r["plan_rows"]
    n = len(rows) if isinstance(rows, list) else 0
    if not 1 <= n <= PLAN_MAX_SAMPLES:
        raise DesignError(f"design.reference.plan_rows must have 1..{PLAN_MAX_SAMPLES} rows")
    g = _mat(r, "plan_force_gain", w, (n,))
    c = _mat(r, "plan_vehicle_gain", w, (n + 1,))
    if not np.all(g < 0.0):
        raise DesignError("design.reference.plan_force_gain must be < 0 everywhere (a belt force "
                          "holds the chest back)")
    if c[0] != 0.0:
        raise DesignError("design.reference.plan_vehicle_gain[0] must be 0 (no time, no excursion)")
    rise = {}
    if "rest_jerk_mps3" in r:
        rise["rest_jerk_mps3"] = _num(r, "rest_jerk_mps3", w)
        if not REST_JERK_MIN_MPS3 <= rise["rest_jerk_mps3"] <= REST_JERK_MAX_MPS3:
            raise DesignError(f"design.reference.rest_jerk_mps3 = {rise['rest_jerk_mps3']} must be in "
                              f"[{REST_JERK_MIN_MPS3:g}, {REST_JERK_MAX_MPS3:g}] (or absent: the stiffest "
                              "rest at once)")
    return ForcePlanRef(**{f.name: getattr(p, f.name) for f in fields(OnlineRef) if f.name != "kind"},
                        a_bar_min_mps2=a_bar_min, plan_step_ticks=_int(r, "plan_step_ticks", w, 1),
                        plan_rows=_mat(r, "plan_rows", w, (n, nx)), plan_force_gain=g, plan_vehicle_gain=c,
                        **mass, **rise)


def _online(r: dict, nx: int, check_keys: bool = True) -> OnlineRef:
    """The on-line plan's keys of ``r`` (``check_keys``: and no other key)."""
    w = "reference"
    if check_keys:
        _keys(r, _ONLINE_KEYS, w, _ONLINE_OPTIONAL)
    vals = {k: (_int(r, k, w, 1) if k in _ONLINE_INTS else _num(r, k, w))
            for k in _ONLINE_KEYS - {"kind", "excursion_rows"}}
    vals["excursion_rows"] = _mat(r, "excursion_rows", w, (2, nx))
    if "t_rest_max_s" in r:
        vals["t_rest_max_s"] = _num(r, "t_rest_max_s", w)
        if not vals["t_rest_max_s"] >= T_REST_MIN_S:
            raise DesignError(f"design.reference.t_rest_max_s = {vals['t_rest_max_s']} must be >= "
                              f"{T_REST_MIN_S} s (or absent: no such floor)")
    p = OnlineRef(**vals)
    for k in ("s_plan_m", "v_design_mps", "a_floor_mps2", "jerk_max_mps3", "a_max_mps2", "hold_a_bar_mps2"):
        if not getattr(p, k) > 0:
            raise DesignError(f"design.reference.{k} = {getattr(p, k)} must be > 0")
    if not 0.0 < p.shape_factor <= 1.0:
        raise DesignError(f"design.reference.shape_factor = {p.shape_factor} must be in (0, 1]")
    if not 0.0 <= p.restitution <= 1.0:
        raise DesignError(f"design.reference.restitution = {p.restitution} must be in [0, 1]")
    if not 0.0 < p.end_accel_mps2 <= p.a_floor_mps2:
        raise DesignError("design.reference.end_accel_mps2 must be in (0, a_floor_mps2]")
    if not 0.0 < p.te_max_s <= TE_MAX_S:
        raise DesignError(f"design.reference.te_max_s = {p.te_max_s} must be in (0, {TE_MAX_S}] s")
    if p.precrash_k_sigma < 0:
        raise DesignError(f"design.reference.precrash_k_sigma = {p.precrash_k_sigma} must be >= 0")
    if p.a_max_mps2 < p.a_floor_mps2:
        raise DesignError("design.reference.a_max_mps2 must be >= a_floor_mps2")
    return p


def _sensors(s: dict) -> Sensors:
    w = "sensors"
    p = Sensors(encoder_period_ticks=_int(s, "encoder_period_ticks", w, 1),
                accel_period_ticks=_int(s, "accel_period_ticks", w, 1),
                encoder_resolution_m=_num(s, "encoder_resolution_m", w),
                accel_noise_mps2=_num(s, "accel_noise_mps2", w),
                accel_delay_s=_num(s, "accel_delay_s", w),
                encoder_age_ticks=_int(s, "encoder_age_ticks", w, 0),
                accel_age_ticks=_int(s, "accel_age_ticks", w, 0))
    if p.encoder_resolution_m <= 0:
        raise DesignError("design.sensors.encoder_resolution_m must be > 0")
    if p.accel_noise_mps2 < 0:
        raise DesignError("design.sensors.accel_noise_mps2 must be >= 0")
    if not 0.0 <= p.accel_delay_s <= 10 * p.accel_period_ticks * TS_S:
        raise DesignError("design.sensors.accel_delay_s must be in [0, 10 accelerometer periods]")
    if p.accel_delay_s < p.accel_age_ticks * TS_S - 1e-12:
        raise DesignError("design.sensors.accel_delay_s is shorter than the frame age accel_age_ticks")
    return p


def _safety(s: dict, sensors: Sensors) -> Safety:
    w = "safety"
    p = Safety(
        crash_detect_dv_mps=_num(s, "crash_detect_dv_mps", w),
        crash_detect_window_ticks=_int(s, "crash_detect_window_ticks", w, 1),
        crash_detect_delay_ticks=_int(s, "crash_detect_delay_ticks", w, 0),
        encoder_timeout_ticks=_int(s, "encoder_timeout_ticks", w, 1),
        accel_timeout_ticks=_int(s, "accel_timeout_ticks", w, 1),
        actuator_timeout_ticks=_int(s, "actuator_timeout_ticks", w, 1),
        e2e_error_budget=_int(s, "e2e_error_budget", w, 0),
        e2e_window_ticks=_int(s, "e2e_window_ticks", w, 1),
        x_belt_range_m=_range(s, "x_belt_range_m", w),
        a_veh_range_mps2=_range(s, "a_veh_range_mps2", w),
    )
    given = [k for k in _ARMED_KEYS if k in s]
    if given and len(given) != len(_ARMED_KEYS):
        raise DesignError(f"design.safety needs all of {', '.join(_ARMED_KEYS)} or none")
    if given:
        from dataclasses import replace

        p = replace(p, precrash_arm_mps=_num(s, "precrash_arm_mps", w),
                    crash_detect_armed_dv_mps=_num(s, "crash_detect_armed_dv_mps", w),
                    crash_detect_armed_window_ticks=_int(s, "crash_detect_armed_window_ticks", w, 1))
        if not (p.precrash_arm_mps > 0 and p.crash_detect_armed_dv_mps > 0):
            raise DesignError("design.safety.precrash_arm_mps and crash_detect_armed_dv_mps must be > 0")
        if (p.crash_detect_armed_window_ticks % sensors.accel_period_ticks
                or p.crash_detect_armed_window_ticks > p.crash_detect_window_ticks):
            raise DesignError("design.safety.crash_detect_armed_window_ticks must be a multiple of "
                              "sensors.accel_period_ticks, at most crash_detect_window_ticks")
    if not p.crash_detect_dv_mps > 0:
        raise DesignError("design.safety.crash_detect_dv_mps must be > 0 (a speed lost, m/s)")
    if p.crash_detect_window_ticks % sensors.accel_period_ticks:
        raise DesignError("design.safety.crash_detect_window_ticks must be a multiple of "
                          "sensors.accel_period_ticks")
    if p.crash_detect_window_ticks > 10_000 or p.crash_detect_delay_ticks > 10_000:
        raise DesignError("design.safety crash-detection window or delay is longer than 1 s")
    if p.e2e_error_budget > 1000:
        raise DesignError(f"design.safety.e2e_error_budget = {p.e2e_error_budget} is implausible (> 1000)")
    if p.encoder_timeout_ticks < sensors.encoder_period_ticks:
        raise DesignError("design.safety.encoder_timeout_ticks is shorter than sensors.encoder_period_ticks")
    if p.accel_timeout_ticks < sensors.accel_period_ticks:
        raise DesignError("design.safety.accel_timeout_ticks is shorter than sensors.accel_period_ticks")
    return p


# --------------------------------------------------------------------------------------- design sets

SET_FORMAT = "activebelt-design-set"
SET_VERSION = 1
_SET_TOP = {"format", "version", "hash", "generator", "fallback_class", "classes"}
#: the sections every member of a set shares, key for key: the tick, the crash detection, timeouts
#: and plausibility ranges, the sensors (periods, transport ages), the actuator and the schedule the
#: delays come from. They describe the car, its bus and the firmware's fault handling, not the
#: occupant; a core switching class in STANDBY must not change any of them. The sizes are not among
#: them: the inputs, measurement and estimates are the core's own (checked per design), and the
#: number of states is the member's observer's (one with a pay-out bias state has one more); a
#: switch restarts the observer at its own equilibrium (``rt.observer.Observer.restart``)
SET_SHARED_SECTIONS = ("ts_s", "safety", "sensors", "actuator", "schedule")
#: the reference's keys every member shares: its timing (re-plan period and end, and detection's use
#: of PreCrash must not depend on the class). Its kind may differ: each member's step is its own,
#: in Python and in the generated C (``sim.codegen.c_tables.render_step_set``), and so is a force
#: plan's prediction (its samples and their period)
SET_SHARED_REFERENCE = ("replan_ticks", "end_ticks", "te_max_s", "precrash_max_age_ticks")
#: the controller's keys every member shares: what the actuator node starts from and locks at (it
#: cannot know which class the firmware runs, under a missing or wrong frame least of all); the force
#: cap ``f_max_n`` may differ per class (the actuator's own range is the shared ``actuator`` section)
SET_SHARED_CONTROLLER = ("f_pretension_n", "f_fallback_n")


@dataclass(frozen=True)
class DesignSet:
    """A validated design set (:func:`load_design_set`): one design per occupant class and the class
    used without a valid OccupantClass frame.

    ``classes`` are the classes the set holds (ascending, each in ``rt.enums.OCCUPANT_CLASSES``),
    ``designs`` the validated member of each, in the same order; ``fallback_class`` is one of them.
    """

    hash: str
    generator: str
    fallback_class: int
    classes: tuple[int, ...]
    designs: tuple[Design, ...]

    def design(self, occupant_class: int) -> Design:
        """The member for ``occupant_class`` (KeyError if the set has none)."""
        if occupant_class not in self.classes:
            raise KeyError(f"the design set has no design for class {occupant_class}")
        return self.designs[self.classes.index(occupant_class)]

    def for_class(self, occupant_class: int) -> Design:
        """The member that runs for ``occupant_class``: its own, else the fallback's (what an
        actuator node that only knows the class it reports configures itself from)."""
        return self.design(occupant_class) if occupant_class in self.classes else self.fallback

    @property
    def fallback(self) -> Design:
        """The member the core uses without a valid frame; its shared sections are every member's."""
        return self.design(self.fallback_class)

    def members(self) -> tuple[tuple[Design, ...], dict[int, int]]:
        """The distinct designs (by hash, in class order) and class -> index into them: two classes
        with the same design share a member, so the core does not switch between them. The Python
        core and the generated C core number the members this way."""
        designs: list[Design] = []
        by_hash: dict[str, int] = {}
        member_of = {}
        for cls, des in zip(self.classes, self.designs, strict=True):
            if des.hash not in by_hash:
                by_hash[des.hash] = len(designs)
                designs.append(des)
            member_of[cls] = by_hash[des.hash]
        return tuple(designs), member_of


def is_design_set(obj) -> bool:
    """Whether ``obj`` is a design set (a :class:`DesignSet`, or a dict with the set's format)."""
    return isinstance(obj, DesignSet) or (isinstance(obj, dict) and obj.get("format") == SET_FORMAT)


def load_design_or_set(obj) -> Design | DesignSet:
    """A single design (:func:`load_design`) or a design set (:func:`load_design_set`), by its
    ``format``; ``obj`` as either takes it (a loaded ``Design`` or ``DesignSet`` is returned as is)."""
    if isinstance(obj, (Design, DesignSet)):
        return obj
    d = _read(obj)
    return load_design_set(d) if is_design_set(d) else load_design(d)


def base_design(obj) -> Design:
    """The design whose shared sections (tick, sensors, safety, actuator, schedule) hold for ``obj``:
    a single design itself, a set's fallback member. For callers that need those parts only (the
    plant's sensors, the stale bounds); a design or set in any form :func:`load_design_or_set` takes."""
    d = load_design_or_set(obj)
    return d.fallback if isinstance(d, DesignSet) else d


def _set_name(where: str) -> str:
    return ".".join(p for p in ("design set", where) if p)


def load_design_set(obj) -> DesignSet:
    """Validate a design set and return it as a frozen :class:`DesignSet`.

    Schema, version 1::

        format: "activebelt-design-set"
        version: 1
        hash: str            # lowercase hex sha256 of the canonical JSON without "hash" (design_hash)
        generator: str
        fallback_class: int  # a key of classes: what the core uses without a valid OccupantClass frame
        classes: {"1": design, "2": design, "3": design}   # keys: OccupantClass_Class values 1..3 (at
                             # least one); each value a whole design file (schema v6, its own hash)
        meta: {...}          # optional, free-form, covered by the hash

    Every member is checked by :func:`load_design`; the members must agree key for key on
    :data:`SET_SHARED_SECTIONS`, on the reference's :data:`SET_SHARED_REFERENCE` and on the
    controller's :data:`SET_SHARED_CONTROLLER`, and have an on-line reference (a per-pulse table knows
    its occupant). What may differ per class: the model and observer (the occupant's dynamics), the
    controller's gains and force cap, the reference's kind (the ride-down plan or the force plan, with
    its own prediction and number of samples), space, speeds and limits, the thorax's deflection limit
    and gain.

    Raises
    ------
    DesignError
        One line naming the first problem (a member's problem prefixed with its class).
    """
    if isinstance(obj, DesignSet):
        return obj
    d = _read(obj)
    if d.get("format") != SET_FORMAT:
        raise DesignError(f"not an activebelt design set (format {d.get('format')!r}, "
                          f"expected {SET_FORMAT!r})")
    h = _check_version_and_hash(d, SET_VERSION, "design set", "design set")
    missing = sorted(_SET_TOP - d.keys())
    if missing:
        raise DesignError(f"design set is missing key '{missing[0]}'")
    unknown = sorted(d.keys() - _SET_TOP - {"meta"})
    if unknown:
        raise DesignError(f"design set has unknown key '{unknown[0]}'")
    if "meta" in d and not isinstance(d["meta"], dict):
        raise DesignError("design set.meta must be an object")
    if not isinstance(d["generator"], str):
        raise DesignError("design set.generator must be a string")
    members = d["classes"]
    if not isinstance(members, dict) or not members:
        raise DesignError("design set.classes must be an object with at least one class")
    allowed = {str(c): c for c in OCCUPANT_CLASSES}
    for k in members:
        if k not in allowed:
            raise DesignError(f"design set.classes has key {k!r}: a class is one of "
                              f"{', '.join(sorted(allowed))} (OccupantClass_Class)")
    fb = d["fallback_class"]
    if isinstance(fb, bool) or not isinstance(fb, int) or str(fb) not in members:
        raise DesignError(f"design set.fallback_class = {fb!r} is not one of its classes "
                          f"({', '.join(sorted(members))})")
    classes = tuple(sorted(allowed[k] for k in members))
    loaded = []
    for c in classes:
        m = members[str(c)]
        if not isinstance(m, dict):
            raise DesignError(f"design set class {c}: a member is a design object")
        try:
            loaded.append(load_design(m))
        except DesignError as exc:
            raise DesignError(f"design set class {c}: {exc}") from None
    ref = members[str(fb)]
    for c, des in zip(classes, loaded, strict=True):
        if des.reference.kind == "table":
            raise DesignError(f"design set class {c}: a member needs an on-line reference (online or "
                              f"force-plan), not a per-pulse table")
        m = members[str(c)]
        for sec in SET_SHARED_SECTIONS:
            if _plain(m[sec]) != _plain(ref[sec]):
                raise DesignError(f"design set class {c}: its {sec} differs from the fallback class "
                                  f"{fb}'s; every member must share {', '.join(SET_SHARED_SECTIONS)}")
        for k in SET_SHARED_CONTROLLER:
            if _plain(m["controller"].get(k)) != _plain(ref["controller"].get(k)):
                raise DesignError(f"design set class {c}: controller.{k} differs from the fallback class "
                                  f"{fb}'s; the actuator starts from and locks at one force for all")
        for k in SET_SHARED_REFERENCE:
            if _plain(m["reference"].get(k)) != _plain(ref["reference"].get(k)):
                raise DesignError(f"design set class {c}: reference.{k} differs from the fallback class "
                                  f"{fb}'s; every member must share it")
    return DesignSet(hash=h, generator=d["generator"], fallback_class=fb, classes=classes,
                     designs=tuple(loaded))


def make_design_set(classes, fallback_class: int, *, generator: str, meta: dict | None = None) -> dict:
    """A design set file's content (a dict, hash set) from one design per class.

    Parameters
    ----------
    classes : mapping int -> design
        OccupantClass_Class value (``rt.enums.OCCUPANT_SMALL`` / ``_MID`` / ``_LARGE``) -> that
        class's design, a design file's content (a dict with its hash, or a path to one).
    fallback_class : int
        One of the keys: the class the firmware uses without a valid OccupantClass frame (absent,
        stale, invalid, EMPTY_OR_UNKNOWN, a class the set does not hold).
    generator : str
        Who made the set (free text).
    meta : dict, optional
        Free-form, covered by the hash (e.g. which occupant each class was designed for).

    Raises
    ------
    DesignError
        What :func:`load_design_set` refuses.
    """
    members = {}
    for c, des in dict(classes).items():
        if isinstance(c, bool) or not isinstance(c, int):
            raise DesignError(f"design set: class {c!r} is not an int (OccupantClass_Class value)")
        members[str(c)] = _plain(_read(des))
    out = {"format": SET_FORMAT, "version": SET_VERSION, "generator": generator,
           "fallback_class": fallback_class, "classes": members}
    if meta is not None:
        out["meta"] = _plain(meta)
    out["hash"] = design_hash(out)
    load_design_set(out)
    return out
