"""The generated C core (sim/codegen/c_core.py, sim/codegen/c_firmware.py) against the Python core (rt.core).

Closed loops, each core in its own run: the real plant on ncap56 with the one design (an electric
actuator, so the device-input model runs), and the synthetic chain of tests/designs.py behind the
plant's frames. Fault cases feed both cores the same frames tick by tick ("twins") and compare the
step bits, states, fault bits and transmitted bytes at every tick. SecOC is on throughout (the
secured frames signed by the plant's ``rt.secoc.Authenticator``, ActuatorCmd by each core, checked by
the plant): the transmitted bytes compared include the freshness and MAC bytes, and an attack
sequence (forged, replayed, stale, wrong-key, wrong-length frames) gives both cores the same
statuses, counters and fault words. The C's HMAC (OpenSSL libcrypto) is checked against the
standard library's and the openssl command's.

The two cores do the same arithmetic, so every comparison is exact: the C core's fused observer
matrices are the Python core's (``rt.observer.Observer``, built in a fixed order by
``rt.linalg.matmul``), both sum every product left to right from 0.0 (``rt.linalg.RowDot``, the C
loops) without BLAS, and the C is built with ``-ffp-contract=off`` (one rounding per operation, as
Python's floats). ``tests/test_reproducible.py`` runs these twins under every OpenBLAS kernel the CPU
has. Exactness is what makes the comparison possible at all on the synthetic design's loop at full
gain: it amplifies a rounding difference tenfold every ten ticks or so (the Python core with K
changed by one ulp departs from itself by far more than 1e-9 within the run, a test shows), so no
tolerance would be derived from rounding there.
"""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
import math
import shutil
import subprocess
from collections import deque

import numpy as np
import pytest
from designs import PRECRASH_SIGMA_MPS, PRECRASH_V_MPS, chain_model, make_design, pulse_a_veh

from rt._generated.frames import FRAMES
from rt.codec import FrameCodec
from rt.config import design_hash, load_design
from rt.core import ST_NOT_CONFIGURED, ST_OVERRUN, ST_RX_BAD_BATCH, ST_TX_FULL, Core, RxBatch, TxBatch
from rt.enums import (
    ACTIVE,
    FAULT_AUTH,
    FAULT_CLOCK,
    FAULT_ENCODER_E2E,
    FAULT_ENCODER_STALE,
    FAULT_RANGE,
    FAULT_SENSOR,
    PRECRASH_NO_TARGET,
    PRECRASH_VALID,
    SAFE,
    STANDBY,
    TICK_S,
)
from rt.errors import InputError
from rt.secoc import SECOC_OK, TEST_KEY, Authenticator, secured_data_ids
from sim.codegen import c_firmware
from sim.codegen.c_core import KEY_STATUS
from sim.codegen.c_firmware import CCore
from sim.devices.sensors import FRAME_CYCLE_TICKS
from sim.loop.firmware_side import FirmwareSide, auth_counters
from sim.loop.plant_side import PlantFrames

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")

#: what one ulp of K becomes in the synthetic loop at full gain (RMSE of the force, N): far above
#: any rounding bound, the reason the twins are compared exactly
AMPLIFIED_N = 1e-9
FIELDS = ("f_cmd_n", "a_chest_est_mps2", "a_ref_mps2")


def _rmse(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2))) if len(a) else 0.0


def _redo(des: dict) -> dict:
    des["hash"] = design_hash(des)
    return des


# ------------------------------------------------------------------------- closed loops


def synthetic_loop(des: dict, controller: str, n_ticks: int = 2000, n_mass: int = 3):
    """tests/designs.py's closed loop (truth chain 15 % stiffer, half-sine crash, PreCrash radar until
    contact) with the named core; returns (records, tx frames per tick)."""
    design = load_design(des)
    at, bt, ct, *_ = chain_model(n_mass, stiff=1.15, k_seat=3.0e4)
    run = dataclasses.replace(design, safety=dataclasses.replace(design.safety, x_belt_range_m=(-0.5, 0.5)))
    fw = FirmwareSide(run, record_ticks=n_ticks, controller=controller)
    frames, rng = PlantFrames(), np.random.default_rng(1)
    f_pre = design.controller.f_pretension_n
    a_true = pulse_a_veh(np.arange(n_ticks) * TICK_S)
    k_contact = int(np.argmax(a_true != 0.0))
    res = design.sensors.encoder_resolution_m
    xt = np.zeros(at.shape[0])
    line = deque([f_pre] * design.actuator.delay_ticks)
    f_act, mode_act, to_plant, txs = f_pre, 1, [], []
    for k in range(n_ticks):
        frames.tick = k  # the plant's freshness value
        for fid, data in to_plant:
            if fid == frames.cmd_id:
                assert frames.verify_command(data, k) == SECOC_OK, k  # the core's signature holds
                _st, mode_act, f_cmd = frames.decode_command(data)
                line.append(f_cmd)
                f_act = line.popleft()
        to_ctrl = []
        if k % design.sensors.encoder_period_ticks == 0:
            to_ctrl.append(frames.encoder(round(float(ct[0] @ xt) / res) * res))
        if k % design.sensors.accel_period_ticks == 0:
            noise = design.sensors.accel_noise_mps2 * rng.standard_normal()
            to_ctrl.append(frames.accel(float(a_true[k] + noise)))
        if k % FRAME_CYCLE_TICKS["ActuatorStatus"] == 0:
            to_ctrl.append(frames.status(f_act, mode_act, 0))
        if k % FRAME_CYCLE_TICKS["PreCrash"] == 0:
            to_ctrl.append(frames.precrash(PRECRASH_VALID, PRECRASH_V_MPS, PRECRASH_SIGMA_MPS)
                           if k < k_contact else frames.precrash(PRECRASH_NO_TARGET, 0.0, 0.0))
        to_plant = fw.cycle(k, to_ctrl)
        txs.append(to_plant)
        xt = at @ xt + bt @ np.array([f_act - design.model.u_eq[0], a_true[k]])
    return fw.records().copy(), txs


#: the synthetic design's integral gain is cut to this fraction (and Kp to 1 N/(m/s^2)) for the closed
#: loop: with the full gains its ACTIVE loop is a rate-limited limit cycle (see the next test)
TAME_K, TAME_KP = 0.03, 1.0


def test_synthetic_design_at_full_gain_amplifies_one_ulp():
    """Why the closed-loop comparison tames the synthetic gains: the Python core against itself with K
    changed by one ulp departs by more than the asked agreement within the run."""
    des = make_design(3, "online")
    nudged = make_design(3, "online")
    nudged["controller"]["k_n_per_mps"] = math.nextafter(nudged["controller"]["k_n_per_mps"], math.inf)
    rp, _ = synthetic_loop(des, "python")
    rn, _ = synthetic_loop(_redo(nudged), "python")
    assert _rmse(rp["f_cmd_n"], rn["f_cmd_n"]) > AMPLIFIED_N


def test_synthetic_closed_loop_agrees():
    des = make_design(3, "online")
    des["controller"]["k_n_per_mps"] *= TAME_K
    des["controller"]["kp_n_per_mps2"] = TAME_KP
    rp, tp = synthetic_loop(_redo(des), "python")
    rc, tc = synthetic_loop(des, "c")
    assert (rp["state"] == ACTIVE).any()
    for f in FIELDS:
        assert np.array_equal(rp[f], rc[f]), (f, _rmse(rp[f], rc[f]))
    for f in ("state", "mode", "status", "faults"):
        assert np.array_equal(rp[f], rc[f]), f
    assert tp == tc


def test_synthetic_closed_loop_at_full_gain_agrees():
    """The loop that amplifies one ulp tenfold every ten ticks: the twins stay bit-identical."""
    des = make_design(3, "online")
    rp, tp = synthetic_loop(des, "python")
    rc, tc = synthetic_loop(des, "c")
    assert (rp["state"] == ACTIVE).any()
    for f in FIELDS:
        assert np.array_equal(rp[f], rc[f]), (f, _rmse(rp[f], rc[f]))
    assert tp == tc


def test_one_design_closed_loop_on_the_real_plant_agrees(one_design, plant):
    from sim.crash.pulses import parse_pulse
    from sim.loop.frame_loop import run_frame_loop
    from sim.loop.plant_side import PlantSide

    d = load_design(one_design)
    assert d.actuator.kind != "ideal", "the one design is meant to run the device-input model"
    out = {}
    for ctl in ("python", "c"):
        side = PlantSide(parse_pulse("ncap56"), d, plant=plant, seed=1)
        fw = FirmwareSide(d, record_ticks=side.n_ticks, controller=ctl)
        txs, cycle = [], fw.cycle

        def rec(k, frames, cycle=cycle, txs=txs):
            sent = cycle(k, frames)
            txs.append(sent)
            return sent

        fw.cycle = rec
        run_frame_loop(side, fw)
        out[ctl] = (fw.records().copy(), txs, fw.counters())
    (rp, tp, cp), (rc, tc, cc) = out["python"], out["c"]
    assert (rp["state"] == ACTIVE).any()
    for f in FIELDS:
        assert np.array_equal(rp[f], rc[f]), (f, _rmse(rp[f], rc[f]))
    for f in ("state", "mode", "status", "faults"):
        assert np.array_equal(rp[f], rc[f]), f
    assert tp == tc  # byte-identical frames to the plant
    assert cc.pop("controller_impl") == "c" and cp.pop("controller_impl") == "python"
    assert cp == cc


# ------------------------------------------------------------------------------ twins


class Twins:
    """The Python core and the C core fed the same frames; every step compared. The plant's frames
    are signed with ``rt.secoc.TEST_KEY`` at the step's tick (the plant's clock is the cores')."""

    def __init__(self, des: dict, tx_capacity: int = 8) -> None:
        self.py, self.c = Core(budget_ns=10**9), CCore(budget_ns=10**9)
        for core in (self.py, self.c):
            core.configure(des)
            core.activate(0)
        self.rx = (RxBatch(16), RxBatch(16))
        self.tx = (TxBatch(tx_capacity), TxBatch(tx_capacity))
        self.plant = FrameCodec()
        self.ids = {n: self.plant.frame_id(self.plant.names.index(n)) for n in self.plant.names}
        self.buf = bytearray(64)
        self.auth = Authenticator(TEST_KEY, secured_data_ids(FRAMES))
        self.tick, self.sent = 0, []  # the plant's tick; every plant frame sent, in order
        self.x_belt, self.a_veh, self.f_meas, self.enc_status = 0.0, 0.0, 200.0, 0
        self.send = {"BeltEncoder": True, "CrashSensor": True, "ActuatorStatus": True, "PreCrash": False}
        self.corrupt, self.extra = set(), []
        self.states, self.faults_seen = [], 0

    def encode(self, name: str, values: dict, auth: Authenticator | None = None, lag: int = 0,
               corrupt: bool = False, codec: FrameCodec | None = None) -> bytes:
        """A plant frame as the plant sends it: encoded, then signed ``lag`` ticks before this one;
        ``corrupt``: a bit flipped between the two (a sender fault: authentic, but a CRC error);
        ``codec``: another sender's alive counters (an attacker's), not the plant's."""
        idx = self.plant.names.index(name)
        v = np.array([values.get(s, 0.0) for s in self.plant.signal_names(idx)])
        (codec or self.plant).encode(idx, v, self.buf)
        if corrupt:
            self.buf[3] ^= 0x40
        (auth or self.auth).sign(self.ids[name], self.buf, self.tick - lag)
        return bytes(self.buf[:self.plant.length(idx)])

    def frame(self, name: str, values: dict) -> None:
        data = self.encode(name, values, corrupt=name in self.corrupt)
        self.sent.append((self.ids[name], data))
        for rx in self.rx:
            rx.push(self.ids[name], data, len(data))

    def step(self, tick: int, rx_count=None) -> int:
        self.tick = tick
        if tick % 2 == 0 and self.send["BeltEncoder"]:
            self.frame("BeltEncoder", {"x_belt_m": self.x_belt, "BeltEncoder_Status": self.enc_status})
        if tick % 10 == 0 and self.send["CrashSensor"]:
            self.frame("CrashSensor", {"a_veh_mps2": self.a_veh})
        if tick % 10 == 5 and self.send["ActuatorStatus"]:
            self.frame("ActuatorStatus", {"f_meas_n": self.f_meas, "ActuatorStatus_Mode": 1})
        if tick % 100 == 0 and self.send["PreCrash"]:
            self.frame("PreCrash", {"v_close_mps": 15.0, "v_close_sigma_mps": 0.5, "PreCrash_Status": 1})
        for fid, data in self.extra:
            for rx in self.rx:
                rx.push(fid, data, len(data))
        self.extra = []
        if rx_count is not None:
            for rx in self.rx:
                rx.count = rx_count
        py, c = self.py, self.c
        st = [core.step(tick, rx, tx) & ~ST_OVERRUN
              for core, rx, tx in zip((py, c), self.rx, self.tx, strict=True)]
        assert st[0] == st[1], (tick, st)
        views = ("state", "mode", "faults", "faults_seen")
        assert [getattr(py, v) for v in views] == [getattr(c, v) for v in views], tick
        assert [self.tx[0].frame(i) for i in range(self.tx[0].count)] == \
               [self.tx[1].frame(i) for i in range(self.tx[1].count)], tick
        assert self.rx[0].count == self.rx[1].count == 0
        for name in ("a_chest_est_mps2", "f_cmd_n", "deflection_est_m"):
            assert getattr(py, name) == getattr(c, name), (tick, name, getattr(py, name) - getattr(c, name))
        for name in ("rx_e2e_errors", "rx_repeated", "rx_ignored", "tx_errors", "tick_slips",
                     "precrash_rejected", "trigger_tick"):
            assert getattr(py, name) == getattr(c, name), (tick, name)
        assert auth_counters(py) == auth_counters(c), tick
        assert py.reference.source == c.reference.source
        self.states.append(py.state)
        self.faults_seen |= py.faults_seen
        return st[0]

    def run(self, ticks) -> None:
        for k in ticks:
            self.step(k)


@pytest.fixture(scope="module")
def synth():
    return make_design(3, "online")


def test_burst_of_bad_crcs_gives_the_same_safe_and_recovery(synth):
    t = Twins(synth)
    t.run(range(0, 100))
    t.corrupt.add("BeltEncoder")
    t.run(range(100, 120))
    t.corrupt.clear()
    t.run(range(120, 2300))  # the E2E fault holds for the window, then recovery_ticks fault-free
    assert SAFE in t.states and t.states[-1] == STANDBY
    assert t.faults_seen & FAULT_ENCODER_E2E


def test_stale_encoder_gives_the_same_fault(synth):
    t = Twins(synth)
    t.run(range(0, 50))
    t.send["BeltEncoder"] = False
    t.run(range(50, 120))
    assert t.states[-1] == SAFE and t.faults_seen & FAULT_ENCODER_STALE


def test_bad_ticks_and_slips_give_the_same_clock_reaction(synth):
    t = Twins(synth)
    t.run(range(0, 30))
    t.step(29)  # not after the previous tick: CLOCK, SAFE, only the SAFE command
    t.run(range(30, 40))
    t.run(range(45, 60))  # 4 missed ticks: predicted across
    t.run(range(80, 90))  # 19 missed: CLOCK
    assert SAFE in t.states and t.faults_seen & FAULT_CLOCK


def test_active_then_a_fault_latches_safe_the_same_way(synth):
    t = Twins(synth)
    t.send["PreCrash"] = True
    t.run(range(0, 150))
    assert t.py.trigger(150) and t.c.trigger(150)
    for k in range(150, 260):
        t.x_belt, t.a_veh = 2e-4 * (k - 150), -200.0
        t.step(k)
    t.send["ActuatorStatus"] = False
    t.run(range(260, 360))
    assert ACTIVE in t.states and t.states[-1] == SAFE


def test_value_checks_and_batch_misuse_give_the_same_bits(synth):
    t = Twins(synth, tx_capacity=1)  # both frames due at tick % 100 == 0: one does not fit
    t.run(range(0, 20))
    t.enc_status = 1  # the sensor flags its sample
    t.run(range(20, 24))
    t.enc_status, t.x_belt = 0, 5.0  # outside the design range
    t.run(range(24, 28))
    t.x_belt = 0.0
    enc = t.ids["BeltEncoder"]
    t.extra = [(enc, bytes(7)), (0x7FF, bytes(8))]  # wrong length, unknown id
    t.step(28)
    st = t.step(29, rx_count=-3)
    assert st & ST_RX_BAD_BATCH
    t.run(range(30, 101))
    assert t.faults_seen & FAULT_SENSOR and t.faults_seen & FAULT_RANGE
    assert t.py.tx_errors > 0 and t.step(200) & ST_TX_FULL


@pytest.mark.parametrize("kind", ["semi-active", "electric"])
def test_device_input_model_matches(synth, kind):
    des = dict(synth, actuator=dict(synth["actuator"], kind=kind, pyro_stroke_m=0.05, pyro_time_s=0.004,
                                    pyro_stall_n=2500.0))
    if kind == "electric":
        des["actuator"].update(p_max_w=3000.0, v_max_mps=4.0)
    t = Twins(_redo(des))
    t.run(range(0, 100))
    assert t.py.trigger(100) and t.c.trigger(100)
    for k in range(100, 400):  # pay-out in, out and holding: every branch of the brake's force
        t.x_belt = 0.01 * math.sin((k - 100) / 40.0)
        t.a_veh = -150.0
        t.step(k)
    assert t.states[-1] == ACTIVE


# -------------------------------------------------------------------------------- SecOC


def test_attacks_give_the_same_statuses_counters_and_faults(synth):
    """Forged (random and zero MAC, valid E2E), wrong-key, replayed, stale, early and wrong-length
    frames among the genuine ones, then a restart: both cores reject the same frames for the same
    reasons, keep STANDBY (AUTH is reported, not a SAFE cause; genuine frames keep the streams
    fresh), never trigger on the forged crash pulse, and re-synchronise after the restart."""
    t = Twins(synth)
    rng = np.random.default_rng(15)
    other = Authenticator(bytes(range(100, 132)), secured_data_ids(FRAMES))
    forger = FrameCodec()  # valid CRCs and counters of its own (the plant's streams are not disturbed)
    crash = {"a_veh_mps2": -400.0}
    t.run(range(0, 100))
    for k in range(100, 400):
        t.tick = k
        kind = k % 8
        name = ("CrashSensor", "BeltEncoder", "ActuatorStatus", "PreCrash")[(k // 8) % 4]
        vals = crash if name == "CrashSensor" else {"x_belt_m": 0.3, "f_meas_n": 5000.0, "v_close_mps": 40.0,
                                                    "v_close_sigma_mps": 0.1, "PreCrash_Status": 1}
        if kind == 0:  # forged: a plausible frame with a random MAC
            data = bytearray(t.encode(name, vals, codec=forger))
            data[9:12] = rng.bytes(3)
        elif kind == 1:  # forged with the freshness byte and MAC zero (an attacker without SecOC)
            data = bytearray(t.encode(name, vals, codec=forger))
            data[8:12] = bytes(4)
        elif kind == 2:  # signed with another key
            data = t.encode(name, vals, codec=forger, auth=other)
        elif kind == 3:  # a genuine frame sent again a few ticks later
            data = next(d for fid, d in reversed(t.sent) if fid == t.ids["BeltEncoder"])
            name = "BeltEncoder"
        elif kind == 4:  # genuine but held back past the acceptance window
            data = t.encode(name, vals, codec=forger, lag=40)
        elif kind == 5:  # signed for a tick too far ahead
            data = t.encode(name, vals, codec=forger, lag=-6)
        elif kind == 6:  # the 8-byte layout of a DBC without SecOC
            data = t.encode(name, vals, codec=forger)[:8]
        else:
            data = b""
        if data:
            t.extra = [(t.ids[name], bytes(data))]
        t.step(k)
    assert set(t.states[100:]) == {STANDBY}
    assert t.faults_seen & FAULT_AUTH
    by = auth_counters(t.c)["auth_rejected_by"]
    assert all(by[r] > 0 for r in ("mac", "replay", "stale", "length")), by
    for core in (t.py, t.c):  # a restart: the freshness state is forgotten
        core.deactivate()
        core.activate(400)
    old = next(d for fid, d in reversed(t.sent) if fid == t.ids["CrashSensor"])
    t.run(range(400, 420))
    t.extra = [(t.ids["CrashSensor"], old)]  # recorded before the restart: stale now
    t.run(range(420, 600))
    assert set(t.states[-150:]) == {STANDBY} and not t.py.faults_active & FAULT_AUTH
    t.a_veh = -400.0  # the genuine crash pulse triggers
    t.run(range(600, 700))
    assert t.states[-1] == ACTIVE


@pytest.mark.parametrize("n_key", [16, 32])
def test_the_c_hmac_is_the_standard_librarys_and_openssls(synth, n_key):
    rng = np.random.default_rng(n_key)
    key = rng.bytes(n_key)
    c = CCore()
    c.configure(synth, key=key)
    assert not c.key_insecure
    msgs = [rng.bytes(n) for n in (0, 1, 18, 55, 56, 64, 65, 200)]
    for msg in msgs:
        assert c.mac(msg) == hmac.new(key, msg, hashlib.sha256).digest(), len(msg)
    if shutil.which("openssl") is None:
        return
    for msg in msgs[1:4]:
        cmd = ["openssl", "mac", "-digest", "SHA256", "-macopt", f"hexkey:{key.hex()}", "HMAC"]
        res = subprocess.run(cmd, input=msg, capture_output=True, check=True)
        assert c.mac(msg) == bytes.fromhex(res.stdout.decode().strip())


def test_the_c_core_signs_with_the_configured_key(synth):
    """Another key gives other MAC bytes, which the plant's Authenticator with that key accepts."""
    key = bytes(range(50, 66))
    py, c = Core(), CCore()
    rx, tx = RxBatch(4), TxBatch(4)
    sent = []
    for core in (py, c):
        core.configure(synth, key=key)
        core.activate(0)
        core.step(0, rx, tx)
        sent.append(tx.frame(0))
    assert sent[0] == sent[1]
    plant = Authenticator(key, secured_data_ids(FRAMES))
    fid, data = sent[1]
    assert plant.verify(fid, data, len(data), 1) == SECOC_OK
    assert Authenticator(TEST_KEY, secured_data_ids(FRAMES)).verify(fid, data, len(data), 1) != SECOC_OK


def test_the_key_is_checked_and_a_core_without_one_does_nothing(synth):
    c = CCore()
    for bad in (b"", bytes(15), bytes(24), bytes(33)):
        with pytest.raises(InputError) as err:
            c.configure(synth, key=bad)
        assert "\n" not in str(err.value)
    c.configure(synth)
    assert c.key_insecure
    rx, tx = RxBatch(4), TxBatch(4)
    c._lib.ab_core_configure(c._c)  # the C state reset: its key released
    c.activate(0)
    assert c.step(0, rx, tx) & ST_NOT_CONFIGURED
    assert c._lib.ab_core_set_key(c._c, bytes(24), 24) == KEY_STATUS.index("LENGTH")
    assert c.step(1, rx, tx) & ST_NOT_CONFIGURED
    assert c._lib.ab_core_set_key(c._c, bytes(32), 32) == KEY_STATUS.index("OK")
    c._lib.ab_core_configure(c._c)
    assert c._lib.ab_core_set_key(c._c, bytes(32), 32) == KEY_STATUS.index("OK")
    c.activate(2)
    assert not c.step(2, rx, tx) & ST_NOT_CONFIGURED
    fid, data = tx.frame(0)  # the ActuatorCmd, signed with the key set last
    assert Authenticator(bytes(32), secured_data_ids(FRAMES)).verify(fid, data, len(data), 2) == SECOC_OK


def test_missing_libcrypto_is_a_one_line_input_error(synth, tmp_path, monkeypatch):
    cc = tmp_path / "nossl"
    cc.write_text("#!/bin/sh\necho 'ab_core.c:7:10: fatal error: openssl/evp.h: No such file or directory'"
                  " >&2\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv("ACTIVEBELT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setattr(c_firmware, "_LIBS", {})
    with pytest.raises(InputError) as err:
        CCore().configure(synth)
    assert "\n" not in str(err.value) and "libcrypto" in str(err.value) and "libssl-dev" in str(err.value)


# --------------------------------------------------------------------------- the build


def test_missing_compiler_is_a_one_line_input_error(synth, tmp_path, monkeypatch):
    monkeypatch.setenv("ACTIVEBELT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("PATH", str(tmp_path))  # no gcc here
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(c_firmware, "_LIBS", {})
    with pytest.raises(InputError) as err:
        FirmwareSide(synth, controller="c")
    assert "\n" not in str(err.value) and "gcc" in str(err.value)


def test_failing_compiler_is_a_one_line_input_error(synth, tmp_path, monkeypatch):
    cc = tmp_path / "badcc"
    cc.write_text("#!/bin/sh\necho 'ab_core.c:1: error: refused' >&2\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv("ACTIVEBELT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setattr(c_firmware, "_LIBS", {})
    with pytest.raises(InputError) as err:
        CCore().configure(synth)
    assert "\n" not in str(err.value) and "refused" in str(err.value)


def test_the_controller_is_the_argument_given(synth):
    fw = FirmwareSide(synth, controller="c")
    assert fw.controller == "c" and isinstance(fw.core, CCore) and fw.counters()["controller_impl"] == "c"
    assert FirmwareSide(synth).controller == "python"
    with pytest.raises(ValueError):
        FirmwareSide(synth, controller="fortran")


def test_the_c_core_refuses_the_feedback_override(synth):
    fw = FirmwareSide(synth, controller="c")
    with pytest.raises(InputError):
        fw.core.override_feedback(0.0)
