"""Every choice behind a design: :class:`DesignSettings` (SI units; the defaults are the project's
design point), the objectives a design may be made for, and the pulses the one design was tuned on.

A design is a function of its settings (and of the plant, the gains asked for and, for a per-pulse
design, the pulse): ``sim.design.design_file.make_design`` takes them, and the design cache keys
them by their ``repr``; ``DesignSettings.to_dict`` is what the design file's ``meta.settings`` holds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from types import MappingProxyType

from rt.config import (
    PLAN_MASS_EXPONENT_MAX,
    PLAN_MASS_RATIO_MAX,
    REST_JERK_MAX_MPS3,
    REST_JERK_MIN_MPS3,
    T_REST_MIN_S,
)
from rt.enums import TICK_S
from rt.errors import InputError
from sim.common.constants import G0
from sim.design.observer import NoiseModel
from sim.design.schedule import EXEC_BUDGET_US, ScheduleDelays, schedule_delays
from sim.devices.actuator_kinds import DEFAULT_CONTROLLED, ActuatorSpec, default_spec
from sim.devices.sensors import ACCEL_NOISE_MPS2, ACCEL_PERIOD_TICKS, ENCODER_PERIOD_TICKS

__all__ = ["FORCE_PLAN_KEYS", "OBJECTIVES", "OCCUPANT_TUNING", "PLANS", "TRAINING_PULSES", "TS_S",
           "DesignSettings", "occupant_settings"]

TS_S = TICK_S  # the tick (s) the design is made for
#: the pulses the one design's on-line reference and the adaptive limiter are tuned on
#: (``benchmarks/tune_online.py``, ``benchmarks/tune_adaptive.py``); the evaluation
#: (``sim.crash.pulses.EVALUATION_PULSES``, ``benchmarks/bench_agnostic.py``) and the held-out set use
#: none of them. The first five are the three measured-shape pulses and two parametric ones; the
#: other six are parametric pulses of the evaluation's families (half-sine, haversine, soft and stiff
#: bi-slope, two-peak; with and without rebound) at 35-60 km/h, each a combination of family, speed,
#: duration and shape that no evaluation or held-out pulse has, so that a count of pulses meeting the
#: goals (``sim.design.tuning``) means something (docs/ARCHITECTURE.md, "The plan per occupant").
TRAINING_PULSES = ("ncap56", "odb64", "fw50", "halfsine:dv_kph=30,duration_ms=110",
                   "twopeak:dv_kph=64,duration_ms=110",
                   "haversine:dv_kph=35,duration_ms=105",
                   "bislope:dv_kph=44,duration_ms=100,t1_ms=38,ratio=2.2",
                   "halfsine:dv_kph=52,duration_ms=90,rebound_pct=10",
                   "twopeak:dv_kph=52,duration_ms=115,ratio=1.4,split_pct=42,rebound_pct=8",
                   "bislope:dv_kph=60,duration_ms=80,t1_ms=27,ratio=0.45,rebound_pct=10",
                   "haversine:dv_kph=60,duration_ms=115")
#: what a design may be made for (DesignSettings.objective)
OBJECTIVES = ("cti", "a3ms")
#: what the one design's on-line plan sets (DesignSettings.plan)
PLANS = ("ride-down", "force")
#: the settings only a force-plan design has (a ride-down design's file and hash leave them out)
FORCE_PLAN_KEYS = ("plan", "a_bar_min_g", "plan_step_ticks", "plan_horizon_s", "plan_mass_exponent",
                   "plan_mass_ratio_max", "rest_jerk_g_per_s")


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


@dataclass(frozen=True)
class DesignSettings:
    """Every choice behind a design (SI units). Defaults are the project's design point.

    Attributes
    ----------
    noise : NoiseModel
        Observer noise model.
    accel_noise_mps2 : float
        Crash accelerometer noise std (sensor model and design file).
    actuator : ActuatorSpec
        The actuator kind and its envelope (``sim.devices.actuator_kinds``; default electric): its lag
        bandwidth is the observer's, its range and rate the controller's.
    f_fallback_n : float
        SAFE load-limiter level (N), clipped into the actuator's range.
    deflection_limit_m, k_deflection_n_per_m : float
        The design file's ``thorax`` section: chest-deflection limit (m) and deflection gain (N/m).
    exec_budget_us : float
        The controller node's stated execution budget per tick (us; ``sim.design.schedule``, which
        says why 50 us): with the DBC schedule's WCRTs it sets the command delay
        (``actuator.delay_ticks``) and, with them alone, the sensors' measurement ages. A stated
        figure, not a measurement: the design is reproducible byte for byte.
    gm_min_db, pm_min_deg : float
        Margin targets of the K and Kp rules.
    proportional : bool
        Add the proportional term (Kp rule); False: Kp = 0, the paper's pure integral controller.
    s0_m, s1_m : float
        Reference space limits (paper: 0.2 m and 1 mm).
    te_s : float or None
        End of the reference, pulse time (s); None: the time of the minimum vehicle velocity.
    crash_detect_dv_mps, crash_detect_window_ticks, crash_detect_delay_ticks :
        Crash detection (``rt.state_machine``): the vehicle lost ``crash_detect_dv_mps`` (m/s) within
        the last ``crash_detect_window_ticks``; ACTIVE ``crash_detect_delay_ticks`` later. 1.5 m/s in
        20 ms: a mean 7.6 g over the window, which no misuse case reaches (a 10 g, 5 ms pothole
        loses 0.31 m/s, a 50 g, 0.5 ms hammer blow 0.16 m/s, an 8 km/h parking bump at most about
        0.7 m/s in any 20 ms) and every crash from about 12 km/h up does (``benchmarks/bench_agnostic.py``
        states the boundary).
    precrash_arm_kph, crash_detect_armed_dv_mps, crash_detect_armed_window_ticks :
        Detection armed by PreCrash (the one design only; ``rt.state_machine``): while a valid,
        fresh PreCrash reports a closing speed of at least ``precrash_arm_kph`` (km/h), the crash is
        also detected once the vehicle lost ``crash_detect_armed_dv_mps`` within the last
        ``crash_detect_armed_window_ticks``. 20 km/h: above the 14-20 km/h fire / no-fire boundary,
        so a parking bump never arms it; 0.5 m/s in 10 ms: a mean 5 g over the window, above any
        misuse event's change (a 10 g, 5 ms bump loses 0.31 m/s, a 50 g, 0.5 ms hammer 0.16 m/s, rough
        road under 0.1 m/s in 10 ms), reached 4-6 ms sooner than the 1.5 m/s rule in a 56 km/h crash.
        ``precrash_arm_kph = None``: never armed.
    per_pulse_detect_dv_mps, per_pulse_detect_window_ticks :
        The same rule in a per-pulse (clairvoyant) design: 0.04 m/s in 2 ms, a mean 2 g over two
        samples (the rule of earlier versions, -2 g on two consecutive samples). The yardstick knows
        the crash is coming, so it need not tell it from misuse: its reference starts within a
        couple of milliseconds of contact, as the paper's does, where the one design's detection
        takes 12-30 ms (a real ECU's time to fire).
    s_plan_fraction, v_design_kph, restitution, a_floor_g, shape_factor, jerk_max_g_per_s, a_max_g,
    replan_ticks, end_accel_g, end_ticks, te_max_s, precrash_k_sigma, precrash_max_age_ticks :
        The on-line reference of the one design (``rt.reference``): planned space ``s_plan_fraction
        * s0_m``; the worst crash it is made for without a pre-crash closing speed (``v_design_kph``
        closing speed, ``restitution`` rebound on top); the rest as the design file's keys.
    f_cap_n : float or None
        The one design's controller force limit (N, clipped into the actuator's range; None: the
        actuator's maximum). 4 kN: the level the per-pulse CTI designs choose (``choose_thorax``)
        and a production load limiter's. At least ``f_fallback_n``: SAFE commands the fallback
        level, which the design file holds within the controller's force range (``rt.config``), and
        a design set's members share it.
    k_deflection_online_n_per_m : float
        The one design's deflection gain (N/m; the per-pulse CTI designs choose 2e6 on ncap56).
    plan : {"ride-down", "force"}
        What the one design's on-line plan sets: "ride-down" a chest deceleration that the PI
        controller tracks (``reference.kind = "online"``), "force" the belt force itself, the lowest
        level that keeps the predicted excursion within the planned space (``"force-plan"``,
        ``rt.reference.ForcePlanReference``).
    a_bar_min_g, plan_step_ticks, plan_horizon_s :
        The force plan's stiffest rest of a pulse assumed (mean deceleration, g), the prediction's
        sample period (ticks) and its horizon (s). 40 g: stiffer than the mean of any evaluation
        pulse, so the space is kept where the pulse's future is not known (a vehicle that stops
        sooner leaves the chest less travel).
    plan_mass_exponent : float or None
        The force plan's mass rule (``rt.reference.ForcePlanReference.occupant_mass``): an occupant
        whose OccupantClass mass estimate is ``r`` times the design model's (``r`` held in
        ``[1, plan_mass_ratio_max]``) gets the planned space over ``r**plan_mass_exponent`` (the
        exponent in [0, 4]) and ``r`` times the force increment. None (the class default): no rule,
        and the design file has no such keys. The 95th male's is 1.25, the 5th female's 1.5
        (:data:`OCCUPANT_TUNING`; docs/ARCHITECTURE.md, "The occupant's mass in the force plan").
    rest_jerk_g_per_s : float or None
        The force plan's rising rest (g/s; ``reference.rest_jerk_mps3``, ``rt.reference``): the
        stiffest rest of the pulse it assumes (``a_bar_min_g``) builds up from each re-plan at this
        rate, where without it (None, the class default; the design file has no such key) it starts
        at once. The 95th male's is 1500 g/s, the 5th female's 750 g/s (:data:`OCCUPANT_TUNING`;
        docs/ARCHITECTURE.md, "The rising rest of a pulse", "The 5th female's force plan").
    plan_mass_ratio_max : float
        The largest mass ratio the rule takes (in [1, 2]). 1.1: the heaviest the rule is tuned for
        (the training pulses at x1.1 of the occupant's mass); it also bounds what an estimate too high
        costs (the 95th male's ncap56 with a 250 kg reading, r at the maximum: CTI 0.687 against
        production's 0.804, within his space; with a maximum of 1.2 it would be 0.824).
    hold_a_bar_g : float
        The pretensioner's hand-over (``rt.controller``): the stiffest rest of a pulse (mean
        deceleration, g) the on-line plan assumes when it decides whether the pretensioner's force
        is held through its stroke (``reference.hold_a_bar_mps2``). 25 g: chosen over the five
        training pulses of the time and the three occupants (``benchmarks/tune_online.py``; mean
        CTI 20, 25, 30, 40, 60 g: docs/ARCHITECTURE.md, "The pretensioner's hand-over"); the 5th
        female's and the 95th male's own are 20 g (:data:`OCCUPANT_TUNING`).
    t_rest_max_s : float or None
        The longest the rest of a crash pulse may last (s): the on-line plan takes the vehicle's mean
        deceleration ahead as at least the speed still to lose over it (``reference.t_rest_max_s``,
        ``rt.reference``), which bounds the vehicle's travel ahead where the pulse has been soft so
        far. None (the class default): no such floor, and the design file has no such key. The 5th
        female's is 0.19 s (:data:`OCCUPANT_TUNING`; docs/ARCHITECTURE.md, "The longest rest of a
        pulse", "The 5th female's force plan").
    objective : {"cti", "a3ms"} or None
        What the reference and the force limit are chosen for. "cti": the combined thoracic index
        with the chest deflection held at ``deflection_limit_m`` and the excursion at ``s0_m``
        (``sim.design.controller.choose_thorax``, on the design model); "a3ms": the paper's optimal
        chest-deceleration reference alone. None (default): "cti" for the actuators a car can carry,
        "a3ms" for the ideal force source (the paper's idealisation, kept as the paper has it).
    """

    noise: NoiseModel = field(default_factory=NoiseModel)
    accel_noise_mps2: float = ACCEL_NOISE_MPS2
    actuator: ActuatorSpec = field(default_factory=lambda: default_spec(DEFAULT_CONTROLLED))
    f_fallback_n: float = 4000.0
    deflection_limit_m: float = 0.035
    k_deflection_n_per_m: float = 0.0
    exec_budget_us: float = EXEC_BUDGET_US
    gm_min_db: float = 6.0
    pm_min_deg: float = 40.0
    proportional: bool = True
    s0_m: float = 0.2
    s1_m: float = 1e-3
    te_s: float | None = None
    crash_detect_dv_mps: float = 1.5
    crash_detect_window_ticks: int = 200
    crash_detect_delay_ticks: int = 0
    precrash_arm_kph: float | None = 20.0
    crash_detect_armed_dv_mps: float = 0.5
    crash_detect_armed_window_ticks: int = 100
    per_pulse_detect_dv_mps: float = 0.04
    per_pulse_detect_window_ticks: int = 20
    s_plan_fraction: float = 1.15
    v_design_kph: float = 64.0
    restitution: float = 0.1
    a_floor_g: float = 5.0
    shape_factor: float = 0.6
    jerk_max_g_per_s: float = 2000.0
    a_max_g: float = 60.0
    replan_ticks: int = 10
    end_accel_g: float = 1.0
    end_ticks: int = 100
    te_max_s: float = 0.25
    precrash_k_sigma: float = 1.0
    precrash_max_age_ticks: int = 500
    f_cap_n: float | None = 4000.0
    k_deflection_online_n_per_m: float = 2.0e6
    objective: str | None = None
    plan: str = "ride-down"
    a_bar_min_g: float = 40.0
    hold_a_bar_g: float = 25.0
    t_rest_max_s: float | None = None
    plan_step_ticks: int = 10
    plan_horizon_s: float = 0.2
    plan_mass_exponent: float | None = None
    plan_mass_ratio_max: float = 1.1
    rest_jerk_g_per_s: float | None = None
    encoder_period_ticks: int = ENCODER_PERIOD_TICKS
    accel_period_ticks: int = ACCEL_PERIOD_TICKS

    @property
    def bandwidth_hz(self) -> float:
        """The actuator's lag bandwidth (Hz)."""
        return self.actuator.bandwidth_hz

    @property
    def f_max_n(self) -> float:
        return self.actuator.f_max_n

    @property
    def f_rate_max_n_per_s(self) -> float:
        return self.actuator.f_rate_max_n_per_s

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES + (None,):
            raise InputError(f"design objective {self.objective!r}: expected one of {', '.join(OBJECTIVES)}")
        w = self.crash_detect_armed_window_ticks
        if self.precrash_arm_kph is not None and not (
                self.precrash_arm_kph > 0 and self.crash_detect_armed_dv_mps > 0
                and isinstance(w, int) and not isinstance(w, bool) and w >= 1):
            raise InputError("design armed detection: precrash_arm_kph and crash_detect_armed_dv_mps must be "
                             "> 0 and crash_detect_armed_window_ticks an integer >= 1 (or precrash_arm_kph "
                             "None: never armed)")
        if self.plan not in PLANS:
            raise InputError(f"design plan {self.plan!r}: expected one of {', '.join(PLANS)}")
        if self.t_rest_max_s is not None and not (_is_number(self.t_rest_max_s)
                                                  and T_REST_MIN_S <= self.t_rest_max_s < math.inf):
            raise InputError(f"design t_rest_max_s {self.t_rest_max_s!r}: expected a finite number of "
                             f"seconds >= {T_REST_MIN_S}, or None (no such floor)")
        if not (self.a_bar_min_g > 0 and self.plan_horizon_s > 0) or isinstance(self.plan_step_ticks, bool) \
                or not isinstance(self.plan_step_ticks, int) or self.plan_step_ticks < 1:
            raise InputError("design force plan: a_bar_min_g and plan_horizon_s must be > 0, "
                             "plan_step_ticks an integer >= 1")
        if not (_is_number(self.f_fallback_n) and 0 <= self.f_fallback_n < math.inf):
            raise InputError(f"design f_fallback_n {self.f_fallback_n!r}: expected a finite number of "
                             "newtons >= 0 (the SAFE load-limiter level)")
        cap = self.f_cap_n
        if cap is not None and not (_is_number(cap) and self.f_fallback_n <= cap < math.inf):
            raise InputError(f"design f_cap_n {cap!r}: expected a finite number of newtons >= f_fallback_n "
                             f"({self.f_fallback_n:g} N, the SAFE level, which must lie within the "
                             "controller's force range), or None (the actuator's maximum)")
        p, r_max = self.plan_mass_exponent, self.plan_mass_ratio_max
        if p is not None and not (_is_number(p) and 0 <= p <= PLAN_MASS_EXPONENT_MAX):
            raise InputError(f"design plan_mass_exponent {p!r}: expected a number in "
                             f"[0, {PLAN_MASS_EXPONENT_MAX:g}], or None (no mass rule)")
        j, lo, hi = self.rest_jerk_g_per_s, REST_JERK_MIN_MPS3 / G0, REST_JERK_MAX_MPS3 / G0
        if j is not None and not (_is_number(j) and lo <= j <= hi):
            raise InputError(f"design rest_jerk_g_per_s {j!r}: expected a number of g/s in [{lo:.3g}, "
                             f"{hi:.3g}], or None (the force plan's stiffest rest at once)")
        if not (_is_number(r_max) and 1 <= r_max <= PLAN_MASS_RATIO_MAX):
            raise InputError(f"design plan_mass_ratio_max {r_max!r}: expected a number in "
                             f"[1, {PLAN_MASS_RATIO_MAX:g}]")

    @property
    def plan_samples(self) -> int:
        """Samples of the force plan's prediction (its horizon over the sample period)."""
        return max(1, int(round(self.plan_horizon_s / (TS_S * self.plan_step_ticks))))

    @property
    def objective_used(self) -> str:
        """The objective in force: ``objective``, or the kind's default (see the class docstring)."""
        if self.objective is not None:
            return self.objective
        return "a3ms" if self.actuator.kind == "ideal" else "cti"

    @property
    def delays(self) -> ScheduleDelays:
        """The delays derived from the DBC schedule and ``exec_budget_us``."""
        return schedule_delays(self.exec_budget_us)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["noise"]["r_m2"] = self.noise.r_m2
        d["actuator"] = self.actuator.to_design()
        if self.plan == "ride-down":  # the force plan's keys are not a ride-down design's (nor its hash's)
            for k in FORCE_PLAN_KEYS:
                del d[k]
        if self.t_rest_max_s is None:  # no such floor: not a key of the design (nor of its hash)
            del d["t_rest_max_s"]
        if self.plan_mass_exponent is None and self.plan == "force":  # no mass rule: nor its keys
            del d["plan_mass_exponent"], d["plan_mass_ratio_max"]
        if self.rest_jerk_g_per_s is None and self.plan == "force":  # no rising rest: nor its key
            del d["rest_jerk_g_per_s"]
        return d


#: each occupant's one design where it differs from the class defaults (the 50th male's), by name:
#: its plan (``plan``), its planned space (``s_plan_fraction``), the pretensioner's hand-over
#: (``hold_a_bar_g``), the longest rest of a pulse (``t_rest_max_s``), the force plan's assumed
#: deceleration ahead (``a_bar_min_g``) and how it rises (``rest_jerk_g_per_s``), the observer's noise
#: model (``noise``: the pay-out bias state) and the force plan's mass rule (``plan_mass_exponent``).
#: The plan reads the excursion on the observer's state, and that reading is high by a share that
#: differs per occupant, so the planned space differs. Each value is the best on the training
#: pulses of ``benchmarks/tune_online.py --occupant NAME --grid '{...}'`` against its neighbours
#: (+-0.03, +-5 g, +-0.03 s, +-250 g/s) and the other plan, by ``sim.design.tuning`` (the most
#: pulses that meet every goal, then the fewest beyond the space, then the score;
#: ``tests/test_plan_space.py``):
#:
#: * the 5th female: the force plan at 1.03 assuming at least 30 g ahead, reached by a rest that rises
#:   at 750 g/s from each re-plan, a 20 g hand-over, a rest of at most 0.19 s and the mass rule at 1.5,
#:   without the bias state.
#:   All were ranked at x0.9, x1 and x1.1 of her mass (15 every goal, 4 beyond her space, summed over
#:   the masses, against 11, 7 for her earlier ride-down plan at 0.93 with a rest of at most 0.13 s:
#:   docs/ARCHITECTURE.md, "The 5th female's force plan");
#: * the 50th male: the ride-down plan at 1.15 with 25 g, no rest floor (9, 0);
#: * the 95th male: the force plan at 1.00 assuming at least 35 g ahead, reached by a rest that rises
#:   at 1500 g/s from each re-plan, a 20 g hand-over, with the pay-out bias state at 1e-3 m, and the
#:   mass rule at 1.25. The rising rest, its floor and the hand-over were ranked on the training pulses
#:   at x0.9, x1 and x1.1 of his mass (20 every goal, 1 beyond his space, summed over the masses,
#:   against 17, 0 for 30 g at once: docs/ARCHITECTURE.md, "The rising rest of a pulse"); the other
#:   settings also hold against their neighbours at x1 alone (7, 1 there; 30 g at once 7, 0, the
#:   plan at 1.12 without the bias state 6, 0), the mass rule at x1.1 (against +-0.125 and no rule;
#:   it does nothing at x1 and lighter).
#:
#: docs/ARCHITECTURE.md gives the grids: "The planned space per occupant", "The plan per occupant",
#: "The longest rest of a pulse", "The pay-out bias state in the firmware" (which also says why the
#: 5th female's best with the bias state is not shipped), "The occupant's mass in the force plan".
#: The values are tuned with the occupant's plan: a design given the other plan (``plan=`` in
#: ``changes``, ``activebelt design --plan``) keeps them, untuned for it.
OCCUPANT_TUNING = MappingProxyType({
    "h3-05f": MappingProxyType({"plan": "force", "s_plan_fraction": 1.03, "a_bar_min_g": 30.0,
                                "hold_a_bar_g": 20.0, "plan_mass_exponent": 1.5,
                                "rest_jerk_g_per_s": 750.0, "t_rest_max_s": 0.19}),
    "h3-95m": MappingProxyType({"plan": "force", "s_plan_fraction": 1.0, "a_bar_min_g": 35.0,
                                "hold_a_bar_g": 20.0, "noise": NoiseModel(sigma_bias_m=1e-3),
                                "plan_mass_exponent": 1.25, "rest_jerk_g_per_s": 1500.0}),
})


#: the tuned keys that only the one design takes: a per-pulse (clairvoyant) design keeps the class
#: default. Its table reference is tracked by the PI controller, on whose loop the pay-out bias state
#: makes the results worse (``sim.design.observer``); the other tuned keys are the on-line plan's,
#: which a table reference does not read
ONE_DESIGN_ONLY = ("noise",)


def occupant_settings(occupant, *, per_pulse: bool = False, **changes) -> DesignSettings:
    """The design settings for an occupant (``sim.model.occupants.Occupant``): its space ``s0_m``,
    its design deflection limit and its tuned settings (:data:`OCCUPANT_TUNING`, by name; with
    ``per_pulse``, for a per-pulse design, without :data:`ONE_DESIGN_ONLY`), then ``changes`` (which
    win). The 50th male's are the class defaults (0.2 m, 35 mm, the ride-down plan
    at 1.15, a 25 g hand-over), so his settings are ``DesignSettings(**changes)``."""
    tuned = {k: v for k, v in OCCUPANT_TUNING.get(occupant.name, {}).items()
             if not (per_pulse and k in ONE_DESIGN_ONLY)}
    own = {"s0_m": occupant.space_m, "deflection_limit_m": occupant.deflection_design_m, **tuned}
    return DesignSettings(**{**own, **changes})
