"""QEMU guest with real SocketCAN: python-can classical and CAN FD frames between two processes.

These tests run on CI (they are never skipped for a missing qemu: that fails with the reason);
set ACTIVEBELT_SKIP_VM=1 to skip them explicitly.
"""

import json
import os
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hil.vm import VmUnavailable, ensure_vm_assets, run_in_vm

pytestmark = pytest.mark.vm
REPO = str(Path(__file__).resolve().parents[1])

# (id, payload length, is_fd, bitrate_switch): every classical length class and the FD sizes,
# including the project's own 8-byte FD+BRS frames and FD frames without BRS.
SPEC = [
    (0x010, 0, False, False), (0x123, 8, False, False), (0x7FF, 3, False, False),
    (0x200, 8, True, True), (0x201, 12, True, True), (0x202, 32, True, True), (0x203, 64, True, True),
    (0x300, 16, True, False), (0x301, 48, True, False),
]  # fmt: skip
ROUNDS = 3

# Started by the driver in the guest: receive N frames, dump them as JSON.
RECEIVER = """
import json, sys, can
out, n = sys.argv[1], int(sys.argv[2])
with can.Bus(interface="socketcan", channel="vcan0", fd=True) as bus:
    open(out + "/ready", "w").close()
    got = []
    while len(got) < n:
        m = bus.recv(timeout=60)  # generous: TCG on a busy host is slow
        if m is None:
            sys.exit(f"receiver: timed out after {len(got)} frames")
        got.append({"id": m.arbitration_id, "data": m.data.hex(), "is_fd": m.is_fd,
                    "brs": m.bitrate_switch, "ts": m.timestamp})
json.dump(got, open(out + "/received.json", "w"))
"""

SENDER = """
import json, os, sys, time, can
out = sys.argv[1]
t0 = time.monotonic()
while not os.path.exists(out + "/ready"):  # both processes import python-can at once, then send
    if time.monotonic() - t0 > 120:
        sys.exit("sender: receiver never got ready")
    time.sleep(0.01)
with can.Bus(interface="socketcan", channel="vcan0", fd=True) as bus:
    for f in json.load(open(out + "/expected.json")):
        bus.send(can.Message(arbitration_id=f["id"], data=bytes.fromhex(f["data"]), is_fd=f["is_fd"],
                             bitrate_switch=f["brs"], is_extended_id=False))
"""

# One guest run does every in-guest check: environment facts, then receiver + sender processes.
DRIVER = """
import json, os, platform, subprocess, sys
out, n = sys.argv[1], int(sys.argv[2])
info = {"kernel": platform.release(), "vcan0": os.path.exists("/sys/class/net/vcan0"),
        "mtu": int(open("/sys/class/net/vcan0/mtu").read()), "python": sys.executable}
json.dump(info, open(out + "/info.json", "w"))
rx = subprocess.Popen([sys.executable, out + "/receiver.py", out, str(n)])
tx = subprocess.Popen([sys.executable, out + "/sender.py", out])
if tx.wait(timeout=180):
    rx.kill()
    sys.exit("sender failed")
sys.exit(rx.wait(timeout=120))
"""


def _expected() -> list[dict]:
    frames = []
    for r in range(ROUNDS):
        for can_id, size, fd, brs in SPEC:
            data = bytes((can_id + 17 * r + k) & 0xFF for k in range(size))
            frames.append({"id": can_id, "data": data.hex(), "is_fd": fd, "brs": brs})
    return frames


@pytest.fixture(scope="module")
def vm_assets():
    if os.environ.get("ACTIVEBELT_SKIP_VM") == "1":
        pytest.skip("ACTIVEBELT_SKIP_VM=1")
    try:
        return ensure_vm_assets()
    except VmUnavailable as e:
        pytest.fail(f"QEMU guest unavailable: {e}")


@pytest.fixture(scope="module")
def roundtrip(vm_assets, tmp_path_factory):
    out = tmp_path_factory.mktemp("vm_roundtrip")
    for name, text in [("receiver.py", RECEIVER), ("sender.py", SENDER), ("driver.py", DRIVER)]:
        (out / name).write_text(textwrap.dedent(text))
    (out / "expected.json").write_text(json.dumps(_expected()))
    argv = [sys.executable, str(out / "driver.py"), str(out), str(len(_expected()))]
    res = run_in_vm(argv, cwd=REPO, out_dir=out, timeout_s=240)
    print(f"round-trip guest run: {res.wall_s:.1f} s")
    return res, out


def test_guest_has_vcan0_with_fd_mtu(roundtrip, vm_assets):
    res, out = roundtrip
    assert res.returncode == 0, res.stderr_text + res.console_text[-2000:]
    info = json.loads((out / "info.json").read_text())
    assert info["vcan0"] and info["mtu"] == 72
    assert info["kernel"] == res.kernel_version == vm_assets.kernel_version
    assert info["python"] == sys.executable  # the project's venv, shared from the host


def test_classical_and_fd_frames_between_two_processes(roundtrip):
    res, out = roundtrip
    assert res.returncode == 0, res.stderr_text
    got = json.loads((out / "received.json").read_text())
    want = _expected()
    assert [{k: g[k] for k in ("id", "data", "is_fd", "brs")} for g in got] == want
    stamps = [g["ts"] for g in got]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False)), "kernel timestamps must increase"
    assert abs(stamps[-1] - time.time()) < 3600  # wall-clock kernel stamps, not zeros


def test_failing_command_propagates_exit_code_and_stderr(vm_assets, tmp_path):
    res = run_in_vm(
        ["sh", "-c", "echo to-stdout; echo 'to-stderr: it broke' >&2; exit 7"],
        cwd=REPO, out_dir=tmp_path, timeout_s=120,
    )  # fmt: skip
    assert res.returncode == 7
    assert res.stdout_text == "to-stdout\n"
    assert "to-stderr: it broke" in res.stderr_text


def test_timeout_raises_and_leaves_no_guest_behind(vm_assets, tmp_path, monkeypatch):
    """The guest is stopped at the timeout (a 1000 s command ends in the timeout's error) and its QEMU
    process is gone when the error reaches the caller."""
    import subprocess

    import hil.vm

    started = []
    popen = subprocess.Popen

    def recording_popen(*args, **kwargs):
        started.append(popen(*args, **kwargs))
        return started[-1]

    monkeypatch.setattr(hil.vm.subprocess, "Popen", recording_popen)
    with pytest.raises(VmUnavailable, match="did not finish in 3 s"):
        run_in_vm(["sleep", "1000"], cwd=REPO, out_dir=tmp_path, timeout_s=3)
    qemu = [p for p in started if "qemu" in Path(str(p.args[0])).name]
    assert len(qemu) == 1, [p.args[0] for p in started]
    assert qemu[0].poll() is not None  # killed and reaped, not left running


def test_programs_ride_in_the_initramfs(vm_assets, tmp_path):
    """A program given to ``run_in_vm`` is carried in this run's initramfs (not read from the host
    root) and runs inside the chroot from ``GUEST_BIN``; the cached initramfs is left as it was."""
    from hil.vm import GUEST_BIN

    before = vm_assets.initrd.read_bytes()
    res = run_in_vm([f"{GUEST_BIN}/busybox", "echo", "carried ok"], cwd=REPO, out_dir=tmp_path, timeout_s=180,
                    programs={"busybox": Path("/bin/busybox")})  # static: needs nothing of the host
    assert res.returncode == 0, res.stderr_text + res.console_text[-2000:]
    assert res.stdout_text == "carried ok\n"
    assert vm_assets.initrd.read_bytes() == before


def test_unreadable_program_fails_before_boot(vm_assets, tmp_path):
    with pytest.raises(VmUnavailable, match="program missing for the guest"):
        run_in_vm(["true"], cwd=REPO, out_dir=tmp_path, timeout_s=30, programs={"missing": tmp_path / "none"})
