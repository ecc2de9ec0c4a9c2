"""Optimal chest-deceleration reference profile (van der Laan et al., IRCOBI 2007, section 3.3).

The reference is a trapezoid in time: ``a_ref`` ramps linearly from 0 at ``t0`` to ``-a_opt`` at
``t1``, holds ``-a_opt`` on ``[t1, t2]`` and ramps back to 0 at ``te``. Accelerations keep the SAE
J211 sign (docs/REFERENCE.md): the vehicle and the reference are NEGATIVE in a frontal crash,
``a_opt >= 0`` is a magnitude. With ``da = a_ref - a_veh``, ``dv(t) = int_t0^t da`` and
``dx(t) = int_t0^t dv`` (``dx > 0``: chest forward relative to the vehicle), the profile minimises
``a_opt`` subject to ``-S1 <= dx(t) <= S0`` on ``[t0, te]`` and ``dv(te) = 0``.

Method (why the result is the global optimum)
---------------------------------------------
Write ``tau = t - t0``, ``T = te - t0`` and ``w = t2 - t1`` (plateau length), and let ``r(t)`` be the
unit-height trapezoid, so ``a_ref = -a_opt * r``.

1. The equality fixes the amplitude. The area of ``r`` is ``(T + w) / 2``, so ``dv(te) = 0`` gives
   ``a_opt = -2 * dv_veh / (T + w)`` with ``dv_veh = int_t0^te a_veh < 0``. The objective is
   therefore a strictly DECREASING function of ``w`` alone: minimising ``a_opt`` is maximising ``w``,
   and the problem is "find the largest ``w`` for which SOME ``t1`` in ``[t0, te - w]`` is feasible".
2. For a fixed ``w`` the constraints are monotone in ``t1``. Moving the plateau later (``t1`` up,
   ``t2 = t1 + w`` up) lowers ``r`` on the ramp-up, leaves the plateau at 1 and raises it on the
   ramp-down, with zero net area change; so ``d r / d t1`` is ``<= 0`` then ``>= 0`` with one sign
   change and zero integral, hence its running integral ``d R1 / d t1 <= 0`` and
   ``d R2 / d t1 <= 0`` pointwise (``R1``, ``R2``: first and second integrals of ``r``). Since
   ``dx = -a_opt * R2 - X_veh``, every ``dx(t)`` is non-decreasing in ``t1``: ``max dx <= S0``
   holds exactly on an interval ``t1 <= U(w)`` and ``min dx >= -S1`` on ``t1 >= L(w)``. Whether a
   ``w`` is feasible is thus decided EXACTLY (to the bisection tolerance, not to a grid) by a
   bisection in ``t1`` that stops as soon as it finds a point of ``[L, U]`` or proves it empty
   (a ``w`` still undecided after the step budget has ``U - L`` below ~1e-6 of ``T`` and is
   counted infeasible, which can only make the answer conservative, never infeasible).
3. ``w`` is scanned exhaustively on a grid of ``[0, T]`` (step = the sample step, at least 200 and at
   most 2000 points), from ``w = T`` downwards; the first feasible ``w`` is the best grid point of
   the whole feasible set, because every larger grid ``w`` was checked and found infeasible (no
   local search, no start point, any number of humps or disjoint feasible pieces).
4. The cell above the best grid ``w`` is refined by bisection in ``w`` (feasible witness kept, so the
   result never gets worse than the grid and stays feasible). What can be missed is only a feasible
   island narrower than one ``w`` step, which costs at most ``dw / (T + w) <= 1 / 200`` relative
   in ``a_opt`` and in practice nothing, as the tests against a brute force show.

``dx`` is evaluated on the samples of ``a_veh`` (plus ``t0``, ``te``): the reference part exactly
(``R2`` is a piecewise cubic), the vehicle part as the exact double integral of the linear
interpolant of the samples (trapezoid for the velocity, the matching cubic for the displacement).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from rt.errors import InputError

# w-grid size limits: at least 200 points so that a coarse pulse grid still gives a 0.5 % grid
# bound, at most 2000 so that long pulses stay well under a second.
_NW_MIN = 200
_NW_MAX = 2000
# Rows of the (w, time) evaluation block per numpy call; bounds memory to a few tens of MB.
_BLOCK_ELEMS = 100_000
# Below this t1 - t0 (s) the ramp-up integral uses the cancellation-free form.
_T1_STABLE = 1e-6
# Bisection steps in t1 during the scan (T / 2**20 ~ 0.1 us for T = 0.1 s) and in the refinement.
_SCAN_ITERS = 20
_REFINE_ITERS = 50
_W_REFINE_ITERS = 40


@dataclass(frozen=True)
class Profile:
    """Optimal trapezoidal chest-acceleration reference.

    Attributes
    ----------
    a_opt_mps2 : float
        Plateau magnitude (m/s^2), ``>= 0``; the reference itself is ``-a_opt_mps2`` there.
    t0_s, t1_s, t2_s, te_s : float
        Start, end of ramp-up, end of plateau, end of ramp-down (s), ``t0 <= t1 <= t2 <= te``.
    s0_m : float
        Forward space limit S0 used (m): ``dx <= s0_m``.
    s1_m : float
        Backward (into the seat) limit S1 used (m): ``dx >= -s1_m``.
    max_dx_m : float
        Maximum of dx over ``[t0, te]`` on the sample grid (m), ``<= s0_m``.
    min_dx_m : float
        Minimum of dx over ``[t0, te]`` on the sample grid (m), ``>= -s1_m``.
    dv_end_mps : float
        Relative chest-to-vehicle velocity at ``te`` (m/s), ~0 by construction.
    """

    a_opt_mps2: float
    t0_s: float
    t1_s: float
    t2_s: float
    te_s: float
    s0_m: float
    s1_m: float
    max_dx_m: float
    min_dx_m: float
    dv_end_mps: float

    def a_ref(self, t_s):
        """Reference chest acceleration at times ``t_s``.

        Parameters
        ----------
        t_s : float or array_like
            Time(s) (s).

        Returns
        -------
        float or numpy.ndarray
            ``a_ref`` (m/s^2), J211 sign: 0 before ``t0`` and after ``te``, ``<= 0`` in between.
            A float for scalar input, an array of the input's shape otherwise.
        """
        t = np.asarray(t_s, dtype=float)
        # A zero-length ramp is a step: treat its slope term as +inf so min() picks the other terms.
        with np.errstate(divide="ignore", invalid="ignore"):
            up = (t - self.t0_s) / (self.t1_s - self.t0_s) if self.t1_s > self.t0_s else np.inf
            down = (self.te_s - t) / (self.te_s - self.t2_s) if self.te_s > self.t2_s else np.inf
            r = np.minimum(np.minimum(up, down), 1.0)
        r = np.where((t >= self.t0_s) & (t <= self.te_s), np.clip(r, 0.0, 1.0), 0.0)
        out = -self.a_opt_mps2 * r
        return float(out) if out.ndim == 0 else out

    def to_dict(self) -> dict:
        """All fields as a plain dict of floats (SI units, names as the attributes)."""
        return {k: float(v) for k, v in asdict(self).items()}


class _Problem:
    """The reduced problem on the evaluation grid: dx as a function of (w, t1)."""

    def __init__(self, tau: np.ndarray, x_veh: np.ndarray, dv_veh: float, s0: float, s1: float,
                 t1_min: float = 0.0):
        self.t1_min = t1_min  # shortest ramp-up t1 - t0 allowed (s)
        self.tau = tau  # (M,) time since t0 (s), tau[0] = 0, tau[-1] = T
        self.T = float(tau[-1])
        self.x_veh = x_veh  # (M,) double integral of a_veh from t0 (m)
        self.dv_veh = dv_veh  # int_t0^te a_veh (m/s), < 0
        self.s0 = s0
        self.s1 = s1
        self.tau2 = tau * tau
        self.tau3 = self.tau2 * tau

    def a_opt(self, w):
        """Plateau magnitude (m/s^2) that makes dv(te) = 0 for plateau length ``w`` (s)."""
        return -2.0 * self.dv_veh / (self.T + w)

    def extrema(self, t1: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Max and min of dx (m) over the grid, for each pair (``t1`` - t0, ``w``) (s), shape (B,)."""
        n = t1.shape[0]
        mx = np.empty(n)
        mn = np.empty(n)
        rows = max(1, _BLOCK_ELEMS // self.tau.size)
        for i in range(0, n, rows):
            sl = slice(i, i + rows)
            mx[sl], mn[sl] = self._extrema_block(t1[sl], w[sl])
        return mx, mn

    def _extrema_block(self, t1, w):
        tau, tau3 = self.tau[None, :], self.tau3[None, :]
        # Second integral of the ramp-up part: (tau^3 - (tau - t1)_+^3) / (6 t1). In-place ops
        # because this block is the whole cost of the search.
        s = tau - t1[:, None]
        np.maximum(s, 0.0, out=s)
        cube = s * s
        cube *= s
        r2 = tau3 - cube
        r2 *= (1.0 / (6.0 * np.maximum(t1, _T1_STABLE)))[:, None]
        # That form cancels badly as t1 -> 0 (a step, limit tau^2 / 2); redo those few rows as
        # (3 tau^2 - 3 tau t1 + t1^2) / 6 after t1 and tau^3 / (6 t1) before it.
        small = np.flatnonzero(t1 < _T1_STABLE)
        if small.size:
            c1 = t1[small][:, None]
            after = (3.0 * self.tau2[None, :] - 3.0 * tau * c1 + c1 * c1) / 6.0
            before = tau3 / (6.0 * np.maximum(c1, 1e-300))
            r2[small] = np.where(tau >= c1, after, before)
        # Minus the second integral of the ramp-down part, (tau - t2)_+^3 / (6 (T - t2)); it tends
        # to 0 as t2 -> T because (tau - t2)_+ <= T - t2 on [0, T] (so a tiny divisor is safe).
        t2 = t1 + w
        np.subtract(tau, t2[:, None], out=s)
        np.maximum(s, 0.0, out=s)
        np.multiply(s, s, out=cube)
        cube *= s
        cube *= (1.0 / (6.0 * np.maximum(self.T - t2, 1e-300)))[:, None]
        r2 -= cube
        # dx = -a_opt R2 - X_veh
        r2 *= -self.a_opt(w)[:, None]
        r2 -= self.x_veh[None, :]
        return r2.max(axis=1), r2.min(axis=1)

    def search_t1(self, w: np.ndarray, iters: int) -> tuple[np.ndarray, np.ndarray]:
        """For each plateau length ``w`` (s), look for a t1 in [L(w), U(w)] (module docstring, 2).

        Returns
        -------
        feasible : numpy.ndarray of bool
            True where a feasible t1 was found within ``iters`` bisection steps.
        t1 : numpy.ndarray
            The feasible t1 - t0 (s) where found, NaN elsewhere.
        """
        n = w.size
        feasible = np.zeros(n, dtype=bool)
        t1_out = np.full(n, np.nan)
        # max dx is smallest at the earliest t1 (t1_min): if it fails S0 there, w is infeasible
        lo = np.full(n, self.t1_min)
        hi = np.maximum(self.T - w, lo)  # min dx is largest at the latest t1
        room = self.T - w >= self.t1_min  # a plateau this long leaves room for the shortest ramp
        mx_lo, mn_lo = self.extrema(lo, w)
        mx_hi, mn_hi = self.extrema(hi, w)
        ok_lo = (mx_lo <= self.s0) & (mn_lo >= -self.s1) & room
        ok_hi = (mx_hi <= self.s0) & (mn_hi >= -self.s1) & room
        feasible |= ok_lo | ok_hi
        t1_out[ok_lo] = lo[ok_lo]
        t1_out[ok_hi & ~ok_lo] = hi[ok_hi & ~ok_lo]
        # Still open: S0 holds at lo, S1 holds at hi, but neither end meets both (so lo fails S1
        # and hi fails S0); [L, U] lies strictly inside (lo, hi) if it is not empty.
        idx = np.flatnonzero(~feasible & room & (mx_lo <= self.s0) & (mn_hi >= -self.s1))
        lo, hi = lo[idx], hi[idx]
        for _ in range(iters):
            if idx.size == 0:
                break
            mid = 0.5 * (lo + hi)
            mx, mn = self.extrema(mid, w[idx])
            ok_up = mx <= self.s0
            ok_dn = mn >= -self.s1
            found = ok_up & ok_dn
            feasible[idx[found]] = True
            t1_out[idx[found]] = mid[found]
            # S0 fails at mid -> U < mid; if S1 fails there too then L > mid > U: empty.
            dead = ~ok_up & ~ok_dn
            keep = ~found & ~dead
            lo = np.where(ok_up, mid, lo)[keep]  # S0 holds, S1 fails: [L, U] is above mid
            hi = np.where(ok_up, hi, mid)[keep]  # S0 fails, S1 holds: [L, U] is below mid
            idx = idx[keep]
        return feasible, t1_out

    def smallest_limits(self, w: np.ndarray) -> tuple[float, float]:
        """Cheap bounds for the error message: smallest S1 alone, smallest S0 given S1 (m)."""
        hi = np.maximum(self.T - w, 0.0)
        _, mn_hi = self.extrema(hi, w)
        s1_min = float(np.min(-mn_hi))
        ok = mn_hi >= -self.s1
        if not ok.any():
            return s1_min, math.inf
        # For each w meeting S1 somewhere, the smallest t1 meeting S1 (L) minimises max dx.
        w, hi = w[ok], hi[ok]
        lo = np.zeros(w.size)
        _, mn_lo = self.extrema(lo, w)
        at_lo = mn_lo >= -self.s1
        for _ in range(_SCAN_ITERS):
            mid = 0.5 * (lo + hi)
            _, mn = self.extrema(mid, w)
            hi = np.where(mn >= -self.s1, mid, hi)
            lo = np.where(mn >= -self.s1, lo, mid)
        best_t1 = np.where(at_lo, 0.0, hi)
        mx, _ = self.extrema(best_t1, w)
        return s1_min, float(np.min(mx))


def _check_inputs(t, a, s0_m, s1_m, t0_s, te_s):
    if t.ndim != 1 or a.ndim != 1:
        raise InputError("time and acceleration must be 1-D arrays")
    if t.size != a.size:
        raise InputError(f"length mismatch: {t.size} time samples but {a.size} acceleration samples")
    if t.size < 3:
        raise InputError(f"pulse too short: {t.size} samples, need at least 3")
    if not np.all(np.isfinite(t)) or not np.all(np.isfinite(a)):
        raise InputError("time or acceleration contains non-finite values (NaN or inf)")
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise InputError("time is not strictly increasing")
    step = (t[-1] - t[0]) / (t.size - 1)
    if np.max(np.abs(dt - step)) > 1e-6 * step:
        raise InputError(f"time grid is non-uniform (mean step {step:g} s)")
    for name, v in (("s0_m", s0_m), ("s1_m", s1_m), ("t0_s", t0_s)):
        if not math.isfinite(v):
            raise InputError(f"{name} must be finite, got {v}")
    if s0_m <= 0.0:
        raise InputError(f"s0_m must be > 0, got {s0_m}")
    if s1_m < 0.0:
        raise InputError(f"s1_m must be >= 0, got {s1_m}")
    if t0_s < t[0] or t0_s >= t[-1]:
        raise InputError(f"t0_s={t0_s} is outside the pulse [{t[0]}, {t[-1]})")
    if te_s is not None:
        if not math.isfinite(te_s):
            raise InputError(f"te_s must be finite, got {te_s}")
        if te_s <= t0_s:
            raise InputError(f"t0_s={t0_s} >= te_s={te_s}: te must be after t0")
        if te_s > t[-1] + 1e-9 * step:
            raise InputError(f"te_s={te_s} is outside the pulse (t0_s, t_end={t[-1]}]")
    return step


def _vehicle_motion(tau: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact first and second integrals (m/s, m) of the linear interpolant of ``a`` on ``tau``."""
    h = np.diff(tau)
    v = np.concatenate(([0.0], np.cumsum(0.5 * h * (a[:-1] + a[1:]))))
    # Over one interval of a linear a: x1 = x0 + v0 h + h^2 (2 a0 + a1) / 6.
    dx = v[:-1] * h + h * h * (2.0 * a[:-1] + a[1:]) / 6.0
    x = np.concatenate(([0.0], np.cumsum(dx)))
    return v, x


def optimal_profile(t_s, a_veh_mps2, *, s0_m=0.2, s1_m=1e-3, t0_s=0.0, te_s=None,
                    ramp_min_s=0.0) -> Profile:
    """Optimal trapezoidal reference for a sampled vehicle pulse (global; see the module docstring).

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Uniform, strictly increasing sample times (s).
    a_veh_mps2 : array_like, shape (N,)
        Vehicle x acceleration (m/s^2), SAE J211 sign (negative in a frontal crash).
    s0_m : float, optional
        Forward space S0 (m), ``> 0``; ``dx <= s0_m``. Default 0.2 (paper).
    s1_m : float, optional
        Allowed push into the seat S1 (m), ``>= 0``; ``dx >= -s1_m``. Default 1e-3 (paper).
    t0_s : float, optional
        Start of the reference (s), inside the pulse. Default 0.
    te_s : float, optional
        End of the reference (s), in ``(t0_s, t_end]``. Default: the time of the minimum vehicle
        velocity (velocity integrated from the first sample).
    ramp_min_s : float, optional
        Shortest ramp-up ``t1 - t0`` (s), ``>= 0``, below ``te - t0``. Default 0 (the paper's
        problem). A real belt cannot decelerate the chest at once (slack, webbing stretch and the
        chest itself come first), and a reference it cannot follow makes the controller pull hard
        at the onset; a longer ramp asks for a gentler onset and costs a higher plateau. The
        problem keeps the structure of the module docstring (``t1`` ranges over
        ``[t0 + ramp_min_s, te - w]``), so the result is still the global optimum.

    Returns
    -------
    Profile

    Raises
    ------
    InputError
        Bad arrays or limits, or no (t1, t2) meets the constraints (the message names the
        constraint and the smallest S0 or S1 that would work, at grid resolution).
    """
    try:
        t = np.asarray(t_s, dtype=float)
        a = np.asarray(a_veh_mps2, dtype=float)
        s0_m, s1_m, t0_s, ramp_min_s = float(s0_m), float(s1_m), float(t0_s), float(ramp_min_s)
        te_s = None if te_s is None else float(te_s)
    except (TypeError, ValueError) as exc:
        raise InputError(f"inputs must be numeric: {exc}") from None
    step = _check_inputs(t, a, s0_m, s1_m, t0_s, te_s)
    if te_s is None:
        v_all, _ = _vehicle_motion(t - t[0], a)
        te_s = float(t[int(np.argmin(v_all))])
        if te_s <= t0_s:
            raise InputError(f"t0_s={t0_s} >= te_s={te_s} (time of minimum vehicle velocity)")
    te_s = min(te_s, float(t[-1]))
    if not (math.isfinite(ramp_min_s) and 0.0 <= ramp_min_s < te_s - t0_s):
        raise InputError(f"ramp_min_s must be in [0, te - t0 = {te_s - t0_s:g}) s, got {ramp_min_s!r}")

    # Evaluation grid: the samples strictly inside (t0, te) plus both ends (interpolated), so that
    # t0 and te need not fall on a sample.
    eps = 1e-6 * step
    inner = (t > t0_s + eps) & (t < te_s - eps)
    tg = np.concatenate(([t0_s], t[inner], [te_s]))
    ag = np.interp(tg, t, a)
    tau = tg - t0_s
    v_veh, x_veh = _vehicle_motion(tau, ag)
    dv_veh = float(v_veh[-1])
    if not dv_veh < 0.0:
        raise InputError(
            f"vehicle velocity does not decrease over [t0, te] (delta-v {dv_veh:g} m/s): no frontal crash"
        )
    prob = _Problem(tau, x_veh, dv_veh, s0_m, s1_m, ramp_min_s)
    T = prob.T

    # 3. Exhaustive top-down scan over w, one chunk at a time; stop at the first chunk holding a
    # feasible w, whose largest feasible w is then the best grid point overall.
    n_w = int(min(max(math.ceil(T / step), _NW_MIN), _NW_MAX))
    w_grid = np.linspace(0.0, T, n_w + 1)
    dw = w_grid[1]
    chunk = 64
    best_w = best_t1 = None
    for hi_i in range(n_w + 1, 0, -chunk):
        ws = w_grid[max(0, hi_i - chunk) : hi_i]
        feas, t1s = prob.search_t1(ws, _SCAN_ITERS)
        if feas.any():
            k = int(np.flatnonzero(feas)[-1])
            best_w, best_t1 = float(ws[k]), float(t1s[k])
            break
    if best_w is None:
        s1_min, s0_min = prob.smallest_limits(w_grid)
        if s1_min > s1_m:
            raise InputError(
                f"infeasible: dx >= -S1 (S1={s1_m:g} m, push into the seat) cannot be met for any "
                f"(t1, t2); the smallest S1 that works is about {s1_min:.4g} m"
            )
        raise InputError(
            f"infeasible: dx <= S0 (S0={s0_m:g} m, space to the steering rim) cannot be met for any "
            f"(t1, t2); the smallest S0 that works is about {s0_min:.4g} m"
        )

    # 4. Refine inside the cell above the best grid w (if there is one) by bisection in w.
    if best_w < T:
        w_lo, w_hi = best_w, min(best_w + dw, T)
        for _ in range(_W_REFINE_ITERS):
            w_mid = 0.5 * (w_lo + w_hi)
            feas, t1s = prob.search_t1(np.array([w_mid]), _REFINE_ITERS)
            if feas[0]:
                w_lo, best_t1 = w_mid, float(t1s[0])
            else:
                w_hi = w_mid
            if w_hi - w_lo <= 1e-12 * T:
                break
        best_w = w_lo

    mx, mn = prob.extrema(np.array([best_t1]), np.array([best_w]))
    a_opt = float(prob.a_opt(best_w))
    t1 = t0_s + best_t1
    t2 = float(min(t1 + best_w, te_s))
    if te_s - t2 <= 1e-9 * T:  # the w bisection stops a rounding short of te: no sliver of a ramp-down
        t2 = te_s
    # dv(te): area of a_ref (exact) minus the vehicle delta-v on the same grid.
    dv_end = -a_opt * 0.5 * (T + best_w) - dv_veh
    return Profile(
        a_opt_mps2=a_opt,
        t0_s=t0_s,
        t1_s=t1,
        t2_s=t2,
        te_s=te_s,
        s0_m=s0_m,
        s1_m=s1_m,
        max_dx_m=float(mx[0]),
        min_dx_m=float(mn[0]),
        dv_end_mps=float(dv_end),
    )


def profile_from_pulse(pulse, **kw) -> Profile:
    """:func:`optimal_profile` for a ``sim.crash.pulses.Pulse`` (uses ``t_s``, ``a_mps2``, ``te_s``).

    Parameters
    ----------
    pulse : object
        Anything with ``t_s`` (s), ``a_mps2`` (m/s^2, J211 sign) and ``te_s`` (s) attributes.
    **kw
        Passed on to :func:`optimal_profile`; an explicit ``te_s`` overrides ``pulse.te_s``.

    Returns
    -------
    Profile
    """
    kw.setdefault("te_s", getattr(pulse, "te_s", None))
    return optimal_profile(pulse.t_s, pulse.a_mps2, **kw)
