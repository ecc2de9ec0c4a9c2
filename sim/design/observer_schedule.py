"""A gain-scheduled Kalman observer over local linearizations along the crash: a design-time reference.

The firmware's observer (``rt.observer``, designed in ``sim.design.observer``) is one steady-state
Kalman filter on the design model linearized about the pre-crash equilibrium. In a severe crash the
occupant moves far from that point (the belt geometry, the contacts and the chest's output map change),
and the filter reads the chest acceleration 30-45 m/s^2 wrong and the excursion 20-60 mm long (issue
22). This module measures what scheduling the filter over several linearizations would give, before
any of it goes into ``rt``:

* **Points.** The one design runs in the closed loop on each of the study's training pulses
  (:data:`SCHEDULE_PULSES`); on each, the states where the chest excursion first
  reaches ``k / per_pulse`` of its peak (k = 1 .. per_pulse) are points, beside the equilibrium.
* **Local models.** At a point ``(x_p, u_p)`` (``u = [belt force N, vehicle acceleration m/s^2]``) the
  design model's state derivative is linearized by central differences (steps ``h_x`` in the state,
  1 N and 0.01 m/s^2 in the inputs: truncation ``O(h^2)``, rounding about ``eps |f| / h``, both far below
  the filter's own errors) and kept with its drift ``f(x_p, u_p)``, which is not zero away from the
  equilibrium: ``dx/dt = f_p + A (x - x_p) + B (u - u_p)``, discretized over one tick with its input and
  drift held (the exponential of the augmented matrix, ``sim.common.exact_linalg.expm``: the same bits
  on every CPU). The chest acceleration's output map is linearized the same way; the deflection is a
  state (exact), the excursion is the equilibrium's linear row (``sim.model.linear``), as the firmware
  has it.
* **Gains.** Each point has its own steady-state gain: the filter DARE of its model lifted to the
  encoder period, with the noise of ``sim.design.observer.NoiseModel`` (``sim.design.observer.lift``,
  ``sim.common.exact_linalg.dare``), as the firmware's one gain is made.
* **Schedule.** Each tick the filter predicts with the point nearest to its own excursion estimate and
  the belt force it is given: distance ``|s - s_p| / s_scale_m + |F - F_p| / f_scale_n`` (20 mm of
  excursion weigh as 500 N: a first choice, not tuned).

:func:`replay` runs a filter on a closed-loop trace with a stated sensing (:class:`Sensing`): the
pay-out quantized to the encoder's step every encoder period, the vehicle acceleration sampled every
crash-sensor period with its noise and held, and the belt force as the load cell reports it in
ActuatorStatus (every 1 ms, one tick old, held). The encoder's frame age is not modelled (the
firmware's filter carries it as delay states); both filters of a comparison get the same sensing.
``benchmarks/bench_observer_schedule.py`` prints the comparison; docs/ARCHITECTURE.md ("A scheduled
observer") holds its figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rt.enums import TICK_S
from sim.common.exact_linalg import dare, expm, matmul
from sim.design.observer import NoiseModel, filter_gain, input_noise, lift
from sim.design.settings import TRAINING_PULSES
from sim.model.linear import linearize
from sim.model.plant import IDX, NX

__all__ = ["SCHEDULE_PULSES", "LocalModel", "ScheduledObserver", "Sensing", "estimate_errors", "local_model",
           "replay", "schedule_points"]

#: the training pulses the schedule's points come from: the five the study was measured on
#: (docs/ARCHITECTURE.md, "A scheduled observer"); the six that ``TRAINING_PULSES`` gained later, for
#: the tuning's count of pulses that meet the goals, are not in it
SCHEDULE_PULSES = TRAINING_PULSES[:5]

#: the state of the spool (the pay-out is this state less its equilibrium) and of the sternum
I_SPOOL, I_STERNUM = IDX["x_s"], IDX["s_st"]


@dataclass(frozen=True)
class LocalModel:
    """The design model about one point, over one tick (SI units).

    Attributes
    ----------
    x_p : ndarray (28,)
        The point's state.
    u_p : ndarray (2,)
        Its inputs [belt force N, vehicle acceleration m/s^2].
    phi, gam, drift : ndarray (28, 28), (28, 2), (28,)
        ``x(k+1) = x_p + phi (x(k) - x_p) + gam (u(k) - u_p) + drift`` (drift: the point's own motion
        over the tick; zero at the equilibrium).
    a_chest_mps2, c_a, d_a : float, ndarray (28,), ndarray (2,)
        The chest acceleration at the point and its gradients in the state and the inputs.
    s_m, f_n : float
        The point's excursion (the equilibrium's linear row) and belt force: where it is scheduled.
    gain : ndarray (28,)
        Its steady-state filter gain for the pay-out (m per m).
    """

    x_p: np.ndarray
    u_p: np.ndarray
    phi: np.ndarray
    gam: np.ndarray
    drift: np.ndarray
    a_chest_mps2: float
    c_a: np.ndarray
    d_a: np.ndarray
    s_m: float
    f_n: float
    gain: np.ndarray


def _chest(plant, x, f, a) -> float:
    return plant.chest_accel(x, plant.xdot(x, f, a), a)


def local_model(plant, x_p, f_n: float, a_mps2: float, *, noise: NoiseModel | None = None,
                period_ticks: int = 2, h_x: float = 1e-6, lin=None) -> LocalModel:
    """The local model of ``plant`` (``sim.model.plant.DesignModel``) at state ``x_p`` and inputs
    ``(f_n, a_mps2)``, with its filter gain (module docstring); ``lin``: the plant's
    ``sim.model.linear.linearize`` when the caller has it."""
    noise = noise if noise is not None else NoiseModel()
    lin = lin if lin is not None else linearize(plant)
    x_p = np.asarray(x_p, dtype=float)
    A, c_a = np.zeros((NX, NX)), np.zeros(NX)
    for i in range(NX):
        dx = np.zeros(NX)
        dx[i] = h_x
        A[:, i] = (plant.xdot(x_p + dx, f_n, a_mps2) - plant.xdot(x_p - dx, f_n, a_mps2)) / (2 * h_x)
        c_a[i] = (_chest(plant, x_p + dx, f_n, a_mps2) - _chest(plant, x_p - dx, f_n, a_mps2)) / (2 * h_x)
    def d_inputs(fun):  # central differences in the force (1 N) and the vehicle acceleration (0.01 m/s^2)
        return [(fun(x_p, f_n + 1.0, a_mps2) - fun(x_p, f_n - 1.0, a_mps2)) / 2.0,
                (fun(x_p, f_n, a_mps2 + 1e-2) - fun(x_p, f_n, a_mps2 - 1e-2)) / 2e-2]

    B = np.stack(d_inputs(plant.xdot), 1)
    d_a = np.array(d_inputs(lambda x, f, a: _chest(plant, x, f, a)))
    aug = np.zeros((NX + 3, NX + 3))  # [x - x_p; u - u_p; 1]: input and drift held over the tick
    aug[:NX, :NX] = A * TICK_S
    aug[:NX, NX:NX + 2] = B * TICK_S
    aug[:NX, NX + 2] = plant.xdot(x_p, f_n, a_mps2) * TICK_S
    e = expm(aug)
    phi, gam, drift = e[:NX, :NX], e[:NX, NX:NX + 2], e[:NX, NX + 2]
    q = noise.encoder_resolution_m
    Ap, Qp = lift(phi, input_noise(gam[:, 1], gam[:, 0], noise), period_ticks)  # the force measured: no lag
    C = np.zeros((1, NX))
    C[0, I_SPOOL] = 1.0
    Rs = noise.r_m2 / q ** 2  # the measurement in encoder counts: R of order one (as sim.design.observer)
    P = dare(Ap.T, (C / q).T, Qp, np.array([[Rs]]))
    gain = filter_gain(0.5 * (P + P.T), C / q, Rs)[:, 0] / q
    return LocalModel(x_p=x_p.copy(), u_p=np.array([f_n, a_mps2]), phi=phi, gam=gam, drift=drift,
                      a_chest_mps2=_chest(plant, x_p, f_n, a_mps2), c_a=c_a, d_a=d_a,
                      s_m=float(matmul(lin.C[3][None, :], (x_p - lin.x_eq)[:, None])[0, 0]),
                      f_n=float(f_n), gain=gain)


def schedule_points(plant, design: dict, pulses, *, per_pulse: int = 8,
                    noise: NoiseModel | None = None) -> list[LocalModel]:
    """The equilibrium's local model, then ``per_pulse`` per pulse of ``pulses``
    (``sim.crash.pulses.Pulse``) along the closed loop of ``design`` on ``plant`` (module docstring)."""
    from sim.loop.closed_loop import run_closed_loop

    lm = linearize(plant)
    models = [local_model(plant, lm.x_eq, float(lm.u_eq[0]), 0.0, noise=noise, lin=lm)]
    for pulse in pulses:
        tr = run_closed_loop(pulse, design, plant=plant)
        s = tr.chest_excursion_m
        k_peak = int(np.argmax(s[: int(round(pulse.te_s / tr.dt_s))]))
        for level in np.arange(1, per_pulse + 1) / per_pulse * s[k_peak]:
            k = int(np.argmax(s[: k_peak + 1] >= level))
            models.append(local_model(plant, tr.states[k], float(tr.f_belt_n[k]), float(tr.a_veh_mps2[k]),
                                      noise=noise, lin=lm))
    return models


class ScheduledObserver:
    """The filter of :class:`LocalModel` s, scheduled on its excursion estimate and the belt force.

    With one model (the equilibrium's) it is the steady-state filter on the equilibrium's linear model.

    Parameters
    ----------
    models : list of LocalModel
    s_row : ndarray (28,)
        The excursion's linear row (``sim.model.linear.LinearModel.C[3]``) about ``x_eq``.
    x_eq : ndarray (28,)
        The equilibrium, where the filter starts.
    s_scale_m, f_scale_n : float
        The schedule's distance (module docstring).
    """

    def __init__(self, models, s_row, x_eq, *, s_scale_m: float = 0.02, f_scale_n: float = 500.0):
        self.models = list(models)
        self.x = np.array(x_eq, dtype=float)
        self._s_row, self._x_eq = np.asarray(s_row, dtype=float), np.asarray(x_eq, dtype=float)
        self._s = np.array([m.s_m for m in self.models])
        self._f = np.array([m.f_n for m in self.models])
        self._scale = (s_scale_m, f_scale_n)

    def step(self, fresh: bool, payout_m: float, f_n: float, a_mps2: float) -> tuple[float, float, float]:
        """One tick: correct with ``payout_m`` (the spool state's reading) if ``fresh``, read the outputs,
        predict to the next tick; returns (a_chest m/s^2, deflection m, excursion m) of this tick."""
        s = float(self._s_row @ (self.x - self._x_eq))
        dist = np.abs(self._s - s) / self._scale[0] + np.abs(self._f - f_n) / self._scale[1]
        m = self.models[int(np.argmin(dist))]
        if fresh:
            self.x = self.x + m.gain * (payout_m - self.x[I_SPOOL])
        u = np.array([f_n, a_mps2]) - m.u_p
        a = m.a_chest_mps2 + float(m.c_a @ (self.x - m.x_p)) + float(m.d_a @ u)
        deflection = float(self._x_eq[I_STERNUM] - self.x[I_STERNUM])
        excursion = float(self._s_row @ (self.x - self._x_eq))
        self.x = m.x_p + m.phi @ (self.x - m.x_p) + m.gam @ u + m.drift
        return a, deflection, excursion


@dataclass(frozen=True)
class Sensing:
    """What :func:`replay` gives a filter (module docstring): the encoder's step (m) and period, the
    crash sensor's period and noise, the load cell's period and age (ticks)."""

    encoder_q_m: float = 1e-5
    encoder_period_ticks: int = 2
    accel_period_ticks: int = 10
    accel_noise_mps2: float = 1.0
    force_period_ticks: int = 10
    force_age_ticks: int = 1
    seed: int = 1


def replay(trace, models, plant, sensing: Sensing | None = None, **schedule) -> dict:
    """Run a :class:`ScheduledObserver` of ``models`` over a closed-loop ``trace``
    (``sim.crash.trace.Trace`` with ``states``) with ``sensing``; the estimates per tick
    (``a_chest_mps2``, ``deflection_m``, ``excursion_m``)."""
    sensing = sensing if sensing is not None else Sensing()
    lm = linearize(plant)
    obs = ScheduledObserver(models, lm.C[3], lm.x_eq, **schedule)
    rng = np.random.default_rng(sensing.seed)
    n = len(trace.f_belt_n)
    out = np.zeros((n, 3))
    f_held, a_held = float(trace.f_belt_n[0]), 0.0
    q, x_s = sensing.encoder_q_m, trace.states[:, I_SPOOL]
    for k in range(n):
        if k % sensing.force_period_ticks == sensing.force_age_ticks % sensing.force_period_ticks:
            f_held = float(trace.f_belt_n[max(k - sensing.force_age_ticks, 0)])
        if k % sensing.accel_period_ticks == 0:
            a_held = float(trace.a_veh_mps2[k]) + sensing.accel_noise_mps2 * float(rng.standard_normal())
        fresh = k > 0 and k % sensing.encoder_period_ticks == 0
        y = lm.x_eq[I_SPOOL] + np.round((x_s[k] - lm.x_eq[I_SPOOL]) / q) * q
        out[k] = obs.step(fresh, float(y), f_held, a_held)
    return {"a_chest_mps2": out[:, 0], "deflection_m": out[:, 1], "excursion_m": out[:, 2]}


def estimate_errors(a_chest_mps2, deflection_m, excursion_m, trace, te: int) -> tuple:
    """An estimate's errors against ``trace``'s truth over its first ``te`` ticks.

    Parameters
    ----------
    a_chest_mps2, deflection_m : array_like
        The estimated chest acceleration (m/s^2) and chest deflection (m) per tick; NaN ticks (the
        firmware's estimate before it runs) are left out.
    excursion_m : array_like or None
        The estimated excursion (m) per tick, or None where there is none.
    trace : sim.crash.trace.Trace
        The run the estimate is of.
    te : int
        Ticks compared (the paper's ``[0, te]``).

    Returns
    -------
    tuple
        ``(|e_a|inf, RMSE e_a)`` in m/s^2, ``max |e_d|`` in mm, and the excursion error's
        ``(min, max)`` in mm (None without an excursion estimate).
    """
    e = (np.asarray(a_chest_mps2) - trace.a_chest_mps2)[:te]
    ed = (np.asarray(deflection_m) - trace.chest_deflection_m)[:te]
    es = None if excursion_m is None else 1e3 * (np.asarray(excursion_m) - trace.chest_excursion_m)[:te]
    return (float(np.nanmax(np.abs(e))), float(np.sqrt(np.nanmean(e * e))),
            1e3 * float(np.nanmax(np.abs(ed))), None if es is None else (float(es.min()), float(es.max())))
