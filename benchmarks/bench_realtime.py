"""Real time at 10 kHz: 10 s of the SIL per controller core, two node processes over ``ipc``.

The plant node and the controller node run as two processes joined by the ``ipc`` python-can
interface (``hil.ipc_bus``; this host has no vcan), each pinned to its own core at ``SCHED_FIFO``
where the host grants it, on absolute 100 us deadlines (``hil.lockstep.Pacer``). The controller node
runs the generated C step (``--controller c``: ``sim.c_firmware``, through ctypes in the node) and,
beside it, the Python core (``rt.core``). Printed per run and node: the lateness of the tick starts
(p50, p99, p99.9, max), the overruns (ticks whose work ended after the next deadline), the ticks,
the priority granted, and the host's load average before and after the run.

Goal (issue 13), for the C step in the controller node: lateness p99 <= 50 us and overruns <= 1 %
over 10 s. The figures depend on what else runs on the host: on a shared machine they are a bound of
what the rig does under that load, not of the firmware.

    python benchmarks/bench_realtime.py [--controller c|python|both] [--seconds S]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from activebelt.sil_run import run_sil
from hil.runner import SilRun
from rt.config import load_design
from sim.design.design_file import design_for, design_text
from sim.errors import InputError
from sim.firmware_side import use_controller
from sim.model.plant import DesignModel
from sim.pulses import parse_pulse

T_RUN_S = 10.0
GOAL_P99_US = 50.0
GOAL_OVERRUN_FRACTION = 0.01


def _node_line(role: str, node: dict) -> str:
    lat, n = node["lateness_us"], max(node["ticks"], 1)
    return (f"  {role:<10} lateness p50 {lat['median']:8.1f} us  p99 {lat['p99']:8.1f} us  "
            f"p99.9 {lat['p999']:8.1f} us  max {lat['max']:9.1f} us  overruns {node['overruns']:6d}/"
            f"{node['ticks']} ({100.0 * node['overruns'] / n:.2f} %)  {node['priority']}, "
            f"cores {node['affinity']}")


def run_once(controller: str, design: dict, plant, out: Path, t_run_s: float) -> dict:
    """One real-time SIL run of ``t_run_s`` with ``controller`` in the controller node; summary.json."""
    if controller == "c":
        import sim.c_firmware  # noqa: F401 (registers the C core for FirmwareSide)

        sim.c_firmware.build(load_design(design))  # compiled before the clock starts
    path = out / "design.json"
    path.write_text(design_text(design))
    run = SilRun("ncap56", design, design_path=path, mode="realtime", t_end_s=t_run_s, bus="ipc")
    with use_controller(controller):
        _trace, s = run_sil(run, out / f"run-{controller}", bus_kind="ipc", bus_text="ipc", plant_model=plant)
    return s


def report(controller: str, s: dict, t_run_s: float) -> bool:
    """Print one run's figures; True if the controller node met the goal."""
    load = s["load_avg"]
    ctrl, plant_node = s["realtime"]["ctrl"], s["realtime"]["plant"]
    frac = ctrl["overruns"] / max(ctrl["ticks"], 1)
    met = ctrl["lateness_us"]["p99"] <= GOAL_P99_US and frac <= GOAL_OVERRUN_FRACTION
    name = {"c": "C step (generated C core, ctypes)", "python": "Python core (rt.core)"}[controller]
    print(f"{name}: {t_run_s:g} s of 10 kHz real time, {s['realtime_mode']}, over ipc; "
          f"run wall {s['wall_s']:.1f} s")
    print(f"  host: {load['cpus']} cores; load average (1/5/15 min) {load['start']} at start, "
          f"{load['end']} at end (a shared machine: other work competes for the cores)")
    print(_node_line("controller", ctrl))
    print(_node_line("plant", plant_node))
    core = s["step_time_core"]
    print(f"  core step: median {core['median_us']:.1f} us, p99 {core['p99_us']:.1f} us, max "
          f"{core['max_us']:.1f} us; controller final state "
          f"{s['controller']['final_state']}, impl {s['controller'].get('controller_impl')}; bus errors "
          f"ctrl {s['bus_stats']['ctrl']['errors']}, plant {s['bus_stats']['plant']['errors']}")
    print(f"  goal (issue 13): controller lateness p99 <= {GOAL_P99_US:g} us and overruns <= "
          f"{100 * GOAL_OVERRUN_FRACTION:g} %: p99 {ctrl['lateness_us']['p99']:.1f} us, overruns "
          f"{100 * frac:.2f} % -> {'MET' if met else 'NOT MET'}")
    return met


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="both", choices=("c", "python", "both"))
    ap.add_argument("--seconds", type=float, default=T_RUN_S, help="real time per run, s")
    args = ap.parse_args(argv)
    if not args.seconds > 0:
        print("bench_realtime: error: --seconds must be > 0", file=sys.stderr)
        return 2
    plant = DesignModel()
    design = design_for(parse_pulse("ncap56"), plant=plant)
    controllers = ("c", "python") if args.controller == "both" else (args.controller,)
    print(f"bench_realtime: load average before {[round(x, 2) for x in os.getloadavg()]}, "
          f"{os.cpu_count()} cores")
    for controller in controllers:
        with tempfile.TemporaryDirectory(prefix="bench_realtime_") as tmp:
            t0 = time.monotonic()
            try:
                s = run_once(controller, design, plant, Path(tmp), args.seconds)
            except InputError as exc:
                print(f"bench_realtime: error: {controller}: {exc}", file=sys.stderr)
                return 2
            report(controller, s, args.seconds)
            print(f"  (bench wall {time.monotonic() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
