"""Chest-acceleration references of the controller: the on-line plan and the per-pulse table.

Both give, per tick from crash detection, ``a_ref`` (m/s^2, J211 sign: <= 0 in a crash) and ``done``
(the reference has ended; the controller releases). :class:`OnlineReference` is the firmware's: it
knows nothing of the crash in advance. :class:`TableReference` is the clairvoyant yardstick: the
paper's optimal trapezoid computed off line from the whole pulse (``activebelt design --pulse``).

The on-line plan (``reference.kind = "online"``)
-----------------------------------------------
Frame: the vehicle. ``x_rel`` and ``v_rel`` are the chest's forward excursion and its rate relative
to the vehicle, read from the observer's state through the design's ``excursion_rows`` (the
linearized geometry of the chest point whose excursion is scored; integrating ``a_chest_est -
a_veh`` instead misses the torso's rotation and the motion before detection: 0.15 m against a
true 0.25 m on odb64, where the observer's row gives 0.24 m); ``dv`` is the vehicle's velocity
change since the crash began (< 0), integrated from the crash sensor and started at the
detector's window velocity change (the speed lost before detection).

Every ``replan_ticks`` ticks the plan asks for the lowest CONSTANT chest deceleration ``A`` that
stops the occupant relative to the vehicle within the space left, given what is known of the
vehicle's future::

    W    = v_crash + dv                   vehicle velocity still to lose (m/s), >= 0
    D_v  = W^2 / (2 a_bar)                vehicle travel while it loses W (m), a_bar = max(a_floor,
                                          shape_factor * the peak deceleration so far,
                                          W / t_rest_max_s)
    S    = s_plan_m - x_rel               space left (m)
    A    = (W + v_rel)^2 / (2 (D_v + S))  the ride-down deceleration (m/s^2), in [0, a_max_mps2]

``W + v_rel`` is the occupant's speed above the vehicle's final one; a constant deceleration ``A``
takes it to zero in ``(W + v_rel)^2 / (2 A)`` of travel, of which ``D_v`` is the vehicle's own and
``S`` may be taken relative to it: the classic ride-down bound, the optimum of the paper's problem
for a vehicle that stops before the occupant does (van der Laan et al. 2007 show the optimal
reference is a constant plateau between two ramps; the ramps here come from the jerk limit).

What it assumes, and why it errs on the safe side where it does not know:

* ``v_crash`` is the total velocity change of the crash. With a valid, fresh, consistent
  ``PreCrash`` closing speed ``v_pc`` (radar/camera, with its stated 1-sigma ``sigma``) it is
  ``(1 + restitution) (v_pc + precrash_k_sigma sigma)``; without one (absent, stale, NO_TARGET, or
  contradicted: the vehicle has already lost more speed than it) the design's worst case
  ``v_design_mps``. Overrating ``W`` only makes ``A`` approach ``a_bar`` (the chest follows the
  vehicle, as a passive belt makes it), never run out of space; underrating it would.
* ``a_bar`` is the deceleration of a square pulse that would stop the vehicle in the same travel:
  ``shape_factor`` times the peak deceleration seen so far (the ratio of mean to peak deceleration
  over a pulse: 2/pi for a half-sine, 1/2 for a haversine or a triangle, nearer 1 for a
  trapezoid), and at least ``a_floor_mps2``. A crash pulse's deceleration rises while the structure
  crushes, so its future is taken as no softer than its past peak (a soft-then-stiff front is the
  case this understates; the re-plan every millisecond and the space left in ``S`` correct it as it
  happens).
* With ``t_rest_max_s`` (optional; a design without it has no such term), ``a_bar`` is also at
  least ``W / t_rest_max_s``: the vehicle loses the speed still to lose within that time, as a
  crash pulse does (the structure's crush is finite). This is what bounds ``D_v`` in a
  soft-then-stiff front, where the peak so far says a few g while ``W`` is most of the crash: on a
  56 km/h bi-slope that stays at 8 g for its first 45 ms, ``W^2 / (2 a_bar)`` with the peak alone
  is 2.7 m of vehicle travel against the 0.96 m the pulse crushes (docs/ARCHITECTURE.md, "The
  longest rest of a pulse"). The plan keeps this ``a_bar`` as ``a_mean_mps2``.
* The pulse is over when the vehicle's deceleration has stayed below ``end_accel_mps2`` for
  ``end_ticks`` ticks after it first exceeded ``a_floor_mps2``, unless a usable pre-crash speed
  says a good part of it is still to come (a pause between two humps, as an offset crash has);
  a deceleration above ``a_floor_mps2`` again re-opens it. Once over, ``W = 0`` whatever was
  assumed, so the plan only rides the occupant's own relative speed down within the space left.
  The reference ends (``done``) at the first re-plan with the pulse over and the occupant stopped
  relative to the vehicle (``v_rel <= 0``), or at ``te_max_s``.

At each re-plan the plan also gives ``a_hold_mps2``: the same ``A`` with ``a_bar`` no lower than
``hold_a_bar_mps2``, the deceleration the occupant needs should the rest of the pulse be that stiff
(>= ``A``). The core holds the pretensioner's force while the chest decelerates less than that
(``rt.controller``, the hand-over): early in a crash ``a_bar`` has not yet seen the pulse's peak, so
``A`` alone would call a severe crash mild.

Between re-plans ``a_ref`` moves towards ``-A`` by at most ``jerk_max_mps3 * ts`` per tick (the
onset ramp a belt can follow). Work per tick: a few scalar operations; per re-plan: one square root
free formula and two dot products of the design's rows with the observer state. Nothing
allocates.

The force plan (``reference.kind = "force-plan"``)
-------------------------------------------------
The same plan, and at each re-plan also the belt force it needs: the lowest force ``F`` that, held
from now on, keeps the chest's predicted excursion within ``s_plan_m`` over the next ``n`` samples
(every ``plan_step_ticks`` ticks). On the design's linear model (deviations, ``x`` the observer's
state, the vehicle assumed to decelerate at ``a = max(a_bar, a_bar_min_mps2)``, ``a_bar`` the
ride-down plan's ``a_mean_mps2``, until it has lost ``W`` and then to stand still)::

    e_i(F) = P_i x + (-a) (c_i - c_(i - m)) + (F - f_eq) g_i      i = 1..n, m = floor(W / (a h))
    F      = f_eq + max_i (e_i(0 + f_eq) - s_plan_m) / (-g_i)    (g_i < 0: a force holds the chest back)

with ``P_i = e0 A^(i h)``, ``g_i`` and ``c_i`` the excursion's responses to a unit force and a unit
vehicle acceleration held for ``i h`` ticks (``h = plan_step_ticks``, ``c_j = 0`` for ``j <= 0``,
tabulated at design time: ``sim.design.force_plan``). It is a receding-horizon optimisation with one
decision variable, the force level, and the excursion constraint at every sample: solved exactly
by that maximum, in a fixed number of operations. Why a level and not a deceleration: CTI is mostly
the chest deflection, which follows the belt force, and the chest's deceleration is mostly not the
belt's (docs/ARCHITECTURE.md, "Why the force plan"); so the lowest FLAT force that uses the space
is the CTI optimum the per-pulse bound finds, and tracking a deceleration makes the force swing.
``a_bar_min_mps2`` is the stiffest rest of a pulse the plan assumes: a vehicle that stops sooner
leaves the chest less travel, so assuming it errs towards keeping the space. The controller then
holds ``F`` (``rt.controller``). Work per re-plan: one ``n x nx`` product and ``3 n`` scalar
operations, into buffers made at configure time.

The rising rest (a design with ``rest_jerk_mps3`` = ``j``): the stiffest rest is not assumed at once
but to build up from each re-plan at the rate ``j``, the vehicle decelerating at
``a_k = clamp(j h k, a_bar, a_bar_min)`` in sample ``k`` (``a_bar`` the plan's ``a_mean_mps2``, where it
is below ``a_bar_min``) until it has lost ``W``; with the 95th male's 1500 g/s and 35 g the stiffest
level lies 23 ms ahead at every re-plan. It is an assumption tuned on the training pulses, like
``a_bar_min`` itself, not a bound on a pulse's own jerk (a line from the deceleration seen now ranks
lower: docs/ARCHITECTURE.md, "The rising rest of a pulse"): the re-plan every millisecond takes up
what the pulse then shows, a stiffening pulse raises ``a_bar`` and the plan with it, and early in a
slowly building pulse the plan stops asking for the force a stiff rest starting at once would need.
The vehicle term is then the response to ``a_bar`` plus two ramps of slope ``j h`` that start where
the line ``j h k`` passes ``a_bar`` and ``a_bar_min`` (at ``r1``, ``r2``; ``k = ceil(r)``), each cut where
``W`` is lost (sample ``m``)::

    T_i = a_bar (c_i - c_(i-m)) + sum over (r, +) = (r1, +), (r2, -) of
          +- j h (R_(i-k) + (k - r) c_(i-k+1) - R_(i-m) - (m - r) c_(i-m))      (where k <= m)
    e_i(F) = P_i x - T_i + (F - f_eq) g_i

with ``R_i = c_1 + ... + c_i`` (:func:`plan_ramp_gain`, tabulated at configure time): exact for the
clamped profile (``tests/test_rising_rest.py`` against the convolution). ``m`` is the last sample
with the speed lost over samples ``1..m`` at most ``W``, summed sample by sample over the ramp (at most
``ceil(r2)`` additions). Work per re-plan: up to ``10 n`` more multiply-adds.

The occupant's mass (a design with ``plan_mass_kg``): the plan's model is made for one mass, and an
occupant heavier by ``r`` travels further under the same force than it predicts. At detection the
core hands over the mass estimate of the OccupantClass frame that chose the design
(:meth:`ForcePlanReference.occupant_mass`; none: ``r = 1``), and with ``r = m / plan_mass_kg`` held in
``[1, plan_mass_ratio_max]`` the plan keeps the predicted excursion within ``s_plan_m /
r**plan_mass_exponent`` and asks ``r`` times the force increment ``F - f_eq`` (the force that gives
a mass ``r`` times larger the same deceleration). The hand-over's ``A`` reads the same space. Only
a heavier occupant changes the plan: an estimate too high costs CTI, never space, and one too low
leaves the nominal plan (docs/ARCHITECTURE.md, "The occupant's mass in the force plan").
"""

from __future__ import annotations

import math

import numpy as np

from rt.config import Design
from rt.enums import REF_CRASH_SENSOR, REF_NONE, REF_PRECRASH
from rt.linalg import RowDot


class TableReference:
    """The per-pulse trapezoid of ``design.reference`` (``kind = "table"``), tabulated at configure time.

    Parameters
    ----------
    design : Design
        Validated design with a table reference.
    """

    def __init__(self, design: Design) -> None:
        r = design.reference
        n = int(-(-r.te_s // design.ts_s)) + 1
        # list, not ndarray: indexing a list returns the stored float without creating an object
        self._a_ref = [r.a_ref_mps2(i * design.ts_s) for i in range(n)]
        self._n = n
        # the pretensioner's hand-over reads it (rt.core): the deceleration the table aims for
        # (>= 0), its plateau, known from the start
        self.a_hold_mps2 = max(0.0, -min(self._a_ref))
        self.a_ref_mps2 = 0.0
        self.f_plan_n = 0.0  # not a force plan: the controller does not read it
        self.done = False
        self.source = REF_NONE

    def reset(self, dv0_mps: float) -> None:
        """Start at crash detection (``dv0_mps`` unused: the table knows the pulse)."""
        self.a_ref_mps2 = 0.0
        self.done = False
        self.source = REF_NONE

    def precrash(self, v_close_mps: float, sigma_mps: float, valid: bool) -> None:
        """Pre-crash information is not used by the table."""

    def occupant_mass(self, mass_kg: float) -> None:
        """The occupant's mass is not used by the table."""

    def step(self, n: int, a_veh_mps2: float, x_obs) -> float:
        """Reference (m/s^2) ``n`` ticks after detection; ``done`` from the end of the table on."""
        if 0 <= n < self._n:
            a = self._a_ref[n]
            self.done = False
        else:
            a = 0.0
            self.done = n >= self._n
        self.a_ref_mps2 = a
        return a

    def a_ref_at(self, n: int) -> float:
        """Table value ``n`` ticks after detection (0 outside it)."""
        return self._a_ref[n] if 0 <= n < self._n else 0.0


class OnlineReference:
    """The on-line ride-down plan (module docstring). Allocates only in ``__init__``.

    Parameters
    ----------
    design : Design
        Validated design with an online reference (``design.reference``, :class:`rt.config.OnlineRef`).
    """

    def __init__(self, design: Design) -> None:
        r = design.reference
        self._ts = design.ts_s
        self._s_plan = r.s_plan_m
        self._v_design = r.v_design_mps
        self._e1 = 1.0 + r.restitution
        self._a_floor = r.a_floor_mps2
        self._kappa = r.shape_factor
        self._da = r.jerk_max_mps3 * design.ts_s
        self._a_max = r.a_max_mps2
        self._a_hold_bar = r.hold_a_bar_mps2
        # 0: no floor from the pulse's longest rest (w * 0 never exceeds a_bar >= a_floor > 0)
        self._inv_t_rest = 0.0 if r.t_rest_max_s is None else 1.0 / r.t_rest_max_s
        self._replan = r.replan_ticks
        self._a_end = r.end_accel_mps2
        self._end_ticks = r.end_ticks
        # speed still to lose (m/s) below which a pre-crash estimate no longer holds the plan open:
        # what the vehicle loses in end_ticks at the end criterion's deceleration, times ten
        self._w_end = 10.0 * r.end_accel_mps2 * r.end_ticks * design.ts_s
        self._n_max = int(round(r.te_max_s / design.ts_s))
        self._k_sigma = r.precrash_k_sigma
        self._ce = RowDot(r.excursion_rows)
        self._e2 = np.zeros(2)  # product buffer of the two rows
        self._pc_ok = False
        self._pc_v = 0.0
        self._pc_sigma = 0.0
        self.reset(0.0)

    def reset(self, dv0_mps: float) -> None:
        """Start at crash detection with the velocity change already seen (m/s, <= 0)."""
        self.dv_mps = dv0_mps if dv0_mps <= 0.0 else 0.0  # also maps NaN to 0
        self.v_rel_mps = 0.0
        self.x_rel_m = 0.0
        self.a_bar_mps2 = self._a_floor
        self.a_mean_mps2 = self._a_floor
        self.a_peak_mps2 = 0.0
        self.a_target_mps2 = 0.0
        self.a_hold_mps2 = 0.0
        self.a_ref_mps2 = 0.0
        self.w_mps = 0.0
        self.f_plan_n = 0.0
        self.pulse_over = False
        self.done = False
        self.source = REF_NONE
        self._seen_floor = False
        self._quiet = 0
        self._pc_pending = False

    def precrash(self, v_close_mps: float, sigma_mps: float, valid: bool) -> None:
        """The latest pre-crash estimate (closing speed, 1-sigma, m/s) and whether it may be used
        (valid, fresh: the core decides). Values are range-checked by the core."""
        self._pc_ok = valid
        self._pc_v = v_close_mps
        self._pc_sigma = sigma_mps

    def occupant_mass(self, mass_kg: float) -> None:
        """The ride-down plan does not use the occupant's mass: the controller tracks the
        deceleration it plans, whatever the mass (:class:`ForcePlanReference` does)."""

    def step(self, n: int, a_veh_mps2: float, x_obs: np.ndarray) -> float:
        """One tick ``n`` ticks after detection with the last vehicle acceleration sample (m/s^2,
        J211 sign) and the observer's state ``x_obs`` (read at re-plan ticks only). Returns
        ``a_ref`` (m/s^2, <= 0)."""
        if n < 0:
            return 0.0
        self.dv_mps += a_veh_mps2 * self._ts
        decel = -a_veh_mps2
        if decel > self.a_peak_mps2:
            self.a_peak_mps2 = decel
            ab = self._kappa * decel
            if ab > self.a_bar_mps2:
                self.a_bar_mps2 = ab
        if decel >= self._a_floor:
            self._seen_floor = True
        if self._seen_floor:
            if decel < self._a_end:
                self._quiet += 1
                # quiet long enough, and not contradicted by a pre-crash speed still to be lost
                if self._quiet >= self._end_ticks and not self._pc_pending:
                    self.pulse_over = True
            else:
                self._quiet = 0
                if decel >= self._a_floor:
                    self.pulse_over = False  # it was a pause between two humps: plan again
        if n % self._replan == 0:
            self._ce(x_obs, self._e2)
            x = self._e2.item(0)
            v = self._e2.item(1)
            if x == x and v == v:  # the core resets a non-finite observer; keep the last values then
                self.x_rel_m = x
                self.v_rel_mps = v
            self._plan()
        # the reference follows the plan at the jerk limit
        a = self.a_ref_mps2
        tgt = -self.a_target_mps2
        da = self._da
        if tgt < a - da:
            a -= da
        elif tgt > a + da:
            a += da
        else:
            a = tgt
        if self.done or n >= self._n_max:
            self.done = True
            a = 0.0
        self.a_ref_mps2 = a
        return a

    def _plan(self) -> None:
        v_rel = self.v_rel_mps
        if self.pulse_over:
            w = 0.0
            if v_rel <= 0.0:
                self.done = True
        else:
            vc = self._e1 * (self._pc_v + self._k_sigma * self._pc_sigma)
            # the pre-crash speed is contradicted once the vehicle has lost more than it
            if self._pc_ok and -self.dv_mps < vc:
                self.source = REF_PRECRASH
                # more than the end criterion's speed still to lose: a quiet spell is a pause
                self._pc_pending = vc + self.dv_mps > self._w_end
            else:
                vc = self._v_design
                self.source = REF_CRASH_SENSOR
                self._pc_pending = False
            w = vc + self.dv_mps
            if w < 0.0:
                w = 0.0
        self.w_mps = w
        s = self._s_plan - self.x_rel_m
        u = w + v_rel
        ab = self.a_bar_mps2
        aw = w * self._inv_t_rest  # the rest of the pulse lasts at most t_rest_max_s
        if aw > ab:
            ab = aw
        self.a_mean_mps2 = ab
        self.a_target_mps2 = self._ride_down(u, w, s, ab)
        # the hand-over's A: the same, with the rest of the pulse no softer than hold_a_bar
        self.a_hold_mps2 = self._ride_down(u, w, s, self._a_hold_bar if self._a_hold_bar > ab else ab)

    def _ride_down(self, u: float, w: float, s: float, a_bar: float) -> float:
        """``A`` of the module docstring (m/s^2, in [0, a_max]) for the occupant's speed ``u`` above
        the vehicle's final one, the vehicle speed ``w`` still to lose, the space left ``s`` and the
        vehicle's assumed mean deceleration ``a_bar``."""
        if u <= 0.0:
            return 0.0
        if s <= 0.0:
            return self._a_max
        a = u * u / (2.0 * (w * w / (2.0 * a_bar) + s))
        return self._a_max if a > self._a_max else a


class ForcePlanReference(OnlineReference):
    """The on-line plan and the belt force it needs (module docstring, "The force plan").
    Allocates only in ``__init__``; ``f_plan_n`` (N) is the force of the last re-plan.

    Parameters
    ----------
    design : Design
        Validated design with a force-plan reference (:class:`rt.config.ForcePlanRef`).
    """

    def __init__(self, design: Design) -> None:
        r = design.reference
        rows = np.asarray(r.plan_rows)
        n = rows.shape[0]
        self._np = n
        self._rows = RowDot(rows)
        self._neg_g = np.array([-g for g in r.plan_force_gain])
        self._c = np.array(r.plan_vehicle_gain, dtype=float)
        self._ef = np.zeros(n)
        self._t = np.zeros(n)
        # the vehicle term's shifted slices for every m, made here: a slice is an object
        self._t_from = [self._t[m:] for m in range(n)]
        self._c_upto = [self._c[1 : n - m + 1] for m in range(n)]  # [0]: c_i for i = 1..n
        self._ts_step = design.ts_s * r.plan_step_ticks
        self._a_bar_min = r.a_bar_min_mps2
        self._f_eq = float(design.model.u_eq[0])
        self._x = np.zeros(design.nx)
        # the mass rule (module docstring); 0: none
        self._m_plan = r.plan_mass_kg
        self._p_mass = r.plan_mass_exponent
        self._r_max = r.plan_mass_ratio_max
        self._s_plan_design = r.s_plan_m
        self.mass_ratio = 1.0
        # the rising rest (module docstring): its rise per sample (0: none) and the ramp's responses
        self._rise = r.rest_jerk_mps3 * self._ts_step
        ramp = plan_ramp_gain(self._c)
        self._r_upto = [ramp[1 : n - p + 1] for p in range(n)]  # [p]: R_(i - p) for i = p + 1..n
        self._u = np.zeros(n)  # product buffer of the rising rest's terms
        self._u_from = [self._u[p:] for p in range(n)]
        super().__init__(design)

    def reset(self, dv0_mps: float) -> None:
        OnlineReference.reset(self, dv0_mps)
        self.mass_ratio = 1.0
        self._s_plan = self._s_plan_design

    def occupant_mass(self, mass_kg: float) -> None:
        """At detection, after :meth:`reset`: the mass estimate (kg; NaN: none) of the
        OccupantClass frame that chose this design sets ``mass_ratio`` ``r`` in ``[1,
        plan_mass_ratio_max]`` (1 without the mass rule or an estimate), the planned space
        ``s_plan_m / r**plan_mass_exponent`` and the force increment's factor ``r``."""
        r = 1.0
        if self._m_plan > 0.0:
            q = mass_kg / self._m_plan  # the model's own occupant's frame gives exactly 1
            if q > 1.0:  # NaN: false
                r = q if q < self._r_max else self._r_max
        self.mass_ratio = r
        self._s_plan = self._s_plan_design / math.pow(r, self._p_mass)

    def step(self, n: int, a_veh_mps2: float, x_obs: np.ndarray) -> float:
        self._x = x_obs  # read by _plan at a re-plan tick
        return OnlineReference.step(self, n, a_veh_mps2, x_obs)

    def _plan(self) -> None:
        OnlineReference._plan(self)
        self._force()

    def _force(self) -> None:
        """``f_plan_n`` from the state ``_x`` and the speed still to lose ``w_mps`` of this re-plan."""
        ef = self._ef
        self._rows(self._x, ef)
        w = self.w_mps
        a = self.a_mean_mps2
        if w > 0.0 and self._rise > 0.0 and a < self._a_bar_min:
            self._rising(w, a, self._a_bar_min)
        elif w > 0.0:
            if a < self._a_bar_min:
                a = self._a_bar_min
            n = self._np
            q = w / (a * self._ts_step)
            m = n if q >= n else int(q)
            t = self._t
            np.copyto(t, self._c_upto[0])
            if m < n:
                tm = self._t_from[m]
                np.subtract(tm, self._c_upto[m], out=tm)
            np.multiply(t, -a, out=t)
            np.add(ef, t, out=ef)
        np.subtract(ef, self._s_plan, out=ef)
        np.divide(ef, self._neg_g, out=ef)
        df = ef.max().item()
        if df == df:  # a non-finite state keeps the last plan (the core resets the observer)
            self.f_plan_n = self._f_eq + df * self.mass_ratio

    def _rising(self, w: float, lo: float, top: float) -> None:
        """Subtract from ``_ef`` the excursion of the rising rest (module docstring): the vehicle
        decelerating at ``clamp(rise k, lo, top)`` in sample ``k`` (m/s^2, ``0 < lo < top``) until
        it has lost ``w`` (m/s), as the response to ``lo`` plus two ramps of slope ``rise`` that
        start where the line passes ``lo`` and ``top`` (the second one taken off)."""
        n = self._np
        s = self._rise
        h = self._ts_step
        r1 = lo / s  # where the line passes lo and top (samples from now; 0 < r1 < r2)
        r2 = top / s
        k1 = _rise_steps(r1, n)
        k2 = _rise_steps(r2, n)
        # m: the whole samples before w is lost (the speed lost over samples 1..m at most w)
        last = k2 if k2 < n else n
        v = 0.0
        m = -1
        k = 0
        while k < last:
            k += 1
            a = s * k
            a = lo if a < lo else (top if a > top else a)
            v += a * h
            if v > w:
                m = k - 1
                break
        if m < 0:
            if k >= n:
                m = n
            else:  # k == k2: the plateau at top
                q = (w - v) / (top * h)
                m = n if q >= n - k2 else k2 + int(q)
        t = self._t
        np.multiply(self._c_upto[0], lo, out=t)
        self._term(self._c_upto, m, lo, np.subtract)
        if k1 <= m:
            self._ramp(k1, r1, m, s, np.add)
        if k2 <= m:
            self._ramp(k2, r2, m, s, np.subtract)
        np.subtract(self._ef, t, out=self._ef)

    def _ramp(self, k: int, r: float, m: int, s: float, op) -> None:
        """``t op=`` the response to ``s max(0, j - r)`` in samples ``j = 1..m`` (``k = ceil(r)``)."""
        self._term(self._r_upto, k, s, op)
        self._term(self._c_upto, k - 1 if k > 0 else 0, s * (k - r), op)
        back = np.add if op is np.subtract else np.subtract
        self._term(self._r_upto, m, s, back)
        self._term(self._c_upto, m, s * (m - r), back)

    def _term(self, table, p: int, g: float, op) -> None:
        """``t[i] op= g table_(i - p)`` for the samples after ``p`` (none past the horizon)."""
        if p < self._np:
            u = self._u_from[p]
            np.multiply(table[p], g, out=u)
            op(self._t_from[p], u, out=self._t_from[p])


def plan_ramp_gain(c) -> np.ndarray:
    """The ramp's responses ``R_i = c_1 + ... + c_i`` (``R_0 = 0``), summed left to right: the
    excursion at sample ``i`` of a vehicle acceleration of ``k`` units in sample ``k`` (``c`` the
    design's ``plan_vehicle_gain``, ``c_0 = 0``). The generated C reads the same table."""
    out = np.zeros(len(c))
    acc = 0.0
    for i in range(1, len(c)):
        acc += float(c[i])
        out[i] = acc
    return out


def _rise_steps(r: float, n: int) -> int:
    """``ceil(r)`` for ``r >= 0`` (0 otherwise), at most ``n + 1`` (past a horizon of ``n`` samples)."""
    if not r > 0.0:
        return 0
    return n + 1 if r >= n + 1 else math.ceil(r)
