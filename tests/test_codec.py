"""Tests for rt.e2e (CRC8 SAE-J1850) and rt.codec (E2E-protected frame codec) against cantools."""

import ast
import math
import sys
import timeit
from pathlib import Path

import cantools
import numpy as np
import pytest
from crc_reference import crc8_bitwise
from crccheck.crc import Crc8SaeJ1850
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rt.codec as codec_mod
from rt._generated.frames import FRAMES
from rt.codec import (
    E2E_ERROR_ARGUMENT,
    E2E_ERROR_CRC,
    E2E_ERROR_LENGTH,
    E2E_OK,
    E2E_OK_SOME_LOST,
    E2E_REPEATED,
    E2E_UNKNOWN_ID,
    E2E_WRONG_SEQUENCE,
    ENC_CLAMPED,
    ENC_ERROR_ARGUMENT,
    ENC_NAN,
    ENC_OK,
    FrameCodec,
)
from rt.e2e import TABLE, crc8_sae_j1850, frame_crc

ROOT = Path(__file__).resolve().parents[1]
DB = cantools.database.load_file(str(ROOT / "can_dbc" / "activebelt.dbc"), strict=True, sort_signals=None)
SECURED = [i for i, f in enumerate(FRAMES) if f["secured"]]
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ------------------------------------------------------------------------------------ CRC
def test_crc_check_value_and_table():
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert len(TABLE) == 256 and TABLE[0] == 0 and TABLE[1] == 0x1D


@given(st.binary(max_size=64))
def test_crc_matches_crccheck_and_bitwise(data):
    assert crc8_sae_j1850(data) == Crc8SaeJ1850.calc(data) == crc8_bitwise(data)


@given(st.binary(max_size=32), st.binary(max_size=32))
def test_crc_chaining(a, b):
    assert crc8_sae_j1850(b, init=crc8_sae_j1850(a) ^ 0xFF) == crc8_sae_j1850(a + b)


@given(st.integers(0, 0xFFFF), st.binary(min_size=8, max_size=8))
def test_frame_crc_is_crc_over_data_id_then_bytes_1_to_7(data_id, data):
    assert frame_crc(data_id, data) == Crc8SaeJ1850.calc(data_id.to_bytes(2, "little") + data[1:8])


# ------------------------------------------------------------------- round trip vs cantools
def _secoc_names(f: dict) -> tuple[str, ...]:
    return (f"{f['name']}_Freshness", f"{f['name']}_MAC") if f["secured"] else ()


def _raw_range(sig):
    a = math.ceil((sig[6] - sig[5]) / sig[4] - 1e-9)
    b = math.floor((sig[7] - sig[5]) / sig[4] + 1e-9)
    return a, b


def _cantools_bytes(frame: dict, phys: dict, counter: int) -> bytes:
    """cantools' encoding with our counter and an independently computed (crccheck) CRC."""
    name = frame["name"]
    d = dict(phys, **{f"{name}_Counter": counter, f"{name}_CRC": 0})
    raw = DB.encode_message(name, d, strict=True)
    crc = Crc8SaeJ1850.calc(frame["e2e_data_id"].to_bytes(2, "little") + raw[1:frame["e2e_length"]])
    d[f"{name}_CRC"] = crc
    return DB.encode_message(name, d, strict=True)


@st.composite
def frame_and_raws(draw):
    idx = draw(st.integers(0, len(FRAMES) - 1))
    f = FRAMES[idx]
    raws = [draw(st.integers(*_raw_range(s))) for s in f["signals"]]
    return idx, raws


@FUZZ
@given(frame_and_raws(), st.integers(0, 20))
def test_encode_decode_match_cantools(fr, n_before):
    idx, raws = fr
    f = FRAMES[idx]
    c = FrameCodec()
    n = f["length"]
    buf = bytearray(b"\x5a" * n)  # old bytes: a secured frame's 8..11 must come out zero
    vals = np.array([r * s[4] + s[5] for r, s in zip(raws, f["signals"], strict=True)], dtype=np.float64)
    for _ in range(n_before):  # advance the alive counter, exercising the 14 -> 0 wrap
        c.encode(idx, vals, buf)
    st_enc = c.encode(idx, vals, buf)
    assert st_enc == ENC_OK
    names = c.signal_names(idx)
    # the codec leaves SecOC's freshness and MAC to rt.secoc: whatever values it is given, zero
    phys = {n: (0.0 if n in _secoc_names(f) else float(v)) for n, v in zip(names, vals, strict=True)
            if not n.endswith(("_CRC", "_Counter"))}
    expect = _cantools_bytes(f, phys, n_before % 15)
    assert bytes(buf) == expect
    if f["secured"]:
        assert len(buf) == 12 and buf[8:12] == bytes(4)
    # decode: ours vs cantools' within half an LSB; first frame after configure is OK
    out = np.full(16, np.nan)
    assert FrameCodec().decode(f["frame_id"], bytes(buf), n, out) == E2E_OK
    ref = DB.decode_message(f["frame_id"], bytes(buf), decode_choices=False, scaling=True)
    for k, s in enumerate(f["signals"]):
        assert abs(out[k] - ref[s[0]]) <= 0.5 * s[4], s[0]
    assert np.isnan(out[len(names):]).all()
    assert FrameCodec().in_range(idx, out)


# ------------------------------------------------------------------------------- E2E checks
def _frames_with_counters(idx, counters):
    """Valid frames of frame ``idx`` carrying the given alive counters (15 allowed, never sent)."""
    f = FRAMES[idx]
    c = FrameCodec()
    buf = bytearray(f["length"])
    vals = np.zeros(len(f["signals"]))
    c.encode(idx, vals, buf)
    out = []
    for ctr in counters:
        b = bytearray(buf)
        b[1] = (b[1] & 0xF0) | ctr
        b[0] = frame_crc(f["e2e_data_id"], b)
        out.append(bytes(b))
    return f["frame_id"], out


@pytest.mark.parametrize("counters, max_lost, expect", [
    ([3, 4, 5], 1, [E2E_OK, E2E_OK, E2E_OK]),
    ([13, 14, 0, 1], 1, [E2E_OK] * 4),  # wraps modulo 15
    ([3, 3], 1, [E2E_OK, E2E_REPEATED]),
    ([3, 5], 1, [E2E_OK, E2E_OK_SOME_LOST]),  # one frame lost
    ([3, 6], 1, [E2E_OK, E2E_WRONG_SEQUENCE]),  # two lost > max_lost
    ([3, 6, 7], 1, [E2E_OK, E2E_WRONG_SEQUENCE, E2E_OK]),  # re-synchronised at once
    ([3, 6], 2, [E2E_OK, E2E_OK_SOME_LOST]),
    ([3, 2], 1, [E2E_OK, E2E_WRONG_SEQUENCE]),  # backwards = delta 14
    ([14, 1], 1, [E2E_OK, E2E_OK_SOME_LOST]),  # 14 -> 1 across the wrap is delta 2
    ([3, 15, 4], 1, [E2E_OK, E2E_WRONG_SEQUENCE, E2E_OK]),  # 15 is never sent; reference kept
    ([15, 2], 1, [E2E_WRONG_SEQUENCE, E2E_OK]),
])
def test_counter_check(counters, max_lost, expect):
    fid, frames = _frames_with_counters(1, counters)
    c = FrameCodec(max_lost=max_lost)
    out = np.zeros(16)
    assert [c.decode(fid, b, len(b), out) for b in frames] == expect
    c.reset()
    assert c.decode(fid, frames[-1], len(frames[-1]), out) == E2E_OK


@pytest.mark.parametrize("idx", [2, 4], ids=["CrashSensor (secured)", "CtrlStatus"])
def test_crc_length_unknown_errors_leave_out_untouched(idx):
    fid, (good,) = _frames_with_counters(idx, [0])
    n = len(good)
    assert n == FRAMES[idx]["length"] == (12 if FRAMES[idx]["secured"] else 8)
    c = FrameCodec()
    out = np.full(16, -7.0)
    for i in range(8):  # the authentic PDU: every bit is under the CRC
        for bit in range(8):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            assert c.decode(fid, bytes(bad), n, out) == E2E_ERROR_CRC
    assert c.decode(fid, good, n - 1, out) == E2E_ERROR_LENGTH
    assert c.decode(fid, good[:n - 1], n, out) == E2E_ERROR_LENGTH
    assert c.decode(fid, good + bytes(4), n + 4, out) == E2E_ERROR_LENGTH
    if n == 12:  # a secured frame sent without its authenticator
        assert c.decode(fid, good[:8], 8, out) == E2E_ERROR_LENGTH
    assert c.decode(0x7FF, good, n, out) == E2E_UNKNOWN_ID
    assert c.decode(fid, good, n, np.zeros(2)) == E2E_ERROR_ARGUMENT  # out too short
    assert c.decode(fid, good, n, np.zeros(16, np.float32)) == E2E_ERROR_ARGUMENT
    assert (out == -7.0).all()
    # the errors did not disturb the counter state: the good frame is still the first
    assert c.decode(fid, good, n, out) == E2E_OK


def test_secured_frame_crc_covers_bytes_0_to_7_only():
    """Bytes 8..11 (SecOC freshness and MAC) are outside the E2E CRC: the codec decodes them as raw
    values and leaves their check to rt.secoc."""
    for idx in SECURED:
        f = FRAMES[idx]
        fid, (good,) = _frames_with_counters(idx, [4])
        assert f["e2e_length"] == 8 and len(good) == 12 and good[8:] == bytes(4)
        bad = bytearray(good)
        bad[8:12] = b"\x9c\x01\x02\x03"
        out = np.zeros(16)
        assert FrameCodec().decode(fid, bytes(bad), 12, out) == E2E_OK
        names = FrameCodec().signal_names(idx)
        assert out[names.index(f"{f['name']}_Freshness")] == 0x9C
        assert out[names.index(f"{f['name']}_MAC")] == 0x030201  # bytes 9..11, little-endian raw
        ref = DB.decode_message(fid, bytes(bad), decode_choices=False)
        assert ref[f"{f['name']}_MAC"] == 0x030201 and ref[f"{f['name']}_Freshness"] == 0x9C


def test_decode_accepts_numpy_rows_and_longer_buffers():
    fid, (good,) = _frames_with_counters(3, [5])
    n = len(good)
    rows = np.zeros((2, 64), np.uint8)
    rows[1, :n] = np.frombuffer(good, np.uint8)
    a, b = np.zeros(16), np.zeros(16)
    assert FrameCodec().decode(fid, rows[1], n, a) == E2E_OK
    assert FrameCodec().decode(fid, good, n, b) == E2E_OK
    assert (a == b).all()


# ------------------------------------------------------------------------------------ encode
def _name_index(idx, name):
    return FRAMES[idx]["signals"].index(next(s for s in FRAMES[idx]["signals"] if s[0] == name))


def test_encode_saturates_and_nan():
    idx = 0  # ActuatorCmd
    c = FrameCodec()
    k = _name_index(idx, "f_cmd_n")
    n = c.n_signals(idx)
    buf, out = bytearray(c.length(idx)), np.zeros(n)
    dec = FrameCodec()
    for v, want_status, want in [(25000.0, ENC_CLAMPED, 20000.0), (-3.0, ENC_CLAMPED, 0.0),
                                 (math.inf, ENC_CLAMPED, 20000.0), (math.nan, ENC_NAN, 0.0),
                                 (1234.5, ENC_OK, 1234.5)]:
        vals = np.zeros(n)
        vals[k] = v
        assert c.encode(idx, vals, buf) == want_status
        assert dec.decode(c.frame_id(idx), bytes(buf), len(buf), out) in (E2E_OK,)
        assert out[k] == want
    vals = np.zeros(n)
    vals[k], vals[_name_index(idx, "ActuatorCmd_Mode")] = math.nan, 9.0
    assert c.encode(idx, vals, buf) == ENC_NAN  # NaN wins over clamping


def test_encode_counter_runs_0_to_14():
    c = FrameCodec()
    buf = bytearray(c.length(1))
    vals = np.zeros(c.n_signals(1))
    seen = []
    for _ in range(32):
        assert c.encode(1, vals, buf) == ENC_OK
        seen.append(buf[1] & 0xF)
    assert seen == [i % 15 for i in range(32)]
    c.reset()
    c.encode(1, vals, buf)
    assert buf[1] & 0xF == 0


def test_encode_bad_arguments_write_nothing():
    c = FrameCodec()
    n = c.n_signals(0)  # ActuatorCmd
    ln = c.length(0)
    assert ln == 12  # secured
    buf = bytearray(b"\xaa" * ln)
    assert c.encode(-1, np.zeros(n), buf) == ENC_ERROR_ARGUMENT
    assert c.encode(99, np.zeros(n), buf) == ENC_ERROR_ARGUMENT
    assert c.encode(0, np.zeros(2), buf) == ENC_ERROR_ARGUMENT
    assert c.encode(0, np.zeros(n, np.int64), buf) == ENC_ERROR_ARGUMENT
    assert c.encode(0, np.zeros(n), bytearray(ln - 1)) == ENC_ERROR_ARGUMENT
    assert c.encode(0, np.zeros(n), bytearray(8)) == ENC_ERROR_ARGUMENT  # the authentic PDU alone
    assert c.encode(0, np.zeros(n), bytes(ln)) == ENC_ERROR_ARGUMENT
    assert buf == bytearray(b"\xaa" * ln)
    c.encode(0, np.zeros(n), buf)
    assert buf[1] & 0xF == 0  # failed calls did not advance the counter


def test_in_range():
    c = FrameCodec()
    idx = c.index_of(0x020)
    out = np.zeros(c.n_signals(idx))
    out[3] = 0.2
    assert c.in_range(idx, out)
    out[3] = 0.6
    assert not c.in_range(idx, out)
    out[3] = math.nan
    assert not c.in_range(idx, out)
    assert not c.in_range(99, out)


def test_queries():
    c = FrameCodec()
    assert c.names == tuple(f["name"] for f in FRAMES) and c.n_frames == len(FRAMES)
    for i, f in enumerate(FRAMES):
        assert c.index_of(f["frame_id"]) == i and c.frame_id(i) == f["frame_id"]
        assert c.frame_name(i) == f["name"] and c.length(i) == f["length"]
        assert c.secured(i) is f["secured"] and c.e2e_length(i) == f["e2e_length"] == 8
        assert c.length(i) == (12 if f["secured"] else 8)
        assert c.cycle_ticks(i) == f["cycle_ticks"] and c.n_signals(i) == len(f["signals"])
        assert c.signal_names(i) == tuple(s[0] for s in f["signals"])
    assert c.index_of(0x7FF) == -1


# ------------------------------------------------------------------------------------ fuzzing
@FUZZ
@given(st.one_of(st.integers(0, 0x1FFFFFFF), st.sampled_from([f["frame_id"] for f in FRAMES])),
       st.integers(0, 64), st.binary(max_size=64))
def test_decode_never_raises(frame_id, length, data):
    c = FrameCodec()
    out = np.full(16, -9.0)
    status = c.decode(frame_id, data, length, out)
    assert status in range(0, 9) and status != 7
    if status >= E2E_ERROR_CRC:
        assert (out == -9.0).all()
    else:
        assert np.isfinite(out).all()


@FUZZ
@given(st.sampled_from(range(len(FRAMES))), st.binary(min_size=11, max_size=11), st.integers(0, 8))
def test_decode_valid_crc_random_payload(idx, payload, length_delta):
    # random payloads with a correct CRC reach the signal path: any bit pattern decodes finitely
    f = FRAMES[idx]
    data = bytes([frame_crc(f["e2e_data_id"], b"\0" + payload[:7])]) + payload[:7]
    data += payload[7:7 + f["length"] - 8]  # a secured frame's bytes 8..11: outside the CRC
    assert len(data) == f["length"]
    out = np.full(16, -9.0)
    status = FrameCodec().decode(f["frame_id"], data, f["length"] + length_delta, out)
    if length_delta:
        assert status == E2E_ERROR_LENGTH and (out == -9.0).all()
    else:
        assert status in (E2E_OK, E2E_WRONG_SEQUENCE)  # counter 15 possible
        assert np.isfinite(out[: len(f["signals"])]).all()


@FUZZ
@given(st.sampled_from(range(len(FRAMES))),
       st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=8, max_size=8))
def test_encode_any_float_saturates(idx, values):
    # any float64 input: a defined status, a valid frame, every decoded value inside its DBC range
    f = FRAMES[idx]
    n = len(f["signals"])
    vals = np.array(values[:n], dtype=np.float64)
    c, buf, out = FrameCodec(), bytearray(f["length"]), np.zeros(16)
    status = c.encode(idx, vals, buf)
    assert status in (ENC_OK, ENC_CLAMPED, ENC_NAN)
    encoded = [k for k, s in enumerate(f["signals"]) if k >= 2 and s[0] not in _secoc_names(f)]
    assert (status == ENC_NAN) == bool(np.isnan(vals[encoded]).any())
    assert FrameCodec().decode(f["frame_id"], bytes(buf), f["length"], out) == E2E_OK
    assert c.in_range(idx, out) and np.isfinite(out).all()


@pytest.mark.parametrize("args", [
    (None, b"", 0), ("x", b"\0" * 12, 12), (0x10, None, 12), (0x10, "abcdefghijkl", 12),
    (0x10, [1] * 12, 12), (0x10, b"\0" * 12, None), (0x10, b"\0" * 12, 12.0), ([0x10], b"", 0),
])
def test_decode_garbage_arguments(args):
    out = np.zeros(8)
    assert FrameCodec().decode(*args, out) in (E2E_UNKNOWN_ID, E2E_ERROR_LENGTH, E2E_ERROR_ARGUMENT,
                                               E2E_ERROR_CRC)
    assert FrameCodec().decode(0x10, b"\0" * 12, 12, None) == E2E_ERROR_ARGUMENT


# ------------------------------------------------------------------------- rt import rule
def test_codec_modules_import_only_allowed_packages():
    for mod in ("codec.py", "e2e.py", "_generated/frames.py"):
        tree = ast.parse((ROOT / "rt" / mod).read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for n in names:
                top = n.split(".")[0]
                assert top in ("numpy", "rt") or top in sys.stdlib_module_names, f"rt/{mod} imports {n}"


def test_status_codes_defined_once_in_e2e():
    """rt.codec re-exports rt.e2e's status codes; no other rt module assigns one (issue 9)."""
    import rt.e2e as e2e_mod

    names = [n for n in dir(e2e_mod) if n.startswith(("E2E_", "ENC_"))]
    assert {"E2E_OK", "E2E_REPEATED", "E2E_OK_SOME_LOST", "E2E_WRONG_SEQUENCE", "E2E_ERROR_CRC",
            "E2E_ERROR_LENGTH", "E2E_UNKNOWN_ID", "ENC_OK", "ENC_CLAMPED", "ENC_NAN"} <= set(names)
    for n in names:
        assert getattr(codec_mod, n) == getattr(e2e_mod, n), n
    dec = [getattr(e2e_mod, n) for n in names if n.startswith("E2E_")]
    enc = [getattr(e2e_mod, n) for n in names if n.startswith("ENC_")]
    assert len(set(dec)) == len(dec) and len(set(enc)) == len(enc)
    for path in (ROOT / "rt").rglob("*.py"):
        if path.name == "e2e.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Assign):
                for tgt in node.targets:
                    for t in ast.walk(tgt):
                        assert not (isinstance(t, ast.Name) and t.id.startswith(("E2E_", "ENC_"))), \
                            f"{path.relative_to(ROOT)} defines {t.id}"


# ------------------------------------------------------------------------------ micro-timing
def test_print_speed_vs_cantools():
    """Prints per-frame timings (not an assertion: the machines are shared and noisy)."""
    c = FrameCodec()
    buf, out = bytearray(12), np.zeros(16)
    lines = []
    for i, f in enumerate(FRAMES):
        vals = np.zeros(len(f["signals"]))
        c.encode(i, vals, buf)
        data, fid = bytes(buf[:f["length"]]), f["frame_id"]
        msg = DB.get_message_by_frame_id(fid)
        d = msg.decode(data)

        def best(fn, n=2000):
            return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6
        ours_e = best(lambda: c.encode(i, vals, buf))  # noqa: B023
        ours_d = best(lambda: c.decode(fid, data, len(data), out))  # noqa: B023
        ct_e, ct_d = best(lambda: msg.encode(d)), best(lambda: msg.decode(data))  # noqa: B023
        lines.append(f"{f['name']:15s} ours enc {ours_e:5.2f} us dec {ours_d:5.2f} us (incl. E2E) | "
                     f"cantools enc {ct_e:5.2f} us dec {ct_d:5.2f} us")
    print("\n" + "\n".join(lines))
