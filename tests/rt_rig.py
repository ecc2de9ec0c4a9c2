"""Shared pieces of the firmware-core tests (tests/test_rt_*.py): the synthetic design with overrides,
the plain-loop reference observer, and ``Rig``, a core fed sensor frames on the DBC schedule.

The design is the chain of masses of tests/designs.py (webbing, chest, spine, ...) with springs and
dampers, discretized with scipy, with a Kalman gain from the discrete Riccati equation.
"""

from __future__ import annotations

import math

import numpy as np
from designs import make_design as _chain_design

from rt.codec import FrameCodec
from rt.config import design_hash
from rt.core import Core, RxBatch, TxBatch
from rt.enums import TICK_S

TS = TICK_S


def make_design(n_mass: int = 3, **over) -> dict:
    """The synthetic chain-of-masses design of tests/designs.py, with ``section__key=value`` overrides."""
    des = _chain_design(n_mass)
    des.pop("hash")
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
    """Core plus a plant-side codec that sends sensor frames on the DBC schedule."""

    def __init__(self, des, codec=None, budget_ns=10**9):
        # a 1 s execution budget by default: these are functional tests, and a step preempted on a
        # loaded machine must not raise the overrun fault here (tests/test_rt_timing.py sets its own)
        self.core = Core(budget_ns=budget_ns)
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

