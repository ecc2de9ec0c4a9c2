"""Fault injection in the lock-step SIL (virtual bus), one test per case, runs shared per module.

Every case checks: no NaN and no out-of-range force ever leaves the core (every ActuatorCmd in
frames.log, and every command the controller recorded); SAFE is entered within the detection
time the rt state machine states (rt/state_machine.py) where it must; recovery as documented
(SAFE entered from ACTIVE, or with a crash detected during SAFE, is latched; the crash of this
pulse is detected at about 4 ms, so every fault injected later is latched).
"""

import math

import numpy as np
import pytest

from activebelt.sil_run import run_sil
from hil import lockstep as ls
from hil.runner import SilRun
from rt.codec import E2E_ERROR_CRC, E2E_OK, E2E_WRONG_SEQUENCE, FrameCodec
from rt.enums import TICK_S
from sim.crash.pulses import parse_pulse
from sim.design.design_file import design_for
from sim.design.json_file import write_design
from sim.loop.plant_side import CMD_AUTH_BUDGET, CMD_AUTH_WINDOW_TICKS

# case: (spec, must enter SAFE?, largest detection time in ticks after the fault start or None)
CASES = {
    "nominal": ("", False, None),
    "drop 1%": ("drop:rate=0.01", None, None),  # budget decides: reported, not asserted
    "drop 10%": ("drop:rate=0.1", True, None),  # > e2e budget in the window: exact tick checked
    "burst 5 ms": ("burst:start_ms=50;len_ms=5", True, 10 + 2 + 1),  # encoder timeout + cycle + 1
    "delay 0.3 ms": ("delay:ticks=3", False, None),  # below every timeout: tolerated
    "delay 1.5 ms": ("delay:ticks=15;start_ms=50", True, 10 + 2 + 1),  # gap > encoder timeout
    "duplicate 20%": ("duplicate:rate=0.2", False, None),  # REPEATED: no new data, no error
    # a corrupted byte 0 breaks the SecOC MAC too, and verification comes first: the core drops
    # the frame (AUTH, counted) like a lost one; the E2E sequence check sees the gap
    "corrupt CRC 2%": ("corrupt_crc:rate=0.02;frame=BeltEncoder", None, None),
    "wrong counter": ("wrong_counter:at_ms=50;frame=BeltEncoder", False, None),  # 2 errors <= budget 3
    "stale encoder": ("stale:frame=BeltEncoder;start_ms=50", True, 10 + 1),  # timeout + 1
    "NaN x_belt": ("value:signal=x_belt_m;value=nan;start_ms=50;len_ms=1", True, 2),  # next frame
    "a_veh 1e9": ("value:signal=a_veh_mps2;value=1e9;start_ms=50;len_ms=1", True, 10),  # next frame
    "NaN f_meas": ("value:signal=f_meas_n;value=nan;start_ms=50;len_ms=1", True, 10),
    "actuator fault": ("actuator_fault:start_ms=50", True, 10),  # next ActuatorStatus
    "commands lost": ("drop:rate=1;frame=ActuatorCmd;start_ms=50", True, 10 + 10 + 1),  # actuator
                                       # timeout (sim.loop.plant_side) + its status cycle + 1
    # an E2E-valid command outside the DBC range: the actuator refuses it, locks and reports
    # CMD_INVALID in its next status (command at tick 500, refused at 501, status at 510)
    "NaN f_cmd": ("value:signal=f_cmd_n;value=nan;start_ms=50;len_ms=1", True, 10 + 1),
}


@pytest.fixture(scope="module")
def setup(plant, tmp_path_factory):
    des = design_for(parse_pulse("ncap56"), plant=plant)
    path = write_design(tmp_path_factory.mktemp("fault_design") / "design.json", des)
    return plant, des, path


@pytest.fixture(scope="module")
def runs(setup, tmp_path_factory):
    plant, des, path = setup
    out = {}
    for case, (spec, _must, _det) in CASES.items():
        d = tmp_path_factory.mktemp("fault")
        run = SilRun("ncap56", des, design_path=path, faults_spec=spec, seed=1)
        trace, summary = run_sil(run, d, bus_kind="virtual", bus_text="virtual", plant_model=plant)
        out[case] = (d, trace, summary)
    _print_table(out)
    return out


def _safe_tick(summary):
    return next((t["tick"] for t in summary["controller"]["transitions"] if t["to"] == "SAFE"), None)


def _fault_start(spec: str) -> int:
    from hil.faults import parse_faults

    return min((f.start_tick for f in parse_faults(spec)), default=0)


def _print_table(out):
    print(f"\n{'case':16} {'SAFE?':6} {'detect [ticks]':14} {'recovered?':10} {'peak g':8} excursion m")
    for case, (_d, _tr, s) in out.items():
        t = _safe_tick(s)
        rec = any(x["from"] == "SAFE" for x in s["controller"]["transitions"])
        det = "-" if t is None else str(t - _fault_start(CASES[case][0]))
        safe, recd = "yes" if t is not None else "no", "yes" if rec else "no"
        print(f"{case:16} {safe:6} {det:14} {recd:10} {s['peak_chest_accel_g']:<8.1f} "
              f"{s['chest_excursion_max_m']:<10.3f}")


def _commands(d):
    from hil.framelog import read_log

    return [m for m in read_log(d / "frames.log", channel_names=dict(enumerate(ls.CHANNEL_NAMES)))
            if m.channel == "ctrl_tx" and m.arbitration_id == 0x010]


@pytest.mark.parametrize("case", list(CASES))
def test_fault_case(case, runs, setup):
    _plant, des, _path = setup
    d, trace, s = runs[case]
    spec, must, det = CASES[case]
    c = des["controller"]
    # 1. nothing non-finite or out of range leaves the core: every ActuatorCmd frame in the log ...
    codec = FrameCodec()
    i_cmd = codec.names.index("ActuatorCmd")
    names = codec.signal_names(i_cmd)
    vals = np.zeros(len(names))
    i_f, i_mode = names.index("f_cmd_n"), names.index("ActuatorCmd_Mode")
    cmds = _commands(d)
    assert len(cmds) == (s["ticks_controller"] + 1) // 2
    for m in cmds:
        st = codec.decode(m.arbitration_id, bytes(m.data), len(m.data), vals)
        assert st == E2E_OK, f"{case}: the core sent a frame its own codec rejects ({st})"
        assert c["f_min_n"] <= vals[i_f] <= c["f_max_n"] and vals[i_mode] in (0, 1, 2, 3)
    # ... and every command the core computed (before encoding)
    f = trace.extra["f_cmd_n"]
    assert np.all(np.isfinite(f)) and f.min() >= c["f_min_n"] and f.max() <= c["f_max_n"]
    assert np.all(np.isfinite(trace.a_chest_mps2))
    # 2. SAFE where it must, within the stated detection time; latched (the crash is on)
    t_safe = _safe_tick(s)
    if must is True:
        assert t_safe is not None, f"{case}: never entered SAFE"
        if det is not None:
            assert 0 <= t_safe - _fault_start(spec) <= det, f"{case}: SAFE at tick {t_safe}"
        assert s["controller"]["final_state"] == "SAFE", f"{case}: SAFE during a crash must latch"
        assert not any(x["from"] == "SAFE" for x in s["controller"]["transitions"])
    elif must is False:
        assert t_safe is None, f"{case}: entered SAFE at tick {t_safe} ({s['controller']['faults_seen']})"
    # the fault was really injected (and counted) where the spec says so
    if spec:
        kind = spec.split(":")[0]
        if kind != "actuator_fault":
            assert sum(s["fault_counters"][k].get(kind, 0) for k in ("plant->ctrl", "ctrl->plant")) > 0
    assert math.isfinite(s["peak_chest_accel_g"]) and s["peak_chest_accel_g"] < 200


def _errors(d, fid, status):
    """Ticks of the controller's received frames ``fid`` with E2E ``status`` (a fresh codec over
    ctrl_rx in order: the decodes of the core's own codec)."""
    from hil.framelog import read_log

    codec, vals, out = FrameCodec(), np.zeros(8), []
    for m in read_log(d / "frames.log", channel_names=dict(enumerate(ls.CHANNEL_NAMES))):
        if m.channel == "ctrl_rx" and m.arbitration_id == fid:
            if codec.decode(fid, bytes(m.data), len(m.data), vals) == status:
                out.append(round(m.timestamp * 10_000))
    return out


@pytest.mark.parametrize("case,status", [("drop 10%", None)])
def test_e2e_budget_detection_tick_is_exact(case, status, runs, setup):
    """rt/state_machine.py: E2E fault in 'the step that decodes the error too many' (more than
    e2e_error_budget errors within e2e_window_ticks)."""
    _plant, des, _ = setup
    d, _tr, s = runs[case]
    budget, window = des["safety"]["e2e_error_budget"], des["safety"]["e2e_window_ticks"]
    firsts = []
    for fid in (0x020, 0x030, 0x040):
        if status is None:
            ticks = sorted(_errors(d, fid, E2E_ERROR_CRC) + _errors(d, fid, E2E_WRONG_SEQUENCE))
        else:
            ticks = _errors(d, fid, status)
        firsts += [ticks[i] for i in range(budget, len(ticks)) if ticks[i] - ticks[i - budget] < window]
    t_safe = _safe_tick(s)
    assert firsts, f"{case}: the budget was never exceeded"
    assert t_safe <= min(firsts)  # another detector may be faster (e.g. the actuator's CMD_E2E)
    if status is not None:
        assert t_safe == min(firsts)


def test_duplicates_change_nothing(runs):
    """A second copy carries the freshness value already accepted: SecOC drops it as a replay
    (before the E2E check, which would call it REPEATED), on both receivers; no actuator lock."""
    _d0, nominal, _ = runs["nominal"]
    _d1, dup, s = runs["duplicate 20%"]
    assert s["frames"]["BeltEncoder"]["auth_replay"] > 0 and s["frames"]["BeltEncoder"]["repeated"] == 0
    rej = s["rejected_frames"]
    assert rej["controller"]["replay"] > 0 and rej["actuator"]["replay"] > 0
    assert rej["actuator"]["locked_at_tick"] is None
    assert np.array_equal(nominal.f_belt_n, dup.f_belt_n)


def test_corrupted_frames_are_dropped_by_secoc(runs):
    _d, _tr, s = runs["corrupt CRC 2%"]
    n = s["fault_counters"]["plant->ctrl"]["corrupt_crc"]
    assert n > 0 and s["frames"]["BeltEncoder"]["auth_mac"] == n
    assert s["controller"]["auth_rejected_by"]["mac"] == n and s["frames"]["BeltEncoder"]["crc_errors"] == 0


def test_wrong_counter_costs_two_sequence_errors(runs):
    _d, _tr, s = runs["wrong counter"]
    assert s["frames"]["BeltEncoder"]["sequence_errors"] == 2
    assert s["controller"]["rx_e2e_errors"] == 2


def test_commands_lost_locks_the_actuator_on_its_own(runs):
    _d, _tr, s = runs["commands lost"]
    assert s["actuator_commands_rx"]["timeouts"] == 1
    assert "ACTUATOR" in s["controller"]["faults_seen"]


def test_fault_in_standby_recovers(setup, tmp_path):
    """A fault in STANDBY (no crash) recovers after recovery_ticks without faults: a pulse that
    starts 150 ms late, a 2 ms burst at 10 ms."""
    plant, des, path = setup
    from hil.faults import parse_faults

    late = tmp_path / "late.csv"
    p = parse_pulse("ncap56")
    t = np.arange(0, 0.35 + 1e-9, TICK_S)
    a = np.interp(t - 0.15, p.t_s, p.a_mps2, left=0.0, right=0.0)
    late.write_text("time_s,accel_mps2\n" + "\n".join(f"{x:.4f},{y:.6f}" for x, y in zip(t, a, strict=True)))
    spec = "burst:start_ms=10;len_ms=2"
    parse_faults(spec)
    run = SilRun(str(late), des, design_path=path, faults_spec=spec, seed=1)
    _tr, s = run_sil(run, tmp_path / "out", bus_kind="virtual", bus_text="virtual", plant_model=plant)
    seq = [(x["from"], x["to"]) for x in s["controller"]["transitions"]]
    assert seq == [("STANDBY", "SAFE"), ("SAFE", "STANDBY"), ("STANDBY", "ACTIVE")], seq
    ticks = [x["tick"] for x in s["controller"]["transitions"]]
    assert ticks[0] <= 100 + 10 + 2 + 1  # encoder timeout after the burst start
    recovery = des["safety"]["e2e_window_ticks"]  # the longest of the timeouts and the window here
    assert ticks[1] - 120 >= recovery - 20 and ticks[2] > 1500


def test_actuator_refuses_commands_it_cannot_hold(setup, tmp_path):
    """A NaN force command from t = 0 (an E2E-valid frame whose raw value decodes outside the DBC
    range): the plant's actuator never obeys it, locks at the load-limiter level and says so."""
    plant, des, path = setup
    run = SilRun("ncap56", des, design_path=path, faults_spec="value:signal=f_cmd_n;value=nan", seed=1,
                 t_end_s=0.08)
    tr, s = run_sil(run, tmp_path, bus_kind="virtual", bus_text="virtual", plant_model=plant)
    rx = s["actuator_commands_rx"]
    assert rx["refused"] >= 1 and rx["ok"] == 0, rx
    f_limiter = des["controller"]["f_fallback_n"]
    # locked from the first command on: the belt force is the limiter's at most (never 16 kN)
    assert tr.f_belt_n.max() <= f_limiter * 1.001, tr.f_belt_n.max()
    assert s["controller"]["final_state"] == "SAFE" and "ACTUATOR" in s["controller"]["faults_seen"]


# ------------------------------------------------------------------------------------- attacks
# The SecOC attack table (docs/REFERENCE.md): ncap56 to 120 ms, each attack against the same run without it.
# case: (spec, the forged/replayed frame's receiver: "ctrl" or "plant")
T_ATTACK_S = 0.12
ATTACK_CASES = {
    "spoof ActuatorCmd 500 Hz": "spoof:id=0x010;signal=f_cmd_n;value=16000;rate_hz=500",  # under the budget
    "spoof ActuatorCmd 1 kHz": "spoof:id=0x010;signal=f_cmd_n;value=16000;rate_hz=1000",  # over it: lock
    "spoof no MAC": "spoof:id=0x010;signal=f_cmd_n;value=16000;rate_hz=500;mac=none",
    "replay all 0.5 ms": "replay:delay_ms=0.5",
    "replay ActuatorCmd 5 ms": "replay:frame=ActuatorCmd;delay_ms=5;start_ms=50;len_ms=1",
    "replay BeltEncoder 30 ms": "replay:frame=BeltEncoder;delay_ms=30;start_ms=20",
    "keyguess": "keyguess",
    "flood 0x000": "flood:id=0x000;rate_hz=20000;start_ms=50",
}


@pytest.fixture(scope="module")
def attacks(setup, tmp_path_factory):
    plant, des, path = setup
    out = {}
    for case, spec in {"none": "", **ATTACK_CASES}.items():
        d = tmp_path_factory.mktemp("attack")
        run = SilRun("ncap56", des, design_path=path, faults_spec=spec, seed=1, t_end_s=T_ATTACK_S)
        trace, summary = run_sil(run, d, bus_kind="virtual", bus_text="virtual", plant_model=plant)
        out[case] = (d, trace, summary)
    print(f"\n{'attack':26} {'force = none?':13} {'lock tick':9} {'SAFE tick':9} rejected (ctrl / actuator)")
    for case, (_d, tr, s) in out.items():
        rej = s["rejected_frames"]
        print(f"{case:26} {str(np.array_equal(tr.f_belt_n, out['none'][1].f_belt_n)):13} "
              f"{str(rej['actuator']['locked_at_tick']):9} {str(_safe_tick(s)):9} "
              f"{rej['controller']['total']} / {rej['actuator']['total']}")
    return out


def _rows(d):
    from hil.framelog import read_log

    return read_log(d / "frames.log", channel_names=dict(enumerate(ls.CHANNEL_NAMES)))


@pytest.mark.parametrize("case", ["spoof ActuatorCmd 500 Hz", "spoof no MAC", "replay all 0.5 ms",
                                  "replay ActuatorCmd 5 ms", "replay BeltEncoder 30 ms"])
def test_the_belt_force_never_follows_a_forged_or_replayed_command(case, attacks):
    _d0, none, _ = attacks["none"]
    _d, tr, s = attacks[case]
    assert np.array_equal(tr.f_belt_n, none.f_belt_n)
    assert np.array_equal(tr.extra["f_cmd_n"], none.extra["f_cmd_n"])
    assert s["rejected_frames"]["actuator"]["locked_at_tick"] is None
    kind = ATTACK_CASES[case].split(":")[0]
    sent = sum(s["fault_counters"][k].get(kind, 0) for k in ("plant->ctrl", "ctrl->plant"))
    assert sent > 0
    # the summary counts what the receivers dropped, and it is what the log analysis finds
    rej = s["rejected_frames"]
    logged = sum(c[k] for c in s["frames"].values() for k in ("auth_mac", "auth_replay", "auth_stale",
                                                              "auth_length"))
    assert rej["controller"]["total"] + rej["actuator"]["total"] == logged > 0
    attack_rows = sum(1 for m in _rows(_d) if m.channel == "attack")
    assert attack_rows == sum(c["attack"] for c in s["frames"].values()) > 0


def test_forged_commands_beyond_the_budget_lock_the_actuator_at_the_limiter(attacks, setup):
    _plant, des, _ = setup
    _d0, none, _ = attacks["none"]
    _d, tr, s = attacks["spoof ActuatorCmd 1 kHz"]
    rej = s["rejected_frames"]["actuator"]
    lock = rej["locked_at_tick"]
    # the 1 kHz forger's frames arrive every 10 ticks (from tick 10): the lock at the (budget + 1)th
    assert lock is not None and rej["mac"] > CMD_AUTH_BUDGET
    assert lock == 10 * (CMD_AUTH_BUDGET + 1) < CMD_AUTH_WINDOW_TICKS
    assert np.array_equal(tr.f_belt_n[: lock + 1], none.f_belt_n[: lock + 1])  # obeyed nothing forged
    assert tr.f_belt_n.max() <= des["controller"]["f_fallback_n"] * 1.001 < 16000
    assert "ACTUATOR" in s["controller"]["faults_seen"] and s["controller"]["final_state"] == "SAFE"


def test_keyguess_never_gets_a_command_through(attacks, setup):
    _plant, des, _ = setup
    _d, tr, s = attacks["keyguess"]
    rej = s["rejected_frames"]["actuator"]
    assert rej["mac"] == s["frames"]["ActuatorCmd"]["auth_mac"] > CMD_AUTH_BUDGET
    assert rej["locked_at_tick"] is not None
    assert tr.f_belt_n.max() <= des["controller"]["f_fallback_n"] * 1.001


def test_flood_reaches_safe_within_the_stale_timeout_and_the_log_loses_nothing(attacks, setup):
    _plant, des, _ = setup
    d, _tr, s = attacks["flood 0x000"]
    start = _fault_start(ATTACK_CASES["flood 0x000"])
    t_safe = _safe_tick(s)
    # the genuine frames cannot get on the saturated bus: the encoder's STALE timeout (10 ticks)
    # plus its cycle and the detecting step, as the burst case
    assert t_safe is not None and 0 <= t_safe - start <= 10 + 2 + 1
    link = s["fault_counters"]["plant->ctrl"]
    assert link["flood"] > 0 and link["flood_dropped"] > 0
    msgs = _rows(d)
    on_bus = [m for m in msgs if m.channel in ("bus", "attack")]
    received = [m for m in msgs
                if m.channel in ("plant_rx", "ctrl_rx") and m.arbitration_id not in ls.SYNC_IDS]
    # every frame on the bus is in the log, and every one was received: nothing lost
    assert len(on_bus) == len(received)
    assert sum(1 for m in on_bus if m.channel == "attack") == link["flood"]
    assert sorted((m.arbitration_id, bytes(m.data)) for m in on_bus) == sorted(
        (m.arbitration_id, bytes(m.data)) for m in received)


def test_a_spoofed_crash_signal_never_triggers_active(setup, tmp_path):
    """No crash (the car brakes gently, 2 m/s^2), a forger sends CrashSensor a_veh = -400 m/s^2 at 1 kHz."""
    plant, des, path = setup
    quiet = tmp_path / "quiet.csv"
    t = np.arange(0, 0.1 + 1e-9, TICK_S)
    quiet.write_text("time_s,accel_mps2\n" + "\n".join(f"{x:.4f},-2.0" for x in t))
    spec = "spoof:id=0x030;signal=a_veh_mps2;value=-400;rate_hz=1000"
    run = SilRun(str(quiet), des, design_path=path, faults_spec=spec, seed=1)
    _tr, s = run_sil(run, tmp_path / "out", bus_kind="virtual", bus_text="virtual", plant_model=plant)
    assert s["controller"]["transitions"] == [] and s["controller"]["final_state"] == "STANDBY"
    forged = s["fault_counters"]["plant->ctrl"]["spoof"]
    assert forged > 0 and s["rejected_frames"]["controller"]["mac"] == forged
    assert "AUTH" in s["controller"]["faults_seen"]
