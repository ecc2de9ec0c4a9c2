"""Time per step of the generated C core (``sim.codegen.c_firmware.CCore``: ctypes call included) against the
Python core (``rt.core.Core``), in process, on the 28-state synthetic design (tests/designs.py) with
the on-line reference: frames on the DBC schedule, episodes of STANDBY then a triggered crash (a
half-sine a_veh, the plan re-planning), as a controller node sees them. SecOC is on in both cores
(``rt.secoc.TEST_KEY``): every secured frame is verified (HMAC-SHA-256; the C's through OpenSSL
libcrypto) and every ActuatorCmd signed; the frames are signed once beforehand with the tick they are
sent at, so the cores time only their own work.

Prints, per core, the median, p99 and p99.9 of the core step (each core's own timer, around the whole
step) and of the node cycle (``FirmwareSide.cycle``: pushes, step, tx bytes), with the machine's load
before and after. Runs a few seconds. Not a test (no wall-clock thresholds in tests). ``--quick``: 2
episodes instead of 20, for the test that keeps the script from going stale (its figures are then a
smoke run, not a measurement).
"""

import argparse
import gc
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1] / "tests"), str(Path(__file__).resolve().parents[1])]

from designs import make_design  # noqa: E402

from rt._generated.frames import FRAMES  # noqa: E402
from rt.enums import PRECRASH_VALID  # noqa: E402
from rt.timing import summarize  # noqa: E402
from sim.codegen import c_firmware  # noqa: E402, F401 (registers the C core)
from sim.devices.sensors import FRAME_CYCLE_TICKS  # noqa: E402
from sim.loop.firmware_side import CONTROLLERS, FirmwareSide  # noqa: E402
from sim.loop.plant_side import PlantFrames  # noqa: E402

N_MASS = 14  # 28 states
EPISODE_TICKS, EPISODES, TRIGGER_AT = 1500, 20, 200


def frames_per_tick(design, episodes: int = EPISODES) -> list[list[tuple[int, bytes]]]:
    """The run's plant frames, per tick, signed at that tick (encoded once, so both cores time only
    their own work); every episode the same physics."""
    pf = PlantFrames()
    out = []
    for tick in range(EPISODE_TICKS * episodes):
        k = tick % EPISODE_TICKS
        pf.tick = tick  # the freshness value the plant signs with
        t = max(k - TRIGGER_AT, 0) * design.ts_s
        a = -300.0 * math.sin(math.pi * t / 0.08) if 0.0 < t < 0.08 else 0.0
        fr = []
        if k % design.sensors.encoder_period_ticks == 0:
            fr.append(pf.encoder(round(0.002 * math.sin(k / 60.0) / 1e-5) * 1e-5))
        if k % design.sensors.accel_period_ticks == 0:
            fr.append(pf.accel(a))
        if k % FRAME_CYCLE_TICKS["ActuatorStatus"] == 0:
            fr.append(pf.status(800.0, 2, 0))
        if k % FRAME_CYCLE_TICKS["PreCrash"] == 0:
            fr.append(pf.precrash(PRECRASH_VALID, 15.0, 0.5))
        out.append(fr)
    return out


def run(controller: str, design, frames, episodes: int = EPISODES) -> dict:
    fw = FirmwareSide(design, budget_ns=10**9, record_ticks=EPISODE_TICKS * episodes, controller=controller)
    core = fw.core
    steps = []
    gc.collect()
    gc.disable()
    try:
        tick = 0
        for _ in range(episodes):
            core.deactivate()
            core.activate(tick)
            for k in range(EPISODE_TICKS):
                if k == TRIGGER_AT:
                    core.trigger(tick)
                fw.cycle(tick, frames[tick])
                tick += 1
            steps.append(core.timer.samples())
    finally:
        gc.enable()
    st = summarize(np.concatenate(steps))
    cy = summarize(fw.records()["t_step_ns"])
    us = lambda s: {k: round(s[f"{k}_ns"] / 1e3, 2) for k in ("median", "p99", "p999")}  # noqa: E731
    counters = fw.counters()
    if counters["auth_rejected"]:
        raise RuntimeError(f"{controller} core rejected genuine frames: {counters['auth_rejected_by']}")
    return {"controller": controller, "steps": st["n"], "core_step_us": us(st), "node_cycle_us": us(cy),
            "active_ticks": int((fw.records()["state"] == 2).sum())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 episodes (a smoke run, not a measurement)")
    episodes = 2 if ap.parse_args(argv).quick else EPISODES
    from rt.config import load_design

    design = load_design(make_design(N_MASS, "online"))
    frames = frames_per_tick(design, episodes)
    secured = {f["frame_id"] for f in FRAMES if f.get("secured")}
    cmd = next(f for f in FRAMES if f["name"] == "ActuatorCmd")
    macs = (sum(fid in secured for fr in frames for fid, _ in fr) / len(frames)
            + (1.0 / cmd["cycle_ticks"] if cmd.get("secured") else 0.0))
    FirmwareSide(design, controller="c")  # build (or load) the C core before timing
    load0 = os.getloadavg()
    t0 = time.monotonic()
    res = [run(c, design, frames, episodes) for c in CONTROLLERS]
    load1 = os.getloadavg()
    py, c = res
    ratio = {k: round(py["core_step_us"][k] / c["core_step_us"][k], 1) for k in py["core_step_us"]}
    load = {"start": [round(x, 2) for x in load0], "end": [round(x, 2) for x in load1]}
    print(json.dumps({"bench": "c_core", "design": f"synthetic, {design.nx} states, on-line reference",
                      "secoc": "on, TEST KEY (insecure)", "macs_per_step": round(macs, 3),
                      "results": res, "python_over_c_core_step": ratio, "load_avg_1_5_15": load,
                      "cpus": os.cpu_count(), "wall_s": round(time.monotonic() - t0, 2)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
