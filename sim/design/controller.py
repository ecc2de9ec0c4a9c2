"""Integral (PI) belt-force controller: the loop it closes, its margins, and the choice of K and Kp.

The controller is rt.controller's ``F = F_ff + K * integral(e) dt + Kp * e`` with
``e = a_chest_est - a_ref`` (J211 signs, K > 0, Kp >= 0), forward-Euler at the tick. For the
margins, reference, vehicle acceleration and the limits drop out and the loop is linear and
2-periodic (encoder sample and ActuatorCmd frame every 2 ticks).
Per tick k, in the order of ``sim.loop.closed_loop`` and ``rt.core`` (deviations from the equilibrium)::

    c_k      = command the actuator took at the start of tick k (the core's f_held of step k-1-d,
               d = actuator.delay_ticks, ``ObserverModel.delay_ticks``)
    y_k      = x_belt(t_{k-age})                          (even k: fresh encoder sample, age ticks old;
               the age is in the model: ``ObserverModel.n_age`` output-delay states)
    observer : u_k = f_held(k-1-d); x_prior = A x_post + B [u_{k-1}, 0]; even k: + M (y_k - C x_prior)
    control  : I += ts * a_chest_est;  f_cmd = K I + Kp a_chest_est   (F_ff = pretension = u_eq)
    even k   : f_held = f_cmd                                         (ActuatorCmd sent)
    plant    : x(k+1) = A x(k) + B [c_k, 0]                           (actuator lag inside A, B)

The loop is broken at the actuator input: the actuator takes an injected ``v`` (held over the 2
ticks of a frame period) instead of ``f_held``; the observer keeps receiving the controller's own
``f_held`` (it is a copy inside the controller). Lifted to the 200 us period, ``v_j -> w_j`` (the
command of the even tick 2j) is LTI: ``s_{j+1} = Phi s_j + Gamma v_j``, ``w_j = H s_j``, and the loop
transfer function is ``L = -W/V`` (the loop closes as ``v = w``; the minus makes 1 + L the return
difference). The margins are of L: gain margin = distance in dB of |L| from 1 where the phase
crosses -180 deg (the smaller of gain-increase and gain-reduction margins), phase margin = the
smallest |180 + arg L| where |L| = 1; the closed loop must also be stable (eigenvalues of
``Phi + Gamma H`` inside the unit circle).

K rule: the largest K for which the closed loop of the pure integral controller (Kp = 0, the
paper's) is stable with GM >= gm_min and PM >= pm_min, found by a log-spaced scan followed by
bisection between the last K that meets both and the next that does not. GM binds there (6.0 dB on
the shipped design, at the ~66 Hz phase crossover that the actuator lag, the one-tick delay and the
2-tick command hold set).

Kp rule: at that K, the Kp >= 0 with the largest gain margin among those keeping PM >= pm_min and
a stable loop (grid over [0, Kp_hi], Kp_hi the first doubling from 1 N/(m/s^2) that fails, then
Brent's method around the best grid point). The P term adds phase where the integral has -90 deg,
so the phase crossover moves up and the gain margin grows (6.0 -> 12.7 dB); a larger K instead
(the largest K meeting both margins over all Kp is ~1.7x) overshoots the reference's onset in the
nonlinear runs, measured in the README.

What the loop is asked to do (reference, force cap, deflection gain) is chosen by running the closed
loop: :mod:`sim.design.thorax_search`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
from scipy import optimize

from sim.design.observer import ObserverModel

PERIOD = 2  # ticks per lifted period: encoder and ActuatorCmd cycles (rt/_generated/frames.py)


@dataclass(frozen=True, eq=False)
class Margins:
    """Stability margins of the loop broken at the actuator input.

    Attributes
    ----------
    gm_db : float
        Smallest |20 log10 |L|| at a phase crossover (inf if none).
    pm_deg : float
        Smallest |180 + arg L| at a gain crossover (inf if none).
    w_gc_rps, w_pc_rps : float
        Frequencies of the crossovers that set PM and GM (rad/s; nan if none).
    stable : bool
        Closed loop (``v = w``) stable.
    rho_cl : float
        Spectral radius of the lifted closed loop.
    """

    gm_db: float
    pm_deg: float
    w_gc_rps: float
    w_pc_rps: float
    stable: bool
    rho_cl: float

    def meets(self, gm_min_db: float, pm_min_deg: float) -> bool:
        return self.stable and self.gm_db >= gm_min_db and self.pm_deg >= pm_min_deg

    def __eq__(self, other: object) -> bool:
        # "No crossover" (nan) is one value: two margins without a gain crossover are the same
        # margins, whether their nans are one float object or two (a pickled design's are two).
        if not isinstance(other, Margins):
            return NotImplemented
        return all(a == b or (isinstance(a, float) and isinstance(b, float)
                              and math.isnan(a) and math.isnan(b))
                   for a, b in zip(self.__dict__.values(), other.__dict__.values(), strict=True))

    __hash__ = None

    def to_dict(self) -> dict:
        return {k: (float(v) if not isinstance(v, bool) else v) for k, v in self.__dict__.items()}


# ------------------------------------------------------------------------------------ lifted loop


def _blocks(om: ObserverModel, M: np.ndarray):
    """Observer-side blocks (with the pay-out bias state, if the model has one)."""
    n = om.nx
    return n, om.A, om.B[:, :1], om.C, om.Cz[0:1], (np.eye(n) - M @ om.C)


def lifted_loop(om: ObserverModel, M: np.ndarray, k: float,
                kp: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Monolithic lifted loop ``(Phi, Gamma, H)`` (module docstring) for gains ``k`` (N/(m/s)) and
    ``kp`` (N/(m/s^2)).

    State ``s = [x (plant+actuator+measurement delay), cmd line (1 + d), x_obs, u_obs, obs line (d),
    I, f_held]`` with ``d = om.delay_ticks``: the actuator takes the command sent ``1 + d`` ticks
    earlier, and the observer's input is the controller's own command as old (``rt.core``'s
    history). Each quantity is propagated as a matrix of coefficients over ``[s_j; v_j]`` through the
    two ticks of the period. The plant part is ``om.plant`` (no pay-out bias: the bias is the
    observer's model of the linearization error, and the loop analysis is of the linear plant itself).
    """
    n, A, b0, C, cz, _ = _blocks(om, M)
    pl = om.plant
    npl, Apl, bpl, Cpl = pl.nx, pl.A, pl.B[:, :1], pl.C
    d = om.delay_ticks
    ts = om.ts_s
    ns = npl + (1 + d) + n + 1 + d + 2
    ip = npl
    io = ip + 1 + d
    iu = io + n
    il = iu + 1
    ii = il + d
    ih = ii + 1
    S = np.eye(ns, ns + 1)  # rows: state components as functions of [s_j; v_j]
    vrow = np.zeros((1, ns + 1))
    vrow[0, ns] = 1.0
    H = None
    for tick in range(PERIOD):
        fresh = tick == 0
        x, line, xo, uo, oline, integ, fh = (S[:ip], S[ip:io], S[io:iu], S[iu:il], S[il:ii], S[ii:ih],
                                             S[ih:])
        c = line[:1]
        prior = A @ xo + b0 @ uo
        post = prior + M @ (Cpl @ x - C @ prior) if fresh else prior
        uo_new = oline[:1] if d else fh
        oline_new = np.vstack([oline[1:], fh]) if d else oline
        integ_new = integ + ts * (cz @ post)
        f_cmd = k * integ_new + kp * (cz @ post)
        fh_new = f_cmd if fresh else fh
        if fresh:
            H = f_cmd[:, :ns].copy()
        x_new = Apl @ x + bpl @ c
        S = np.vstack([x_new, line[1:], vrow, post, uo_new, oline_new, integ_new, fh_new])
    return S[:, :ns], S[:, ns:], H


def plant_lifted(om: ObserverModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plant side alone: ``v_j -> y_j`` with state ``[x, cmd line (1 + om.delay_ticks)]`` (for the
    independent sweep); the model is ``om.plant`` (no pay-out bias state). One tick is the affine map
    ``T = [T_s | T_v]`` (the plant takes the oldest command, the line shifts, ``v`` enters it); the
    period is two of them with ``v`` held."""
    pl = om.plant
    n, A, b0, C = pl.nx, pl.A, pl.B[:, :1], pl.C
    nl = 1 + om.delay_ticks
    ns = n + nl
    Ts = np.zeros((ns, ns))
    Ts[:n, :n] = A
    Ts[:n, n:n + 1] = b0
    for i in range(1, nl):
        Ts[n + i - 1, n + i] = 1.0
    Tv = np.zeros((ns, 1))
    Tv[ns - 1, 0] = 1.0
    Ap = Ts @ Ts
    Bp = Ts @ Tv + Tv
    Cp = np.zeros((1, ns))
    Cp[0, :n] = C
    return Ap, Bp, Cp


def compensator_lifted(om: ObserverModel, M: np.ndarray, k: float, kp: float = 0.0):
    """Observer + PI controller alone: ``y_j -> w_j`` with state ``[x_obs, u_obs, obs line (d), I,
    f_held]`` (``d = om.delay_ticks``).

    Written as two per-tick maps (fresh: on ``[state; y]``, stale: on the state), not by the
    coefficient propagation of :func:`lifted_loop`, so that the two margin computations share no
    code past the design model.
    """
    n, A, b0, C, cz, imc = _blocks(om, M)
    d = om.delay_ticks
    ts = om.ts_s
    iu, il = n, n + 1
    ii = il + d
    ih = ii + 1
    nc = ih + 1

    def tick_map(fresh: bool) -> np.ndarray:
        T = np.zeros((nc, nc + 1))  # last column: y (fresh tick only)
        post = np.zeros((n, nc + 1))  # post as a function of [state; y]
        post[:, :n] = imc @ A if fresh else A
        post[:, iu:iu + 1] = imc @ b0 if fresh else b0
        if fresh:
            post[:, nc:] = M
        T[:n] = post
        if d:
            T[iu, il] = 1.0  # u_obs <- oldest of the line
            for i in range(d - 1):
                T[il + i, il + i + 1] = 1.0
            T[il + d - 1, ih] = 1.0  # the line takes f_held
        else:
            T[iu, ih] = 1.0
        czp = cz @ post
        T[ii] = ts * czp[0]
        T[ii, ii] += 1.0
        if fresh:
            T[ih] = k * T[ii] + kp * czp[0]  # the command sent at the even tick
        else:
            T[ih, ih] = 1.0  # held
        return T

    T0, T1 = tick_map(True), tick_map(False)[:, :nc]
    Ac = T1 @ T0[:, :nc]
    Bc = T1 @ T0[:, nc:]
    Cc = T0[ih:ih + 1, :nc].copy()
    Dc = T0[ih:ih + 1, nc:].copy()
    return Ac, Bc, Cc, Dc


# ------------------------------------------------------------------------------------------ margins


def _freqs(dt: float, n: int = 4000) -> np.ndarray:
    return np.logspace(-1, math.log10(math.pi / dt * 0.9999), n)


def spectral_radius_ex1(F: np.ndarray) -> float:
    """Spectral radius of F without its eigenvalue at z = 1 (within 1e-6).

    The loop always has one closed-loop eigenvalue at exactly 1: a constant belt force gives zero
    chest acceleration at steady state (the plant's F -> a_chest has zeros at DC), so every constant
    integral value is an equilibrium. That neutral mode does not grow; it is not counted.
    """
    ev = np.linalg.eigvals(F)
    ev = ev[np.abs(ev - 1.0) > 1e-6]
    return float(np.max(np.abs(ev)))


def _closed_loop_rho(Phi, Gamma, H) -> float:
    return spectral_radius_ex1(Phi + Gamma @ H)


def margins_control(om: ObserverModel, M: np.ndarray, k: float, kp: float = 0.0) -> Margins:
    """Margins by python-control: ``stability_margins`` of the FRD of the lifted loop ``ss``."""
    Phi, Gamma, H = lifted_loop(om, M, k, kp)
    dt = PERIOD * om.ts_s
    sys = control.ss(Phi, Gamma, -H, np.zeros((1, 1)), dt)
    w = _freqs(dt)
    frd = control.frd(sys, w)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(frd, returnall=True)
    return _pick(np.asarray(gm), np.asarray(pm), np.asarray(wpc), np.asarray(wgc),
                 _closed_loop_rho(Phi, Gamma, H))


def _pick(gm, pm, wpc, wgc, rho) -> Margins:
    with np.errstate(divide="ignore"):
        gdb = np.abs(20.0 * np.log10(gm)) if gm.size else np.array([])
    i = int(np.argmin(gdb)) if gdb.size else -1
    j = int(np.argmin(np.abs(pm))) if pm.size else -1
    return Margins(gm_db=float(gdb[i]) if i >= 0 else math.inf,
                   pm_deg=float(abs(pm[j])) if j >= 0 else math.inf,
                   w_gc_rps=float(wgc[j]) if j >= 0 else math.nan,
                   w_pc_rps=float(wpc[i]) if i >= 0 else math.nan,
                   stable=rho < 1.0, rho_cl=rho)


def loop_response(om: ObserverModel, M: np.ndarray, k: float, w_rps: np.ndarray,
                  kp: float = 0.0) -> np.ndarray:
    """``L(e^{j w T})`` from the separate plant and compensator (own evaluation, T = 200 us)."""
    Ap, Bp, Cp = plant_lifted(om)
    Ac, Bc, Cc, Dc = compensator_lifted(om, M, k, kp)
    dt = PERIOD * om.ts_s
    out = np.empty(len(w_rps), dtype=complex)
    ip, ic = np.eye(Ap.shape[0]), np.eye(Ac.shape[0])
    for i, w in enumerate(w_rps):
        z = np.exp(1j * w * dt)
        p = (Cp @ np.linalg.solve(z * ip - Ap, Bp))[0, 0]
        c = (Cc @ np.linalg.solve(z * ic - Ac, Bc))[0, 0] + Dc[0, 0]
        out[i] = -c * p
    return out


def margins_sweep(om: ObserverModel, M: np.ndarray, k: float, n: int = 3000, kp: float = 0.0) -> Margins:
    """Margins by an own frequency sweep of :func:`loop_response`: sign changes of ``|L| - 1`` and of
    ``Im L`` (with ``Re L < 0``) on a log grid, each refined by Brent's method on the exact response.
    Closed-loop stability from the eigenvalues of the loop of the separate blocks."""
    dt = PERIOD * om.ts_s
    w = _freqs(dt, n)
    def resp(x):
        return loop_response(om, M, k, x, kp)

    L = resp(w)

    def f_mag(x):
        return abs(resp(np.array([x]))[0]) - 1.0

    def f_im(x):
        return resp(np.array([x]))[0].imag

    mag = np.abs(L) - 1.0
    wgc = [optimize.brentq(f_mag, w[i], w[i + 1], xtol=1e-10) for i in np.flatnonzero(np.diff(np.sign(mag)))]
    wpc = []
    for i in np.flatnonzero(np.diff(np.sign(L.imag))):
        if L.real[i] < 0 or L.real[i + 1] < 0:
            x = optimize.brentq(f_im, w[i], w[i + 1], xtol=1e-10)
            if resp(np.array([x]))[0].real < 0:
                wpc.append(x)
    lgc = resp(np.array(wgc)) if wgc else np.array([])
    lpc = resp(np.array(wpc)) if wpc else np.array([])
    pm = 180.0 + np.degrees(np.angle(lgc)) if lgc.size else np.array([])
    pm = (pm + 180.0) % 360.0 - 180.0 if lgc.size else pm
    gm = 1.0 / np.abs(lpc) if lpc.size else np.array([])
    # closed loop of the two blocks: v = w, y = Cp xp, w = Cc xc + Dc y
    Ap, Bp, Cp = plant_lifted(om)
    Ac, Bc, Cc, Dc = compensator_lifted(om, M, k, kp)
    top = np.hstack([Ap + Bp @ Dc @ Cp, Bp @ Cc])
    bot = np.hstack([Bc @ Cp, Ac])
    rho = spectral_radius_ex1(np.vstack([top, bot]))
    return _pick(gm, pm, np.array(wpc), np.array(wgc), rho)


# ------------------------------------------------------------------------------------------ K rule


@dataclass(frozen=True)
class GainChoice:
    """Result of :func:`choose_gain`: K (N/(m/s)), its margins and the rule's settings."""

    k_n_per_mps: float
    margins: Margins
    gm_min_db: float
    pm_min_deg: float
    rule: str


def choose_gain(om: ObserverModel, M: np.ndarray, *, gm_min_db: float = 6.0, pm_min_deg: float = 40.0,
                k_lo: float = 1e2, k_hi: float = 1e7, n_scan: int = 25, rel_tol: float = 1e-3) -> GainChoice:
    """The largest K meeting both margins (module docstring), by scan and bisection on
    :func:`margins_control`."""

    def ok(k):
        return margins_control(om, M, k).meets(gm_min_db, pm_min_deg)

    ks = np.logspace(math.log10(k_lo), math.log10(k_hi), n_scan)
    flags = [ok(k) for k in ks]
    if not any(flags):
        raise RuntimeError(f"no K in [{k_lo:g}, {k_hi:g}] meets GM >= {gm_min_db} dB and "
                           f"PM >= {pm_min_deg} deg")
    i = max(i for i, f in enumerate(flags) if f)
    if i == len(ks) - 1:
        lo, hi = ks[i], ks[i]
    else:
        lo, hi = ks[i], ks[i + 1]
        while hi / lo - 1.0 > rel_tol:
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    rule = (f"largest K in [{k_lo:g}, {k_hi:g}] N/(m/s) with a stable closed loop, GM >= {gm_min_db:g} dB "
            f"and PM >= {pm_min_deg:g} deg (python-control stability_margins on the loop lifted to 200 us, "
            f"broken "
            f"at the actuator input); {n_scan}-point log scan, then bisection to {rel_tol:g} relative")
    return GainChoice(k_n_per_mps=float(lo), margins=margins_control(om, M, lo), gm_min_db=gm_min_db,
                      pm_min_deg=pm_min_deg, rule=rule)


@dataclass(frozen=True)
class KpChoice:
    """Result of :func:`choose_kp`: Kp (N/(m/s^2)) at the given K, the loop's margins and the rule."""

    kp_n_per_mps2: float
    margins: Margins
    rule: str


def choose_kp(om: ObserverModel, M: np.ndarray, k: float, *, gm_min_db: float = 6.0,
              pm_min_deg: float = 40.0, n_grid: int = 25) -> KpChoice:
    """The Kp with the largest gain margin at gain ``k`` (module docstring), on :func:`margins_control`.

    Raises
    ------
    RuntimeError
        If not even Kp = 0 meets the margins at ``k``.
    """

    seen: dict[float, tuple[float, Margins]] = {}  # the grid and Brent revisit points (0, Kp_hi, best)

    def score(kp):
        if kp not in seen:
            m = margins_control(om, M, kp=kp, k=k)
            seen[kp] = (m.gm_db if m.stable and m.pm_deg >= pm_min_deg and m.gm_db >= gm_min_db
                        else -math.inf), m
        return seen[kp]

    if score(0.0)[0] == -math.inf:
        raise RuntimeError(f"K = {k:.4g} misses GM >= {gm_min_db} dB / PM >= {pm_min_deg} deg at Kp = 0")
    kp_hi = 1.0
    while score(kp_hi)[0] > -math.inf:
        kp_hi *= 2.0
        if kp_hi > 1e6:
            raise RuntimeError("no upper end found for the Kp search (the margins never fail)")
    grid = np.linspace(0.0, kp_hi, n_grid)
    vals = [score(float(x))[0] for x in grid]
    i = int(np.argmax(vals))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, n_grid - 1)]

    def cost(x):
        g = score(float(x))[0]
        return -g if g > -math.inf else 1e9

    res = optimize.minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3 * kp_hi})
    kp = float(res.x) if -res.fun >= vals[i] else float(grid[i])
    rule = (f"Kp in [0, {kp_hi:g}] N/(m/s^2) with the largest GM at K = {k:.6g} N/(m/s), keeping PM >= "
            f"{pm_min_deg:g} deg, GM >= {gm_min_db:g} dB and a stable loop ({n_grid}-point grid, then "
            f"bounded Brent around the best point)")
    return KpChoice(kp_n_per_mps2=kp, margins=score(kp)[1], rule=rule)
