"""Lock-step SIL over the real kernel vcan0 of the QEMU guest, two processes (``--bus vm``), against
the same run over python-can's virtual bus: the traces and the frame logs must be IDENTICAL.

One guest boot, the full 0.2 s ncap56 run (2001 ticks; about a minute under TCG). Runs on CI; set
ACTIVEBELT_SKIP_VM=1 to skip. Both runs go through ``activebelt sil`` with OpenBLAS pinned to its
AVX2 kernels (as ``hil.runner`` pins them in the guest): its kernel choice depends on the CPU, and
identical traces need identical rounding.
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sim.design.design_file import design_for, write_design
from sim.pulses import parse_pulse
from sim.trace import read_trace_csv

pytestmark = pytest.mark.vm
REPO = Path(__file__).resolve().parents[1]


def _sil(out: Path, bus: str, design: Path) -> float:
    env = dict(os.environ, OPENBLAS_CORETYPE="Haswell")
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "activebelt", "sil", "--pulse", "ncap56", "--bus", bus,
                           "--design", str(design), "--out", str(out)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return time.monotonic() - t0


@pytest.fixture(scope="module")
def both(tmp_path_factory, plant):
    if os.environ.get("ACTIVEBELT_SKIP_VM") == "1":
        pytest.skip("ACTIVEBELT_SKIP_VM=1")
    d = tmp_path_factory.mktemp("sil_vm")
    design = write_design(d / "design.json", design_for(parse_pulse("ncap56"), plant=plant))
    walls = {bus: _sil(d / bus, bus, design) for bus in ("virtual", "vm")}
    print(f"\nSIL wall: virtual {walls['virtual']:.1f} s, vm {walls['vm']:.1f} s")
    return d


def test_vm_and_virtual_traces_are_identical(both):
    a = (both / "virtual" / "trace.csv").read_bytes()
    b = (both / "vm" / "trace.csv").read_bytes()
    ta, tb = read_trace_csv(both / "virtual" / "trace.csv"), read_trace_csv(both / "vm" / "trace.csv")
    assert len(ta["time_s"]) == 2001
    for k in ta:
        assert np.array_equal(ta[k], tb[k]), k
    assert a == b


def test_vm_and_virtual_frame_logs_are_identical(both):
    assert (both / "virtual" / "frames.log").read_bytes() == (both / "vm" / "frames.log").read_bytes()


def test_vm_run_used_real_socketcan_in_two_processes(both):
    s = json.loads((both / "vm" / "summary.json").read_text())
    assert s["bus"] == "vm" and s["mode"] == "lockstep"
    assert s["vm"]["kernel"] and s["vm"]["guest_wall_s"] > 0
    # two processes on a kernel bus: each node's own python-can counters saw the other's frames
    assert s["bus_stats"]["plant"]["rx"] >= s["frames"]["ActuatorCmd"]["rx"] + s["ticks_plant"]
    assert s["bus_stats"]["ctrl"]["rx"] >= s["frames"]["BeltEncoder"]["rx"] + s["ticks_plant"]
    sv = json.loads((both / "virtual" / "summary.json").read_text())
    assert s["controller"]["transitions"] == sv["controller"]["transitions"]
