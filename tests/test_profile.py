"""Tests of sim.design.profile: the optimal trapezoidal chest-acceleration reference (paper 3.3).

Signs follow docs/REFERENCE.md: vehicle and reference accelerations are negative in a frontal crash,
dx > 0 is the chest moving forward relative to the vehicle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid, trapezoid

from rt.enums import TICK_S
from rt.errors import InputError
from sim.common.constants import G0 as G
from sim.design.profile import Profile, optimal_profile, profile_from_pulse

DT = TICK_S  # 100 us, the firmware tick and the pulse grid


def _grid(t_end):
    return np.arange(0.0, t_end + DT / 2, DT)


def _bump(t, t_c, width, peak):
    """Smooth compact bump peak * sin^2 on [t_c - width/2, t_c + width/2] (zero outside)."""
    x = (t - (t_c - width / 2)) / width
    return np.where((x >= 0) & (x <= 1), peak * np.sin(np.pi * np.clip(x, 0, 1)) ** 2, 0.0)


# Closed-form crash pulses (Huang; Varat & Husher), J211 sign: negative = vehicle decelerating.
def half_sine():
    t = _grid(0.15)
    T, dv = 0.09, 56 / 3.6
    A = dv * math.pi / (2 * T)  # delta-v of A sin(pi t/T) is 2 A T / pi
    return t, np.where(t <= T, -A * np.sin(math.pi * np.clip(t, 0, T) / T), 0.0)


def haversine():
    t = _grid(0.15)
    T, dv = 0.1, 56 / 3.6
    A = 2 * dv / T  # delta-v of A (1 - cos(2 pi t/T))/2 is A T / 2
    return t, np.where(t <= T, -A * 0.5 * (1 - np.cos(2 * math.pi * np.clip(t, 0, T) / T)), 0.0)


def triangle_late():
    # Asymmetric triangle, peak 40 g at 70 ms of 100 ms (late, stiff end of the crush).
    t = _grid(0.15)
    T, tp, A = 0.1, 0.07, 40 * G
    a = np.where(t <= tp, -A * t / tp, -A * np.clip((T - t) / (T - tp), 0, None))
    return t, np.where(t <= T, a, 0.0)


def trapezoid_pulse():
    t = _grid(0.15)
    A = 30 * G
    a = -A * np.clip(np.minimum(t / 0.015, (0.095 - t) / 0.03), 0, 1)
    return t, a


def two_step():
    # Bi-slope / two-step: 15 g for 40 ms, then 32 g for 40 ms (stepped, discontinuous).
    t = _grid(0.15)
    a = np.where(t < 0.04, -15 * G, np.where(t < 0.08, -32 * G, 0.0))
    a[0] = 0.0
    return t, a


def multi_hump():
    # "Realistic" frontal pulse: early rail hump, engine-block hump, late firewall hump and a small
    # elastic rebound (positive) that makes the velocity minimum come before the end.
    t = _grid(0.2)
    a = (
        -_bump(t, 0.020, 0.030, 22 * G)
        - _bump(t, 0.050, 0.040, 38 * G)
        - _bump(t, 0.085, 0.035, 26 * G)
        + _bump(t, 0.125, 0.030, 4 * G)
    )
    return t, a


SHAPES = {
    "half_sine": half_sine,
    "haversine": haversine,
    "triangle_late": triangle_late,
    "trapezoid": trapezoid_pulse,
    "two_step": two_step,
    "multi_hump": multi_hump,
}


def _te_min_velocity(t, a):
    return float(t[np.argmin(cumulative_trapezoid(a, t, initial=0.0))])


def _brute_force(t, a, s0, s1, te, t1_min=0.0):
    """Independent optimum: exhaustive search over a (t1, t2) grid, zoomed in twice (``t1 >= t1_min``).

    For each (t1, t2) the unit trapezoid r is sampled on the pulse grid, its area and the vehicle
    delta-v are found by numerical (trapezoid) integration, a_opt = -delta_v / area makes
    dv(te) = 0, and dx comes from two cumulative trapezoid sums of a_ref - a_veh. The smallest
    a_opt over feasible pairs is a grid upper bound on the true optimum. The optimum often sits at
    the tip of a thin feasible sliver (S0 and S1 both active), so the search runs on a 0.5 ms grid
    over the whole triangle t0 <= t1 <= t2 <= te, then 0.1 ms around the 4 best coarse pairs
    (any within 3 % of the best), then 20 us around the best so far. Loops run over t1; each
    t1 handles all its t2 at once (a row of the double loop).
    """
    keep = t <= te + 1e-9
    tt, aa = t[keep], a[keep]
    h = np.diff(tt)
    dv_veh = trapezoid(aa, tt)

    def cumtrapz_rows(y):
        return np.concatenate(
            [np.zeros((y.shape[0], 1)), np.cumsum(0.5 * h * (y[:, 1:] + y[:, :-1]), axis=1)], axis=1
        )

    def row(t1, t2s):
        t2s = t2s[t2s >= t1 - 1e-12]
        if t2s.size == 0:
            return np.empty((0, 3))
        with np.errstate(divide="ignore", invalid="ignore"):
            up = tt / t1 if t1 > 0 else np.full_like(tt, np.inf)
            down = (te - tt[None, :]) / (te - t2s[:, None])
        down = np.where((te - t2s[:, None]) > 0, down, np.inf)
        r = np.minimum(np.minimum(up[None, :], down), 1.0)
        a_opt = -dv_veh / trapezoid(r, tt, axis=1)
        dx = cumtrapz_rows(cumtrapz_rows(-a_opt[:, None] * r - aa[None, :]))
        ok = (dx.max(axis=1) <= s0) & (dx.min(axis=1) >= -s1)
        return np.column_stack([a_opt[ok], np.full(ok.sum(), t1), t2s[ok]])

    def search(t1s, t2s):
        """Feasible (a_opt, t1, t2) rows, sorted by a_opt."""
        t1s = np.unique(np.append(t1s[t1s >= t1_min], t1_min)) if t1_min > 0 else t1s
        out = np.concatenate([row(t1, t2s) for t1 in t1s])
        return out[np.argsort(out[:, 0])]

    def window(c, half, step):
        return np.unique(np.round(np.clip(np.arange(c - half, c + half + 1e-9, step), 0, te), 10))

    grid = np.unique(np.append(np.arange(0.0, te, 5e-4), te))
    coarse = search(grid, grid)
    assert coarse.size, "brute force found nothing feasible"
    found = [coarse[:1]]
    for _, c1, c2 in coarse[:4][coarse[:4, 0] <= coarse[0, 0] * 1.03]:
        found.append(search(window(c1, 2.5e-3, 1e-4), window(c2, 2.5e-3, 1e-4))[:1])
    _, c1, c2 = min(f[0].tolist() for f in found if f.size)
    last = search(window(c1, 4e-4, 2e-5), window(c2, 4e-4, 2e-5))
    return float(min(last[0, 0], *(f[0, 0] for f in found if f.size)))


def _check_constraints(p: Profile, t, a, tol_dx=1e-4, tol_dv=1e-3):
    """Independent check: integrate a_ref - a_veh on a 10 us grid with cumulative trapezoids."""
    tf = np.arange(p.t0_s, p.te_s + 5e-7, 1e-5)
    tf[-1] = min(tf[-1], p.te_s)
    da = np.asarray(p.a_ref(tf)) - np.interp(tf, t, a)
    dv = cumulative_trapezoid(da, tf, initial=0.0)
    dx = cumulative_trapezoid(dv, tf, initial=0.0)
    assert dx.max() <= p.s0_m + tol_dx, f"max dx {dx.max():.5f} m > S0 {p.s0_m}"
    assert dx.min() >= -p.s1_m - tol_dx, f"min dx {dx.min():.5f} m < -S1 {-p.s1_m}"
    assert abs(dv[-1]) <= tol_dv, f"dv(te) {dv[-1]:.4g} m/s"
    # The profile's own reported extrema agree with the independent integration.
    assert abs(dx.max() - p.max_dx_m) <= tol_dx
    assert abs(dx.min() - p.min_dx_m) <= tol_dx
    return dx, dv


# Each shape at the paper's S0 = 0.2 m (mostly S1 and te bind) and at a tighter S0 where S0 binds
# too (chosen between the smallest feasible S0 and the max dx of the 0.2 m optimum). The two-step
# pulse has no such band: its smallest feasible S0 equals the max dx of its S1-bound optimum.
BRUTE_CASES = [(shape, 0.2) for shape in SHAPES] + [
    ("half_sine", 0.04),
    ("haversine", 0.19),
    ("triangle_late", 0.03),
    ("trapezoid", 0.06),
    ("multi_hump", 0.06),
]


@pytest.mark.parametrize("shape, s0", BRUTE_CASES)
def test_matches_brute_force_and_meets_constraints(shape, s0):
    t, a = SHAPES[shape]()
    te = _te_min_velocity(t, a)
    p = optimal_profile(t, a, s0_m=s0)
    assert p.te_s == pytest.approx(te, abs=1e-9)
    bf = _brute_force(t, a, s0, 1e-3, te)
    # The brute force is a grid upper bound, so ours may be lower, but not by more than 0.5 %;
    # ours above it by more than 0.5 % would mean a missed (non-global) optimum.
    assert abs(p.a_opt_mps2 - bf) <= 0.005 * bf, f"{shape}: {p.a_opt_mps2:.3f} vs brute {bf:.3f}"
    _check_constraints(p, t, a)
    assert p.t0_s <= p.t1_s <= p.t2_s <= p.te_s
    assert p.a_opt_mps2 > 0
    assert abs(p.dv_end_mps) <= 1e-9


def test_closed_form_square_pulse():
    # Square pulse a_veh = -A on [0, T], te = T. For any trapezoid, dv(te) = 0 gives
    # a_opt = A T / ((T + w) / 2) = 2 A T / (T + w) with w = t2 - t1 <= T, so a_opt >= A, with
    # equality only for w = T (t1 = 0, t2 = T). That rectangle is a_ref = a_veh, so da = 0 and
    # dx = 0 everywhere: feasible for any S0 > 0, S1 >= 0. Hence a_opt = A, t1 = 0, t2 = T.
    A, T = 25 * G, 0.08
    t = _grid(T)
    a = np.full_like(t, -A)
    p = optimal_profile(t, a, s0_m=0.05, s1_m=0.0)
    assert p.a_opt_mps2 == pytest.approx(A, rel=1e-6)
    assert p.t1_s == pytest.approx(0.0, abs=1e-6)
    assert p.t2_s == pytest.approx(T, abs=1e-6)
    assert abs(p.max_dx_m) <= 1e-9 and abs(p.min_dx_m) <= 1e-9


@pytest.mark.parametrize("s0", [0.02, 0.05, 0.1, 0.2, 0.4])
def test_closed_form_front_loaded_triangle(s0):
    # a_veh = -A (1 - t/T) on [0, T], te = T, delta-v = -A T / 2, so a_opt = A T / (T + w).
    # (i) For fixed w, dx is non-decreasing in t1, so t1 = 0 gives the smallest max dx; with
    # t1 = 0, da = A(1 - t/T) - a_opt r is >= 0 until the plateau crosses a_veh and <= 0 after
    # (on the ramp-down a_opt/(T - w) = A T/(T^2 - w^2) > A/T), and dv(T) = 0, so dv >= 0 and dx
    # rises monotonically: max dx = dx(T) and min dx = 0 (S1 never binds).
    # (ii) dx(T) = int_0^T (T - s) da ds = A T^2/3 - a_opt [T w - w^2/2 + (T - w)^2/3]
    #            = A T^2 u^2 / (6 (1 + u)),  u = w / T,  which rises from 0 (u = 0: a_ref = a_veh)
    # to A T^2 / 12 (u = 1). (iii) So the largest feasible w solves u^2 = c (1 + u), c = 6 S0/(A T^2):
    # u = (c + sqrt(c^2 + 4 c)) / 2, capped at 1; a_opt = A / (1 + u), t1 = 0, t2 = u T.
    A, T = 40 * G, 0.1
    t = _grid(T)
    a = -A * (1 - t / T)
    c = 6 * s0 / (A * T * T)
    u = min(1.0, (c + math.sqrt(c * c + 4 * c)) / 2)
    p = optimal_profile(t, a, s0_m=s0)
    assert p.a_opt_mps2 == pytest.approx(A / (1 + u), rel=1e-6)
    assert p.t1_s == pytest.approx(0.0, abs=1e-6)
    assert p.t2_s == pytest.approx(u * T, abs=1e-6)
    assert p.min_dx_m >= -1e-12
    assert p.max_dx_m == pytest.approx(min(s0, A * T * T / 12), rel=1e-6)


@pytest.mark.parametrize(
    "shape, s0_low", [("half_sine", 0.002), ("triangle_late", 0.002), ("multi_hump", 0.045)]
)
def test_larger_s0_never_larger_a_opt(shape, s0_low):
    # s0_low: just above the smallest feasible S0 of the shape (0.0006 m, < 1e-4 m, 0.0438 m).
    t, a = SHAPES[shape]()
    s0s = np.geomspace(s0_low, 0.45, 15)
    a_opts = [optimal_profile(t, a, s0_m=s0).a_opt_mps2 for s0 in s0s]
    assert all(b <= a_ * (1 + 1e-9) for a_, b in zip(a_opts, a_opts[1:], strict=False)), a_opts
    # And the sweep is not trivially flat: small S0 must cost deceleration.
    assert a_opts[0] > a_opts[-1] * 1.05


def test_a_ref_shape_and_to_dict():
    t, a = half_sine()
    p = optimal_profile(t, a)
    assert p.a_ref(-0.01) == 0.0 and p.a_ref(p.te_s + 0.01) == 0.0
    assert isinstance(p.a_ref(0.05), float)
    mid = 0.5 * (p.t1_s + p.t2_s)
    assert p.a_ref(mid) == pytest.approx(-p.a_opt_mps2)
    inside = np.linspace(p.t0_s + 1e-6, p.te_s - 1e-6, 101)
    assert np.all(p.a_ref(inside) < 0)
    assert p.a_ref(np.zeros((2, 3))).shape == (2, 3)
    d = p.to_dict()
    assert set(d) >= {"a_opt_mps2", "t0_s", "t1_s", "t2_s", "te_s", "s0_m", "s1_m", "max_dx_m"}
    assert all(isinstance(v, float) for v in d.values())


def test_explicit_t0_te_off_grid():
    # t0, te need not be samples; the result still meets the constraints (checked independently).
    t, a = trapezoid_pulse()
    p = optimal_profile(t, a, t0_s=0.00025, te_s=0.09455)
    assert p.t0_s == 0.00025 and p.te_s == 0.09455
    _check_constraints(p, t, a)


def test_profile_from_pulse_uses_pulse_fields():
    t, a = multi_hump()

    class P:
        t_s, a_mps2, te_s = t, a, 0.1

    p = profile_from_pulse(P(), s0_m=0.15)
    q = optimal_profile(t, a, s0_m=0.15, te_s=0.1)
    assert p == q


# ---- bad input -------------------------------------------------------------------------------


def _ok():
    return half_sine()


@pytest.mark.parametrize(
    "mutate, kw, needle",
    [
        (lambda t, a: (t, np.where(np.arange(a.size) == 5, np.nan, a)), {}, "non-finite"),
        (lambda t, a: (np.where(np.arange(t.size) == 7, np.inf, t), a), {}, "non-finite"),
        (lambda t, a: (t, a[:-1]), {}, "length mismatch"),
        (lambda t, a: (t * np.where(t > 0.05, 1.3, 1.0), a), {}, "non-uniform"),
        (lambda t, a: (t[::-1].copy(), a), {}, "not strictly increasing"),
        (lambda t, a: (t, a), {"s0_m": 0.0}, "s0_m must be > 0"),
        (lambda t, a: (t, a), {"s0_m": -0.1}, "s0_m must be > 0"),
        (lambda t, a: (t, a), {"s1_m": -1e-3}, "s1_m must be >= 0"),
        (lambda t, a: (t, a), {"te_s": 0.5}, "outside the pulse"),
        (lambda t, a: (t, a), {"t0_s": 0.05, "te_s": 0.05}, "te must be after t0"),
        (lambda t, a: (t, a), {"t0_s": 0.06, "te_s": 0.05}, "t0_s=0.06 >= te_s=0.05"),
        (lambda t, a: (t, a), {"t0_s": -0.01}, "outside the pulse"),
        (lambda t, a: (t, -a), {"te_s": 0.09}, "does not decrease"),
        (lambda t, a: (t, -a), {}, "time of minimum vehicle velocity"),
        (lambda t, a: (t, a), {"s0_m": math.nan}, "s0_m must be finite"),
    ],
)
def test_bad_input_raises(mutate, kw, needle):
    t, a = mutate(*_ok())
    with pytest.raises(InputError) as exc:
        optimal_profile(t, a, **kw)
    msg = str(exc.value)
    assert needle in msg
    assert "\n" not in msg


def test_infeasible_s0_names_constraint_and_smallest_s0():
    t, a = multi_hump()
    with pytest.raises(InputError) as exc:
        optimal_profile(t, a, s0_m=0.02)
    msg = str(exc.value)
    assert "S0" in msg and "smallest S0" in msg and "\n" not in msg
    s0_min = float(msg.rsplit("about", 1)[1].split()[0])
    # The suggested S0 must work, and a clearly smaller one must not.
    optimal_profile(t, a, s0_m=s0_min * 1.001)
    with pytest.raises(InputError):
        optimal_profile(t, a, s0_m=s0_min * 0.9)


def test_infeasible_s1_names_constraint():
    # A pulse that only starts after 30 ms: any reference starting at t0 = 0 pushes the chest back
    # into the seat first, by more than S1 = 0 allows.
    t = _grid(0.15)
    a = -_bump(t, 0.07, 0.08, 35 * G)
    with pytest.raises(InputError) as exc:
        optimal_profile(t, a, s1_m=0.0)
    msg = str(exc.value)
    assert "S1" in msg and "smallest S1" in msg
    s1_min = float(msg.rsplit("about", 1)[1].split()[0])
    optimal_profile(t, a, s1_m=s1_min * 1.01)


# ---- the largest search ----------------------------------------------------------------------


@pytest.mark.parametrize("s0", [0.2, 0.05])
def test_largest_search_0p2s_pulse(s0):
    # 0.2 s half-sine (56 km/h) on the 100 us grid with te = 0.2 s: the largest search (2000 plateau
    # lengths x 2001 samples) still meets the constraints. benchmarks/bench_profile.py times it.
    t = _grid(0.2)
    a = -(56 / 3.6) * math.pi / (2 * 0.2) * np.sin(math.pi * t / 0.2)
    p = optimal_profile(t, a, s0_m=s0, te_s=0.2)
    assert p.te_s == 0.2 and p.t0_s <= p.t1_s <= p.t2_s <= p.te_s
    _check_constraints(p, t, a)


# ---- the built-in pulses of sim.crash.pulses (if that module is there) -----------------------------


@pytest.mark.parametrize("name", ["ncap56", "odb64"])
def test_builtin_pulses(name):
    try:
        from sim.crash.pulses import parse_pulse

        pulse = parse_pulse(name)
    except Exception as exc:  # noqa: BLE001 - any failure of the other module means "not ready"
        pytest.skip(f"sim.crash.pulses.parse_pulse({name!r}) not usable yet: {exc!r}")
    p = profile_from_pulse(pulse)
    assert p.te_s == pytest.approx(pulse.te_s)
    _check_constraints(p, np.asarray(pulse.t_s), np.asarray(pulse.a_mps2))
    # Lower bound: the mean deceleration over [t0, te] (rectangle); upper: the pulse peak.
    mean = -trapezoid(pulse.a_mps2[pulse.t_s <= pulse.te_s], pulse.t_s[pulse.t_s <= pulse.te_s])
    mean /= pulse.te_s
    assert mean * (1 - 1e-6) <= p.a_opt_mps2 <= -np.min(pulse.a_mps2)


@pytest.mark.parametrize("shape, s0", [("half_sine", 0.2), ("trapezoid", 0.06), ("multi_hump", 0.2)])
@pytest.mark.parametrize("ramp", [0.01, 0.025])
def test_shortest_ramp_is_met_and_optimal(shape, s0, ramp):
    t, a = SHAPES[shape]()
    te = _te_min_velocity(t, a)
    free = optimal_profile(t, a, s0_m=s0)
    p = optimal_profile(t, a, s0_m=s0, ramp_min_s=ramp)
    assert p.t1_s - p.t0_s >= ramp - 1e-9
    assert p.a_opt_mps2 >= free.a_opt_mps2 * (1 - 1e-9)  # a constraint more: never a lower plateau
    _check_constraints(p, t, a)
    bf = _brute_force(t, a, s0, 1e-3, te, t1_min=ramp)
    assert abs(p.a_opt_mps2 - bf) <= 0.005 * bf, f"{shape}: {p.a_opt_mps2:.3f} vs brute {bf:.3f}"


def test_zero_ramp_is_the_paper_problem():
    t, a = SHAPES["half_sine"]()
    assert optimal_profile(t, a, ramp_min_s=0.0) == optimal_profile(t, a)


@pytest.mark.parametrize("ramp", [-0.01, math.nan, 0.5])
def test_bad_ramp_raises(ramp):
    t, a = _ok()
    with pytest.raises(InputError, match="ramp_min_s"):
        optimal_profile(t, a, ramp_min_s=ramp)
