"""Tests of the firmware core (rt.config, rt.observer, rt.controller, rt.state_machine, rt.timing,
rt.core) on a synthetic design: a chain of masses (webbing, chest, spine, ...) with springs and
dampers, discretized here with scipy, with a Kalman gain from the discrete Riccati equation.
"""

from __future__ import annotations

import copy
import json
import math
import tracemalloc

import numpy as np
import pytest
from designs import make_design as _chain_design
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rt import state_machine as smm
from rt.codec import FrameCodec
from rt.config import DesignError, design_hash, load_design
from rt.controller import RELEASE_S, Controller
from rt.core import (
    MAX_CATCHUP_TICKS,
    ST_BAD_TICK,
    ST_ENCODER_FRESH,
    ST_NOT_CONFIGURED,
    ST_TICK_SLIP,
    ST_TRIGGERED,
    Core,
    RxBatch,
    TxBatch,
)
from rt.observer import Observer
from rt.timing import StepTimer, summarize

TS = 1e-4


# ------------------------------------------------------------------------------------ the design


def make_design(n_mass: int = 3, **over) -> dict:
    """The synthetic chain-of-masses design of tests/designs.py, with ``section__key=value`` overrides."""
    des = _chain_design(n_mass)
    des.pop("hash")
    for path, v in over.items():
        sec, key = path.split("__")
        des[sec][key] = v
    return rehash(des)


def rehash(des: dict) -> dict:
    des["hash"] = design_hash(des)
    return des


@pytest.fixture(scope="module")
def design_dict():
    return make_design(3)


@pytest.fixture(scope="module")
def design(design_dict):
    return load_design(design_dict)


# ---------------------------------------------------------------------------------------- config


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
    (_set(None, "version", 3), False, "design file version 3 is not supported (expected 2; regenerate it "
     "with 'activebelt design')"),
    (_set(None, "version", 1), True, "design file version 1 is not supported (expected 2; regenerate it with "
     "'activebelt design')"),
    (_set(None, "format", "other"), False, "not an activebelt design"),
    (_set("controller", "f_max_n", 17000.0), False, "design hash mismatch: file says "),
    (_del("safety", "e2e_window_ticks"), True, "design.safety is missing key 'e2e_window_ticks'"),
    (_del(None, "actuator"), True, "design. is missing key 'actuator'"),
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


# -------------------------------------------------------------------------------------- observer


def reference_observer(des, fresh, y, u):
    """Straightforward loop of the documented equations (no fusion); returns x and z per tick."""
    m = des.model
    a, b, c, d, cz, dz, mg = m.A, m.B, m.C, m.D, m.Cz, m.Dz, des.observer.M
    x = np.zeros(des.nx)
    du_prev = u[0] - m.u_eq  # reset() is given u_{-1} = u_0 here
    xs, zs, zscale = [], [], []
    for k in range(len(u)):
        du = u[k] - m.u_eq
        x = a @ x + b @ du_prev
        if fresh[k]:
            x = x + mg @ (np.array([y[k]]) - m.y_eq - c @ x - d @ du)
        xs.append(x.copy())
        zs.append(m.z_eq + cz @ x + dz @ du)
        # the size of the terms that are summed: the scale of a rounding error in z
        zscale.append(np.abs(m.z_eq) + np.abs(cz) @ np.abs(x) + np.abs(dz) @ np.abs(du))
        du_prev = du
    reference_observer.zscale = np.array(zscale)
    return np.array(xs), np.array(zs)


def test_observer_matches_unfused_reference(design_dict):
    rng = np.random.default_rng(1)
    dd = copy.deepcopy(design_dict)
    # non-zero feedthroughs and equilibria so that every term of the fusion is exercised
    dd["model"]["D"] = [[1e-7, -2e-6]]
    dd["model"]["Dz"] = (np.array(dd["model"]["Dz"]) + rng.normal(size=(2, 2)) * 1e-3).tolist()
    dd["model"]["y_eq"] = [0.01]
    dd["model"]["z_eq"] = [-1.0, 0.002]
    des = load_design(rehash(dd))
    n = 3000
    u = np.column_stack([200.0 + rng.uniform(0, 8000, n), rng.normal(-200.0, 150.0, n)])
    y = rng.normal(0.05, 0.02, n)
    fresh = rng.random(n) < 0.5
    xr, zr = reference_observer(des, fresh, y, u)
    zs = reference_observer.zscale
    obs = Observer(des)
    obs.reset(u[0, 0], u[0, 1])
    for k in range(n):
        assert obs.step(bool(fresh[k]), float(y[k]), float(u[k, 0]), float(u[k, 1]))
        tol = 1e-12 * max(1.0, float(np.max(np.abs(xr[k]))))
        assert np.max(np.abs(obs.x - xr[k])) <= tol, k
        assert abs(obs.a_chest_mps2 - zr[k, 0]) <= 1e-12 * max(1.0, zs[k, 0])
        assert abs(obs.deflection_m - zr[k, 1]) <= 1e-12 * max(1.0, zs[k, 1])
    assert not obs.x.flags.writeable


def test_observer_converges_on_the_plant(design):
    """The estimate follows the simulated plant chest acceleration from the pay-out alone."""
    m = design.model
    obs = Observer(design)
    obs.reset(200.0)
    x = np.zeros(design.nx)
    err = []
    for k in range(3000):
        a = -300.0 * math.sin(math.pi * k / 1000) if k < 1000 else 0.0
        u = np.array([200.0 + 3.0 * k if k < 1000 else 3200.0, a])
        y = (m.C @ x)[0]
        obs.step(k % 2 == 0, y, float(u[0]), float(u[1]))
        z = m.Cz @ x + m.Dz @ (u - m.u_eq)
        err.append(obs.a_chest_mps2 - z[0])
        x = m.A @ x + m.B @ (u - m.u_eq)
    assert max(abs(e) for e in err[1500:]) < 1.0  # m/s^2, after the transient


def test_observer_nan_resets_and_reports(design):
    obs = Observer(design)
    obs.reset(200.0)
    obs.step(True, 0.01, 500.0, -10.0)
    obs._vb[obs._cur][0] = math.nan  # a corrupted state
    assert not obs.step(False, 0.0, 500.0, -10.0)
    assert np.all(np.isfinite(obs.x)) and math.isfinite(obs.a_chest_mps2)
    assert obs.step(False, 0.0, 500.0, -10.0)


# ------------------------------------------------------------------------------------ controller


def reference_controller(des, n0, a_chest, f0):
    """Plain-Python controller written from the docstring equations."""
    c = des.controller
    ff = c.f_pretension_n if c.feedforward == "pretension" else 0.0
    integ, f_prev, out = 0.0, f0, []
    n_ref = math.ceil(des.reference.te_s / TS) + 1
    df_rel = min(c.f_rate_max_n_per_s * TS, (c.f_max_n - c.f_min_n) * TS / RELEASE_S)
    for i, a in enumerate(a_chest):
        if n0 + i >= n_ref:  # release: integral frozen, ramp down to the feedforward level
            f = f_prev if f_prev < ff else max(ff, f_prev - df_rel)
            out.append((f, integ))
            f_prev = f
            continue
        e = a - des.reference.a_ref_mps2((n0 + i) * TS)
        cand = integ + TS * e
        f_u = ff + c.k_n_per_mps * cand + c.kp_n_per_mps2 * e
        f = max(c.f_min_n, min(c.f_max_n, f_u))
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
        f = ctrl.step(i, float(ai))
        assert f == pytest.approx(ref[i][0], abs=1e-9) and ctrl.integral_mps == pytest.approx(ref[i][1])
        seen["max"] |= f == 16000.0
        seen["min"] |= f == 0.0
        seen["rate"] |= abs(abs(f - prev) - 200.0) < 1e-9
        prev = f
    assert all(seen.values()), seen


def test_controller_holds_before_the_trigger_tick(design):
    ctrl = Controller(design)
    ctrl.reset(300.0)
    assert [ctrl.step(n, -1000.0) for n in (-5, -1)] == [300.0, 300.0]
    assert ctrl.integral_mps == 0.0
    assert ctrl.step(0, -1000.0) != 300.0  # from the trigger on it controls


def test_controller_releases_after_the_reference(design):
    ctrl = Controller(design)
    ctrl.reset(200.0)
    n_ref = math.ceil(design.reference.te_s / TS) + 1
    for i in range(n_ref):
        ctrl.step(i, 0.0)  # a chest decelerating far less than the reference: the force builds up
    f_te, integ = ctrl.f_cmd_n, ctrl.integral_mps
    assert f_te > 1000.0
    forces = [ctrl.step(n_ref + i, 500.0) for i in range(int(0.05 / TS))]  # rebound-like error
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
        ctrl.step(i, 0.0)
    assert ctrl.f_cmd_n == 16000.0 and ctrl.limited
    i_sat = ctrl.integral_mps
    assert design.controller.f_pretension_n + 5e5 * i_sat <= 16000.0 + 5e5 * TS * 250.0
    ctrl.step(900, -2000.0)  # the error changes sign: the force leaves the limit the next tick
    assert ctrl.f_cmd_n < 16000.0


def test_controller_nan_holds(design):
    ctrl = Controller(design)
    ctrl.reset(300.0)
    assert ctrl.step(5, math.nan) == 300.0 and ctrl.integral_mps == 0.0


# ---------------------------------------------------------------------------------------- the rig


class Rig:
    """Core plus a plant-side codec that sends sensor frames on the DBC schedule."""

    def __init__(self, des, codec=None):
        # a 1 s execution budget: these are functional tests, and a step preempted on a loaded
        # machine must not raise the overrun fault here (the budget has its own tests)
        self.core = Core(budget_ns=10**9)
        self.core.configure(des, codec=codec)
        self.plant = FrameCodec()
        self.ids = {n: self.plant.frame_id(self.plant.names.index(n)) for n in self.plant.names}
        self.rx, self.tx = RxBatch(16), TxBatch(8)
        self.buf = bytearray(64)
        self.x_belt, self.a_veh, self.f_meas, self.fault, self.enc_status, self.acc_status = (
            0.0, 0.0, 200.0, 0, 0, 0)
        self.send = {"BeltEncoder": True, "CrashSensor": True, "ActuatorStatus": True}
        self.corrupt = set()
        self.tick = 0
        self.sent = []  # decoded ActuatorCmd (f, mode) per tick where one was sent

    def frame(self, name, values):
        idx = self.plant.names.index(name)
        v = np.zeros(self.plant.n_signals(idx))
        for k, s in enumerate(self.plant.signal_names(idx)):
            v[k] = values.get(s, 0.0)
        assert self.plant.encode(idx, v, self.buf) in (0, 1)
        data = bytearray(self.buf[:8])
        if name in self.corrupt:
            data[3] ^= 0x40
        self.rx.push(self.ids[name], data, 8)

    def step(self, n=1):
        st = 0
        for _ in range(n):
            k = self.tick
            if k % 2 == 0 and self.send["BeltEncoder"]:
                self.frame("BeltEncoder", {"x_belt_m": self.x_belt, "BeltEncoder_Status": self.enc_status})
            if k % 10 == 0 and self.send["CrashSensor"]:
                self.frame("CrashSensor", {"a_veh_mps2": self.a_veh, "CrashSensor_Status": self.acc_status})
            if k % 10 == 5 and self.send["ActuatorStatus"]:
                self.frame("ActuatorStatus", {"f_meas_n": self.f_meas, "ActuatorStatus_Fault": self.fault,
                                              "ActuatorStatus_Mode": 1})
            st = self.core.step(k, self.rx, self.tx)
            assert self.rx.count == 0
            self.check_tx()
            self.tick += 1
        return st

    def check_tx(self):
        out = np.zeros(8)
        for i in range(self.tx.count):
            fid, data = self.tx.frame(i)
            idx = self.plant.index_of(fid)
            assert self.plant.decode(fid, data, len(data), out) in (0, 2)
            names = self.plant.signal_names(idx)
            if self.plant.names[idx] == "ActuatorCmd":
                f = out[names.index("f_cmd_n")]
                assert 0.0 <= f <= 16000.0
                self.sent.append((self.tick, f, int(out[names.index("ActuatorCmd_Mode")])))
            else:
                assert math.isfinite(out[names.index("a_chest_est_mps2")])


@pytest.fixture
def rig(design):
    r = Rig(design)
    r.core.activate(0)
    return r


# ------------------------------------------------------------------------------- states and faults


def test_lifecycle_and_standby_frames(design):
    core = Core()
    assert core.step(0, RxBatch(), TxBatch()) == ST_NOT_CONFIGURED
    r = Rig(design)
    r.step(4)
    assert r.core.state == smm.INIT and r.sent[-1][2] == 0 and r.sent[-1][1] == 0.0
    r.core.activate(r.tick)
    r.step(4)
    assert r.core.state == smm.STANDBY and r.sent[-1][1:] == (200.0, 1)
    assert r.core.faults == 0
    r.core.deactivate()
    r.step(2)
    assert r.core.state == smm.INIT and r.sent[-1][2] == 0


def test_crash_detection_needs_consecutive_samples(rig):
    rig.step(100)
    rig.a_veh = -40.0
    rig.step(20)  # samples at 100, 110: two below
    rig.a_veh = 0.0
    rig.step(10)  # sample at 120 resets the count
    assert rig.core.state == smm.STANDBY
    rig.a_veh = -40.0
    rig.step(20)  # samples at 130, 140
    assert rig.core.state == smm.STANDBY
    st = rig.step(1)  # sample at 150 is the third in a row
    assert rig.core.state == smm.ACTIVE and st & ST_TRIGGERED and rig.core.trigger_tick == 150
    rig.step(2)
    assert rig.sent[-1][2] == 2


def test_explicit_trigger(rig):
    rig.step(50)
    assert rig.core.trigger(48)
    rig.step(1)
    assert rig.core.state == smm.ACTIVE and rig.core.trigger_tick == 48
    assert not rig.core.trigger(60)  # already active


def _fault_case(rig, fault, expect_tick, make):
    """Run until SAFE; check the fault bit and that SAFE came exactly at expect_tick."""
    rig.step(100)
    make(rig)
    start = rig.tick
    while rig.core.state != smm.SAFE and rig.tick < start + 200:
        rig.step(1)
    assert rig.core.state == smm.SAFE
    assert rig.tick - 1 == expect_tick(start), (rig.tick - 1, start)
    assert rig.core.faults & fault
    rig.step(2)
    assert rig.sent[-1][1:] == (4500.0, 3)


def _stop(name):
    def f(r):
        r.send[name] = False
    return f


FAULT_CASES = {
    # last valid encoder frame at start-2, timeout 10 -> SAFE at start - 2 + 11
    "encoder_stale": (smm.FAULT_ENCODER_STALE, lambda s: s - 2 + 11, _stop("BeltEncoder")),
    "accel_stale": (smm.FAULT_ACCEL_STALE, lambda s: s - 10 + 51, _stop("CrashSensor")),
    "actuator_stale": (smm.FAULT_ACTUATOR_STALE, lambda s: s - 5 + 51, _stop("ActuatorStatus")),
    "actuator_fault": (smm.FAULT_ACTUATOR, lambda s: s + 5, lambda r: setattr(r, "fault", 4)),
    "encoder_range": (smm.FAULT_RANGE, lambda s: s, lambda r: setattr(r, "x_belt", 0.45)),
    "accel_range": (smm.FAULT_RANGE, lambda s: s, lambda r: setattr(r, "a_veh", -950.0)),
    "sensor_status": (smm.FAULT_SENSOR, lambda s: s, lambda r: setattr(r, "enc_status", 1)),
    # budget 3: the 4th corrupted encoder frame (every 2 ticks) trips it
    "encoder_e2e": (smm.FAULT_ENCODER_E2E, lambda s: s + 6, lambda r: r.corrupt.add("BeltEncoder")),
    "accel_e2e": (smm.FAULT_ACCEL_E2E, lambda s: s + 30, lambda r: r.corrupt.add("CrashSensor")),
}


@pytest.mark.parametrize("case", sorted(FAULT_CASES))
def test_fault_goes_safe_in_stated_ticks(rig, case):
    fault, expect, make = FAULT_CASES[case]
    _fault_case(rig, fault, expect, make)


def test_e2e_budget_is_a_sliding_window(rig):
    rig.step(100)
    for _ in range(3):  # three errors (the budget) spread out, then one more outside the window
        rig.corrupt.add("CrashSensor")
        rig.step(10)
        rig.corrupt.clear()
        rig.step(400)
    assert rig.core.state == smm.STANDBY
    rig.corrupt.add("CrashSensor")
    rig.step(10)  # 4th error, but the first is > 1000 ticks old
    assert rig.core.state == smm.STANDBY
    rig.corrupt.clear()


def test_e2e_window_edges_on_the_state_machine(design):
    sm = smm.StateMachine(design)
    sm.activate(0)
    ok = {"last_encoder_tick", "last_accel_tick", "last_actuator_tick"}
    for t in (100, 101, 102):
        sm.e2e_error(smm.STREAM_ENCODER, t)
    for a in ok:
        setattr(sm, a, 102)
    assert sm.update(102, 0) == smm.STANDBY  # 3 errors = the budget: fine
    sm.e2e_error(smm.STREAM_ENCODER, 103)
    sm.update(103, 0)
    assert sm.state == smm.SAFE and sm.faults_active == smm.FAULT_ENCODER_E2E
    for t in (1099, 1100):  # the error at 100 leaves the 1000-tick window after tick 1099
        for a in ok:
            setattr(sm, a, t)
        sm.update(t, 0)
        assert bool(sm.faults_active & smm.FAULT_ENCODER_E2E) == (t == 1099), t


def test_estimate_clock_and_command_faults(rig, monkeypatch):
    rig.step(100)
    rig.core._obs._vb[rig.core._obs._cur][1] = math.nan
    rig.step(1)
    assert rig.core.state == smm.SAFE and rig.core.faults & smm.FAULT_ESTIMATE
    assert np.all(np.isfinite(rig.core.x_hat))

    r2 = Rig(rig.core.design)
    r2.core.activate(0)
    r2.step(10)
    st = r2.core.step(5, r2.rx, r2.tx)
    assert st & ST_BAD_TICK and r2.core.state == smm.SAFE and r2.core.faults & smm.FAULT_CLOCK
    r2.check_tx()
    assert r2.sent[-1][1:] == (4500.0, 3)

    r3 = Rig(rig.core.design)
    r3.core.activate(0)
    r3.step(10)
    r3.core.trigger(10)
    monkeypatch.setattr(r3.core._ctrl, "step", lambda n, a: math.nan)
    r3.step(2)
    assert r3.core.state == smm.SAFE and r3.core.faults & smm.FAULT_COMMAND
    assert r3.core.f_cmd_n == 4500.0 and r3.sent[-1][1:] == (4500.0, 3)


def test_safe_in_active_is_latched(rig):
    rig.step(100)
    rig.core.trigger(100)
    rig.step(50)
    assert rig.core.state == smm.ACTIVE
    rig.send["BeltEncoder"] = False
    rig.step(20)
    assert rig.core.state == smm.SAFE
    rig.send["BeltEncoder"] = True
    rig.step(5000)
    assert rig.core.state == smm.SAFE and rig.core.faults_active == 0
    assert rig.core.faults & smm.FAULT_ENCODER_STALE
    rig.core.deactivate()
    rig.core.activate(rig.tick)
    rig.step(10)
    assert rig.core.state == smm.STANDBY


def test_safe_in_standby_recovers_after_clear_time(rig):
    rig.step(100)
    rig.fault = 1
    rig.step(10)
    assert rig.core.state == smm.SAFE
    rig.fault = 0
    rig.step(6)  # the next status frame (fault 0) clears the condition at tick 115
    clear_at = 115
    assert rig.core.faults_active == 0
    n_rec = rig.core._sm.recovery_ticks
    assert n_rec == 1000
    while rig.core.state == smm.SAFE and rig.tick < 3000:
        rig.step(1)
    assert rig.core.state == smm.STANDBY
    assert rig.tick - 1 == clear_at + n_rec - 1
    # OVERRUN is informational and may show up on a busy machine
    assert rig.core.faults & ~smm.FAULT_OVERRUN == 0 and rig.core.faults_seen & smm.FAULT_ACTUATOR


def test_crash_during_standby_safe_latches(rig):
    rig.step(100)
    rig.fault = 1
    rig.step(10)
    assert rig.core.state == smm.SAFE
    rig.a_veh = -100.0
    rig.step(40)
    rig.fault = 0
    rig.step(3000)
    assert rig.core.state == smm.SAFE and rig.core._sm.safe_latched


# -------------------------------------------------------------------------- timing of the estimate


def test_core_feeds_observer_with_delayed_held_force(design):
    """The core's estimate equals the reference observer fed with the documented inputs:
    force = ActuatorCmd force held 1 + delay_ticks ticks ago, a_veh = last valid sample."""
    r = Rig(design)
    r.core.activate(0)
    log = []
    for k in range(600):
        r.x_belt = 0.02 * math.sin(k / 40.0)
        r.a_veh = -200.0 * math.sin(math.pi * k / 600.0)
        if k == 50:
            r.core.trigger(50)
        st = r.step(1)
        log.append((bool(st & ST_ENCODER_FRESH), r.core.x_belt_m, r.core.a_veh_mps2, r.core.f_held_n,
                    r.core.x_hat.copy(), r.core.a_chest_est_mps2))
    nd = 1 + design.actuator.delay_ticks
    held = [200.0] * nd + [e[3] for e in log]  # held[k + nd] = held after step k
    fresh = [e[0] for e in log]
    y = [e[1] for e in log]
    u = np.array([[held[k], log[k][2]] for k in range(len(log))])
    # u_{-1} at activation is [f_pretension, 0]
    u_ext = np.vstack([[200.0, 0.0], u])
    xr, zr = reference_observer(design, [False] + fresh, [0.0] + y, u_ext)
    xs = np.array([e[4] for e in log])
    assert np.max(np.abs(xs - xr[1:])) <= 1e-12 * max(1.0, np.max(np.abs(xr)))
    assert max(abs(e[5] - z) for e, z in zip(log, zr[1:, 0], strict=True)) < 1e-9
    assert any(f != 200.0 for f in held)  # the force did move


# ------------------------------------------------------------------------------- robustness


class NaNCodec(FrameCodec):
    """Real codec that writes NaN into every decoded physical value (a broken sensor path)."""

    def decode(self, frame_id, data, length, out):
        st = super().decode(frame_id, data, length, out)
        if st in (0, 2):
            names = self.signal_names(self.index_of(frame_id))
            for k, s in enumerate(names):
                if not s.endswith(("_CRC", "_Counter")):
                    out[k] = math.nan
        return st


@pytest.mark.parametrize("when", ["standby", "active"])
def test_nan_inputs_never_leave_the_core(design, when):
    r = Rig(design, codec=NaNCodec())
    r.core.activate(0)
    if when == "active":
        r.core.trigger(0)
    r.step(300)  # check_tx asserts finite, in-range outputs on every frame
    assert r.core.state == smm.SAFE and r.core.faults & (smm.FAULT_SENSOR | smm.FAULT_RANGE)
    assert math.isfinite(r.core.a_chest_est_mps2) and 0.0 <= r.core.f_cmd_n <= 16000.0
    assert np.all(np.isfinite(r.core.x_hat))


def test_step_does_not_allocate(design):
    r = Rig(design)
    r.core.activate(0)
    r.core.trigger(0)
    r.a_veh = -300.0
    r.step(200)
    # pre-encode the sensor frames of ticks 200..1199 on the DBC schedule (valid CRCs and counters)
    frames = []
    for k in range(200, 1200):
        r.x_belt = 0.01 + 1e-6 * k
        if k % 2 == 0:
            r.frame("BeltEncoder", {"x_belt_m": r.x_belt})
        if k % 10 == 0:
            r.frame("CrashSensor", {"a_veh_mps2": r.a_veh})
        if k % 10 == 5:
            r.frame("ActuatorStatus", {"f_meas_n": 500.0, "ActuatorStatus_Mode": 2})
        frames.append([r.rx.frame(i) for i in range(r.rx.count)])
        r.rx.clear()
    rx, tx, core = r.rx, r.tx, r.core
    for k in range(200, 400):  # warm up (first decodes of each frame, small-int and float pools)
        for fid, data in frames[k - 200]:
            rx.push(fid, data, len(data))
        core.step(k, rx, tx)
    worst = 0
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for k in range(400, 1200):
        for fid, data in frames[k - 200]:
            rx.push(fid, data, len(data))  # glue code, outside the measured step
        cur = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        core.step(k, rx, tx)
        worst = max(worst, tracemalloc.get_traced_memory()[1] - cur)  # transient allocations too
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert core.state == smm.ACTIVE and core.faults_active == 0
    assert core.x_belt_m == pytest.approx(0.01 + 1e-6 * 1198, abs=1e-5)  # the receive path really ran
    assert after - before < 1024, after - before  # no growth over 800 steps
    # CPython's codec arithmetic creates short-lived int and float objects (~200-500 bytes a step
    # with one decode and one encode); any array temporary (a 29-vector alone is 344 bytes) or
    # buffer would push the per-step peak past this bound
    assert worst < 600, worst


_frame_ids = st.one_of(st.sampled_from([0x10, 0x20, 0x30, 0x40, 0x50]), st.integers(-(2**40), 2**40))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frames=st.lists(st.tuples(_frame_ids, st.integers(0, 64), st.binary(min_size=0, max_size=64)),
                       max_size=20),
       raw_count=st.one_of(st.none(), st.integers(-5, 40)),
       raw_len=st.one_of(st.none(), st.integers(-(2**62), 2**62)),
       trigger=st.booleans())
def test_step_never_raises_on_garbage(design, frames, raw_count, raw_len, trigger):
    r = Rig(design)
    r.core.activate(0)
    if trigger:
        r.core.trigger(0)
    for k in range(3):
        for fid, ln, data in frames:
            r.rx.push(fid, data, ln)  # may refuse (bad id, short data): must not raise
        if raw_len is not None and r.rx.count:
            r.rx.lengths[0] = raw_len
            r.rx.ids[0] = raw_len
        if raw_count is not None:
            r.rx.count = raw_count
        st_ = r.core.step(k, r.rx, r.tx)
        assert isinstance(st_, int)
        r.check_tx()
        assert 0.0 <= r.core.f_cmd_n <= 16000.0 and math.isfinite(r.core.a_chest_est_mps2)


def test_batch_push_limits():
    b = RxBatch(2)
    assert b.push(0x20, b"\x01\x02\x03", 3) and b.push(0x20, np.zeros(8, np.uint8), 8)
    assert not b.push(0x20, b"", 0) and b.dropped == 1
    b.clear()
    assert not b.push(0x20, b"\x01", 2) and not b.push(-1, b"", 0) and not b.push(0x20, b"", 65)
    assert not b.push(0x20, [1, 2], 2) and not b.push(0x20, np.zeros(8), 8) and b.rejected == 5
    assert b.push(0x21, memoryview(b"abcd"), 4) and b.frame(0) == (0x21, b"abcd")


# ------------------------------------------------------------------------------------ timing


def test_step_timer_ring_and_summary():
    t = StepTimer(4, budget_ns=100)
    for v in (10, 200, 30, 40, 50, 60):
        t.record(v)
    assert t.overruns == 1 and t.count == 6 and t.max_ns == 200
    assert t.samples().tolist() == [30, 40, 50, 60]
    s = summarize(t.samples())
    assert s["median_ns"] == 45.0 and s["max_ns"] == 60 and s["n"] == 4
    assert summarize(np.array([], dtype=np.int64))["n"] == 0


def test_a_short_tick_slip_is_predicted_across(design):
    r, ref = Rig(design), Rig(design)
    for rg in (r, ref):
        rg.core.activate(0)
        rg.x_belt = 0.002  # STANDBY with a moving belt: the held force is the same in both
        rg.step(41)
    # ref steps every tick (no sensor frames on 41..43); r skips ticks 41..43
    for rg in (r, ref):
        rg.send = {k: False for k in rg.send}
    ref.step(3)
    r.tick += 3
    for rg in (r, ref):
        rg.send = {k: True for k in rg.send}
    st = r.step()
    ref.step()
    assert st & ST_TICK_SLIP and r.core.tick_slips == 1
    np.testing.assert_allclose(r.core.x_hat, ref.core.x_hat, rtol=0, atol=1e-12)
    assert r.core.state == ref.core.state == smm.STANDBY
    assert np.max(np.abs(r.core.x_hat)) > 1e-4  # the states really moved


def test_a_long_tick_gap_is_a_clock_fault(design):
    r = Rig(design)
    r.core.activate(0)
    r.step(20)
    r.tick += MAX_CATCHUP_TICKS + 1
    r.step()
    assert r.core.state == smm.SAFE and r.core.faults & smm.FAULT_CLOCK


def test_step_time_is_well_inside_the_tick():
    des = load_design(make_design(14))
    assert des.nx == 28
    r = Rig(des)
    r.core.activate(0)
    r.core.trigger(0)
    r.step(3000)
    s = summarize(r.core.timer.samples()[500:])
    assert s["median_ns"] <= 20_000, s  # 20 % of the 100 us tick; generous on a shared CI machine
