"""rt.secoc: the truncated HMAC-SHA-256 against independent references, freshness, replay, keys."""

from __future__ import annotations

import hmac
import shutil
import subprocess

import numpy as np
import pytest

from rt.errors import InputError
from rt.secoc import (
    ACCEPT_TICKS,
    FV_AHEAD_TICKS,
    SECOC_ERROR_ARGUMENT,
    SECOC_LENGTH,
    SECOC_MAC,
    SECOC_OK,
    SECOC_REPLAY,
    SECOC_STALE,
    SECURED_LENGTH,
    TEST_KEY,
    Authenticator,
    load_key,
    mac_input,
)

FID, DID = 0x020, 0x1234


def _frame(tick: int, auth: Authenticator, fid: int = FID, body: bytes = bytes(range(1, 9))) -> bytearray:
    buf = bytearray(SECURED_LENGTH)
    buf[0:8] = body
    assert auth.sign(fid, buf, tick) == SECOC_OK
    return buf


def test_hmac_state_reuse_matches_rfc4231_case_2():
    # RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?" (28 bytes)
    expect = "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
    key = b"Jefe" + bytes(12)  # the same HMAC key: HMAC zero-pads keys shorter than the block
    assert hmac.new(b"Jefe", b"what do ya want for nothing?", "sha256").hexdigest() == expect
    auth = Authenticator(key, {FID: DID})
    tag = auth._tag(bytearray(b"what do ya want for nothing?"))
    assert tag.hex() == expect
    assert auth._tag(bytearray(b"what do ya want for nothing?")).hex() == expect  # the state is reused


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl command")
def test_truncated_mac_matches_openssl_command():
    key = bytes.fromhex("8f" * 32)
    auth = Authenticator(key, {FID: DID})
    tick = 123_456_789
    buf = _frame(tick, auth)
    msg = mac_input(DID, bytes(buf[:8]), tick)
    assert len(msg) == 18 and msg[:2] == b"\x12\x34" and msg[-8:] == tick.to_bytes(8, "big")
    res = subprocess.run(["openssl", "dgst", "-sha256", "-mac", "HMAC", "-macopt", f"hexkey:{key.hex()}",
                          "-hex"], input=msg, capture_output=True, check=True)
    tag = res.stdout.decode().strip().split()[-1]
    assert buf[9:12].hex() == tag[:6]
    assert buf[8] == tick & 0xFF


def test_genuine_frames_pass_and_replays_fail():
    tx, rx = Authenticator(TEST_KEY, {FID: DID}), Authenticator(TEST_KEY, {FID: DID})
    for k in range(0, 2000, 2):
        buf = _frame(k, tx)
        assert rx.verify(FID, buf, SECURED_LENGTH, k) == SECOC_OK
        assert rx.last_fv(FID) == k
        assert rx.verify(FID, buf, SECURED_LENGTH, k + 1) == SECOC_REPLAY  # the same frame again
    old = _frame(5000, tx)
    assert rx.verify(FID, old, SECURED_LENGTH, 5000 + ACCEPT_TICKS) == SECOC_OK  # late but in window
    again = _frame(6000, tx)
    assert rx.verify(FID, again, SECURED_LENGTH, 6000 + ACCEPT_TICKS + 1) == SECOC_STALE


def test_window_edges_and_sender_ahead():
    tx, rx = Authenticator(TEST_KEY, {FID: DID}), Authenticator(TEST_KEY, {FID: DID})
    # a sender up to FV_AHEAD_TICKS ahead of the receiver is accepted; further ahead reads as old
    assert rx.verify(FID, _frame(100 + FV_AHEAD_TICKS, tx), SECURED_LENGTH, 100) == SECOC_OK
    assert rx.verify(FID, _frame(200 + FV_AHEAD_TICKS + 1, tx), SECURED_LENGTH, 200) == SECOC_STALE
    # the 8-bit value wraps: every tick across a wrap is rebuilt to its full value
    for k in range(250, 262):
        assert rx.verify(FID, _frame(k * 1000 + 3, tx), SECURED_LENGTH, k * 1000 + 3) == SECOC_OK


def test_restart_resynchronises_and_pre_restart_frames_are_stale():
    tx, rx = Authenticator(TEST_KEY, {FID: DID}), Authenticator(TEST_KEY, {FID: DID})
    recorded = [_frame(k, tx) for k in range(0, 40, 2)]
    for k, buf in zip(range(0, 40, 2), recorded, strict=True):
        assert rx.verify(FID, buf, SECURED_LENGTH, k) == SECOC_OK
    rx.reset()  # the receiver restarts at tick 300 (power-up: no memory of what it accepted)
    # a recorded frame reads either as old (outside the window) or, where its 8 bits fall in the
    # window, as a frame of a later tick: then the MAC, which covers the full value, fails
    got = [rx.verify(FID, buf, SECURED_LENGTH, 300) for buf in recorded]
    assert set(got) == {SECOC_STALE, SECOC_MAC}
    assert rx.verify(FID, _frame(300, tx), SECURED_LENGTH, 300) == SECOC_OK
    tx2 = Authenticator(TEST_KEY, {FID: DID})  # the sender restarts too: the time base continues
    assert rx.verify(FID, _frame(302, tx2), SECURED_LENGTH, 302) == SECOC_OK


def test_wrong_key_forged_bits_and_other_ids_fail():
    tx = Authenticator(bytes(range(1, 17)), {FID: DID, 0x030: 0x99})
    rx = Authenticator(TEST_KEY, {FID: DID, 0x030: 0x99})
    assert rx.verify(FID, _frame(10, tx), SECURED_LENGTH, 10) == SECOC_MAC
    good = Authenticator(TEST_KEY, {FID: DID, 0x030: 0x99})
    base = _frame(20, good)
    for byte in range(SECURED_LENGTH):
        if byte == 8:
            continue  # the freshness byte: a changed value is another tick, checked below
        for bit in range(8):
            bad = bytearray(base)
            bad[byte] ^= 1 << bit
            assert rx.verify(FID, bad, SECURED_LENGTH, 20) == SECOC_MAC, (byte, bit)
    moved = bytearray(base)
    moved[8] = (moved[8] - 1) & 0xFF  # claims tick 19: another MAC input
    assert rx.verify(FID, moved, SECURED_LENGTH, 20) == SECOC_MAC
    # a genuine frame of one ID sent under another ID: the data ID is in the MAC
    assert rx.verify(0x030, base, SECURED_LENGTH, 20) == SECOC_MAC
    assert rx.verify(FID, base, SECURED_LENGTH, 20) == SECOC_OK


def test_bad_arguments_give_statuses_never_raise():
    auth = Authenticator(TEST_KEY, {FID: DID})
    buf = _frame(7, auth)
    assert auth.verify(FID, buf, 8, 7) == SECOC_LENGTH
    assert auth.verify(FID, buf[:8], SECURED_LENGTH, 7) == SECOC_LENGTH
    assert auth.verify(0x7FF, buf, SECURED_LENGTH, 7) == SECOC_ERROR_ARGUMENT
    assert auth.verify(FID, None, SECURED_LENGTH, 7) == SECOC_ERROR_ARGUMENT
    assert auth.verify(FID, buf, SECURED_LENGTH, "x") == SECOC_ERROR_ARGUMENT
    assert auth.sign(FID, bytearray(4), 7) == SECOC_ERROR_ARGUMENT
    assert auth.sign(FID, bytes(12), 7) == SECOC_ERROR_ARGUMENT  # read-only buffer
    assert auth.sign(FID, bytearray(12), -1) == SECOC_ERROR_ARGUMENT
    row = np.frombuffer(bytes(_frame(9, auth)), dtype=np.uint8)  # a uint8 row, as an rx batch holds
    rx = Authenticator(TEST_KEY, {FID: DID})
    assert rx.verify(FID, memoryview(row), SECURED_LENGTH, 9) == SECOC_OK


def test_key_files(tmp_path):
    k = tmp_path / "k.hex"
    k.write_text("0x" + "ab" * 16 + "\n")
    assert load_key(k) == bytes([0xAB] * 16)
    k.write_text(" ".join(["cd"] * 32))
    assert load_key(k) == bytes([0xCD] * 32)
    secret = "f00d" * 6  # 12 bytes: wrong length; the message must not show the digits
    k.write_text(secret)
    with pytest.raises(InputError) as e:
        load_key(k)
    assert "12-byte" in str(e.value) and secret not in str(e.value) and "\n" not in str(e.value)
    k.write_text("zz" * 16)
    with pytest.raises(InputError, match="not a key"):
        load_key(k)
    k.write_bytes(b"\xff" * 32)
    with pytest.raises(InputError, match="not a key"):
        load_key(k)
    with pytest.raises(InputError, match="cannot read key file"):
        load_key(tmp_path / "missing")
    with pytest.raises(InputError, match="not a regular file"):
        load_key(tmp_path)
    auth = Authenticator(bytes([0xAB] * 16), {FID: DID})
    assert "ab" not in repr(auth).lower().replace("authenticator", "") and not auth.insecure
    assert Authenticator(TEST_KEY, {FID: DID}).insecure
