"""One SIL crash run to files: summary.json, trace.csv, frames.log/.blf, plot.png, design.json.

The trace has the columns of ``activebelt simulate --restraint controlled`` (``sim.loop.closed_loop``):
the plant node's truth (rows 0..n at t_k) and the controller node's values of its step k
(estimate, reference, command, state), taken from the nodes' side files, never from CAN frames.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from activebelt.options import design_kind
from activebelt.reporting import run_summary, sil_summary, write_run
from hil.node_glue import NodeResult, merged_rows, write_frames
from hil.runner import SilRun, run_in_process, run_processes, run_vm
from rt.errors import InputError
from sim.common.run_folder import RunFolder
from sim.design.json_file import design_actuator, design_text
from sim.loop import frame_loop
from sim.model.plant import DesignModel


def build_trace(plant: NodeResult, ctrl: NodeResult, plant_model, meta: dict):
    """The run's Trace from the two nodes' results: ``sim.loop.frame_loop.build_trace`` on the plant's
    truth and the controller's records (the in-process loop builds its trace the same way)."""
    records = {k[len("ctrl_"):]: v for k, v in ctrl.arrays.items() if k.startswith("ctrl_")}
    return frame_loop.build_trace(plant.arrays, records, plant_model, meta)


def execute(run: SilRun, out: Path, *, bus_kind: str, bus_text: str,
            plant_model=None) -> tuple[NodeResult, NodeResult, dict]:
    """Run the SIL over the resolved bus; returns (plant, ctrl, extra summary entries).

    ``plant_model`` is the design model of an in-process run (nominal if None); node processes
    build the nominal one.
    """
    if bus_kind == "virtual":
        plant, ctrl = run_in_process(run, plant=plant_model)
        return plant, ctrl, {}
    if bus_kind == "vm":
        if run.mode != "lockstep":
            raise InputError("--bus vm runs lock-step only: timing inside an emulated guest means nothing")
        plant, ctrl, info = run_vm(run, out)
        return plant, ctrl, {"vm": info}
    plant, ctrl = run_processes(run, out / "nodes", bus_text)
    return plant, ctrl, {}


def _load_avg() -> list[float] | None:
    """The host's 1, 5 and 15 min load averages, or None where the system has none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def execute_sil(run: SilRun, work_dir: Path, *, bus_kind: str, bus_text: str,
                plant_model=None) -> tuple[object, dict, list]:
    """One SIL run, nothing written but the node processes' files under ``work_dir`` (a process or
    vm bus: ``nodes/``, ``vm_nodes/``; ``run.design_path`` must exist for those).

    Returns (trace, summary, frame rows): the summary as summary.json holds it (without
    ``complete``), the rows as frames.log/.blf hold them (``hil.node_glue.merged_rows``).
    """
    plant_model = plant_model if plant_model is not None else DesignModel()
    t0 = time.monotonic()
    load_start = _load_avg()
    plant, ctrl, extra = execute(run, Path(work_dir), bus_kind=bus_kind, bus_text=bus_text,
                                 plant_model=plant_model)
    wall = time.monotonic() - t0
    if run.mode == "realtime":  # deadline figures mean little without how busy the host was
        extra["load_avg"] = {"start": load_start, "end": _load_avg(), "cpus": os.cpu_count()}
    rows = merged_rows(plant, ctrl)
    pulse = run.pulse()
    meta = {"model": "nonlinear", "restraint": "controlled", "pulse": pulse.name,
            "design_hash": run.design.get("hash", ""), "seed": run.seed,
            "actuator": design_actuator(run.design).label, "precrash": run.precrash,
            "design_kind": design_kind(run.design, pulse.name)}
    trace = build_trace(plant, ctrl, plant_model, meta)
    summary = run_summary(trace, pulse)
    summary.update(sil_summary(run, plant, ctrl, rows, bus_text))
    summary.update(extra)
    summary["wall_s"] = round(wall, 3)
    return trace, summary, rows


def sil_title(run: SilRun, bus_text: str) -> str:
    """The plot title of a SIL run."""
    return (f"SIL {run.mode} over {bus_text}, actuator {design_actuator(run.design).label}, "
            f"{design_kind(run.design, run.pulse().name)}")


def write_sil_files(folder: RunFolder, run: SilRun, trace, summary: dict, rows, *, bus_text: str,
                    plant_model) -> None:
    """The files of a SIL run in ``folder``: design.json (unless written already: the node processes
    load it), frames.log/.blf, then trace.csv, plot.png and summary.json last (``write_run``)."""
    with folder:
        if "design.json" not in folder.written:  # the run's files say which design ran (never an old one)
            folder.write_text("design.json", design_text(run.design))
        write_frames(rows, folder.path / "frames", key_label=run.key_label())
        write_run(folder, trace, summary, plant=plant_model, title=sil_title(run, bus_text))


def run_sil(run: SilRun, out: Path | RunFolder, *, bus_kind: str, bus_text: str,
            plant_model=None) -> tuple[object, dict]:
    """One SIL run to files in ``out``: summary.json, trace.csv, frames.log/.blf, plot.png, design.json.

    ``out`` is the run folder (a path or the ``RunFolder`` that already holds design.json); its
    summary.json comes last and says ``"complete": true`` (``sim.common.run_folder``).
    Returns (trace, summary).
    """
    plant_model = plant_model if plant_model is not None else DesignModel()
    folder = out if isinstance(out, RunFolder) else RunFolder(out)
    with folder:
        if "design.json" not in folder.written:  # the run's files say which design ran (never an old one)
            folder.write_text("design.json", design_text(run.design))
        trace, summary, rows = execute_sil(run, folder.path, bus_kind=bus_kind, bus_text=bus_text,
                                           plant_model=plant_model)
        write_sil_files(folder, run, trace, summary, rows, bus_text=bus_text, plant_model=plant_model)
    return trace, summary
