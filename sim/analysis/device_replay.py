"""A force history commanded through a belt actuator a car could carry: how fair the force bound is.

The force bound (``sim.analysis.force_bound``) searches the force held at the retractor within the
device's range and rate, but not within the rest of its envelope: an electric motor's power and
speed while reeling in, the brake's one-way action, the lag, the pretensioner's stroke
(``sim.devices.actuator_kinds``). :func:`replay_on_device` commands the bound's force history, from the
tick the bound may act on, through the device model the closed loop runs (``sim.devices.actuator``),
with the pretensioner fired at that tick as the firmware fires it on detection (without the
firmware's transport delay of two ticks, which the bound leaves out too). Its result is a run
the device CAN give: where it also keeps the space and the deflection limit, the best the device
allows within them lies between the bound (a relaxation, searched locally) and the replay, and where
the two are close the bound is fair to the device.
"""

from __future__ import annotations

import math

import numpy as np

from rt.enums import TICK_S
from rt.errors import InputError
from sim.crash.pulses import Pulse
from sim.crash.simulate import make_trace
from sim.crash.trace import Trace
from sim.devices.actuator import ACTIVE, STANDBY, make_actuator
from sim.devices.actuator_kinds import ActuatorSpec
from sim.loop.frame_loop import chest_accel_history
from sim.model.plant import DesignModel, Stepper

__all__ = ["replay_on_device"]


def replay_on_device(pulse: Pulse, plant: DesignModel, actuator: ActuatorSpec, time_s, f_cmd_n,
                     t_start_s: float) -> Trace:
    """Run ``pulse`` with the force history ``(time_s, f_cmd_n)`` as the device's command.

    Parameters
    ----------
    pulse : Pulse
        Its step must be the core's tick (100 us), as the closed loop's.
    plant : DesignModel
    actuator : ActuatorSpec
        The device (any kind; ``ideal`` is the paper's source with its lag and rate limit).
    time_s, f_cmd_n : array_like
        The commanded force (N) over pulse time (s), linear between samples, held outside them.
    t_start_s : float
        Pulse time of the first commanded tick (s): before it the device holds the standby force (the
        plant's pretension) in STANDBY; from it ACTIVE, aiming over each tick at the history's force
        at the tick's start (as ``--restraint open-loop:`` holds it), and the pretensioner (of a kind
        that has one) fired at it. As the force bound, this leaves out the firmware's transport:
        its command reaches the device ``1 + delay_ticks`` ticks after it detects (two ticks in the
        shipped design), a controller's latency.

    Returns
    -------
    Trace
        As ``sim.crash.simulate.simulate`` gives one; ``meta["device"]`` is the actuator's label,
        ``meta["pyro_fired_s"]`` when its pretensioner fired (None: none).

    Raises
    ------
    InputError
        A pulse step other than the tick, a force history that is not finite and time-increasing, or
        a start outside the pulse. A run the integrator cannot carry is not an error: its rows are
        NaN from the failed tick's end on, as the plant node reports such a run.
    """
    t_cmd, f_cmd = np.asarray(time_s, dtype=float), np.asarray(f_cmd_n, dtype=float)
    if abs(pulse.dt_s - TICK_S) > 1e-12:
        raise InputError(f"device replay: the pulse step {pulse.dt_s:g} s is not the tick {TICK_S:g} s")
    if t_cmd.shape != f_cmd.shape or t_cmd.ndim != 1 or len(t_cmd) < 2 or not (
            np.all(np.isfinite(t_cmd)) and np.all(np.isfinite(f_cmd)) and np.all(np.diff(t_cmd) > 0)):
        raise InputError("device replay: the force history needs >= 2 finite samples, time increasing")
    t = np.asarray(pulse.t_s, dtype=float)
    if not (math.isfinite(t_start_s) and t[0] <= t_start_s < t[-1]):
        raise InputError(f"device replay: t_start_s {t_start_s!r} lies outside the pulse "
                         f"[{t[0]:g}, {t[-1]:g}] s")
    a = np.asarray(pulse.a_mps2, dtype=float)
    n = len(a) - 1
    tick_start = int(math.ceil((t_start_s - t[0]) / TICK_S - 1e-9))
    stepper = Stepper(plant)
    eq = plant.equilibrium()
    f_standby = float(eq.f_belt_n)
    act = make_actuator(actuator, f_fallback_n=min(max(f_standby, actuator.f_min_n), actuator.f_max_n),
                        delay_ticks=0, ts_s=TICK_S, f0_n=f_standby, f_start_n=f_standby)
    # over [t_k, t_k+1) the device aims at the history's force at t_k, as an open-loop run holds it
    # (sim.crash.restraint.OpenLoop.on_grid): the command and the tick it acts in are one here
    f_cmd_k = np.interp(t[:-1], t_cmd, f_cmd)
    states = np.full((n + 1, len(stepper.x)), np.nan)
    f_belt = np.full(n + 1, np.nan)
    states[0], f_belt[0] = stepper.x, f_standby
    last = n  # the last row with a state: a failed tick leaves NaN from its end on
    for k in range(n):
        if k >= tick_start:
            act.command(ACTIVE, float(f_cmd_k[k]), True)
        else:
            act.command(STANDBY, f_standby)
        f = act.tick(stepper, k * TICK_S, float(a[k]), float(a[k + 1]))
        if not math.isfinite(f):
            last = k
            break
        states[k + 1], f_belt[k + 1] = stepper.x, f
    a_chest = np.full(n + 1, np.nan)
    good = slice(0, last + 1)
    a_chest[good] = chest_accel_history(plant, {"states": states[good], "f_belt_n": f_belt[good],
                                                "a_veh_mps2": a[good], "time_s": t[good]})
    fired = act.fired_at_s  # on the ticks' clock, which starts at the pulse's first sample
    meta = {"model": "nonlinear", "restraint": f"device:{actuator.label}", "pulse": pulse.name,
            "device": actuator.label, "pyro_fired_s": None if fired is None else float(t[0]) + fired}
    return make_trace(plant, t, a, states, a_chest, f_belt, meta=meta)
