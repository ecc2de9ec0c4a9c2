"""The controlled belt in one process: nonlinear plant, sensors, actuator and the firmware algorithms.

The firmware objects are those of ``rt`` (``Observer``, ``Controller``, ``StateMachine``), fed with
float signals in the order ``rt.core.Core.step`` uses; no CAN frames (the SIL adds them and must
reproduce this loop to within the CAN quantization). Timeline of tick k (``t_k = k * 100 us``)::

    1. actuator   takes the command of core step k-1 (sent only on ActuatorCmd ticks, k-1 even; one
                  tick of computation/transport delay + actuator.delay_ticks) -> force F_k held over
                  [t_k, t_k+1) (lag, rate limit, range; SAFE: locked retractor + load limiter)
    2. sensors    sample the plant state at t_k: encoder on ticks k % 2 == 0 (BeltEncoder cycle),
                  accelerometer on ticks k % 10 == 0 (CrashSensor cycle), both delivered to step k
    3. core k     accel sample -> crash-detection counter; observer step with
                  u_k = [f_held of step k-1-delay_ticks, last a_veh sample] and the encoder sample if
                  fresh; state machine update (detection fires in this step: trigger tick = k);
                  controller (ACTIVE) with n = k - trigger_tick; the command is sent on ticks
                  k % 2 == 0 (ActuatorCmd cycle) and becomes f_held
    4. plant      Stepper from t_k to t_k+1 with F_k (vehicle acceleration linear in between)

Trace row k holds the plant at t_k (row 0: equilibrium) and the core's values of step k
(``a_chest_est_mps2``, ``a_ref_mps2``, ``f_cmd_n``, ``state``); ``f_belt_n`` row k+1 is F_k (row 0:
the pretension), as in ``sim.simulate``. The actuator status (force, fault) is taken as always
present and healthy unless a fault is injected.

Reference timing: the firmware starts the reference at the detection tick; the design's profile was
computed from the expected detection time (``sim.design.design_file.detection_tick``), so both
agree unless sensor noise moves detection by a sample.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np

from rt.config import load_design
from rt.controller import Controller
from rt.observer import Observer
from rt.state_machine import ACTIVE, FAULT_ESTIMATE, INIT, SAFE, STANDBY, StateMachine
from sim.actuator import Actuator
from sim.errors import InputError
from sim.model.plant import IDX, DesignModel, Stepper
from sim.pulses import Pulse
from sim.sensors import FRAME_CYCLE_TICKS, Accelerometer, Encoder
from sim.simulate import make_trace
from sim.trace import Trace

CMD_CYCLE_TICKS = FRAME_CYCLE_TICKS["ActuatorCmd"]
#: load-limiter levels searched for the best passive belt: 2-10 kN in 0.5 kN steps
PASSIVE_LEVELS_N = tuple(2000.0 + 500.0 * i for i in range(17))
_FAULT_KEYS = {"fault_at_s", "fault_bits", "encoder_lost_from_s"}


def _check_faults(faults: dict | None) -> dict:
    faults = dict(faults or {})
    unknown = sorted(set(faults) - _FAULT_KEYS)
    if unknown:
        raise InputError(f"unknown fault key '{unknown[0]}' (expected {', '.join(sorted(_FAULT_KEYS))})")
    return faults


FEEDBACKS = ("estimate", "true")


def run_closed_loop(pulse: Pulse, design: dict, *, plant: DesignModel | None = None, seed: int = 1,
                    faults: dict | None = None, feedback: str = "estimate") -> Trace:
    """Closed-loop crash run (module docstring for the timeline).

    Parameters
    ----------
    pulse : Pulse
        Vehicle acceleration on the 100 us grid.
    design : dict
        ``design.json`` content (checked by ``rt.config.load_design``).
    plant : DesignModel, optional
    seed : int
        Accelerometer-noise seed.
    faults : dict, optional
        ``fault_at_s`` + ``fault_bits``: raise these fault bits in the core from that time on;
        ``encoder_lost_from_s``: no encoder samples from that time on (the core's timeout fires).
    feedback : {"estimate", "true"}
        What the controller integrates: the observer's estimate (the firmware), or the plant's TRUE
        chest acceleration at t_k (a diagnosis: it separates what the observer costs from what the
        controller can do at all). The observer runs and is recorded either way.

    Returns
    -------
    Trace
        With extra columns ``a_chest_est_mps2``, ``a_ref_mps2``, ``f_cmd_n``, ``state``,
        ``deflection_est_m``.
    """
    faults = _check_faults(faults)
    if feedback not in FEEDBACKS:
        raise InputError(f"feedback must be one of {', '.join(FEEDBACKS)}, got {feedback!r}")
    use_true = feedback == "true"
    des = load_design(design)
    ts = des.ts_s
    if abs(pulse.dt_s - ts) > 1e-12:
        raise InputError(f"pulse {pulse.name!r} has step {pulse.dt_s} s; the closed loop runs at {ts} s")
    plant = plant if plant is not None else DesignModel()
    eq = plant.equilibrium()
    c, s = des.controller, des.sensors
    enc = Encoder(s.encoder_resolution_m, s.encoder_period_ticks)
    acc = Accelerometer(s.accel_noise_mps2, s.accel_period_ticks, seed=seed)
    act = Actuator(bandwidth_hz=des.actuator.bandwidth_hz, f_rate_max_n_per_s=c.f_rate_max_n_per_s,
                   f_max_n=c.f_max_n, f_min_n=c.f_min_n, f_fallback_n=c.f_fallback_n,
                   delay_ticks=des.actuator.delay_ticks, ts_s=ts, f0_n=c.f_pretension_n)
    stepper = Stepper(plant, dt_s=ts)
    obs, ctrl, sm = Observer(des), Controller(des), StateMachine(des)
    f_pre, f_fb = c.f_pretension_n, c.f_fallback_n
    sm.activate(0)
    obs.reset(f_pre)
    ctrl.reset(f_pre)
    nd = 1 + des.actuator.delay_ticks
    f_hist = deque([f_pre] * nd)  # f_held of the last nd steps, oldest first
    f_held, mode_held, f_cmd = f_pre, STANDBY, f_pre
    a_last = 0.0
    t_fault = faults.get("fault_at_s", math.inf)
    bits = int(faults.get("fault_bits", 0))
    t_enc_lost = faults.get("encoder_lost_from_s", math.inf)

    a = pulse.a_mps2
    n = len(a) - 1
    xs = np.zeros((n + 1, len(stepper.x)))
    fb = np.zeros(n + 1)
    ach = np.zeros(n + 1)
    est = np.zeros((n + 1, 2))
    aref = np.zeros(n + 1)
    fcmd = np.zeros(n + 1)
    state = np.zeros(n + 1)
    xs[0], fb[0] = stepper.x, eq.f_belt_n
    ach[0] = plant.chest_accel(eq.x, plant.xdot(eq.x, eq.f_belt_n, float(a[0])), float(a[0]))
    i_xs = IDX["x_s"]
    x_s0 = eq.x[i_xs]
    for k in range(n + 1):
        mode_p, f_in = act.step(stepper) if k < n else (0, 0.0)
        # sensors at t_k
        y = enc.step(k, float(stepper.x[i_xs] - x_s0)) if k * ts < t_enc_lost else None
        a_s = acc.step(k, float(a[k]))
        # core step k
        if a_s is not None:
            a_last = a_s
            sm.accel_sample(a_s)
            sm.last_accel_tick = k
        fresh = y is not None
        if fresh:
            sm.last_encoder_tick = k
        sm.last_actuator_tick = k
        events = 0 if obs.step(fresh, y if fresh else 0.0, f_hist[0], a_last) else FAULT_ESTIMATE
        if k * ts >= t_fault:
            events |= bits
        prev = sm.state
        st = sm.update(k, events)
        if st == ACTIVE:
            if prev != ACTIVE:
                ctrl.reset(f_cmd)
            f_cmd = ctrl.step(k - sm.trigger_tick, float(ach[k]) if use_true else obs.a_chest_mps2)
        else:
            f_cmd = f_pre if st == STANDBY else (f_fb if st == SAFE else 0.0)
        if k % CMD_CYCLE_TICKS == 0:
            f_held, mode_held = (f_cmd if st != INIT else 0.0), st
            act.command(mode_held, f_held)
        f_hist.append(f_held)
        f_hist.popleft()
        est[k] = obs.a_chest_mps2, obs.deflection_m
        aref[k] = ctrl.a_ref_mps2 if st == ACTIVE else 0.0
        fcmd[k] = f_cmd
        state[k] = st
        if k == n:
            break
        # plant over [t_k, t_k+1)
        f_out = stepper.step(k * ts, mode_p, f_in, float(a[k]), float(a[k + 1]))
        if not math.isfinite(f_out):
            raise FloatingPointError(f"plant integration failed at t = {(k + 1) * ts:.4f} s")
        act.after_step(f_out)
        xs[k + 1] = stepper.x
        fb[k + 1] = f_out
        xd = plant.xdot(stepper.x, f_out, float(a[k + 1]))
        ach[k + 1] = plant.chest_accel(stepper.x, xd, float(a[k + 1]))
    tr = make_trace(plant, pulse.t_s, a, xs, ach, fb,
                    meta={"model": "nonlinear", "restraint": "controlled", "pulse": pulse.name,
                          "design_hash": des.hash, "seed": seed, "k_n_per_mps": c.k_n_per_mps,
                          "kp_n_per_mps2": c.kp_n_per_mps2,
                          "feedback": feedback})
    tr.extra.update({"a_chest_est_mps2": est[:, 0], "a_ref_mps2": aref, "f_cmd_n": fcmd, "state": state,
                     "deflection_est_m": est[:, 1]})
    return tr


def plot_fig4(trace: Trace, path: str | Path) -> None:
    """A figure like the paper's Fig. 4: a_veh and a_ref; belt force; a_chest true, estimated and
    reference; belt pay-out. Written as PNG to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.metrics import G0

    t = trace.time_s * 1e3
    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    ax[0].plot(t, trace.a_veh_mps2 / G0, "r--", label="a_veh")
    if "a_ref_mps2" in trace.extra:
        ax[0].plot(t, trace.extra["a_ref_mps2"] / G0, "b", label="a_ref")
    ax[0].set_ylabel("accel [g]")
    ax[1].plot(t, trace.f_belt_n / 1e3, label="F_belt")
    if "f_cmd_n" in trace.extra:
        ax[1].plot(t, trace.extra["f_cmd_n"] / 1e3, ":", label="F_cmd")
    ax[1].set_ylabel("belt force [kN]")
    ax[2].plot(t, trace.a_chest_mps2 / G0, label="a_chest (plant)")
    for key, style in (("a_chest_est_mps2", ":"), ("a_ref_mps2", "--")):
        if key in trace.extra:
            ax[2].plot(t, trace.extra[key] / G0, style, label=key.replace("_mps2", ""))
    ax[2].set_ylabel("chest accel [g]")
    ax[3].plot(t, trace.x_belt_m * 1e3)
    ax[3].set_ylabel("x_belt [mm]")
    ax[3].set_xlabel("time [ms]")
    for a in ax:
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def observe_trace(trace: Trace, design: dict, *, seed: int = 1) -> np.ndarray:
    """Run the firmware observer alone on a recorded run (e.g. a passive belt), with the sensor models.

    The force input is the force the plant held (trace ``f_belt_n`` row k+1 over [t_k, t_k+1)),
    turned into the command that the design model's actuator lag maps onto exactly that force
    (``c_k = (F_k - alpha F_{k-1}) / (1 - alpha)``): a measured-force observer on the same gains.

    Returns
    -------
    ndarray (n, 2)
        Estimates [a_chest m/s^2, chest deflection m] per trace row.
    """
    des = load_design(design)
    ts = des.ts_s
    alpha = math.exp(-2.0 * math.pi * des.actuator.bandwidth_hz * ts)
    s = des.sensors
    enc = Encoder(s.encoder_resolution_m, s.encoder_period_ticks)
    acc = Accelerometer(s.accel_noise_mps2, s.accel_period_ticks, seed=seed)
    obs = Observer(des)
    f = trace.f_belt_n
    obs.reset(f[0])
    n = len(trace.time_s)
    out = np.zeros((n, 2))
    a_last = 0.0
    f_prev = f[0]
    for k in range(n):
        f_k = f[k + 1] if k + 1 < n else f[k]
        c_k = (f_k - alpha * f_prev) / (1.0 - alpha)
        f_prev = f_k
        y = enc.step(k, float(trace.x_belt_m[k]))
        a_s = acc.step(k, float(trace.a_veh_mps2[k]))
        if a_s is not None:
            a_last = a_s
        obs.step(y is not None, y if y is not None else 0.0, c_k, a_last)
        out[k] = obs.a_chest_mps2, obs.deflection_m
    return out


def estimation_error(true_mps2: np.ndarray, est_mps2: np.ndarray, t_s: np.ndarray,
                     te_s: float) -> tuple[float, float]:
    """Infinity norm and RMSE (m/s^2) of ``est - true`` over the rows with ``0 <= t <= te_s``."""
    sel = t_s <= te_s + 1e-9
    e = np.asarray(est_mps2)[sel] - np.asarray(true_mps2)[sel]
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e)))


def best_passive_belt(pulse: Pulse, plant: DesignModel | None = None, *, s0_m: float = 0.2,
                      levels_n: tuple[float, ...] = PASSIVE_LEVELS_N):
    """The passive belt to beat: the load-limiter level (no pretensioner) with the lowest chest a3ms
    among those keeping the chest excursion <= ``s0_m``; the stiffest level if none does.

    Returns
    -------
    (float, Trace, dict)
        Level (N), its run and its ``sim.metrics.injury_summary``.
    """
    from sim.metrics import injury_summary
    from sim.restraint import Passive
    from sim.simulate import simulate

    plant = plant if plant is not None else DesignModel()
    runs = []
    for ll in levels_n:
        tr = simulate(pulse, Passive(load_limit_n=float(ll)), plant=plant)
        s = injury_summary(tr.time_s, tr.a_chest_mps2, tr.chest_deflection_m, tr.chest_excursion_m,
                           tr.x_belt_m, tr.f_belt_n)
        runs.append((float(ll), tr, s))
    ok = [r for r in runs if r[2]["chest_excursion_max_m"] <= s0_m]
    return min(ok, key=lambda r: r[2]["chest_a3ms_g"]) if ok else runs[-1]
