"""Synthetic, physically shaped designs and a closed-loop input sequence for the codegen and budget tests.

The design (a chain of masses: mass 0 the webbing at the retractor, the actuator pulling it in
with F, mass 1 the chest (sternum), mass 2 the spine, then further bodies; neighbours joined by
spring-dampers and every body by a weak one to the seat; a_veh acts as -m a_veh on each mass; ZOH
at 100 us; steady-state Kalman gain) gives the rt, codegen and budget tests a small, fast design
whose every number is known, independent of the real plant.

Two variants of the reference (schema v4): ``make_design(n, reference="online")`` (the default) is
the firmware's on-line plan (``rt.reference.OnlineReference``), its excursion rows the chest's
(mass 1) position and velocity relative to the vehicle, its parameters scaled to the chain's
crash below; ``reference="table"`` is the per-pulse trapezoid (``a_opt`` 250 m/s^2 over 140 ms).

``closed_loop_sequence`` is a synthetic closed-loop input sequence: a truth plant (the same
chain, belt and chest links 15 % stiffer, so the observer has model error to correct) under a
56 km/h half-sine pulse behind the plant's CAN frames (encoder quantised to its resolution;
optionally a PreCrash radar that reports the closing speed until contact), and the firmware core
(``rt.core.Core`` through ``sim.loop.firmware_side.FirmwareSide``) closing the loop: the same tick loop
as every other run, with the core's observer, reference and controller inputs recorded.
"""

from __future__ import annotations

import copy
import dataclasses
from collections import deque

import numpy as np
import scipy.linalg as sla

from rt.codec import E2E_OK
from rt.config import Design, design_hash
from rt.core import ST_ENCODER_FRESH, ST_LIMITED
from rt.enums import ACTIVE, MODE_STANDBY, PRECRASH_NO_TARGET, PRECRASH_VALID, STANDBY, TICK_S, fault_names
from sim.devices.sensors import FRAME_CYCLE_TICKS
from sim.loop.firmware_side import FirmwareSide
from sim.loop.plant_side import PlantFrames

TS = TICK_S
#: proportional gain of the synthetic design, N/(m/s^2): nonzero so every test runs the P path; in
#: closed_loop_sequence |Kp e| peaks at ~12 kN against ~30 kN for |K I|
KP = 30.0
#: the synthetic crash of closed_loop_sequence: a half-sine of this velocity change (m/s) and length (s)
PULSE_DV_MPS, PULSE_DUR_S, PULSE_T0_S = 15.56, 0.08, 0.01
#: the PreCrash radar of closed_loop_sequence: the closing speed it reports and its stated 1-sigma (m/s)
PRECRASH_V_MPS, PRECRASH_SIGMA_MPS = PULSE_DV_MPS, 0.5

#: the on-line reference of the synthetic design, scaled to the chain under PULSE: the chest has
#: ~0.14 m to go before the belt holds it, the pulse peaks at ~305 m/s^2. No rebound assumed (the
#: half-sine has none), so a PreCrash closing speed + 1 sigma leaves 0.5 m/s "still to lose" after
#: the pulse: below w_end = 10 end_accel end_ticks ts = 1 m/s, so the pulse-over logic ends it.
ONLINE_REFERENCE = {
    "kind": "online", "s_plan_m": 0.12, "v_design_mps": 17.0, "restitution": 0.0, "a_floor_mps2": 40.0,
    "shape_factor": 0.6, "jerk_max_mps3": 2.0e4, "a_max_mps2": 500.0, "replan_ticks": 10,
    "end_accel_mps2": 10.0, "end_ticks": 100, "te_max_s": 0.17, "precrash_k_sigma": 1.0,
    "precrash_max_age_ticks": 500,
    "hold_a_bar_mps2": 245.0,
}
TABLE_REFERENCE = {"kind": "table", "a_opt_mps2": 250.0, "t0_s": 0.0, "t1_s": 0.02, "t2_s": 0.1, "te_s": 0.14}


def with_reference(d: dict, **ref) -> dict:
    """A copy of design ``d`` with its ``reference`` keys set (a value of None: removed) and its hash
    made again."""
    d = copy.deepcopy(d)
    for k, v in ref.items():
        if v is None:
            del d["reference"][k]
        else:
            d["reference"][k] = v
    d["hash"] = design_hash(d)
    return d


def chain_model(n_mass: int, stiff: float = 1.0, k_seat: float = 2.0e3):
    """ZOH-discrete chain of masses; ``stiff`` scales the link springs, ``k_seat`` (N/m) is each
    body's spring to the seat."""
    m = np.array([0.5, 8.0, 25.0] + [4.0 + 2.0 * i for i in range(n_mass - 3)])[:n_mass]
    k_link = stiff * np.array([1.2e5, 8.0e4] + [5.0e4] * (n_mass - 3))[: n_mass - 1]
    c_link = np.array([400.0, 1200.0] + [600.0] * (n_mass - 3))[: n_mass - 1]
    c_seat = 150.0
    kk = np.diag(np.full(n_mass, k_seat))
    cc = np.diag(np.full(n_mass, c_seat))
    for i, (k, c) in enumerate(zip(k_link, c_link, strict=True)):
        for mat, v in ((kk, k), (cc, c)):
            mat[i, i] += v
            mat[i + 1, i + 1] += v
            mat[i, i + 1] -= v
            mat[i + 1, i] -= v
    minv = np.diag(1.0 / m)
    n = 2 * n_mass
    ac = np.zeros((n, n))
    ac[:n_mass, n_mass:] = np.eye(n_mass)
    ac[n_mass:, :n_mass] = -minv @ kk
    ac[n_mass:, n_mass:] = -minv @ cc
    bc = np.zeros((n, 2))
    bc[n_mass, 0] = -1.0 / m[0]  # F retracts the webbing
    bc[n_mass:, 1] = -1.0
    aug = np.zeros((n + 2, n + 2))
    aug[:n, :n] = ac * TS
    aug[:n, n:] = bc * TS
    e = sla.expm(aug)
    a, b = e[:n, :n], e[:n, n:]
    c = np.zeros((1, n))
    c[0, 0] = 1.0
    cz = np.zeros((2, n))
    dz = np.zeros((2, 2))
    cz[0] = ac[n_mass + 1]
    dz[0] = bc[n_mass + 1] + np.array([0.0, 1.0])
    j = 2 if n_mass >= 3 else 0
    cz[1, 1], cz[1, j] = 1.0, -1.0
    d = np.zeros((1, 2))
    return a, b, c, d, cz, dz


def kalman_gain(a, b, c, q_a=1.0e4, r=1.0e-10):
    """Filter gain M of the steady-state Kalman filter (process noise through the a_veh input)."""
    n = a.shape[0]
    q = q_a * np.outer(b[:, 1], b[:, 1]) + 1e-14 * np.eye(n)
    p = sla.solve_discrete_are(a.T, c.T, q, np.array([[r]]))
    return p @ c.T @ np.linalg.inv(c @ p @ c.T + r)


def excursion_rows(n_mass: int) -> np.ndarray:
    """(2, 2 n_mass): the chest's (mass 1) position (m) and velocity (m/s) relative to the vehicle,
    forward positive, from the state ``[q; qd]``."""
    rows = np.zeros((2, 2 * n_mass))
    rows[0, 1] = rows[1, n_mass + 1] = 1.0
    return rows


def make_design(n_mass: int = 3, reference: str = "online") -> dict:
    """A valid design.json dict (nx = 2 n_mass) with the hash set; ``reference`` "online" or "table"."""
    a, b, c, d, cz, dz = chain_model(n_mass)
    m = kalman_gain(a, b, c)
    if reference == "online":
        ref = {**ONLINE_REFERENCE, "excursion_rows": excursion_rows(n_mass).tolist()}
    elif reference == "table":
        ref = dict(TABLE_REFERENCE)
    else:
        raise ValueError(f"reference {reference!r}: expected 'online' or 'table'")
    des = {
        "format": "activebelt-design",
        "version": 6,
        "generator": "tests/designs.py",
        "ts_s": TS,
        "sizes": {"nx": a.shape[0], "nu": 2, "ny": 1, "nz": 2},
        "model": {"A": a.tolist(), "B": b.tolist(), "C": c.tolist(), "D": d.tolist(), "Cz": cz.tolist(),
                  "Dz": dz.tolist(), "u_eq": [200.0, 0.0], "y_eq": [0.0], "z_eq": [0.0, 0.0]},
        "observer": {"M": m.tolist(), "L": (a @ m).tolist()},
        "controller": {"k_n_per_mps": 5.0e5, "kp_n_per_mps2": KP, "f_min_n": 0.0, "f_max_n": 16000.0,
                       "f_rate_max_n_per_s": 2.0e6, "f_pretension_n": 200.0, "f_fallback_n": 4500.0,
                       "feedforward": "pretension"},
        "reference": ref,
        # 1.5 m/s within 20 ms (the one design's rule), confirmed 5 ticks later
        "safety": {"crash_detect_dv_mps": 1.5, "crash_detect_window_ticks": 200,
                   "crash_detect_delay_ticks": 5, "encoder_timeout_ticks": 10,
                   "accel_timeout_ticks": 50, "actuator_timeout_ticks": 50, "e2e_error_budget": 3,
                   "e2e_window_ticks": 1000, "x_belt_range_m": [-0.1, 0.4],
                   "a_veh_range_mps2": [-900.0, 900.0]},
        "sensors": {"encoder_period_ticks": 2, "accel_period_ticks": 10, "encoder_resolution_m": 1e-5,
                    "accel_noise_mps2": 1.0, "accel_delay_s": 0.0, "encoder_age_ticks": 0,
                    "accel_age_ticks": 0},
        "actuator": {"kind": "ideal", "bandwidth_hz": 100.0, "delay_ticks": 1, "f_min_n": 0.0,
                     "f_max_n": 16000.0, "f_rate_max_n_per_s": 2.0e6},
        "thorax": {"deflection_limit_m": 0.035, "k_deflection_n_per_m": 0.0},
        # the chain's own schedule: its frames arrive within the tick (no measurement age: the model has
        # no delay states), its command within 2 ticks (delay_ticks 1)
        "schedule": {"exec_budget_us": 50.0, "encoder_wcrt_us": 0.0, "accel_wcrt_us": 0.0,
                     "command_wcrt_us": 96.25},
        "meta": {"note": "synthetic chain-of-masses design for tests", "n_mass": n_mass},
    }
    des["hash"] = design_hash(des)
    return des


def pulse_a_veh(t_s: np.ndarray, dv_mps: float = PULSE_DV_MPS, dur_s: float = PULSE_DUR_S,
                t0_s: float = PULSE_T0_S):
    """Half-sine frontal pulse (J211 sign: negative), delta-v ``dv_mps`` over ``dur_s``."""
    peak = dv_mps * np.pi / (2.0 * dur_s)
    tt = (t_s - t0_s) / dur_s
    return np.where((tt >= 0) & (tt <= 1), -peak * np.sin(np.pi * np.clip(tt, 0, 1)), 0.0)


def closed_loop_sequence(design: Design, n_mass: int, n_ticks: int = 2000, seed: int = 1,
                         precrash: bool = True) -> dict:
    """Inputs the core gave its observer, reference and controller per tick, and the Python rt
    outputs, from a run of the one tick loop: the firmware side (``sim.loop.firmware_side.FirmwareSide``,
    i.e. ``rt.core``) against a truth chain behind the plant's frames (``sim.loop.plant_side.PlantFrames``).
    ``precrash``: a PreCrash radar reports ``PRECRASH_V_MPS`` (VALID) every PreCrash cycle until
    contact, NO_TARGET after it (as ``sim.devices.precrash``'s); without it no PreCrash frame is sent.

    Returns
    -------
    dict of ndarray
        inputs ``fresh`` (int), ``y`` (0 when stale, as rt.core passes it), ``f_in``, ``a_in`` (the
        held a_veh, the observer's and the reference's input), ``n`` (ticks since trigger, -1
        before); at the trigger what the core gave the reference: ``dv0`` (m/s), ``pc`` = (v_close,
        sigma, valid); outputs ``x`` (x_post), ``z``, ``f`` (command), ``integral``, ``limited``,
        ``a_ref`` (m/s^2, 0 outside ACTIVE), ``done``, and of the on-line plan ``a_target``,
        ``pulse_over``, ``source``, ``replan`` (a re-plan tick); and ``f0`` (command before the run).
    """
    rng = np.random.default_rng(seed)
    # the truth: links 15 % stiffer and a seat 15 times stiffer than the design's (model error for
    # the observer); it still reels in up to ~0.3 m of webbing, more than the x_belt range the rt
    # tests use, so the core runs with the DBC's range (its observer and controller are the design's)
    at, bt, ct, *_ = chain_model(n_mass, stiff=1.15, k_seat=3.0e4)
    m = design.model
    safety = dataclasses.replace(design.safety, x_belt_range_m=(-0.5, 0.5))
    run_design = dataclasses.replace(design, safety=safety)
    fw = FirmwareSide(run_design, record_ticks=n_ticks)
    core = fw.core
    ref = core.reference
    online = design.reference.kind == "online"
    given = {"dv0": [], "pc": []}  # what the core gives the reference (recorded at the call)
    reset, pc_call = ref.reset, ref.precrash
    ref.reset = lambda dv0: (given["dv0"].append(dv0), reset(dv0))[1]
    ref.precrash = lambda v, sg, ok: (given["pc"].append((v, sg, bool(ok))), pc_call(v, sg, ok))[1]
    frames = PlantFrames()
    f_pre = design.controller.f_pretension_n
    p_enc, p_acc = design.sensors.encoder_period_ticks, design.sensors.accel_period_ticks
    p_status, p_pc = FRAME_CYCLE_TICKS["ActuatorStatus"], FRAME_CYCLE_TICKS["PreCrash"]
    res = design.sensors.encoder_resolution_m
    a_true = pulse_a_veh(np.arange(n_ticks) * TS)
    k_contact = int(np.argmax(a_true != 0.0))
    xt = np.zeros(at.shape[0])
    out = {k: np.zeros(n_ticks) for k in ("y", "f_in", "a_in", "f", "integral", "a_ref", "a_target")}
    out.update(fresh=np.zeros(n_ticks, np.int32), n=np.full(n_ticks, -1, np.int64),
               limited=np.zeros(n_ticks, np.int32), x=np.zeros((n_ticks, design.nx)),
               z=np.zeros((n_ticks, 2)), f0=f_pre, done=np.zeros(n_ticks, np.int32),
               pulse_over=np.zeros(n_ticks, np.int32), source=np.zeros(n_ticks, np.int32),
               replan=np.zeros(n_ticks, np.int32))
    # the actuator: a command sent at tick k acts from tick k + 1 + delay_ticks (as rt.core assumes)
    line = deque([f_pre] * design.actuator.delay_ticks)
    f_act, mode_act, to_plant = f_pre, MODE_STANDBY, []
    for k in range(n_ticks):
        frames.tick = k  # the plant's tick: the freshness value its frames are signed with
        for fid, data in to_plant:
            if fid == frames.cmd_id:
                st, mode_act, f_cmd = frames.decode_command(data)
                assert st == E2E_OK
                line.append(f_cmd)
                f_act = line.popleft()
        to_ctrl = []
        if k % p_enc == 0:
            to_ctrl.append(frames.encoder(round(float(ct[0] @ xt) / res) * res))
        if k % p_acc == 0:
            to_ctrl.append(frames.accel(float(a_true[k] + design.sensors.accel_noise_mps2
                                               * rng.standard_normal())))
        if k % p_status == 0:
            to_ctrl.append(frames.status(f_act, mode_act, 0))
        if precrash and k % p_pc == 0:
            to_ctrl.append(frames.precrash(PRECRASH_VALID, PRECRASH_V_MPS, PRECRASH_SIGMA_MPS)
                           if k < k_contact else frames.precrash(PRECRASH_NO_TARGET, 0.0, 0.0))
        to_plant = fw.cycle(k, to_ctrl)
        status = int(fw.rec["status"][k])
        assert core.state in (STANDBY, ACTIVE), (
            f"the synthetic run left the control states at tick {k}: faults {fault_names(core.faults)}")
        fresh = bool(status & ST_ENCODER_FRESH)
        n = k - core.trigger_tick if core.state == ACTIVE else -1
        out["fresh"][k], out["y"][k], out["n"][k] = fresh, core.x_belt_m if fresh else 0.0, n
        out["f_in"][k], out["a_in"][k] = core.f_in_n, core.a_veh_mps2
        out["x"][k], out["z"][k] = core.x_hat, (core.a_chest_est_mps2, core.deflection_est_m)
        out["f"][k], out["integral"][k] = core.f_cmd_n, core.integral_mps if n >= 0 else 0.0
        out["limited"][k] = bool(status & ST_LIMITED)
        if n >= 0:
            out["a_ref"][k], out["done"][k], out["source"][k] = core.a_ref_mps2, ref.done, ref.source
            if online:
                out["a_target"][k], out["pulse_over"][k] = -ref.a_target_mps2, ref.pulse_over
                out["replan"][k] = n % design.reference.replan_ticks == 0
        # truth plant: the actuator holds f_act over [t_k, t_k+1), the vehicle a_true
        xt = at @ xt + bt @ np.array([f_act - m.u_eq[0], a_true[k]])
    assert out["n"].max() >= 0, "the synthetic crash was not detected"
    # the reset at activation comes first; the trigger's is the last
    out["dv0"] = float(given["dv0"][-1])
    out["pc"] = given["pc"][-1] if given["pc"] else (0.0, 0.0, False)
    return out


def reference_intermediates(design: Design, seq: dict) -> dict:
    """Per-tick magnitudes the float32 error bound needs, recomputed in double from the run."""
    m, o = design.model, design.observer
    n = len(seq["fresh"])
    u = np.column_stack([seq["f_in"], seq["a_in"]])
    du = u - m.u_eq
    x = seq["x"]
    x_prev = np.vstack([np.zeros(design.nx), x[:-1]])
    du_prev = np.vstack([[seq["f0"] - m.u_eq[0], 0.0 - m.u_eq[1]], du[:-1]])
    xp = x_prev @ m.A.T + du_prev @ m.B.T
    dy = np.where(seq["fresh"] == 1, seq["y"] - m.y_eq[0], 0.0)
    r = np.where(seq["fresh"] == 1, dy - xp @ m.C[0] - du @ m.D[0], 0.0)
    a_ref = seq["a_ref"]  # the reference the core's controller was given
    active = seq["n"] >= 0
    e = np.where(active, seq["z"][:, 0] - a_ref, 0.0)
    i_prev = np.concatenate([[0.0], seq["integral"][:-1]])
    i_prev[seq["n"] == 0] = 0.0
    cand = np.where(active, i_prev + design.ts_s * e, 0.0)
    c = design.controller
    ff = c.f_pretension_n if c.feedforward == "pretension" else 0.0
    f_u = np.where(active, ff + c.k_n_per_mps * cand + c.kp_n_per_mps2 * e, 0.0)
    integrating = active & (seq["integral"] == cand)
    del o, n
    return {"fresh": seq["fresh"] == 1, "x": x, "xp": xp, "du": du, "u": u, "y": seq["y"], "dy": dy, "r": r,
            "z": seq["z"], "a_ref": a_ref, "e": e, "cand": cand, "f_u": f_u, "f": seq["f"],
            "integrating": integrating, "active": active, "f0": seq["f0"]}
