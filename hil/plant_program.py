"""The compiled plant (``sim.codegen.c_plant``'s ``ab_plant``) as the SIL's plant node.

The runner (``hil.runner.run_processes``) starts the program in place of ``python -m hil.plant_node``:
:func:`plant_argv` turns the plant node's options into the program's, :func:`plant_stdin` is what it
reads first (the run's numbers, the Python plant's sensor sequences and the SecOC key: never a file or
an argument), and :func:`plant_result` turns its record file into the node result
``hil.node_glue.PlantBusSide.result`` gives, so the trace, the summary and frames.log are built the
same way whichever plant ran.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil import lockstep as ls
from hil.bus import RX_MAX_FRAMES_PER_CALL
from hil.faults import actuator_fault_tick
from hil.node_glue import LOCKSTEP_TIMEOUT_S, START_TIMEOUT_FACTOR, NodeResult
from rt.errors import InputError


def plant_argv(node_args: list[str], bus: str, record: Path) -> list[str]:
    """The program's options for the plant node's ``node_args`` (``hil.node_process``'s options)."""
    args = [
        "--bus",
        bus,
        "--out",
        str(record),
        "--timeout-s",
        repr(LOCKSTEP_TIMEOUT_S),
        "--start-timeout-s",
        repr(START_TIMEOUT_FACTOR * LOCKSTEP_TIMEOUT_S),
        "--rx-max",
        str(RX_MAX_FRAMES_PER_CALL),
    ]
    it = iter(node_args)
    for a in it:
        if a == "--lockstep":
            args.append(a)
        elif a in ("--start-ns", "--phase-us", "--cpu", "--rt-priority"):
            args += [a, next(it)]
        else:
            next(it)  # --bus, --design, --pulse, ...: in the stdin inputs, or the program's own
    return args


def refuse_link_faults(run) -> None:
    """The C plant injects no faults on its outgoing link (``actuator_fault`` it does): refused."""
    link = ls.make_link(run.faults(), "plant->ctrl", run.seed)
    if link is not None and link.active:
        raise InputError(
            "--plant c injects no faults on the plant->ctrl link (actuator_fault it does); use "
            "--plant python for link faults"
        )


def plant_stdin(run) -> bytes:
    """The program's inputs for the run ``run`` (``hil.runner.SilRun``)."""
    from sim.codegen.c_plant import plant_inputs
    from sim.model.plant import occupant_model

    return plant_inputs(
        run.pulse(),
        run.design or run.design_path,  # the guest's run has the path only
        seed=run.seed,
        precrash=run.precrash_spec(),
        fault_from_tick=actuator_fault_tick(run.faults()),
        key=run.key(),
        model=occupant_model(run.occupant),
    )


def plant_result(path: Path, run) -> NodeResult:
    """The program's record file as the plant node's result (``PlantBusSide.result``'s arrays and info)."""
    from sim.codegen.c_plant import REC_BUS, REC_RX, REC_TX, read_records
    from sim.model.plant import NX

    rec = read_records(path, NX)
    cnt, rows = rec["counters"], rec["rows"]
    pulse = run.pulse()
    arrays = {
        "states": rec["states"],
        "f_belt_n": rec["f_belt_n"],
        "a_veh_mps2": np.asarray(pulse.a_mps2),
        "time_s": np.asarray(pulse.t_s),
        "mode_applied": rec["mode_applied"].astype(np.int8),
        "pyro_fired_s": np.array([rec["pyro_fired_s"]]),
        "plant_step_ns": rec["step_ns"],
        "frame_tick": rows["tick"].copy(),
        "frame_channel": np.select(
            [rows["channel"] == REC_RX, rows["channel"] == REC_TX, rows["channel"] == REC_BUS],
            [ls.PLANT_RX, ls.PLANT_TX, ls.BUS],
            -1,
        ).astype(np.int8),
        "frame_id": rows["frame_id"].copy(),
        "frame_len": rows["length"].copy(),
        "frame_data": rows["data"].copy(),
    }
    locked = cnt["auth_locked_at"]
    cmd_rx = {
        "ok": cnt["cmd_ok"],
        "repeated": cnt["cmd_repeated"],
        "e2e_errors": cnt["cmd_e2e_errors"],
        "timeouts": cnt["cmd_timeouts"],
        "refused": cnt["cmd_refused"],
        "auth_rejected": cnt["cmd_auth_rejected"],
        "auth_rejected_by": {k: cnt[f"auth_{k}"] for k in ("mac", "replay", "stale", "length")},
        "auth_locked_at": None if locked < 0 else locked,
    }
    from rt.secoc import TEST_KEY

    info = {
        "role": "plant",
        "cmd_rx": cmd_rx,
        "failed_at": None if cnt["failed_at"] < 0 else cnt["failed_at"],
        "link": {},
        "secoc_key": "TEST KEY (insecure)" if run.key() == TEST_KEY else "key set",
        "clamped_encodes": {
            "BeltEncoder": cnt["clamped_belt_encoder"],
            "CrashSensor": cnt["clamped_crash_sensor"],
            "ActuatorStatus": cnt["clamped_actuator_status"],
            "PreCrash": cnt["clamped_pre_crash"],
            "OccupantClass": cnt["clamped_occupant_class"],
        },
        "bus_stats": {
            "tx": cnt["bus_tx"],
            "rx": cnt["bus_rx"],
            "errors": cnt["bus_errors"],
            "last_error": rec["last_error"],
            "rx_limited": cnt["bus_rx_limited"],
        },
        "pending_delayed": 0,
        "rows_unrecorded": cnt["rows_unrecorded"],
        "node": "the C plant program (sim.codegen.c_plant: the design model, sensors, actuator, SecOC)",
    }
    if run.mode == "realtime":
        n = len(rec["lateness_ns"])
        pacer = ls.Pacer(0, max(n, 1))
        pacer.lateness_ns[:n] = rec["lateness_ns"]
        pacer.count, pacer.overruns = cnt["ticks"], cnt["deadline_overruns"]
        info["pacer"] = pacer.figures()
        cpu, fifo = cnt["cpu"], cnt["fifo"]  # the program's: core or -1 - errno, priority or -errno
        note = (
            f"pinned to core {cpu}"
            if cpu >= 0
            else "unchanged"
            if cpu == -1
            else f"pinning refused (errno {-1 - cpu})"
        )
        prio = (
            f"SCHED_FIFO {fifo}"
            if fifo > 0
            else "SCHED_OTHER (FIFO not asked)"
            if fifo == 0
            else f"SCHED_OTHER, FIFO refused (errno {-fifo})"
        )
        info["host"] = {"affinity": [cpu] if cpu >= 0 else [], "affinity_note": note, "priority": prio,
                        "spin_us": cnt["spin_ns"] / 1e3}
    return NodeResult(arrays, info)
