"""Tests of rt.controller: the PI law with saturation, rate limit and anti-windup against a plain-Python
transcription of its equations, the hold before the trigger, the release when the reference says
``done``, NaN. The reference is an input of the controller: these tests give it the table trapezoid of
tests/rt_rig.py (TABLE_REF) and ``done`` from its end on."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from rt_rig import TABLE_REF, TS, rehash

from rt.config import Reference, load_design
from rt.controller import RELEASE_S, Controller

TRAPEZOID = Reference(*(TABLE_REF[k] for k in ("a_opt_mps2", "t0_s", "t1_s", "t2_s", "te_s")))
N_REF = math.ceil(TRAPEZOID.te_s / TS) + 1  # ticks of the trapezoid; done from there on


def ref_at(n):
    """(a_ref m/s^2, done) ``n`` ticks after detection: the trapezoid, then done."""
    return (TRAPEZOID.a_ref_mps2(n * TS), False) if n < N_REF else (0.0, True)


def step(ctrl, n, a, *d):
    """The controller's tick with the trapezoid's reference."""
    ar, done = ref_at(n)
    return ctrl.step(n, ar, done, a, *d)


def reference_controller(des, n0, a_chest, f0, deflection=None, kd=0.0, d_lim=math.inf, hold=None):
    """Plain-Python controller written from the docstring equations (``deflection`` and the
    pretensioner's hand-over floor ``hold`` per tick, m and N)."""
    c = des.controller
    ff = c.f_pretension_n if c.feedforward == "pretension" else 0.0
    integ, f_prev, out = 0.0, f0, []
    df_rel = min(c.f_rate_max_n_per_s * TS, (c.f_max_n - c.f_min_n) * TS / RELEASE_S)
    for i, a in enumerate(a_chest):
        ar, done = ref_at(n0 + i)
        if done:  # release: integral frozen, ramp down to the feedforward level
            f = f_prev if f_prev < ff else max(ff, f_prev - df_rel)
            out.append((f, integ))
            f_prev = f
            continue
        e = a - ar
        cand = integ + TS * e
        f_u = ff + c.k_n_per_mps * cand + c.kp_n_per_mps2 * e
        h = 0.0 if hold is None else hold[i]
        if h > c.f_min_n and f_u < h:  # the hand-over: the integral tracks the held force
            f_u = h
            cand = (h - ff - c.kp_n_per_mps2 * e) / c.k_n_per_mps
        d = 0.0 if deflection is None else deflection[i]
        f = f_u - kd * max(d - d_lim, 0.0)
        f = max(c.f_min_n, min(c.f_max_n, f))
        f = max(f_prev - c.f_rate_max_n_per_s * TS, min(f_prev + c.f_rate_max_n_per_s * TS, f))
        windup = (f < f_u and e > 0) or (f > f_u and e < 0)
        if not windup:
            integ = cand
        out.append((f, integ))
        f_prev = f
    return out


@pytest.mark.parametrize("kp", [None, 0.0], ids=["kp_design", "kp0"])
@pytest.mark.parametrize("ff", ["pretension", "none"])
def test_controller_matches_reference(design_dict, ff, kp):
    ctrl_over = {"feedforward": ff} if kp is None else {"feedforward": ff, "kp_n_per_mps2": kp}
    des = load_design(rehash({**copy.deepcopy(design_dict),
                              "controller": {**design_dict["controller"], **ctrl_over}}))
    if kp is None:  # the synthetic design's own, nonzero Kp: the proportional path is exercised
        assert des.controller.kp_n_per_mps2 > 0.0
    rng = np.random.default_rng(2)
    # long stretches far from the reference drive it into both limits and the rate limit
    a = np.concatenate([rng.normal(0.0, 50.0, 400), rng.normal(-600.0, 50.0, 400),
                        rng.normal(100.0, 30.0, 800), rng.normal(-250.0, 5.0, 1000)])
    ctrl = Controller(des)
    ctrl.reset(200.0)
    ref = reference_controller(des, 0, a, 200.0)
    seen = {"max": False, "min": False, "rate": False}
    prev = 200.0
    for i, ai in enumerate(a):
        f = step(ctrl, i, float(ai))
        assert f == pytest.approx(ref[i][0], abs=1e-9) and ctrl.integral_mps == pytest.approx(ref[i][1])
        seen["max"] |= f == 16000.0
        seen["min"] |= f == 0.0
        seen["rate"] |= abs(abs(f - prev) - 200.0) < 1e-9
        prev = f
    assert all(seen.values()), seen


def test_controller_holds_before_the_trigger_tick(design):
    ctrl = Controller(design)
    ctrl.reset(300.0)
    assert [step(ctrl, n, -1000.0) for n in (-5, -1)] == [300.0, 300.0]
    assert ctrl.integral_mps == 0.0
    assert step(ctrl, 0, -1000.0) != 300.0  # from the trigger on it controls


def test_controller_releases_after_the_reference(design):
    ctrl = Controller(design)
    ctrl.reset(200.0)
    n_ref = N_REF
    for i in range(n_ref):
        step(ctrl, i, 0.0)  # a chest decelerating far less than the reference: the force builds up
    f_te, integ = ctrl.f_cmd_n, ctrl.integral_mps
    assert f_te > 1000.0
    forces = [step(ctrl, n_ref + i, 500.0) for i in range(int(0.05 / TS))]  # rebound-like error
    assert ctrl.integral_mps == integ  # frozen
    assert all(b <= a for a, b in zip([f_te] + forces, forces, strict=False))  # never rises again
    ff = design.controller.f_pretension_n if design.controller.feedforward == "pretension" else 0.0
    assert forces[-1] == pytest.approx(ff)
    per_tick = (design.controller.f_max_n - design.controller.f_min_n) * TS / RELEASE_S
    assert f_te - forces[0] == pytest.approx(min(per_tick, design.controller.f_rate_max_n_per_s * TS))


def test_controller_anti_windup_leaves_saturation_at_once(design):
    ctrl = Controller(design)
    ctrl.reset(200.0)
    for i in range(900):  # far too little deceleration: force runs to f_max and stays
        step(ctrl, i, 0.0)
    assert ctrl.f_cmd_n == 16000.0 and ctrl.limited
    i_sat = ctrl.integral_mps
    assert design.controller.f_pretension_n + 5e5 * i_sat <= 16000.0 + 5e5 * TS * 250.0
    step(ctrl, 900, -2000.0)  # the error changes sign: the force leaves the limit the next tick
    assert ctrl.f_cmd_n < 16000.0


def test_controller_nan_holds(design):
    ctrl = Controller(design)
    ctrl.reset(300.0)
    assert step(ctrl, 5, math.nan) == 300.0 and ctrl.integral_mps == 0.0


def _with_thorax(design, kd, d_lim=0.035):
    from rt.config import Thorax

    return dataclasses.replace(design, thorax=Thorax(deflection_limit_m=d_lim, k_deflection_n_per_m=kd))


def test_deflection_cut_matches_reference(design):
    """F = F_u - k_d (d - d_lim)+ before the limits, the cut counting as a limit for the integral."""
    kd, d_lim = 4.0e5, 0.035
    des = _with_thorax(design, kd, d_lim)
    rng = np.random.default_rng(5)
    n = 1500
    a = np.concatenate([rng.normal(0.0, 30.0, 500), rng.normal(-150.0, 30.0, 1000)])
    # the deflection rises through the limit, stays above it, then falls back below
    d = np.concatenate([np.linspace(0.0, 0.05, 600), np.full(400, 0.05), np.linspace(0.05, 0.0, 500)])
    ctrl = Controller(des)
    ctrl.reset(200.0)
    ref = reference_controller(des, 0, a, 200.0, deflection=d, kd=kd, d_lim=d_lim)
    plain = reference_controller(des, 0, a, 200.0)
    cut = False
    for i in range(n):
        f = step(ctrl, i, float(a[i]), float(d[i]))
        assert f == pytest.approx(ref[i][0], abs=1e-9) and ctrl.integral_mps == pytest.approx(ref[i][1])
        cut |= d[i] > d_lim and f < plain[i][0] - 100.0
    assert cut  # the law was exercised: above the limit the force is lower than the plain PI's


def test_deflection_term_off_is_the_plain_law(design):
    a = np.linspace(0.0, -300.0, 800)
    runs = []
    cases = ((design, False), (_with_thorax(design, 0.0), True), (_with_thorax(design, 1e6), True))
    for des, with_d in cases:
        ctrl = Controller(des)
        ctrl.reset(200.0)
        # deflection below the limit: the cut never acts, whatever k_d is
        runs.append([step(ctrl, i, float(x), 0.02) if with_d else step(ctrl, i, float(x))
                     for i, x in enumerate(a)])
    assert runs[0] == runs[1] == runs[2]


def test_deflection_nan_lowers_the_force_at_the_rate_limit(design):
    des = _with_thorax(design, 1e6)
    ctrl = Controller(des)
    ctrl.reset(5000.0)
    df = des.controller.f_rate_max_n_per_s * TS
    forces = [step(ctrl, i, 0.0, math.nan) for i in range(200)]
    assert all(math.isfinite(f) for f in forces)
    assert forces[0] == pytest.approx(max(des.controller.f_min_n, 5000.0 - df))
    assert forces[-1] == des.controller.f_min_n


def test_controller_follows_done_not_the_tick(design):
    """Release is the reference's ``done``, whenever it comes (the on-line plan ends when the occupant
    has stopped), and only then: the same tick count with ``done`` False keeps integrating."""
    runs = {}
    for end in (300, 700):
        ctrl = Controller(design)
        ctrl.reset(200.0)
        out = []
        for n in range(1000):
            out.append((ctrl.step(n, -250.0, n >= end, -249.9), ctrl.integral_mps))  # e = 0.1
        runs[end] = out
    for end, out in runs.items():
        assert out[end][1] == out[-1][1] == out[end - 1][1]  # frozen from done on
        assert out[end - 1][1] > out[end - 2][1]  # integrating until then
        assert all(b[0] <= a[0] for a, b in zip(out[end:], out[end + 1:], strict=False))
    assert runs[300][400][1] < runs[700][400][1]


def test_pretensioner_hand_over_matches_reference(design):
    """Where the floor is above the PI's force the command is the floor (within the rate limit) and
    the integral is the one that gives it; where it is below, or at or below f_min, it is the plain
    law, bit for bit."""
    rng = np.random.default_rng(7)
    n = 1200
    # a chest decelerating far more than the reference (a pyro's pull): the plain PI winds down
    a = np.concatenate([rng.normal(-300.0, 20.0, 300), rng.normal(-100.0, 20.0, 900)])
    hold = np.zeros(n)
    hold[50:150] = np.linspace(1200.0, 1800.0, 100)  # the stroke: the load cell's force rises
    hold[150:160] = -5.0  # implausible and at or below f_min: holds nothing
    ctrl = Controller(design)
    ctrl.reset(200.0)
    ref = reference_controller(design, 0, a, 200.0, hold=hold)
    plain = reference_controller(design, 0, a, 200.0)
    held = 0
    for i in range(n):
        f = step(ctrl, i, float(a[i]), 0.0, 0.0, float(hold[i]))
        assert f == pytest.approx(ref[i][0], abs=1e-9) and ctrl.integral_mps == pytest.approx(ref[i][1])
        held += hold[i] > 0 and f == pytest.approx(hold[i]) and f > plain[i][0] + 100.0
    assert held > 50  # the floor held where the plain law would have let the force go
    for i in range(50):  # before the stroke: the plain law
        assert ref[i] == plain[i]


def test_pretensioner_hand_over_is_bumpless(design):
    """The tick after the last held one starts from the held force: it moves by the PI's own step
    (K ts e + Kp de), not back to where the plain law had wound down to."""
    c = design.controller
    ctrl = Controller(design)
    ctrl.reset(200.0)
    # the chest beyond the reference by as much as moves the PI by half the rate limit per tick
    e = -0.5 * c.f_rate_max_n_per_s / c.k_n_per_mps
    forces = [step(ctrl, i, ref_at(i)[0] + e, 0.0, 0.0, 1500.0 if i < 100 else 0.0) for i in range(101)]
    assert forces[99] == pytest.approx(1500.0)
    assert forces[100] - forces[99] == pytest.approx(c.k_n_per_mps * TS * e, rel=1e-9)

