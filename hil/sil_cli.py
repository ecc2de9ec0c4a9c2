"""``activebelt sil``: one SIL crash run -> summary.json, trace.csv, frames.log/.blf, plot.png.

The trace has the columns of ``activebelt simulate --restraint controlled`` (``sim.closed_loop``):
the plant node's truth (rows 0..n at t_k) and the controller node's values of its step k
(estimate, reference, command, state), taken from the nodes' side files, never from CAN frames.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hil import lockstep as ls
from hil.runner import NodeResult, SilRun, merged_rows, run_in_process, run_processes, run_vm, write_frames
from rt.codec import E2E_ERROR_CRC, E2E_ERROR_LENGTH, E2E_OK_SOME_LOST, E2E_REPEATED, E2E_WRONG_SEQUENCE
from rt.state_machine import STATE_NAMES, fault_names
from sim.errors import InputError


def build_trace(plant: NodeResult, ctrl: NodeResult, plant_model, meta: dict):
    """The run's Trace: truth from the plant node, controller columns from the controller node.

    The chest acceleration of row k+1 is that of the state at t_k+1 under the force F_k the
    plant held and a_veh(t_k+1), exactly as ``sim.closed_loop`` computes it.
    """
    from sim.simulate import make_trace

    p = plant.arrays
    xs, fb, a, t = p["states"], p["f_belt_n"], p["a_veh_mps2"], p["time_s"]
    eq = plant_model.equilibrium()
    n = len(t)
    ach = np.zeros(n)
    ach[0] = plant_model.chest_accel(eq.x, plant_model.xdot(eq.x, eq.f_belt_n, float(a[0])), float(a[0]))
    for k in range(1, n):
        ach[k] = plant_model.chest_accel(xs[k], plant_model.xdot(xs[k], fb[k], float(a[k])), float(a[k]))
    tr = make_trace(plant_model, t, a, xs, ach, fb, meta=meta)
    c = ctrl.arrays
    cols = {"a_chest_est_mps2": "ctrl_a_chest_est_mps2", "a_ref_mps2": "ctrl_a_ref_mps2",
            "f_cmd_n": "ctrl_f_cmd_n", "state": "ctrl_state", "deflection_est_m": "ctrl_deflection_est_m"}
    ticks = c["ctrl_tick"]
    ok = (ticks >= 0) & (ticks < n)  # a real-time controller may have run other ticks
    for name, key in cols.items():
        col = np.zeros(n)
        col[ticks[ok]] = c[key][ok]
        tr.extra[name] = col
    return tr


def transitions(ticks: np.ndarray, states: np.ndarray) -> list[dict]:
    """State changes of the controller: [{tick, from, to}] (tick = the step that changed it)."""
    out = []
    for i in np.flatnonzero(np.diff(states)) + 1:
        out.append({"tick": int(ticks[i]), "from": STATE_NAMES[int(states[i - 1])],
                    "to": STATE_NAMES[int(states[i])]})
    return out


def frame_counters(rows) -> dict:
    """Per frame name: tx (produced by the sender), rx (received), lost, and the E2E statuses the
    receiver's check gives (a fresh codec over the received frames in order: the same sequence of
    decodes as the node's own codec)."""
    from rt.codec import FrameCodec

    codecs = {ls.PLANT_RX: FrameCodec(), ls.CTRL_RX: FrameCodec()}
    out: dict[str, dict] = {}
    vals = np.zeros(16)
    for _tick, ch, fid, data in rows:
        codec = codecs[ls.PLANT_RX]
        idx = codec.index_of(fid)
        name = codec.frame_name(idx) if idx >= 0 else f"0x{fid:03X}"
        c = out.setdefault(name, {"tx": 0, "rx": 0, "lost": 0, "crc_errors": 0, "sequence_errors": 0,
                                  "repeated": 0, "some_lost": 0, "length_errors": 0})
        if ch in (ls.PLANT_TX, ls.CTRL_TX):
            c["tx"] += 1
            continue
        c["rx"] += 1
        if fid in ls.SYNC_IDS:
            continue
        st = codecs[ch].decode(fid, data, len(data), vals)
        key = {E2E_ERROR_CRC: "crc_errors", E2E_WRONG_SEQUENCE: "sequence_errors", E2E_REPEATED: "repeated",
               E2E_OK_SOME_LOST: "some_lost", E2E_ERROR_LENGTH: "length_errors"}.get(st)
        if key:
            c[key] += 1
    for c in out.values():
        c["lost"] = max(c["tx"] - c["rx"], 0)
    return out


def _ns_figures(samples: np.ndarray) -> dict:
    s = np.asarray(samples, dtype=np.float64)
    if s.size == 0:
        return {"n": 0, "median_us": 0.0, "p99_us": 0.0, "max_us": 0.0}
    p50, p99 = np.percentile(s, [50.0, 99.0])
    return {"n": int(s.size), "median_us": p50 / 1e3, "p99_us": p99 / 1e3, "max_us": float(s.max()) / 1e3}


def sil_summary(run: SilRun, plant: NodeResult, ctrl: NodeResult, rows, bus: str) -> dict:
    """The SIL-specific part of summary.json (added to ``run_summary``'s figures)."""
    c = ctrl.arrays
    states, ticks = c["ctrl_state"], c["ctrl_tick"]
    faults_seen = int(ctrl.info["core"]["faults_seen"])
    s = {
        "bus": bus,
        "mode": run.mode,
        "faults_spec": run.faults_spec,
        "seed": run.seed,
        "ticks_plant": int(len(plant.arrays["time_s"])),
        "ticks_controller": int(len(ticks)),
        "frames": frame_counters(rows),
        "fault_counters": {"plant->ctrl": plant.info["link"], "ctrl->plant": ctrl.info["link"],
                           "delayed_undelivered": (plant.info["pending_delayed"]
                                                   + ctrl.info["pending_delayed"])},
        "actuator_commands_rx": plant.info["cmd_rx"],
        # sensor values the plant had to saturate at the DBC signal range (the CAN frame cannot
        # carry them; non-zero means the SIL and the float loop see different measurements)
        "plant_clamped_encodes": plant.info["clamped_encodes"],
        "plant_failed_at_tick": plant.info["failed_at"],
        "controller": {
            "final_state": STATE_NAMES[int(states[-1])] if len(states) else "INIT",
            "transitions": transitions(ticks, states),
            "faults_seen": fault_names(faults_seen),
            "final_faults": fault_names(int(c["ctrl_faults"][-1])) if len(states) else [],
            **{k: v for k, v in ctrl.info["core"].items() if k != "faults_seen"},
        },
        "bus_stats": {"plant": plant.info["bus_stats"], "ctrl": ctrl.info["bus_stats"]},
        "step_time_cycle": _ns_figures(c["ctrl_t_step_ns"]),
        "step_time_core": _ns_figures(c["core_step_ns"]),
        "step_time_receive": _ns_figures(c["ctrl_t_rx_ns"]),
        "step_time_send": _ns_figures(c["ctrl_t_tx_ns"]),
    }
    if run.mode == "realtime":
        # one thread (virtual) has one schedule; two processes have one each
        s["lateness"] = ctrl.info.get("pacer")
        if plant.info.get("pacer") is not None:
            s["lateness_plant"] = plant.info["pacer"]
    return s


def execute(run: SilRun, out: Path, *, bus_kind: str, bus_text: str) -> tuple[NodeResult, NodeResult, dict]:
    """Run the SIL over the resolved bus; returns (plant, ctrl, extra summary entries)."""
    if bus_kind == "virtual":
        plant, ctrl = run_in_process(run)
        return plant, ctrl, {}
    if bus_kind == "vm":
        if run.mode != "lockstep":
            raise InputError("--bus vm runs lock-step only: timing inside an emulated guest means nothing")
        plant, ctrl, info = run_vm(run, out)
        return plant, ctrl, {"vm": info}
    plant, ctrl = run_processes(run, out / "nodes", bus_text)
    return plant, ctrl, {}


def run_sil(run: SilRun, out: Path, *, bus_kind: str, bus_text: str, plant_model=None) -> tuple[object, dict]:
    """One SIL run to files in ``out``: summary.json, trace.csv, frames.log/.blf, plot.png, design.json.

    Returns (trace, summary).
    """
    import time

    from hil.cli import run_summary, write_run
    from sim.model.plant import DesignModel

    plant_model = plant_model if plant_model is not None else DesignModel()
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "design.json").exists():  # the run's files say which design ran
        (out / "design.json").write_text(json.dumps(run.design, indent=1, sort_keys=True) + "\n")
    t0 = time.monotonic()
    plant, ctrl, extra = execute(run, out, bus_kind=bus_kind, bus_text=bus_text)
    wall = time.monotonic() - t0
    rows = merged_rows(plant, ctrl)
    write_frames(rows, out / "frames")
    pulse = run.pulse()
    meta = {"model": "nonlinear", "restraint": "controlled", "pulse": pulse.name,
            "design_hash": run.design.get("hash", ""), "seed": run.seed}
    trace = build_trace(plant, ctrl, plant_model, meta)
    summary = run_summary(trace, pulse)
    summary.update(sil_summary(run, plant, ctrl, rows, bus_text))
    summary.update(extra)
    summary["wall_s"] = round(wall, 3)
    write_run(out, trace, summary, plant=plant_model, title=f"SIL {run.mode} over {bus_text}")
    return trace, summary


def cmd_sil(args) -> int:
    """The ``activebelt sil`` subcommand (arguments in ``hil.cli.build_parser``)."""
    from hil.bus import parse_bus_spec
    from sim.design.design_file import design_for, write_design
    from sim.files import output_folder
    from sim.model.plant import DesignModel
    from sim.pulses import parse_pulse

    if args.mode not in ("lockstep", "realtime"):
        raise InputError(f"--mode {args.mode!r}: expected lockstep or realtime")
    spec = parse_bus_spec(args.bus)
    if spec.notice:
        print(f"activebelt: {spec.notice}")
    from hil.faults import parse_faults

    parse_faults(args.faults)  # bad specs fail before the (slow) design
    out = output_folder(args.out)
    pulse = parse_pulse(args.pulse)
    plant_model = DesignModel()
    design = design_for(pulse, plant=plant_model, path=args.design)
    design_path = write_design(out / "design.json", design)
    run = SilRun(args.pulse, design, design_path=design_path, faults_spec=args.faults, seed=args.seed,
                 mode=args.mode, bus=spec.describe())
    _trace, s = run_sil(run, out, bus_kind=spec.kind, bus_text=spec.describe(), plant_model=plant_model)
    keys = ("bus", "mode", "peak_chest_accel_g", "chest_a3ms_g", "chest_excursion_max_m", "belt_force_max_n",
            "wall_s")
    brief = {k: s[k] for k in keys if k in s}
    brief["final_state"] = s["controller"]["final_state"]
    print(json.dumps(brief))
    return 0
