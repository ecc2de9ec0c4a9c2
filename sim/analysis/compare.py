"""One crash, every restraint worth comparing: the belts cars carry, the controlled belt with real
actuators, and the optimal-control bound (the pure part of ``activebelt compare``).

Rows, in order:

* ``production``, ``low-limiter``, ``adaptive-limiter`` and ``best-adaptive`` passive belts
  (``sim.crash.baselines``), actuator ``passive``;
* ``controlled`` with each actuator kind asked for (default: every non-ideal kind, ``semi-active``
  and ``electric``), each with its own design made for that kind and this pulse
  (``sim.design.design_file.make_design``, then the thorax reference and deflection gain of
  ``sim.design.thorax_search.choose_thorax``), or the design given for that kind;
* optionally ``bound`` and ``bound-firmware`` per kind: ``sim.analysis.force_bound`` with the kind's
  force range, objective CTI and the design's chest-deflection limit, the force free from the
  per-pulse design's detection tick (``bound``) or from the firmware's own (``bound-firmware``,
  warm-started also from the one design's run: the yardstick of the design the car carries). Slow:
  thousands of crash runs each.

Each row holds its trace; the command turns the rows into ``compare.json``, ``compare.md`` and
``compare.png`` (:func:`rows_table`, :func:`table_markdown`, :func:`plot_compare`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rt.errors import InputError
from sim.common.constants import G0
from sim.crash.baselines import adaptive_limiter, best_adaptive, low_limiter, production
from sim.crash.pulses import Pulse
from sim.crash.trace import Trace
from sim.injury.metrics import trace_injury_summary
from sim.model.plant import DesignModel

#: the kinds a car could carry: the ones ``compare`` runs by default (``ideal`` only when asked)
NON_IDEAL_KINDS = ("semi-active", "electric")
#: issue 10's goals for a controlled run: CTI and a3ms this fraction below production's
GOAL_REDUCTION = 0.15
#: forward space of the goals (m)
GOAL_S0_M = 0.2
#: columns of compare.md: (summary key, header, format)
TABLE_COLUMNS = (("cti", "CTI", "{:.3f}"), ("chest_a3ms_g", "a3ms [g]", "{:.1f}"),
                 ("chest_deflection_max_mm", "deflection [mm]", "{:.1f}"),
                 ("chest_excursion_max_m", "excursion [m]", "{:.3f}"), ("vc_max_mps", "VC [m/s]", "{:.2f}"),
                 ("belt_force_max_n", "belt force [N]", "{:.0f}"))


@dataclass
class Row:
    """One run of the comparison.

    Attributes
    ----------
    restraint : str
        ``production``, ``low-limiter``, ``adaptive-limiter``, ``best-adaptive``, ``controlled``, ``bound`` or
        ``bound-firmware``.
    actuator : str
        ``passive`` for the passive belts, else the actuator label (``electric``, ``semi-active``, ...).
    trace : Trace
    setting : dict
        What the row ran with (limiter level, design hash, thorax choice, bound figures).
    summary : dict
        The run's figures (filled by :func:`summarize`).
    """

    restraint: str
    actuator: str
    trace: Trace
    setting: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        return self.restraint if self.actuator == "passive" else f"{self.restraint} ({self.actuator})"


def design_for_kind(pulse: Pulse, actuator, *, plant: DesignModel | None = None, tune: bool = True) -> dict:
    """The design made for ``actuator`` (an ``ActuatorSpec``) and ``pulse``: observer, K and Kp for the
    kind (``make_design``) and, with ``tune``, the thorax reference and deflection gain chosen on the
    design model (``choose_thorax``)."""
    from sim.design.design_file import make_design
    from sim.design.settings import occupant_settings

    plant = plant if plant is not None else DesignModel()
    st = occupant_settings(plant.occupant, per_pulse=pulse is not None, actuator=actuator,
                           objective="cti" if tune else "a3ms")
    return make_design(pulse, plant=plant, settings=st)


def design_kind(design: dict) -> str:
    """The actuator label a design records (``actuator.kind`` and its envelope)."""
    from sim.design.json_file import design_actuator

    try:
        return design_actuator(design).label
    except (KeyError, TypeError):
        raise InputError("design has no actuator kind (regenerate it with 'activebelt design')") from None


def compare(pulse: Pulse, *, plant: DesignModel | None = None, actuators=None, designs=(),
            bound: bool = False, bound_evals: int = 3000, seed: int = 1, tune: bool = True) -> list[Row]:
    """The rows of the module docstring for ``pulse``.

    Parameters
    ----------
    pulse : Pulse
    plant : DesignModel, optional
        The design model (nominal by default): every row runs on it.
    actuators : sequence of ActuatorSpec, optional
        The controlled rows' actuators; default: the non-ideal kinds with their TOML envelopes.
    designs : sequence of dict
        Given designs (checked ``design.json`` content): each replaces the design of the row whose
        actuator label it records, or adds a row if no such row is asked for.
    bound : bool
        Add a ``bound`` row per controlled actuator (slow).
    bound_evals : int
        Crash runs per bound search.
    seed : int
        Accelerometer-noise seed of the controlled runs.
    tune : bool
        Choose the thorax reference for the designs made here (``choose_thorax``); False: as designed.
    """
    from sim.devices.actuator_kinds import default_spec
    from sim.loop.closed_loop import run_closed_loop

    plant = plant if plant is not None else DesignModel()
    specs = list(actuators) if actuators else [default_spec(k) for k in NON_IDEAL_KINDS]
    given = {}
    for d in designs:
        label = design_kind(d)
        if label in given:
            raise InputError(f"two designs given for the actuator {label}")
        given[label] = d
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise InputError(f"an actuator is asked for twice: {', '.join(labels)}")
    rows = []
    for b in (production(pulse, plant), low_limiter(pulse, plant), adaptive_limiter(pulse, plant),
              best_adaptive(pulse, plant)):
        rows.append(Row(b.name, "passive", b.trace, {"spec": b.restraint.spec,
                                                    "load_limit_n": b.restraint.load_limit_n,
                                                    "pretensioner_m": b.restraint.pretensioner_m}))
    controlled = [(s.label, given.get(s.label)) for s in specs]
    controlled += [(label, d) for label, d in given.items() if label not in labels]
    spec_of = {s.label: s for s in specs}
    used = []
    for label, d in controlled:
        if d is None:
            d = design_for_kind(pulse, spec_of[label], plant=plant, tune=tune)
        tr = run_closed_loop(pulse, d, plant=plant, seed=seed)
        th = d.get("meta", {}).get("thorax_design", {})
        rows.append(Row("controlled", label, tr, {"design_hash": d["hash"], "design": d,
                                                  "thorax_design": th, "given": label in given}))
        used.append(d)
    if bound:
        from sim.design.json_file import design_actuator

        runs = list(rows)
        for d in used:
            for start in BOUND_STARTS:
                rows.append(bound_row(pulse, d, design_actuator(d), plant=plant,
                                      max_evals=bound_evals, warm=runs, start=start))
    return rows


#: where a bound's force may start changing: the per-pulse design's detection, or the firmware's own
BOUND_STARTS = ("per-pulse", "firmware")


def bound_row(pulse: Pulse, design: dict, actuator, *, plant: DesignModel, max_evals: int,
              warm: list[Row], start: str = "per-pulse") -> Row:
    """The CTI bound with ``actuator``'s force range and ``design``'s deflection limit, warm-started
    from the rows run so far (their force histories); ``start`` "firmware": the force free from the
    firmware's own detection tick, warm-started also from the one design's run for ``actuator``."""
    from rt.enums import TICK_S
    from sim.analysis.force_bound import force_bound
    from sim.design.design_file import make_design
    from sim.design.detection import firmware_detection_tick
    from sim.design.settings import occupant_settings
    from sim.loop.closed_loop import run_closed_loop

    if start not in BOUND_STARTS:
        raise InputError(f"bound start {start!r}: expected one of {', '.join(BOUND_STARTS)}")
    from rt.config import is_design_set
    from sim.design.json_file import base_member

    member = design
    if is_design_set(design):  # the member for the plant's occupant
        member = design["classes"].get(str(plant.occupant.class_id), base_member(design))
    d_lim = float(member.get("thorax", {}).get("deflection_limit_m", plant.occupant.deflection_design_m))
    warm = list(warm)
    t_start = None
    if start == "firmware":
        tick = firmware_detection_tick(pulse, occupant_settings(plant.occupant))
        t_start = float(pulse.t_s[0]) + tick * TICK_S
        one = make_design(None, plant=plant, actuator=actuator)
        warm.append(Row("one design", actuator.label, run_closed_loop(pulse, one, plant=plant)))
    starts = [(r.trace.time_s, r.trace.f_belt_n) for r in warm]
    b = force_bound(pulse, plant=plant, s0_m=plant.occupant.space_m, objective="cti", deflection_max_m=d_lim,
                    max_evals=max_evals,
                    f_min_n=actuator.f_min_n, f_max_n=actuator.f_max_n, t_start_s=t_start,
                    f_rate_max_n_per_s=actuator.f_rate_max_n_per_s, warm_starts=starts)
    return Row("bound" if start == "per-pulse" else "bound-firmware", actuator.label, b.trace,
               {"objective": b.objective_g, "warm_objective": b.warm_objective_g, "n_eval": b.n_eval,
                "warm_start": warm[b.start].label, "deflection_max_m": d_lim, "start": start,
                "force_range_n": [actuator.f_min_n, actuator.f_max_n]})


def summarize(rows: list[Row], summary_fn=None, intercepts: tuple[float, float] | None = None) -> list[Row]:
    """Fill each row's ``summary`` with ``summary_fn(trace)`` (default
    ``sim.injury.metrics.injury_summary`` with the occupant's CTI ``intercepts``, default the 50th's)."""
    for r in rows:
        if summary_fn is not None:
            r.summary = dict(summary_fn(r.trace))
        else:
            r.summary = trace_injury_summary(r.trace, intercepts=intercepts)
    return rows


def rows_table(rows: list[Row]) -> list[dict]:
    """``compare.json``: one dict per row, ``restraint``, ``actuator``, the row's setting (without the
    design itself) and every summary key."""
    out = []
    for r in rows:
        setting = {k: v for k, v in r.setting.items() if k != "design"}
        out.append({**r.summary, "restraint": r.restraint, "actuator": r.actuator, "setting": setting})
    return out


def table_markdown(rows: list[Row], pulse: Pulse, occupant=None) -> str:
    """``compare.md``: the rows' figures as a table, with the change of CTI and a3ms against production."""
    prod = next((r.summary for r in rows if r.restraint == "production"), None)
    head = ["restraint", "actuator"] + [h for _, h, _ in TABLE_COLUMNS] + ["CTI vs production",
                                                                         "a3ms vs production"]
    occ = occupant if occupant is not None else DesignModel().occupant
    lines = [f"# compare: {pulse.name}, {occ.label}", "", f"{pulse.description}", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        s = r.summary
        cells = [r.restraint, r.actuator] + [fmt.format(s[k]) for k, _, fmt in TABLE_COLUMNS]
        for key in ("cti", "chest_a3ms_g"):
            cells.append(f"{100.0 * (s[key] / prod[key] - 1.0):+.1f} %" if prod and prod[key] else "")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"CTI = a3ms / {occ.cti_a_int_g:g} g + deflection / {occ.cti_d_int_m * 1e3:g} mm (the "
              f"{occ.label}'s intercepts: {occ.sources['cti_a_int_g']}); chest channels CFC 180; a3ms "
              "cumulative (FMVSS 208 S6.3)."]
    return "\n".join(lines) + "\n"


def goal_margins(ctrl: dict, prod: dict, adaptive: dict, low: dict | None = None, *,
                 s0_m: float = GOAL_S0_M, adaptive_limiter: dict | None = None) -> dict:
    """Each goal's margin for a controlled run's summary against the baselines' (>= 0: met), in the
    goal's own unit: CTI (dimensionless), a3ms (g), deflection (mm), excursion (m).

    ``cti_vs_production``: CTI >= 15 % below production; ``a3ms_vs_production``: a3ms >= 15 % below;
    ``deflection_vs_production``: deflection <= production's; ``excursion``: <= ``s0_m`` (the
    occupant's space, 0.2 m for the 50th male); ``cti_vs_best_adaptive``: CTI <= best-adaptive's;
    with ``low`` (the low limiter's summary) ``cti_vs_low_limiter``: CTI <= the low limiter's
    wherever that belt keeps the excursion within ``s0_m`` (elsewhere the goal does not apply: its
    margin is +inf); with ``adaptive_limiter`` (the non-clairvoyant adaptive limiter's summary)
    ``cti_vs_adaptive_limiter``: CTI <= its.
    """
    keep = 1.0 - GOAL_REDUCTION
    out = {} if low is None else {
        "cti_vs_low_limiter": (low["cti"] - ctrl["cti"] if low["chest_excursion_max_m"] <= s0_m
                               else float("inf"))}
    return {
        "cti_vs_production": keep * prod["cti"] - ctrl["cti"],
        "a3ms_vs_production": keep * prod["chest_a3ms_g"] - ctrl["chest_a3ms_g"],
        "deflection_vs_production": prod["chest_deflection_max_mm"] - ctrl["chest_deflection_max_mm"],
        "excursion": s0_m - ctrl["chest_excursion_max_m"],
        "cti_vs_best_adaptive": adaptive["cti"] - ctrl["cti"],
        **out,
        **({} if adaptive_limiter is None
           else {"cti_vs_adaptive_limiter": adaptive_limiter["cti"] - ctrl["cti"]}),
    }


def plot_compare(rows: list[Row], path: str | Path, title: str = "") -> None:
    """``compare.png``: chest acceleration, chest deflection, belt force and chest excursion over
    time, one colour per row (chest channels CFC 180, as the summaries)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.injury.metrics import cfc_filter

    fig, ax = plt.subplots(4, 1, figsize=(8, 11), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, r in enumerate(rows):
        t = r.trace
        c = colours[i % len(colours)]
        dt = float(t.time_s[1] - t.time_s[0])
        ms = t.time_s * 1e3
        ax[0].plot(ms, cfc_filter(t.a_chest_mps2, dt, 180.0) / G0, color=c, label=r.label)
        ax[1].plot(ms, cfc_filter(t.chest_deflection_m, dt, 180.0) * 1e3, color=c)
        ax[2].plot(ms, np.asarray(t.f_belt_n) / 1e3, color=c)
        ax[3].plot(ms, t.chest_excursion_m, color=c)
    names = ("chest accel [g]", "chest deflection [mm]", "belt force [kN]", "chest excursion [m]")
    for a, lab in zip(ax, names, strict=True):
        a.set_ylabel(lab)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[-1].set_xlabel("time [ms]")
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
