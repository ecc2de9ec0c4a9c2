"""Generate the C99 coefficient tables and the reference C step of the observer and controller.

Files (``render_all`` returns name -> text; every text is a function of the design and the DBC
only, no date, so regenerating gives identical bytes):

``ab_design.h``
    Sizes and limits as ``#define``s, the table declarations, the state structs and the prototypes.
``ab_design.c``
    The tables: double (``ab_A``, ``ab_B``, ...: the discrete model as in design.json) and float32
    in delta-operator form (``ab_Ad_f = (A - I) / Ts``, ``ab_Bd_f = B / Ts``). At Ts = 100 us ``A``
    is close to ``I``: in float32 its entries would keep only the first digits of ``Ts * Ac``, while
    ``(A - I) / Ts`` keeps them to float32 precision and ``x + Ts * (...)`` adds the small increment
    to the state with a single rounding. A table design (``reference.kind = "table"``) has its
    reference ``a_ref[n]`` tabulated per tick; an on-line design its ``excursion_rows`` (the chest
    excursion and its rate as rows on the observer state).
``ab_step.c``
    The reference step in double (``ab_step``) and float32 (``ab_step_f``): the observer (double:
    one product of the fused matrix of the case, as ``rt.observer``, so the double step is the Python
    core's exact twin; float32: predict in delta form, correct on fresh encoder ticks, estimate z),
    then the reference (``rt.reference``: the on-line
    plan, ``ab_reference_reset`` at the trigger with the detector's velocity change,
    ``ab_reference_precrash`` with the PreCrash estimate the core accepted, ``ab_reference_step``
    re-planning every ``AB_REF_REPLAN_TICKS`` from ``s->x``; or the table), then the controller
    ``F_u = F_ff + K I_c + Kp e`` (integral, plus the proportional term when ``Kp > 0``) with
    saturation, rate limit, conditional-integration anti-windup and the release once the reference
    is ``done``, with exactly the time indexing of ``rt.observer``, ``rt.reference`` and
    ``rt.controller`` (read their docstrings; the C does the same operations in the same order, and
    the C is built with ``-ffp-contract=off``, so the double step gives the Python core's bits).
``ab_e2e.h``, ``ab_e2e.c``
    Table-driven CRC8 SAE-J1850 and the frame protection of docs/ARCHITECTURE.md (data IDs from
    the DBC).
``activebelt_can.h``, ``activebelt_can.c``
    cantools' pack/unpack C for node CTRL (packers for the frames CTRL sends, unpackers for the
    rest), with ``use_round`` so it rounds like cantools' Python ``encode``. Its banner date is
    replaced by the DBC's sha256. Its encoders do NOT saturate: ``f_cmd_n`` is cast straight to
    ``uint16_t``, so the caller keeps values inside the DBC range (the reference step's force is).
``ab_core.c``
    The whole firmware step of ``rt.core.Core`` (double; ``sim.codegen.c_core``): tick checks,
    decode and E2E, value checks, state machine, device model, the step above, command guard, tx.

Bad designs raise ``InputError`` (one line). The forward error analysis of the float32 step, that
the tests check the C against, is :mod:`sim.codegen.float32_error`.
"""

from __future__ import annotations

import re
from pathlib import Path
from string import Template

import numpy as np

from rt.controller import RELEASE_S
from rt.enums import REF_CRASH_SENSOR, REF_NONE, REF_PRECRASH
from rt.errors import InputError
from rt.reference import TableReference, plan_ramp_gain
from sim.codegen.c_literals import c_double as _d

GENERATOR = "sim/codegen/c_tables.py"
#: 2: the on-line reference, the controller takes a_ref and done; 3: the double observer step is
#: rt.observer's fused product; 4: the force plan; 5: the step's plan resolved per design (no
#: AB_REF_FORCE_PLAN), a set's members may differ in kind; 6: the plan's mean deceleration ahead
#: (a_mean_mps2) with the longest rest of a pulse; 7: a set's members may differ in their number of
#: states (AB_NX_MAX, AB_M<i>_NX); 8: the force plan's mass rule (ab_reference_occupant_mass)
GENERATOR_VERSION = "8"
TEMPLATES = Path(__file__).resolve().parent / "templates"
CAN_DB_NAME = "activebelt_can"
CTRL_NODE = "CTRL"


# ------------------------------------------------------------------------------------ literals


def _f(x: float) -> str:
    """C float literal of float32(x): numpy's shortest text for the float32, with an f suffix."""
    v = np.float32(x)
    if not np.isfinite(v):
        raise InputError(f"coefficient {x!r} overflows float32")
    s = str(v)
    if "." not in s and "e" not in s:
        s += ".0"
    assert np.float32(s) == v
    return f"({s}f)" if s.startswith("-") else f"{s}f"


def _array(ctype: str, name: str, a: np.ndarray, lit, dims: str) -> str:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        return f"const {ctype} {name}{dims} = {{{', '.join(lit(v) for v in a)}}};\n"
    rows = ",\n".join("    {" + ", ".join(lit(v) for v in row) + "}" for row in a)
    return f"const {ctype} {name}{dims} = {{\n{rows}\n}};\n"


def _banner(what: str, origin: str) -> str:
    return (f"/* Generated by {GENERATOR} (generator version {GENERATOR_VERSION}): {what}.\n"
            f" * {origin}\n"
            " * Do not edit: regenerate with `activebelt codegen --design FILE --out DIR`. */\n")


# ------------------------------------------------------------------------------------- tables


def is_online(design) -> bool:
    """True for an on-line reference (``reference.kind`` "online" or "force-plan"), False for a table."""
    return design.reference.kind != "table"


def is_force_plan(design) -> bool:
    """True for the on-line plan that sets the force (``reference.kind = "force-plan"``)."""
    return design.reference.kind == "force-plan"


def n_ref(design) -> int:
    """``AB_N_REF``: the reference is ``done`` from this many ticks after detection on (the table's
    length; the on-line plan's ``te_max_s``, as ``rt.reference.OnlineReference``'s ``_n_max``)."""
    if is_online(design):
        return int(round(design.reference.te_max_s / design.ts_s))
    return len(a_ref_table(design))


def online_constants(design) -> list[tuple[str, float, str]]:
    """(template name, value, unit/meaning) of the on-line reference's scalars, each the same double
    as ``rt.reference.OnlineReference`` computes it."""
    r, ts = design.reference, design.ts_s
    return [
        ("S_PLAN", r.s_plan_m, "space the plan may use, m"),
        ("V_DESIGN", r.v_design_mps, "total velocity change assumed without PreCrash, m/s"),
        ("E1", 1.0 + r.restitution, "1 + restitution assumed on a PreCrash closing speed"),
        ("A_FLOOR", r.a_floor_mps2, "least vehicle deceleration assumed ahead, m/s^2"),
        ("KAPPA", r.shape_factor, "mean over peak deceleration of the pulse ahead"),
        ("DA", r.jerk_max_mps3 * ts, "jerk limit: reference step per tick, m/s^2"),
        ("A_MAX", r.a_max_mps2, "largest deceleration the plan asks for, m/s^2"),
        ("A_END", r.end_accel_mps2, "the pulse is over below this deceleration, m/s^2"),
        ("W_END", 10.0 * r.end_accel_mps2 * r.end_ticks * ts,
         "speed still to lose below which a PreCrash estimate no longer holds the plan open, m/s"),
        ("K_SIGMA", r.precrash_k_sigma, "closing speed taken as v + k sigma"),
        ("A_HOLD_BAR", r.hold_a_bar_mps2, "the hand-over's least mean deceleration assumed ahead, m/s^2"),
        ("INV_T_REST", 0.0 if r.t_rest_max_s is None else 1.0 / r.t_rest_max_s,
         "1 / the longest rest of a pulse, 1/s (0: no such floor)"),
    ] + ([
        ("A_BAR_MIN", r.a_bar_min_mps2, "force plan: least mean deceleration assumed ahead, m/s^2"),
        ("TS_STEP", ts * r.plan_step_ticks, "force plan: sample period of the prediction, s"),
        ("PLAN_MASS_KG", r.plan_mass_kg, "force plan: the mass its model is made for, kg (0: no mass rule)"),
        ("PLAN_MASS_P", r.plan_mass_exponent, "force plan: the mass rule's exponent on the space"),
        ("PLAN_MASS_R_MAX", r.plan_mass_ratio_max, "force plan: the mass rule's largest ratio"),
        ("RISE", r.rest_jerk_mps3 * (ts * r.plan_step_ticks),
         "force plan: the rising rest's rise per sample, m/s^2 (0: none)"),
    ] if is_force_plan(design) else [])


def a_ref_table(design) -> np.ndarray:
    """a_ref per tick, exactly as ``rt.reference.TableReference`` tabulates it."""
    r = design.reference
    n = int(-(-r.te_s // design.ts_s)) + 1  # TableReference's count (floor division is exact)
    return np.array([r.a_ref_mps2(i * design.ts_s) for i in range(n)])


def delta_form(design) -> tuple[np.ndarray, np.ndarray]:
    """(A - I) / Ts and B / Ts in double (the float32 tables are these rounded once)."""
    m, ts = design.model, design.ts_s
    return (m.A - np.eye(design.nx)) / ts, m.B / ts


def _scalars(d) -> list[tuple[str, str, str]]:
    """(name, double literal, float literal) of the controller constants used by the step."""
    c = d.controller
    f_ff = c.f_pretension_n if c.feedforward == "pretension" else 0.0
    vals = (("TS", d.ts_s), ("K", c.k_n_per_mps), ("KP", c.kp_n_per_mps2), ("F_MIN", c.f_min_n),
            ("F_MAX", c.f_max_n),
            ("DF", c.f_rate_max_n_per_s * d.ts_s),  # same double as rt.controller's _df
            ("DF_REL", min(c.f_rate_max_n_per_s * d.ts_s, (c.f_max_n - c.f_min_n) * d.ts_s / RELEASE_S)),
            ("F_FF", f_ff),
            ("KD", d.thorax.k_deflection_n_per_m), ("D_LIM", d.thorax.deflection_limit_m))
    return [(n, _d(v), _f(v)) for n, v in vals]


def render_header(d, *, set_hash: str | None = None, nx_max: int | None = None) -> str:
    """``ab_design.h`` of a design; of a design set's, its fallback member's with the set's hash
    (``set_hash``) and the most states of any member (``nx_max``, the size of the double state's
    ``x``): the shared limits are every member's, the rest the fallback's (the float32 step and
    tables are the fallback's; ``render_step_set``)."""
    c, s, sen = d.controller, d.safety, d.sensors
    f_ff = c.f_pretension_n if c.feedforward == "pretension" else 0.0
    defs = [
        ("AB_NX", str(d.nx), "states"),
        ("AB_NX_MAX", str(nx_max or d.nx), "states of the member with the most (the double state's size)"),
        ("AB_NU", str(d.nu), "inputs [f_belt_n, a_veh_mps2]"),
        ("AB_NY", str(d.ny), "measurements [x_belt_m]"),
        ("AB_NZ", str(d.nz), "estimates [a_chest_mps2, chest_deflection_m]"),
        ("AB_TS_S", _d(d.ts_s), "tick, s"), ("AB_TS_F", _f(d.ts_s), "tick, s (float32)"),
        ("AB_TICK_US", "100", "tick, us"),
        ("AB_ENCODER_PERIOD_TICKS", str(sen.encoder_period_ticks), "fresh encoder sample every ... ticks"),
        ("AB_ACCEL_PERIOD_TICKS", str(sen.accel_period_ticks), "a_veh sample every ... ticks"),
        ("AB_ACTUATOR_DELAY_TICKS", str(d.actuator.delay_ticks), "pure actuator delay"),
        ("AB_CMD_DELAY_TICKS", str(1 + d.actuator.delay_ticks),
         "a command queued at tick k acts from tick k + this (rt.core)"),
        ("AB_K_N_PER_MPS", _d(c.k_n_per_mps), "integral gain, N/(m/s)"),
        ("AB_KP_N_PER_MPS2", _d(c.kp_n_per_mps2), "proportional gain, N/(m/s^2) (0: pure integral)"),
        ("AB_F_MIN_N", _d(c.f_min_n), "force limits, N"), ("AB_F_MAX_N", _d(c.f_max_n), ""),
        ("AB_F_RATE_MAX_N_PER_S", _d(c.f_rate_max_n_per_s), "force rate limit, N/s"),
        ("AB_DF_N", _d(c.f_rate_max_n_per_s * d.ts_s), "force step limit per tick, N"),
        ("AB_F_FF_N", _d(f_ff), f"feedforward ({c.feedforward}), N"),
        ("AB_F_PRETENSION_N", _d(c.f_pretension_n), "STANDBY command, N"),
        ("AB_F_FALLBACK_N", _d(c.f_fallback_n), "SAFE command, N"),
        ("AB_X_BELT_MIN_M", _d(s.x_belt_range_m[0]), "plausible pay-out, m"),
        ("AB_X_BELT_MAX_M", _d(s.x_belt_range_m[1]), ""),
        ("AB_A_VEH_MIN_MPS2", _d(s.a_veh_range_mps2[0]), "plausible a_veh, m/s^2"),
        ("AB_A_VEH_MAX_MPS2", _d(s.a_veh_range_mps2[1]), ""),
    ]
    online = is_online(d)
    defs += [("AB_REF_ONLINE", "1" if online else "0", "1: on-line reference (rt.reference), 0: table"),
             ("AB_N_REF", str(n_ref(d)), "the reference is done from this tick after detection on"
              + ("" if online else " (entries of the per-tick table)")),
             ("AB_REF_SOURCE_NONE", str(REF_NONE), "CtrlStatus_RefSource values (DBC)"),
             ("AB_REF_SOURCE_CRASH_SENSOR", str(REF_CRASH_SENSOR), ""),
             ("AB_REF_SOURCE_PRECRASH", str(REF_PRECRASH), "")]
    if not online:  # the table's plateau: rt.reference's own value
        defs += [("AB_REF_TABLE_HOLD_MPS2", _d(TableReference(d).a_hold_mps2),
                  "the pretensioner's hand-over: the deceleration the table aims for (>= 0), m/s^2")]
    if online:
        r = d.reference
        defs += [(f"AB_REF_{name}", _d(v), why) for name, v, why in online_constants(d)]
        defs += [("AB_REF_REPLAN_TICKS", str(r.replan_ticks), "re-plan period, ticks"),
                 ("AB_REF_END_TICKS", str(r.end_ticks), "... held this long (ticks): the pulse is over"),
                 ("AB_REF_PRECRASH_MAX_AGE_TICKS", str(r.precrash_max_age_ticks),
                  "a PreCrash sample older than this at detection is not used (the caller's check)")]
    if is_force_plan(d):  # the step's own code says which plan it runs (_kind_branches)
        defs += [("AB_PLAN_N", str(len(d.reference.plan_force_gain)),
                  "force plan: samples of the prediction (its tables' size)")]
    lines = [_banner("coefficient tables and reference step of the firmware core",
                     f"Design sha256 {d.hash}."),
             "#ifndef AB_DESIGN_H", "#define AB_DESIGN_H", "",
             f'#define AB_DESIGN_HASH "{set_hash or d.hash}"',
             f'#define AB_GENERATOR_VERSION "{GENERATOR_VERSION}"']
    for name, val, why in defs:
        lines.append(f"#define {name} {val}" + (f" /* {why} */" if why else ""))
    lines.append(f"#define AB_NV {d.nx + 6} /* the fused observer's v = [x; du_prev; du; dy; 1] */")
    lines.append("")
    lines += ["/* double: the observer's fused matrices (rt.observer), rows [x_post; a_chest; deflection] */",
              "extern const double ab_g_pred[AB_NX + AB_NZ][AB_NV];",
              "extern const double ab_g_corr[AB_NX + AB_NZ][AB_NV];", ""]
    for t, sfx in (("double", ""), ("float", "_f")):
        a, b = ("A", "B") if not sfx else ("Ad", "Bd")
        lines += [
            f"extern const {t} ab_{a}{sfx}[AB_NX][AB_NX];",
            f"extern const {t} ab_{b}{sfx}[AB_NX][AB_NU];",
            f"extern const {t} ab_C{sfx}[AB_NY][AB_NX];", f"extern const {t} ab_D{sfx}[AB_NY][AB_NU];",
            f"extern const {t} ab_Cz{sfx}[AB_NZ][AB_NX];", f"extern const {t} ab_Dz{sfx}[AB_NZ][AB_NU];",
            f"extern const {t} ab_M{sfx}[AB_NX][AB_NY];",
            f"extern const {t} ab_u_eq{sfx}[AB_NU];", f"extern const {t} ab_y_eq{sfx}[AB_NY];",
            f"extern const {t} ab_z_eq{sfx}[AB_NZ];",
            f"extern const {t} ab_excursion_rows{sfx}[2][AB_NX];" if online
            else f"extern const {t} ab_a_ref{sfx}[AB_N_REF];", "",
        ]
        if is_force_plan(d):
            lines += [f"extern const {t} ab_plan_rows{sfx}[AB_PLAN_N][AB_NX];",
                      f"extern const {t} ab_plan_neg_g{sfx}[AB_PLAN_N];",
                      f"extern const {t} ab_plan_c{sfx}[AB_PLAN_N + 1];",
                      f"extern const {t} ab_plan_r{sfx}[AB_PLAN_N + 1];", ""]
    for t, sfx in (("double", ""), ("float", "_f")):
        x_size = "AB_NX" if sfx else "AB_NX_MAX"  # the float32 step is the fallback member's
        if online:
            lines += [
                "typedef struct { /* rt.reference.OnlineReference */",
                f"    {t} dv_mps;        /* vehicle velocity change since the crash began, m/s */",
                f"    {t} v_rel_mps;     /* chest excursion rate at the last re-plan, m/s */",
                f"    {t} x_rel_m;       /* chest excursion at the last re-plan, m */",
                f"    {t} a_bar_mps2;    /* mean deceleration ahead from the peak so far, m/s^2 */",
                f"    {t} a_mean_mps2;   /* mean deceleration assumed ahead at the last re-plan, m/s^2 */",
                f"    {t} a_peak_mps2;   /* peak vehicle deceleration so far, m/s^2 */",
                f"    {t} a_target_mps2; /* the plan's deceleration A (>= 0), m/s^2 */",
                f"    {t} a_hold_mps2;   /* A with a stiff rest of the pulse: the hand-over's, m/s^2 */",
                f"    {t} a_ref_mps2;    /* reference of the last step (<= 0), m/s^2 */",
                f"    {t} w_mps;         /* vehicle velocity still to lose, m/s */",
                f"    {t} f_plan_n;      /* the force plan's force of the last re-plan, N */",
                f"    {t} s_plan_m;      /* the space the plan uses: s_plan_m, or the mass rule's, m */",
                f"    {t} mass_ratio;    /* the force plan's mass ratio r (1: none) */",
                f"    {t} pc_v_mps;      /* PreCrash closing speed, m/s */",
                f"    {t} pc_sigma_mps;  /* its stated 1-sigma, m/s */",
                "    int pc_ok;             /* the PreCrash estimate may be used */",
                "    int pc_pending;        /* PreCrash says speed is still to be lost */",
                "    int pulse_over;",
                "    int seen_floor;        /* the deceleration has reached AB_REF_A_FLOOR */",
                "    int quiet;             /* ticks below AB_REF_A_END (saturates at AB_REF_END_TICKS) */",
                "    int done;              /* the reference has ended: the controller releases */",
                "    int source;            /* AB_REF_SOURCE_* */",
                f"}} ab_reference{sfx}_t;", "",
            ]
        else:
            lines += [
                "typedef struct { /* rt.reference.TableReference */",
                f"    {t} a_ref_mps2;    /* reference of the last step (<= 0), m/s^2 */",
                "    int done;              /* past the table: the controller releases */",
                "    int source;            /* AB_REF_SOURCE_NONE */",
                f"}} ab_reference{sfx}_t;", "",
            ]
        lines += [
            "typedef struct {",
            f"    {t} x[{x_size}]; /* x_post(k-1), deviation from the equilibrium (a member's first nx) */",
            f"    {t} du_prev[AB_NU];  /* u_(k-1) - u_eq */",
            f"    {t} a_chest_mps2;    /* z(k): chest acceleration estimate */",
            f"    {t} deflection_m;    /* z(k): chest deflection estimate */",
            f"    {t} integral_mps;    /* controller integral of (a_chest - a_ref) */",
            f"    {t} f_cmd_n;         /* last command (rate-limit origin) */",
            f"    {t} a_ref_mps2;      /* reference used in the last controller step */",
            "    int limited;           /* last output cut by saturation or rate limit */",
            f"    ab_reference{sfx}_t ref; /* the reference's state */",
            *(["    int member;            /* the design-set member whose tables and constants the step"
               " uses (0: a single design) */"] if not sfx else []),
            f"}} ab_state{sfx}_t;", "",
            f"void ab_observer_reset{sfx}(ab_state{sfx}_t *s, {t} f_prev_n, {t} a_prev_mps2);",
            f"int ab_observer_step{sfx}(ab_state{sfx}_t *s, int fresh, {t} y_m, {t} f_n, {t} a_veh_mps2);",
            f"void ab_controller_reset{sfx}(ab_state{sfx}_t *s, {t} f_prev_n);",
            "/* f_hold_n: the pretensioner's hand-over floor (N; 0: none), as rt/controller.py */",
            f"{t} ab_controller_step{sfx}(ab_state{sfx}_t *s, long n, {t} a_ref_mps2, int done,"
            f" {t} f_hold_n);",
            "/* at the trigger, after ab_controller_reset: the detector's window velocity change (m/s) */",
            f"void ab_reference_reset{sfx}(ab_state{sfx}_t *s, {t} dv0_mps);",
            "/* at the trigger: the last valid PreCrash (m/s) and whether it is fresh enough to use */",
            f"void ab_reference_precrash{sfx}(ab_state{sfx}_t *s, {t} v_close_mps, {t} sigma_mps,"
            " int valid);",
            "/* at the trigger: the selecting OccupantClass frame's mass estimate (kg; NaN: none) */",
            f"void ab_reference_occupant_mass{sfx}(ab_state{sfx}_t *s, {t} mass_kg);",
            "/* a_ref (m/s^2) n ticks after detection; reads s->x (x_post of this tick) at re-plans */",
            f"{t} ab_reference_step{sfx}(ab_state{sfx}_t *s, long n, {t} a_veh_mps2);",
            f"{t} ab_step{sfx}(ab_state{sfx}_t *s, int fresh, {t} y_m, {t} f_n, {t} a_veh_mps2, long n);",
            "",
        ]
    lines += ["#endif /* AB_DESIGN_H */", ""]
    return "\n".join(lines)


def render_tables(d) -> str:
    m, o = d.model, d.observer
    ad, bd = delta_form(d)
    online = is_online(d)
    ref = np.asarray(d.reference.excursion_rows) if online else a_ref_table(d)
    ref_key = "excursion_rows" if online else "a_ref"
    out = [_banner("coefficient tables", f"Design sha256 {d.hash}."), '#include "ab_design.h"', "",
           "/* double: the discrete model of design.json (ZOH at AB_TS_S), in deviations from the"
           " equilibrium */"]
    dims = {"A": "[AB_NX][AB_NX]", "B": "[AB_NX][AB_NU]", "C": "[AB_NY][AB_NX]", "D": "[AB_NY][AB_NU]",
            "Cz": "[AB_NZ][AB_NX]", "Dz": "[AB_NZ][AB_NU]", "M": "[AB_NX][AB_NY]", "u_eq": "[AB_NU]",
            "y_eq": "[AB_NY]", "z_eq": "[AB_NZ]", "a_ref": "[AB_N_REF]", "excursion_rows": "[2][AB_NX]"}
    vals = {"A": m.A, "B": m.B, "C": m.C, "D": m.D, "Cz": m.Cz, "Dz": m.Dz, "M": o.M, "u_eq": m.u_eq,
            "y_eq": m.y_eq, "z_eq": m.z_eq, ref_key: ref}
    for k, v in vals.items():
        if k == "excursion_rows":
            out.append("/* the on-line reference's rows: chest excursion (m) and its rate (m/s) from x */")
        out.append(_array("double", f"ab_{k}", v, _d, dims[k]))
    g_pred, g_corr = fused_observer(d)
    out.append("/* double: the observer's fused matrices as rt.observer builds them (the step that the double"
               " ab_observer_step runs: one product per tick, the Python core's rounding) */")
    out.append(_array("double", "ab_g_pred", g_pred, _d, "[AB_NX + AB_NZ][AB_NV]"))
    out.append(_array("double", "ab_g_corr", g_corr, _d, "[AB_NX + AB_NZ][AB_NV]"))
    out.append("/* float32, delta form: x_prior = x + Ts (Ad x + Bd du), Ad = (A - I)/Ts, Bd = B/Ts */")
    vals_f = {**vals, "Ad": ad, "Bd": bd}
    dims_f = {**dims, "Ad": dims["A"], "Bd": dims["B"]}
    for k in ("Ad", "Bd", "C", "D", "Cz", "Dz", "M", "u_eq", "y_eq", "z_eq", ref_key):
        out.append(_array("float", f"ab_{k}_f", vals_f[k], _f, dims_f[k]))
    if is_force_plan(d):
        r = d.reference
        out.append("/* the force plan's prediction (rt.reference.ForcePlanReference): excursion rows,"
                   " minus the force gains, the vehicle gains */")
        plan = (("plan_rows", r.plan_rows, "[AB_PLAN_N][AB_NX]"),
                ("plan_neg_g", np.array([-g for g in r.plan_force_gain]), "[AB_PLAN_N]"),
                ("plan_c", r.plan_vehicle_gain, "[AB_PLAN_N + 1]"),
                ("plan_r", plan_ramp_gain(r.plan_vehicle_gain), "[AB_PLAN_N + 1]"))
        for t, sfx, lit in (("double", "", _d), ("float", "_f", _f)):
            for k, v, dim in plan:
                out.append(_array(t, f"ab_{k}{sfx}", np.asarray(v), lit, dim))
    return "\n".join(out)


_OBSERVER_STEP = {
    "double": """/* rt.observer.Observer.step: one product of the fused matrix of the case (ab_g_corr on a
   fresh encoder tick, ab_g_pred otherwise) with v = [x_post(k-1); du_(k-1); du_k; dy_k; 1], each row summed
   left to right from 0.0, as rt.linalg.RowDot: the Python core's rounding, bit for bit */
int ab_observer_step(ab_state_t *s, int fresh, double y_m, double f_n, double a_veh_mps2)
{
    double v[AB_NV];
    double w[AB_NX + AB_NZ];
    const double (*g)[AB_NV] = fresh ? ab_g_corr : ab_g_pred;
    double du_f = f_n - ab_u_eq[0];
    double du_a = a_veh_mps2 - ab_u_eq[1];
    int i, j;
    for (j = 0; j < AB_NX; ++j) {
        v[j] = s->x[j];
    }
    v[AB_NX] = s->du_prev[0];
    v[AB_NX + 1] = s->du_prev[1];
    v[AB_NX + 2] = du_f;
    v[AB_NX + 3] = du_a;
    v[AB_NX + 4] = fresh ? (y_m - ab_y_eq[0]) : 0.0;
    v[AB_NX + 5] = 1.0;
    for (i = 0; i < AB_NX + AB_NZ; ++i) {
        double acc = 0.0;
        for (j = 0; j < AB_NV; ++j) {
            acc += g[i][j] * v[j];
        }
        w[i] = acc;
    }
    if (!(isfinite(w[AB_NX]) && isfinite(w[AB_NX + 1]))) {
        /* as rt.observer: back to the equilibrium, keeping u_k, so the outputs stay finite */
        ab_observer_reset(s, f_n, a_veh_mps2);
        return 0;
    }
    for (i = 0; i < AB_NX; ++i) {
        s->x[i] = w[i];
    }
    s->du_prev[0] = du_f;
    s->du_prev[1] = du_a;
    s->a_chest_mps2 = w[AB_NX];
    s->deflection_m = w[AB_NX + 1];
    return 1;
}
""",
    "float": """/* predict in delta form, x_prior(k) = x + Ts (Ad x + Bd du_(k-1)): one rounding adds the
   small increment to x, so the precision of the (near-identity) A is not lost; then correct and estimate
   unfused (c_tables.float32_error_bound is the analysis of exactly these operations) */
int ab_observer_step_f(ab_state_f_t *s, int fresh, float y_m, float f_n, float a_veh_mps2)
{
    float du[AB_NU];
    float xp[AB_NX];
    float a, d;
    int i, j;

    du[0] = f_n - ab_u_eq_f[0];
    du[1] = a_veh_mps2 - ab_u_eq_f[1];
    for (i = 0; i < AB_NX; ++i) {
        float acc = ab_Bd_f[i][0] * s->du_prev[0] + ab_Bd_f[i][1] * s->du_prev[1];
        for (j = 0; j < AB_NX; ++j) {
            acc += ab_Ad_f[i][j] * s->x[j];
        }
        xp[i] = s->x[i] + AB_TS_F * acc;
    }
    if (fresh) {
        /* correct with the fresh sample: x_post = x_prior + M (dy - C x_prior - D du_k) */
        float r = (y_m - ab_y_eq_f[0]) - ab_D_f[0][0] * du[0] - ab_D_f[0][1] * du[1];
        for (j = 0; j < AB_NX; ++j) {
            r -= ab_C_f[0][j] * xp[j];
        }
        for (i = 0; i < AB_NX; ++i) {
            xp[i] += ab_M_f[i][0] * r;
        }
    }
    /* estimate z(k) = z_eq + Cz x_post(k) + Dz du_k */
    a = ab_z_eq_f[0] + ab_Dz_f[0][0] * du[0] + ab_Dz_f[0][1] * du[1];
    d = ab_z_eq_f[1] + ab_Dz_f[1][0] * du[0] + ab_Dz_f[1][1] * du[1];
    for (j = 0; j < AB_NX; ++j) {
        a += ab_Cz_f[0][j] * xp[j];
        d += ab_Cz_f[1][j] * xp[j];
    }
    if (!(isfinite(a) && isfinite(d))) {
        /* as rt.observer: back to the equilibrium, keeping u_k, so the outputs stay finite */
        ab_observer_reset_f(s, f_n, a_veh_mps2);
        return 0;
    }
    for (i = 0; i < AB_NX; ++i) {
        s->x[i] = xp[i];
    }
    s->du_prev[0] = du[0];
    s->du_prev[1] = du[1];
    s->a_chest_mps2 = a;
    s->deflection_m = d;
    return 1;
}
""",
}


def fused_observer(d) -> tuple[np.ndarray, np.ndarray]:
    """The observer's two fused matrices exactly as ``rt.observer.Observer`` builds them
    (``rt.linalg.matmul``): ``(g_pred, g_corr)``, each ``(nx + nz, nx + 6)`` on
    ``v = [x_post(k-1); du_(k-1); du_k; dy_k; 1]``."""
    from rt.observer import Observer

    obs = Observer(d)
    return obs._g_pred, obs._g_corr


#: a template's branch on the plan: ``/*@force-plan*/ .. [/*@else*/ ..] /*@end*/`` (whole lines)
_KIND_BRANCH = re.compile(r"^/\*@force-plan\*/\n(.*?)(?:^/\*@else\*/\n(.*?))?^/\*@end\*/\n", re.M | re.S)


def _kind_branches(text: str, plan: bool) -> str:
    """``text`` with each branch on the plan resolved for a design whose plan sets the force or not.
    Resolved here, not by a macro of the header: a design set's members may differ in kind, and each
    member's step is its own text in the one ``ab_step.c``."""
    out = _KIND_BRANCH.sub(lambda mo: mo.group(1) if plan else (mo.group(2) or ""), text)
    if "/*@" in out:  # a marker off its own line, or misspelt: the branch would compile as both
        near = out[out.index("/*@"):][:40]
        raise InputError(f"template: a plan-branch marker is not resolved near {near!r}")
    return out


def _template(name: str, d) -> Template:
    return Template(_kind_branches((TEMPLATES / name).read_text(encoding="utf-8"), is_force_plan(d)))


def _variant(d, t: str) -> str:
    """The step of ``d`` in C type ``t`` ("double": the fused observer, rt's twin; "float": delta form)."""
    tpl = _template("ab_step.c.in", d)
    kind = "online" if is_online(d) else "table"
    tpl_ref = _template(f"ab_reference_{kind}.c.in", d)
    consts = online_constants(d) if is_online(d) else []
    k = 1 if t == "double" else 2
    sfx = "" if k == 1 else "_f"
    lit = _d if k == 1 else _f
    zero = "0.0" if k == 1 else "0.0f"
    subs = {n: (lit_d if k == 1 else lit_f) for n, lit_d, lit_f in _scalars(d)}
    rsubs = {**subs, **{n: lit(v) for n, v, _ in consts}}
    force_plan = "" if not is_force_plan(d) else _template("ab_reference_force_plan.c.in", d).substitute(
        T=t, S=sfx, ZERO=zero, PLAN_N=str(len(d.reference.plan_force_gain)), **rsubs)
    reference = tpl_ref.substitute(T=t, S=sfx, ZERO=zero, ONE=lit(1.0), TWO=lit(2.0), FORCE_PLAN=force_plan,
                                   **rsubs)
    return tpl.substitute(T=t, S=sfx, VARIANT="fused, as rt.observer" if k == 1 else "delta form",
                          ZERO=zero, OBSERVER_STEP=_OBSERVER_STEP[t], REFERENCE=reference, **subs)


def render_step(d) -> str:
    kind = "online" if is_online(d) else "table"
    parts = [_banner(f"reference C step (observer + {kind} reference + controller), double and float32",
                     f"Design sha256 {d.hash}. Mirrors rt/observer.py, rt/reference.py and "
                     "rt/controller.py."),
             "#include <math.h>", '#include "ab_design.h"', ""]
    parts += [_variant(d, "double"), _variant(d, "float")]
    return "\n".join(parts)


#: the double step's functions and tables that are a member's own in a design set's ab_step.c (each
#: member's copy is named ``ab_m<i>_<name>``; the public name dispatches on ``ab_state_t.member``)
_MEMBER_FUNCTIONS = ("observer_reset", "observer_step", "controller_reset", "controller_step",
                     "reference_reset", "reference_precrash", "reference_occupant_mass", "reference_step",
                     "reference_plan",
                     "reference_force_plan", "rise_steps", "ride_down", "step")
_MEMBER_TABLES = ("g_pred", "g_corr", "u_eq", "y_eq", "z_eq", "excursion_rows", "plan_rows", "plan_neg_g",
                  "plan_c", "plan_r")
#: the sizes that are a member's own in a design set's ab_step.c (``AB_M<i>_NX``, ``AB_M<i>_NV``)
_MEMBER_SIZE = re.compile(r"\bAB_(NX|NV)\b")
_MEMBER_NAME = re.compile(r"\bab_(" + "|".join(_MEMBER_FUNCTIONS + _MEMBER_TABLES) + r")\b")
#: the public functions of the double step: (return type, name, parameters after the state, arguments)
_DISPATCH = (
    ("void", "observer_reset", "double f_prev_n, double a_prev_mps2", "f_prev_n, a_prev_mps2"),
    ("int", "observer_step", "int fresh, double y_m, double f_n, double a_veh_mps2",
     "fresh, y_m, f_n, a_veh_mps2"),
    ("void", "controller_reset", "double f_prev_n", "f_prev_n"),
    ("double", "controller_step", "long n, double a_ref_mps2, int done, double f_hold_n",
     "n, a_ref_mps2, done, f_hold_n"),
    ("void", "reference_reset", "double dv0_mps", "dv0_mps"),
    ("void", "reference_precrash", "double v_close_mps, double sigma_mps, int valid",
     "v_close_mps, sigma_mps, valid"),
    ("void", "reference_occupant_mass", "double mass_kg", "mass_kg"),
    ("double", "reference_step", "long n, double a_veh_mps2", "n, a_veh_mps2"),
    ("double", "step", "int fresh, double y_m, double f_n, double a_veh_mps2, long n",
     "fresh, y_m, f_n, a_veh_mps2, n"),
)


def _member_tables(d, i: int) -> str:
    """The double tables member ``i``'s step reads, as static arrays of ab_step.c."""
    m = d.model
    g_pred, g_corr = fused_observer(d)
    rows = [("g_pred", g_pred, "[AB_NX + AB_NZ][AB_NV]"), ("g_corr", g_corr, "[AB_NX + AB_NZ][AB_NV]"),
            ("u_eq", m.u_eq, "[AB_NU]"), ("y_eq", m.y_eq, "[AB_NY]"), ("z_eq", m.z_eq, "[AB_NZ]"),
            ("excursion_rows", np.asarray(d.reference.excursion_rows), "[2][AB_NX]")]
    if is_force_plan(d):
        r = d.reference
        n = len(r.plan_force_gain)  # the member's own: members' predictions may differ in length
        rows += [("plan_rows", np.asarray(r.plan_rows), f"[{n}][AB_NX]"),
                 ("plan_neg_g", np.array([-g for g in r.plan_force_gain]), f"[{n}]"),
                 ("plan_c", np.asarray(r.plan_vehicle_gain), f"[{n + 1}]"),
                 ("plan_r", plan_ramp_gain(r.plan_vehicle_gain), f"[{n + 1}]")]
    return "".join("static " + _array("double", f"ab_m{i}_{k}", v, _d, dim) for k, v, dim in rows)


def render_step_set(ds) -> str:
    """``ab_step.c`` of a design set (``rt.config.DesignSet``): per member (``rt.core.core_members``)
    its double tables and step, each the single design's text with the member's own names (static),
    then the public double functions, which run the member ``s->member`` names (as ``rt.core.Core``
    runs the member of the selected class), then the fallback member's float32 step (the analysis
    of ``sim.codegen.float32_error`` is a single design's)."""
    from rt.core import core_members

    members, _of, fb, _cls = core_members(ds)
    parts = [_banner("reference C step of a design set (per member: observer + on-line reference + "
                     "controller, double; float32 of the fallback member)",
                     f"Design set sha256 {ds.hash}. Mirrors rt/observer.py, rt/reference.py and "
                     "rt/controller.py."),
             "#include <math.h>", '#include "ab_design.h"', ""]
    for i, d in enumerate(members):
        text = _MEMBER_NAME.sub(lambda mo, i=i: f"ab_m{i}_{mo.group(1)}", _variant(d, "double"))
        text = re.sub(r"^(void|int|double) ab_m", r"static \1 ab_m", text, flags=re.M)
        # members may differ in their number of states (a pay-out bias state): each reads its own
        own = _MEMBER_SIZE.sub(lambda mo, i=i: f"AB_M{i}_{mo.group(1)}", _member_tables(d, i) + text)
        parts += [f"/* ================================ member {i}: design sha256 {d.hash} */",
                  f"#define AB_M{i}_NX {d.nx} /* its states (<= AB_NX_MAX) */",
                  f"#define AB_M{i}_NV {d.nx + 6} /* its fused observer's v = [x; du_prev; du; dy; 1] */",
                  own]
    parts.append("/* ================================ the public double step: the member s->member names */")
    for ret, name, params, args in _DISPATCH:
        ret_kw = "" if ret == "void" else "return "
        cases = "".join(f"    case {i}:\n        {ret_kw}ab_m{i}_{name}(s, {args});\n"
                        + ("        return;\n" if ret == "void" else "") for i in range(1, len(members)))
        parts.append(f"{ret} ab_{name}(ab_state_t *s, {params})\n{{\n    switch (s->member) {{\n{cases}"
                     f"    default:\n        {ret_kw}ab_m0_{name}(s, {args});\n    }}\n}}\n")
    parts.append(f"/* ================================ float32: the fallback member's, {members[fb].hash} */")
    parts.append(_variant(members[fb], "float"))
    return "\n".join(parts)


# --------------------------------------------------------------------------------- E2E and CAN


def render_e2e(dbc_path=None) -> dict[str, str]:
    """ab_e2e.h / ab_e2e.c: CRC8 SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF), table-driven."""
    from rt.e2e import INIT, POLY, TABLE, XOR_OUT
    from sim.codegen import frames as fgen

    frames, _, sha = fgen.load_tables(dbc_path or fgen.DBC_PATH)
    origin = f"DBC sha256 {sha}."
    h = [_banner("E2E frame protection (docs/ARCHITECTURE.md)", origin),
         "#ifndef AB_E2E_H", "#define AB_E2E_H",
         "", "#include <stddef.h>", "#include <stdint.h>", "",
         f"#define AB_CRC8_POLY 0x{POLY:02X}u", f"#define AB_CRC8_INIT 0x{INIT:02X}u",
         f"#define AB_CRC8_XOR_OUT 0x{XOR_OUT:02X}u",
         "#define AB_E2E_COUNTER_MODULO 15u /* alive counter 0..14, 15 is never sent */"]
    for f in frames:
        up = re.sub(r"(?<!^)(?=[A-Z])", "_", f["name"]).upper()
        h.append(f"#define AB_FRAME_ID_{up} 0x{f['frame_id']:03X}u")
        h.append(f"#define AB_E2E_DATA_ID_{up} 0x{f['e2e_data_id']:04X}u")
    h += ["",
          "/* CRC8 SAE-J1850 of data[0..n-1]; init 0xFF for a new CRC (result ^ 0xFF to continue one) */",
          "uint8_t ab_crc8_sae_j1850(const uint8_t *data, size_t n, uint8_t init);",
          "/* frame CRC (byte 0): over the data ID, low byte first, then data[1..length-1] */",
          "uint8_t ab_e2e_frame_crc(uint16_t data_id, const uint8_t *data, size_t length);",
          "/* set the alive counter (byte 1 bits 0..3) and then the CRC (byte 0) of a packed frame */",
          "void ab_e2e_protect(uint16_t data_id, uint8_t *data, size_t length, uint8_t counter);",
          "/* 1 if byte 0 holds the frame's CRC */",
          "int ab_e2e_crc_ok(uint16_t data_id, const uint8_t *data, size_t length);",
          "", "#endif /* AB_E2E_H */", ""]
    rows = ",\n".join("    " + ", ".join(f"0x{v:02X}u" for v in TABLE[i:i + 8]) for i in range(0, 256, 8))
    c = f"""{_banner("E2E frame protection (docs/ARCHITECTURE.md)", origin)}#include "ab_e2e.h"

static const uint8_t ab_crc8_table[256] = {{
{rows}
}};

uint8_t ab_crc8_sae_j1850(const uint8_t *data, size_t n, uint8_t init)
{{
    uint8_t crc = init;
    size_t i;
    for (i = 0; i < n; ++i) {{
        crc = ab_crc8_table[crc ^ data[i]];
    }}
    return (uint8_t)(crc ^ AB_CRC8_XOR_OUT);
}}

uint8_t ab_e2e_frame_crc(uint16_t data_id, const uint8_t *data, size_t length)
{{
    uint8_t crc = ab_crc8_table[AB_CRC8_INIT ^ (data_id & 0xFFu)];
    size_t i;
    crc = ab_crc8_table[crc ^ ((data_id >> 8) & 0xFFu)];
    for (i = 1; i < length; ++i) {{
        crc = ab_crc8_table[crc ^ data[i]];
    }}
    return (uint8_t)(crc ^ AB_CRC8_XOR_OUT);
}}

void ab_e2e_protect(uint16_t data_id, uint8_t *data, size_t length, uint8_t counter)
{{
    data[1] = (uint8_t)((data[1] & 0xF0u) | (counter & 0x0Fu));
    data[0] = ab_e2e_frame_crc(data_id, data, length);
}}

int ab_e2e_crc_ok(uint16_t data_id, const uint8_t *data, size_t length)
{{
    return data[0] == ab_e2e_frame_crc(data_id, data, length);
}}
"""
    return {"ab_e2e.h": "\n".join(h), "ab_e2e.c": c}


def render_can(dbc_path=None) -> dict[str, str]:
    """cantools' C codec for node CTRL, with the banner date replaced by the DBC hash."""
    import hashlib

    import cantools
    from cantools.database.can.c_source import generate

    from sim.codegen import frames as fgen

    path = Path(dbc_path or fgen.DBC_PATH)
    fgen.load_tables(path)  # the same strict checks (and InputError) as the frame tables
    db = cantools.database.load_file(str(path), strict=True)
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    h, c, _, _ = generate(db, CAN_DB_NAME, f"{CAN_DB_NAME}.h", f"{CAN_DB_NAME}.c", f"{CAN_DB_NAME}_fuzzer.c",
                          node_name=CTRL_NODE, use_round=True)
    pat = re.compile(r"(generated by cantools version \S+) [^\n]*?\.\n")
    out = {}
    for name, text in ((f"{CAN_DB_NAME}.h", h), (f"{CAN_DB_NAME}.c", c)):
        text, n = pat.subn(lambda mo: f"{mo.group(1)} for node {CTRL_NODE} via {GENERATOR}; "
                           f"DBC sha256 {sha}.\n", text, count=1)
        if n != 1:
            raise InputError(f"unexpected banner in cantools' {name}: cannot strip its date")
        out[name] = text
    return out


def render_design(d) -> dict[str, str]:
    """``ab_design.h``, ``ab_design.c``, ``ab_step.c`` and ``ab_core.c`` of a loaded design or design
    set (``rt.config.Design`` / ``DesignSet``; a set's header and tables are its fallback member's,
    its step holds every member's: :func:`render_step_set`)."""
    from rt.config import DesignSet
    from sim.codegen.c_core import render_core

    if isinstance(d, DesignSet):
        fb = d.fallback
        nx_max = max(m.nx for m in d.designs)
        return {"ab_design.h": render_header(fb, set_hash=d.hash, nx_max=nx_max),
                "ab_design.c": render_tables(fb),
                "ab_step.c": render_step_set(d), "ab_core.c": render_core(d)}
    return {"ab_design.h": render_header(d), "ab_design.c": render_tables(d), "ab_step.c": render_step(d),
            "ab_core.c": render_core(d)}


def render_all(design: dict, dbc_path=None) -> dict[str, str]:
    """Every C file (name -> text) for a design dict (or a design set's)."""
    from sim.codegen.py_tables import validate

    files = render_design(validate(design))
    files.update(render_e2e(dbc_path))
    files.update(render_can(dbc_path))
    return files
