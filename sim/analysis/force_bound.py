"""How low the chest deceleration can go on the design model: a yardstick for belt-force controllers.

The reference profile's ``a_opt`` (``sim.design.profile``) is the limit for a RIGID chest point in the
space ``S0``. The occupant of the design model is not rigid (webbing stretch, chest deflection,
pelvis sinking into the cushion), so neither that number nor a controller's result says how much
better a belt force COULD do on this plant. This module answers that by direct optimal control:
search the belt-force history itself, with the pulse known in advance, for the lowest peak chest
acceleration that keeps the chest excursion within ``S0``. No controller, no observer, no sensor
noise, perfect foresight from the detection tick on, no actuator lag, and the rate, excursion and
deflection limits as soft penalties. Use it to judge a controller (how far it is from the best
force history found) and to tell a plant limit from a controller limit; it is not a proof that
nothing better exists (the search is local, and the knots restrict the force's shape).

Method (single shooting, derivative-free):

* the force held at the retractor stays at the standby force (the plant's pretension) until
  ``t_start_s``, by default the crash-detection tick of the firmware's rule (the actuator cannot
  act on a crash it has not detected); from there it is piecewise linear on knots every ``knot_s``
  (then held), clipped to ``[f_min_n, f_max_n]``; the actuator's force-rate limit between knots,
  the standby force at ``t_start_s`` included, is a quadratic penalty (its lag is left out: the
  knots ARE its output);
* objective ``a3ms``: a smooth maximum of ``|a_chest|`` (CFC 180, in g): the ``p``-norm of the samples
  with ``p = 24``, never below the peak and above it by the number of samples near the peak to the
  power ``1/p`` (so a brief peak costs less than a long one, as in a3ms); objective ``cti``: that
  smooth maximum over the occupant's acceleration intercept plus the peak chest deflection (CFC 180)
  over its deflection intercept (the 50th's 85 g and 102 mm), the Combined Thoracic Index's form
  (``sim.injury.metrics.cti``), with the penalties below divided by the intercept; plus a
  quadratic penalty on the chest excursion above ``s0_m - margin_m`` and, if a limit is given, on
  the chest deflection above ``deflection_max_m`` (left free, the search trades deflection for
  deceleration);
* Powell's method with bounds (scipy) from each warm start in turn (default: the best passive
  belt's force history, ``sim.crash.baselines.best_passive_belt``; the CLI adds the controller's), with
  a fixed evaluation budget per start, so a run is deterministic; the best end point wins. Starting
  from a controller's own force history makes the result never worse than that history resampled
  onto the knots;
* the result is re-simulated once and reported with ``sim.injury.metrics.injury_summary``;
* with ``device`` (an actuator a car could carry), every run commands the force history through that
  device instead (``sim.analysis.device_replay``): its lag, power and direction limits and its
  pretensioner are then in the bound, which is that device's own.

Being a local search, the result is an UPPER bound on the relaxed problem's optimum: a force
history that achieves it is written out and can be re-run (``--restraint open-loop:force.csv``);
check its excursion and deflection, which the penalties let exceed their limits by a little.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from rt.errors import InputError
from sim.analysis.device_replay import replay_on_device
from sim.common.constants import G0
from sim.crash.pulses import Pulse
from sim.crash.restraint import OpenLoop
from sim.crash.simulate import simulate
from sim.crash.trace import Trace
from sim.devices.actuator import F_MAX_N, F_RATE_MAX_N_PER_S
from sim.injury.metrics import cfc_filter, trace_injury_summary
from sim.model.plant import DesignModel

P_NORM = 24
#: Powell keeps an N x N direction set: 500 knots is 2 ms over a second, 2 MB of directions
MAX_KNOTS = 500
#: excursion penalty, g per m^2 above ``s0 - margin`` (1 cm over costs 10 g)
W_EXCURSION = 1.0e5
#: rate-limit penalty, g per N^2 of excess change between knots
W_RATE = 1.0e-6
OBJECTIVES = ("a3ms", "cti")


@dataclass(frozen=True)
class ForceBound:
    """Result of :func:`force_bound`.

    Attributes
    ----------
    time_s, f_belt_n : ndarray
        Knots of the best force history found (the ``open-loop:FILE.csv`` columns).
    trace : Trace
        Its run on the design model.
    summary : dict
        ``injury_summary`` of that run.
    objective_g, warm_objective_g : float
        Objective of the result and of the warm start it came from (g for ``a3ms``; CTI units
        for ``cti``).
    n_eval : int
        Objective evaluations used (all starts).
    start : int
        Index of the warm start the result came from.
    objective : {"a3ms", "cti"}
        What was minimised (module docstring).
    """

    time_s: np.ndarray
    f_belt_n: np.ndarray
    trace: Trace
    summary: dict
    objective_g: float
    warm_objective_g: float
    n_eval: int
    start: int = 0
    objective: str = "a3ms"


def _check(name: str, v: float, lo: float, hi: float = math.inf) -> float:
    v = float(v)
    if not (math.isfinite(v) and lo < v <= hi):
        raise InputError(f"force bound: {name} must be in ({lo:g}, {hi:g}], got {v!r}")
    return v


def check_options(pulse: Pulse, *, s0_m: float, margin_m: float = 0.005, knot_s: float,
                  max_evals: int, deflection_max_m: float | None = None, objective: str = "a3ms") -> None:
    """Raise InputError for options :func:`force_bound` cannot use (cheap: call before slow work)."""
    if objective not in OBJECTIVES:
        raise InputError(f"force bound: objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    s0_m = _check("s0_m", s0_m, 0.0)
    margin_m = float(margin_m)
    if not (math.isfinite(margin_m) and 0.0 <= margin_m < s0_m):
        raise InputError(f"force bound: margin_m must be in [0, s0_m), got {margin_m!r}")
    duration = float(pulse.t_s[-1] - pulse.t_s[0])
    knot_s = _check("knot_s", knot_s, 0.0, duration)
    if knot_s < pulse.dt_s - 1e-12 or duration / knot_s + 1 > MAX_KNOTS:
        raise InputError(f"force bound: knot_s must be >= the pulse step {pulse.dt_s:g} s and give at most "
                         f"{MAX_KNOTS} knots over {duration:g} s, got {knot_s!r}")
    if isinstance(max_evals, bool) or not isinstance(max_evals, int) or max_evals < 1:
        raise InputError(f"force bound: max_evals must be an integer >= 1, got {max_evals!r}")
    if deflection_max_m is not None:
        _check("deflection_max_m", deflection_max_m, 0.0)


def force_bound(pulse: Pulse, *, plant: DesignModel | None = None, s0_m: float | None = None,
                margin_m: float = 0.005, knot_s: float = 0.004, max_evals: int = 3000,
                f_min_n: float = 0.0, f_max_n: float = F_MAX_N,
                f_rate_max_n_per_s: float = F_RATE_MAX_N_PER_S, deflection_max_m: float | None = None,
                t_start_s: float | None = None, f_start_n: float | None = None,
                warm_starts: list[tuple[np.ndarray, np.ndarray]] | None = None,
                objective: str = "a3ms", progress=None, device=None) -> ForceBound:
    """Best belt-force history found for ``pulse`` (module docstring).

    Parameters
    ----------
    pulse : Pulse
    plant : DesignModel, optional
    s0_m : float, optional
        Forward space for the chest excursion (m); default the plant's occupant's
        (``plant.occupant.space_m``, 0.2 m for the 50th male).
    margin_m : float
        The excursion penalty starts at ``s0_m - margin_m`` (m).
    knot_s : float
        Knot spacing of the force history (s).
    max_evals : int
        Objective evaluations per warm start (each one crash run, ~35 ms).
    f_min_n, f_max_n, f_rate_max_n_per_s : float
        Actuator range (N) and rate limit (N/s).
    deflection_max_m : float, optional
        Chest deflection limit (m), penalized like the excursion; None: free.
    t_start_s : float, optional
        Pulse time (s) from which the force may change; default: the crash-detection tick of the
        per-pulse (clairvoyant) design, which knows the crash as this bound does
        (``sim.design.detection.per_pulse_detection_tick``; a pulse it never detects is an
        InputError).
    f_start_n : float, optional
        Standby force held until then (N), in ``[0, f_max_n]``; default: the plant's pretension.
    warm_starts : list of (time_s, f_belt_n), optional
        Force histories to start from (interpolated onto the knots); default: the best passive belt.
    objective : {"a3ms", "cti"}
        What to minimise (module docstring).
    progress : callable, optional
        ``progress(n)`` after each crash run of the search, ``n`` the runs so far (a caller's
        progress display; at most about ``(max_evals + 1)`` per warm start).
    device : sim.devices.actuator_kinds.ActuatorSpec, optional
        Search through this device: each force history is its command from ``t_start_s`` on
        (``sim.analysis.device_replay.replay_on_device``: lag, power and direction limits, the
        pretensioner fired at ``t_start_s``), and the knots are the command, not the force held; the
        rate penalty is then off, since the device limits its own rate and a command may lead its
        lag. A device run costs two to four times an ideal one. None (default): the knots are the
        force held at the retractor (an ideal source within ``[f_min_n, f_max_n]``).
    """
    plant = plant if plant is not None else DesignModel()
    s0_m = plant.occupant.space_m if s0_m is None else s0_m
    check_options(pulse, s0_m=s0_m, margin_m=margin_m, knot_s=knot_s, max_evals=max_evals,
                  deflection_max_m=deflection_max_m, objective=objective)
    cti_form = objective == "cti"
    if not (math.isfinite(f_min_n) and math.isfinite(f_max_n) and 0.0 <= f_min_n < f_max_n):
        raise InputError("force bound: needs 0 <= f_min_n < f_max_n")
    rate = _check("f_rate_max_n_per_s", f_rate_max_n_per_s, 0.0)
    d_max = math.inf if deflection_max_m is None else float(deflection_max_m)  # checked above
    a_int_g, d_int_m = plant.occupant.intercepts  # the CTI of the occupant that sits in the plant
    t0, t_end = float(pulse.t_s[0]), float(pulse.t_s[-1])
    if t_start_s is None:
        from sim.design.detection import per_pulse_detection_tick
        from sim.design.settings import TS_S

        t_start_s = t0 + per_pulse_detection_tick(pulse) * TS_S
    t_start = float(t_start_s)
    if not (math.isfinite(t_start) and t0 <= t_start < t_end - knot_s):
        raise InputError(f"force bound: t_start_s must leave at least one knot inside the pulse "
                         f"[{t0:g}, {t_end:g}] s, got {t_start_s!r}")
    f_start = float(plant.equilibrium().f_belt_n) if f_start_n is None else float(f_start_n)
    # the standby force is the retractor's before the actuator acts (a brake's floor, its drag while
    # paying out, does not apply to a belt at rest): it may lie below f_min_n
    if not (math.isfinite(f_start) and 0.0 <= f_start <= f_max_n):
        raise InputError(f"force bound: f_start_n must be in [0, {f_max_n:g}] N, got {f_start!r}")
    free_t = t_start + knot_s * np.arange(1, int(math.floor((t_end - t_start) / knot_s + 1e-9)) + 1)
    head_t = np.array([t0, t_start]) if t_start > t0 else np.array([t_start])
    knots = np.concatenate([head_t, free_t])
    head_f = np.full(len(head_t), f_start)

    def full(f_free: np.ndarray) -> np.ndarray:
        return np.concatenate([head_f, np.clip(f_free, f_min_n, f_max_n)])

    if warm_starts is None:
        from sim.crash.baselines import best_passive_belt

        _, tr_p, _ = best_passive_belt(pulse, plant, s0_m=s0_m)
        warm_starts = [(tr_p.time_s, tr_p.f_belt_n)]
    if not warm_starts:
        raise InputError("force bound: warm_starts is empty")
    starts = []
    for t_w, f_w in warm_starts:
        t_w, f_w = np.asarray(t_w, dtype=float), np.asarray(f_w, dtype=float)
        if t_w.shape != f_w.shape or t_w.ndim != 1 or len(t_w) < 2 or not (
                np.all(np.isfinite(t_w)) and np.all(np.isfinite(f_w)) and np.all(np.diff(t_w) > 0)):
            raise InputError("force bound: a warm start needs >= 2 finite samples, time increasing")
        starts.append(np.clip(np.interp(free_t, t_w, f_w), f_min_n, f_max_n))
    dt = pulse.dt_s
    df_max = rate * knot_s
    count = [0]

    def run(f_free: np.ndarray) -> Trace:
        if device is not None:  # NaN rows from a failed tick on: the cost below refuses them (1e6)
            return replay_on_device(pulse, plant, device, knots, full(f_free), t_start)
        return simulate(pulse, OpenLoop(path="force-bound", time_s=knots, f_belt_n=full(f_free)), plant=plant)

    def cost(f: np.ndarray) -> float:
        count[0] += 1
        if progress is not None:
            progress(count[0])
        try:
            tr = run(f)
        except FloatingPointError:
            return 1e6
        a = np.abs(cfc_filter(tr.a_chest_mps2, dt, 180.0)) / G0
        a_max = float(np.max(a))
        if not math.isfinite(a_max):
            return 1e6
        exc, defl = float(np.max(tr.chest_excursion_m)), float(np.max(tr.chest_deflection_m))
        if not (math.isfinite(exc) and math.isfinite(defl)):
            return 1e6
        smooth = a_max * float(np.sum((a / a_max) ** P_NORM)) ** (1.0 / P_NORM) if a_max > 0 else 0.0
        over = max(0.0, exc - (s0_m - margin_m))
        over_d = max(0.0, defl - d_max)
        # the ideal source's rate limit; a device limits its own rate, and a command may lead its lag
        excess = np.zeros(1) if device is not None else np.maximum(
            0.0, np.abs(np.diff(np.concatenate([[f_start], np.clip(f, f_min_n, f_max_n)]))) - df_max)
        j = (smooth + W_EXCURSION * (over * over + over_d * over_d)
             + W_RATE * float(np.sum(excess * excess)))
        if cti_form:  # the CTI's own scale: g over its intercept, deflection over its (50th: 85 g, 102 mm)
            d_peak = float(np.max(cfc_filter(tr.chest_deflection_m, dt, 180.0)))
            j = j / a_int_g + d_peak / d_int_m
        return j

    best = None
    for i, f0 in enumerate(starts):
        j0 = cost(f0)
        res = optimize.minimize(cost, f0, method="Powell", bounds=[(f_min_n, f_max_n)] * len(free_t),
                                options={"maxfev": max_evals, "xtol": 1.0, "ftol": 1e-6})
        f_i, j_i = (res.x, float(res.fun)) if res.fun < j0 else (f0, j0)
        if best is None or j_i < best[1]:
            best = (f_i, j_i, j0, i)
    f_best, j_best, j0, i_best = best
    if j_best >= 1e6:
        raise InputError("force bound: no force history tried could be integrated on this plant")
    tr = run(f_best)
    s = trace_injury_summary(tr, intercepts=plant.occupant.intercepts)
    return ForceBound(time_s=knots, f_belt_n=full(f_best), trace=tr, summary=s, objective_g=j_best,
                      warm_objective_g=j0, n_eval=count[0], start=i_best, objective=objective)
