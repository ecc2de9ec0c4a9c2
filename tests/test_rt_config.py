"""Tests of rt.config: loading a design (file or dict), every rejection with its one-line message, the
observer stability checks, both reference kinds (the on-line plan's every key, the table's profile), on
the synthetic design of tests/rt_rig.py."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from rt_rig import ONLINE_REF, make_design, rehash

from rt.config import DesignError, design_hash, load_design


def test_load_design_roundtrip_through_json_file(tmp_path, design_dict):
    p = tmp_path / "design.json"
    p.write_text(json.dumps(design_dict, indent=1))
    d = load_design(p)
    assert d.hash == design_dict["hash"] and d.nx == 6
    assert d.model.A.flags.c_contiguous and not d.model.A.flags.writeable
    assert d.model.A.dtype == np.float64
    assert load_design(str(p)).hash == d.hash
    with_meta = rehash({**copy.deepcopy(design_dict), "meta": {"note": "free-form"}})
    assert load_design(with_meta).hash == with_meta["hash"] != d.hash
    with pytest.raises(ValueError):
        d.model.A[0, 0] = 1.0
    # numpy content hashes like its JSON form (the producer may hash before writing)
    np_form = copy.deepcopy(design_dict)
    np_form["model"]["A"] = np.array(np_form["model"]["A"])
    assert design_hash(np_form) == design_dict["hash"]


def _bad(design_dict, mutate, fix_hash=True):
    d = copy.deepcopy(design_dict)
    mutate(d)
    if fix_hash:
        rehash(d)
    return d


def _set(sec, key, v):
    def f(d):
        if sec is None:
            d[key] = v
        else:
            d[sec][key] = v
    return f


def _del(sec, key):
    def f(d):
        del (d if sec is None else d[sec])[key]
    return f


def _unstable(d):
    d["observer"]["M"] = [[0.0]] * d["sizes"]["nx"]
    d["observer"]["L"] = [[0.0]] * d["sizes"]["nx"]
    d["model"]["A"] = (1.01 * np.eye(d["sizes"]["nx"])).tolist()


def _armed(dv=0.5, window=100, arm=5.6):
    def f(d):
        d["safety"].update(precrash_arm_mps=arm, crash_detect_armed_dv_mps=dv,
                           crash_detect_armed_window_ticks=window)
    return f


BAD_CASES = [
    # detection armed by PreCrash: all three keys or none, a window the accel samples fill
    (lambda d: d["safety"].__setitem__("precrash_arm_mps", 5.6), True,
     "design.safety needs all of precrash_arm_mps, crash_detect_armed_dv_mps, "
     "crash_detect_armed_window_ticks"),
    (_armed(window=105), True,
     "crash_detect_armed_window_ticks must be a multiple of sensors.accel_period_ticks"),
    (_armed(window=10_000), True, "at most crash_detect_window_ticks"),
    (_armed(dv=0.0), True, "precrash_arm_mps and crash_detect_armed_dv_mps must be > 0"),
    (_set(None, "version", 5), False, "design file version 5 is not supported (expected 6; regenerate it "
     "with 'activebelt design')"),
    (_set(None, "version", 3), True, "design file version 3 is not supported (expected 6; regenerate it with "
     "'activebelt design')"),
    (_set(None, "format", "other"), False, "not an activebelt design"),
    (_set("controller", "f_max_n", 17000.0), False, "design hash mismatch: file says "),
    (_del("safety", "e2e_window_ticks"), True, "design.safety is missing key 'e2e_window_ticks'"),
    (_del(None, "actuator"), True, "design is missing key 'actuator'"),
    (_set("controller", "k_gain", 1.0), True, "design.controller has unknown key 'k_gain'"),
    (_set("sizes", "nu", 3), True, "design.sizes.nu = 3, the core needs 2"),
    (lambda d: d["model"]["A"].pop(), True, "design.model.A has shape (5, 6), expected (6, 6)"),
    (lambda d: d["observer"]["M"].pop(), True, "design.observer.M has shape (5, 1), expected (6, 1)"),
    (lambda d: d["model"]["B"][0].__setitem__(0, float("nan")), True, "design.model.B has non-finite"),
    (_set("controller", "k_n_per_mps", float("inf")), True, "design.controller.k_n_per_mps is not finite"),
    (_set("controller", "k_n_per_mps", -5e5), True, "k_n_per_mps = -500000.0 must be > 0"),
    (_set("controller", "kp_n_per_mps2", float("inf")), True,
     "design.controller.kp_n_per_mps2 is not finite"),
    (_set("controller", "kp_n_per_mps2", -30.0), True, "kp_n_per_mps2 = -30.0 must be >= 0"),
    (_del("controller", "kp_n_per_mps2"), True, "design.controller is missing key 'kp_n_per_mps2'"),
    (_set("controller", "f_max_n", 0.0), True, "f_max_n = 0.0 must be > f_min_n = 0.0"),
    (_set("controller", "f_min_n", -1.0), True, "f_min_n = -1.0 must be >= 0"),
    (_set("controller", "f_fallback_n", 20000.0), True, "f_fallback_n = 20000.0 is outside [f_min_n"),
    (_set("controller", "feedforward", "full"), True, "feedforward = 'full', expected"),
    (_set("reference", "kind", "clairvoyant"), True,
     "design.reference.kind = 'clairvoyant', expected 'online', 'force-plan' or 'table'"),
    (_set("safety", "crash_detect_dv_mps", 0.0), True, "crash_detect_dv_mps must be > 0"),
    (_set("safety", "crash_detect_dv_mps", -0.5), True, "crash_detect_dv_mps must be > 0"),
    (_set("safety", "crash_detect_window_ticks", 2.0), True, "crash_detect_window_ticks must be an integer"),
    (_set("safety", "crash_detect_window_ticks", 0), True, "crash_detect_window_ticks = 0 must be >= 1"),
    (_set("safety", "crash_detect_window_ticks", 105), True,
     "crash_detect_window_ticks must be a multiple of sensors.accel_period_ticks"),
    (_set("safety", "crash_detect_window_ticks", 10_010), True, "crash-detection window or delay is longer"),
    (_set("safety", "crash_detect_delay_ticks", -1), True, "crash_detect_delay_ticks = -1 must be >= 0"),
    (_set("safety", "crash_detect_delay_ticks", 10_001), True, "crash-detection window or delay is longer"),
    (_del("safety", "crash_detect_delay_ticks"), True,
     "design.safety is missing key 'crash_detect_delay_ticks'"),
    (_set("safety", "crash_detect_accel_mps2", -30.0), True,
     "design.safety has unknown key 'crash_detect_accel_mps2'"),
    (_set("safety", "e2e_error_budget", True), True, "e2e_error_budget must be an integer"),
    (_set("safety", "x_belt_range_m", [0.4, -0.1]), True, "x_belt_range_m = [0.4, -0.1] needs lo < hi"),
    (_set("safety", "encoder_timeout_ticks", 1), True, "encoder_timeout_ticks is shorter than"),
    (_set(None, "ts_s", 1e-3), True, "design.ts_s = 0.001 but the core ticks at 0.0001 s"),
    (lambda d: d["observer"]["L"][0].__setitem__(0, 1.0), True, "design.observer.L is not A @ M"),
    (_unstable, True, "observer is unstable: spectral radius of (I - M C) A is 1.01 >= 1"),
    (lambda d: d["model"]["u_eq"].__setitem__(1, 1.0), True, "u_eq[1] (a_veh at equilibrium) = 1.0"),
    (_set("actuator", "delay_ticks", -1), True, "design.actuator.delay_ticks = -1 must be >= 0"),
    # the schedule section and the delays the design derives from it (sim/design/schedule.py)
    (_del(None, "schedule"), True, "design is missing key 'schedule'"),
    (_del("schedule", "exec_budget_us"), True, "design.schedule is missing key 'exec_budget_us'"),
    (_set("schedule", "exec_budget_us", 0.0), True,
     "design.schedule.exec_budget_us = 0.0 must be in (0, 100]"),
    (_set("schedule", "exec_budget_us", 150.0), True, "exec_budget_us = 150.0 must be in (0, 100]"),
    (_set("schedule", "command_wcrt_us", -1.0), True,
     "design.schedule.command_wcrt_us = -1.0 must be in [0, "),
    (_set("schedule", "encoder_wcrt_us", float("nan")), True,
     "design.schedule.encoder_wcrt_us is not finite"),
    # a delay that does not follow from the figures: the model would be of another loop
    (_set("actuator", "delay_ticks", 0), True,
     "design.actuator.delay_ticks = 0 but the schedule gives a command delay of 2 ticks (delay_ticks 1)"),
    (_set("schedule", "exec_budget_us", 3.75), True, "design.actuator.delay_ticks = 1 but the schedule gives "
     "a command delay of 1 ticks (delay_ticks 0)"),
    (_set("schedule", "encoder_wcrt_us", 144.375), True,
     "design.sensors.encoder_age_ticks = 0 but the schedule gives 2"),
    (_set("sensors", "encoder_age_ticks", 1), True,
     "design.sensors.encoder_age_ticks = 1 but the schedule gives 0"),
    (_set("sensors", "encoder_age_ticks", -1), True, "design.sensors.encoder_age_ticks = -1 must be >= 0"),
    (_set("sensors", "encoder_age_ticks", 2.0), True, "design.sensors.encoder_age_ticks must be an integer"),
    (_del("sensors", "accel_age_ticks"), True, "design.sensors is missing key 'accel_age_ticks'"),
]


def test_schedule_delays_at_a_tick_boundary(design_dict):
    """A budget and WCRT that sum to exactly one tick give a one-tick command delay; a hair more, two."""
    ok = _bad(design_dict, lambda d: (d["schedule"].__setitem__("exec_budget_us", 3.75),
                                      d["actuator"].__setitem__("delay_ticks", 0)))
    assert load_design(ok).actuator.delay_ticks == 0
    d = _bad(design_dict, lambda d: (d["schedule"].__setitem__("encoder_wcrt_us", 200.0),
                                     d["schedule"].__setitem__("accel_wcrt_us", 200.5),
                                     d["sensors"].__setitem__("encoder_age_ticks", 2),
                                     d["sensors"].__setitem__("accel_age_ticks", 3),
                                     d["sensors"].__setitem__("accel_delay_s", 3e-4)))
    des = load_design(d)
    assert (des.sensors.encoder_age_ticks, des.sensors.accel_age_ticks) == (2, 3)
    short = _bad(d, lambda d: d["sensors"].__setitem__("accel_delay_s", 2e-4))
    with pytest.raises(DesignError, match="accel_delay_s is shorter than the frame age"):
        load_design(short)


@pytest.mark.parametrize("mutate,fix_hash,message", BAD_CASES)
def test_load_design_rejects(design_dict, mutate, fix_hash, message):
    with pytest.raises(DesignError) as ei:
        load_design(_bad(design_dict, mutate, fix_hash))
    text = str(ei.value)
    assert message in text and "\n" not in text


def test_load_design_rejects_multirate_unstable_observer(design_dict):
    # a gain that is stable when correcting every tick, unstable when correcting every 2nd tick
    d = copy.deepcopy(design_dict)
    a = np.array([[1.04, -0.78], [1.67, -0.09]])
    c = np.array([[1.0, 0.0]])
    mgain = np.array([[0.74], [-0.59]])
    d["sizes"]["nx"] = 2
    d["model"].update(A=a.tolist(), B=np.zeros((2, 2)).tolist(), C=c.tolist(), Cz=np.zeros((2, 2)).tolist())
    d["observer"] = {"M": mgain.tolist(), "L": (a @ mgain).tolist()}
    rho1 = max(abs(np.linalg.eigvals((np.eye(2) - mgain @ c) @ a)))
    assert rho1 < 1
    with pytest.raises(DesignError, match=r"unstable at the encoder rate: .*A\^2"):
        load_design(rehash(d))


def test_load_design_bad_file(tmp_path):
    with pytest.raises(DesignError, match="cannot read design file"):
        load_design(tmp_path / "nope.json")
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(DesignError, match="is not JSON"):
        load_design(p)


def test_reference_shape():
    r = load_design(make_design(kind="table")).reference
    assert r.kind == "table"
    assert r.a_ref_mps2(-1e-3) == 0.0 and r.a_ref_mps2(0.0) == 0.0
    assert r.a_ref_mps2(0.01) == pytest.approx(-125.0)
    assert r.a_ref_mps2(0.05) == -250.0
    assert r.a_ref_mps2(0.12) == pytest.approx(-125.0)
    assert r.a_ref_mps2(0.14) == 0.0 and r.a_ref_mps2(1.0) == 0.0


# ------------------------------------------------------------------------- the on-line reference

ONLINE_NUM_KEYS = sorted(k for k in ONLINE_REF if k != "kind")


@pytest.mark.parametrize("key", ONLINE_NUM_KEYS + ["excursion_rows"])
def test_online_reference_key_missing(design_dict, key):
    assert design_dict["reference"]["kind"] == "online"
    with pytest.raises(DesignError) as ei:
        load_design(_bad(design_dict, _del("reference", key)))
    assert str(ei.value) == f"design.reference is missing key '{key}'"


def test_online_reference_unknown_key(design_dict):
    with pytest.raises(DesignError, match=r"^design.reference has unknown key 'a_opt_mps2'$"):
        load_design(_bad(design_dict, _set("reference", "a_opt_mps2", 250.0)))


# (key, bad value, message part): every range rule of the schema, its edge included
ONLINE_BAD = [
    *((k, v, f"design.reference.{k} = {float(v)} must be > 0")
      for k in ("s_plan_m", "v_design_mps", "a_floor_mps2", "jerk_max_mps3", "a_max_mps2", "hold_a_bar_mps2")
      for v in (0.0, -1.0)),
    ("shape_factor", 0.0, "design.reference.shape_factor = 0.0 must be in (0, 1]"),
    ("shape_factor", 1.01, "design.reference.shape_factor = 1.01 must be in (0, 1]"),
    ("restitution", -0.1, "design.reference.restitution = -0.1 must be in [0, 1]"),
    ("restitution", 1.5, "design.reference.restitution = 1.5 must be in [0, 1]"),
    ("end_accel_mps2", 0.0, "design.reference.end_accel_mps2 must be in (0, a_floor_mps2]"),
    ("end_accel_mps2", ONLINE_REF["a_floor_mps2"] + 1.0,
     "design.reference.end_accel_mps2 must be in (0, a_floor_mps2]"),
    ("te_max_s", 0.0, "design.reference.te_max_s = 0.0 must be in (0, 10.0] s"),
    ("te_max_s", 10.5, "design.reference.te_max_s = 10.5 must be in (0, 10.0] s"),
    ("precrash_k_sigma", -1.0, "design.reference.precrash_k_sigma = -1.0 must be >= 0"),
    ("a_max_mps2", ONLINE_REF["a_floor_mps2"] - 1.0, "design.reference.a_max_mps2 must be >= a_floor_mps2"),
    *((k, 0, f"design.reference.{k} = 0 must be >= 1") for k in ("replan_ticks", "end_ticks",
                                                                 "precrash_max_age_ticks")),
    *((k, 10.0, f"design.reference.{k} must be an integer") for k in ("replan_ticks", "end_ticks",
                                                                      "precrash_max_age_ticks")),
    ("replan_ticks", True, "design.reference.replan_ticks must be an integer"),
    *((k, float("nan"), f"design.reference.{k} is not finite") for k in ONLINE_NUM_KEYS
      if k not in ("replan_ticks", "end_ticks", "precrash_max_age_ticks")),
    ("s_plan_m", "0.15", "design.reference.s_plan_m must be a number"),
    ("excursion_rows", [[0.0] * 6], "design.reference.excursion_rows has shape (1, 6), expected (2, 6)"),
    ("excursion_rows", [[0.0] * 5, [0.0] * 5],
     "design.reference.excursion_rows has shape (2, 5), expected (2, 6)"),
    ("excursion_rows", [[float("inf")] + [0.0] * 5, [0.0] * 6],
     "design.reference.excursion_rows has non-finite entries"),
    ("excursion_rows", "rows", "design.reference.excursion_rows must be a list of numbers"),
]


@pytest.mark.parametrize("key,value,message", ONLINE_BAD, ids=[f"{k}={v!r}" for k, v, _ in ONLINE_BAD])
def test_online_reference_out_of_range(design_dict, key, value, message):
    with pytest.raises(DesignError) as ei:
        load_design(_bad(design_dict, _set("reference", key, value)))
    text = str(ei.value)
    assert message in text and "\n" not in text and f"reference.{key}" in text


@pytest.mark.parametrize("key,value", [("shape_factor", 1.0), ("restitution", 0.0), ("restitution", 1.0),
                                       ("end_accel_mps2", ONLINE_REF["a_floor_mps2"]), ("te_max_s", 10.0),
                                       ("precrash_k_sigma", 0.0), ("a_max_mps2", ONLINE_REF["a_floor_mps2"]),
                                       ("replan_ticks", 1)])
def test_online_reference_range_edges_are_accepted(design_dict, key, value):
    r = load_design(_bad(design_dict, _set("reference", key, value))).reference
    assert r.kind == "online" and getattr(r, key) == value


@pytest.mark.parametrize("value,message", [
    (0.0, "design.reference.t_rest_max_s = 0.0 must be >= 0.001 s (or absent: no such floor)"),
    (-0.1, "design.reference.t_rest_max_s = -0.1 must be >= 0.001 s (or absent: no such floor)"),
    (9e-4, "design.reference.t_rest_max_s = 0.0009 must be >= 0.001 s (or absent: no such floor)"),
    (float("inf"), "design.reference.t_rest_max_s is not finite"),
    ("0.13", "design.reference.t_rest_max_s must be a number"),
    (None, "design.reference.t_rest_max_s must be a number"),
])
def test_the_longest_rest_of_a_pulse_is_optional_and_checked(design_dict, value, message):
    assert load_design(design_dict).reference.t_rest_max_s is None  # absent: no such floor
    given = load_design(_bad(design_dict, _set("reference", "t_rest_max_s", 0.13)))
    assert given.reference.t_rest_max_s == 0.13
    with pytest.raises(DesignError) as ei:
        load_design(_bad(design_dict, _set("reference", "t_rest_max_s", value)))
    assert message in str(ei.value) and "\n" not in str(ei.value)


def test_online_reference_loads_with_its_values(design):
    r = design.reference
    assert r.kind == "online"
    for k in ONLINE_NUM_KEYS:
        assert getattr(r, k) == ONLINE_REF[k] and type(getattr(r, k)) is type(ONLINE_REF[k])
    assert r.excursion_rows.shape == (2, 6) and not r.excursion_rows.flags.writeable


def test_an_armed_safety_section_loads(design_dict):
    d = _bad(design_dict, _armed(), True)
    s = load_design(d).safety
    got = (s.precrash_arm_mps, s.crash_detect_armed_dv_mps, s.crash_detect_armed_window_ticks)
    assert got == (5.6, 0.5, 100)
    assert load_design(design_dict).safety.precrash_arm_mps == 0.0  # absent: never armed
