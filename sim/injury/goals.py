"""The protection goals of the one design, as the issues state them: one rule for the report and the tuning.

The goal table (issues 22 and 23) judges a controlled run against, on the same crash and occupant:

* production (:data:`PRODUCTION`, the 4 kN limiter with the pretensioner): a3ms never above it;
  CTI at least 15 % below it from 30 km/h closing speed, never above it below;
* the fixed low limiter (:data:`LOW`, 2 kN with the pretensioner): CTI never above it wherever that
  belt keeps the occupant within its space;
* the adaptive limiter a car can carry (:data:`ADAPTIVE`): CTI never above it;
* the clairvoyant best adaptive limiter (the lowest CTI of the passive levels given that keep the
  occupant within its space): CTI never above it where the bound is at least 5 % below it;
* the bound: CTI <= 1.10 x the bound;
* the occupant's own limits: excursion within its space, chest deflection at most its design limit
  + 1 mm.

The rules are plain functions of the runs' summaries (no model, no run here).
``benchmarks/family_report.py`` judges a campaign with :func:`margins`;
``sim.design.tuning.online_score`` counts the training pulses on which a setting meets the goals
that need neither the bound nor the clairvoyant limiter's grid (:data:`TUNING_GOALS`).
"""

from __future__ import annotations

import math

__all__ = ["ADAPTIVE", "BOUND_BELOW_BEST", "BOUND_FACTOR", "DEFLECTION_SLACK_MM", "GOALS", "LOW",
           "PRODUCTION", "REDUCTION", "TUNING_GOALS", "UNREACHABLE", "V_GOAL_KPH", "V_GOAL_SLACK_KPH",
           "margins"]

PRODUCTION = "passive:load_limit_kn=4,pretensioner_mm=100"
LOW = "passive:load_limit_kn=2,pretensioner_mm=100"
ADAPTIVE = "adaptive"
REDUCTION = 0.15  # the "at least 15 % below production"
V_GOAL_KPH = 30.0  # from this closing speed on
#: a closing speed this close below V_GOAL_KPH counts as it: a 30 km/h pulse's closing speed comes
#: out of the shapes as 29.99999999999993 (7e-14 km/h low), far inside it
V_GOAL_SLACK_KPH = 1e-6
DEFLECTION_SLACK_MM = 1.0
BOUND_FACTOR = 1.10  # the "CTI <= 1.10 x the bound"
BOUND_BELOW_BEST = 0.95  # the clairvoyant limiter's goal applies where the bound is >= 5 % below it
#: a goal's margin where the bound shows the goal cannot be reached (not a miss, not a met goal)
UNREACHABLE = None
GOALS = ("cti_vs_bound", "a3ms_vs_production", "cti_vs_production", "cti_vs_low_limiter",
         "cti_vs_adaptive_limiter", "cti_vs_best_adaptive", "excursion", "deflection")
#: the goals a run can be judged on with the three belts alone (no bound, no clairvoyant grid)
TUNING_GOALS = ("a3ms_vs_production", "cti_vs_production", "cti_vs_low_limiter", "cti_vs_adaptive_limiter",
                "excursion", "deflection")


def margins(ctrl: dict, belts: dict, v_kph: float, bound: dict | None = None) -> dict:
    """Each goal's margin for one crash.

    Parameters
    ----------
    ctrl : dict
        The controlled run's summary with its occupant's keys (``occupant_space_m``,
        ``occupant_deflection_design_mm``: ``sim.model.occupants.Occupant.summary``).
    belts : dict
        The passive runs' summaries by restraint: at least :data:`PRODUCTION`, :data:`LOW` and
        :data:`ADAPTIVE`; every ``passive:...pretensioner_mm=100`` level given counts for the
        clairvoyant limiter.
    v_kph : float
        The pulse's closing speed (km/h; ``sim.devices.precrash.true_closing_speed_mps`` x 3.6): what
        the 30 km/h rule is stated in, not the velocity change, which holds the rebound (within
        :data:`V_GOAL_SLACK_KPH` of 30 km/h counts as 30).
    bound : dict, optional
        The bound run's summary (None: no bound; its goal does not apply).

    Returns
    -------
    dict
        Goal (:data:`GOALS`) -> margin in the goal's own unit (CTI, g, m, mm): >= 0 met, +inf the
        goal does not apply, :data:`UNREACHABLE` missed where the bound shows it cannot be reached.
    """
    space = ctrl["occupant_space_m"]
    prod, low = belts[PRODUCTION], belts[LOW]
    levels = [r for k, r in belts.items() if k.startswith("passive:") and k.endswith("pretensioner_mm=100")]
    inside = [r for r in levels if r["chest_excursion_max_m"] <= space]
    best = min(inside or levels, key=lambda r: (r["cti"] if inside else r["chest_excursion_max_m"]))
    from_goal_speed = v_kph + V_GOAL_SLACK_KPH >= V_GOAL_KPH
    keep = 1.0 - REDUCTION if from_goal_speed else 1.0
    b = None if bound is None else bound["cti"]
    best_applies = b is None or b <= BOUND_BELOW_BEST * best["cti"]
    vs_prod = keep * prod["cti"] - ctrl["cti"]
    if vs_prod < 0.0 and b is not None and from_goal_speed and b > keep * prod["cti"]:
        vs_prod = UNREACHABLE  # the 15 % below production that even the bound does not reach
    return {
        "cti_vs_bound": math.inf if b is None else BOUND_FACTOR * b - ctrl["cti"],
        "a3ms_vs_production": prod["chest_a3ms_g"] - ctrl["chest_a3ms_g"],
        "cti_vs_production": vs_prod,
        "cti_vs_low_limiter": (low["cti"] - ctrl["cti"] if low["chest_excursion_max_m"] <= space
                               else math.inf),
        "cti_vs_adaptive_limiter": belts[ADAPTIVE]["cti"] - ctrl["cti"],
        "cti_vs_best_adaptive": best["cti"] - ctrl["cti"] if best_applies else math.inf,
        "excursion": space - ctrl["chest_excursion_max_m"],
        "deflection": (ctrl["occupant_deflection_design_mm"] + DEFLECTION_SLACK_MM
                       - ctrl["chest_deflection_max_mm"]),
    }
