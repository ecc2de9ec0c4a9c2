"""Control design: Kalman gain cross-checks, loop margins two ways (pure integral and PI), the K and Kp
rules, design.json round trip and errors."""

from __future__ import annotations

import copy
import json
import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from rt.config import design_hash, load_design
from rt.enums import TICK_S
from rt.errors import InputError
from sim.crash.pulses import parse_pulse
from sim.design.controller import PERIOD, loop_response, margins_control, margins_sweep
from sim.design.design_file import PAPER_K, control_design, make_design
from sim.design.detection import detection_tick, per_pulse_detection_tick, per_pulse_rule
from sim.design.json_file import read_design, write_design
from sim.design.observer import NoiseModel, gain_filterpy, gain_scipy_dare
from sim.design.settings import DesignSettings
from sim.model.plant import DesignModel

warnings.filterwarnings("ignore", message=".*stability_margins.*")


@pytest.fixture(scope="module")
def cd(plant):
    return control_design(plant, DesignSettings())


@pytest.fixture(scope="module", params=["plain", "payout-bias"])
def cdx(request, plant):
    """Both observer variants: 31 states (29 and the encoder's 2-tick measurement age), and 32 with the
    pay-out bias (plant side of the loop 31)."""
    if request.param == "plain":
        return control_design(plant, DesignSettings())
    return control_design(plant, DesignSettings(noise=NoiseModel(sigma_bias_m=1e-3)))


@pytest.fixture(scope="module")
def design(plant, cd):
    """The paper's design (objective a3ms: its reference is the pulse's optimal profile, untouched by
    the thorax search), for the tests of the design file's content."""
    return make_design(parse_pulse("ncap56"), plant=plant, settings=DesignSettings(objective="a3ms"))


def test_cti_objective_is_the_default_for_real_devices_and_keeps_the_loop(plant, design):
    """make_design's default for a real actuator is the thorax objective: the same observer and gains
    as the a3ms design, a reference and force limit chosen on the design model (choose_thorax)."""
    cti = make_design(parse_pulse("ncap56"), plant=plant)
    assert cti["meta"]["settings"]["objective"] == "cti" and design["meta"]["settings"]["objective"] == "a3ms"
    assert cti["observer"] == design["observer"]
    assert cti["controller"]["k_n_per_mps"] == design["controller"]["k_n_per_mps"]
    assert cti["controller"]["f_max_n"] <= design["controller"]["f_max_n"]
    assert cti["reference"] != design["reference"]
    with pytest.raises(InputError, match="design objective"):
        DesignSettings(objective="comfort")


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_kalman_gain_dlqe_vs_scipy_dare_vs_filterpy(cdx):
    kd, om = cdx.kd, cdx.om
    m_scipy = gain_scipy_dare(kd, om.C)
    m_fp, n_iter = gain_filterpy(kd, om.C)
    e_scipy, e_fp = _rel(kd.M, m_scipy), _rel(kd.M, m_fp)
    print(f"\nfilter gain M ({om.nx} x 1): |M_dlqe - M_scipy| / |M| = {e_scipy:.2e}, "
          f"|M_dlqe - M_filterpy| / |M| = {e_fp:.2e} after {n_iter} filterpy cycles")
    assert e_scipy <= 1e-8
    assert e_fp <= 1e-8
    # python-control returns the PREDICTOR gain of the lifted model: A^p M; the file holds L = A M
    import control

    q = 1e-5
    lp, _, _ = control.dlqe(kd.Ap, np.eye(om.nx), om.C / q, kd.Qp, np.array([[kd.R / q**2]]))
    assert _rel(np.asarray(lp) / q, kd.Ap @ kd.M) <= 1e-8
    assert _rel(kd.L, om.A @ kd.M) <= 1e-12
    # error dynamics at the encoder rate and at the tick (rt.config checks both)
    assert kd.rho < 1.0
    assert np.max(np.abs(np.linalg.eigvals((np.eye(om.nx) - kd.M @ om.C) @ om.A))) < 1.0


def test_plant_part_of_the_bias_model_is_the_plain_model(plant):
    """The loop analysis takes ``om.plant`` as the plant: it must be the 29-state model exactly."""
    from sim.design.observer import observer_model
    from sim.model.linear import linearize

    lti = linearize(plant)
    plain, bias = observer_model(lti), observer_model(lti, bias=True)
    assert (plain.nx, bias.nx, bias.n_bias, bias.plant.nx) == (29, 30, 1, 29)
    for name in ("A", "B", "C", "D", "Cz", "Dz"):
        assert np.array_equal(getattr(bias.plant, name), getattr(plain, name)), name
    assert bias.C[0, -1] == 1.0 and bias.A[-1, -1] == 1.0 and not np.any(bias.Cz[:, -1])
    assert not np.any(bias.A[-1, :-1]) and not np.any(bias.A[:-1, -1]) and not np.any(bias.B[-1])
    assert plain.plant is plain


def test_measurement_age_states_delay_the_output(plant):
    """With age a, the model's y is the pay-out of a ticks ago: the age states shift C x along, they
    enter neither z nor the inputs, and the bias model's plant part keeps them."""
    from sim.design.observer import observer_model
    from sim.model.linear import linearize

    lti = linearize(plant)
    plain = observer_model(lti)
    for age in (1, 2, 3):
        om = observer_model(lti, age_ticks=age)
        assert om.nx == plain.nx + age and om.n_age == age
        assert np.array_equal(om.A[:29, :29], plain.A) and np.array_equal(om.B[:29], plain.B)
        assert not np.any(om.B[29:]) and not np.any(om.Cz[:, 29:]) and not np.any(om.A[:29, 29:])
        rng = np.random.default_rng(age)
        x, xs = np.zeros(om.nx), []
        for _ in range(12):
            xs.append(x[:29].copy())
            x = om.A @ x + om.B @ (rng.normal(size=2) * np.array([100.0, 50.0]))
        xs.append(x[:29].copy())
        assert float((om.C @ x)[0]) == pytest.approx(float((plain.C @ xs[-1 - age])[0]), rel=1e-12, abs=1e-15)
        bias = observer_model(lti, age_ticks=age, bias=True)
        assert bias.nx == om.nx + 1 and bias.plant.nx == om.nx and bias.C[0, -1] == 1.0
        assert np.array_equal(bias.plant.C, om.C)


def test_design_uses_the_delays_of_the_schedule():
    """The one design's delays are the schedule's (sim.design.schedule), recorded in the file; its
    margins are of the loop with them and meet the targets; a larger stated budget lengthens the
    command delay (a different loop, smaller margins at the same gains)."""
    from rt._generated import design_tables
    from sim.design.can_timing import analyse_dbc
    from sim.design.schedule import schedule_delays

    d = design_tables.as_dict()
    dl = schedule_delays(d["schedule"]["exec_budget_us"])
    assert d["schedule"] == dl.to_design()
    # by hand from the DBC's response times: the first tick boundary at or after the arrival
    wcrt_us = {f["name"]: f["wcrt_s"] * 1e6 for f in analyse_dbc()["frames"]}
    by_hand = {k: math.ceil(wcrt_us[k] / 100.0 - 1e-9) for k in ("BeltEncoder", "CrashSensor")}
    cmd_ticks = math.ceil((d["schedule"]["exec_budget_us"] + wcrt_us["ActuatorCmd"]) / 100.0 - 1e-9)
    assert d["sensors"]["encoder_age_ticks"] == dl.encoder_age_ticks == by_hand["BeltEncoder"]
    assert d["sensors"]["accel_age_ticks"] == dl.accel_age_ticks == by_hand["CrashSensor"]
    assert d["actuator"]["delay_ticks"] == dl.actuator_delay_ticks == cmd_ticks - 1
    m = d["meta"]["settings"]["margins"]
    assert m["stable"] and m["gm_db"] >= 6.0 and m["pm_deg"] >= 40.0
    # a command that reaches the actuator exactly at a tick boundary is applied there; a hair later, a tick on
    edge_us = 200.0 - wcrt_us["ActuatorCmd"]
    assert schedule_delays(edge_us).command_delay_ticks == 2
    assert schedule_delays(edge_us + 0.5).command_delay_ticks == 3
    with pytest.raises(InputError, match="execution budget"):
        schedule_delays(0.0)


def test_command_delay_costs_gain_margin(plant):
    """The same gains on the loop with one more tick of command delay: less gain margin (the loop the
    margins are of is the delayed one)."""
    from sim.design.controller import margins_control
    from sim.design.observer import kalman_gains, observer_model
    from sim.model.linear import linearize

    lti = linearize(plant)
    st = DesignSettings()
    k, kp = 4000.0, 10.0
    gm = []
    for d in (0, 1, 2):
        om = observer_model(lti, bandwidth_hz=st.bandwidth_hz, age_ticks=2, delay_ticks=d)
        gm.append(margins_control(om, kalman_gains(om, st.noise, 2).M, k, kp).gm_db)
    assert gm[0] > gm[1] > gm[2]


def test_chosen_k_meets_margins_two_ways(cdx, cd):
    """K rule, on the pure integral loop (Kp = 0)."""
    a = margins_control(cdx.om, cdx.kd.M, cdx.k_n_per_mps)
    b = margins_sweep(cdx.om, cdx.kd.M, cdx.k_n_per_mps)
    print(f"\nK = {cdx.k_n_per_mps:.4g} N/(m/s), Kp = 0: python-control GM {a.gm_db:.3f} dB "
          f"PM {a.pm_deg:.2f} deg; own sweep GM {b.gm_db:.3f} dB PM {b.pm_deg:.2f} deg; "
          f"rho_cl {a.rho_cl:.6f} / {b.rho_cl:.6f}")
    for m in (a, b):
        assert m.stable and m.gm_db >= 6.0 - 1e-6 and m.pm_deg >= 40.0
    assert abs(a.gm_db - b.gm_db) <= 0.02
    assert (math.isinf(a.pm_deg) and math.isinf(b.pm_deg)) or abs(a.pm_deg - b.pm_deg) <= 0.1
    assert abs(a.rho_cl - b.rho_cl) <= 1e-9
    # the rule: K is the largest meeting both on the plain observer's loop (2 % above fails); a
    # pay-out-bias design takes that K and meets the margins on its own loop (checked above)
    assert not margins_control(cd.om, cd.kd.M, 1.02 * cdx.k_n_per_mps).meets(6.0, 40.0)
    assert cdx.k_n_per_mps == cd.k_n_per_mps
    assert cdx.margins_integral == a


def test_margins_without_a_crossover_are_equal_after_a_pickle():
    """A loop with no gain crossover has w_gc = nan; the same margins read back from the design
    cache's pickle (a new nan object) are still the same margins, and any other field differs."""
    import pickle

    from sim.design.controller import Margins
    m = Margins(gm_db=35.5, pm_deg=math.inf, w_gc_rps=math.nan, w_pc_rps=120.0, stable=True,
                rho_cl=0.99)
    back = pickle.loads(pickle.dumps(m))
    assert back.w_gc_rps is not m.w_gc_rps and back == m
    assert replace(m, w_gc_rps=1.0) != m and replace(m, w_pc_rps=math.nan) != m
    assert replace(m, stable=False) != m and m != "margins"


def test_chosen_kp_maximises_the_gain_margin_two_ways(cdx, cd):
    """Kp rule: at the design K, the PI loop's margins agree between python-control and the own sweep,
    meet the targets, and GM is at a maximum over Kp (a 5 % step either way does not raise it)."""
    k, kp = cdx.k_n_per_mps, cdx.kp_n_per_mps2
    a = margins_control(cdx.om, cdx.kd.M, k, kp)
    b = margins_sweep(cdx.om, cdx.kd.M, k, kp=kp)
    print(f"\nK = {k:.4g} N/(m/s), Kp = {kp:.4g} N/(m/s^2): python-control GM {a.gm_db:.3f} dB "
          f"PM {a.pm_deg:.2f} deg; own sweep GM {b.gm_db:.3f} dB PM {b.pm_deg:.2f} deg; "
          f"Kp = 0: GM {cdx.margins_integral.gm_db:.3f} dB")
    assert kp > 0 and cdx.margins == a
    for m in (a, b):
        assert m.stable and m.gm_db >= 6.0 and m.pm_deg >= 40.0
    assert abs(a.gm_db - b.gm_db) <= 0.02
    assert (math.isinf(a.pm_deg) and math.isinf(b.pm_deg)) or abs(a.pm_deg - b.pm_deg) <= 0.1
    assert abs(a.rho_cl - b.rho_cl) <= 1e-9
    # the P term buys gain margin at the same K (the reason it is there)
    assert a.gm_db >= cdx.margins_integral.gm_db + 3.0
    if cdx is cd:  # the rule runs on the plain observer's loop; a bias design takes its Kp
        for f in (0.95, 1.05):
            assert margins_control(cd.om, cd.kd.M, k, f * kp).gm_db <= a.gm_db + 1e-3
    assert kp == cd.kp_n_per_mps2


def test_given_gains_are_taken_as_given(plant, cd):
    """Overrides skip the rules and need not meet the margins: the paper's K alone is the pure
    integral loop (unstable here, reported, not raised); a given Kp is kept, with the K rule."""
    cp = control_design(plant, DesignSettings(), k_n_per_mps=PAPER_K)
    assert cp.k_n_per_mps == PAPER_K and cp.kp_n_per_mps2 == 0.0 and not cp.margins.stable
    assert cp.margins == margins_control(cd.om, cd.kd.M, PAPER_K)
    cg = control_design(plant, DesignSettings(), kp_n_per_mps2=40.0)
    assert cg.k_n_per_mps == cd.k_n_per_mps and cg.kp_n_per_mps2 == 40.0 and cg.kp_rule == "given"
    assert cg.margins == margins_control(cd.om, cd.kd.M, cd.k_n_per_mps, 40.0)
    # a bias design with a given K takes no Kp rule on the bias loop either
    cb = control_design(plant, DesignSettings(noise=NoiseModel(sigma_bias_m=1e-3)), k_n_per_mps=2000.0)
    assert cb.kp_n_per_mps2 == 0.0 and cb.om.nx == 32


def test_integral_only_setting_gives_kp_zero(plant, cd):
    st = DesignSettings(proportional=False)
    ci = control_design(plant, st)
    assert ci.kp_n_per_mps2 == 0.0 and ci.k_n_per_mps == cd.k_n_per_mps
    assert ci.margins == ci.margins_integral == cd.margins_integral
    d = make_design(parse_pulse("ncap56"), plant=plant, settings=st)
    assert d["controller"]["kp_n_per_mps2"] == 0.0 and load_design(d).controller.kp_n_per_mps2 == 0.0


def test_paper_gain_margins_reported_consistently(cdx):
    a = margins_control(cdx.om, cdx.kd.M, PAPER_K)
    b = margins_sweep(cdx.om, cdx.kd.M, PAPER_K)
    print(f"\npaper K = 5e5: python-control GM {a.gm_db:.2f} dB PM {a.pm_deg:.2f} deg stable {a.stable} "
          f"(rho {a.rho_cl:.4f}); own sweep GM {b.gm_db:.2f} dB PM {b.pm_deg:.2f} deg stable {b.stable}")
    assert a.stable == b.stable
    assert abs(a.rho_cl - b.rho_cl) <= 1e-9
    for x, y, tol in ((a.gm_db, b.gm_db, 0.05), (a.pm_deg, b.pm_deg, 0.2)):
        assert (math.isinf(x) and math.isinf(y)) or abs(x - y) <= tol  # inf: no crossover either way
    # on this plant the paper's gain destabilizes the loop (GM/PM of an unstable loop are not margins)
    assert not a.stable


def test_loop_response_matches_lifted_state_space(cdx):
    """The two margin paths agree pointwise: separate blocks vs the monolithic lifted loop."""
    import control

    from sim.design.controller import lifted_loop

    w = np.array([1.0, 30.0, 360.0, 3000.0])
    for kp in (0.0, cdx.kp_n_per_mps2):
        phi, gam, h = lifted_loop(cdx.om, cdx.kd.M, cdx.k_n_per_mps, kp)
        sys = control.ss(phi, gam, -h, np.zeros((1, 1)), PERIOD * cdx.om.ts_s)
        ref = np.array([sys(np.exp(1j * x * PERIOD * cdx.om.ts_s)) for x in w]).ravel()
        got = loop_response(cdx.om, cdx.kd.M, cdx.k_n_per_mps, w, kp)
        assert np.max(np.abs(got - ref)) <= 1e-9 * np.max(np.abs(ref))


def test_design_json_round_trip(tmp_path, plant, design):
    p = write_design(tmp_path / "design.json", design)
    d = load_design(p)
    assert d.hash == design["hash"] == design_hash(json.loads(p.read_text()))
    age = d.sensors.encoder_age_ticks
    assert age == DesignSettings().delays.encoder_age_ticks == 2
    assert d.nx == 29 + age and d.sensors.encoder_period_ticks == 2 and d.sensors.encoder_resolution_m == 1e-5
    assert read_design(p, plant=plant)["hash"] == design["hash"]
    meta = design["meta"]
    assert meta["plant_sha256"] == plant.params.sha256
    for key in ("noise", "k_rule", "kp_rule", "margins", "margins_integral_only", "paper_k_margins",
                "detection_tick"):
        assert key in meta["settings"]
    assert d.controller.k_n_per_mps == design["controller"]["k_n_per_mps"] > 0
    assert d.controller.kp_n_per_mps2 == design["controller"]["kp_n_per_mps2"] > 0
    assert d.reference.a_opt_mps2 == design["reference"]["a_opt_mps2"] > 0


def test_design_file_errors(tmp_path, plant, design):
    bad = copy.deepcopy(design)
    bad["version"] = 1  # the format before kp_n_per_mps2
    del bad["controller"]["kp_n_per_mps2"]
    bad["hash"] = design_hash(bad)
    (tmp_path / "v.json").write_text(json.dumps(bad))
    with pytest.raises(InputError, match=r"version 1 is not supported \(expected 6; regenerate it with "
                                         r"'activebelt design'\)"):
        read_design(tmp_path / "v.json")
    tampered = copy.deepcopy(design)
    tampered["controller"]["k_n_per_mps"] *= 2.0
    (tmp_path / "t.json").write_text(json.dumps(tampered))
    with pytest.raises(InputError, match="hash mismatch"):
        read_design(tmp_path / "t.json")
    p = write_design(tmp_path / "ok.json", design)
    other = DesignModel(plant.params.replace(pretension_n=60.0))
    with pytest.raises(InputError, match=r"design was made for plant [0-9a-f]{64} but the current plant "
                                         r"parameters hash to [0-9a-f]{64}"):
        read_design(p, plant=other)
    with pytest.raises(InputError, match="cannot read design file"):
        read_design(tmp_path / "missing.json")


def test_infeasible_reference_and_te_outside_pulse(plant, cd, monkeypatch):
    """The reference's errors reach make_design's caller. The control part of a design depends on no
    reference setting (s0_m, te_s), so these runs take the nominal one instead of designing the
    observer and gains again for settings that only differ there."""
    import sim.design.design_file as design_file

    def nominal_control_design(plant_, settings, *overrides):
        assert replace(settings, s0_m=DesignSettings().s0_m, te_s=None) == DesignSettings()
        assert overrides == (None, None)
        return cd

    monkeypatch.setattr(design_file, "control_design", nominal_control_design)
    pulse = parse_pulse("ncap56")
    with pytest.raises(InputError, match="infeasible: dx <= S0"):
        make_design(pulse, plant=plant, settings=DesignSettings(s0_m=0.001))
    with pytest.raises(InputError, match="outside the pulse"):
        make_design(pulse, plant=plant, settings=DesignSettings(te_s=5.0))


def test_detection_tick_is_the_core_rule(design, one_design):
    """detection_tick is the tick at which the core's state machine (rt.state_machine: the vehicle
    lost crash_detect_dv_mps within the window) first fires on the crash sensor's noise-free samples:
    with the per-pulse (clairvoyant) rule the per-pulse design carries, and with the one design's."""
    from rt.state_machine import StateMachine
    from sim.devices.sensors import Accelerometer

    pulse = parse_pulse("ncap56")
    st = DesignSettings()
    st_pp = per_pulse_rule(st)
    k_pp = per_pulse_detection_tick(pulse)
    assert k_pp == detection_tick(pulse, st_pp)
    for d, rule, k in ((design, st_pp, k_pp), (one_design, st, detection_tick(pulse, st))):
        sm = StateMachine(load_design(d))
        sm.activate(0)
        age = st.delays.accel_age_ticks  # the core sees a sample this many ticks late
        acc = Accelerometer(0.0, st.accel_period_ticks, age_ticks=age)
        for i in range(k + 1):
            a = acc.step(i, float(pulse.a_mps2[i]))
            if a is not None:
                sm.accel_sample(a, i)
        assert sm.detect_tick == k and (k - age) % st.accel_period_ticks == 0
        assert -sm.dv_window_mps >= rule.crash_detect_dv_mps
        # the confirmation delay adds to it tick for tick
        assert detection_tick(pulse, replace(rule, crash_detect_delay_ticks=50)) == k + 50
    assert k_pp < detection_tick(pulse, st)  # the yardstick knows the crash is coming
    assert design["meta"]["settings"]["detection_tick"] == k_pp
    k = k_pp
    ref = design["reference"]
    assert ref["kind"] == "table" and ref["t0_s"] == 0.0
    assert ref["te_s"] == pytest.approx(pulse.te_s - k * TICK_S, abs=1e-12)


def test_detection_does_not_fire_below_the_threshold():
    """A pulse whose velocity change stays below crash_detect_dv_mps never fires: a one-line error."""
    with pytest.raises(InputError, match="does not fire on it"):
        detection_tick(parse_pulse("haversine:dv_kph=5,duration_ms=120"), DesignSettings())


def test_the_one_designs_force_cap_is_its_controllers_limit_and_never_below_the_safe_level(plant):
    """f_cap_n sets the one design's controller.f_max_n; a cap below f_fallback_n (the SAFE level,
    which the design file holds within the controller's range) is refused in one line, where it was
    once raised to the fallback without a word."""
    capped = make_design(None, plant=plant, settings=DesignSettings(f_cap_n=3000.0, f_fallback_n=3000.0))
    assert (capped["controller"]["f_max_n"], capped["controller"]["f_fallback_n"]) == (3000.0, 3000.0)
    assert make_design(None, plant=plant)["controller"]["f_max_n"] == DesignSettings().f_cap_n == 4000.0
    for bad in (3000.0, -1.0, float("nan"), float("inf"), "4000", True):
        with pytest.raises(InputError, match=r"^design f_cap_n .*: expected a finite number of newtons >= "
                                             r"f_fallback_n \(4000 N"):
            DesignSettings(f_cap_n=bad)
    assert DesignSettings(f_cap_n=None).f_cap_n is None
    for bad in (-1.0, float("nan"), float("inf"), "4000", None):
        with pytest.raises(InputError, match=r"^design f_fallback_n .*: expected a finite number of newtons"):
            DesignSettings(f_fallback_n=bad)
