"""Shared pieces of the firmware-core tests (tests/test_rt_*.py): the synthetic design with overrides,
the plain-loop reference observer, and ``Rig``, a core fed sensor frames on the DBC schedule.

The design is the chain of masses of tests/designs.py (webbing, chest, spine, ...) with springs and
dampers, discretized with scipy, with a Kalman gain from the discrete Riccati equation. Its
reference and crash-detection blocks are set here, to schema version 4 (``ONLINE_REF``,
``TABLE_REF``, ``DETECTION``), so the rt tests' numbers do not depend on how tests/designs.py
spells them.
"""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
from designs import make_design as _chain_design

from rt._generated.frames import FRAMES
from rt.codec import FrameCodec
from rt.config import design_hash
from rt.core import Core, RxBatch, TxBatch
from rt.enums import PRECRASH_NO_TARGET, TICK_S
from rt.secoc import SECOC_OK, TEST_KEY, Authenticator, secured_data_ids

TS = TICK_S

#: the on-line reference of the synthetic design (schema v4, rt/reference.py); ``excursion_rows``
#: is added per design: the chest's position and velocity relative to the vehicle (states 1, n + 1)
ONLINE_REF = {"kind": "online", "s_plan_m": 0.15, "v_design_mps": 17.0, "restitution": 0.1,
              "a_floor_mps2": 50.0, "shape_factor": 0.64, "jerk_max_mps3": 5.0e4, "a_max_mps2": 600.0,
              "replan_ticks": 10, "end_accel_mps2": 20.0, "end_ticks": 50, "te_max_s": 0.3,
              "precrash_k_sigma": 2.0, "precrash_max_age_ticks": 500, "hold_a_bar_mps2": 250.0}
#: the per-pulse trapezoid of the table variant
TABLE_REF = {"kind": "table", "a_opt_mps2": 250.0, "t0_s": 0.0, "t1_s": 0.02, "t2_s": 0.1, "te_s": 0.14}
#: velocity-change crash detection: 0.5 m/s lost within 10 ms (10 samples of the 1 ms crash
#: sensor), confirmed 20 ticks later
DETECTION = {"crash_detect_dv_mps": 0.5, "crash_detect_window_ticks": 100, "crash_detect_delay_ticks": 20}


def step_alloc_bound() -> int:
    """The largest transient allocation (bytes) a core step may make without an array temporary.

    Two things allocate briefly inside a step and are freed before it returns: CPython's int and
    float objects of the codec arithmetic (200-500 bytes a step with one decode and one encode), and
    numpy's bookkeeping of one ``np.matmul`` call (``rt.linalg.RowDot``, the BLAS-free product),
    measured here on the numpy installed (416 bytes on numpy 2.4). They are not live at the same
    time. The bound is the larger of 600 and the bookkeeping plus 300 bytes of floats: the smallest
    array temporary of a step (a 29-vector, 344 bytes) on top of either would exceed it.
    """
    from rt.linalg import RowDot

    prod = RowDot(np.ones((33, 38)))
    v, out = np.ones(38), np.empty(33)
    for _ in range(3):
        prod(v, out)
    tracemalloc.start()
    worst = 0
    for _ in range(20):
        cur = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        prod(v, out)
        worst = max(worst, tracemalloc.get_traced_memory()[1] - cur)
    tracemalloc.stop()
    return max(600, worst + 300)


def least_step_peak(measure, attempts: int = 3):
    """``(bound, least peak, the last attempt's result)`` of up to ``attempts`` calls of
    ``measure() -> (peak bytes of a step, result)``, stopping at the first peak below
    :func:`step_alloc_bound`. tracemalloc counts every thread of the process (a test worker's I/O
    thread too): a step's own temporary shows in every attempt, another thread's allocation not in
    three in a row."""
    bound = step_alloc_bound()
    peaks = []
    for _ in range(attempts):
        peak, result = measure()
        peaks.append(peak)
        if peak < bound:
            break
    return bound, min(peaks), result


def excursion_rows(n_mass: int) -> list[list[float]]:
    """Rows giving the chest's (mass 1) excursion (m) and its rate (m/s) from the chain's state."""
    rows = np.zeros((2, 2 * n_mass))
    rows[0, 1] = 1.0
    rows[1, n_mass + 1] = 1.0
    return rows.tolist()


def make_design(n_mass: int = 3, kind: str = "online", **over) -> dict:
    """The synthetic chain-of-masses design of tests/designs.py at schema v6, its reference
    ``kind`` "online" (the firmware's) or "table", with ``section__key=value`` overrides."""
    des = _chain_design(n_mass)
    des.pop("hash")
    des["version"] = 6
    if kind == "online":
        des["reference"] = {**ONLINE_REF, "excursion_rows": excursion_rows(n_mass)}
    elif kind == "table":
        des["reference"] = dict(TABLE_REF)
    else:
        raise ValueError(f"unknown reference kind {kind!r}")
    safety = {k: v for k, v in des["safety"].items() if not k.startswith("crash_detect")}
    des["safety"] = {**safety, **DETECTION}
    for path, v in over.items():
        sec, key = path.split("__")
        des[sec][key] = v
    return rehash(des)


def rehash(des: dict) -> dict:
    """Store the design's content hash in it (after a change) and return it."""
    des["hash"] = design_hash(des)
    return des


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


class Rig:
    """Core plus a plant-side codec that sends sensor frames on the DBC schedule, signed as the plant
    node signs them (SecOC, ``rt.secoc``, with the plant's tick = the core's), and checks the core's
    ActuatorCmd signatures. ``forge`` names frames sent with a wrong MAC (an attacker without the key)."""

    def __init__(self, des, codec=None, budget_ns=10**9, key=TEST_KEY):
        # a 1 s execution budget by default: these are functional tests, and a step preempted on a
        # loaded machine must not raise the overrun fault here (tests/test_rt_timing.py sets its own)
        self.core = Core(budget_ns=budget_ns)
        self.core.configure(des, codec=codec, key=key)
        self.auth = Authenticator(key, secured_data_ids(FRAMES))  # the plant's
        self.cmd_auth = []  # SecOC status of each ActuatorCmd the core sent
        self.forge = set()
        self.plant = FrameCodec()
        self.ids = {n: self.plant.frame_id(self.plant.names.index(n)) for n in self.plant.names}
        self.rx, self.tx = RxBatch(16), TxBatch(8)
        self.buf = bytearray(64)
        self.x_belt, self.a_veh, self.f_meas, self.fault, self.enc_status, self.acc_status = (
            0.0, 0.0, 200.0, 0, 0, 0)
        # the optional pre-crash sensor: off unless a test turns it on (its cycle is the DBC's)
        self.v_close, self.v_sigma, self.pc_status = 0.0, 0.0, PRECRASH_NO_TARGET
        self.pc_cycle = int(self.plant.cycle_ticks(self.plant.names.index("PreCrash")))
        self.send = {"BeltEncoder": True, "CrashSensor": True, "ActuatorStatus": True, "PreCrash": False}
        self.corrupt = set()
        self.tick = 0
        self.sent = []  # decoded ActuatorCmd (tick, f, mode) per tick where one was sent
        self.status = []  # decoded CtrlStatus (tick, state, ref source) per tick where one was sent

    def frame(self, name, values):
        idx = self.plant.names.index(name)
        v = np.zeros(self.plant.n_signals(idx))
        for k, s in enumerate(self.plant.signal_names(idx)):
            v[k] = values.get(s, 0.0)
        assert self.plant.encode(idx, v, self.buf) in (0, 1)
        fid, n = self.ids[name], self.plant.length(idx)
        if self.auth.secured(fid):
            assert self.auth.sign(fid, self.buf, self.tick) == SECOC_OK
        data = bytearray(self.buf[:n])
        if name in self.corrupt:
            data[3] ^= 0x40
            if self.auth.secured(fid):  # a corrupted frame with a valid MAC: the E2E check's job
                self.auth.sign(fid, data, self.tick)
        if name in self.forge:
            data[9] ^= 0x5A  # no key: the MAC is wrong
        self.rx.push(fid, data, n)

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
            if k % self.pc_cycle == 0 and self.send["PreCrash"]:
                self.frame("PreCrash", {"v_close_mps": self.v_close, "v_close_sigma_mps": self.v_sigma,
                                        "PreCrash_Status": self.pc_status})
            st = self.core.step(k, self.rx, self.tx)
            assert self.rx.count == 0
            self.check_tx()
            self.tick += 1
        return st

    def check_tx(self):
        out = np.zeros(16)
        for i in range(self.tx.count):
            fid, data = self.tx.frame(i)
            idx = self.plant.index_of(fid)
            if self.auth.secured(fid):
                self.cmd_auth.append(self.auth.verify(fid, data, len(data), self.tick))
            assert self.plant.decode(fid, data, len(data), out) in (0, 2)
            names = self.plant.signal_names(idx)
            if self.plant.names[idx] == "ActuatorCmd":
                f = out[names.index("f_cmd_n")]
                assert 0.0 <= f <= 16000.0
                self.sent.append((self.tick, f, int(out[names.index("ActuatorCmd_Mode")])))
            else:
                assert math.isfinite(out[names.index("a_chest_est_mps2")])
                self.status.append((self.tick, int(out[names.index("CtrlStatus_State")]),
                                    int(out[names.index("CtrlStatus_RefSource")])))

