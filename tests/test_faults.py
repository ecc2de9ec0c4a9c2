"""hil.faults: spec grammar, and each fault on a synthetic E2E-protected frame stream."""

import math

import numpy as np
import pytest
from crc_reference import crc8_bitwise as crc8
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.faults import (
    KINDS,
    SIL_ONLY_FRAMES,
    Fault,
    FaultInjector,
    actuator_fault_tick,
    parse_faults,
    value_override,
)
from rt.errors import InputError

FRAME_IDS = {
    "ActuatorCmd": 0x10,
    "BeltEncoder": 0x20,
    "CrashSensor": 0x30,
    "ActuatorStatus": 0x40,
    "CtrlStatus": 0x50,
}
DATA_IDS = {0x10: 0x0A10, 0x20: 0x0A20, 0x30: 0x0A30, 0x40: 0x0A40, 0x50: 0x0A50}  # test values
DIRECTIONS = {
    "plant->ctrl": ["BeltEncoder", "CrashSensor", "ActuatorStatus"],
    "ctrl->plant": ["ActuatorCmd", "CtrlStatus"],
}
BE = FRAME_IDS["BeltEncoder"]


def e2e_crc(fid: int, data: bytes) -> int:
    did = DATA_IDS[fid]
    return crc8(bytes((did & 0xFF, did >> 8)) + data[1:])


def crc_ok(fid: int, data: bytes) -> bool:
    return data[0] == e2e_crc(fid, data)


def counter(data: bytes) -> int:
    return data[1] & 0x0F


def make_payload(fid: int, seq: int, tick: int) -> bytes:
    body = bytes((0x10 | (seq % 15),)) + (tick * 2654435761 & 0xFFFFFFFFFFFF).to_bytes(6, "little")
    raw = b"\x00" + body
    return bytes((e2e_crc(fid, raw),)) + body


class Traffic:
    """Sender side: the project's schedule (every 2 / 10 / 100 ticks), counters per frame."""

    PERIODS = {0x10: 2, 0x20: 2, 0x30: 10, 0x40: 10, 0x50: 100}

    def __init__(self, ids):
        self.ids, self.seq = ids, dict.fromkeys(ids, 0)

    def frames(self, tick):
        out = []
        for fid in self.ids:
            if tick % self.PERIODS[fid] == 0:
                out.append((fid, make_payload(fid, self.seq[fid], tick)))
                self.seq[fid] += 1
        return out


def injector(spec, direction="plant->ctrl", seed=1, **kw):
    return FaultInjector(
        parse_faults(spec), FRAME_IDS, direction, seed, crc8, DATA_IDS, directions=DIRECTIONS, **kw
    )


def run(inj, ticks, ids=(BE,), every_tick=False):
    """Per tick (sent, delivered); every_tick sends each id once per tick."""
    traffic = Traffic(ids)
    if every_tick:
        traffic.PERIODS = dict.fromkeys(ids, 1)
    log = []
    for t in range(ticks):
        sent = traffic.frames(t)
        log.append((sent, inj.apply(t, sent)))
    return log


def test_reference_crc_check_value():
    assert crc8(b"123456789") == 0x4B
    try:
        from rt.e2e import crc8_sae_j1850
    except ImportError:
        return
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert all(crc8_sae_j1850(bytes((i, 255 - i, 7))) == crc8(bytes((i, 255 - i, 7))) for i in range(256))


# ---------------------------------------------------------------- grammar


def test_parse_examples_from_the_brief():
    fs = parse_faults(
        "drop:rate=0.01, drop:rate=0.1;frame=BeltEncoder,burst:start_ms=30;len_ms=5;frame=BeltEncoder,"
        "delay:ticks=3;frame=BeltEncoder,duplicate:rate=0.05,corrupt_crc:rate=0.02,"
        "wrong_counter:at_ms=40;frame=BeltEncoder,stale:start_ms=30;frame=BeltEncoder,"
        "value:signal=x_belt_m;value=nan;start_ms=35,value:signal=a_veh_mps2;value=1e9;start_ms=35,"
        "actuator_fault:start_ms=40"
    )
    assert [f.kind for f in fs] == [
        "drop",
        "drop",
        "burst",
        "delay",
        "duplicate",
        "corrupt_crc",
        "wrong_counter",
        "stale",
        "value",
        "value",
        "actuator_fault",
    ]
    assert fs[0] == Fault("drop", "drop:rate=0.01", rate=0.01)
    assert (fs[1].rate, fs[1].frame) == (0.1, "BeltEncoder")
    assert (fs[2].start_tick, fs[2].end_tick, fs[2].frame) == (300, 350, "BeltEncoder")
    assert fs[3].ticks == 3 and fs[3].rate == 1.0
    assert (fs[6].start_tick, fs[6].offset) == (400, 5)
    assert math.isnan(fs[8].value) and fs[8].signal == "x_belt_m" and fs[8].start_tick == 350
    assert fs[9].value == 1e9
    assert actuator_fault_tick(fs) == 400
    assert fs[7].end_tick == math.inf
    assert parse_faults("") == parse_faults(" none ") == []
    assert parse_faults("DROP:RATE=0.5")[0].rate == 0.5  # kinds and keys are case-insensitive


@pytest.mark.parametrize("spec, words", [
    ("dorp:rate=0.1", "unknown fault kind 'dorp'"),
    ("drop", "drop needs rate"),
    ("drop:", "nothing after ':'"),
    ("drop:rate", "expected key=value"),
    ("drop:rate=", "expected key=value"),
    ("drop:=0.1", "expected key=value"),
    ("drop:rate=0.1;;frame=X", "expected key=value"),
    ("drop:rate=1.5", "probability"),
    ("drop:rate=-0.1", "probability"),
    ("drop:rate=nan", "probability"),
    ("drop:rate=abc", "'abc' is not a number"),
    ("drop:rate=0.1;rate=0.2", "rate given twice"),
    ("drop:rate=0.1;ticks=3", "unknown key 'ticks' for drop"),
    ("drop:rate=0.1,", "empty fault"),
    ("burst:start_ms=30", "burst needs len_ms"),
    ("burst:start_ms=30;len_ms=0", "len_ms='0' must be > 0"),
    ("burst:start_ms=-1;len_ms=5", "start_ms='-1' must be >= 0"),
    ("burst:start_ms=1e308;len_ms=5", "at most"),
    ("burst:start_ms=inf;len_ms=5", "at most"),
    ("delay:ticks=0", "ticks='0' must be in 1.."),
    ("delay:ticks=2.5", "whole number"),
    ("delay:ticks=-3", "whole number"),
    ("delay:ticks=" + "9" * 5000, "must be in 1.."),
    ("wrong_counter:at_ms=4;offset=15", "offset='15' must be in 1..14"),
    ("drop:rate=0.1;frame=Belt Encoder", "not a frame/signal name"),
    ("value:signal=x_belt_m", "value needs value"),
    ("actuator_fault:start_ms=1;frame=ActuatorCmd", "unknown key 'frame'"),
    ("drop:rate=1;frame=SilSyncPlant", "SilSyncPlant is a SIL test-rig frame"),
    ("delay:ticks=3;frame=SilSyncCtrl", "SilSyncCtrl is a SIL test-rig frame"),
])  # fmt: skip
def test_bad_specs(spec, words):
    with pytest.raises(InputError, match=words.replace("(", r"\(").replace(".", r"\.")) as info:
        parse_faults(spec)
    assert "\n" not in str(info.value)


def test_bad_names_are_caught_by_the_injector():
    with pytest.raises(InputError, match="unknown frame 'BeltEncodr'.*BeltEncoder"):
        injector("drop:rate=0.1;frame=BeltEncodr")
    with pytest.raises(InputError, match="unknown signal 'x_belt'"):
        injector("value:signal=x_belt;value=nan", signal_frames={"x_belt_m": "BeltEncoder"})
    with pytest.raises(InputError, match="encode hook"):
        injector("value:signal=x_belt_m;value=nan;frame=BeltEncoder")
    with pytest.raises(InputError, match="unknown direction"):
        injector("drop:rate=0.1", direction="sideways")
    # a known frame that no direction carries (what a SIL-only frame is to the link) would do nothing
    ids = dict(FRAME_IDS, SilSyncPlant=0x7F0)
    with pytest.raises(InputError, match="no link direction carries frame SilSyncPlant"):
        FaultInjector([Fault(kind="drop", text="drop:frame=SilSyncPlant", frame="SilSyncPlant")], ids,
                      "plant->ctrl", 1, crc8, DATA_IDS, directions=DIRECTIONS)


def test_sil_only_frames_come_from_the_dbc():
    from rt._generated.frames import FRAMES

    assert SIL_ONLY_FRAMES == {f["name"] for f in FRAMES if f["sil_only"]}
    assert SIL_ONLY_FRAMES and not SIL_ONLY_FRAMES & set(FRAME_IDS)
    for name in FRAME_IDS:  # every vehicle frame stays a valid target
        assert parse_faults(f"drop:rate=1;frame={name}")[0].frame == name


WORDS = (
    "rate frame start_ms len_ms ticks at_ms offset signal value BeltEncoder x_belt_m nan inf 1e9 0.5 3 -1 0"
)
TOKENS = st.sampled_from([*KINDS, *WORDS.split(), ":", ";", "=", ",", " ", "1e400", "é", "\n"])


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.text(max_size=60), st.lists(TOKENS, max_size=14).map("".join)))
def test_random_specs_only_raise_input_error(spec):
    try:
        faults = parse_faults(spec)
    except InputError as exc:
        assert "\n" not in str(exc)
        return
    try:  # a spec that parses may still name an unknown frame/signal: that too is InputError only
        inj = injector(
            ",".join(f.text for f in faults) or "none",
            signal_frames={"x_belt_m": "BeltEncoder"},
            encode_override=lambda f, s, v, d: d,
        )
    except InputError:
        return
    run(inj, 50)


# ---------------------------------------------------------------- behaviour

N = 100_000


def binomial_ok(k, n, p, sigmas=5.0):
    return abs(k - n * p) <= sigmas * math.sqrt(n * p * (1 - p))


@pytest.mark.parametrize(
    "kind, rate", [("drop", 0.01), ("duplicate", 0.05), ("corrupt_crc", 0.02), ("drop", 0.5)]
)
def test_rates_are_binomial(kind, rate):
    inj = injector(f"{kind}:rate={rate}")
    log = run(inj, N, every_tick=True)
    delivered = [f for _, out in log for f in out]
    if kind == "drop":
        k = N - len(delivered)
    elif kind == "duplicate":
        k = len(delivered) - N
    else:
        k = sum(not crc_ok(fid, d) for fid, d in delivered)
    assert inj.counts[kind] == k
    assert binomial_ok(k, N, rate), (k, N * rate)


def test_drop_with_frame_filter_only_hits_that_frame():
    inj = injector("drop:rate=0.1;frame=BeltEncoder")
    log = run(inj, 20_000, ids=(0x20, 0x30, 0x40))
    sent = [f for s, _ in log for f in s]
    got = [f for _, o in log for f in o]
    n_be = sum(fid == BE for fid, _ in sent)
    assert [f for f in sent if f[0] != BE] == [f for f in got if f[0] != BE]
    lost = n_be - sum(fid == BE for fid, _ in got)
    assert lost == inj.counts["drop"] and binomial_ok(lost, n_be, 0.1)


def test_burst_drops_exactly_the_window():
    inj = injector("burst:start_ms=30;len_ms=5;frame=BeltEncoder")
    log = run(inj, 600, ids=(0x20, 0x30))
    for t, (sent, out) in enumerate(log):
        expect = [f for f in sent if not (f[0] == BE and 300 <= t < 350)]
        assert out == expect, t
    assert inj.counts["burst"] == 25  # BeltEncoder every 2 ticks, 50 ticks of window


def test_delay_delivers_exactly_n_ticks_later_in_order():
    inj = injector("delay:ticks=3;frame=BeltEncoder")
    log = run(inj, 1000, ids=(0x20, 0x30), every_tick=True)
    for t, (_, out) in enumerate(log):
        others = [f for f in log[t][0] if f[0] != BE]
        late = [f for f in log[t - 3][0] if f[0] == BE] if t >= 3 else []
        assert out == late + others, t
    assert inj.pending == 3 and inj.counts["delay"] == 1000


def test_delay_survives_skipped_ticks():
    inj = injector("delay:ticks=2")
    assert inj.apply(0, [(BE, b"\x01" * 8)]) == []
    assert inj.apply(5, []) == [(BE, b"\x01" * 8)]


def test_duplicates_are_identical_copies_next_to_the_original():
    inj = injector("duplicate:rate=0.2")
    extra = 0
    for sent, out in run(inj, 5000, ids=(0x20, 0x30)):
        merged = [f for i, f in enumerate(out) if i == 0 or out[i - 1] != f]  # copies are adjacent
        assert merged == sent
        extra += len(out) - len(sent)
    assert extra == inj.counts["duplicate"] and binomial_ok(extra, 2500 + 500, 0.2)


def test_corrupted_crcs_never_validate():
    inj = injector("corrupt_crc:rate=1")
    log = run(inj, 20_000, ids=(0x20, 0x30))
    out = [f for _, o in log for f in o]
    sent = [f for s, _ in log for f in s]
    assert len(out) == len(sent) == inj.counts["corrupt_crc"]
    for (fid, good), (_, bad) in zip(sent, out, strict=True):
        assert bad[1:] == good[1:] and not crc_ok(fid, bad)
    masks = {good[0] ^ bad[0] for (_, good), (_, bad) in zip(sent, out, strict=True)}
    assert len(masks) > 200  # the flipped bits vary (all 255 non-zero masks in practice)


def test_wrong_counter_passes_crc_but_breaks_the_sequence():
    inj = injector("wrong_counter:at_ms=40;frame=BeltEncoder")
    log = run(inj, 1000, ids=(0x20, 0x30))
    got = [d for _, o in log for fid, d in o if fid == BE]
    assert inj.counts["wrong_counter"] == 1
    assert all(crc_ok(BE, d) for d in got)
    deltas = [(counter(b) - counter(a)) % 15 for a, b in zip(got, got[1:], strict=False)]
    bad = [i for i, dlt in enumerate(deltas) if dlt != 1]
    assert bad == [199, 200]  # frame 200 (tick 400) jumps by 6, the next one steps back
    assert deltas[199] == 6 and all(counter(d) < 15 for d in got)
    assert [d for _, o in log for fid, d in o if fid != BE] == [
        d for s, _ in log for fid, d in s if fid != BE
    ]


def test_stale_repeats_the_identical_payload():
    inj = injector("stale:start_ms=30;frame=BeltEncoder")
    log = run(inj, 800, ids=(0x20, 0x30))
    got = [(t, d) for t, (_, o) in enumerate(log) for fid, d in o if fid == BE]
    before = [d for t, d in got if t < 300]
    after = [d for t, d in got if t >= 300]
    assert len(set(before)) == len(before)  # live before
    assert set(after) == {before[-1]}  # frozen: same counter, same CRC, same signals
    assert inj.counts["stale"] == len(after)


def test_stale_window_ends_and_first_frame_freezes_if_none_before():
    inj = injector("stale:start_ms=0;len_ms=10")
    log = run(inj, 200)
    got = [d for _, o in log for _, d in o]
    assert set(got[:50]) == {got[0]} and len(set(got[50:])) == 50


def test_value_fault_uses_the_hook_and_keeps_e2e_valid():
    calls = []

    def hook(frame, signal, value, data):
        calls.append((frame, signal, value))
        # NaN emulated as the all-ones raw pattern of the 20-bit signal at bits 16..35
        return data[:2] + b"\xff\xff" + bytes((data[4] | 0x0F,)) + data[5:]

    inj = injector(
        "value:signal=x_belt_m;value=nan;start_ms=35",
        signal_frames={"x_belt_m": "BeltEncoder"},
        encode_override=hook,
    )
    log = run(inj, 500, ids=(0x20, 0x30))
    be = [(t, d) for t, (_, o) in enumerate(log) for fid, d in o if fid == BE]
    assert all(crc_ok(BE, d) for _, d in be)
    assert all(d[2:4] == b"\xff\xff" for t, d in be if t >= 350)
    assert all(d[2:4] != b"\xff\xff" for t, d in be if t < 350)
    assert inj.counts["value"] == len(calls) == 75
    assert calls[0][:2] == ("BeltEncoder", "x_belt_m") and math.isnan(calls[0][2])


def _decode_raw(frame: str, signal: str, data: bytes) -> int:
    from rt._generated.frames import FRAMES

    f = next(f for f in FRAMES if f["name"] == frame)
    _n, start, nbits, signed, *_ = next(x for x in f["signals"] if x[0] == signal)
    raw = int.from_bytes(data, "little") >> start & ((1 << nbits) - 1)
    return raw - (1 << nbits) if signed and raw >> (nbits - 1) else raw


@pytest.mark.parametrize("frame, signal, value, raw", [
    ("BeltEncoder", "x_belt_m", math.nan, -(1 << 19)),           # signed: most negative raw
    ("ActuatorStatus", "f_meas_n", math.nan, (1 << 16) - 1),     # unsigned: all ones
    ("CrashSensor", "a_veh_mps2", 1e9, (1 << 15) - 1),           # beyond the raw range: saturated
    ("CrashSensor", "a_veh_mps2", -math.inf, -(1 << 15)),
    ("ActuatorStatus", "f_meas_n", 1234.4, 2469),                # in range: rounded to the 0.5 N LSB
])  # fmt: skip
def test_value_override_writes_only_its_signal(frame, signal, value, raw):
    data = bytes(range(0xA0, 0xA8))
    out = value_override(frame, signal, value, data)
    assert len(out) == len(data) and _decode_raw(frame, signal, out) == raw
    from rt._generated.frames import FRAMES

    for other, *_ in next(f for f in FRAMES if f["name"] == frame)["signals"]:
        if other != signal:
            assert _decode_raw(frame, other, out) == _decode_raw(frame, other, data), other
    with pytest.raises(ValueError, match="has no signal"):
        value_override(frame, "nope", 0.0, data)


def test_make_link_does_not_import_the_plant_model():
    """A value fault in the spec must not pull the plant (model, scipy) into the controller process."""
    import subprocess
    import sys

    code = ("import sys; from hil.faults import parse_faults; from hil.lockstep import make_link; "
            "link = make_link(parse_faults('value:signal=f_meas_n;value=nan'), 'plant->ctrl', 1); "
            "assert link is not None and link.encode_override is not None; "
            "bad = [m for m in ('hil.plant_node', 'sim.loop.plant_side', 'sim.model.plant') "
            "if m in sys.modules]; "
            "print(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_direction_filtering():
    spec = "drop:rate=1;frame=ActuatorCmd,wrong_counter:at_ms=0;frame=BeltEncoder,actuator_fault:start_ms=4"
    up, down = injector(spec, "plant->ctrl"), injector(spec, "ctrl->plant")
    assert [a.fault.kind for a in up.active] == ["wrong_counter"]
    assert [a.fault.kind for a in down.active] == ["drop"]
    assert up.actuator_fault_from_tick == down.actuator_fault_from_tick == 40
    assert down.apply(0, [(0x10, bytes(8)), (0x50, bytes(8))]) == [(0x50, bytes(8))]
    # value faults for a frame of the other direction need no hook here
    injector("value:signal=a_veh_mps2;value=1e9;frame=CrashSensor", "ctrl->plant")


def test_seeded_runs_are_identical_and_faults_are_independent():
    spec = "drop:rate=0.05,duplicate:rate=0.05,corrupt_crc:rate=0.05,delay:ticks=2;rate=0.05"
    a = run(injector(spec, seed=42), 5000, ids=(0x20, 0x30))
    b = run(injector(spec, seed=42), 5000, ids=(0x20, 0x30))
    c = run(injector(spec, seed=43), 5000, ids=(0x20, 0x30))
    assert a == b and a != c
    gen = run(injector(spec, seed=np.random.default_rng(42)), 5000, ids=(0x20, 0x30))
    assert gen == run(injector(spec, seed=np.random.default_rng(42)), 5000, ids=(0x20, 0x30))

    # adding a fault later in the spec does not move the drops of the first one
    def dropped(spec):
        inj = injector(spec, seed=9)
        return [t for t, (s, o) in enumerate(run(inj, 5000, every_tick=True)) if not o]

    assert dropped("drop:rate=0.1") == dropped("drop:rate=0.1,duplicate:rate=0.3")


# ------------------------------------------------------------------------------------- attacks


@pytest.mark.parametrize("spec,expect", [
    ("spoof:id=0x010;signal=f_cmd_n", "spoof needs value"),
    ("spoof:id=0x900;signal=f_cmd_n;value=1", "not an 11-bit CAN id"),
    ("spoof:id=zz;signal=f_cmd_n;value=1", "is not a CAN id"),
    ("spoof:id=0x010;signal=f_cmd_n;value=1;mac=maybe", "expected one of random, zero, none"),
    ("flood:id=0x000;rate_hz=0", "rate_hz='0' must be > 0"),
    ("flood:rate_hz=100", "flood needs id"),
    ("replay:delay_ms=0", "delay_ms='0' must be > 0"),
    ("replay:delay_ms=1;frame=BeltEncoder;id=0x020", "give frame or id, not both"),
    ("keyguess:id=0x7F0", "SIL test-rig frame"),
    ("flood:id=0x7F0;rate_hz=1000", "SIL test-rig frame"),
    ("flood:id=0x7f1;rate_hz=10", "SIL test-rig frame"),
])
def test_bad_attack_specs_are_one_line_errors(spec, expect):
    with pytest.raises(InputError, match=expect.replace("(", r"\(")) as e:
        parse_faults(spec)
    assert "\n" not in str(e.value)


def test_spoof_needs_a_signal_of_its_frame():
    with pytest.raises(InputError, match="has no signal"):
        injector("spoof:id=0x010;signal=x_belt_m;value=1", direction="ctrl->plant")


def test_spoof_forges_the_next_counter_with_a_right_crc_at_its_rate():
    inj = injector("spoof:id=0x020;signal=x_belt_m;value=0.1;rate_hz=1000")
    traffic, forged, last = Traffic([BE]), [], None
    for k in range(100):
        out = inj.apply(k, traffic.frames(k))
        for (_fid, d), att in zip(out, inj.attack_flags, strict=True):
            if att:
                forged.append(d)
                assert crc_ok(BE, d) and counter(d) == (counter(last) + 1) % 15  # plausible to E2E
                assert value_override("BeltEncoder", "x_belt_m", 0.1, d)[:8] == d[:8]
            else:
                last = d
    assert len(forged) == 10 == inj.counts["spoof"]  # 1 kHz over 10 ms


def test_replay_sends_the_recorded_frames_again_byte_for_byte():
    inj = injector("replay:delay_ms=0.5;frame=BeltEncoder")
    traffic, seen, replayed = Traffic([BE]), {}, []
    for k in range(40):
        sent = traffic.frames(k)
        for _fid, d in sent:
            seen[d] = k
        out = inj.apply(k, sent)
        replayed += [(k, d) for (_f, d), att in zip(out, inj.attack_flags, strict=True) if att]
    assert replayed and all(k - seen[d] == 5 for k, d in replayed)


def test_a_saturating_flood_keeps_every_lower_priority_frame_off_the_bus():
    inj = injector("flood:id=0x000;rate_hz=20000;start_ms=1")
    traffic = Traffic([BE])
    genuine_after = 0
    for k in range(60):
        out = inj.apply(k, traffic.frames(k))
        genuine = [f for f, att in zip(out, inj.attack_flags, strict=True) if not att]
        if k >= 10:
            genuine_after += len(genuine)
            assert sum(inj.attack_flags) == 2  # two 8-byte frames fill a 100 us tick at 1/8 Mbit/s
    assert genuine_after == 0 and inj.counts["flood_dropped"] > 0


def test_a_partial_flood_delays_but_delivers():
    inj = injector("flood:id=0x000;rate_hz=5000")  # one frame every second tick: room for the rest
    traffic, got = Traffic([BE]), 0
    for k in range(100):
        inj.apply(k, traffic.frames(k))
        got += sum(1 for att in inj.attack_flags if not att)
    assert got == 50 and inj.counts["flood"] == 50 and inj.counts["flood_dropped"] == 0


def test_the_flood_frames_go_to_the_controller_only():
    inj = injector("flood:id=0x000;rate_hz=20000", direction="ctrl->plant")
    out = inj.apply(0, [])
    assert out == [] and inj.counts["flood"] == 0
