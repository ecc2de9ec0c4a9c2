"""Tests of rt.config: loading a design (file or dict), every rejection with its one-line message, the
observer stability checks and the reference profile, on the synthetic design of tests/rt_rig.py."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from rt_rig import rehash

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


BAD_CASES = [
    (_set(None, "version", 4), False, "design file version 4 is not supported (expected 3; regenerate it "
     "with 'activebelt design')"),
    (_set(None, "version", 2), True, "design file version 2 is not supported (expected 3; regenerate it with "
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
    (_set("reference", "t1_s", 0.2), True, "design.reference needs 0 <= t0_s <= t1_s"),
    (_set("reference", "a_opt_mps2", -250.0), True, "a_opt_mps2 must be >= 0"),
    (_set("safety", "crash_detect_accel_mps2", 30.0), True, "crash_detect_accel_mps2 must be < 0"),
    (_set("safety", "crash_detect_ticks", 2.0), True, "crash_detect_ticks must be an integer"),
    (_set("safety", "e2e_error_budget", True), True, "e2e_error_budget must be an integer"),
    (_set("safety", "x_belt_range_m", [0.4, -0.1]), True, "x_belt_range_m = [0.4, -0.1] needs lo < hi"),
    (_set("safety", "encoder_timeout_ticks", 1), True, "encoder_timeout_ticks is shorter than"),
    (_set(None, "ts_s", 1e-3), True, "design.ts_s = 0.001 but the core ticks at 0.0001 s"),
    (lambda d: d["observer"]["L"][0].__setitem__(0, 1.0), True, "design.observer.L is not A @ M"),
    (_unstable, True, "observer is unstable: spectral radius of (I - M C) A is 1.01 >= 1"),
    (lambda d: d["model"]["u_eq"].__setitem__(1, 1.0), True, "u_eq[1] (a_veh at equilibrium) = 1.0"),
    (_set("actuator", "delay_ticks", -1), True, "design.actuator.delay_ticks = -1 must be >= 0"),
]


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


def test_reference_shape(design):
    r = design.reference
    assert r.a_ref_mps2(-1e-3) == 0.0 and r.a_ref_mps2(0.0) == 0.0
    assert r.a_ref_mps2(0.01) == pytest.approx(-125.0)
    assert r.a_ref_mps2(0.05) == -250.0
    assert r.a_ref_mps2(0.12) == pytest.approx(-125.0)
    assert r.a_ref_mps2(0.14) == 0.0 and r.a_ref_mps2(1.0) == 0.0
