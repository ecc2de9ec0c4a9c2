"""The occupant as the firmware sees it (issue 23, item 2): the OccupantClass frame, design sets, the
core's selection by class and its fallback, the generated C core's agreement, the plant that sends
the frame and the faults that break it.

The set of the synthetic design (tests/rt_rig.py) differs per class in the reference's space
``s_plan_m`` and the controller's force cap ``f_max_n``, so which member runs is observable; its
members share the equilibrium, so a member switched to at the first step is that member's own
single-design run, bit for bit (``Observer.restart`` keeps the input's deviation exactly when the
equilibria agree).
"""

from __future__ import annotations

import copy
import json
import math
import tracemalloc
from fractions import Fraction as F
from pathlib import Path

import cantools
import numpy as np
import pytest
from rt_rig import least_step_peak, make_design, rehash

from hil.faults import frame_crc, parse_faults, value_override
from hil.lockstep import make_link
from rt._generated.frames import FRAMES
from rt.codec import E2E_OK, FrameCodec
from rt.config import (
    DesignError,
    DesignSet,
    base_design,
    design_hash,
    load_design,
    load_design_or_set,
    load_design_set,
    make_design_set,
)
from rt.core import (
    OCC_ABSENT,
    OCC_FRAME,
    OCCUPANT_SOURCE_NAMES,
    OCCUPANT_STALE_CYCLES,
    ST_OVERRUN,
    Core,
    RxBatch,
    TxBatch,
)
from rt.e2e import crc8_sae_j1850
from rt.enums import (
    ACTIVE,
    MODE_STANDBY,
    OCCUPANT_EMPTY_OR_UNKNOWN,
    OCCUPANT_INVALID,
    OCCUPANT_LARGE,
    OCCUPANT_MID,
    OCCUPANT_SMALL,
    OCCUPANT_VALID,
    STANDBY,
)
from rt.secoc import TEST_KEY, Authenticator, secured_data_ids
from sim.common import cbuild
from sim.loop.firmware_side import FirmwareSide, occupant_counters
from sim.loop.plant_side import OCCUPANT_CYCLE_TICKS, PlantFrames

ROOT = Path(__file__).resolve().parents[1]
DB = cantools.database.load_file(str(ROOT / "can_dbc" / "activebelt.dbc"), strict=True, sort_signals=None)
BY_NAME = {f["name"]: f for f in FRAMES}
STALE = OCCUPANT_STALE_CYCLES * OCCUPANT_CYCLE_TICKS  # 3000 ticks = 300 ms
NO_BUDGET = 1 << 62  # functional tests: no overrun on a loaded machine
needs_cc = pytest.mark.skipif(not cbuild.have_compiler(), reason="needs a C compiler")


# ------------------------------------------------------------------------------ the frame
def test_the_frame_as_the_dbc_defines_it():
    m = DB.get_message_by_name("OccupantClass")
    attrs = {k: a.value for k, a in m.dbc.attributes.items()}
    assert (m.frame_id, m.length, m.is_fd, m.senders) == (0x070, 12, True, ["PLANT"])
    assert (attrs["GenMsgCycleTimeUs"], attrs["GenMsgCycleTime"], attrs["E2EDataId"], attrs["SecOC"]) == (
        100_000, 100, 4359, 1)
    layout = {s.name: (s.start, s.length, s.is_signed, s.scale, s.offset, s.minimum, s.maximum, s.unit)
              for s in m.signals}
    assert layout == {
        "OccupantClass_CRC": (0, 8, False, 1, 0, 0, 255, "-"),
        "OccupantClass_Counter": (8, 4, False, 1, 0, 0, 14, "count"),
        "OccupantClass_Status": (12, 4, False, 1, 0, 0, 1, "-"),
        "OccupantClass_Class": (16, 4, False, 1, 0, 0, 3, "-"),
        "OccupantClass_MassEst": (24, 12, False, 0.1, 0, 0, 250, "kg"),
        "OccupantClass_Freshness": (64, 8, False, 1, 0, 0, 255, "-"),
        "OccupantClass_MAC": (72, 24, False, 1, 0, 0, 16777215, "-"),
    }
    sig = {s.name: s for s in m.signals}
    assert {k: str(v) for k, v in sig["OccupantClass_Class"].choices.items()} == {
        0: "EMPTY_OR_UNKNOWN", 1: "SMALL", 2: "MID", 3: "LARGE"}
    assert {k: str(v) for k, v in sig["OccupantClass_Status"].choices.items()} == {0: "INVALID", 1: "VALID"}
    assert all(s.receivers == ["CTRL"] for s in m.signals)
    assert "fallback" in m.comment and all(s.comment for s in m.signals)
    # the lowest priority: the longest period (deadline-monotonic)
    assert m.frame_id == max(x.frame_id for x in DB.messages if not BY_NAME[x.name]["sil_only"])
    f = BY_NAME["OccupantClass"]
    assert (f["secured"], f["e2e_length"], f["cycle_ticks"]) == (True, 8, 1000)


@pytest.mark.parametrize("status,cls,mass", [(OCCUPANT_VALID, OCCUPANT_MID, 78.2),
                                             (OCCUPANT_VALID, OCCUPANT_SMALL, 49.0),
                                             (OCCUPANT_INVALID, OCCUPANT_EMPTY_OR_UNKNOWN, 0.0),
                                             (OCCUPANT_VALID, OCCUPANT_LARGE, 250.0)])
def test_the_plants_frame_decodes_in_cantools_and_the_codec(status, cls, mass):
    pf = PlantFrames()
    fid, data = pf.occupant(status, cls, mass)
    assert fid == 0x070 and len(data) == 12
    ref = DB.get_message_by_name("OccupantClass").decode(data, decode_choices=False)
    assert (ref["OccupantClass_Status"], ref["OccupantClass_Class"]) == (status, cls)
    assert ref["OccupantClass_MassEst"] == pytest.approx(mass, abs=0.05)  # half an LSB
    codec = FrameCodec()
    v = np.zeros(codec.n_signals(codec.index_of(fid)))
    assert codec.decode(fid, data, len(data), v) == E2E_OK
    names = codec.signal_names(codec.index_of(fid))
    assert v[names.index("OccupantClass_MassEst")] == pytest.approx(ref["OccupantClass_MassEst"], abs=1e-12)
    assert Authenticator(TEST_KEY, secured_data_ids(FRAMES)).verify(fid, data, len(data), 0) == 0


def test_load_and_response_times_re_derived():
    """A 12-byte frame (A = 53.125 us) every 100 ms adds A / 100 ms to the load; it blocks PreCrash
    (7 A + S = 420 us queued > 400 us: a third 200 us instance each, R = 10 A + S); as the lowest it
    waits for the same busy window. The design's delays come from frames it does not touch."""
    from sim.design.can_timing import analyse_dbc
    from sim.design.schedule import schedule_delays

    a, s = F(53125, 10**9), F(48125, 10**9)
    res = analyse_dbc()
    wcrt = {f["name"]: F(round(f["wcrt_s"] * 1e9), 10**9) for f in res["frames"]}
    assert wcrt == {"ActuatorCmd": 2 * a, "BeltEncoder": 3 * a, "CrashSensor": 4 * a, "ActuatorStatus": 7 * a,
                    "CtrlStatus": 7 * a + s, "PreCrash": 10 * a + s, "OccupantClass": 10 * a + s}
    before = a * (F(2, 200) + F(2, 1000) + F(1, 10000)) / F(1, 10**6) + s * F(1, 10000) / F(1, 10**6)
    assert res["bus_load_worst_case"] == float(before + a / F(100000, 10**6)) == 0.64815625 <= 0.70
    assert res["schedulable"] and all(f["ok"] for f in res["frames"])
    d = schedule_delays()
    assert (d.encoder_wcrt_us, d.accel_wcrt_us, d.command_wcrt_us) == (159.375, 212.5, 106.25)
    assert (d.encoder_age_ticks, d.accel_age_ticks, d.command_delay_ticks) == (2, 3, 2)


# ------------------------------------------------------------------------------ design sets
def member(**over) -> dict:
    return make_design(3, **over)


MEMBERS = {OCCUPANT_SMALL: {"reference__s_plan_m": 0.10, "controller__f_max_n": 9000.0},
           OCCUPANT_MID: {},
           OCCUPANT_LARGE: {"reference__s_plan_m": 0.20}}


def the_set(classes=(1, 2, 3), fallback=OCCUPANT_MID) -> dict:
    return make_design_set({c: member(**MEMBERS[c]) for c in classes}, fallback, generator="tests",
                           meta={"what": "the synthetic chain per class"})


def test_a_set_loads_and_names_its_members():
    ds = load_design_set(the_set())
    assert isinstance(ds, DesignSet) and ds.classes == (1, 2, 3) and ds.fallback_class == OCCUPANT_MID
    assert [d.reference.s_plan_m for d in ds.designs] == [0.10, 0.15, 0.20]
    assert ds.design(OCCUPANT_SMALL).controller.f_max_n == 9000.0 and ds.fallback is ds.designs[1]
    assert ds.hash == design_hash(the_set()) and base_design(the_set()).hash == ds.fallback.hash
    assert isinstance(load_design_or_set(member()), type(ds.fallback))
    # two classes with the same design share one member: nothing to switch between them
    same = make_design_set({1: member(), 2: member(), 3: member(reference__s_plan_m=0.2)}, 1, generator="t")
    designs, of = load_design_set(same).members()
    assert len(designs) == 2 and of == {1: 0, 2: 0, 3: 1}
    with pytest.raises(KeyError):
        ds.design(OCCUPANT_EMPTY_OR_UNKNOWN)


def _bad(change):
    s = the_set()
    change(s)
    s["hash"] = design_hash(s)
    return s


def _member_change(cls, section, key, value):
    def change(s):
        m = s["classes"][str(cls)]
        m[section][key] = value
        rehash(m)
    return change


@pytest.mark.parametrize("change,match", [
    (_member_change(1, "safety", "accel_timeout_ticks", 51), "class 1: its safety differs"),
    (_member_change(3, "sensors", "accel_noise_mps2", 2.0), "class 3: its sensors differs"),
    (_member_change(1, "actuator", "bandwidth_hz", 90.0), "class 1: its actuator differs"),
    (_member_change(3, "schedule", "exec_budget_us", 40.0), "class 3: its schedule differs"),
    (_member_change(1, "reference", "replan_ticks", 20), "reference.replan_ticks differs"),
    (_member_change(3, "controller", "k_n_per_mps", -1.0), "class 3: design.controller.k_n_per_mps"),
    (lambda s: s["classes"].update({"0": s["classes"]["1"]}), "classes has key '0'"),
    (lambda s: s["classes"].update({"4": s["classes"]["1"]}), "classes has key '4'"),
    (lambda s: s.update(fallback_class=0), "fallback_class = 0 is not one of its classes"),
    (lambda s: s.update(fallback_class="2"), "fallback_class = '2'"),
    (lambda s: s.update(classes={}), "at least one class"),
    (lambda s: s.update(extra=1), "unknown key 'extra'"),
    (lambda s: s.update(version=2), "version 2 is not supported"),
    (lambda s: s["classes"].update({"1": rehash(make_design(3, kind="table"))}), "not a per-pulse table"),
])
def test_a_set_whose_members_disagree_is_refused_in_one_line(change, match):
    with pytest.raises(DesignError, match=match) as e:
        load_design_set(_bad(change))
    assert "\n" not in str(e.value)


def test_a_set_with_a_wrong_hash_or_format_is_refused():
    s = the_set()
    s["classes"]["1"]["reference"]["s_plan_m"] = 0.11  # member hash and set hash both stale now
    with pytest.raises(DesignError, match="design set hash mismatch"):
        load_design_set(s)
    with pytest.raises(DesignError, match="not an activebelt design set"):
        load_design_set(member())


# ------------------------------------------------------------------------------ a frame feed
class Feed:
    """The sensor frames of tick k on the DBC schedule, signed as the plant signs them, and an
    OccupantClass frame every cycle as ``occ(k)`` says: None (none), or (status, class, mass, how);
    ``how``: "ok", "crc" (byte 0 flipped and signed again: a sender whose PDU is corrupt, the E2E
    check's case; flipped on the link, SecOC refuses it first), "mac" (the MAC flipped: no key),
    "raw" (the class and mass put in raw, outside the DBC range if asked, CRC and MAC made as the
    sender would)."""

    def __init__(self, occ, a_veh=lambda k: 0.0, cycle=OCCUPANT_CYCLE_TICKS):
        self.pf, self.occ, self.a_veh, self.cycle = PlantFrames(), occ, a_veh, cycle
        self.auth = Authenticator(TEST_KEY, secured_data_ids(FRAMES))

    def frames(self, k: int):
        pf = self.pf
        pf.tick = k
        out = []
        if k % 2 == 0:
            out.append(pf.encoder(1e-4 * math.sin(0.003 * k)))
        if k % 10 == 0:
            out.append(pf.accel(self.a_veh(k)))
        if k % 10 == 5:
            out.append(pf.status(200.0, MODE_STANDBY, 0))
        o = self.occ(k) if k % self.cycle == 0 else None
        if o is not None:
            status, cls, mass, how = o
            fid, data = pf.occupant(status, min(cls, 3), min(mass, 250.0))
            data = bytearray(data)
            if how == "raw":
                pdu = value_override("OccupantClass", "OccupantClass_Class", cls, bytes(data[:8]))
                pdu = value_override("OccupantClass", "OccupantClass_MassEst", mass, pdu)
                data[:8] = pdu
                data[0] = frame_crc(crc8_sae_j1850, BY_NAME["OccupantClass"]["e2e_data_id"], bytes(data[:8]))
                self.auth.sign(fid, data, k)
            elif how == "crc":
                data[0] ^= 0x5A
                self.auth.sign(fid, data, k)
            elif how == "mac":
                data[9] ^= 0x5A
            out.append((fid, bytes(data)))
        return out


def run(core, feed, ticks: int, link=None):
    """Per tick: (status bits without OVERRUN, state, f_cmd_n, a_chest_est, class, source, member's
    s_plan_m, the tx frames, the observer's state)."""
    rx, tx = RxBatch(16), TxBatch(8)
    rows = []
    for k in range(ticks):
        frames = feed.frames(k)
        if link is not None:
            frames = link.apply(k, frames)
        for fid, data in frames:
            rx.push(fid, data, len(data))
        st = core.step(k, rx, tx) & ~ST_OVERRUN
        rows.append((st, core.state, core.f_cmd_n, core.a_chest_est_mps2, core.occupant_class,
                     core.occupant_source, core.design_used.reference.s_plan_m,
                     tuple(tx.frame(i) for i in range(tx.count)), tuple(core.x_hat)))
    return rows


def make_core(design, kind="python"):
    if kind == "c":
        from sim.codegen.c_firmware import CCore

        core = CCore(budget_ns=NO_BUDGET)
    else:
        core = Core(budget_ns=NO_BUDGET)
    core.configure(design)
    core.activate(0)
    return core


def valid(cls, mass=60.0):
    return (OCCUPANT_VALID, cls, mass, "ok")


def crash_from(k0, a=-300.0):
    return lambda k: a if k >= k0 else 0.0


# ------------------------------------------------------------------------------ selection
def test_a_set_runs_the_class_of_a_valid_frame_from_the_first_step():
    core = make_core(the_set())
    assert (core.occupant_class, core.occupant_source) == (OCCUPANT_MID, OCC_ABSENT)
    rows = run(core, Feed(lambda k: valid(OCCUPANT_LARGE, 101.0)), 2500)
    assert {r[4:7] for r in rows} == {(OCCUPANT_LARGE, OCC_FRAME, 0.20)}
    assert core.occupant_switches == 1 and core.occupant_frames == 3 and core.occupant_mass_kg == 101.0
    assert core.design_used is core.design_set.design(OCCUPANT_LARGE)


def test_it_switches_in_standby_and_latches_at_detection():
    occ = {0: valid(OCCUPANT_LARGE), 1000: valid(OCCUPANT_LARGE), 2000: valid(OCCUPANT_SMALL),
           3000: valid(OCCUPANT_SMALL), 4000: valid(OCCUPANT_LARGE), 5000: valid(OCCUPANT_LARGE)}
    core = make_core(the_set())
    rows = run(core, Feed(occ.get, a_veh=crash_from(3500)), 6000)
    assert rows[1999][6] == 0.20 and rows[2000][6] == 0.10  # switched in the step of the frame
    k_active = next(k for k, r in enumerate(rows) if r[1] == ACTIVE)
    assert 3500 < k_active < 3700 and all(r[1] == STANDBY for r in rows[:k_active])
    # detected with the SMALL class: a LARGE frame during the crash changes nothing
    assert {r[4:7] for r in rows[k_active:]} == {(OCCUPANT_SMALL, OCC_FRAME, 0.10)}
    assert core.state == ACTIVE and core.occupant_switches == 2  # MID -> LARGE -> SMALL, then latched
    assert max(r[2] for r in rows) <= 9000.0  # the SMALL member's force cap held


def _single_class_run(cls, ticks=4000):
    return run(make_core(member(**MEMBERS[cls])), Feed(lambda k: valid(cls), a_veh=crash_from(2500)), ticks)


def test_a_switch_at_the_first_step_is_that_members_own_run_bit_for_bit():
    """The members share the equilibrium and the pretension: the switch at tick 0, before the first
    estimate, leaves the core exactly as activate() with that member would (the observer's input
    kept exactly, controller and reference reset): the whole crash is the single design's."""
    rows = run(make_core(the_set()), Feed(lambda k: valid(OCCUPANT_SMALL), a_veh=crash_from(2500)), 4000)
    single = _single_class_run(OCCUPANT_SMALL)
    assert [r[:4] + r[7:] for r in rows] == [r[:4] + r[7:] for r in single]
    assert any(r[1] == ACTIVE for r in rows)


def _mass(cls, mass, how="raw"):
    return lambda k: (OCCUPANT_VALID, cls, mass, how)


#: (what the frames do, the set's classes, expected source, expected at which tick)
FALLBACKS = {
    "absent": (lambda k: None, (1, 2, 3), "absent"),
    "mac": (lambda k: (OCCUPANT_VALID, OCCUPANT_LARGE, 90.0, "mac"), (1, 2, 3), "invalid"),
    "crc": (lambda k: (OCCUPANT_VALID, OCCUPANT_LARGE, 90.0, "crc"), (1, 2, 3), "invalid"),
    "status INVALID": (lambda k: (OCCUPANT_INVALID, OCCUPANT_LARGE, 90.0, "ok"), (1, 2, 3), "invalid"),
    "mass above 250 kg": (_mass(OCCUPANT_LARGE, 300.0), (1, 2, 3), "invalid"),
    "EMPTY_OR_UNKNOWN": (lambda k: valid(OCCUPANT_EMPTY_OR_UNKNOWN), (1, 2, 3), "unknown_class"),
    "class 7": (_mass(7, 80.0), (1, 2, 3), "unknown_class"),
    "class not in the set": (lambda k: valid(OCCUPANT_SMALL), (2, 3), "unknown_class"),
}


@pytest.mark.parametrize("case", FALLBACKS)
def test_without_a_valid_frame_it_runs_the_fallback_and_says_why(case):
    occ, classes, why = FALLBACKS[case]
    core = make_core(the_set(classes))
    rows = run(core, Feed(occ), 2500)
    assert {(r[4], OCCUPANT_SOURCE_NAMES[r[5]], r[6]) for r in rows[1:]} == {(OCCUPANT_MID, why, 0.15)}
    assert core.occupant_switches == 0 and core.state == STANDBY and core.faults_active == 0
    if case == "mac":
        assert core.auth_rejected == 3  # dropped before the E2E check, as every secured frame
    if case in ("crc", "status INVALID", "mass above 250 kg"):
        assert core.occupant_rejected == 3


def test_a_valid_frame_holds_three_cycles_then_goes_stale():
    core = make_core(the_set())
    rows = run(core, Feed({0: valid(OCCUPANT_LARGE)}.get), STALE + 200)
    assert rows[STALE][4:7] == (OCCUPANT_LARGE, OCC_FRAME, 0.20)
    assert (rows[STALE + 1][4], OCCUPANT_SOURCE_NAMES[rows[STALE + 1][5]], rows[STALE + 1][6]) == (
        OCCUPANT_MID, "stale", 0.15)


def test_forged_frames_cannot_switch_but_name_the_fallback_once_the_valid_one_is_stale():
    occ = {0: valid(OCCUPANT_LARGE)} | {k: (OCCUPANT_VALID, OCCUPANT_SMALL, 50.0, "mac")
                                         for k in range(1000, 10_000, 1000)}
    rows = run(make_core(the_set()), Feed(occ.get), STALE + 200)
    assert {r[4:7] for r in rows[: STALE + 1]} == {(OCCUPANT_LARGE, OCC_FRAME, 0.20)}
    assert OCCUPANT_SOURCE_NAMES[rows[STALE + 1][5]] == "invalid" and rows[STALE + 1][6] == 0.15


def test_a_corrupted_frame_distrusts_the_last_class_at_once_and_the_next_valid_one_restores_it():
    occ = {0: valid(OCCUPANT_LARGE), 1000: (OCCUPANT_VALID, OCCUPANT_LARGE, 90.0, "crc"),
           2000: valid(OCCUPANT_LARGE)}
    core = make_core(the_set())
    rows = run(core, Feed(occ.get), 2100)
    assert rows[999][4:7] == (OCCUPANT_LARGE, OCC_FRAME, 0.20)
    got = (rows[1000][4], OCCUPANT_SOURCE_NAMES[rows[1000][5]], rows[1000][6])
    assert got == (OCCUPANT_MID, "invalid", 0.15)
    assert rows[2000][4:7] == (OCCUPANT_LARGE, OCC_FRAME, 0.20) and core.occupant_switches == 3


def test_a_single_design_reads_the_frame_and_changes_nothing():
    """One design for every class: the runs with the frame (valid, then forged, corrupted, empty)
    and without any OccupantClass frame are the same bit for bit but for what is reported."""
    occ = {0: valid(OCCUPANT_LARGE), 1000: (OCCUPANT_INVALID, OCCUPANT_SMALL, 50.0, "ok"),
           2000: (OCCUPANT_VALID, OCCUPANT_SMALL, 50.0, "crc"), 3000: valid(OCCUPANT_EMPTY_OR_UNKNOWN)}
    with_frame = make_core(member())
    rows = run(with_frame, Feed(occ.get, a_veh=crash_from(3500)), 5000)
    rows_without = run(make_core(member()), Feed(lambda k: None, a_veh=crash_from(3500)), 5000)
    strip = [(r[0] & ~(1 << 5),) + r[1:4] + r[7:] for r in rows]  # ST_RX_ERROR of the corrupted frame
    assert strip == [(r[0],) + r[1:4] + r[7:] for r in rows_without]
    assert rows[500][4:6] == (OCCUPANT_LARGE, OCC_FRAME)
    assert OCCUPANT_SOURCE_NAMES[rows[2000][5]] == "invalid" and rows[2000][4] == OCCUPANT_EMPTY_OR_UNKNOWN
    assert OCCUPANT_SOURCE_NAMES[rows[3000][5]] == "unknown_class"
    assert with_frame.design_set is None and with_frame.occupant_switches == 0
    # a forged frame raises the AUTH bit for its step, as every secured frame does (reported only)
    forged = make_core(member())
    run(forged, Feed({0: (OCCUPANT_VALID, OCCUPANT_SMALL, 50.0, "mac")}.get), 10)
    assert forged.auth_rejected == 1 and forged.state == STANDBY


def test_switching_in_standby_allocates_nothing():
    occ = {k: valid(OCCUPANT_SMALL if (k // 100) % 2 else OCCUPANT_LARGE) for k in range(0, 2000, 100)}

    def measure():
        core = make_core(the_set())
        feed = Feed(occ.get, cycle=100)  # a frame every 100 ticks: a switch every 100 ticks
        frames = [feed.frames(k) for k in range(1200)]
        rx, tx = RxBatch(16), TxBatch(8)
        for k in range(400):  # warm up
            for fid, data in frames[k]:
                rx.push(fid, data, len(data))
            core.step(k, rx, tx)
        worst = 0
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        for k in range(400, 1200):
            for fid, data in frames[k]:
                rx.push(fid, data, len(data))
            cur = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            core.step(k, rx, tx)
            worst = max(worst, tracemalloc.get_traced_memory()[1] - cur)
        after = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        return worst, (after - before, core)

    bound, worst, (growth, core) = least_step_peak(measure)
    assert core.occupant_switches >= 12 and core.state == STANDBY
    assert growth < 1024, growth
    assert worst < bound, worst


# ------------------------------------------------------------------------------ the C core
SCENARIOS = {
    "switch in standby, latch at detection": (
        {0: valid(3), 1000: valid(3), 2000: valid(1), 3000: valid(1), 4000: valid(3)}.get, crash_from(3500)),
    "absent": (lambda k: None, crash_from(2500)),
    "stale, then a crash on the fallback": ({0: valid(3)}.get, crash_from(3200)),
    "forged, then corrupted, then invalid": (
        {0: valid(1), 1000: (OCCUPANT_VALID, 3, 90.0, "mac"), 2000: (OCCUPANT_VALID, 3, 90.0, "crc"),
         3000: (OCCUPANT_INVALID, 1, 50.0, "ok")}.get, crash_from(3500)),
    "empty, then class 7, then valid": (
        {0: valid(0), 1000: (OCCUPANT_VALID, 7, 80.0, "raw"), 2000: valid(1)}.get, crash_from(2500)),
}


def sizes_set() -> dict:
    """A set whose members differ in their number of states: SMALL a chain of 4 masses, MID (the
    fallback) of 3, LARGE of 2, as a member with a pay-out bias state has one more than without."""
    return make_design_set({OCCUPANT_SMALL: make_design(4, **MEMBERS[OCCUPANT_SMALL]), OCCUPANT_MID: member(),
                            OCCUPANT_LARGE: make_design(2, **MEMBERS[OCCUPANT_LARGE])}, OCCUPANT_MID,
                           generator="tests")


def test_members_may_differ_in_their_number_of_states():
    ds = load_design_set(sizes_set())
    assert [d.nx for d in ds.designs] == [8, 6, 4]
    rows = run(make_core(sizes_set()), Feed(SCENARIOS["switch in standby, latch at detection"][0]), 2500)
    assert {len(r[-1]) for r in rows} == {4, 8}  # the running member's own state (LARGE, then SMALL)


@needs_cc
@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("sizes", ["shared", "per member"])
def test_the_c_core_selects_as_the_python_core_bit_for_bit(scenario, sizes):
    occ, a_veh = SCENARIOS[scenario]
    s = the_set() if sizes == "shared" else sizes_set()
    rows = {kind: run(make_core(s, kind), Feed(occ, a_veh), 4500) for kind in ("python", "c")}
    assert rows["c"] == rows["python"]
    assert any(r[1] == ACTIVE for r in rows["python"])


@needs_cc
def test_the_c_core_of_a_single_design_reports_as_the_python_core():
    occ = {0: valid(3), 1000: (OCCUPANT_VALID, 1, 50.0, "mac"), 2000: valid(0)}.get
    py, c = (make_core(member(), kind) for kind in ("python", "c"))
    assert run(c, Feed(occ, crash_from(2500)), 3000) == run(py, Feed(occ, crash_from(2500)), 3000)
    assert occupant_counters(c) == occupant_counters(py)
    assert c.design_used.hash == py.design_used.hash and c.design_set is None


# ------------------------------------------------------------------------------ faults and reports
@pytest.mark.parametrize("spec,cls,why", [
    ("occupant:mode=absent", OCCUPANT_MID, "absent"),
    ("occupant:mode=invalid", OCCUPANT_MID, "invalid"),
    ("occupant:mode=crc", OCCUPANT_MID, "invalid"),
    ("occupant:mode=mac", OCCUPANT_MID, "invalid"),
    ("occupant:class=0", OCCUPANT_MID, "unknown_class"),
    ("occupant:class=1", OCCUPANT_SMALL, "frame"),  # a wrong class: the sender says SMALL
    ("occupant:mode=stale", OCCUPANT_MID, "stale"),  # frozen from the first frame: REPEATED after
])
def test_the_occupant_faults_give_the_firmware_what_they_say(spec, cls, why):
    link = make_link(parse_faults(spec), "plant->ctrl", 1)
    core = make_core(the_set())
    rows = run(core, Feed(lambda k: valid(OCCUPANT_LARGE)), STALE + 1100, link=link)
    assert (rows[-1][4], OCCUPANT_SOURCE_NAMES[rows[-1][5]]) == (cls, why)
    kind = parse_faults(spec)[0].kind
    assert link.counts[kind] > 0 and link.counts["occupant"] == 0
    # the mass a force plan's rule would read: the frame's that chose the class, none with the fallback
    used = core.occupant_mass_used_kg
    assert (used == 60.0) if why == "frame" else math.isnan(used)
    if why == "stale":
        assert rows[STALE][4:6] == (OCCUPANT_LARGE, OCC_FRAME) and core.rx_repeated >= 2


def test_the_firmware_side_reports_what_it_used():
    fw = FirmwareSide(load_design_set(the_set()), record_ticks=100)
    feed = Feed(lambda k: valid(OCCUPANT_SMALL, 49.0))
    for k in range(50):
        fw.cycle(k, feed.frames(k))
    c = fw.counters()
    assert {k: c[k] for k in c if k.startswith("occupant")} == {
        "occupant_class_used": 1, "occupant_class_name": "SMALL", "occupant_class_source": "frame",
        "occupant_design": "set", "occupant_mass_est_kg": 49.0, "occupant_mass_used_kg": 49.0,
        "occupant_frames": 1, "occupant_rejected": 0, "occupant_switches": 1}
    json.dumps(c)  # JSON-able for summary.json
    single = FirmwareSide(member(), record_ticks=10)
    single.cycle(0, [])
    s = single.counters()
    assert (s["occupant_class_used"], s["occupant_class_source"], s["occupant_design"],
            s["occupant_mass_est_kg"], s["occupant_mass_used_kg"]) == (0, "absent", "single", None, None)


def test_the_plant_sends_the_class_and_mass_it_is_given(plant):
    from sim.crash.pulses import parse_pulse
    from sim.loop.plant_side import PlantSide
    from sim.model.occupants import body_mass_kg

    pulse = parse_pulse("ncap56")
    # by default the class of the plant's occupant and its dummy mass (78.02 kg: the 50th's bodies),
    # to the signal's 0.1 kg
    mass = round(body_mass_kg(plant.params), 1)
    cases = (({}, (OCCUPANT_MID, mass)), ({"occupant_class": 1, "occupant_mass_kg": 49.0}, (1, 49.0)))
    for kw, want in cases:
        codec = FrameCodec()
        i = codec.names.index("OccupantClass")
        names, v = codec.signal_names(i), np.zeros(codec.n_signals(i))
        side = PlantSide(pulse, member(), plant=plant, **kw)
        sent = {k: [f for f in side.step(k, []) if f[0] == codec.frame_id(i)] for k in range(1001)}
        assert [k for k, fr in sent.items() if fr] == [0, 1000]
        for k in (0, 1000):
            (fid, data), = sent[k]
            assert codec.decode(fid, data, len(data), v) == E2E_OK
            assert v[names.index("OccupantClass_Status")] == OCCUPANT_VALID
            assert (v[names.index("OccupantClass_Class")], v[names.index("OccupantClass_MassEst")]) == \
                pytest.approx(want)
    # of a design set the plant's actuator starts from the member of the class it reports
    side = PlantSide(pulse, load_design_set(the_set()), plant=plant, occupant_class=OCCUPANT_SMALL)
    assert side.design.controller.f_max_n == 9000.0 and side.f_max_n == 9000.0


def test_the_design_side_builds_a_set_from_design_files(tmp_path):
    paths = {}
    for c in (1, 2, 3):
        paths[c] = tmp_path / f"design_{c}.json"
        paths[c].write_text(json.dumps(member(**MEMBERS[c])))
    s = make_design_set(paths, OCCUPANT_SMALL, generator="tests")
    (tmp_path / "set.json").write_text(json.dumps(s))
    ds = load_design_or_set(tmp_path / "set.json")
    assert ds.fallback_class == OCCUPANT_SMALL and ds.fallback.reference.s_plan_m == 0.10
    assert copy.deepcopy(s) == s and load_design(s["classes"]["2"]).hash == s["classes"]["2"]["hash"]


# ------------------------------------------------------------------------------ the real plant
def _one_design_set(one_design) -> dict:
    """The one design as the MID member, SMALL and LARGE with its space and force cap changed: the
    shape of set the design side makes (the same model here, so the tests see the selection only)."""
    def varied(s_factor, f_max=None):
        d = copy.deepcopy(one_design)
        d["reference"]["s_plan_m"] = d["reference"]["s_plan_m"] * s_factor
        if f_max is not None:
            d["controller"]["f_max_n"] = f_max
        d["hash"] = design_hash(d)
        return d
    return make_design_set({1: varied(0.9, 6000.0), 2: one_design, 3: varied(1.1)}, OCCUPANT_SMALL,
                           generator="tests")


@needs_cc
def test_on_the_real_plant_the_set_with_the_right_class_is_the_one_design_and_c_agrees(one_design, plant):
    """ncap56 in process: with a valid MID frame the set runs the one design's crash bit for bit (the
    numbers of ``make sil``); with LARGE reported the LARGE member runs, the C core the same bits."""
    import sim.codegen.c_firmware  # noqa: F401  (registers the C core)
    from sim.crash.pulses import parse_pulse
    from sim.loop.closed_loop import run_closed_loop

    pulse = parse_pulse("ncap56").with_duration(0.08)
    s = _one_design_set(one_design)
    single = run_closed_loop(pulse, one_design, plant=plant)
    mid = run_closed_loop(pulse, s, plant=plant, occupant_class=OCCUPANT_MID)
    for key in ("f_cmd_n", "a_chest_est_mps2", "a_ref_mps2", "state"):
        assert np.array_equal(mid.extra[key], single.extra[key]), key
    assert np.array_equal(mid.f_belt_n, single.f_belt_n)
    assert np.array_equal(mid.a_chest_mps2, single.a_chest_mps2)
    assert (mid.meta["occupant_class_used"], mid.meta["occupant_class_source"]) == (OCCUPANT_MID, "frame")
    assert (single.meta["occupant_design"], mid.meta["occupant_design"]) == ("single", "set")
    large = {c: run_closed_loop(pulse, s, plant=plant, occupant_class=OCCUPANT_LARGE, controller=c)
             for c in ("python", "c")}
    for key in ("f_cmd_n", "a_chest_est_mps2", "a_ref_mps2", "state"):
        assert np.array_equal(large["c"].extra[key], large["python"].extra[key]), key
    assert large["python"].meta["occupant_class_used"] == OCCUPANT_LARGE
    assert not np.array_equal(large["python"].f_belt_n, single.f_belt_n)  # the selection shows
    # the seat reports nothing the set holds: the fallback (SMALL) runs, and says so
    empty = run_closed_loop(pulse, s, plant=plant, occupant_class=OCCUPANT_EMPTY_OR_UNKNOWN)
    assert (empty.meta["occupant_class_used"], empty.meta["occupant_class_source"]) == (
        OCCUPANT_SMALL, "unknown_class")
    assert float(np.max(empty.extra["f_cmd_n"])) <= 6000.0


@needs_cc
def test_a_force_plan_set_runs_bit_for_bit_in_c(plant):
    """The force plan's own tables (prediction rows and gains) are per member too."""
    import sim.codegen.c_firmware  # noqa: F401  (registers the C core)
    from sim.crash.pulses import parse_pulse
    from sim.design.design_file import make_design as make_real_design
    from sim.design.settings import DesignSettings
    from sim.loop.closed_loop import run_closed_loop

    plan = make_real_design(None, plant=plant, settings=DesignSettings(plan="force"))
    s = _one_design_set(plan)
    pulse = parse_pulse("ncap56").with_duration(0.08)
    runs = {c: run_closed_loop(pulse, s, plant=plant, occupant_class=OCCUPANT_LARGE, controller=c)
            for c in ("python", "c")}
    for key in ("f_cmd_n", "a_chest_est_mps2", "state"):
        assert np.array_equal(runs["c"].extra[key], runs["python"].extra[key]), key
    assert (runs["c"].extra["state"] == ACTIVE).any()
    assert runs["c"].meta["occupant_class_used"] == OCCUPANT_LARGE


@needs_cc
def test_a_member_with_the_pay_out_bias_state_runs_its_own_crash_in_c(one_design, plant):
    """LARGE's member is a force plan whose observer has the pay-out bias state (one state more than
    the fallback's one design): with LARGE reported the set runs that design's own crash bit for bit,
    in the Python core and in the C core, and its estimate differs from the same plan's without it."""
    import sim.codegen.c_firmware  # noqa: F401  (registers the C core)
    from sim.crash.pulses import parse_pulse
    from sim.design.design_file import make_design as make_real_design
    from sim.design.observer import NoiseModel
    from sim.design.settings import DesignSettings
    from sim.loop.closed_loop import run_closed_loop

    bias = make_real_design(None, plant=plant, settings=DesignSettings(
        plan="force", noise=NoiseModel(sigma_bias_m=1e-3)))
    s = make_design_set({OCCUPANT_MID: one_design, OCCUPANT_LARGE: bias}, OCCUPANT_MID, generator="tests")
    assert [d.nx for d in load_design_set(s).designs] == [one_design["sizes"]["nx"],
                                                          one_design["sizes"]["nx"] + 1]
    pulse = parse_pulse("ncap56").with_duration(0.08)
    single = run_closed_loop(pulse, bias, plant=plant)
    runs = {c: run_closed_loop(pulse, s, plant=plant, occupant_class=OCCUPANT_LARGE, controller=c)
            for c in ("python", "c")}
    for key in ("f_cmd_n", "a_chest_est_mps2", "deflection_est_m", "a_ref_mps2", "state"):
        assert np.array_equal(runs["python"].extra[key], single.extra[key]), key
        assert np.array_equal(runs["c"].extra[key], runs["python"].extra[key]), key
    assert runs["c"].meta["occupant_class_used"] == OCCUPANT_LARGE
    assert (runs["c"].extra["state"] == ACTIVE).any()
    plain = run_closed_loop(pulse, make_real_design(None, plant=plant, settings=DesignSettings(plan="force")),
                            plant=plant)
    assert not np.array_equal(plain.extra["a_chest_est_mps2"], single.extra["a_chest_est_mps2"])


@needs_cc
@pytest.mark.parametrize("plan,t_rest_s", [("ride-down", 0.05), ("force", 0.03)])
def test_the_longest_rest_of_a_pulse_runs_bit_for_bit_in_c(plant, plan, t_rest_s):
    """A design whose plan takes the rest of a pulse to last at most ``t_rest_s`` (short enough that
    W / t_rest binds on ncap56: above the ride-down plan's peak term early, above the force plan's 40 g
    floor) runs the same bits in the C core as in the Python core (the 5th female's one design has
    0.13 s), and differently from the same design without it."""
    import sim.codegen.c_firmware  # noqa: F401  (registers the C core)
    from sim.crash.pulses import parse_pulse
    from sim.design.design_file import make_design as make_real_design
    from sim.design.settings import DesignSettings
    from sim.loop.closed_loop import run_closed_loop

    pulse = parse_pulse("ncap56").with_duration(0.08)
    own = make_real_design(None, plant=plant, settings=DesignSettings(plan=plan, t_rest_max_s=t_rest_s))
    assert own["reference"]["t_rest_max_s"] == t_rest_s
    runs = {c: run_closed_loop(pulse, own, plant=plant, controller=c) for c in ("python", "c")}
    for key in ("f_cmd_n", "a_chest_est_mps2", "a_ref_mps2", "state"):
        assert np.array_equal(runs["c"].extra[key], runs["python"].extra[key]), key
    without = run_closed_loop(pulse, make_real_design(None, plant=plant, settings=DesignSettings(plan=plan)),
                              plant=plant)
    assert "t_rest_max_s" not in DesignSettings(plan=plan).to_dict()  # absent: not in the design's hash
    assert not np.array_equal(without.extra["f_cmd_n"], runs["python"].extra["f_cmd_n"])


@needs_cc
def test_a_set_may_mix_the_plans_and_each_member_runs_its_own_in_c(one_design, plant):
    """The members may differ in the reference's kind and in the force plan's length: here SMALL,
    the fallback, runs a force plan of 100 samples (so the header's plan tables and the float32
    step are a force plan's), MID the ride-down plan of the one design, LARGE a force plan of 200
    samples with 10 % more space. With each class reported, the set runs that member's own crash
    bit for bit, in the Python core and in the C core, whose one ``ab_step.c`` holds all three
    steps (a member's plan tables sized wrong would not compile, or would read zeros, and differ)."""
    import sim.codegen.c_firmware  # noqa: F401  (registers the C core)
    from sim.crash.pulses import parse_pulse
    from sim.design.design_file import make_design as make_real_design
    from sim.design.settings import DesignSettings
    from sim.loop.closed_loop import run_closed_loop

    short = make_real_design(None, plant=plant, settings=DesignSettings(plan="force", plan_horizon_s=0.1))
    long_ = copy.deepcopy(make_real_design(None, plant=plant, settings=DesignSettings(plan="force")))
    long_["reference"]["s_plan_m"] *= 1.1  # more space: its run differs from SMALL's within 80 ms
    long_["hash"] = design_hash(long_)
    members = {OCCUPANT_SMALL: short, OCCUPANT_MID: one_design, OCCUPANT_LARGE: long_}
    s = make_design_set(members, OCCUPANT_SMALL, generator="tests")
    loaded = load_design_set(s).designs
    assert [d.reference.kind for d in loaded] == ["force-plan", "online", "force-plan"]
    assert [len(d.reference.plan_force_gain) for d in (loaded[0], loaded[2])] == [100, 200]
    pulse = parse_pulse("ncap56").with_duration(0.08)
    forces = {}
    for cls, own in members.items():
        single = run_closed_loop(pulse, own, plant=plant)
        runs = {c: run_closed_loop(pulse, s, plant=plant, occupant_class=cls, controller=c)
                for c in ("python", "c")}
        for key in ("f_cmd_n", "a_chest_est_mps2", "a_ref_mps2", "state"):
            assert np.array_equal(runs["python"].extra[key], single.extra[key]), (cls, key)
            assert np.array_equal(runs["c"].extra[key], runs["python"].extra[key]), (cls, key)
        assert runs["c"].meta["occupant_class_used"] == cls
        assert (runs["c"].extra["state"] == ACTIVE).any()
        forces[cls] = runs["c"].extra["f_cmd_n"]
    # three plans, not one run three times
    assert not np.array_equal(forces[OCCUPANT_SMALL], forces[OCCUPANT_MID])
    assert not np.array_equal(forces[OCCUPANT_SMALL], forces[OCCUPANT_LARGE])
