"""Steady-state Kalman observer of chest acceleration and deflection from the belt pay-out.

Design model (deviations from the pre-crash equilibrium, tick ``ts = 100 us``): the 28-state ZOH
discretization of ``sim.model.linear`` plus ONE actuator state, ``F_prev`` = the belt force held over the
previous tick, plus (optionally, ``NoiseModel.sigma_bias_m > 0``) ONE pay-out bias state ``b``.
The actuator is the per-tick first-order lag of ``sim.devices.actuator``
(``F_k = alpha F_{k-1} + (1 - alpha) c_k``), so with the core's input ``u_k = [c_k, a_k]`` (``c_k``:
the force command that reaches the actuator at tick k, ``a_k``: the latest vehicle-acceleration
sample)::

    x_p(k+1)    = Ad x_p(k) + Bf F_k + Ba a_k          F_k = alpha F_prev(k) + (1 - alpha) c_k
    F_prev(k+1) = F_k
    b(k+1)      = b(k) + w_b                                                (random walk)
    y_k         = x_belt(t_k) = C_x x_p(k) + b(k)                           (no feed-through)
    z_k         = [a_chest(t_k-), deflection(t_k)]
                = [C_a x_p(k) + D_af F_prev(k) + D_aa a_k,  C_d x_p(k)]     (b does not enter z)

Measurement age (``age`` = ``sensors.encoder_age_ticks``, the BeltEncoder frame's WCRT in whole
ticks, ``sim.design.schedule``): the sample the core takes at tick k was taken at tick k - age. The
model carries it as ``age`` output-delay states after ``F_prev``, so the Kalman gain is designed for
the measurement the core actually gets, and the core, the C step and the loop analysis stay
generic in nx::

    d_1(k+1) = C_x x_p(k),   d_i(k+1) = d_{i-1}(k),   y_k = d_age(k) + b(k)    (age >= 1)

The delay states are part of the plant side of the loop too (the transport is), enter neither z nor
the excursion rows, and get no process noise (the regularization ``eps`` only).

Why the bias state: the belt path length is second order in the pose (the shoulder and lap segments
swing through large angles), so at crash severity the LTI model's pay-out misses the nonlinear
plant's by 40-50 mm for the same inputs while its chest acceleration stays within 11-16 m/s^2.
Without ``b`` the measurement update has to explain that pay-out error with the dynamic states and
spreads it into the chest estimate (|e|_inf 26-35 m/s^2 on passive runs); with ``b`` the pay-out
error goes into the bias (an output-disturbance model, as in offset-free estimation) and the passive
estimates meet the paper's bounds (tests/test_observer.py). What that means: with
``sigma_bias_m = 1e-3`` the bias takes 99.9 % of each innovation, and an innovation of 1 m moves the
chest estimate by 46 m/s^2 instead of -2380 m/s^2 without the bias. The estimate is then close to
the LTI model run on the known inputs (the force and the vehicle-acceleration samples), whose chest
acceleration is good to 11-16 m/s^2 on these runs while its pay-out is 40-50 mm off: at crash
severity the measurement, read through the LTI model, tells less about the chest than the inputs
do. The encoder keeps the bias current and still corrects fast deviations. The bias is observable: the
plant is asymptotically stable, so at low frequency its pay-out is fixed by the known inputs.
The state is part of the OBSERVER only; the plant side of the loop analysis
(``ObserverModel.plant``) has none.

Where it is on: in the 95th male's one design (``sim.design.settings.OCCUPANT_TUNING``), whose force
plan reads the predicted excursion from the state: with the bias state the pay-out's model error goes
into the bias instead of the excursion, and the plan meets every goal on more training pulses
(docs/ARCHITECTURE.md, "The pay-out bias state in the firmware"). Why it is off for the ride-down
plan tracked by the PI controller (the 5th's and 50th's one designs and every per-pulse design): in
the CLOSED loop it does not help the controller. With
``sigma_bias_m = 1e-3`` the chest estimate in the controlled runs improves (|e|_inf 20-27 instead of
29-32 m/s^2 on fw50/ncap56, measured with the pure integral controller) but the a3ms reductions fall
(ncap56 -15.9 % instead of -19.6 %, fw50 -12.8 % instead of -16.3 %, same K and Kp): the plain
observer's estimate overstates the chest deceleration in the controlled runs, which makes the loop
pull less; a loop fed the TRUE chest acceleration reaches only -14.4 % on ncap56
(``run_closed_loop(feedback="true")``). And the K rule is erratic on the bias observer's loop
(K = 1.0e3, 6.4e3, 7.9e3 N/(m/s) for sigma_bias_m = 1e-4, 3e-4, 1e-3), whose GM falls off a cliff
near the largest K, where the nonlinear plant overshoots (a3ms +7 to +17 %); so a bias design takes
K and Kp from the plain observer's loop and stores the margins of its own (``design_file.control_design``).
Use the bias for estimation too (``activebelt design --payout-bias-m 1e-3``): passive crash runs,
injury prediction.

``a_chest(t_k-)`` is the accelerometer reading at t_k with the force of the tick that just ended,
the value ``sim.crash.simulate`` puts in trace row k (the belt force enters the chest acceleration directly,
so the value jumps with the force at a tick). ``bandwidth_hz=inf`` (``alpha = 0``) gives the model
for a MEASURED force input (``c_k`` = the force held over tick k), used on passive runs.

Noise model (per tick, discrete):

* process: the vehicle-acceleration input is known only through a noisy sample held for
  ``accel_period_ticks``; its error ``w_a`` (white, std ``sigma_a``) enters through the a_veh column
  of B. The force input has an error ``w_f`` (std ``sigma_f``: actuator force tracking) through
  the force column. A small ``eps * I`` keeps the Riccati equation well posed for modes that neither
  noise excites. ``Q = sigma_a^2 b_a b_a' + sigma_f^2 b_f b_f' + eps I``.
* pay-out bias: random-walk steps of std ``sigma_bias_m`` per tick. The linearization's pay-out error
  changes by ~0.1 mm per tick on average (50 mm within 50 ms); 1 mm steps let the filter follow it
  with margin, and the passive estimate is flat above that (0.5-10 mm change |e|_inf by ~1 m/s^2).
* measurement: encoder rounding, variance ``q^2 / 12`` times ``1 + r_margin``.

Multi-rate: the encoder samples every ``p`` ticks. The error at the sample instants evolves with
``(I - M C) A^p`` (prediction over p ticks, then correction), so the gain is the steady state of the
model LIFTED to the encoder period: ``A_p = A^p``, ``Q_p = sum_{i<p} A^i Q A^i'``, same C and R. The
prior covariance P at the sample instants solves the DARE of (A_p, C, Q_p, R); the filter
("current") gain is ``M = P C' (C P C' + R)^-1`` and the rt file's ``L = A M``. The DARE is solved
by ``sim.common.exact_linalg.dare`` (the doubling algorithm in a fixed order: the same bits on every CPU);
:func:`gain_scipy_dare` and :func:`gain_filterpy` are the cross-checks by other solvers.
"""

from __future__ import annotations

import decimal
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from rt.config import MODEL_FIELDS, Model
from rt.enums import TICK_S
from rt.errors import InputError
from sim.common.exact_linalg import dare, matmul, zoh
from sim.model.linear import LinearModel


@dataclass(frozen=True)
class ObserverModel(Model):
    """Discrete augmented design model, SI deviations: the ``rt.config.Model`` record (the design
    file's ``model`` block) and what the design knows of its states.

    Attributes
    ----------
    A (nx, nx), B (nx, 2), C (1, nx), D (1, 2), Cz (2, nx), Dz (2, 2) : ndarray
        ``x = [x_p (28), F_prev (1), d (n_age), b (n_bias)]``, ``u = [force command N, a_veh m/s^2]``,
        ``y = [x_belt m]``, ``z = [a_chest m/s^2, chest_deflection m]`` (``rt.config.Model``).
    u_eq, y_eq, z_eq : ndarray
        Equilibrium input [pretension N, 0], output [0 m] and estimates [a_chest, deflection].
    alpha : float
        Actuator lag pole per tick (0 for a measured force input).
    ts_s : float
    n_bias, n_age : int
        Pay-out bias states (0 or 1, last) and output-delay states (the measurement age in ticks).
    """

    alpha: float
    ts_s: float
    n_bias: int = 0
    n_age: int = 0
    #: the actuator's command delay beyond the core's tick (``actuator.delay_ticks``): not in the
    #: matrices (the core feeds the observer the command as old), but in the loop the margins are of
    delay_ticks: int = 0

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    def model_block(self) -> dict:
        """The design file's ``model`` block: the fields ``rt.config.MODEL_FIELDS`` by name."""
        return {k: getattr(self, k) for k in MODEL_FIELDS}

    @property
    def plant(self) -> ObserverModel:
        """The same model without the pay-out bias state: the plant side of the loop analysis."""
        if self.n_bias == 0:
            return self
        n = self.nx - self.n_bias
        return ObserverModel(A=self.A[:n, :n], B=self.B[:n], C=self.C[:, :n], D=self.D, Cz=self.Cz[:, :n],
                             Dz=self.Dz, u_eq=self.u_eq, y_eq=self.y_eq, z_eq=self.z_eq, alpha=self.alpha,
                             ts_s=self.ts_s, n_bias=0, n_age=self.n_age, delay_ticks=self.delay_ticks)


@dataclass(frozen=True)
class NoiseModel:
    """Observer noise settings (see the module docstring).

    Attributes
    ----------
    sigma_a_mps2 : float
        Std of the a_veh input error per tick (m/s^2).
    sigma_f_n : float
        Std of the force input error per tick (N).
    encoder_resolution_m : float
        Encoder step q (m).
    r_margin : float
        Relative margin on the rounding variance q^2/12.
    sigma_bias_m : float
        Std of the pay-out bias random-walk step per tick (m); 0 leaves the bias state out.
    eps : float
        Regularization of Q (state units^2).
    """

    sigma_a_mps2: float = 30.0
    sigma_f_n: float = 20.0
    encoder_resolution_m: float = 1e-5
    r_margin: float = 0.2
    sigma_bias_m: float = 0.0
    eps: float = 1e-16

    @property
    def r_m2(self) -> float:
        return self.encoder_resolution_m ** 2 / 12.0 * (1.0 + self.r_margin)


@dataclass(frozen=True)
class KalmanDesign:
    """Gains and the quantities they came from.

    Attributes
    ----------
    M : ndarray (nx, 1)
        Filter (current) gain at the encoder instants.
    L : ndarray (nx, 1)
        ``A M`` (the rt.config cross-check gain).
    P : ndarray (nx, nx)
        Prior error covariance at the encoder instants (lifted DARE solution).
    Ap, Qp : ndarray
        Lifted model ``A^p`` and process noise.
    R : float
        Measurement noise variance (m^2).
    period_ticks : int
    rho : float
        Spectral radius of ``(I - M C) A^p`` (error dynamics per encoder period).
    """

    M: np.ndarray
    L: np.ndarray
    P: np.ndarray
    Ap: np.ndarray
    Qp: np.ndarray
    R: float
    period_ticks: int
    rho: float


def observer_model(lti: LinearModel, *, ts_s: float = TICK_S, bandwidth_hz: float = 100.0,
                   a_chest_eq_mps2: float = 0.0, bias: bool = False, age_ticks: int = 0,
                   delay_ticks: int = 0) -> ObserverModel:
    """Augmented discrete model of plant and actuator lag (module docstring).

    Parameters
    ----------
    lti : LinearModel
        ``sim.model.linear.linearize`` of the plant.
    ts_s : float
        Tick (s).
    bandwidth_hz : float
        Actuator bandwidth (Hz); ``math.inf`` for a measured force input.
    a_chest_eq_mps2 : float
        Chest accelerometer reading at the equilibrium (0: gravity excluded).
    bias : bool
        Append the pay-out bias state (module docstring).
    age_ticks : int
        Measurement age in ticks: that many output-delay states (module docstring).
    delay_ticks : int
        The actuator's command delay beyond the core's tick (recorded for the loop analysis).
    """
    if not bandwidth_hz > 0:
        raise InputError(f"actuator bandwidth must be > 0 Hz, got {bandwidth_hz!r}")
    if isinstance(age_ticks, bool) or not isinstance(age_ticks, int) or not 0 <= age_ticks <= 100:
        raise InputError(f"measurement age must be an integer in [0, 100] ticks, got {age_ticks!r}")
    if isinstance(delay_ticks, bool) or not isinstance(delay_ticks, int) or not 0 <= delay_ticks <= 100:
        raise InputError(f"command delay must be an integer in [0, 100] ticks, got {delay_ticks!r}")
    ad, bd = zoh(lti.A, lti.B, ts_s)
    n = ad.shape[0]
    # exp correctly rounded (decimal), not the C library's, whose last bit may differ between CPUs
    alpha = 0.0 if math.isinf(bandwidth_hz) else float(
        decimal.Context(prec=40).exp(decimal.Decimal(-2.0 * math.pi * bandwidth_hz * ts_s)))
    bf, ba = bd[:, :1], bd[:, 1:]
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = ad
    A[:n, n:] = alpha * bf
    A[n, n] = alpha
    B = np.zeros((n + 1, 2))
    B[:n, :1] = (1.0 - alpha) * bf
    B[:n, 1:] = ba
    B[n, 0] = 1.0 - alpha
    C = np.zeros((1, n + 1))
    C[0, :n] = lti.C[1]
    D = np.zeros((1, 2))
    Cz = np.zeros((2, n + 1))
    Cz[0, :n] = lti.C[0]
    Cz[0, n] = lti.D[0, 0]  # left limit: the force of the tick that just ended
    Cz[1, :n] = lti.C[2]
    Dz = np.zeros((2, 2))
    Dz[0, 1] = lti.D[0, 1]
    if age_ticks:
        m, na = n + 1, age_ticks
        A = np.pad(A, ((0, na), (0, na)))
        A[m, :m] = C[0]  # d_1(k+1) = C x(k)
        for i in range(1, na):
            A[m + i, m + i - 1] = 1.0  # d_i(k+1) = d_{i-1}(k)
        B = np.pad(B, ((0, na), (0, 0)))
        C = np.zeros((1, m + na))
        C[0, -1] = 1.0  # y_k = d_age(k)
        Cz = np.pad(Cz, ((0, 0), (0, na)))
    if bias:
        A = np.pad(A, ((0, 1), (0, 1)))
        A[-1, -1] = 1.0
        B = np.pad(B, ((0, 1), (0, 0)))
        C = np.pad(C, ((0, 0), (0, 1)), constant_values=1.0)
        Cz = np.pad(Cz, ((0, 0), (0, 1)))
    return ObserverModel(A=A, B=B, C=C, D=D, Cz=Cz, Dz=Dz, u_eq=np.array([lti.u_eq[0], 0.0]),
                         y_eq=np.zeros(1), z_eq=np.array([a_chest_eq_mps2, 0.0]), alpha=alpha, ts_s=ts_s,
                         n_bias=int(bias), n_age=age_ticks, delay_ticks=delay_ticks)


def input_noise(b_a: np.ndarray, b_f: np.ndarray, noise: NoiseModel) -> np.ndarray:
    """Per-tick process noise covariance (state units^2) of the input errors: the vehicle
    acceleration's through the column ``b_a``, the force's through ``b_f``, plus ``eps I`` (module
    docstring)."""
    return (noise.sigma_a_mps2 ** 2 * np.outer(b_a, b_a) + noise.sigma_f_n ** 2 * np.outer(b_f, b_f)
            + noise.eps * np.eye(b_a.shape[0]))


def process_noise(model: ObserverModel, noise: NoiseModel) -> np.ndarray:
    """Per-tick process noise covariance Q (state units^2)."""
    ba, bf = model.B[:, 1], model.B[:, 0]
    # the force error acts on the force actually held (after the lag): b_f of a unit force step is
    # B[:,0] / (1 - alpha); with alpha = 0 that is B[:,0] itself
    bf = bf / (1.0 - model.alpha)
    Q = input_noise(ba, bf, noise)
    for i in range(model.nx - model.n_bias, model.nx):
        Q[i, i] += noise.sigma_bias_m ** 2
    return Q


def lift(A: np.ndarray, Q: np.ndarray, p: int) -> tuple[np.ndarray, np.ndarray]:
    """Model over p ticks: ``A^p`` and ``sum_{i<p} A^i Q A^i'``."""
    Ap = np.eye(A.shape[0])
    Qp = np.zeros_like(Q)
    for _ in range(p):
        Qp = matmul(matmul(A, Qp), A.T) + Q
        Ap = matmul(A, Ap)
    return Ap, 0.5 * (Qp + Qp.T)


def filter_gain(P: np.ndarray, C: np.ndarray, R: float) -> np.ndarray:
    """``P C' (C P C' + R)^-1`` for one output."""
    pc = matmul(P, C.T)
    s = float(matmul(C, pc)[0, 0]) + R
    return pc / s


def kalman_gains(model: ObserverModel, noise: NoiseModel, period_ticks: int = 2) -> KalmanDesign:
    """Steady-state gains at the encoder instants (module docstring).

    The measurement is scaled to encoder counts inside (``y / q``) so that R is of order one; the
    gains are scaled back.
    """
    if isinstance(period_ticks, bool) or not isinstance(period_ticks, int) or period_ticks < 1:
        raise InputError(f"encoder period must be an integer >= 1 tick, got {period_ticks!r}")
    for name in ("sigma_a_mps2", "sigma_f_n", "sigma_bias_m", "r_margin", "eps"):
        v = getattr(noise, name)
        if not (math.isfinite(v) and v >= 0):
            raise InputError(f"observer noise {name} must be finite and >= 0, got {v!r}")
    if not (math.isfinite(noise.encoder_resolution_m) and noise.encoder_resolution_m > 0):
        raise InputError(f"encoder resolution must be > 0 m, got {noise.encoder_resolution_m!r}")
    Q = process_noise(model, noise)
    Ap, Qp = lift(model.A, Q, period_ticks)
    q = noise.encoder_resolution_m
    Cs = model.C / q
    Rs = noise.r_m2 / q ** 2
    # the filter's DARE is the control DARE of the dual (A_p', C'); sim.common.exact_linalg solves it the
    # same way on every CPU
    P = dare(Ap.T, Cs.T, Qp, np.array([[Rs]]))
    P = 0.5 * (P + P.T)
    M = filter_gain(P, Cs, Rs) / q
    rho = float(np.max(np.abs(np.linalg.eigvals((np.eye(model.nx) - matmul(M, model.C)) @ Ap))))
    return KalmanDesign(M=M, L=matmul(model.A, M), P=P, Ap=Ap, Qp=Qp, R=noise.r_m2, period_ticks=period_ticks,
                        rho=rho)


def gain_scipy_dare(kd: KalmanDesign, C: np.ndarray) -> np.ndarray:
    """Cross-check: filter gain from ``scipy.linalg.solve_discrete_are`` of the lifted model."""
    q = math.sqrt(kd.R)  # any scale of order the encoder step keeps R near one
    P = sla.solve_discrete_are(kd.Ap.T, (C / q).T, kd.Qp, np.array([[1.0]]))
    return filter_gain(P, C / q, 1.0) / q


def gain_filterpy(kd: KalmanDesign, C: np.ndarray, *, max_iter: int = 100_000, block: int = 500,
                  rtol: float = 1e-13) -> tuple[np.ndarray, int]:
    """Cross-check: filterpy ``KalmanFilter`` (F = A^p, H = C, Q = Q_p) run until its gain settles.

    filterpy's ``K`` is the FILTER gain ``P_prior H' S^-1`` (the form of M). The Riccati recursion
    converges slowly and not monotonically here (slowest observer mode ~0.9998 per period), so the
    gain counts as settled when it moved by less than ``rtol`` (relative, max norm) over a whole block
    of ``block`` cycles. Returns the gain and the number of predict/update cycles.
    """
    from filterpy.kalman import KalmanFilter

    n = kd.Ap.shape[0]
    q = math.sqrt(kd.R)
    kf = KalmanFilter(dim_x=n, dim_z=1)
    kf.F = kd.Ap
    kf.H = C / q
    kf.Q = kd.Qp
    kf.R = np.array([[1.0]])
    kf.P = kd.Qp * 10.0 + np.eye(n) * 1e-12
    z = np.zeros(1)
    k_ref = np.zeros((n, 1))
    for i in range(1, max_iter + 1):
        kf.predict()
        kf.update(z)
        if i % block == 0:
            k = kf.K.copy()
            if np.max(np.abs(k - k_ref)) <= rtol * np.max(np.abs(k)):
                return k / q, i
            k_ref = k
    return kf.K / q, max_iter
