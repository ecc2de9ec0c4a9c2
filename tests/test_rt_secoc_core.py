"""SecOC in the firmware core (rt.core with rt.secoc): genuine frames pass, forged, replayed, stale and
wrong-key frames are dropped before decode and counted, a spoofed crash pulse never triggers ACTIVE,
the core re-synchronises after a restart, and fuzzed authenticated traffic never raises."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rt_rig import Rig, make_design

from rt import state_machine as smm
from rt._generated.frames import FRAMES
from rt.codec import FrameCodec
from rt.config import load_design
from rt.core import ST_RX_AUTH, ST_TRIGGERED, Core, RxBatch, TxBatch
from rt.enums import ACT_FAULT_CMD_AUTH, FAULT_AUTH, FAULT_OVERRUN
from rt.secoc import (
    ACCEPT_TICKS,
    SECOC_MAC,
    SECOC_OK,
    SECOC_REPLAY,
    SECOC_STALE,
    TEST_KEY,
    Authenticator,
    secured_data_ids,
)

OTHER_KEY = bytes(range(100, 132))  # 32 bytes, not the test key
CRASH = -300.0  # m/s^2: 0.3 m/s per 1 ms sample, the rig's 0.5 m/s detection threshold in 2 samples
IDS = {f["name"]: f["frame_id"] for f in FRAMES}


@pytest.fixture(scope="module")
def des():
    return load_design(make_design(3))


class Attacker:
    """Builds frames with a valid E2E CRC and a plausible alive counter (both public), signed with
    ``key`` (None: no key, a wrong MAC) at freshness ``fv``."""

    def __init__(self, key=None):
        self.codec = FrameCodec()
        self.auth = Authenticator(key if key is not None else OTHER_KEY, secured_data_ids(FRAMES))
        self.keyless = key is None
        self.buf = bytearray(64)

    def frame(self, name: str, values: dict, fv: int) -> bytes:
        c = self.codec
        idx = c.names.index(name)
        v = np.zeros(c.n_signals(idx))
        for k, s in enumerate(c.signal_names(idx)):
            v[k] = values.get(s, 0.0)
        assert c.encode(idx, v, self.buf) in (0, 1)
        assert self.auth.sign(IDS[name], self.buf, fv) == SECOC_OK
        data = bytearray(self.buf[:c.length(idx)])
        if self.keyless:
            data[9] ^= 0xA5  # the first MAC byte guessed wrong
        return bytes(data)


def _crash(value=CRASH):
    return {"a_veh_mps2": value, "CrashSensor_Status": 0}


# ------------------------------------------------------------------------------ genuine traffic
def test_genuine_frames_pass_and_the_command_is_signed(des):
    r = Rig(des)
    r.core.activate(0)
    r.step(400)
    c = r.core
    assert c.state == smm.STANDBY and c.faults_seen == 0
    assert c.auth_rejected == 0 and set(c.auth_rejected_by.values()) == {0}
    assert c.key_insecure is True
    # every ActuatorCmd the core sent verifies at the plant with the plant's tick, freshness = tick
    assert len(r.cmd_auth) == 200 and set(r.cmd_auth) == {SECOC_OK}
    assert r.auth.last_fv(IDS["ActuatorCmd"]) == 398


def test_genuine_crash_pulse_triggers(des):
    r = Rig(des)
    r.core.activate(0)
    r.step(100)
    r.a_veh = CRASH
    st_all = 0
    for _ in range(60):
        st_all |= r.step(1)
    assert r.core.state == smm.ACTIVE and st_all & ST_TRIGGERED
    assert r.core.auth_rejected == 0


def test_a_real_key_is_not_insecure(des):
    r = Rig(des, key=OTHER_KEY)
    r.core.activate(0)
    r.step(100)
    assert r.core.key_insecure is False and r.core.auth_rejected == 0 and r.core.state == smm.STANDBY
    assert set(r.cmd_auth) == {SECOC_OK}
    plant_with_test_key = Authenticator(TEST_KEY, secured_data_ids(FRAMES))
    fid, data = r.tx.frame(0)
    assert plant_with_test_key.verify(fid, data, len(data), r.tick - 1) == SECOC_MAC


def test_bad_key_is_a_configure_error_without_the_key(des):
    from rt.errors import InputError

    key = b"\x8f" * 20
    with pytest.raises(InputError) as exc:
        Core().configure(des, key=key)
    assert key.hex() not in str(exc.value) and "8f8f" not in str(exc.value)


# ------------------------------------------------------------------------------ attacks on the crash
def _spoofed_crash(des, attack: str):
    """The genuine crash sensor reports a quiet car; ``attack`` injects crash frames. Returns the rig
    and the OR of all step statuses."""
    quiet = Rig(des)
    recorded = {}
    if attack.startswith("replay"):
        # genuine crash frames of the same key, recorded from a run in which the car really crashed
        src = Rig(des)
        src.core.activate(0)
        src.a_veh = CRASH
        for k in range(600):
            if k % 10 == 0:
                src.frame("CrashSensor", _crash())
                recorded[k] = src.rx.frame(src.rx.count - 1)[1]
            src.rx.clear()
            src.tick += 1
    r = quiet
    r.core.activate(0)
    atk = Attacker(key=OTHER_KEY if attack == "wrong_key" else None)
    st_all = 0
    for k in range(600):
        r.tick = k
        if k >= 100:
            if attack in ("forged", "wrong_key"):  # every tick, at the freshness of now
                r.rx.push(IDS["CrashSensor"], atk.frame("CrashSensor", _crash(), k), 12)
            elif attack == "stale":  # signed right, but held back longer than the window
                data = Attacker(key=TEST_KEY).frame("CrashSensor", _crash(), k - ACCEPT_TICKS - 1)
                r.rx.push(IDS["CrashSensor"], data, 12)
            elif attack == "replay_same_tick_later":  # one tick after the genuine frame of that tick
                if (k - 1) in recorded:
                    r.rx.push(IDS["CrashSensor"], recorded[k - 1], 12)
            elif attack == "replay_delayed":  # 5 ms later: stale
                if (k - 50) in recorded:
                    r.rx.push(IDS["CrashSensor"], recorded[k - 50], 12)
        st_all |= r.step(1)
        assert r.core.state != smm.ACTIVE, f"{attack}: ACTIVE at tick {k}"
        assert r.core.a_veh_mps2 == 0.0
    return r, st_all


@pytest.mark.parametrize("attack,reason", [("forged", "mac"), ("wrong_key", "mac"), ("stale", "stale"),
                                           ("replay_same_tick_later", "replay"), ("replay_delayed", "stale")])
def test_spoofed_crash_pulse_never_triggers(des, attack, reason):
    r, st_all = _spoofed_crash(des, attack)
    c = r.core
    assert not st_all & ST_TRIGGERED and c.state == smm.STANDBY
    assert c.trigger_tick < 0  # detection never fired
    assert c.auth_rejected > 0 and c.auth_rejected_by[reason] == c.auth_rejected
    assert st_all & ST_RX_AUTH and c.faults_seen & FAULT_AUTH
    # AUTH is reported only: the genuine streams keep the core in STANDBY, no other fault
    assert c.faults_seen & ~(FAULT_AUTH | FAULT_OVERRUN) == 0


def test_the_replayed_frames_are_genuine_ones():
    """The replay attack's frames do pass where and when they were sent (so the test above rejects
    them for their freshness, not their MAC)."""
    a = Attacker(key=TEST_KEY)
    rx = Authenticator(TEST_KEY, secured_data_ids(FRAMES))
    data = a.frame("CrashSensor", _crash(), 70)
    assert rx.verify(IDS["CrashSensor"], data, 12, 70) == SECOC_OK
    assert rx.verify(IDS["CrashSensor"], data, 12, 71) == SECOC_REPLAY
    assert Authenticator(TEST_KEY, secured_data_ids(FRAMES)).verify(
        IDS["CrashSensor"], data, 12, 70 + ACCEPT_TICKS + 1) == SECOC_STALE


# ------------------------------------------------------------------------------ nothing changes
@pytest.mark.parametrize("trigger", [False, True])
def test_forged_frames_change_neither_estimate_nor_state(des, trigger):
    """Two cores, the same genuine traffic; one also gets forged, wrong-key, replayed and stale frames
    of every secured rx stream, every tick. Estimate, state, command and sent ActuatorCmd bytes are
    identical bit for bit; only the AUTH bit and the counters differ."""
    base, hit = Rig(des), Rig(des)
    forger, wrong = Attacker(), Attacker(key=OTHER_KEY)
    for r in (base, hit):
        r.core.activate(0)
        if trigger:
            r.core.trigger(0)
    last, sent = [], []
    genuine = hit.frame

    def recording_frame(name, values):  # the genuine frames of a tick, to replay one tick later
        genuine(name, values)
        sent.append(hit.rx.frame(hit.rx.count - 1))

    hit.frame = recording_frame
    n_injected = 0
    for k in range(500):
        for r in (base, hit):
            r.x_belt = 0.01 * math.sin(k / 30.0)
            r.a_veh = -40.0 * math.sin(k / 90.0)
            r.f_meas = 300.0 + k
        hit.tick = k
        inj = [(IDS["BeltEncoder"], forger.frame("BeltEncoder", {"x_belt_m": 0.3}, k)),
               (IDS["CrashSensor"], wrong.frame("CrashSensor", _crash(), k)),
               (IDS["ActuatorStatus"], forger.frame("ActuatorStatus", {"f_meas_n": 9000.0}, k + 1)),
               (IDS["PreCrash"], wrong.frame("PreCrash", {"PreCrash_Status": 1, "v_close_mps": 60.0}, k))]
        inj += last  # last tick's genuine frames again
        for fid, data in inj:
            assert hit.rx.push(fid, data, len(data))
        n_injected += len(inj)
        sent.clear()
        for r in (base, hit):
            r.step(1)
        last = list(sent)
        cb, ch = base.core, hit.core
        assert ch.state == cb.state and ch.f_cmd_n == cb.f_cmd_n and ch.mode == cb.mode
        assert np.array_equal(ch.x_hat, cb.x_hat) and ch.a_chest_est_mps2 == cb.a_chest_est_mps2
        assert (ch.x_belt_m, ch.a_veh_mps2, ch.f_meas_n) == (cb.x_belt_m, cb.a_veh_mps2, cb.f_meas_n)
        assert ch.faults_active & ~FAULT_AUTH == cb.faults_active
        assert ch.faults_active & FAULT_AUTH
        sent_b = [base.tx.frame(i) for i in range(base.tx.count) if base.tx.ids[i] == IDS["ActuatorCmd"]]
        sent_h = [hit.tx.frame(i) for i in range(hit.tx.count) if hit.tx.ids[i] == IDS["ActuatorCmd"]]
        assert sent_h == sent_b
    assert hit.core.auth_rejected == n_injected and base.core.auth_rejected == 0
    assert hit.core.rx_e2e_errors == base.core.rx_e2e_errors == 0  # dropped before the E2E check
    by = hit.core.auth_rejected_by
    assert by["mac"] == 4 * 500 and by["replay"] == n_injected - 4 * 500


# ------------------------------------------------------------------------------ counters, fault bit
def test_counters_and_the_auth_bit_per_reason(des):
    r = Rig(des)
    r.core.activate(0)
    r.step(20)
    fid = IDS["BeltEncoder"]
    good = Attacker(key=TEST_KEY)
    cases = [  # (frame, expected reason)
        (Attacker().frame("BeltEncoder", {}, r.tick), "mac"),
        (good.frame("BeltEncoder", {}, r.tick - ACCEPT_TICKS - 1), "stale"),
        (good.frame("BeltEncoder", {}, r.tick - 2), "replay"),  # the genuine frame of tick-2 came first
        (good.frame("BeltEncoder", {}, r.tick)[:8], "length"),
        (good.frame("BeltEncoder", {}, r.tick) + b"\0\0\0\0", "length"),
    ]
    for n, (data, reason) in enumerate(cases, start=1):
        before = dict(r.core.auth_rejected_by)
        r.rx.push(fid, data, len(data))
        st_ = r.step(1)
        assert st_ & ST_RX_AUTH and r.core.faults_active & FAULT_AUTH, reason
        assert r.core.auth_rejected == n
        after = r.core.auth_rejected_by
        assert after[reason] == before[reason] + 1
        assert sum(after.values()) == n
        st_ = r.step(1)  # the next clean step: the bit is for that step only
        assert not st_ & ST_RX_AUTH and not r.core.faults_active & FAULT_AUTH
        assert r.core.state == smm.STANDBY
    assert r.core.faults_seen == FAULT_AUTH
    assert FAULT_AUTH & smm.FAULTS_INFO and ACT_FAULT_CMD_AUTH


def test_auth_bit_reaches_ctrl_status_of_its_step(des):
    r = Rig(des)
    r.core.activate(0)
    r.step(100)  # tick 100 sends CtrlStatus
    r.rx.push(IDS["CrashSensor"], Attacker().frame("CrashSensor", _crash(), 100), 12)
    r.step(1)
    codec = FrameCodec()
    i = codec.names.index("CtrlStatus")
    out = np.zeros(codec.n_signals(i))
    fid, data = next(r.tx.frame(j) for j in range(r.tx.count) if r.tx.ids[j] == IDS["CtrlStatus"])
    assert codec.decode(fid, data, len(data), out) == 0
    assert int(out[list(codec.signal_names(i)).index("CtrlStatus_Faults")]) & FAULT_AUTH


# ------------------------------------------------------------------------------ restarts
def test_resync_after_reconfigure_and_reactivate(des):
    r = Rig(des)
    r.core.activate(0)
    r.step(300)
    assert r.core.auth_rejected == 0
    old = {}
    a = Attacker(key=TEST_KEY)
    old["CrashSensor"] = a.frame("CrashSensor", _crash(), 290)  # genuine, from before the restart
    # the core restarts (deactivate, configure again, activate) while the time base runs on
    r.core.deactivate()
    r.core.configure(des)
    r.plant.reset()  # a new codec in the core: its alive counters restart, the plant's E2E follows
    r.tick = 5000
    r.core.activate(5000)
    r.step(200)
    assert r.core.auth_rejected == 0 and r.core.state == smm.STANDBY and r.core.faults_seen == 0
    assert set(r.cmd_auth[-100:]) == {SECOC_OK}  # the plant takes the restarted core's commands
    # a frame recorded before the restart is stale now
    r.rx.push(IDS["CrashSensor"], old["CrashSensor"], 12)
    r.step(1)
    assert r.core.auth_rejected_by["stale"] == 1
    # activate again: the authenticator forgets its last values, so the next genuine frame of a
    # sender whose clock restarted lower re-synchronises (here: the rig's plant restarted too)
    r.core.deactivate()
    r.core.activate(9000)
    r.tick = 9000
    r.step(50)
    assert r.core.auth_rejected == 0 and r.core.state == smm.STANDBY


def test_reconfigure_with_another_key(des):
    r = Rig(des)
    r.core.activate(0)
    r.step(50)
    r.core.deactivate()
    r.core.configure(des, key=OTHER_KEY)
    r.plant.reset()
    r.core.activate(50)
    r.step(20)  # the plant still signs with the test key: every secured frame is dropped
    assert r.core.key_insecure is False
    assert r.core.auth_rejected == r.core.auth_rejected_by["mac"] > 0
    assert set(r.cmd_auth[-10:]) == {SECOC_MAC}  # and the plant drops the core's commands
    r.auth = Authenticator(OTHER_KEY, secured_data_ids(FRAMES))
    n = r.core.auth_rejected
    r.step(20)
    assert r.core.auth_rejected == n and set(r.cmd_auth[-10:]) == {SECOC_OK}


def test_clock_fault_command_gets_a_fresh_value(des):
    """A non-increasing tick sends a SAFE command at once; it is signed with a freshness value after
    the last one sent, so the actuator takes it (not as a replay)."""
    r = Rig(des)
    r.core.activate(0)
    r.step(100)
    r.tick = 99  # the step before again
    r.step(1)
    assert r.core.state == smm.SAFE
    assert r.cmd_auth[-1] == SECOC_OK and r.auth.last_fv(IDS["ActuatorCmd"]) == 99
    r.tick = 101
    r.step(3)  # tick 100 was taken by the SAFE command; the core's next commands still verify
    assert r.cmd_auth[-1] == SECOC_OK


# ------------------------------------------------------------------------------ fuzzing
_SEC_RX = [IDS[n] for n in ("BeltEncoder", "CrashSensor", "ActuatorStatus", "PreCrash")]


_ATTACKERS = {}  # built once (a codec compiles its tables): the fuzz tests draw thousands of frames


@st.composite
def _unauthenticated_frame(draw, tick):
    if not _ATTACKERS:
        _ATTACKERS.update(genuine=Attacker(key=TEST_KEY), crash_no_key=Attacker(),
                          crash_wrong_key=Attacker(key=OTHER_KEY))
    kind = draw(st.sampled_from(["bytes", "crash_no_key", "crash_wrong_key", "crash_old"]))
    fid = draw(st.sampled_from(_SEC_RX + [0x10, 0x50, 0x7F0]))
    if kind == "bytes":
        ln = draw(st.integers(0, 64))
        return draw(st.sampled_from([fid] + _SEC_RX)), draw(st.binary(min_size=ln, max_size=ln)), ln
    if kind == "crash_old" and tick > ACCEPT_TICKS:  # genuine, but held back past the window
        fv = max(0, tick - draw(st.integers(ACCEPT_TICKS + 1, 255)))
        return IDS["CrashSensor"], _ATTACKERS["genuine"].frame("CrashSensor", _crash(), fv), 12
    atk = _ATTACKERS["crash_wrong_key" if kind == "crash_wrong_key" else "crash_no_key"]
    fv = max(0, tick + draw(st.integers(-3, 3)))
    return IDS["CrashSensor"], atk.frame("CrashSensor", _crash(), fv), 12


FUZZ = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@FUZZ
@given(data=st.data(), trigger_ticks=st.integers(0, 20))
def test_fuzzed_unauthenticated_traffic_never_raises_nor_triggers(des, data, trigger_ticks):
    r = Rig(des)
    r.core.activate(0)
    for k in range(25 + trigger_ticks):
        r.tick = k
        for fid, payload, ln in data.draw(st.lists(_unauthenticated_frame(k), max_size=6), label=f"t{k}"):
            r.rx.push(fid, payload, ln)
        st_ = r.step(1)
        assert isinstance(st_, int) and not st_ & ST_TRIGGERED
        assert r.core.state != smm.ACTIVE and r.core.a_veh_mps2 == 0.0
        assert 0.0 <= r.core.f_cmd_n <= 16000.0 and math.isfinite(r.core.a_chest_est_mps2)


@FUZZ
@given(frames=st.lists(st.tuples(st.sampled_from(_SEC_RX), st.binary(min_size=8, max_size=8),
                                 st.integers(-300, 300), st.integers(0, 64)), max_size=12),
       ticks=st.lists(st.one_of(st.integers(0, 3), st.integers(-(2**70), 2**70)), min_size=1, max_size=6))
def test_valid_mac_random_payloads_and_random_ticks_never_raise(des, frames, ticks):
    """Frames with a valid MAC over random authentic bytes (any CRC, counter, status, value), some cut
    or padded to random lengths, and random ticks (backwards, huge, negative): a defined status, a
    finite force in range, no exception."""
    core = Core(budget_ns=10**9)
    core.configure(des)
    core.activate(0)
    auth = Authenticator(TEST_KEY, secured_data_ids(FRAMES))
    rx, tx = RxBatch(16), TxBatch(8)
    tick = 0
    for step_no, dt in enumerate(ticks):
        tick = tick + dt if abs(dt) <= 3 else dt
        for fid, pdu, dfv, ln in frames:
            buf = bytearray(pdu) + bytearray(56)
            auth.sign(fid, buf, max(0, min(tick + dfv, 2**63)))
            n = ln if step_no % 2 else 12
            rx.push(fid, bytes(buf[:max(n, 0)]), n)
        st_ = core.step(tick, rx, tx)
        assert isinstance(st_, int) and rx.count == 0
        assert 0.0 <= core.f_cmd_n <= 16000.0 and math.isfinite(core.a_chest_est_mps2)
        assert 0 <= tx.count <= 2
        assert core.auth_rejected == sum(core.auth_rejected_by.values())
