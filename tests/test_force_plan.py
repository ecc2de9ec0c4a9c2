"""The force plan (``reference.kind = "force-plan"``): its prediction, its level, its C twin and what it buys.

The plan's claim (rt/reference.py, "The force plan"): on the design's linear model, the force it
returns is the LOWEST level that, held from now on, keeps the predicted chest excursion within
``s_plan_m`` at every sample. Checked here against a direct simulation of that model, then the C
core against the Python core bit for bit on the real plant, then the protection on the training
pulses against the ride-down one design.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from rt.config import DesignError, design_hash, load_design
from rt.enums import ACTIVE
from rt.reference import ForcePlanReference

SETTINGS = {"plan": "force"}


@pytest.fixture(scope="module")
def plan_design(plant):
    from sim.design.design_file import make_design
    from sim.design.settings import DesignSettings

    return make_design(None, plant=plant, settings=DesignSettings(**SETTINGS))


def _excursions(d, x, f_n, a_veh_mps2, n_acc_ticks):
    """Excursion at the plan's samples, by stepping the design's discrete model: the state ``x``,
    the force ``f_n`` held, the vehicle at ``a_veh_mps2`` for ``n_acc_ticks`` ticks and then at rest."""
    r = d.reference
    h, n = r.plan_step_ticks, len(r.plan_force_gain)
    A, B = np.asarray(d.model.A), np.asarray(d.model.B)
    e0 = np.asarray(r.excursion_rows)[0]
    out = []
    for k in range(1, h * n + 1):
        du = np.array([f_n - d.model.u_eq[0], a_veh_mps2 if k - 1 < n_acc_ticks else 0.0])
        x = A @ x + B @ du
        if k % h == 0:
            out.append(float(e0 @ x))
    return np.array(out)


def test_the_plans_force_is_the_lowest_that_keeps_the_predicted_space(plan_design):
    d = load_design(plan_design)
    r = d.reference
    ref = ForcePlanReference(d)
    ref.reset(0.0)
    rng = np.random.default_rng(3)
    # a state from the model under a crash-like input, so the prediction starts from a moving chest
    x = np.zeros(d.nx)
    for _ in range(300):
        x = d.model.A @ x + d.model.B @ np.array([rng.uniform(0, 2000), -250.0])
    ref.w_mps = 0.0  # W = 0: only the chest's own motion and the force
    ref._x = x
    ref._force()
    f = ref.f_plan_n
    e = _excursions(d, x.copy(), f, 0.0, 0)
    # the plan is exact on the model: its worst sample sits on the space. The two sides differ only
    # by rounding: sums of ~1e3 products of terms up to ~1 m (1e3 * 2.2e-16 ~ 2e-13 m) and the
    # division by |g| >= 6e-6 m/N (a relative 1e-16): 1e-9 m is four orders above that
    assert e.max() == pytest.approx(r.s_plan_m, abs=1e-9)
    # 1 N less breaks the space somewhere (|g| >= ~6e-6 m/N at the first samples: 1 N is >= 1e-9 m)
    assert _excursions(d, x.copy(), f - 1.0, 0.0, 0).max() > r.s_plan_m


@pytest.mark.parametrize("a", [300.0, 500.0])
def test_the_vehicle_term_is_the_model_held_deceleration(plan_design, a):
    d = load_design(plan_design)
    r = d.reference
    ref = ForcePlanReference(d)
    ref.reset(0.0)
    x = np.zeros(d.nx)
    ref._x = x
    # the plan's mean deceleration ahead (a_mean: the peak's term or the longest rest's, whichever is
    # larger), below a_bar_min (40 g) at 300 and above it at 500: the plan takes max(a_mean, a_bar_min).
    # The peak's own term is left at the floor, so a plan that read it instead would miss.
    ref.a_mean_mps2 = a
    assert ref.a_bar_mps2 == r.a_floor_mps2 < r.a_bar_min_mps2 < 500.0
    a_used = max(a, r.a_bar_min_mps2)
    w = 5.0  # m/s still to lose
    ref.w_mps = w
    ref.pulse_over = False
    # _plan re-derives w from the PreCrash or design speed: the force part alone, with w set
    ForcePlanReference._force(ref)
    h = r.plan_step_ticks
    m = int(w / (a_used * d.ts_s * h))
    e = _excursions(d, x.copy(), ref.f_plan_n, -a_used, m * h)
    assert e.max() == pytest.approx(r.s_plan_m, abs=1e-9)


def test_the_loader_refuses_a_plan_that_a_force_cannot_serve(plan_design):
    bad = copy.deepcopy(plan_design)
    bad["reference"]["plan_force_gain"][3] = 0.0
    bad["hash"] = design_hash(bad)
    with pytest.raises(DesignError, match="plan_force_gain must be < 0"):
        load_design(bad)
    bad = copy.deepcopy(plan_design)
    bad["reference"]["plan_vehicle_gain"][0] = 1e-9
    bad["hash"] = design_hash(bad)
    with pytest.raises(DesignError, match=r"plan_vehicle_gain\[0\] must be 0"):
        load_design(bad)


def test_a_ride_down_designs_settings_record_no_plan_keys(one_design):
    assert one_design["reference"]["kind"] == "online"
    assert "plan" not in one_design["meta"]["settings"]


def test_the_c_core_runs_the_force_plan_bit_for_bit(plan_design, plant):
    import sim.codegen.c_firmware  # noqa: F401 (registers the C core)
    from sim.crash.pulses import parse_pulse
    from sim.loop.firmware_side import FirmwareSide
    from sim.loop.frame_loop import run_frame_loop
    from sim.loop.plant_side import PlantSide

    d = load_design(plan_design)
    out = {}
    for ctl in ("python", "c"):
        side = PlantSide(parse_pulse("ncap56"), d, plant=plant, seed=1)
        fw = FirmwareSide(d, record_ticks=side.n_ticks, controller=ctl)
        run_frame_loop(side, fw)
        out[ctl] = fw.records().copy()
    rp, rc = out["python"], out["c"]
    assert (rp["state"] == ACTIVE).any()
    for f in rp.dtype.names:
        if f != "t_step_ns":  # each core's own step time
            assert np.array_equal(rp[f], rc[f]), f


@pytest.mark.parametrize("pulse", ["ncap56", "fw50"])
def test_the_force_plan_protects_better_than_the_ride_down_plan(plan_design, one_design, pulse):
    """Measured (docs/ARCHITECTURE.md, "Why the force plan"): CTI 0.755 -> 0.661 on ncap56,
    0.654 -> 0.569 on fw50, within the 0.2 m space. The assertion is the direction, with the space
    kept; odb64, where the force plan is worse (0.596 -> 0.617), is stated there, not hidden."""
    import activebelt.api as api

    cti = {}
    for name, des in (("plan", plan_design), ("ride-down", one_design)):
        s = api.simulate(api.run_spec(pulse=pulse, restraint="controlled", design=des)).summary
        cti[name] = s["cti"]
        if name == "plan":
            assert s["chest_excursion_max_m"] <= 0.2
    assert cti["plan"] < cti["ride-down"], cti


def test_the_pretensioner_hand_over_floors_the_planned_force(plan_design):
    """With a force plan the controller's force is the plan's, or the hand-over's floor while the
    pretensioner strokes, whichever is higher; the integral stays 0 (rt.controller)."""
    from rt.config import load_design
    from rt.controller import Controller

    ctrl = Controller(load_design(plan_design))
    ctrl.reset(200.0)
    f = [ctrl.step(i, -100.0, False, -100.0, 0.0, 900.0, 1500.0 if i < 40 else 0.0) for i in range(80)]
    assert f[30] == 1500.0 and f[39] == 1500.0 and ctrl.integral_mps == 0.0
    assert f[79] == 900.0  # the stroke over: the plan's force (at the rate limit in between)
