"""Real time at 10 kHz: 10 s of the SIL per controller core, two node processes over ``ipc``.

The plant node and the controller node run as two processes joined by the ``ipc`` python-can
interface (``c/c``: the C firmware program against the compiled plant, ``sil --plant c``, both speaking
ipc themselves) (``hil.ipc_bus``; this host has no vcan), each pinned to its own core at ``SCHED_FIFO``
where the host grants it, on absolute 100 us deadlines (``hil.lockstep.Pacer``). The controller node
runs the generated C step (``--controller c``: ``sim.codegen.c_firmware``, through ctypes in the node) and,
beside it, the Python core (``rt.core``). Printed per run and node: the lateness of the tick starts
(p50, p99, p99.9, max), the overruns (ticks whose work ended after the next deadline), the ticks,
the priority granted, and the host's load average before and after the run.

Goal (issue 13), for the C step in the controller node: lateness p99 <= 50 us and overruns <= 1 %
over 10 s. The figures depend on what else runs on the host: on a shared machine they are a bound of
what the rig does under that load, not of the firmware. The first lines are the host's floor on the
controller's core (``hil.host_floor``): a C loop that only waits for the same absolute deadlines, once
sleeping alone (the peer: what a plain ``clock_nanosleep`` loop gets from this host) and once as the
node programs wait (sleep, then ``hil.node_glue.PROGRAM_SPIN_NS`` of spin), with the ratio of their
p99 lateness; where even the second wakes later than the goal, no node code can meet it there.

    python benchmarks/bench_realtime.py [--controller c|python|both] [--seconds S] [--quick]

``--quick``: 0.2 s per run (and per host floor) with the shipped one design
(``rt._generated.design_tables``, ``benchmarks/quick_design.py``; made now only if those tables are
stale) instead of the ncap56 design, and the nodes at SCHED_OTHER (no SCHED_FIFO asked for, so a test
run neither needs the privilege nor takes the cores from other work), for the test that keeps the
script from going stale: its figures are then a smoke run, not a measurement.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from activebelt.sil_run import run_sil
from hil.host_floor import OVERRUN_BAND, measure
from hil.node_glue import PROGRAM_SPIN_NS
from hil.runner import SilRun
from rt.config import load_design
from rt.errors import InputError
from sim.common import cbuild
from sim.crash.pulses import parse_pulse
from sim.design.design_file import design_for
from sim.design.json_file import design_text
from sim.model.plant import DesignModel

T_RUN_S = 10.0
GOAL_P99_US = 50.0
GOAL_OVERRUN_FRACTION = 0.01

def host_floor(seconds: float, cpu: int, priority: int = 10, spin_ns: int = 0) -> dict | None:
    """Lateness of the bare wait loop (``hil.host_floor``: a sleep, then ``spin_ns`` of spin) on ``cpu``
    for ``seconds``; None without a C compiler."""
    if not cbuild.have_compiler():
        return None
    f = measure({"floor": (cpu, priority, (spin_ns, spin_ns))}, int(seconds * 10_000))["floor"]
    return {"affinity": f["pinned"], "fifo": f["fifo"], **f["lateness_us"], "overruns": f["overruns"],
            "ticks": f["ticks"]}


def _node_line(role: str, node: dict) -> str:
    lat, n = node["lateness_us"], max(node["ticks"], 1)
    return (f"  {role:<10} lateness p50 {lat['median']:8.1f} us  p99 {lat['p99']:8.1f} us  "
            f"p99.9 {lat['p999']:8.1f} us  max {lat['max']:9.1f} us  overruns {node['overruns']:6d}/"
            f"{node['ticks']} ({100.0 * node['overruns'] / n:.2f} %)  {node['priority']}, "
            f"cores {node['affinity']}, spin {node.get('spin_us', 0):g} us")


def run_once(controller: str, design: dict, plant, out: Path, t_run_s: float,
             rt_priority: int | None = None, plant_impl: str = "python") -> dict:
    """One real-time SIL run of ``t_run_s`` with ``controller`` in the controller node; summary.json.
    ``rt_priority``: the nodes' SCHED_FIFO priority (0: SCHED_OTHER; None: ``SilRun``'s default)."""
    if controller == "c":
        import sim.codegen.c_firmware  # noqa: F401 (registers the C core for FirmwareSide)

        sim.codegen.c_firmware.build(load_design(design))  # compiled before the clock starts
    path = out / "design.json"
    path.write_text(design_text(design))
    prio = {} if rt_priority is None else {"rt_priority": rt_priority}
    run = SilRun("ncap56", design, design_path=path, mode="realtime", t_end_s=t_run_s, bus="ipc",
                 controller=controller, plant=plant_impl, **prio)
    _trace, s = run_sil(run, out / f"run-{controller}", bus_kind="ipc", bus_text="ipc", plant_model=plant)
    return s


def report(controller: str, s: dict, t_run_s: float) -> bool:
    """Print one run's figures; True if the controller node met the goal."""
    load = s["load_avg"]
    ctrl, plant_node = s["realtime"]["ctrl"], s["realtime"]["plant"]
    frac = ctrl["overruns"] / max(ctrl["ticks"], 1)
    met = ctrl["lateness_us"]["p99"] <= GOAL_P99_US and frac <= GOAL_OVERRUN_FRACTION
    name = {"c": "C step (generated C core, ctypes)", "python": "Python core (rt.core)",
            "c/c": "C firmware program against the C plant program"}[controller]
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
    kept = s["realtime_kept"]
    why = "" if kept else ": " + "; ".join(s["realtime_not_kept"])
    print(f"  realtime_kept {kept} (each node's overruns within {100 * OVERRUN_BAND:g} point of the host "
          f"floor measured on its core just before the run){why}")
    print(f"  goal (issue 13): controller lateness p99 <= {GOAL_P99_US:g} us and overruns <= "
          f"{100 * GOAL_OVERRUN_FRACTION:g} %: p99 {ctrl['lateness_us']['p99']:.1f} us, overruns "
          f"{100 * frac:.2f} % -> {'MET' if met else 'NOT MET'}")
    return met


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="all", choices=("c", "python", "c/c", "all"),
                    help="c/c: the C firmware program against the C plant program (sil --plant c)")
    ap.add_argument("--seconds", type=float, default=T_RUN_S, help="real time per run, s")
    ap.add_argument("--quick", action="store_true",
                    help="0.2 s per run, the shipped one design (a smoke run, not a measurement)")
    args = ap.parse_args(argv)
    if args.quick:
        args.seconds = 0.2
    if not args.seconds > 0:
        print("bench_realtime: error: --seconds must be > 0", file=sys.stderr)
        return 2
    plant = DesignModel()
    if args.quick:
        from quick_design import quick_one_design

        design, source = quick_one_design(plant)
        print(f"bench_realtime: --quick (a smoke run, not a measurement): design {source}")
    else:
        design = design_for(parse_pulse("ncap56"), plant=plant)
    controllers = ("c/c", "c", "python") if args.controller == "all" else (args.controller,)
    print(f"bench_realtime: load average before {[round(x, 2) for x in os.getloadavg()]}, "
          f"{os.cpu_count()} cores")
    cpu = min(1, (os.cpu_count() or 1) - 1)  # the controller node's core
    prio = 0 if args.quick else 10  # the nodes' priority
    floors = {spin: host_floor(args.seconds, cpu, prio, spin) for spin in (0, PROGRAM_SPIN_NS)}
    if floors[0] is None:
        print("host floor: no C compiler, not measured")
    for spin, fl in floors.items() if floors[0] is not None else ():
        how = "only sleeps" if spin == 0 else f"sleeps, then spins the last {spin / 1e3:g} us (as programs)"
        print(f"host floor (a C loop that {how} to absolute 100 us deadlines, core {cpu}, "
              f"{'SCHED_FIFO 10' if fl['fifo'] else 'SCHED_OTHER'}): lateness p50 {fl['median']:.1f} us  "
              f"p99 {fl['p99']:.1f} us  p99.9 {fl['p999']:.1f} us  max {fl['max']:.1f} us  woke after the "
              f"next deadline {fl['overruns']}/{fl['ticks']} ({100.0 * fl['overruns'] / fl['ticks']:.2f} %)")
    if floors[0] is not None:
        a, b = floors[0]["p99"], floors[PROGRAM_SPIN_NS]["p99"]
        print(f"  p99 lateness, sleep only / with the spin: {a / max(b, 1e-3):.1f}x; no node waiting that "
              f"way on this host can do better than the second line")
    for controller in controllers:
        with tempfile.TemporaryDirectory(prefix="bench_realtime_") as tmp:
            t0 = time.monotonic()
            try:
                ctrl, plant_impl = ("c", "c") if controller == "c/c" else (controller, "python")
                s = run_once(ctrl, design, plant, Path(tmp), args.seconds, 0 if args.quick else None,
                             plant_impl)
            except InputError as exc:
                print(f"bench_realtime: error: {controller}: {exc}", file=sys.stderr)
                return 2
            report(controller, s, args.seconds)
            print(f"  (bench wall {time.monotonic() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
