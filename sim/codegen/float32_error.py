"""Forward error analysis of the float32 variants of the generated reference step.

The generated ``ab_step.c`` (:mod:`sim.codegen.c_tables`) holds a double step, the Python core's
exact twin, and a float32 step for a target without a double FPU: the observer in delta form
(``ab_observer_step_f``), the controller (``ab_controller_step_f``) and the on-line reference
(``ab_reference_step_f``). The float32 step cannot be compared with the double one bit for bit, and
a tolerance guessed for it would either hide a wrong operation or fail on a correct one. So the
tolerance is derived: this module bounds, per tick of a recorded double run, how far the float32
step may be from it, operation by operation, to first order in the float32 unit roundoff
``u = 2**-24``:

* :func:`float32_error_bound`: the observer state and estimates, the controller integral and the
  force (``ab_step_f``'s observer and controller against exact arithmetic on the design);
* :func:`online_reference_float32_bound`: the on-line reference ``a_ref``, given the observer
  state's bound.

Each bound holds until the first tick where float32 and double may take different branches of a
discontinuous decision (anti-windup, the reference's thresholds): ``valid_ticks``. Only the tests
use it (``tests/test_codegen.py`` checks the compiled float32 C against it); code generation does
not, so it lives apart from the renderers.
"""

from __future__ import annotations

import numpy as np

from sim.codegen.c_tables import delta_form, n_ref, online_constants

U32 = 2.0 ** -24  # float32 unit roundoff (round to nearest)


def _gamma(n: int) -> float:
    return n * U32 / (1.0 - n * U32)


def _gamma_v(n: np.ndarray) -> np.ndarray:
    n = np.asarray(n, dtype=np.float64)
    return n * U32 / (1.0 - n * U32)


def float32_error_bound(design, ref: dict) -> dict:
    """First-order forward error bound of ``ab_step_f`` against exact arithmetic on the design.

    Model. Write one float32 observer step as the exact step applied to the float state plus local
    errors. With ``Phi_k = A`` on stale ticks and ``(I - M C) A`` on fresh ones, the state error
    ``e_k = x^(k) - x(k)`` obeys exactly ``e_k = Phi_k e_(k-1) + s_k`` with the injection

    * stale tick: ``s_k = dp_k`` (the predict error);
    * fresh tick: ``s_k = (I - M C) dp_k + M dr_k + dc_k`` (``dr_k`` the error of the computed
      innovation, a scalar: keeping its direction ``M`` is what makes the bound tight, because the
      large Kalman gain's columns cancel in ``Psi M`` but not in ``|Psi| |M|``).

    So ``e_k = sum_j Psi(k, j) s_j`` with ``Psi(k, j)`` the product of the transition matrices after
    tick j; it depends only on ``m = k - j`` and the phase of j in the (periodic) fresh pattern,
    ``Psi_m^ph``. Componentwise, with the local error bounds maximised over the run:

        |e_k| <= max_a sum_m T_m^((a - m) mod p),   T^0 = |Psi^0 (I-MC)| dp + |Psi^0 M| dr + |Psi^0| dc,
                                                    T^ph = |Psi^ph| dp (stale phases)

    (a ranges over the phase of k). The estimate uses ``Cz Psi`` in place of ``Psi`` plus its own
    rounding. The controller integral sums the chest-estimate error over the integrating ticks S,
    and the errors of an oscillating, decaying observer response largely cancel in that sum, so the
    integral is bounded per source with the sum inside the absolute value (exact for the given S)::

        DI_k <= Ts sum_j sum_c |sum_{i in S, j <= i <= k} (Cz0 Psi(i, j) G_j)_c| s_(j,c)
                + sum_{i in S, i <= k} (Ts (Dz0_i + u |a_ref_i| + 3 u |e_i|) + u |I_c,i|)

    Local errors (u = 2**-24, gamma_n = n u / (1 - n u); the dot-product bound
    ``|fl(a.b) - a.b| <= gamma_n |a|.|b|``; each table rounded once to float32: ``u |coef|``; an input
    rounded and shifted by its equilibrium: ``Ddu = u (|u| + |u_eq| + |du|)``, ``u |u|`` when
    ``u_eq = 0``; gamma_nnz counts the row's nonzero coefficients + 1, because a zero coefficient
    adds an exact zero; magnitudes from the
    double reference run, so the bound is first order in u):

    * predict ``x + Ts (Ad x + Bd du)``: ``dp = Ts (2u + gamma_nnz) (|Ad||x| + |Bd||du|)
      + Ts |Bd| Ddu + 2 u Ts |Ad x + Bd du| + u |x_prior|`` (2u: Ad's and Ts's rounding);
    * innovation: ``dr = (u + gamma_nnz) (|dy| + |C||x_prior| + |D||du|) + Ddy + |D| Ddu``;
    * ``x_prior + M r``: ``dc = 2 u |M||r| + u |x_post|``;
    * estimate: ``(u + gamma_nnz) (|z_eq| + |Cz||x_post| + |Dz||du|) + |Dz| Ddu``.

    Force, per tick (min/max and clip are 1-Lipschitz, so a clipped value errs by at most the
    largest error of its arguments). The controller bound holds while float32 and double take the
    same anti-windup branch, which is guaranteed until the first tick where the double run comes
    within the error bound of a limit (or e within its bound of 0): ``valid_ticks``. After it the
    branches may differ (conditional integration is discontinuous); the observer bounds do not
    depend on the controller (its inputs are the recorded ones) and hold for the whole run::

        Dz_k  = min(e_z,0, sum_(j<=k) sum_c |(Cz0 Psi(k, j) G_j)_c| s_(j,c) + Dz0_k)
        De_k  = Dz_k + u |a_ref,k| + u |e_k|
        DFu_k = K DI_c,k + 3 u K |I_c,k| + 2 u |F_ff| + Kp De_k + 2 u Kp |e_k| + u |F_u,k|
        DF_k  = max(DFu_k, u |F_max|, DF_(k-1) + 2 u df + u (|F_(k-1)| + df))

    ``F_u = (F_ff + K I_c) + Kp e`` is summed in that order (as rt.controller). ``De`` bounds the
    error of the float32 ``e = a_chest - a_ref``: the chest estimate's error ``Dz`` (the chest row of
    the state bound, per tick: the same per-source sums as the integral's without the sum over S, at
    most the run's ``e_z,0``), the a_ref table's rounding and the subtraction's. Kp passes it on
    unreduced, as ``Kp De``: unlike K's, the Kp path does not average the observer's oscillating
    error. K's and Kp's table roundings and the two products give ``u K |I_c|`` and ``u Kp |e|``
    twice each, F_ff's table rounding ``u |F_ff|``, the inner sum's rounding
    ``u |F_ff + K I_c| <= u (|F_ff| + K |I_c|)`` (hence 3 u K and 2 u F_ff) and the outer one
    ``u |F_u|``. With ``Kp = 0`` the Kp terms vanish (``+ 0 e`` adds an exact zero). The same ``De``
    decides where the sign of e may differ between float32 and double.

    Parameters
    ----------
    design : rt.config.Design
    ref : dict of ndarray
        The double reference run over N ticks (see tests/designs.py ``reference_intermediates``):
        ``fresh`` (N,) bool, ``x`` x_post and ``xp`` x_prior (N, nx), ``du`` = u_k - u_eq and ``u``
        (N, nu), ``y``, ``dy``, ``r`` (innovation, 0 when stale), ``a_ref``, ``e``, ``cand``, ``f_u``
        (``F_ff + K cand + Kp e``), ``f`` (N,), ``integrating``, ``active`` (N,) bool, ``f0`` the
        command before the run.

    Returns
    -------
    dict
        ``x`` (nx,) and ``z`` (nz,) bounds over the run, ``integral`` and ``f`` (N,) per-tick bounds,
        ``flip_possible`` (N,) bool: ticks where the double run is so close to a limit (or e to 0)
        that float32 may take the other anti-windup branch; ``valid_ticks``: the integral and force
        bounds hold for ticks ``0 .. valid_ticks - 1``.
    """
    u = U32
    m, o = design.model, design.observer
    nx, nz = design.nx, design.nz
    ts = design.ts_s
    ad, bd = delta_form(design)
    fresh = np.asarray(ref["fresh"], bool)
    n = len(fresh)
    p = design.sensors.encoder_period_ticks
    k0 = int(np.argmax(fresh))
    phase = (np.arange(n) - k0) % p
    if not np.array_equal(fresh, phase == 0):
        raise ValueError(f"the bound needs fresh samples exactly every {p} ticks")
    x, xp, du, uu = (np.abs(ref[k]) for k in ("x", "xp", "du", "u"))
    dy, r = np.abs(ref["dy"]), np.abs(ref["r"])
    x_prev = np.vstack([np.zeros(nx), x[:-1]])
    du_prev = np.vstack([du[0], du[:-1]])  # reset holds u_(k-1) = u_0 - u_eq
    ddu = u * (uu + np.where(m.u_eq != 0.0, np.abs(m.u_eq) + du, 0.0))  # x - 0 is exact
    ddu_prev = np.vstack([ddu[0], ddu[:-1]])
    ddy = u * (np.abs(ref["y"]) + (abs(m.y_eq[0]) + dy if m.y_eq[0] != 0.0 else 0.0))
    # a zero coefficient contributes an exact zero (and adding it is exact): gamma counts nonzeros
    nnz_p = np.count_nonzero(ad, axis=1) + np.count_nonzero(bd, axis=1)  # per row of the predict
    g_r = _gamma(np.count_nonzero(m.C[0]) + np.count_nonzero(m.D[0]) + 1)
    g_z = _gamma_v(np.count_nonzero(m.Cz, axis=1) + np.count_nonzero(m.Dz, axis=1) + 1)
    incr = np.abs(x_prev @ ad.T + du_prev @ bd.T)
    dp = (ts * (2 * u + _gamma_v(nnz_p)) * (x_prev @ np.abs(ad).T + du_prev @ np.abs(bd).T)
          + ts * ddu_prev @ np.abs(bd).T + 2 * u * ts * incr + u * xp)  # (N, nx)
    dr = np.where(fresh, (u + g_r) * (dy + xp @ np.abs(m.C[0]) + du @ np.abs(m.D[0])) + ddy
                  + ddu @ np.abs(m.D[0]), 0.0)
    dc = np.where(fresh[:, None], 2 * u * np.outer(r, np.abs(o.M[:, 0])) + u * x, 0.0)
    dz_loc = ((u + g_z) * (np.abs(m.z_eq) + x @ np.abs(m.Cz).T + du @ np.abs(m.Dz).T)
              + ddu @ np.abs(m.Dz).T)  # (N, nz)

    # responses Psi_m^ph per phase: x bound (sup over the run) and chest rows for the integral
    imc = np.eye(nx) - o.M @ m.C
    phi = (m.A, imc @ m.A)
    dp_max, dr_max, dc_max = dp.max(axis=0), dr.max(), dc.max(axis=0)
    psi = [np.eye(nx) for _ in range(p)]
    t_x = np.zeros((n, p, nx))  # T_m^ph for the state bound
    t_z = np.zeros((n, p, nz))
    rows = np.zeros((p, n, 2 * nx + 1))  # chest row of Psi^ph G, of Psi^0 M, of Psi^0 (dc part)
    for j in range(n):
        for ph in range(p):
            ps = psi[ph]
            if ph == 0:
                pg, pm = ps @ imc, ps @ o.M[:, 0]
                t_x[j, 0] = np.abs(pg) @ dp_max + np.abs(pm) * dr_max + np.abs(ps) @ dc_max
                t_z[j, 0] = (np.abs(m.Cz @ pg) @ dp_max + np.abs(m.Cz @ pm) * dr_max
                             + np.abs(m.Cz @ ps) @ dc_max)
                rows[0, j] = np.concatenate([m.Cz[0] @ pg, [m.Cz[0] @ pm], m.Cz[0] @ ps])
            else:
                t_x[j, ph] = np.abs(ps) @ dp_max
                t_z[j, ph] = np.abs(m.Cz @ ps) @ dp_max
                rows[ph, j, :nx] = m.Cz[0] @ ps
            psi[ph] = phi[1 if (ph + j + 1) % p == 0 else 0] @ ps
    mm = np.arange(n)
    e_x = np.max([t_x[mm, (a - mm) % p].sum(axis=0) for a in range(p)], axis=0)
    e_z = np.max([t_z[mm, (a - mm) % p].sum(axis=0) for a in range(p)], axis=0) + dz_loc.max(axis=0)

    # controller integral: per-source masked sums (S = integrating ticks)
    w = np.asarray(ref["integrating"], bool).astype(float)
    e_abs, cand = np.abs(ref["e"]), np.abs(ref["cand"])
    di = np.zeros(n)  # bound on the error of the integral after tick k
    dcand = np.zeros(n)  # bound on the error of the candidate integral at tick k
    da = np.zeros(n)  # bound on the error of the chest estimate at tick k (per tick, for Kp e)
    for j in range(n):
        rj = rows[phase[j], : n - j]
        if fresh[j]:
            mag = np.concatenate([dp[j], [dr[j]], dc[j]])
        else:
            mag = np.concatenate([dp[j], np.zeros(nx + 1)])
        cs = np.cumsum(w[j:, None] * rj, axis=0)
        di[j:] += np.abs(cs) @ mag
        dcand[j:] += np.abs(cs + (1.0 - w[j:, None]) * rj) @ mag
        da[j:] += np.abs(rj) @ mag
    loc = ts * (dz_loc[:, 0] + u * np.abs(ref["a_ref"]) + 3 * u * e_abs) + u * cand
    di = ts * di + np.cumsum(w * loc)
    dcand = ts * dcand + np.cumsum(w * loc) + (1.0 - w) * loc
    da = np.minimum(da + dz_loc[:, 0], e_z[0])  # e_z,0 is the sup of the same sums: a guard only

    c = design.controller
    k, kp = c.k_n_per_mps, c.kp_n_per_mps2
    f_ff = c.f_pretension_n if c.feedforward == "pretension" else 0.0
    df = c.f_rate_max_n_per_s * ts
    f_u = np.abs(ref["f_u"])
    # the integral restarts at the trigger: only errors after it count
    act = np.asarray(ref["active"], bool)
    k_trig = int(np.argmax(act)) if act.any() else n
    di[:k_trig] = dcand[:k_trig] = 0.0
    out = np.zeros(n)
    flip = np.zeros(n, bool)
    f_u_s, f_s, e_s = (np.asarray(ref[k_], dtype=np.float64) for k_ in ("f_u", "f", "e"))
    dfp, f_prev = 0.0, float(ref["f0"])
    for i in range(n):
        if act[i]:
            de = da[i] + u * abs(ref["a_ref"][i]) + u * e_abs[i]  # error of e = a_chest - a_ref
            dfu = (k * dcand[i] + 3 * u * k * cand[i] + 2 * u * f_ff
                   + kp * de + 2 * u * kp * e_abs[i] + u * f_u[i])
            lim_err = dfp + 2 * u * (abs(f_prev) + df) + u * abs(c.f_max_n)
            margin = min(abs(f_u_s[i] - c.f_max_n), abs(f_u_s[i] - c.f_min_n),
                         abs(f_u_s[i] - (f_prev + df)), abs(f_u_s[i] - (f_prev - df)))
            # the sign of e matters only where the output is cut (f != f_u)
            flip[i] = margin <= dfu + lim_err or (abs(e_s[i]) <= de and f_s[i] != f_u_s[i])
            dfp = max(dfu, u * abs(c.f_max_n), dfp + 2 * u * df + u * (abs(f_prev) + df))
        out[i] = dfp
        f_prev = f_s[i]
    valid = int(np.argmax(flip)) + 1 if flip.any() else n
    return {"x": e_x, "z": e_z, "integral": di, "f": out, "flip_possible": flip, "valid_ticks": valid}


def online_reference_float32_bound(design, seq: dict, e_x: np.ndarray) -> dict:
    """First-order forward error bound of the float32 on-line reference (``ab_reference_step_f``)
    against the double one, over a recorded run, given a bound ``e_x`` (nx,) on the float32
    observer state's error (:func:`float32_error_bound`'s ``x``).

    The double run is replayed with ``rt.reference.OnlineReference`` for its magnitudes. With
    ``u = 2**-24``, ``gamma_n = n u / (1 - n u)``, every constant rounded once to float32 (``u |c|``),
    each input rounded once (``u |a_veh|``, ``u |dv0|``, ``u |v_pc|``, ``u |sigma|``), per operation:

    * ``dv += a ts``: ``E_dv,k = E_dv,k-1 + 3 u |a ts| + u |dv_k|`` (a's, ts's and the product's
      rounding, then the sum's), ``E_dv,0 = u |dv0|`` plus the first step;
    * ``a_peak`` is a running max of the rounded decelerations and rounding is monotone, so it is the
      rounded double peak: ``u a_peak``; ``a_bar = max(a_floor, kappa a_peak)``: ``3 u a_bar``;
      with the longest rest of a pulse, the plan's ``a_mean = max(a_bar, w inv_t_rest)`` (max is
      1-Lipschitz): ``max(E_ab, inv_t_rest E_w + 2 u w inv_t_rest)`` (the constant's and the
      product's rounding), and ``a_mean`` takes ``a_bar``'s place below;
    * the excursion rows on the float32 state: ``E_x/v = |row| e_x + (u + gamma_nnz) |row| |x|``;
    * ``vc = E1 (v_pc + k_sigma sigma)``: ``7 u vc`` (five roundings of positive terms and the two
      constants'); without a usable PreCrash ``u v_design``; ``w = max(vc + dv, 0)`` (max is
      1-Lipschitz): ``E_w = E_vc + E_dv + u |vc + dv|``, 0 once the pulse is over;
    * ``s = S - x``: ``E_s = u S + E_x + u |s|``; ``U = w + v``: ``E_U = E_w + E_v + u |U|``;
      ``t = w^2 / (2 a_bar)``: ``E_t = (w / a_bar) E_w + (t / a_bar) E_ab + 2 u t``; ``D = t + s``:
      ``E_D = E_t + E_s + u D``; ``A = U^2 / (2 D)``: ``E_A = (U / D) E_U + (A / D) E_D + 2 u A``
      (its first-order differential); for ``U <= 0`` (``A = 0``) the float32 ``U`` is at most
      ``E_U``, so ``E_A = E_U^2 / D`` (with ``E_D <= D / 2``); ``min(A, a_max)`` is 1-Lipschitz:
      ``max(E_A, u a_max)`` where it may clip;
    * the jerk-limited follow ``a = median(-A, a - da, a + da)`` is 1-Lipschitz in its three
      arguments (the float32 code computes exactly that median of its rounded values), so
      ``E_a,k = max(E_A, E_a,k-1 + u da + u (|a_k-1| + da))``; ``done`` sets an exact 0.

    The comparisons are exact on the rounded values, so a discrete decision (``decel`` against
    ``a_floor`` or ``end_accel``; at re-plans the PreCrash consistency ``-dv < vc``, the pending
    test ``vc + dv > w_end``, ``s <= 0``, and ``v_rel <= 0`` once the pulse is over) can differ only
    where the double value is within the sum of its two bounds of the threshold: those ticks are
    ``flip_possible``, and the bound holds up to the first one (``valid_ticks``). ``U <= 0`` and
    ``w < 0`` are continuous and need no margin. First order in u (products of two error bounds
    are dropped, except in the ``U <= 0`` case, where the first-order term is zero).

    Parameters
    ----------
    design : rt.config.Design
        With an on-line reference.
    seq : dict
        The recorded double run (tests/designs.py ``closed_loop_sequence``): ``n``, ``a_in``, ``x``,
        ``dv0``, ``pc``.
    e_x : ndarray (nx,)
        Bound on the float32 observer state's error over the run.

    Returns
    -------
    dict
        ``a_ref`` (N,) per-tick bound (m/s^2), ``flip_possible`` (N,) bool, ``valid_ticks``.
    """
    from rt.reference import OnlineReference

    u = U32
    r, ts = design.reference, design.ts_s
    rows = np.asarray(r.excursion_rows)
    g_rows = u + _gamma_v(np.count_nonzero(rows, axis=1))
    c = dict((name, v) for name, v, _ in online_constants(design))
    n_max = n_ref(design)
    nn, a_in, x = np.asarray(seq["n"]), np.asarray(seq["a_in"]), np.asarray(seq["x"])
    v_pc, s_pc, ok_pc = seq["pc"]
    ref = OnlineReference(design)
    n_all = len(nn)
    e_ref = np.zeros(n_all)
    flip = np.zeros(n_all, bool)
    e_dv = e_ab = e_tgt = e_a = a_prev = 0.0

    def near(val: float, thr: float, err: float) -> bool:
        return abs(val - thr) <= err

    for k in range(n_all):
        n = int(nn[k])
        if n < 0:
            continue
        if n == 0:
            ref.reset(seq["dv0"])
            ref.precrash(v_pc, s_pc, ok_pc)
            e_dv, e_tgt, e_a, a_prev = u * abs(ref.dv_mps), 0.0, 0.0, 0.0
        a = float(a_in[k])
        decel = -a
        ref.step(n, a, x[k])
        e_dv += 3 * u * abs(a * ts) + u * abs(ref.dv_mps)
        e_ab = 3 * u * ref.a_bar_mps2
        flip[k] |= near(decel, r.a_floor_mps2, u * (abs(decel) + r.a_floor_mps2))
        flip[k] |= near(decel, r.end_accel_mps2, u * (abs(decel) + r.end_accel_mps2))
        if n % r.replan_ticks == 0:
            xr, vr = ref.x_rel_m, ref.v_rel_mps
            e_xv = np.abs(rows) @ e_x + g_rows * (np.abs(rows) @ np.abs(x[k]))
            ex, ev = float(e_xv[0]), float(e_xv[1])
            w = ref.w_mps
            if ref.pulse_over:
                e_w = 0.0
                flip[k] |= near(vr, 0.0, ev)
            else:
                vc = c["E1"] * (v_pc + r.precrash_k_sigma * s_pc)
                e_vc = 7 * u * vc
                if ok_pc:
                    flip[k] |= near(-ref.dv_mps, vc, e_dv + e_vc)
                    flip[k] |= near(vc + ref.dv_mps, c["W_END"],
                                    e_vc + e_dv + u * abs(vc + ref.dv_mps) + u * c["W_END"])
                if not (ok_pc and -ref.dv_mps < vc):
                    vc, e_vc = r.v_design_mps, u * r.v_design_mps
                e_w = e_vc + e_dv + u * abs(vc + ref.dv_mps)
            s_left = r.s_plan_m - xr
            uu = w + vr
            e_s = u * r.s_plan_m + ex + u * abs(s_left)
            e_u = e_w + ev + u * abs(uu)
            if uu > -e_u:
                flip[k] |= near(s_left, 0.0, e_s)
            inv = c["INV_T_REST"]
            am = ref.a_mean_mps2
            e_am = max(e_ab, inv * e_w + 2 * u * w * inv)  # inv 0 (no floor): e_ab
            if s_left <= 0.0:
                e_aa = u * r.a_max_mps2
            else:
                t = w * w / (2.0 * am)
                e_t = (w / am) * e_w + (t / am) * e_am + 2 * u * t
                dd = t + s_left
                e_d = e_t + e_s + u * dd
                flip[k] |= e_d > 0.5 * dd
                if uu <= 0.0:
                    e_aa = e_u * e_u / dd
                else:
                    aa = uu * uu / (2.0 * dd)
                    e_aa = (uu / dd) * e_u + (aa / dd) * e_d + 2 * u * aa
                if ref.a_target_mps2 + e_aa >= r.a_max_mps2:
                    e_aa = max(e_aa, u * r.a_max_mps2)
            e_tgt = e_aa
        da = c["DA"]
        e_a = max(e_tgt, e_a + u * da + u * (abs(a_prev) + da))
        if ref.done or n >= n_max:
            e_a = 0.0
        a_prev = ref.a_ref_mps2
        e_ref[k] = e_a
    valid = int(np.argmax(flip)) if flip.any() else n_all
    return {"a_ref": e_ref, "flip_possible": flip, "valid_ticks": valid}
