"""The force plan's rising rest (``reference.rest_jerk_mps3``, ``rt.reference.ForcePlanReference``).

With it the rest of the pulse the plan assumes builds up from each re-plan at the rate ``j``: the
vehicle decelerates at ``clamp(j h k, a_bar, a_bar_min)`` in sample ``k`` until it has lost ``W``.
The plan computes that vehicle term in closed form (a step and two cut ramps, from the ramp's
responses ``R``); here it is checked against the convolution of the same profile with the
design's impulse responses, computed independently. Then the design file's key, its refusals,
the rule in the loop and the generated C core, bit for bit.
"""

from __future__ import annotations

import copy
import functools
import math

import numpy as np
import pytest
from designs import with_reference

from rt.config import DesignError, load_design
from rt.errors import InputError
from rt.reference import ForcePlanReference, plan_ramp_gain
from sim.common import cbuild

needs_cc = pytest.mark.skipif(not cbuild.have_compiler(), reason="needs a C compiler")

G0 = 9.80665
JERK_G_PER_S = 1500.0
A_BAR_MIN_G = 35.0


@functools.cache
def _rising_design() -> dict:
    """The 50th male's force plan with the rising rest (the 95th male's rate and floor)."""
    from sim.design.design_file import make_design
    from sim.design.settings import DesignSettings
    from sim.model.plant import DesignModel

    return make_design(None, plant=DesignModel(), settings=DesignSettings(
        plan="force", a_bar_min_g=A_BAR_MIN_G, rest_jerk_g_per_s=JERK_G_PER_S))


def rising_design() -> dict:
    return copy.deepcopy(_rising_design())


# ------------------------------------------------------------------------------ the design file
def test_the_design_file_carries_the_rate_in_si_and_only_when_set():
    from sim.design.settings import DesignSettings

    d = rising_design()
    assert d["reference"]["kind"] == "force-plan"
    assert d["reference"]["rest_jerk_mps3"] == JERK_G_PER_S * G0
    assert load_design(d).reference.rest_jerk_mps3 == JERK_G_PER_S * G0
    # without it (the class default) neither the settings' dict nor the design file has the key, so
    # a force plan's file and hash are what they were; a ride-down design never has it
    assert "rest_jerk_g_per_s" not in DesignSettings(plan="force").to_dict()
    assert "rest_jerk_g_per_s" not in DesignSettings(rest_jerk_g_per_s=JERK_G_PER_S).to_dict()
    assert load_design(with_reference(d, rest_jerk_mps3=None)).reference.rest_jerk_mps3 == 0.0


@pytest.mark.parametrize("bad", [0.0, -1.0, 0.1, 2e6, math.inf, math.nan, "1500", True])
def test_the_settings_refuse_a_rate_outside_its_range(bad):
    from sim.design.settings import DesignSettings

    with pytest.raises(InputError, match="rest_jerk_g_per_s") as e:
        DesignSettings(plan="force", rest_jerk_g_per_s=bad)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("bad", [0.0, -1.0, 0.5, 2e7, 1e309, "x"])
def test_the_design_file_refuses_a_rate_outside_its_range(bad):
    with pytest.raises(DesignError, match="rest_jerk_mps3") as e:
        load_design(with_reference(rising_design(), rest_jerk_mps3=bad))
    assert "\n" not in str(e.value)


# ------------------------------------------------------------------------------ the arithmetic
def _reference() -> ForcePlanReference:
    return ForcePlanReference(load_design(rising_design()))


def _convolved(ref: ForcePlanReference, w: float, lo: float, top: float) -> np.ndarray:
    """The vehicle term by brute force: the clamped profile, cut after the last sample whose speed
    lost so far is at most ``w``, convolved with the impulse responses ``c_(j+1) - c_j``."""
    n, h, s = ref._np, ref._ts_step, ref._rise
    k = np.arange(1, n + 1)
    a = np.clip(s * k, lo, top)
    lost = np.cumsum(a * h)
    a = np.where(lost <= w, a, 0.0)
    dc = np.diff(ref._c)
    return np.array([float(np.sum(a[:i + 1] * dc[i::-1])) for i in range(n)])


def _closed_form(ref: ForcePlanReference, w: float, lo: float, top: float) -> np.ndarray:
    ref._ef[:] = 0.0
    ref._rising(w, lo, top)
    return -ref._ef.copy()


def _tolerance(ref: ForcePlanReference, lo: float) -> float:
    """A bound on the two computations' rounding apart (u = eps / 2, to first order in u).

    The closed form adds at most 10 products ``g T`` per sample (a step, two ramps, each cut), ``T``
    a table value (``|T| <= M = max |R|, |c|``) and ``g`` a level or coefficient (``|g| <= A =
    max(lo, top, s n)``: ``s (k - r)`` and ``s (m - r)`` with ``|m - r| <= n``). Each ``g`` is off by
    at most ``u (s r + 2 s |k - r|) <= 3 u A`` (``r = lo / s`` or ``top / s`` rounded, the difference,
    the product; ``s r`` is ``lo`` or ``top``), each product by ``4 u A M``, and each of the 10 sums
    adds ``u`` of at most ``10 A M``: ``140 u A M`` in all. The convolution's profile ``clip(s k, lo,
    top)`` is off by ``u (lo + top) <= 2 u top`` per sample against the closed form's (whose ramps
    start at the rounded ``r``), ``s k`` and each difference ``dc`` by ``u``, and its sum of at most
    n products by ``n u`` of their magnitudes: ``(n + 5) u top sum |dc|`` in all."""
    n, s, top = ref._np, ref._rise, ref._a_bar_min
    u = np.finfo(float).eps / 2
    big = max(top, s * n, lo)
    mags = max(float(np.max(np.abs(plan_ramp_gain(ref._c)))), float(np.max(np.abs(ref._c))))
    return 140 * u * big * mags + (n + 5) * u * top * float(np.sum(np.abs(np.diff(ref._c))))


def test_the_closed_form_is_the_convolution_of_the_clamped_profile():
    ref = _reference()
    top = ref._a_bar_min
    rng = np.random.default_rng(3)
    # W lost on the floor, on the ramp and on the plateau (the edges: the next test)
    cases = [(0.3, 60.0), (2.0, 100.0), (15.6, 50.0), (15.6, 0.99 * top), (40.0, 60.0)]
    cases += [(rng.uniform(0.2, 25.0), rng.uniform(49.0, 0.999 * top)) for _ in range(40)]
    held = 0
    for w, lo in cases:
        got, want = _closed_form(ref, w, lo, top), _convolved(ref, w, lo, top)
        assert np.max(np.abs(got - want)) <= _tolerance(ref, lo), (w, lo)
        if w >= lo * ref._ts_step:  # W not lost within the first sample: a term to compare
            held += 1
            assert np.max(np.abs(want)) > 1e3 * _tolerance(ref, lo)  # the bound is far below it
    assert held >= 40


@pytest.mark.parametrize("rise,w,lo", [
    (None, 70.0, 60.0),    # W not lost within the horizon (it loses at most ~65 m/s): m = n
    (None, 0.01, 60.0),    # W lost within the first sample: m = 0, no term
    (1.0, 15.6, 60.0),     # a slow rise: the line reaches top past the horizon (k2 = n + 1)
    ("int", 15.6, None),   # r1 = 3 and r2 = 20 whole samples
    (1e5, 15.6, 60.0),     # a rise past top within the first sample (k1 = k2 = 1)
])
def test_the_closed_form_holds_at_the_edges_of_its_cases(rise, w, lo):
    ref = _reference()
    top = ref._a_bar_min
    if rise == "int":
        ref._rise = top / 20.0
        lo = 3.0 * ref._rise
    elif rise is not None:
        ref._rise = rise
    got, want = _closed_form(ref, w, lo, top), _convolved(ref, w, lo, top)
    assert np.max(np.abs(got - want)) <= _tolerance(ref, lo)
    assert (np.max(np.abs(want)) == 0.0) == (w < lo * ref._ts_step)


def test_a_speed_lost_before_the_ramp_is_the_floor_held_until_then():
    # W lost within 5.5 samples at a_bar, before the line j h k reaches it: a_bar (c_i - c_(i-5)), the
    # plan without the rising rest at that level
    ref = _reference()
    lo, top, h, m = 200.0, ref._a_bar_min, ref._ts_step, 5
    assert lo / ref._rise > m + 1
    c = ref._c
    want = lo * (c[1:] - np.concatenate([np.zeros(m), c[1:ref._np + 1 - m]]))
    assert np.max(np.abs(_closed_form(ref, 5.5 * lo * h, lo, top) - want)) <= _tolerance(ref, lo)


def test_a_rest_stiff_already_is_the_plan_without_the_rising_rest():
    # once the plan's mean deceleration a_bar (0.6 x the peak) reaches a_bar_min, nothing is left to
    # rise: the same branch as the design without the key, bit for bit; below it the rising rest asks
    # less (a 40 g vehicle: a_bar 24 g against 35 g)
    d = load_design(rising_design())
    with_it = ForcePlanReference(d)
    without = ForcePlanReference(load_design(with_reference(rising_design(), rest_jerk_mps3=None)))
    x = np.random.default_rng(5).standard_normal(d.nx) * 1e-3
    for ref in (with_it, without):
        ref.reset(-1.5)
    forces = []
    for n in range(400):
        a_veh = -40.0 * G0 if n < 200 else -60.0 * G0
        for ref in (with_it, without):
            ref.step(n, a_veh, x)
        forces.append((with_it.f_plan_n, without.f_plan_n))
    forces = np.array(forces)
    assert with_it.a_mean_mps2 >= d.reference.a_bar_min_mps2
    assert np.all(forces[:200, 0] < forces[:200, 1])
    assert np.array_equal(forces[200:, 0], forces[200:, 1])


# ------------------------------------------------------------------------------ in the loop, and in C
def _run(design, controller="python", pulse="hv56"):
    import sim.codegen.c_firmware  # noqa: F401  (registers the C core)
    from sim.crash.pulses import parse_pulse
    from sim.loop.closed_loop import run_closed_loop
    from sim.model.plant import DesignModel

    return run_closed_loop(parse_pulse(pulse).with_duration(0.1), design, plant=DesignModel(),
                           controller=controller)


def test_a_slowly_building_pulse_gets_less_force_early_from_the_rising_rest():
    # the 56 km/h haversine builds its deceleration over 50 ms: the plan that assumes its stiffest rest
    # at once asks more force in the first 20 ms after detection than the one that lets it rise
    rising = _run(rising_design())
    at_once = _run(with_reference(rising_design(), rest_jerk_mps3=None))
    f1, f0 = rising.extra["f_cmd_n"], at_once.extra["f_cmd_n"]
    start = int(np.flatnonzero(f1 != f0)[0])  # the first re-plan after detection
    early = slice(start, start + 200)
    assert float(np.mean(f1[early])) < float(np.mean(f0[early]))


@needs_cc
@pytest.mark.parametrize("pulse", ["hv56", "bs64_stiff"])
def test_the_c_core_plans_the_rising_rest_bit_for_bit(pulse):
    runs = {c: _run(rising_design(), controller=c, pulse=pulse) for c in ("python", "c")}
    for key in ("f_cmd_n", "a_ref_mps2", "a_chest_est_mps2", "deflection_est_m", "state"):
        assert np.array_equal(runs["c"].extra[key], runs["python"].extra[key]), key
    at_once = _run(with_reference(rising_design(), rest_jerk_mps3=None), controller="c", pulse=pulse)
    assert not np.array_equal(at_once.extra["f_cmd_n"], runs["c"].extra["f_cmd_n"])  # the rise shows
