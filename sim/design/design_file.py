"""Assemble ``design.json`` (the ``rt.config`` schema, version 6): :func:`make_design` (through the
design cache, ``sim.design.cache``), its loop part :func:`control_design`, and :func:`design_for`, the
design a run uses (read from a file or made now).

The settings are ``sim.design.settings.DesignSettings``, the crash detection a design is made for is
``sim.design.detection``, and the file's text, writing and reading are ``sim.design.json_file``.

What goes where (schema in ``rt/config.py``):

* ``model``: the observer's augmented discrete model (``sim.design.observer``), nx = 29 + age (28
  plant states, the actuator lag and one output-delay state per tick of the encoder's measurement
  age: 31 on the DBC schedule), one more with the pay-out bias state (``noise.sigma_bias_m > 0``).
* ``schedule``: the controller node's stated execution budget and the WCRTs the delays are derived
  from (``sim.design.schedule``): ``sensors.encoder_age_ticks`` / ``accel_age_ticks`` and
  ``actuator.delay_ticks``; the crash sensor's frame age adds to its filter's group delay in
  ``sensors.accel_delay_s`` (``rt.observer.AccelAge`` extrapolates the sample by both).
* ``observer``: M (filter gain at the encoder instants, lifted design) and ``L = A M``.
* ``controller``: K and Kp by the rules of ``sim.design.controller`` (Kp = 0 with
  ``proportional=False``: the paper's pure integral controller); force range and rate of the
  actuator kind (``sim.devices.actuator_kinds``); STANDBY force = the plant's pretension (the equilibrium the
  model is linearized about), raised to the kind's floor (a brake cannot be released below its
  drag: the rewind spring still holds the pretension); SAFE force = the fallback load-limiter level
  within the kind's range; feedforward ``pretension`` (F_ff = the standby force, so the command
  starts where it was).
* ``reference``: ``sim.design.profile`` for the pulse (S0, S1, te = time of minimum vehicle velocity)
  computed from the EXPECTED DETECTION TIME t_d as t0, with every time stored relative to t_d
  (the firmware's reference clock starts at the trigger tick). t_d is the tick at which the core's
  crash-detection rule fires on the noise-free accelerometer samples
  (``sim.design.detection.detection_tick``).
* ``safety``, ``sensors``: the settings (``DesignSettings``); periods from the DBC frame table.
* ``actuator``: the kind and its envelope (``ActuatorSpec.to_design``) and the pure delay.
* ``thorax``: the chest-deflection design limit and the controller's deflection gain (0: none).
* ``meta`` (free-form, covered by the hash): ``plant_sha256`` and ``settings`` (noise, Q/R, margins
  achieved, K and Kp rules, the margins of the pure integral loop at K, the paper's K with its
  margins, detection time, profile); rt.config rejects
  unknown top-level keys, so they live here.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from rt.codec import FrameCodec
from rt.config import design_hash
from rt.enums import OCCUPANT_VALID
from rt.errors import InputError
from sim.common.cbuild import cache_dir
from sim.common.constants import G0
from sim.design.cache import cached_design, cached_object, design_key, design_path, loop_key
from sim.design.canonical import round_sig, round_tree, signless_zeros
from sim.design.controller import choose_gain, choose_kp, margins_control, margins_sweep
from sim.design.detection import detection_tick, per_pulse_rule
from sim.design.force_plan import force_plan_tables
from sim.design.json_file import check_design, read_design
from sim.design.observer import kalman_gains, observer_model
from sim.design.profile import profile_from_pulse
from sim.design.settings import TS_S, DesignSettings, occupant_settings
from sim.design.thorax_search import choose_thorax
from sim.devices.actuator_kinds import ActuatorSpec
from sim.devices.sensors import Accelerometer
from sim.model.linear import linearize
from sim.model.occupants import body_mass_kg
from sim.model.plant import DesignModel

__all__ = ["PAPER_K", "ControlDesign", "control_design", "design_cached", "design_for", "make_design",
           "online_reference"]

PAPER_K = 5.0e5  # van der Laan et al. 2007, section 3.5


def online_reference(st: DesignSettings) -> dict:
    """The design file's on-line ``reference`` section (``rt.reference.OnlineReference``)."""
    return {"kind": "online", "s_plan_m": st.s_plan_fraction * st.s0_m,
            "v_design_mps": st.v_design_kph / 3.6 * (1.0 + st.restitution), "restitution": st.restitution,
            "a_floor_mps2": st.a_floor_g * G0, "shape_factor": st.shape_factor,
            "jerk_max_mps3": st.jerk_max_g_per_s * G0,
            "a_max_mps2": st.a_max_g * G0, "replan_ticks": st.replan_ticks,
            "end_accel_mps2": st.end_accel_g * G0, "end_ticks": st.end_ticks, "te_max_s": st.te_max_s,
            "precrash_k_sigma": st.precrash_k_sigma, "precrash_max_age_ticks": st.precrash_max_age_ticks,
            "hold_a_bar_mps2": st.hold_a_bar_g * G0,
            **({} if st.t_rest_max_s is None else {"t_rest_max_s": st.t_rest_max_s})}


def armed_detection(st: DesignSettings, pulse=None) -> dict:
    """The safety section's keys of detection armed by PreCrash (``rt.state_machine``): the one
    design's (a per-pulse design fires within a few ms of contact anyway: none), none when
    ``st.precrash_arm_kph`` is None."""
    if pulse is not None or st.precrash_arm_kph is None:
        return {}
    if st.crash_detect_armed_window_ticks > st.crash_detect_window_ticks:
        raise InputError(f"armed detection: its window ({st.crash_detect_armed_window_ticks} ticks) is "
                         f"longer than the detection window ({st.crash_detect_window_ticks}); set "
                         f"precrash_arm_kph to None or shorten it")
    return {"precrash_arm_mps": st.precrash_arm_kph / 3.6,
            "crash_detect_armed_dv_mps": st.crash_detect_armed_dv_mps,
            "crash_detect_armed_window_ticks": st.crash_detect_armed_window_ticks}


@dataclass(frozen=True)
class ControlDesign:
    """The pulse-independent part of a design: model, observer gains, K, Kp and margins (``margins``
    of the loop with both gains, ``margins_integral`` of the loop at K with Kp = 0)."""

    om: object
    kd: object
    k_n_per_mps: float
    kp_n_per_mps2: float
    rule: str
    kp_rule: str
    margins: object
    margins_integral: object
    margins_sweep: object
    paper_margins: object
    f_pre_n: float
    plant_sha256: str
    excursion_rows: np.ndarray  # (2, nx): chest excursion (m) and its rate (m/s) from the observer state
    #: the rules' picks before sim.design.canonical rounded them (None where a gain was given)
    picks_raw: dict = field(default_factory=dict)


_DEFAULT_SETTINGS = DesignSettings()
_NOT_LOOP = ("crash_detect_dv_mps", "crash_detect_window_ticks", "crash_detect_delay_ticks",
             "precrash_arm_kph", "crash_detect_armed_dv_mps", "crash_detect_armed_window_ticks",
             "per_pulse_detect_dv_mps", "per_pulse_detect_window_ticks", "s_plan_fraction",
             "v_design_kph", "restitution", "a_floor_g", "shape_factor",
             "jerk_max_g_per_s", "a_max_g",
             "replan_ticks", "end_accel_g", "end_ticks", "te_max_s", "precrash_k_sigma",
             "precrash_max_age_ticks", "f_cap_n", "k_deflection_online_n_per_m", "s0_m", "s1_m", "te_s",
             "objective", "deflection_limit_m", "k_deflection_n_per_m", "f_fallback_n", "plan",
             "a_bar_min_g", "plan_step_ticks", "plan_horizon_s", "hold_a_bar_g", "t_rest_max_s",
             "plan_mass_exponent", "plan_mass_ratio_max", "rest_jerk_g_per_s")


def control_design(plant: DesignModel, settings: DesignSettings, k_n_per_mps: float | None = None,
                   kp_n_per_mps2: float | None = None) -> ControlDesign:
    """Observer, K and Kp for a plant (cached per plant hash, settings and overrides).

    ``k_n_per_mps`` / ``kp_n_per_mps2`` override the K / Kp rule (the margins are still computed and
    stored, and need not meet the targets: this is how the paper's K is studied). The Kp rule runs
    only with the K rule: a given K comes with the given Kp, or Kp = 0 (the pure integral loop).
    Gains from the rules must meet the margin targets on the loop built (RuntimeError).
    """
    # the reference, detection and force-limit knobs do not enter the loop design: leave them out
    # of the key so that a sweep over them designs the loop once
    loop = replace(settings, **{k: getattr(_DEFAULT_SETTINGS, k) for k in _NOT_LOOP})
    # one key in memory and on disk: the plant by the numbers its step uses too (damping or friction
    # off keeps the parameter hash), the code and the library versions
    key = loop_key(plant, loop, k_n_per_mps, kp_n_per_mps2)
    return cached_object(key, lambda: _control_design(plant, settings, k_n_per_mps, kp_n_per_mps2),
                         _designs_folder(), ControlDesign)


def _control_design(plant: DesignModel, settings: DesignSettings, k_n_per_mps: float | None,
                    kp_n_per_mps2: float | None) -> ControlDesign:
    st = settings
    lti = linearize(plant)
    bias = st.noise.sigma_bias_m > 0
    dl = st.delays
    om = observer_model(lti, ts_s=TS_S, bandwidth_hz=st.bandwidth_hz, bias=bias,
                        age_ticks=dl.encoder_age_ticks, delay_ticks=dl.actuator_delay_ticks)
    kd = kalman_gains(om, st.noise, st.encoder_period_ticks)
    mg = mg_int = None  # margins the rules computed already (loop with both gains / with Kp = 0)
    picks_raw: dict = {}
    if k_n_per_mps is None and bias:
        # The rules are run on the loop with the PLAIN observer (the cached plain design): on the bias
        # observer's loop they are erratic (sim/design/observer.py). The margins stored are those of
        # the loop actually built, and must meet the targets too.
        plain = control_design(plant, replace(st, noise=replace(st.noise, sigma_bias_m=0.0)))
        k, rule = plain.k_n_per_mps, plain.rule + "; chosen on the loop with the plain observer"
        kp, kp_rule = plain.kp_n_per_mps2, plain.kp_rule + "; chosen on the loop with the plain observer"
    elif k_n_per_mps is None:
        # the rules' picks are searches on LAPACK margins: written with RESULT_DIGITS digits
        # (sim.design.canonical), and the margins stored are those of the rounded gains
        choice = choose_gain(om, kd.M, gm_min_db=st.gm_min_db, pm_min_deg=st.pm_min_deg)
        k, rule = round_sig(choice.k_n_per_mps), choice.rule
        picks_raw["k_n_per_mps"] = choice.k_n_per_mps
        mg_int = choice.margins if k == choice.k_n_per_mps else None
        kp, kp_rule = None, ""
    else:
        k, rule, kp, kp_rule = float(k_n_per_mps), "given", 0.0, "none: K given without Kp"
    if kp_n_per_mps2 is not None:
        kp, kp_rule = float(kp_n_per_mps2), "given"
    elif not st.proportional:
        kp, kp_rule = 0.0, "none: pure integral controller (proportional = False)"
    elif kp is None:
        kc = choose_kp(om, kd.M, k, gm_min_db=st.gm_min_db, pm_min_deg=st.pm_min_deg)
        kp, kp_rule = round_sig(kc.kp_n_per_mps2), kc.rule
        picks_raw["kp_n_per_mps2"] = kc.kp_n_per_mps2
        mg = kc.margins if kp == kc.kp_n_per_mps2 else None
    if mg is None:
        mg = mg_int if kp == 0 and mg_int is not None else margins_control(om, kd.M, k, kp)
    if kp == 0:
        mg_int = mg
    elif mg_int is None:
        mg_int = margins_control(om, kd.M, k)
    from_rules = k_n_per_mps is None and kp_n_per_mps2 is None
    if from_rules and not mg.meets(st.gm_min_db, st.pm_min_deg):
        raise RuntimeError(f"K = {k:.4g}, Kp = {kp:.4g} from the rules miss the margins on the loop built "
                           f"(GM {mg.gm_db:.2f} dB, PM {mg.pm_deg:.1f} deg)")
    cd = ControlDesign(om=om, kd=kd, k_n_per_mps=k, kp_n_per_mps2=kp, rule=rule, kp_rule=kp_rule,
                       margins=mg, margins_integral=mg_int,
                       margins_sweep=margins_sweep(om, kd.M, k, kp=kp),
                       paper_margins=margins_control(om, kd.M, PAPER_K),
                       f_pre_n=float(plant.equilibrium().f_belt_n), plant_sha256=plant.params.sha256,
                       excursion_rows=_excursion_rows(lti, om.nx), picks_raw=picks_raw)
    return cd


def _excursion_rows(lti, nx: int) -> np.ndarray:
    """Chest excursion (m, forward relative to the vehicle) and its rate (m/s) as rows on the
    observer's state: the linearization's excursion output (geometry: positions only) and the same
    row on the velocities (``x_p = [q; qd]``); zero on the lag and bias states."""
    nq = lti.A.shape[0] // 2
    rows = np.zeros((2, nx))
    rows[0, : 2 * nq] = lti.C[3]
    rows[1, nq : 2 * nq] = lti.C[3][:nq]
    return rows


def make_design(pulse=None, *, plant: DesignModel | None = None, settings: DesignSettings | None = None,
                k_n_per_mps: float | None = None, kp_n_per_mps2: float | None = None,
                actuator: ActuatorSpec | None = None, cache: bool = True) -> dict:
    """Design observer and controller and return the ``design.json`` dict (hashed).

    ``pulse`` None (the default) gives the firmware's ONE design: the on-line reference
    (:func:`online_reference`, ``rt.reference``), the force limit ``settings.f_cap_n`` and the
    deflection gain of the settings; ``meta.pulse`` is null. A pulse gives the per-pulse
    (clairvoyant) design of earlier versions: the optimal reference computed from the whole pulse
    (a ``table`` reference) and, for the CTI objective, the force limit and gains searched on that
    pulse (``choose_thorax``); ``meta.clairvoyant`` says so.

    ``k_n_per_mps`` / ``kp_n_per_mps2`` override the K / Kp rule (see :func:`control_design`).
    ``actuator`` (default: ``settings.actuator``, electric) is the device the design is made for and
    records.

    ``cache`` (default True): take the design from, and keep it in, the design cache
    (``sim.design.cache``: keyed by every input, the code and the library versions, so a cached
    design is the one this call would make); False designs now and keeps nothing.
    """
    plant = plant if plant is not None else DesignModel()
    st = _settings(settings, actuator, plant, pulse)

    def make() -> dict:
        return _make_design(pulse, plant, st, k_n_per_mps, kp_n_per_mps2)

    if not cache:
        return make()
    return cached_design(design_key(plant, st, k_n_per_mps, kp_n_per_mps2, pulse), make,
                         _designs_folder(), lambda d: d.get("hash") == design_hash(d))


def design_cached(pulse=None, *, plant: DesignModel | None = None,
                  actuator: ActuatorSpec | None = None) -> bool:
    """Whether :func:`make_design` with these arguments (default settings and gains) is in the cache
    (so that a caller can say it is designing only when it is)."""
    plant = plant if plant is not None else DesignModel()
    key = design_key(plant, _settings(None, actuator, plant, pulse), None, None, pulse)
    return design_path(_designs_folder(), key).exists()


def _settings(settings: DesignSettings | None, actuator: ActuatorSpec | None,
              plant: DesignModel, pulse) -> DesignSettings:
    """The settings :func:`make_design` designs with (default: the plant's occupant's for the one
    design or, with a pulse, for a per-pulse design, ``sim.design.settings.occupant_settings``;
    ``actuator`` replaces theirs)."""
    st = settings if settings is not None else occupant_settings(plant.occupant, per_pulse=pulse is not None)
    return st if actuator is None else replace(st, actuator=actuator)


def _designs_folder() -> Path:
    return cache_dir() / "designs"


def frame_mass_kg(mass_kg: float) -> float:
    """``mass_kg`` as the firmware reads it from an OccupantClass frame: encoded and decoded by
    ``rt.codec`` (the DBC's 0.1 kg LSB), so that the frame of the model's own occupant gives the force
    plan's mass rule a ratio of exactly 1 (``rt.reference.ForcePlanReference.occupant_mass``)."""
    codec = FrameCodec()
    i = codec.names.index("OccupantClass")
    names = codec.signal_names(i)
    v = np.zeros(codec.n_signals(i))
    v[names.index("OccupantClass_Status")] = OCCUPANT_VALID
    v[names.index("OccupantClass_MassEst")] = mass_kg
    buf = bytearray(codec.length(i))
    codec.encode(i, v, buf)
    out = np.zeros(codec.n_signals(i))
    codec.decode(codec.frame_id(i), buf, codec.length(i), out)
    return float(out[names.index("OccupantClass_MassEst")])


def _make_design(pulse, plant: DesignModel, st: DesignSettings, k_n_per_mps, kp_n_per_mps2) -> dict:
    act = st.actuator
    cd = control_design(plant, st, k_n_per_mps, kp_n_per_mps2)
    dl = st.delays
    om, kd, k, rule = cd.om, cd.kd, cd.k_n_per_mps, cd.rule
    mg, mg_sweep, paper = cd.margins, cd.margins_sweep, cd.paper_margins
    if pulse is not None:
        st = per_pulse_rule(st)
        k_det = detection_tick(pulse, st)
        t_det = k_det * TS_S
        kw = {} if st.te_s is None else {"te_s": st.te_s}
        prof = profile_from_pulse(pulse, s0_m=st.s0_m, s1_m=st.s1_m, t0_s=t_det, **kw)
        ref = {"kind": "table", "a_opt_mps2": prof.a_opt_mps2, "t0_s": 0.0, "t1_s": prof.t1_s - t_det,
               "t2_s": prof.t2_s - t_det, "te_s": prof.te_s - t_det}
        per_pulse = {"detection_tick": k_det, "profile_pulse_time": prof.to_dict()}
    else:
        ref = {**online_reference(st), "excursion_rows": cd.excursion_rows}
        if st.plan == "force":
            ref.update(kind="force-plan", a_bar_min_mps2=st.a_bar_min_g * G0,
                       plan_step_ticks=st.plan_step_ticks,
                       **force_plan_tables(om.A, om.B, cd.excursion_rows[0],
                                           step_ticks=st.plan_step_ticks, n_samples=st.plan_samples))
            if st.rest_jerk_g_per_s is not None:  # the rising rest
                ref["rest_jerk_mps3"] = st.rest_jerk_g_per_s * G0
            if st.plan_mass_exponent is not None:  # the mass rule, against the mass the model is made for
                ref.update(plan_mass_kg=frame_mass_kg(body_mass_kg(plant.params)),
                           plan_mass_exponent=st.plan_mass_exponent,
                           plan_mass_ratio_max=st.plan_mass_ratio_max)
        per_pulse = {}
    f_eq = cd.f_pre_n  # the belt force at the equilibrium (the rewind spring's pretension)
    f_pre = min(max(f_eq, act.f_min_n), act.f_max_n)  # the STANDBY command: a brake stays at its floor
    # a real retractor's rewind spring always pulls: the controller never asks a real device for less
    # than the pre-crash pretension (at 0 N the model's spool would coast and pay out slack webbing);
    # the ideal source keeps the paper's [0, f_max]
    f_lo = act.f_min_n if act.kind == "ideal" else min(max(f_eq, act.f_min_n), act.f_max_n)
    f_fb = min(max(st.f_fallback_n, act.f_min_n), act.f_max_n)
    d = {
        "format": "activebelt-design",
        "version": 6,
        "generator": "sim/design (activebelt design)",
        "ts_s": TS_S,
        "sizes": {"nx": om.nx, "nu": 2, "ny": 1, "nz": 2},
        "model": {**om.model_block(), "u_eq": [f_eq, 0.0]},  # the plant's equilibrium force
        "observer": {"M": kd.M, "L": kd.L},
        "controller": {"k_n_per_mps": k, "kp_n_per_mps2": cd.kp_n_per_mps2, "f_min_n": f_lo,
                       "f_max_n": act.f_max_n, "f_rate_max_n_per_s": act.f_rate_max_n_per_s,
                       "f_pretension_n": f_pre, "f_fallback_n": f_fb,
                       "feedforward": "pretension"},
        "reference": ref,
        "safety": {"crash_detect_dv_mps": st.crash_detect_dv_mps,
                   "crash_detect_window_ticks": st.crash_detect_window_ticks,
                   "crash_detect_delay_ticks": st.crash_detect_delay_ticks,
                   "encoder_timeout_ticks": 5 * st.encoder_period_ticks,
                   "accel_timeout_ticks": 5 * st.accel_period_ticks, "actuator_timeout_ticks": 50,
                   "e2e_error_budget": 3, "e2e_window_ticks": 1000, "x_belt_range_m": [-0.5, 0.5],
                   "a_veh_range_mps2": [-1000.0, 1000.0],
                   **armed_detection(st, pulse)},
        "sensors": {"encoder_period_ticks": st.encoder_period_ticks,
                    "accel_period_ticks": st.accel_period_ticks,
                    "encoder_resolution_m": st.noise.encoder_resolution_m,
                    "accel_noise_mps2": st.accel_noise_mps2,
                    # the group delay of the crash sensor's anti-alias filter plus its frame's age
                    # (rt.observer.AccelAge makes up for both)
                    "accel_delay_s": (Accelerometer(0.0, st.accel_period_ticks).aa_group_delay_s
                                      + dl.accel_age_ticks * TS_S),
                    "encoder_age_ticks": dl.encoder_age_ticks, "accel_age_ticks": dl.accel_age_ticks},
        "actuator": {**act.to_design(), "delay_ticks": dl.actuator_delay_ticks},
        "schedule": dl.to_design(),
        "thorax": {"deflection_limit_m": st.deflection_limit_m,
                   "k_deflection_n_per_m": st.k_deflection_n_per_m},
        "meta": {
            "plant_sha256": cd.plant_sha256,
            "pulse": None if pulse is None else pulse.name,
            "clairvoyant": pulse is not None,
            "settings": {
                **st.to_dict(),
                "k_rule": rule,
                "kp_rule": cd.kp_rule,
                # LAPACK results (frequency responses, eigenvalues): RESULT_DIGITS digits
                "margins": round_tree(_plain(mg.to_dict())),
                "margins_integral_only": round_tree(_plain(cd.margins_integral.to_dict())),
                "margins_own_sweep": round_tree(_plain(mg_sweep.to_dict())),
                "paper_k_n_per_mps": PAPER_K,
                "paper_k_margins": round_tree(_plain(paper.to_dict())),
                "observer_rho_per_encoder_period": round_sig(kd.rho),
                **per_pulse,
                "margin_definitions": "loop broken at the actuator input, with the design's command delay "
                                      "and measurement age, lifted to 200 us; GM = smallest "
                                      "|20 log10|L|| at a -180 deg crossing, PM = smallest |180 + arg L| at "
                                      "|L| = 1, over 0.1 rad/s .. Nyquist; the neutral closed-loop "
                                      "eigenvalue "
                                      "at z = 1 is not counted",
            },
        },
    }
    d["meta"]["settings"]["objective"] = st.objective_used
    # plain JSON types, exactly what the file will hold
    d = signless_zeros(json.loads(json.dumps(_plain(d))))
    d["hash"] = design_hash(d)
    if pulse is None:
        if st.f_cap_n is not None and act.kind != "ideal":  # the one design's force limit
            c = d["controller"]
            c["f_max_n"] = min(max(float(st.f_cap_n), c["f_min_n"], c["f_fallback_n"]), c["f_max_n"])
        if act.kind != "ideal":
            d["thorax"]["k_deflection_n_per_m"] = st.k_deflection_online_n_per_m
        d["hash"] = design_hash(d)
    elif st.objective_used == "cti":  # reference and force limit for the thorax (hashed anew)
        d = choose_thorax(pulse, d, plant=plant, deflection_limit_m=st.deflection_limit_m).design
        # the search's figures are closed-loop results: RESULT_DIGITS digits, like the margins
        d["meta"]["thorax_design"] = round_tree(d["meta"]["thorax_design"])
        d["hash"] = design_hash(d)
    return d


def _plain(obj):
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)  # JSON has no inf/nan; the core never reads these
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def design_for(pulse, plant: DesignModel | None = None, path: str | Path | None = None,
               actuator: ActuatorSpec | None = None) -> dict:
    """The design to run: read from ``path`` (checked against ``plant`` and, if given, against
    ``actuator``: a file made for another device is refused) or designed now for ``pulse`` and
    ``actuator`` (default electric)."""
    if path is not None:
        return check_design(read_design(path, plant=plant), actuator=actuator, name=f"design file {path}")
    return make_design(pulse, plant=plant, actuator=actuator)
