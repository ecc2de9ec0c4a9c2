"""What SecOC costs the firmware step: ``Core.step`` with authentication against the same core without.

"Without" is the firmware of the revision before SecOC (the first parent of the first commit whose frame
tables are secured, exported with ``git archive``; override with ``--base-rev``): 8-byte unsigned
frames, no verification, no signature. "With" is this tree's: 12-byte frames, the four secured rx
streams verified (HMAC-SHA-256), ActuatorCmd signed. Both run the same design (the 28-state synthetic
design of tests/designs.py, as benchmarks/bench_budget.py), in ACTIVE (triggered at tick 0, the full
step: observer, reference, controller), on the DBC's schedule of frames as ``hil.budget``'s plant sends
them (BeltEncoder every 2 ticks, CrashSensor every 10, ActuatorStatus every 10 at phase 5, PreCrash
every 100), built and signed before the timed loop; only ``core.step`` is timed.

Each variant runs in its own process, alternately, ``--rounds`` times (default 3), so a change of
machine load hits both. Prints median and p99 of each, the ratio of medians (goal: authentication
adds <= 50 % to the step's median) and the load average. Not a test. ``--steps N`` per round.

``--quick``: one round of 2,000 steps of this tree's core only (no base revision, so no git and no
ratio), for the test that keeps the script from going stale (its figures are then a smoke run, not a
measurement).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL_RATIO = 1.5


def _child(steps: int, design_path: str) -> None:
    """Time ``core.step`` of the ``rt`` first on sys.path; print JSON {"times_ns": [...], ...}."""
    import numpy as np

    from rt._generated.frames import FRAMES
    from rt.codec import FrameCodec
    from rt.core import Core, RxBatch, TxBatch

    secured = any(f.get("secured") for f in FRAMES)
    auth = None
    if secured:
        from rt.secoc import TEST_KEY, Authenticator, secured_data_ids

        auth = Authenticator(TEST_KEY, secured_data_ids(FRAMES))
    design = json.loads(Path(design_path).read_text())
    core = Core(timing_samples=16)
    core.configure(design)
    plant = FrameCodec()
    idx = {n: plant.names.index(n) for n in ("BeltEncoder", "CrashSensor", "ActuatorStatus", "PreCrash")}
    buf = bytearray(64)

    def frame(name, values, k):
        i = idx[name]
        v = np.zeros(plant.n_signals(i))
        names = plant.signal_names(i)
        for key, x in values.items():
            v[names.index(key)] = x
        plant.encode(i, v, buf)
        fid = plant.frame_id(i)
        if auth is not None and auth.secured(fid):
            auth.sign(fid, buf, k)
        return fid, bytes(buf[:plant.length(i)])

    ts = 1e-4
    x_amp, a_peak = 0.025, 200.0
    frames = []
    for k in range(steps):
        t = (k % 2000) * ts
        out = []
        if k % 2 == 0:
            out.append(frame("BeltEncoder", {"x_belt_m": x_amp * math.sin(30.0 * t)}, k))
        if k % 10 == 0:
            a = -a_peak * math.sin(math.pi * t / 0.1) if t < 0.1 else 0.0
            out.append(frame("CrashSensor", {"a_veh_mps2": a}, k))
        if k % 10 == 5:
            out.append(frame("ActuatorStatus", {"f_meas_n": 2000.0, "ActuatorStatus_Mode": 2}, k))
        if k % 100 == 0:
            out.append(frame("PreCrash", {"PreCrash_Status": 1 if t < 0.005 else 0,
                                          "v_close_mps": 15.0 if t < 0.005 else 0.0,
                                          "v_close_sigma_mps": 0.5 if t < 0.005 else 0.0}, k))
        frames.append(out)
    rx, tx = RxBatch(16), TxBatch(8)
    core.activate(0)
    core.trigger(0)
    times = np.zeros(steps, dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(steps):
        for fid, data in frames[k]:
            rx.push(fid, data, len(data))
        t0 = clock()
        core.step(k, rx, tx)
        times[k] = clock() - t0
    print(json.dumps({"times_ns": times.tolist(), "secured": secured, "state": int(core.state),
                      "faults_seen": int(core.faults_seen),
                      "auth_rejected": int(getattr(core, "auth_rejected", 0)),
                      "rx_e2e_errors": int(core.rx_e2e_errors)}))


def _export_base(rev: str, dest: Path) -> None:
    """``rt/`` of revision ``rev`` into ``dest`` (git archive: reads the repository, changes nothing)."""
    blob = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev, "rt"],
                          check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(blob)) as tar:
        tar.extractall(dest, filter="data")


def _base_rev() -> str:
    """The first parent of the first commit, on this branch's first-parent history, whose frame tables
    are secured: the same code without SecOC (and the design schema of its time)."""
    cmd = ["git", "-C", str(ROOT), "log", "--first-parent", "--reverse", "--format=%H", "--",
           "rt/_generated/frames.py"]
    revs = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.split()
    for rev in revs:
        tables = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:rt/_generated/frames.py"],
                                capture_output=True, text=True).stdout
        if "'secured': True" in tables:
            return rev + "^1"
    raise SystemExit("bench_secoc: no commit secures the frame tables; pass --base-rev")


def _run(root: Path, steps: int, design: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root))
    cmd = [sys.executable, __file__, "--child", "--steps", str(steps), "--design", str(design)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env, cwd=str(root)).stdout
    return json.loads(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--base-rev", default=None, help="revision without SecOC (default: before rt/secoc.py)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--design", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true",
                    help="1 x 2,000 steps, this tree only, no base revision (a smoke run, not a measurement)")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.rounds = 2_000, 1
    if args.child:
        _child(args.steps, args.design)
        return 0
    import numpy as np

    sys.path[:0] = [str(ROOT / "tests"), str(ROOT)]
    from designs import make_design

    rev = None if args.quick else args.base_rev or _base_rev()
    with tempfile.TemporaryDirectory(prefix="bench_secoc_") as tmp:
        tmp = Path(tmp)
        base = tmp / "base"
        if rev is not None:
            _export_base(rev, base)
        design = tmp / "design.json"
        design.write_text(json.dumps(make_design(14)))
        load0 = os.getloadavg()
        variants = (("without (base)", base), ("with SecOC", ROOT))[rev is None:]
        runs = {"with SecOC": [], **({} if rev is None else {"without (base)": []})}
        info = {}
        for _ in range(args.rounds):
            for label, root in variants:
                r = _run(root, args.steps, design)
                runs[label].append(np.array(r["times_ns"][args.steps // 10:]) / 1e3)  # warm-up cut
                info[label] = r
        load1 = os.getloadavg()
    print(f"Core.step, 28-state design, ACTIVE, {args.rounds} x {args.steps} steps per variant "
          f"(first 10 % of each round dropped), "
          + (f"base revision {rev}" if rev is not None else "no base revision (--quick)"))
    stats = {}
    for label, parts in runs.items():
        t = np.concatenate(parts)
        stats[label] = (float(np.median(t)), float(np.percentile(t, 99)))
        r = info[label]
        print(f"  {label:15s} median {stats[label][0]:7.2f} us  p99 {stats[label][1]:7.2f} us  "
              f"(secured frames {r['secured']}, state {r['state']}, faults seen {r['faults_seen']}, "
              f"auth rejected {r['auth_rejected']}, e2e errors {r['rx_e2e_errors']})")
    if rev is None:
        print("  ratio with / without: not measured (--quick times this tree's core only)")
    else:
        ratio = stats["with SecOC"][0] / stats["without (base)"][0]
        ratio99 = stats["with SecOC"][1] / stats["without (base)"][1]
        print(f"  ratio with / without: median {ratio:.3f} (goal <= {GOAL_RATIO}), p99 {ratio99:.3f}"
              f"  -> {'met' if ratio <= GOAL_RATIO else 'MISSED'}")
    print(f"  load average (1, 5, 15 min): before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, "
          f"after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
