"""Main of one SIL node process (``python -m hil.plant_node`` / ``python -m hil.controller_node``).

The node runs its pure per-tick object behind a bus: lock-step through the SilSync handshake, or
on its own absolute deadlines (real time, or against hardware). It writes ``<out>/<role>.npz``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import can

from hil import lockstep as ls
from hil.bus import SPEC_HELP, open_bus, parse_bus_spec
from hil.faults import actuator_fault_tick, parse_faults
from hil.node_glue import (
    FIFO_SPIN_NS,
    LOCKSTEP_TIMEOUT_S,
    RT_PRIORITY,
    CtrlBusSide,
    PlantBusSide,
    budget_ns,
    ctrl_lockstep,
    fifo_granted,
    leave_realtime,
    plant_lockstep,
    realtime_host,
    realtime_loop,
    write_frames,
)
from rt.config import load_design_or_set
from rt.errors import InputError
from rt.secoc import TEST_KEY, load_key
from sim.loop.firmware_side import CONTROLLERS, FirmwareSide, key_label

T_IMPORT = time.monotonic()  # for the wall-time report


def add_node_arguments(ap: argparse.ArgumentParser, *, plant: bool) -> None:
    """Command-line options of ``python -m hil.plant_node`` / ``hil.controller_node``."""
    ap.add_argument("--bus", required=True, help=SPEC_HELP)
    ap.add_argument("--design", required=True, help="design.json")
    if plant:
        ap.add_argument("--pulse", default="ncap56")
        ap.add_argument("--t-end-s", type=float, default=None, help="pulse window end (s)")
        ap.add_argument("--precrash", default="on", metavar="off|on[:key=value,...]",
                        help="the pre-crash sensor (PreCrash frame, sim/devices/precrash.py; default on)")
        ap.add_argument("--occupant", default="h3-50m", help="who sits in the plant (sim/model/occupants.py)")
    else:
        ap.add_argument("--ticks", type=int, default=None,
                        help="real time: ticks to run (default: until interrupted)")
    if not plant:
        ap.add_argument("--controller", default="python", choices=CONTROLLERS,
                        help="the core: rt's Python core or the generated C core (default python)")
    ap.add_argument("--faults", default="", help="fault spec (hil/faults.py) for this node's outgoing link")
    ap.add_argument("--key", default=None, metavar="FILE",
                    help="SecOC key file (32 or 64 hex digits); default: the published TEST KEY (insecure)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--lockstep", action="store_true", help="SilSync handshake with the peer node")
    ap.add_argument("--start-ns", type=int, default=None,
                    help="real time: CLOCK_MONOTONIC ns of tick 0 (default: now + 0.1 s)")
    ap.add_argument("--phase-us", type=float, default=0.0, help="real time: offset of this node's ticks (us)")
    ap.add_argument("--cpu", type=int, default=None, help="real time: the core to pin this process to")
    ap.add_argument("--rt-priority", type=int, default=RT_PRIORITY,
                    help="real time: SCHED_FIFO priority to ask for, 1..99 (0: stay SCHED_OTHER)")
    ap.add_argument("--spin-us", type=float, default=None,
                    help="real time: busy-wait the last US before each deadline (default: "
                         f"{FIFO_SPIN_NS / 1e3:g} under SCHED_FIFO, else {ls.SPIN_NS / 1e3:g})")
    ap.add_argument("--timeout-s", type=float, default=LOCKSTEP_TIMEOUT_S)
    ap.add_argument("--out", required=True, help="folder for the node's .npz (and frames.log)")


def run_node_process(role: str, args) -> int:
    """Main of one node process; writes ``<out>/<role>.npz``. Errors -> one line, exit 2."""
    try:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        design = load_design_or_set(args.design)
        key = TEST_KEY if args.key is None else load_key(args.key)  # the path came, never the key
        faults = parse_faults(args.faults)
        spec = parse_bus_spec(args.bus)
        if spec.kind in ("vm", "virtual"):
            raise InputError(f"--bus {args.bus}: a node process needs a shared bus "
                             "(socketcan, ipc, pcan, ...)")
        if not 0 <= args.rt_priority <= 99:
            raise InputError(f"--rt-priority {args.rt_priority}: expected 0..99")
        if args.spin_us is not None and not 0 <= args.spin_us < ls.TICK_NS / 1e3:
            raise InputError(f"--spin-us {args.spin_us:g}: expected 0 to under a tick "
                             f"({ls.TICK_NS / 1e3:g} us)")
        if role == "plant":
            from sim.crash.pulses import parse_pulse
            from sim.devices.precrash import parse_precrash

            pulse = parse_pulse(args.pulse)  # bad input fails here, before the bus opens
            if args.t_end_s is not None:
                pulse = pulse.with_duration(args.t_end_s)
            precrash = parse_precrash(args.precrash)
            from sim.model.plant import occupant_model

            model = occupant_model(args.occupant)
        else:  # the core (and the C core's build) before the bus: a bad compiler is a one-line error
            controller = args.controller
            if controller == "c":
                import sim.codegen.c_firmware  # noqa: F401 (registers the C core for FirmwareSide)
            firmware = FirmwareSide(design, budget_ns=budget_ns(not args.lockstep), controller=controller,
                                    key=key)
        bus = open_bus(spec)
    except (InputError, ValueError, OSError) as exc:
        print(f"{role} node: error: {exc}", file=sys.stderr)
        return 2
    side = pacer = host = None
    try:
        port = ls.BusPort(bus)
        realtime = not args.lockstep
        if role == "plant":
            from sim.loop.plant_side import PlantSide  # the model: only the plant process pays for it

            plant = PlantSide(pulse, design, plant=model, seed=args.seed,
                              fault_from_tick=actuator_fault_tick(faults), precrash=precrash, key=key)
            side = PlantBusSide(plant, port, ls.make_link(faults, "plant->ctrl", args.seed, key))
            n = side.node.n_ticks
        else:
            side = CtrlBusSide(firmware, port, ls.make_link(faults, "ctrl->plant", args.seed, key))
            n = args.ticks
        pacer = None
        t_loop = time.monotonic()
        if not realtime:
            (plant_lockstep if role == "plant" else ctrl_lockstep)(side, args.timeout_s)
        else:
            start = args.start_ns if args.start_ns is not None else time.monotonic_ns() + 100_000_000
            pacer = ls.Pacer(start + int(args.phase_us * 1e3), n if n is not None else 1 << 20)
            host = realtime_host(args.cpu, args.rt_priority)  # configured: now the schedule
            if args.spin_us is not None:
                pacer.spin_ns = int(round(args.spin_us * 1e3))
            elif fifo_granted(host):
                pacer.spin_ns = FIFO_SPIN_NS
            host["spin_us"] = pacer.spin_ns / 1e3
            try:
                realtime_loop(side, pacer, n)
            finally:
                leave_realtime()
        res = side.result(pacer)
        if host is not None:
            res.info["host"] = host
        res.info["loop_wall_s"] = round(time.monotonic() - t_loop, 3)
        res.info["process_wall_s"] = round(time.monotonic() - T_IMPORT, 3)
        res.save(out / f"{role}.npz")
        if role == "ctrl" and not args.lockstep:
            # a stand-alone controller keeps its own log
            write_frames(side.record.rows, out / "frames", key_label=key_label(key, args.key))
    except ls.LockstepError as exc:
        print(f"{role} node: lock-step error: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        if side is not None:
            side.result(pacer).save(out / f"{role}.npz")
    except can.CanError as exc:
        print(f"{role} node: bus error: {exc}", file=sys.stderr)
        return 4
    finally:
        bus.shutdown()
    return 0


def main(role: str, argv: list[str] | None = None) -> int:
    """Parse the options of the ``role`` node ("plant" or "ctrl") and run it."""
    prog = "python -m hil.plant_node" if role == "plant" else "python -m hil.controller_node"
    what = "plant" if role == "plant" else "controller"
    ap = argparse.ArgumentParser(prog=prog, description=f"The SIL {what} node on a CAN bus.")
    add_node_arguments(ap, plant=role == "plant")
    return run_node_process(role, ap.parse_args(argv))
