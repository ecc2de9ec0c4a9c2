"""Reference, force cap and deflection gain of a design: a search that runs the closed loop.

The controller's loop (K, Kp, observer: :mod:`sim.design.controller`, by the margins of the linear
loop) stays as designed; :func:`choose_thorax` chooses what it is asked to do and how hard it may
pull, by running each candidate in the nonlinear closed loop (``sim.loop.closed_loop``) on the design
model and ranking the runs by CTI under the chest excursion and deflection limits.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

#: chest deflection limit of the design (m): below UN R137's and Euro NCAP's 42 mm lower limit,
#: towards Euro NCAP's 22 mm full-points level; the issue's default
DEFLECTION_LIMIT_M = 0.035
#: later ends of the reference tried, after the vehicle's minimum velocity (s)
TE_EXTRA_S = (0.0, 0.01, 0.02)
#: shortest ramp-up of the reference tried (s)
RAMP_MIN_S = (0.0, 0.02)
#: forward space the reference is planned for, as fractions of the design's S0
SPACE_FRACTIONS = (1.0, 0.6)
#: force caps tried (N), besides the actuator's own maximum: load-limiter-like levels
F_CAPS_N = (4000.0, 3500.0, 3000.0, 2750.0, 2500.0, 2250.0, 2000.0)
#: ranking of candidates that miss a limit: CTI plus this much per m over (1 cm over costs 0.1)
W_OVER_PER_M = 10.0
#: deflection gains tried (N/m): 0 (plain PI), then cuts of 0.1-2 kN per mm above the limit
K_DEFLECTION_N_PER_M = (0.0, 1.0e5, 3.0e5, 1.0e6, 2.0e6)


_KNOBS = ("te_s", "ramp_min_s", "s0_ref_m", "f_cap_n", "k_deflection_n_per_m")


@dataclass(frozen=True)
class ThoraxChoice:
    """Result of :func:`choose_thorax`.

    Attributes
    ----------
    design : dict
        The design with the chosen reference, force cap and ``thorax`` section, re-hashed.
    choice : dict
        ``te_s`` (end of the reference, pulse time, s), ``ramp_min_s`` (s), ``s0_ref_m`` (space the
        reference plans for, m), ``f_cap_n`` (the controller's force limit, N),
        ``k_deflection_n_per_m`` (N/m), with the run's figures and ``feasible``.
    summary : dict
        ``sim.injury.metrics.injury_summary`` of the chosen design's closed-loop run on the design model.
    candidates : list of dict
        Every candidate tried, as ``choice``.
    rule : str
    """

    design: dict
    choice: dict
    summary: dict
    candidates: list
    rule: str


def _candidate(design: dict, pulse, c: dict, deflection_limit_m: float) -> dict | None:
    """A copy of ``design`` for candidate ``c`` (module docstring of :func:`choose_thorax`); None if
    the reference is infeasible."""
    from rt.config import design_hash
    from rt.errors import InputError
    from sim.design.profile import profile_from_pulse

    st = design["meta"]["settings"]
    t_det = st["detection_tick"] * design["ts_s"]
    try:
        prof = profile_from_pulse(pulse, s0_m=c["s0_ref_m"], s1_m=st["s1_m"], t0_s=t_det, te_s=c["te_s"],
                                  ramp_min_s=c["ramp_min_s"])
    except InputError:
        return None
    d = json.loads(json.dumps(design))
    d["reference"] = {"kind": "table", "a_opt_mps2": prof.a_opt_mps2, "t0_s": 0.0, "t1_s": prof.t1_s - t_det,
                      "t2_s": prof.t2_s - t_det, "te_s": prof.te_s - t_det}
    d["meta"]["settings"]["profile_pulse_time"] = prof.to_dict()
    ctrl = d["controller"]
    ctrl["f_max_n"] = c["f_cap_n"]
    ctrl["f_fallback_n"] = min(ctrl["f_fallback_n"], c["f_cap_n"])  # SAFE's limiter within the cap too
    d["thorax"] = {"deflection_limit_m": deflection_limit_m,
                   "k_deflection_n_per_m": c["k_deflection_n_per_m"]}
    d["hash"] = design_hash(d)
    return d


def choose_thorax(pulse, design: dict, *, plant=None, deflection_limit_m: float = DEFLECTION_LIMIT_M,
                  s0_m: float | None = None, te_extra_s=TE_EXTRA_S, ramp_min_s=RAMP_MIN_S,
                  space_fractions=SPACE_FRACTIONS, f_caps_n=F_CAPS_N,
                  k_deflection_n_per_m=K_DEFLECTION_N_PER_M, seed: int = 1) -> ThoraxChoice:
    """Reference, force cap and deflection gain for the lowest CTI on the design model, with the
    chest excursion <= ``s0_m`` and the chest deflection <= ``deflection_limit_m``.

    The controller's loop (K, Kp, observer) stays as designed; what changes is what it is asked to
    do and how hard it may pull. A candidate is: the optimal reference (``sim.design.profile``) ending at
    ``te`` = the vehicle's minimum-velocity time plus ``te_extra_s``, with the shortest ramp-up
    ``ramp_min_s``, planned for ``space_fractions`` of the space; the controller's force limit
    ``f_max_n`` capped at the actuator's maximum or one of ``f_caps_n``; and the deflection gain.
    Each runs in the closed loop (``sim.loop.closed_loop``, with the actuator kind the design records) on
    the design model. Candidates meeting both limits are ranked by CTI (``sim.injury.metrics.cti``) and
    come first; the others by CTI plus ``W_OVER_PER_M`` times the sum of the two overshoots (m).

    Why these knobs. Deflection follows the belt force almost statically on this model (about 12 mm
    per kN at the retractor), so the limit on it is a limit on the force: the cap. A later ``te``
    lets the chest use the forward space instead of stopping with the vehicle; a longer ramp asks
    less before the slack is gone; a smaller planned space makes the reference ask for force earlier,
    which the cap then holds (the shape of a load limiter, which the CTI bound's force history also
    has). The deflection gain acts on the observer's estimate, which the core passes on (k_d > 0 is
    only chosen where it lowers CTI).

    The search is staged (coordinate search): the reference grid at the actuator's maximum, the caps
    at the best reference, the reference grid again at the best cap, then the gains.
    """
    from rt.config import design_hash
    from sim.injury.metrics import trace_injury_summary
    from sim.loop.closed_loop import run_closed_loop

    s0 = float(design["meta"]["settings"]["s0_m"] if s0_m is None else s0_m)
    intercepts = None if plant is None else plant.occupant.intercepts  # the CTI of who sits in it
    if not (math.isfinite(deflection_limit_m) and deflection_limit_m > 0):
        raise ValueError(f"deflection_limit_m must be > 0, got {deflection_limit_m!r}")
    f_top = float(design["controller"]["f_max_n"])
    t_end = float(pulse.t_s[-1])
    cands: list[dict] = []
    best: list = [None]
    tried: set = set()

    def trial(c: dict) -> None:
        key = tuple(sorted(c.items()))
        if key in tried:
            return
        tried.add(key)
        d = _candidate(design, pulse, c, deflection_limit_m)
        if d is None:
            return
        try:
            tr = run_closed_loop(pulse, d, plant=plant, seed=seed)
        except FloatingPointError:
            return
        s = trace_injury_summary(tr, intercepts=intercepts)
        over = (max(0.0, s["chest_excursion_max_m"] - s0)
                + max(0.0, s["chest_deflection_max_mm"] * 1e-3 - deflection_limit_m))
        row = {**c, "cti": s["cti"], "chest_a3ms_g": s["chest_a3ms_g"],
               "chest_deflection_max_mm": s["chest_deflection_max_mm"],
               "chest_excursion_max_m": s["chest_excursion_max_m"], "feasible": over == 0.0}
        cands.append(row)
        rank = (over > 0.0, s["cti"] + W_OVER_PER_M * over)
        if best[0] is None or rank < best[0][0]:
            best[0] = (rank, d, row, s)

    tes = sorted({min(float(pulse.te_s) + float(x), t_end) for x in te_extra_s})
    refs = [{"te_s": te, "ramp_min_s": float(r), "s0_ref_m": s0 * float(f)}
            for te in tes for r in ramp_min_s for f in space_fractions]

    def at_best(**over) -> dict:
        row = best[0][2]
        return {k: row[k] for k in _KNOBS} | over

    for ref in refs:
        trial({**ref, "f_cap_n": f_top, "k_deflection_n_per_m": 0.0})
    if best[0] is None:
        raise RuntimeError(f"no reference candidate could be run on {pulse.name!r}")
    for cap in f_caps_n:
        if cap < f_top:
            trial(at_best(f_cap_n=float(cap)))
    cap = best[0][2]["f_cap_n"]
    for ref in refs:
        trial({**ref, "f_cap_n": cap, "k_deflection_n_per_m": 0.0})
    for k_d in k_deflection_n_per_m:
        trial(at_best(k_deflection_n_per_m=float(k_d)))
    _, d, row, s = best[0]
    rule = (f"lowest CTI on the design model with excursion <= {s0:g} m and deflection <= "
            f"{deflection_limit_m * 1e3:g} mm; staged search over te = te_vehicle + {list(te_extra_s)} s, "
            f"ramp >= {list(ramp_min_s)} s, planned space {list(space_fractions)} x S0, force cap "
            f"{[f_top, *f_caps_n]} N, k_d {list(k_deflection_n_per_m)} N/m")
    d["meta"]["thorax_design"] = {"rule": rule, **row, "deflection_limit_m": deflection_limit_m,
                                  "candidates": len(cands)}
    d["hash"] = design_hash(d)
    return ThoraxChoice(design=d, choice=row, summary=s, candidates=cands, rule=rule)
