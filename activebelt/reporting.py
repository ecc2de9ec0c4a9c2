"""The files and figures of a run, in one place: summary.json, trace.csv, plot.png and the SIL summary.

``run_summary`` gives the injury figures every run reports; ``sil_summary`` adds what a SIL run
reports (frames, faults, the controller's states, the nodes' execution times); ``write_run`` writes
the files of a run through ``sim.common.run_folder.RunFolder`` (each file atomic, summary.json last with
``"complete": true``).
"""

from __future__ import annotations

import json
import os
from typing import TYPE_CHECKING

import numpy as np

from hil import lockstep as ls
from rt._generated.frames import FRAMES
from rt.codec import (
    E2E_ERROR_CRC,
    E2E_ERROR_LENGTH,
    E2E_OK_SOME_LOST,
    E2E_REPEATED,
    E2E_WRONG_SEQUENCE,
    FrameCodec,
)
from rt.enums import STATE_NAMES, fault_names
from rt.secoc import REJECT_REASONS, SECOC_OK, TEST_KEY, Authenticator, reject_reason, secured_data_ids
from sim.analysis.plot import plot_run
from sim.common.run_folder import RunFolder
from sim.injury.metrics import actuator_summary, trace_injury_summary

if TYPE_CHECKING:
    from hil.node_glue import NodeResult
    from hil.runner import SilRun

BRIEF_KEYS = ("actuator", "peak_chest_accel_g", "chest_a3ms_g", "chest_deflection_max_mm",
              "chest_excursion_max_m", "belt_force_max_n", "webbing_retraction_max_mm",
              "actuator_power_max_w")


def write_run(folder: RunFolder | str | os.PathLike, trace, summary: dict, plant=None,
              title: str = "") -> None:
    """Write trace.csv, plot.png and, last, summary.json (``"complete": true``) of one run.

    Parameters
    ----------
    folder : RunFolder, str or path
        The run's ``--out`` folder (created at the first write if needed). A run that has written
        other files (force.csv, design.json, frames) passes its RunFolder.
    trace : sim.crash.trace.Trace
        The run (100 us grid, unfiltered).
    summary : dict
        JSON-ready figures (``run_summary`` and the command's own); it gains ``"complete": True``,
        as summary.json has it.
    plant : sim.model.plant.DesignModel, optional
        The plant that ran: the plot draws the occupant with its geometry.
    title : str
        Plot title.
    """
    run = folder if isinstance(folder, RunFolder) else RunFolder(folder)
    with run:
        run.write_with("trace.csv", trace.write_csv)
        run.write_with("plot.png", lambda p: plot_run(trace, p, plant=plant, title=title))
        run.finish(summary)
    summary["complete"] = True


def run_summary(trace, pulse, occupant=None) -> dict:
    """The injury figures of ``trace`` (CFC 180 chest channel, sim.injury.metrics), its meta data, the
    pulse's, and the occupant's (``sim.model.occupants.Occupant``; None: the 50th male): the CTI
    with its intercepts, its name and its limits."""
    from sim.model.occupants import DEFAULT_OCCUPANT
    from sim.model.occupants import occupant as occupant_named

    occupant = occupant if occupant is not None else occupant_named(DEFAULT_OCCUPANT)
    s = trace_injury_summary(trace, intercepts=occupant.intercepts)
    s.update(occupant.summary())
    if trace.states is not None:
        from sim.crash.simulate import webbing_speed_mps

        v_mps = webbing_speed_mps(trace.states)
    else:  # a trace without states (read back from a file): the speed from the pay-out
        v_mps = np.gradient(trace.x_belt_m, trace.time_s)
    s.update(actuator_summary(trace.time_s, trace.x_belt_m, trace.f_belt_n, v_mps))
    s.update({k: v for k, v in trace.meta.items() if isinstance(v, str | int | float | bool)})
    s.setdefault("actuator", _actuator_of(trace.meta))
    s["pulse_description"] = pulse.description
    s["pulse_delta_v_mps"] = pulse.delta_v_mps
    s["pulse_te_s"] = pulse.te_s
    # a figure that is max(-min(x), 0) of an all-zero signal is -0.0, which summary.json would print
    # as "-0.0": adding +0.0 makes it 0.0 and leaves every other value as it is
    return {k: v + 0.0 if isinstance(v, float) else v for k, v in s.items()}


def _actuator_of(meta: dict) -> str:
    """The actuator a run without an ``actuator`` entry had: a passive belt's own retractor, the
    ideal force source of an open-loop force history; a controlled run names it in its meta."""
    restraint = str(meta.get("restraint", ""))
    if restraint.startswith(("passive", "adaptive")):
        return "passive"
    if restraint.startswith("open-loop"):
        return "ideal"
    return "unknown"


def brief(summary: dict, keys=BRIEF_KEYS) -> str:
    """The one JSON line a command prints: ``keys`` of ``summary`` (those it has)."""
    return json.dumps({k: summary[k] for k in keys if k in summary})


# ------------------------------------------------------------------------------------------ SIL


def transitions(ticks: np.ndarray, states: np.ndarray) -> list[dict]:
    """State changes of the controller: [{tick, from, to}] (tick = the step that changed it)."""
    out = []
    for i in np.flatnonzero(np.diff(states)) + 1:
        out.append({"tick": int(ticks[i]), "from": STATE_NAMES[int(states[i - 1])],
                    "to": STATE_NAMES[int(states[i])]})
    return out


#: the secured frames each receiver verifies (rt.core: the sensors' and the actuator's; the
#: actuator node: its commands)
_VERIFIED_BY = {ls.CTRL_RX: ("BeltEncoder", "CrashSensor", "ActuatorStatus", "PreCrash", "OccupantClass"),
                ls.PLANT_RX: ("ActuatorCmd",)}


def frame_counters(rows, key: bytes = TEST_KEY) -> dict:
    """Per frame name: tx (produced by the sender), on_bus (genuine frames the bus recorder saw,
    after the link's faults), attack (an attacker's frames on the bus), rx (received, attack
    frames included), lost (tx - on_bus, not below 0; tx - rx for the SIL's sync frames, which the
    bus recorder does not log), the SecOC rejections of the receiver
    (``auth_mac``, ``auth_replay``, ``auth_stale``, ``auth_length``: a fresh ``rt.secoc``
    Authenticator per receiver with the run's ``key``, at the tick the receiver took the frame)
    and the E2E statuses its check gives the frames that passed (a fresh codec over them in order:
    the same sequence of decodes as the node's own codec)."""
    codecs = {ls.PLANT_RX: FrameCodec(), ls.CTRL_RX: FrameCodec()}
    ids = secured_data_ids(FRAMES)
    auths = {ch: Authenticator(key, ids) for ch in codecs}
    verified = {ch: {f["frame_id"] for f in FRAMES if f["name"] in names and f["frame_id"] in ids}
                for ch, names in _VERIFIED_BY.items()}
    out: dict[str, dict] = {}
    vals = np.zeros(16)
    for tick, ch, fid, data in rows:
        codec = codecs[ls.PLANT_RX]
        idx = codec.index_of(fid)
        name = codec.frame_name(idx) if idx >= 0 else f"0x{fid:03X}"
        c = out.setdefault(name, {"tx": 0, "on_bus": 0, "attack": 0, "rx": 0, "lost": 0, "crc_errors": 0,
                                  "sequence_errors": 0, "repeated": 0, "some_lost": 0, "length_errors": 0,
                                  **{f"auth_{r}": 0 for r in REJECT_REASONS}})
        if ch in (ls.PLANT_TX, ls.CTRL_TX):
            c["tx"] += 1
            continue
        if ch in (ls.BUS, ls.ATTACK):
            c["on_bus" if ch == ls.BUS else "attack"] += 1
            continue
        c["rx"] += 1
        if fid in ls.SYNC_IDS:
            continue
        if fid in verified[ch]:
            auth = auths[ch].verify(fid, data, len(data), tick)
            if auth != SECOC_OK:
                c[f"auth_{reject_reason(auth)}"] += 1
                continue  # dropped before the E2E check, as the receiver does
        st = codecs[ch].decode(fid, data, len(data), vals)
        key = {E2E_ERROR_CRC: "crc_errors", E2E_WRONG_SEQUENCE: "sequence_errors", E2E_REPEATED: "repeated",
               E2E_OK_SOME_LOST: "some_lost", E2E_ERROR_LENGTH: "length_errors"}.get(st)
        if key:
            c[key] += 1
    sync_names = {codecs[ls.PLANT_RX].frame_name(codecs[ls.PLANT_RX].index_of(i)) for i in ls.SYNC_IDS}
    for name, c in out.items():
        # the bus recorder logs data frames only: a sync frame is lost if its one receiver missed it
        c["lost"] = max(c["tx"] - (c["rx"] if name in sync_names else c["on_bus"]), 0)
    return out


def rejected_frames(plant: NodeResult, ctrl: NodeResult) -> dict:
    """The secured frames the receivers dropped, per side and reason: the core's counters
    (``controller``) and the actuator node's (``actuator``), with whether the actuator locked."""
    core = ctrl.info["core"]
    cmd = plant.info["cmd_rx"]
    return {"controller": {"total": int(core.get("auth_rejected", 0)), **core.get("auth_rejected_by", {})},
            "actuator": {"total": int(cmd.get("auth_rejected", 0)), **cmd.get("auth_rejected_by", {}),
                         "locked_at_tick": cmd.get("auth_locked_at")}}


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
        "secoc_key": run.key_label(),
        "ticks_plant": int(len(plant.arrays["time_s"])),
        "ticks_controller": int(len(ticks)),
        "frames": frame_counters(rows, run.key()),
        "rejected_frames": rejected_frames(plant, ctrl),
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
        s.update(realtime_summary(plant, ctrl))
    return s


def realtime_summary(plant: NodeResult, ctrl: NodeResult) -> dict:
    """The deadline figures of a real-time run.

    ``ticks``, ``overruns`` and ``lateness_us`` {median, p99, p999, max} are the controller node's
    (the firmware's schedule), ``priority`` what its process was granted, ``affinity`` the cores of
    each node; ``realtime`` holds the same per node (with ``spin_us``, its busy-wait before each
    deadline) and ``realtime_mode`` that the nodes ran as two processes, each on its own clock (the
    only real-time run there is: ``hil.runner``).
    """
    from hil.runner import TWO_PROCESS_MODE

    nodes = {}
    for role, res in (("ctrl", ctrl), ("plant", plant)):
        nodes[role] = {**(res.info.get("pacer") or {}), **(res.info.get("host") or {})}
    c = nodes["ctrl"]
    return {
        "realtime_mode": TWO_PROCESS_MODE,
        "ticks": c.get("ticks", 0),
        "overruns": c.get("overruns", 0),
        "lateness_us": c.get("lateness_us", {}),
        "priority": c.get("priority", "unknown"),
        "affinity": {role: n.get("affinity", []) for role, n in nodes.items()},
        "realtime": nodes,
    }
