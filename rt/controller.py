"""Integral belt-force controller (optional proportional term) with saturation, force-rate limit and
anti-windup.

Sign convention (docs/REFERENCE.md): accelerations keep the J211 sign (negative in a crash), so the paper's
``F = K * integral(a_ref - a_chest) dt`` reads ``F = F_ff + K * integral(a_chest - a_ref) dt``
with ``K > 0``: a chest decelerating less than the reference (``a_chest > a_ref``) raises the force.
``Kp >= 0`` adds ``Kp * (a_chest - a_ref)`` (PI); ``Kp = 0`` is the paper's pure integral. Why a P
term: it adds phase at the loop's phase crossover, so at the same K the gain margin grows (6.0 ->
12.7 dB on the shipped design) and the loop follows the reference's onset with less overshoot
(``sim/design/controller.py`` designs it).

The reference comes from ``rt.reference`` (the on-line plan or the per-pulse table).

Per tick k (``n = k - k_trigger`` ticks since crash detection, ``e = a_chest_est - a_ref(n)``,
``d`` the observer's chest deflection estimate)::

    I_c   = I + ts * e                                  candidate integral (m/s)
    F_u   = F_ff + K * I_c + Kp * e                     unlimited force (N)
    F     = F_u - k_d * max(d - d_lim, 0)               deflection limit (thorax.k_deflection_n_per_m)
    F     = clip(F, f_min, f_max)                       saturation
    F     = clip(F, F_prev - r ts, F_prev + r ts)       force-rate limit r (N/s)
    I     = I      if the limits cut F_u and e pushes further into them (F < F_u and e > 0,
                   or F > F_u and e < 0)                conditional integration (clamping)
          = I_c    otherwise

Anti-windup is conditional integration rather than back-calculation: it needs no tracking gain
(the design file has none), is exact in discrete time and leaves the integral exactly where the
output stops, so the controller leaves saturation one tick after the error changes sign. The rate
limit counts as a limit too: integrating while the force is slew-limited would wind up just the same.

Deflection limit: the belt loads the chest, so its deflection follows the belt force; the reference
asks for a deceleration, not for a deflection, so near the thorax limit ``d_lim`` (design
``thorax.deflection_limit_m``) the force is cut by ``k_d`` N per m of estimated deflection above it.
The cut is a limit like the others (the integral does not wind up while it holds the force down),
so the controller goes back to tracking the reference where the deflection falls below the limit.
``k_d = 0`` is the plain PI law.

``F_ff`` is ``f_pretension_n`` with ``feedforward: "pretension"`` and 0 with ``"none"`` (the paper's
pure integral; the command then slews from the standby force towards ``K * I`` at the rate limit).
The integral starts at 0 at crash detection; ``F_prev`` starts at the command held then.

Force plan: with a ``force-plan`` reference (``rt.reference.ForcePlanReference``) the unlimited
force is the plan's, ``F_u = F_plan``: the plan closes the loop itself, on the chest's excursion
through the observer at every re-plan, and the integral stays 0 (what the chest's deceleration does
is the outcome, not the target; docs/ARCHITECTURE.md, "Why the force plan"). The deflection limit,
saturation, rate limit and release are the same.

Pretensioner hand-over: while the pretensioner strokes (the core knows when it fires and for how
long, ``rt.core``) and the chest decelerates less than the occupant would need should the rest of
the pulse be stiff (the reference's ``a_hold_mps2``: the on-line plan's A with its assumed mean
deceleration at least ``hold_a_bar_mps2``; the table's plateau), the core passes the belt force the
load cell reads as ``f_hold``, a floor of the unlimited force, ``F_u = max(F_u, f_hold)``; the
integral then tracks it (``I_c = (f_hold - F_ff - Kp e) / K``), so the controller leaves the
stroke at the force the pretensioner reached and goes on from there without a jump. Why: the pyro
pulls the webbing in and loads the chest (-15 to -19 g on ncap56) before the reference has ramped
up at its jerk limit, so the error is negative and a plain PI winds the command down to ``f_min``
during the stroke; when the stroke ends the belt then falls to that force and pays the pulled-in
webbing straight back out (31.7 mm within 5 ms for the 5th female on ncap56), the pretensioner's
whole gain. A production retractor locks and keeps it. Where the chest already decelerates as
much as even a stiff pulse would need (a mild crash with space to spare), the webbing is worth less
than the chest load the held force adds, and the plain law lets it go (docs/ARCHITECTURE.md, "The
pretensioner's hand-over"). With a force plan, ``F_u = max(F_plan, f_hold)``. A floor at or
below ``f_min`` holds nothing: ``f_hold = 0`` (every tick outside the stroke, and a device without
a pretensioner) is the plain law.

Release: the reference ends (``done``: the table's ``te``, or the on-line plan's end, where the chest
has stopped relative to the vehicle after the pulse). Past it the integral is frozen and the
command ramps down to ``F_ff`` at
``(f_max - f_min) / RELEASE_S`` per second (at most the rate limit): integrating ``a_chest - 0``
through the rebound would drive the force up again and pull the occupant into the seat.
"""

from __future__ import annotations

import math

from rt.config import Design

RELEASE_S = 0.02  # full-range force ramp-down after the reference ends, s


class Controller:
    """Integral (PI) controller; the reference is an input (``rt.reference``).

    Parameters
    ----------
    design : Design
        Validated design.
    """

    def __init__(self, design: Design) -> None:
        c = design.controller
        self._ts = design.ts_s
        self._k = c.k_n_per_mps
        self._kp = c.kp_n_per_mps2
        self._f_min, self._f_max = c.f_min_n, c.f_max_n
        self._df = c.f_rate_max_n_per_s * design.ts_s  # N per tick
        self._f_ff = c.f_pretension_n if c.feedforward == "pretension" else 0.0
        self._kd = float(design.thorax.k_deflection_n_per_m)
        self._d_lim = float(design.thorax.deflection_limit_m)
        self._df_rel = min(self._df, (c.f_max_n - c.f_min_n) * design.ts_s / RELEASE_S)
        self._force_plan = design.reference.kind == "force-plan"
        self.integral_mps = 0.0
        self.f_cmd_n = self._f_ff
        self.a_ref_mps2 = 0.0
        self.limited = False
        self.reset(c.f_pretension_n)

    def reset(self, f_prev_n: float) -> None:
        """Start a crash event: integral 0, rate limit from ``f_prev_n`` (clamped to the limits)."""
        self.integral_mps = 0.0
        if not f_prev_n >= self._f_min:  # also catches NaN
            f_prev_n = self._f_min
        self.f_cmd_n = min(f_prev_n, self._f_max)
        self.a_ref_mps2 = 0.0
        self.limited = False

    def step(self, n: int, ar: float, done: bool, a_chest_mps2: float, deflection_m: float = 0.0,
             f_plan_n: float = 0.0, f_hold_n: float = 0.0) -> float:
        """One tick, ``n`` ticks after crash detection, with the reference ``ar`` (m/s^2; ``done``:
        it has ended, release), the estimated chest acceleration (m/s^2) and chest deflection (m),
        the force plan's force (N, read with a force-plan reference only) and the pretensioner's
        hand-over floor (N, 0: none; module docstring).
        Returns the force command (N), always finite and inside [f_min_n, f_max_n]; a non-finite
        ``a_chest_mps2`` holds the previous command, a non-finite ``deflection_m`` cuts the force as
        far as the deflection term can (to ``f_min_n`` if k_d > 0)."""
        self.a_ref_mps2 = ar
        e = a_chest_mps2 - ar
        f_prev = self.f_cmd_n
        if n < 0:  # before the trigger tick (an explicit trigger may name a later tick): hold
            self.limited = False
            return f_prev
        if done:  # release after the reference (see the module docstring)
            f = f_prev - self._df_rel
            if f < self._f_ff:
                f = f_prev if f_prev < self._f_ff else self._f_ff
            self.limited = False
            self.f_cmd_n = f
            return f
        if not math.isfinite(e):
            self.limited = True
            return f_prev
        hold = f_hold_n > self._f_min  # a floor at or below f_min holds nothing (0: none)
        if self._force_plan:
            f_u = f_hold_n if hold and f_plan_n < f_hold_n else f_plan_n
        else:
            cand = self.integral_mps + self._ts * e
            f_u = self._f_ff + self._k * cand + self._kp * e
            if hold and f_u < f_hold_n:  # the hand-over: the integral tracks the held force (bumpless)
                f_u = f_hold_n
                cand = (f_hold_n - self._f_ff - self._kp * e) / self._k
        f = f_u
        if self._kd > 0.0:
            over = deflection_m - self._d_lim
            if over > 0.0:
                f = f_u - self._kd * over
            elif not over <= 0.0:  # NaN: no estimate to hold the thorax limit with, so no force
                f = self._f_min
        if f > self._f_max:
            f = self._f_max
        elif f < self._f_min:
            f = self._f_min
        df = self._df
        if f > f_prev + df:
            f = f_prev + df
        elif f < f_prev - df:
            f = f_prev - df
        if self._force_plan:
            self.limited = f != f_u
        elif (f < f_u and e > 0.0) or (f > f_u and e < 0.0):
            self.limited = True  # freeze: the error would drive the integral further into the limit
        else:
            self.limited = f != f_u
            self.integral_mps = cand
        self.f_cmd_n = f
        return f
