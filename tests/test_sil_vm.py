"""Lock-step SIL over the real kernel vcan0 of the QEMU guest, two processes (``--bus vm``), against
the same run over python-can's virtual bus: the traces and the frame logs must be IDENTICAL.

With ``--controller c`` the guest's controller node is the C firmware program (the generated C core
behind a raw CAN FD socket, ``sim.codegen.c_main``), against the Python plant node: it must agree
with the Python core over the same loop (a_chest estimate and force RMSE <= 1e-9, the same state
transitions) and give the in-process C core's run byte for byte. These runs use a SecOC key file
(not the test key): the firmware reads it from the path the guest run passes, and the plant verifies
what it signs, so the byte identity also shows that the C parsed the file to the key the Python nodes
use. A missing or failing compiler is a one-line error before any guest boots, and the program's key
reading agrees with ``rt.secoc.parse_key`` (those tests are cheap and not marked vm).

One guest boot, the full 0.2 s ncap56 run (2001 ticks; about a minute under TCG). Runs on CI; set
ACTIVEBELT_SKIP_VM=1 to skip. Both runs go through ``activebelt sil`` with OpenBLAS pinned to its
AVX2 kernels (as ``hil.runner`` pins them in the guest): its kernel choice depends on the CPU, and
identical traces need identical rounding.
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rt.errors import InputError
from sim.crash.pulses import parse_pulse
from sim.crash.trace import read_trace_csv
from sim.design.design_file import design_for
from sim.design.json_file import write_design

vm = pytest.mark.vm
REPO = Path(__file__).resolve().parents[1]
KEY = bytes(range(0xA0, 0xC0))  # a 32-byte SecOC key that is not rt.secoc.TEST_KEY
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


def _sil(out: Path, bus: str, design: Path, controller: str = "python", key: Path | None = None,
         plant: str = "python") -> float:
    env = dict(os.environ, OPENBLAS_CORETYPE="Haswell")
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "activebelt", "sil", "--pulse", "ncap56", "--bus", bus,
                           "--design", str(design), "--controller", controller, "--out", str(out),
                           "--plant", plant, *(["--key", str(key)] if key is not None else [])],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return time.monotonic() - t0


@pytest.fixture(scope="module")
def vm_design(tmp_path_factory, plant):
    if os.environ.get("ACTIVEBELT_SKIP_VM") == "1":
        pytest.skip("ACTIVEBELT_SKIP_VM=1")
    d = tmp_path_factory.mktemp("sil_vm")
    return write_design(d / "design.json", design_for(parse_pulse("ncap56"), plant=plant))


@pytest.fixture(scope="module")
def both(vm_design):
    d = vm_design.parent
    walls = {bus: _sil(d / bus, bus, vm_design) for bus in ("virtual", "vm")}
    print(f"\nSIL wall: virtual {walls['virtual']:.1f} s, vm {walls['vm']:.1f} s")
    return d


@pytest.fixture(scope="module")
def c_runs(vm_design):
    """The C firmware in the guest, the in-process C core and the Python core (virtual bus), all with
    one key file holding a key that is not the test key (in whitespace-split hex, as people write it)."""
    d = vm_design.parent / "c"
    d.mkdir()
    key = d / "secoc.key"
    key.write_text(" ".join(f"{b:02X}" for b in KEY) + "\n")
    runs = {"vm-c": ("vm", "c", "python"), "virtual-c": ("virtual", "c", "python"),
            "virtual-python": ("virtual", "python", "python"), "vm-cc": ("vm", "c", "c")}
    walls = {name: _sil(d / name, bus, vm_design, ctrl, key, plant)
             for name, (bus, ctrl, plant) in runs.items()}
    print("\nSIL wall: " + ", ".join(f"{k} {v:.1f} s" for k, v in walls.items()))
    return d


def _full_precision(c_runs: Path, design: Path, plant):
    """Traces (double) of the guest's C firmware run (its node results) and of the same loop with the
    Python core in this process, with the runs' key file."""
    from activebelt.sil_run import build_trace
    from hil.node_glue import NodeResult
    from hil.runner import SilRun, run_in_process

    raw = c_runs / "vm-c" / "vm_nodes"
    fw = build_trace(NodeResult.load(raw / "plant.npz"), NodeResult.load(raw / "ctrl.npz"), plant, {})
    run = SilRun("ncap56", json.loads(design.read_text()), design_path=design, key_path=c_runs / "secoc.key",
                 controller="python")
    py = build_trace(*run_in_process(run, plant=plant), plant, {})
    return fw, py


@vm
def test_vm_and_virtual_traces_are_identical(both):
    a = (both / "virtual" / "trace.csv").read_bytes()
    b = (both / "vm" / "trace.csv").read_bytes()
    ta, tb = read_trace_csv(both / "virtual" / "trace.csv"), read_trace_csv(both / "vm" / "trace.csv")
    assert len(ta["time_s"]) == 2001
    for k in ta:
        assert np.array_equal(ta[k], tb[k]), k
    assert a == b


@vm
def test_vm_and_virtual_frame_logs_are_identical(both):
    assert (both / "virtual" / "frames.log").read_bytes() == (both / "vm" / "frames.log").read_bytes()


@vm
def test_vm_run_used_real_socketcan_in_two_processes(both):
    s = json.loads((both / "vm" / "summary.json").read_text())
    assert s["bus"] == "vm" and s["mode"] == "lockstep"
    assert s["vm"]["kernel"] and s["vm"]["guest_wall_s"] > 0
    # two processes on a kernel bus: each node's own python-can counters saw the other's frames
    assert s["bus_stats"]["plant"]["rx"] >= s["frames"]["ActuatorCmd"]["rx"] + s["ticks_plant"]
    assert s["bus_stats"]["ctrl"]["rx"] >= s["frames"]["BeltEncoder"]["rx"] + s["ticks_plant"]
    sv = json.loads((both / "virtual" / "summary.json").read_text())
    assert s["controller"]["transitions"] == sv["controller"]["transitions"]


@vm
@needs_gcc
def test_c_firmware_in_guest_agrees_with_the_python_core(c_runs, vm_design, plant):
    """The C firmware closes the loop in the guest over vcan0 against the Python plant node; the
    Python core over the same (deterministic) loop gives the same estimate, force and transitions."""
    fw_csv, py_csv = (read_trace_csv(c_runs / n / "trace.csv") for n in ("vm-c", "virtual-python"))
    assert len(fw_csv["time_s"]) == len(py_csv["time_s"]) == 2001
    # at full precision (trace.csv has 9 significant digits): the guest's node results against the
    # same loop with the Python core in this process. The C core does the Python core's arithmetic
    # (tests/test_c_core.py) and the guest's plant node the host's (the traces above are identical):
    # the same bits
    fw, py = _full_precision(c_runs, vm_design, plant)
    for name, a, b in (("a_chest_est_mps2", fw.extra["a_chest_est_mps2"], py.extra["a_chest_est_mps2"]),
                       ("f_cmd_n", fw.extra["f_cmd_n"], py.extra["f_cmd_n"]),
                       ("f_belt_n", fw.f_belt_n, py.f_belt_n)):
        assert a.shape == b.shape and np.array_equal(a, b), (name, np.max(np.abs(a - b)))
    assert np.array_equal(fw.extra["state"], py.extra["state"])
    assert np.array_equal(fw_csv["state"], py_csv["state"])
    s_fw, s_py = (json.loads((c_runs / n / "summary.json").read_text()) for n in ("vm-c", "virtual-python"))
    assert s_fw["controller"]["transitions"] == s_py["controller"]["transitions"]
    assert any(t["to"] == "ACTIVE" for t in s_fw["controller"]["transitions"])  # the loop did close
    assert s_fw["controller"]["controller_impl"] == "c" and s_py["controller"]["controller_impl"] == "python"
    assert s_fw["vm"]["controller_node"] == "C firmware program"
    # the program reports the key it ran; a wrong key would have locked the actuator (no ACTIVE force)
    assert s_fw["controller"]["secoc_key"] == s_py["controller"]["secoc_key"] == "key set"
    assert s_fw["secoc_key"].startswith("key file ") and s_fw["rejected_frames"]["actuator"]["total"] == 0
    assert s_fw["rejected_frames"] == s_py["rejected_frames"]
    # two processes on the kernel bus: each side counted the other's frames on its own socket
    assert s_fw["bus_stats"]["ctrl"]["rx"] >= s_fw["frames"]["BeltEncoder"]["rx"] + s_fw["ticks_plant"]
    assert s_fw["bus_stats"]["plant"]["rx"] >= s_fw["frames"]["ActuatorCmd"]["rx"] + s_fw["ticks_plant"]
    assert s_fw["bus_stats"]["ctrl"]["errors"] == 0


@vm
@needs_gcc
def test_c_firmware_in_guest_equals_the_in_process_c_core(c_runs):
    """Same C core, same loop: the firmware's SilSync handshake and records give the in-process C run's
    trace and frame log byte for byte (every SilSync counter, tick and frame count included)."""
    for name in ("trace.csv", "frames.log"):
        assert (c_runs / "vm-c" / name).read_bytes() == (c_runs / "virtual-c" / name).read_bytes(), name


@vm
@needs_gcc
def test_both_compiled_nodes_in_guest_equal_the_in_process_c_core(c_runs):
    """The C firmware against the C plant program over the guest's vcan0 (both static programs in the
    initramfs, the key file read by the firmware and handed to the plant on its stdin): the in-process
    run with the Python plant and the C core, byte for byte (sim.codegen.c_plant's bound is 0)."""
    for name in ("trace.csv", "frames.log"):
        assert (c_runs / "vm-cc" / name).read_bytes() == (c_runs / "virtual-c" / name).read_bytes(), name
    s = json.loads((c_runs / "vm-cc" / "summary.json").read_text())
    assert s["plant_impl"] == "c" and s["vm"]["controller_node"] == "C firmware program"
    assert s["bus_stats"]["plant"]["rx"] >= s["frames"]["ActuatorCmd"]["rx"] + s["ticks_plant"]


# ------------------------------------------------------------------ cheap: no guest is booted


@pytest.fixture
def small_design(tmp_path, design_dict):
    return write_design(tmp_path / "design.json", design_dict)


def _vm_run(design_path, controller="python"):
    from hil.runner import SilRun

    return SilRun("ncap56", design={}, design_path=design_path, bus="vm", t_end_s=0.01, controller=controller)


def test_missing_compiler_fails_in_one_line_before_any_boot(small_design, tmp_path, monkeypatch):
    """No gcc on PATH (and an empty firmware cache): ``run_vm`` with the C controller raises the
    compiler's one-line InputError at once; the guest is never started."""
    import hil.vm
    from hil.runner import run_vm

    monkeypatch.setenv("ACTIVEBELT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("PATH", str(tmp_path / "empty-bin"))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(hil.vm, "run_in_vm", lambda *a, **k: pytest.fail("the guest was started"))
    with pytest.raises(InputError, match="gcc not found on PATH") as exc:
        run_vm(_vm_run(small_design, "c"), tmp_path / "out")
    assert "\n" not in str(exc.value)


@needs_gcc
def test_failing_compiler_and_ctrl_faults_fail_in_one_line(small_design, tmp_path, monkeypatch):
    from hil.runner import SilRun, run_vm
    from rt.config import load_design
    from sim.codegen import c_main

    monkeypatch.setenv("CC", "false")  # a "compiler" that fails without a word
    with pytest.raises(InputError, match="compiling the C firmware with CC=false failed: exit 1") as exc:
        c_main.build_firmware(load_design(small_design), cache=tmp_path / "cache")
    assert "\n" not in str(exc.value)
    run = SilRun("ncap56", design={}, design_path=small_design, bus="vm",
                 faults_spec="drop:rate=0.5;frame=ActuatorCmd", controller="c")
    with pytest.raises(InputError, match="injects no faults on the ctrl->plant"):
        run_vm(run, tmp_path / "out")


@needs_gcc
def test_firmware_program_is_static_and_refuses_bad_use_in_one_line(small_design, tmp_path):
    """The program links statically (the busybox guest has no libc of its own) and a missing CAN
    interface or a bad option ends it at once with one error line and exit 2, never a wait."""
    from rt.config import load_design
    from sim.codegen import c_main

    exe = c_main.build_firmware(load_design(small_design), cache=tmp_path / "cache")
    assert exe == c_main.build_firmware(load_design(small_design), cache=tmp_path / "cache")  # cached
    from hil.vm import _is_static_elf

    assert _is_static_elf(exe)
    for args in (["--iface", "abnocan0", "--out", str(tmp_path / "r.bin"), "--lockstep"],
                 ["--iface", "vcan0", "--lockstep", "--ticks", "5", "--out", "x"], ["--frobnicate"]):
        proc = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=30)
        assert proc.returncode == 2, (args, proc.stderr)
        assert proc.stderr.startswith("ab_firmware: error: "), proc.stderr
    assert not (tmp_path / "r.bin").exists()


@needs_gcc
def test_firmware_reads_key_files_as_rt_secoc_does(small_design, tmp_path):
    """``--key FILE`` in C takes and refuses what ``rt.secoc.load_key`` does (its error line, exit 2,
    never the key); no ``--key`` and a file holding the test key both run the test key, which the C
    takes from the generated constants; the SIL runner hands the program the path, not the key."""
    from hil.runner import _firmware_args
    from rt.config import load_design
    from rt.secoc import TEST_KEY, load_key
    from sim.codegen import c_main

    exe = c_main.build_firmware(load_design(small_design), cache=tmp_path / "cache")
    texts = {"test": TEST_KEY.hex(), "test-0x": "0x" + TEST_KEY.hex().upper(), "spaced": " ".join(
        f"{b:02x}" for b in KEY) + "\n", "tabs": "\t" + KEY.hex()[:10] + "\x1c\r\n" + KEY.hex()[10:],
        "odd": KEY.hex()[:-1], "short": KEY.hex()[:40], "long": KEY.hex() * 2, "empty": "", "0x only": "0x",
        "not hex": "zz" * 16, "inner 0x": KEY.hex()[:16] + "0x" + KEY.hex()[16:],
        "nul": TEST_KEY.hex() + "\0", "non-ascii": "\xe9" * 32}
    for i, (name, text) in enumerate(texts.items()):
        path = tmp_path / f"k{i}.key"
        path.write_text(text, encoding="latin-1")
        try:
            key, why = load_key(path), None
        except InputError as exc:
            key, why = None, str(exc)
        proc = subprocess.run([str(exe), "--check-key", "--key", str(path)], capture_output=True, text=True,
                              timeout=30)
        if why is not None:  # the same one line as rt.secoc's (it names the path, never the content)
            assert (proc.returncode, proc.stderr) == (2, f"ab_firmware: error: {why}\n"), name
        else:
            want = "TEST KEY (insecure)" if key == TEST_KEY else f"key file {path}"
            assert (proc.returncode, proc.stdout) == (0, f"SecOC key: {want}\n"), (name, proc.stderr)
    proc = subprocess.run([str(exe), "--check-key"], capture_output=True, text=True, timeout=30)
    assert (proc.returncode, proc.stdout) == (0, "SecOC key: TEST KEY (insecure)\n")
    for bad in (tmp_path / "none.key", tmp_path):
        proc = subprocess.run([str(exe), "--check-key", "--key", str(bad)], capture_output=True, text=True,
                              timeout=30)
        assert proc.returncode == 2 and proc.stderr.startswith("ab_firmware: error: ") and \
            proc.stderr.count("\n") == 1
    args = _firmware_args(["--bus", "socketcan:vcan0", "--key", "/k/secoc.key", "--lockstep"], "vcan0",
                          tmp_path / "ctrl.bin")
    assert args[args.index("--key") + 1] == "/k/secoc.key" and "--lockstep" in args


def test_firmware_record_reader_refuses_other_files(tmp_path):
    from sim.codegen.c_main import read_records

    bad = tmp_path / "ctrl.bin"
    bad.write_bytes(b"not a record")
    with pytest.raises(InputError, match="not a version"):
        read_records(bad)
    with pytest.raises(InputError, match="missing or unreadable"):
        read_records(tmp_path / "none.bin")
