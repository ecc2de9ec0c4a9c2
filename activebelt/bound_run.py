"""The force bound as a run: its checked spec, the search, its run folder (``activebelt bound`` and the
campaign's ``runner = "bound"`` both run it through here).

A bound run searches the belt-force history with the lowest objective on the design model
(``sim.analysis.force_bound``) for one pulse, occupant and plant. Its settings are the parameters of
:func:`bound_spec` and nothing else: the search's budget (``max_evals`` per warm start, ``knot_s``)
and tolerances (``sim.analysis.force_bound``: 1 N on the knots, 1e-6 on the objective) are stated in
the summary, so two runs with equal specs search alike.

With ``start = "firmware"`` the force may change only from the tick the firmware's own rule detects
the crash, and the search starts also from the one design's closed-loop run (``warm =
"passive+controlled"``) and, for the CTI, the fixed low limiter's: the search keeps the best of what
it starts from, so the bound is not above those force histories as the knots resample them (an
ideal source within the actuator's range and rate replaying them: not the same runs, since the
device's power and direction limits are not in the bound). The one design is made for the
occupant's NOMINAL model and runs on the plant given (``plant_params``), as the car is flashed once;
its hash is in the summary (``occupant_design_hash``), so a report can check that the controlled runs
it judges ran the same design. ``start = "per-pulse"`` warm-starts from the per-pulse design instead,
made for the nominal model as ``simulate --design-per-pulse`` makes it.

The search's force is that of an ideal source within the device's range and rate (``search =
"ideal"``), or the command of the device itself (``search = "device"``: the device's own bound, two
to four times the time). The force found is then commanded through the device itself
(``sim.analysis.device_replay``: its lag, power and direction limits, the pretensioner fired at the
start tick), and the summary gives that run's figures as ``device_cti``, ``device_chest_a3ms_g``,
``device_chest_deflection_max_mm`` and ``device_chest_excursion_max_m`` (:data:`DEVICE_KEYS`): a run
the device can give, so where it also keeps the space and the deflection limit, the best the device
allows within them lies between the two, and where they are close the bound is fair to the device
(with ``search = "device"`` the two are the same run).
"""

from __future__ import annotations

from dataclasses import dataclass

from rt.errors import InputError

__all__ = ["BOUND_KEYS", "DEVICE_KEYS", "SEARCHES", "BoundResult", "BoundSpec", "bound", "bound_spec",
           "write_bound_folder"]

#: what ``activebelt bound`` prints
BOUND_KEYS = ("chest_a3ms_g", "peak_chest_accel_g", "chest_excursion_max_m", "chest_deflection_max_mm",
              "cti", "device_cti", "best_passive_a3ms_g", "a_opt_g", "n_eval", "warm_start")
#: the figures of the force found replayed through the device, in the summary as ``device_<key>``
DEVICE_KEYS = ("cti", "chest_a3ms_g", "chest_deflection_max_mm", "chest_excursion_max_m")
OBJECTIVES = ("a3ms", "cti")
STARTS = ("per-pulse", "firmware")
WARMS = ("passive", "passive+controlled")
#: what each crash run of the search is: the force held by an ideal source within the device's range
#: and rate, or the force commanded through the device itself
SEARCHES = ("ideal", "device")
KNOT_S = 0.004  # knot spacing of the force history (s)
MAX_EVALS = 3000  # crash runs per warm start (Powell's maxfev: a count, not a strict limit)


@dataclass(frozen=True)
class BoundSpec:
    """A checked bound run (make it with :func:`bound_spec`)."""

    pulse: object  # sim.crash.pulses.Pulse
    occupant: str
    plant: object  # the DesignModel the search runs on
    plant_changes: str | None  # its --plant-param label, None: the occupant's nominal model
    nominal: object  # the occupant's nominal DesignModel (the one design is made for it)
    actuator: object  # ActuatorSpec: its force range and rate bound the search
    objective: str
    start: str
    warm: str
    s0_m: float
    deflection_max_m: float | None
    knot_s: float
    max_evals: int
    t_start_s: float  # pulse time the force may change from (the start's detection tick)
    search: str = "ideal"


@dataclass(frozen=True)
class BoundResult:
    spec: BoundSpec
    trace: object  # sim.crash.trace.Trace of the best force history
    time_s: object  # the best force history (s, N)
    f_belt_n: object
    summary: dict


def bound_spec(*, pulse, occupant: str | None = None, plant_params=None, actuator="ideal",
               objective: str = "a3ms", start: str = "per-pulse", warm: str = "passive+controlled",
               s0_m: float | None = None, deflection_max_m: float | None = None, knot_s: float = KNOT_S,
               max_evals: int = MAX_EVALS, search: str = "ideal") -> BoundSpec:
    """A checked :class:`BoundSpec`; a bad input is a one-line ``InputError`` before any search.

    Parameters
    ----------
    pulse : str or sim.crash.pulses.Pulse
        As ``--pulse`` takes it.
    occupant : str, optional
        One of ``sim.model.occupants.OCCUPANTS`` (default the 50th male).
    plant_params : list of str, optional
        ``NAME=VALUE`` / ``NAME=xFACTOR`` changes of the occupant's model (``--plant-param``).
    actuator : str or ActuatorSpec
        ``KIND[:key=value,...]``: its force range and rate bound the force history (default
        ``ideal``, the paper's 0-16 kN source).
    objective : {"a3ms", "cti"}
        Minimise the chest a3ms or the Combined Thoracic Index.
    start : {"per-pulse", "firmware"}
        The tick the force may change from: the per-pulse design's detection or the firmware's own.
    warm : {"passive", "passive+controlled"}
        Warm starts: the passive belts, and also the controller's run.
    s0_m : float, optional
        Forward space (m); default the occupant's.
    deflection_max_m : float, optional
        Chest deflection limit (m); default free for a3ms, the occupant's design limit for cti.
    knot_s : float
        Knot spacing of the force history (s).
    max_evals : int
        Crash runs per warm start.
    search : {"ideal", "device"}
        Each crash run of the search holds the force at the retractor (an ideal source within the
        actuator's range and rate), or commands it through the actuator itself (its lag, power and
        direction limits, its pretensioner: the device's own bound, two to four times the time).
    """
    from activebelt.api import run_plants
    from rt.enums import TICK_S
    from sim.analysis.force_bound import check_options
    from sim.crash.pulses import parse_pulse
    from sim.design.detection import firmware_detection_tick, per_pulse_detection_tick
    from sim.design.settings import occupant_settings
    from sim.devices.actuator_kinds import ActuatorSpec, parse_actuator
    from sim.model.occupants import DEFAULT_OCCUPANT, OCCUPANTS

    occupant = DEFAULT_OCCUPANT if occupant is None else occupant
    if occupant not in OCCUPANTS:
        raise InputError(f"bound: occupant {occupant!r} is not one of {', '.join(OCCUPANTS)}")
    for name, value, allowed in (("objective", objective, OBJECTIVES), ("start", start, STARTS),
                                 ("warm", warm, WARMS), ("search", search, SEARCHES)):
        if value not in allowed:
            raise InputError(f"bound: {name} {value!r} is not one of {', '.join(allowed)}")
    pulse = parse_pulse(pulse) if isinstance(pulse, str) else pulse
    act = actuator if isinstance(actuator, ActuatorSpec) else parse_actuator(str(actuator))
    plant, changes, nominal = run_plants(plant_params, occupant)
    occ = nominal.occupant
    s0 = occ.space_m if s0_m is None else float(s0_m)
    d_max = deflection_max_m
    if d_max is None and objective == "cti":
        d_max = occ.deflection_design_m
    check_options(pulse, s0_m=s0, knot_s=knot_s, max_evals=max_evals, deflection_max_m=d_max,
                  objective=objective)
    # the force may change from the detection tick on: the per-pulse design's (the bound knows the
    # crash as that design does) or the firmware's own rule's; a pulse it never detects is refused here
    settings = occupant_settings(occ, s0_m=s0)
    tick = firmware_detection_tick(pulse, settings) if start == "firmware" else \
        per_pulse_detection_tick(pulse, settings)
    return BoundSpec(pulse=pulse, occupant=occupant, plant=plant, plant_changes=changes, nominal=nominal,
                     actuator=act, objective=objective, start=start, warm=warm, s0_m=s0,
                     deflection_max_m=d_max, knot_s=float(knot_s), max_evals=max_evals,
                     t_start_s=float(pulse.t_s[0]) + tick * TICK_S, search=search)


def bound(spec: BoundSpec, bar=None) -> BoundResult:
    """Search the force history of ``spec`` (minutes: ``max_evals`` crash runs per warm start).

    ``bar`` is an optional tqdm bar: its description names the stage, its postfix counts the crash
    runs.

    Raises
    ------
    InputError
        A varied plant (``plant_params``) the fixed-step integrator cannot carry in a warm start.
    """
    try:
        return _bound(spec, bar)
    except FloatingPointError as exc:
        if spec.plant_changes is None:
            raise
        raise InputError(f"the bound on the plant with {spec.plant_changes} failed: {exc} (the fixed-step "
                         f"integrator cannot carry this plant)") from None


def _bound(spec: BoundSpec, bar) -> BoundResult:
    import numpy as np

    from activebelt.reporting import run_summary
    from sim.analysis.device_replay import replay_on_device
    from sim.analysis.force_bound import force_bound
    from sim.common.constants import G0
    from sim.crash.baselines import best_adaptive, best_passive_belt, low_limiter, production
    from sim.design.design_file import make_design
    from sim.design.profile import profile_from_pulse
    from sim.design.settings import occupant_settings
    from sim.injury.metrics import trace_injury_summary
    from sim.loop.closed_loop import run_closed_loop

    def stage(text: str) -> None:
        if bar is not None:
            bar.set_description(text)

    pulse, plant, s0 = spec.pulse, spec.plant, spec.s0_m
    firmware = spec.start == "firmware"
    settings = occupant_settings(spec.nominal.occupant, per_pulse=not firmware, s0_m=s0)
    t_det = spec.t_start_s
    try:  # the design's a_opt (reference from the detection tick), as the closed-loop criteria use
        a_opt_g = profile_from_pulse(pulse, s0_m=s0, t0_s=t_det).a_opt_mps2 / G0
    except InputError:  # no feasible reference in this space: no controller start either
        a_opt_g = None
    stage("bound: warm starts (the passive belts)")
    ll, tr_p, sp = best_passive_belt(pulse, plant, s0_m=s0)
    starts = [("passive", tr_p)]
    if spec.objective == "cti":  # the belts that CTI favours: low, long load-limiter forces
        belts = (production(pulse, plant), best_adaptive(pulse, plant, s0_m=s0))
        if firmware:
            belts += (low_limiter(pulse, plant),)
        starts += [(belt.name, belt.trace) for belt in belts]
    design_hash = None
    if spec.warm == "passive+controlled" and (firmware or a_opt_g is not None):
        stage("bound: warm start (the controller's design and run)")
        # the firmware's start: the one design the car carries; else the per-pulse design. Both are
        # made for the occupant's nominal model, as simulate makes them, and run on the plant given
        design = make_design(None if firmware else pulse, plant=spec.nominal, settings=settings,
                             actuator=spec.actuator)
        tr_c = run_closed_loop(pulse, design, plant=plant)
        design_hash = tr_c.meta.get("design_hash") if firmware else None
        starts.append(("one design" if firmware else "controlled", tr_c))
    # Powell's maxfev bounds each warm start's search only roughly: a count, not a total
    stage(f"bound: search from {len(starts)} warm starts, max_evals {spec.max_evals} each")
    act = spec.actuator
    b = force_bound(pulse, plant=plant, s0_m=s0, knot_s=spec.knot_s, max_evals=spec.max_evals,
                    deflection_max_m=spec.deflection_max_m, t_start_s=t_det, objective=spec.objective,
                    f_min_n=act.f_min_n, f_max_n=act.f_max_n, f_rate_max_n_per_s=act.f_rate_max_n_per_s,
                    warm_starts=[(tr.time_s, tr.f_belt_n) for _, tr in starts],
                    device=act if spec.search == "device" else None,
                    progress=None if bar is None else
                    (lambda n: bar.set_postfix_str(f"{n} crash runs", refresh=False)))
    # the force found, commanded through the device itself (lag, power, direction, pretensioner): a
    # run the device can give: where it keeps the limits, the device's best lies between the two
    stage("bound: the force found, replayed through the device")
    # a device search's own run is that replay already
    dev = b.trace if spec.search == "device" else replay_on_device(pulse, plant, act, b.time_s, b.f_belt_n,
                                                                   t_det)
    summary = run_summary(b.trace, pulse, plant.occupant)
    if np.all(np.isfinite(dev.a_chest_mps2)):
        dev_s = trace_injury_summary(dev, intercepts=plant.occupant.intercepts)
        summary.update({f"device_{k}": dev_s[k] for k in DEVICE_KEYS})
    else:  # the integrator could not carry the device's run: no figures, and why
        summary.update({f"device_{k}": None for k in DEVICE_KEYS})
        summary["device_failed"] = "the device's run could not be integrated to the pulse's end"
    summary.update({"objective_g": b.objective_g, "warm_objective_g": b.warm_objective_g,
                    "n_eval": b.n_eval, "knot_s": spec.knot_s, "max_evals": spec.max_evals,
                    "s0_m": s0, "t_start_s": t_det, "start": spec.start,
                    "deflection_max_m": spec.deflection_max_m, "warm_start": starts[b.start][0],
                    "warm_starts": [name for name, _ in starts], "objective": spec.objective,
                    "search": spec.search,
                    "actuator": act.label, "force_range_n": [act.f_min_n, act.f_max_n],
                    "best_passive_load_limit_n": ll, "best_passive_a3ms_g": sp["chest_a3ms_g"],
                    "a_opt_g": a_opt_g, "occupant_design_hash": design_hash,
                    "plant_changes": spec.plant_changes})
    return BoundResult(spec=spec, trace=b.trace, time_s=np.asarray(b.time_s), f_belt_n=np.asarray(b.f_belt_n),
                       summary=summary)


def _force_columns(result: BoundResult):
    """force.csv's columns: the force held at the retractor over time (what ``--restraint open-loop:``
    takes): the knots of an ideal search; for a device search (whose knots are its command,
    command.csv) the device's force at the end of each tick, from that tick's start (trace row k + 1
    at t_k), so an open-loop run holds it over the tick it held it in: close to the device's run, not
    bit for bit (its force varies within a tick)."""
    if result.spec.search == "device":
        return result.trace.time_s[:-1], result.trace.f_belt_n[1:]
    return result.time_s, result.f_belt_n


def write_bound_folder(folder, result: BoundResult) -> dict:
    """Write force.csv (``time_s,f_belt_n``: the force held, which ``--restraint open-loop:`` takes),
    for a device search command.csv (``time_s,f_cmd_n``: the device's command), trace.csv, plot.png and,
    last, summary.json; returns the summary as summary.json holds it."""
    import numpy as np

    from activebelt.reporting import write_run
    from sim.common.run_folder import RunFolder

    folder = folder if isinstance(folder, RunFolder) else RunFolder(folder)
    summary = dict(result.summary)
    force = np.column_stack(_force_columns(result))
    with folder:
        folder.write_with("force.csv", lambda p: np.savetxt(p, force, delimiter=",", header="time_s,f_belt_n",
                                                            comments="", fmt="%.9g"))
        if result.spec.search == "device":
            cmd = np.column_stack([result.time_s, result.f_belt_n])
            folder.write_with("command.csv", lambda p: np.savetxt(p, cmd, delimiter=",",
                                                                  header="time_s,f_cmd_n", comments="",
                                                                  fmt="%.9g"))
        write_run(folder, result.trace, summary, plant=result.spec.plant,
                  title=f"force bound, {result.spec.pulse.name}")
    return summary
