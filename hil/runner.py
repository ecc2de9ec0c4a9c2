"""SIL runner: the plant node and the controller node over a CAN bus, lock-step or real time.

Ways to run (``SilRun.bus``):

* ``virtual`` (python-can's in-process bus): both nodes in this process, lock-step, alternating per
  tick. Real time is refused there: one thread cannot put each node on its own clock, so it could not
  miss a deadline and said nothing about one.
* ``socketcan:CHANNEL``, ``ipc[:NAME]`` (``hil.ipc_bus``, for a host without vcan) or any python-can
  interface: the nodes are two processes (``python -m hil.plant_node`` /
  ``python -m hil.controller_node``), lock-step through the ``SilSync`` handshake (``hil.lockstep``)
  or each on its own absolute deadlines (real time), then each pinned to its own core and at
  ``SCHED_FIFO`` where the host grants it (``hil.node_glue.realtime_host``). With ``SilRun.plant ==
  "c"`` (SocketCAN or ipc) the plant node is the compiled plant (``sim.codegen.c_plant``,
  ``hil.plant_program``), and with a C controller too the controller node is the C firmware program
  (``sim.codegen.c_main``): both nodes compiled, each on its own clock.
* ``vm``: the two-process run inside the QEMU guest on its real vcan0 (``hil.vm``); the guest writes
  the node files into the out folder and the host assembles them. With the C controller the
  controller node is the generated C core as a static program (``sim.codegen.c_main``, built on the
  host and carried in the guest's initramfs) in place of ``python -m hil.controller_node``, with
  ``plant == "c"`` the plant node the C plant program likewise; their record files become the same
  node results. Real time there needs both programs, and only shows that the rig runs.

Each node leaves its records (truth or controller cycles, every frame it saw, counters) as a
``hil.node_glue.NodeResult``; the pair becomes the trace, the summary figures and frames.log/BLF the
same way whatever the transport, so lock-step runs give identical traces over every bus. The nodes
are the in-process loop's objects (``sim.loop.plant_side.PlantSide``, ``sim.loop.firmware_side.FirmwareSide``)
with a bus around them. Every path a node process or the guest gets is absolute: they run in
another folder than the caller.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import can
import numpy as np

from hil import lockstep as ls
from hil.bus import IPC_INTERFACE, RX_MAX_FRAMES_PER_CALL, parse_bus_spec
from hil.faults import actuator_fault_tick, parse_faults
from hil.framelog import read_log
from hil.node_glue import (
    LOCKSTEP_TIMEOUT_S,
    PROGRAM_SPIN_NS,
    READY_PERIOD_S,
    RT_PRIORITY,
    START_TIMEOUT_FACTOR,
    CtrlBusSide,
    NodeResult,
    PlantBusSide,
    budget_ns,
    merged_rows,
    write_frames,
)
from rt.enums import TICKS_PER_S
from rt.errors import InputError
from sim.loop.firmware_side import FirmwareSide

REPO = Path(__file__).resolve().parents[1]
REALTIME_START_S = 6.0  # two processes: both import numpy/scipy before the common start time (a loaded
# 2-core host needs more than 3 s: a node that starts late runs its ticks after its peer has gone)
PEER_EXIT_GRACE_S = 5.0  # after one node process failed, the other gets this long before it is killed
VM_REALTIME_NEEDS_PROGRAMS = ("--bus vm --mode realtime needs --controller c --plant c: under emulation only "
                              "the compiled nodes run on their clocks (and the timing is no figure)")
REALTIME_NEEDS_PROCESSES = ("--mode realtime runs each node on its own clock in its own process: use a "
                            "process bus (--bus ipc, or socketcan:CHANNEL); the virtual bus runs both "
                            "nodes on one thread, which cannot miss a deadline")
TWO_PROCESS_MODE = "two processes: each node on its own core and its own schedule"


@dataclass
class SilRun:
    """One SIL run's inputs. ``design_path`` must exist for process and vm runs (the nodes load it).

    The pulse and the key are parsed (read) once per process: given parsed by the caller
    (``parsed_pulse``, ``secoc_key``: ``activebelt.api`` has them already), else at their first use
    and kept. Node processes and the guest get the texts (``pulse_spec``, ``key_path``), never the key.
    """

    pulse_spec: str
    design: dict
    design_path: Path | None = None
    faults_spec: str = ""
    seed: int = 1
    mode: str = "lockstep"
    bus: str = "virtual"
    t_end_s: float | None = None
    #: real time in two processes: SCHED_FIFO priority to ask for (0: stay SCHED_OTHER)
    rt_priority: int = RT_PRIORITY
    #: the plant's pre-crash sensor, as ``--precrash`` takes it (``sim.devices.precrash.parse_precrash``)
    precrash: str = "on"
    #: SecOC key file (``--key``; None: ``rt.secoc.TEST_KEY``): node processes get this path, never the key
    key_path: Path | None = None
    #: the controller node's core: ``"python"`` (rt's) or ``"c"`` (the generated C core; with
    #: ``--bus vm`` the C firmware program)
    controller: str = "python"
    #: the plant node: ``"python"`` (``python -m hil.plant_node``) or ``"c"`` (the compiled plant program,
    #: ``sim.codegen.c_plant``; a process bus only). With it, ``controller="c"`` runs the C firmware
    #: program (``sim.codegen.c_main``): both nodes compiled, each on its own clock
    plant: str = "python"
    #: the key bytes of ``key_path`` (or ``rt.secoc.TEST_KEY``) when the caller has read them already
    secoc_key: bytes | None = None
    #: ``pulse_spec`` parsed (``sim.crash.pulses.Pulse``, before ``t_end_s``) when the caller has it
    parsed_pulse: object = None
    #: ``precrash`` parsed (``sim.devices.precrash.PreCrashSpec``) when the caller has it
    parsed_precrash: object = None
    #: who sits in the plant (``sim.model.occupants``): the plant nodes seat it
    occupant: str = "h3-50m"
    _pulse: object = field(default=None, init=False, repr=False, compare=False)

    def key(self) -> bytes:
        """The key bytes: ``secoc_key``, else read from ``key_path`` at the first call and kept
        (one-line ``InputError`` for a bad file), else ``rt.secoc.TEST_KEY``."""
        if self.secoc_key is None:
            from rt.secoc import TEST_KEY, load_key

            self.secoc_key = TEST_KEY if self.key_path is None else load_key(self.key_path)
        return self.secoc_key

    def key_label(self) -> str:
        """How outputs name the key: ``TEST KEY (insecure)`` or ``key file <path>``."""
        from sim.loop.firmware_side import key_label

        return key_label(self.key(), self.key_path)

    def pulse(self):
        """The pulse that runs (``t_end_s`` applied): parsed once, at the first call, if not given."""
        if self._pulse is None:
            p = self.parsed_pulse
            if p is None:
                from sim.crash.pulses import parse_pulse  # the model's imports: not for the guest's launcher

                p = parse_pulse(self.pulse_spec)
            self._pulse = p.with_duration(self.t_end_s) if self.t_end_s is not None else p
        return self._pulse

    def faults(self):
        return parse_faults(self.faults_spec)

    def precrash_spec(self):
        """The pre-crash sensor: ``parsed_precrash``, else ``precrash`` parsed now and kept."""
        if self.parsed_precrash is None:
            from sim.devices.precrash import parse_precrash

            self.parsed_precrash = parse_precrash(self.precrash)
        return self.parsed_precrash


def run_in_process(run: SilRun, plant=None) -> tuple[NodeResult, NodeResult]:
    """Both nodes in this process over two python-can ``virtual`` buses on a private channel.

    ``plant`` is the design model that runs (``sim.model.plant.DesignModel``; ``run.occupant``'s
    nominal one if None).
    """
    from sim.loop.plant_side import PlantSide

    if run.mode != "lockstep":
        raise InputError(REALTIME_NEEDS_PROCESSES)
    if run.plant != "python":
        raise InputError("--plant c runs as a node process: use a process bus "
                         "(--bus ipc or socketcan:CHANNEL)")
    if run.controller == "c":
        import sim.codegen.c_firmware  # noqa: F401 (registers the C core for FirmwareSide)

    pulse, faults, key = run.pulse(), run.faults(), run.key()
    chan = f"activebelt-sil-{uuid.uuid4().hex[:8]}"  # concurrent runs must not hear each other
    with can.Bus(interface="virtual", channel=chan) as bp, can.Bus(interface="virtual", channel=chan) as bc:
        if plant is None:  # the occupant the run seats (the node processes seat it too)
            from sim.model.plant import occupant_model

            plant = occupant_model(run.occupant)
        side = PlantSide(pulse, run.design, plant=plant, seed=run.seed,
                         fault_from_tick=actuator_fault_tick(faults), precrash=run.precrash_spec(), key=key)
        plant_bus = PlantBusSide(side, ls.BusPort(bp), ls.make_link(faults, "plant->ctrl", run.seed, key))
        firmware = FirmwareSide(run.design, budget_ns=budget_ns(False), controller=run.controller, key=key)
        ctrl = CtrlBusSide(firmware, ls.BusPort(bc), ls.make_link(faults, "ctrl->plant", run.seed, key))
        for k in range(side.n_ticks):
            plant_bus.tick(k, lockstep=True)
            phase = ctrl.collect(k, k, 1.0)
            ctrl.tick(k, phase)
            plant_bus.collect(k, k + 1, 1.0)
        plant_bus.take(side.n_ticks)  # the controller's last output: logged, never consumed
        return plant_bus.result(), ctrl.result()


def node_cpus() -> tuple[int | None, int | None, str]:
    """Cores for the plant and the controller node process: two different ones of this process's
    allowed set when it has two, else both on the one (said in the note)."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError) as exc:
        return None, None, f"affinity unavailable: {exc}"
    if len(cpus) >= 2:
        return cpus[0], cpus[1], f"plant on core {cpus[0]}, controller on core {cpus[1]}"
    return cpus[0], cpus[0], f"one core allowed ({cpus[0]}): both nodes share it"


def absolute_pulse_spec(spec: str) -> str:
    """The pulse spec with a file path made absolute (against the current folder); a built-in name
    or a parametric spec unchanged. Node processes and the guest run in another folder."""
    p = Path(spec).expanduser()
    return str(p.resolve()) if p.exists() else spec


def run_processes(run: SilRun, out: Path, bus: str, *, timeout_s: float = 600.0,
                  firmware: Path | None = None, plant_program: Path | None = None,
                  start_ns: int | None = None) -> tuple[NodeResult, NodeResult]:
    """The two nodes as separate processes on ``bus`` (python-can spec, e.g. ``socketcan:vcan0``,
    ``ipc:NAME``; a bare ``ipc`` gets a private name for this run).

    ``firmware``: the C firmware program (``sim.codegen.c_main``) runs as the controller node in
    place of ``python -m hil.controller_node`` (SocketCAN or ipc); ``plant_program``: the C plant
    (``sim.codegen.c_plant``) in place of ``python -m hil.plant_node``, its inputs on its stdin (the key
    too: never a file or an argument). ``start_ns``: real time, CLOCK_MONOTONIC ns of tick 0 (default:
    now + ``REALTIME_START_S``, or 1 s when both nodes are programs).

    Real time: each node pinned to its own core (``node_cpus``) at ``SCHED_FIFO run.rt_priority``
    where the host grants it; what was granted is in each result's ``info["host"]``. If one node
    process fails, the other is given ``PEER_EXIT_GRACE_S`` and then killed (it may be waiting for
    a peer that is gone).
    """
    if run.design_path is None:
        raise ValueError("run_processes needs run.design_path")
    spec = parse_bus_spec(bus)
    programs = firmware is not None or plant_program is not None
    if programs and spec.kind not in ("socketcan", IPC_INTERFACE):
        raise InputError(f"the C node programs speak SocketCAN and ipc only, not {bus!r}")
    if spec.kind == IPC_INTERFACE and spec.channel is None:
        bus = f"{IPC_INTERFACE}:activebelt-sil-{uuid.uuid4().hex[:8]}"  # concurrent runs must not meet
    out = Path(out).expanduser().resolve()
    out.mkdir(parents=True, exist_ok=True)
    for name in ("plant.npz", "ctrl.npz", "ctrl.bin", "plant.bin"):
        (out / name).unlink(missing_ok=True)
    common = ["--bus", bus, "--design", str(Path(run.design_path).expanduser().resolve()),
              "--faults", run.faults_spec,
              "--seed", str(run.seed), "--out", str(out)]
    if run.key_path is not None:  # the path, never the key
        common += ["--key", str(Path(run.key_path).expanduser().resolve())]
    plant_args = ["--pulse", absolute_pulse_spec(run.pulse_spec), "--precrash", run.precrash,
                  "--occupant", run.occupant]
    if run.t_end_s is not None:
        plant_args += ["--t-end-s", repr(run.t_end_s)]
    ctrl_args: list[str] = ["--controller", run.controller]  # an argument, as every run setting
    spin_us = repr(PROGRAM_SPIN_NS / 1e3)  # the programs' wait (node_spins_ns); a Python node picks its own
    if run.mode == "lockstep":
        common.append("--lockstep")
    else:
        both = firmware is not None and plant_program is not None  # no Python imports to wait for
        start = start_ns if start_ns is not None else time.monotonic_ns() + int(
            (1.0 if both else REALTIME_START_S) * 1e9)
        common += ["--start-ns", str(start)]
        ctrl_args += ["--ticks", str(run.pulse().a_mps2.size), "--phase-us", "50"]
        cpu_plant, cpu_ctrl, _note = node_cpus()
        common += ["--rt-priority", str(run.rt_priority)]
        if cpu_plant is not None:
            plant_args += ["--cpu", str(cpu_plant)]
            ctrl_args += ["--cpu", str(cpu_ctrl)]
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # stderr to files, not pipes: a node that writes much while nobody reads must not block
    logs = {role: tempfile.TemporaryFile(mode="w+") for role in ("ctrl", "plant")}
    ctrl_cmd = [sys.executable, "-m", "hil.controller_node", *common, *ctrl_args]
    if firmware is not None:
        ctrl_cmd = [str(firmware), *_firmware_args(common + ctrl_args, _program_bus(bus), out / "ctrl.bin")]
        if run.mode != "lockstep":
            ctrl_cmd += ["--spin-us", spin_us]
    plant_cmd = [sys.executable, "-m", "hil.plant_node", *common, *plant_args]
    if plant_program is not None:
        from hil.plant_program import plant_argv, plant_stdin

        plant_cmd = [str(plant_program),
                     *plant_argv(common + plant_args, _program_bus(bus), out / "plant.bin")]
        if run.mode != "lockstep":
            plant_cmd += ["--spin-us", spin_us]
        stdin = plant_stdin(run)  # made before either node starts: the start time is not spent here
    procs = {"ctrl": subprocess.Popen(ctrl_cmd, env=env, stderr=logs["ctrl"], text=True)}
    if plant_program is None:
        procs["plant"] = subprocess.Popen(plant_cmd, env=env, stderr=logs["plant"], text=True)
    else:
        procs["plant"] = subprocess.Popen(plant_cmd, env=env, stderr=logs["plant"], stdin=subprocess.PIPE)
        try:
            procs["plant"].stdin.write(stdin)
            procs["plant"].stdin.close()
        except OSError:
            pass  # it failed at once: its exit status and error line say why
    errors = _wait_nodes(procs, logs, timeout_s)
    if errors:
        raise InputError("; ".join(errors))
    if firmware is not None:
        firmware_result(out / "ctrl.bin", run).save(out / "ctrl.npz")
    if plant_program is not None:
        from hil.plant_program import plant_result

        plant_result(out / "plant.bin", run).save(out / "plant.npz")
    return NodeResult.load(out / "plant.npz"), NodeResult.load(out / "ctrl.npz")


def prepare(run: SilRun) -> None:
    """Build (or find in the cache) everything ``run`` compiles: the C core of a C controller, the node
    programs, the host-floor loop of a real-time run. A caller calls it before writing any file.

    Raises
    ------
    InputError
        No C compiler, a failed build, or a fault a program cannot inject (one line).
    """
    from rt.config import load_design_or_set

    design = load_design_or_set(run.design)
    if run.controller == "c":
        from sim.codegen import c_firmware

        c_firmware.build(design)
        if parse_bus_spec(run.bus).kind == "vm":
            from sim.codegen.c_main import build_firmware

            _refuse_ctrl_faults(run)
            build_firmware(design)
    node_programs(run)
    if run.mode == "realtime":
        from hil.host_floor import floor_program

        floor_program()


def node_programs(run: SilRun) -> tuple[Path | None, Path | None]:
    """(C firmware program, C plant program) of a process run, each built now (or None where a Python
    node runs): with ``run.plant == "c"`` the plant program, and the firmware program when the
    controller is C too. Each refuses here the faults it cannot inject.

    Raises
    ------
    InputError
        No C compiler or a failed build (one line), or a fault the program cannot inject.
    """
    if run.plant != "c":
        return None, None
    from hil.plant_program import refuse_link_faults
    from rt.config import load_design_or_set
    from sim.codegen.c_plant import build_plant

    refuse_link_faults(run)
    design = load_design_or_set(run.design)
    firmware = None
    if run.controller == "c":
        from sim.codegen.c_main import build_firmware

        _refuse_ctrl_faults(run)
        firmware = build_firmware(design)
    return firmware, build_plant()


def _program_bus(bus: str) -> str:
    """A node program's ``--bus``: ``socketcan:IF`` or ``ipc:NAME`` (the python-can spec, named)."""
    spec = parse_bus_spec(bus)
    return f"{spec.kind}:{spec.channel}"


def _firmware_args(node_args: list[str], channel: str, record: Path) -> list[str]:
    """The C firmware's options for a controller node's ``node_args`` (hil.node_process's options);
    the glue's lock-step numbers are passed, so the program and the Python node wait alike. The SecOC
    key travels as the Python nodes get it: ``--key PATH`` (the program reads the file), never the key."""
    args = ["--bus", channel, "--out", str(record), "--timeout-s", repr(LOCKSTEP_TIMEOUT_S),
            "--start-timeout-s", repr(START_TIMEOUT_FACTOR * LOCKSTEP_TIMEOUT_S),
            "--ready-period-s", repr(READY_PERIOD_S), "--rx-max", str(RX_MAX_FRAMES_PER_CALL)]
    it = iter(node_args)
    for a in it:
        if a == "--lockstep":
            args.append(a)
        elif a in ("--ticks", "--start-ns", "--phase-us", "--cpu", "--rt-priority", "--key"):
            args += [a, next(it)]
        else:
            next(it)  # --bus, --design, --faults, --seed, --out: the program's own or not its business
    return args


def firmware_result(path: Path, run: SilRun) -> NodeResult:
    """The C firmware's record file (``sim.codegen.c_main.read_records``) as the controller node's
    result: the arrays and counters of ``CtrlBusSide.result``, the frame rows on its channels."""
    from rt.config import is_design_set
    from rt.enums import REF_SOURCE_NAMES
    from sim.codegen.c_main import REC_BUS, REC_RX, REC_TX, read_records
    from sim.loop.firmware_side import AUTH_REASONS, RECORD_FIELDS, TEST_KEY_LABEL, occupant_counters

    rec = read_records(path)
    cyc, rows, cnt = rec["cycles"], rec["rows"], rec["counters"]
    arrays = {f"ctrl_{k}": cyc[k].copy() for k in RECORD_FIELDS}
    arrays["core_step_ns"] = cyc["core_step_ns"].copy()
    arrays.update({"frame_tick": rows["tick"].copy(),
                   "frame_channel": np.select([rows["channel"] == REC_RX, rows["channel"] == REC_TX,
                                               rows["channel"] == REC_BUS], [ls.CTRL_RX, ls.CTRL_TX, ls.BUS],
                                              -1).astype(np.int8),
                   "frame_id": rows["frame_id"].copy(), "frame_len": rows["length"].copy(),
                   "frame_data": rows["data"].copy()})
    link = ls.make_link(run.faults(), "ctrl->plant", run.seed)
    ref = cnt["ref_source"]
    core = {k: cnt[k] for k in ("rx_e2e_errors", "rx_repeated", "rx_ignored", "tx_errors", "tick_slips",
                                "overruns", "faults_seen", "rx_dropped", "precrash_rejected")}
    core.update(rx_rejected=0, controller_impl="c",
                ref_source=REF_SOURCE_NAMES[ref] if 0 <= ref < len(REF_SOURCE_NAMES) else str(ref),
                # which key the program ran, as sim.loop.firmware_side.FirmwareSide.counters names it
                secoc_key=TEST_KEY_LABEL if cnt["key_insecure"] else "key set",
                auth_rejected=cnt["auth_rejected"],
                auth_rejected_by={k: cnt.get(f"auth_{k}", 0) for k in AUTH_REASONS})
    # what the program used for the occupant, named as the Python core's counters name it
    mass_dkg, used_dkg = cnt["occupant_mass_dkg"], cnt["occupant_mass_used_dkg"]
    core.update(occupant_counters(SimpleNamespace(
        occupant_class=cnt["occupant_class"], occupant_source=cnt["occupant_source"],
        occupant_mass_kg=mass_dkg / 10.0 if mass_dkg >= 0 else math.nan,
        occupant_mass_used_kg=used_dkg / 10.0 if used_dkg >= 0 else math.nan,
        occupant_frames=cnt["occupant_frames"], occupant_rejected=cnt["occupant_rejected"],
        occupant_switches=cnt["occupant_switches"],
        design_set=run.design if is_design_set(run.design) else None)))
    info = {"role": "ctrl", "link": dict(link.counts) if link is not None else {},
            "bus_stats": {"tx": cnt["bus_tx"], "rx": cnt["bus_rx"], "errors": cnt["bus_errors"],
                          "last_error": rec["last_error"], "rx_limited": cnt["bus_rx_limited"]},
            "core": core, "pending_delayed": 0,
            "node": "the C firmware program (sim.codegen.c_main: the C core on a raw CAN FD socket)"}
    if run.mode == "realtime":
        pacer = ls.Pacer(0, max(len(cyc), 1))
        pacer.lateness_ns[: len(cyc)] = cyc["lateness_ns"]
        pacer.count, pacer.overruns = cnt["ticks"], cnt["deadline_overruns"]
        info["pacer"] = pacer.figures()
        cpu, fifo = cnt["cpu"], cnt["fifo"]  # the program's: core or -1 - errno, priority or -errno
        note = f"pinned to core {cpu}" if cpu >= 0 else "unchanged" if cpu == -1 else \
            f"pinning refused (errno {-1 - cpu})"
        prio = f"SCHED_FIFO {fifo}" if fifo > 0 else "SCHED_OTHER (FIFO not asked)" if fifo == 0 else \
            f"SCHED_OTHER, FIFO refused (errno {-fifo})"
        info["host"] = {"affinity": [cpu] if cpu >= 0 else [], "affinity_note": note, "priority": prio,
                        "spin_us": cnt["spin_ns"] / 1e3}
    return NodeResult(arrays, info)


def _refuse_ctrl_faults(run: SilRun) -> None:
    """The C firmware injects no faults on its outgoing link: a run that asks for one is refused."""
    link = ls.make_link(run.faults(), "ctrl->plant", run.seed)
    if link is not None and link.active:
        raise InputError("the C firmware program (--controller c with --bus vm or --plant c) injects "
                         "no faults on the ctrl->plant link; use --bus virtual (or faults on plant->ctrl "
                         "frames only)")


def _wait_nodes(procs: dict[str, subprocess.Popen], logs: dict, timeout_s: float) -> list[str]:
    """Wait for the node processes; their error lines. Never leaves one running."""
    end = time.monotonic() + timeout_s
    errors: list[str] = []
    failed_at = None
    try:
        while any(p.poll() is None for p in procs.values()):
            now = time.monotonic()
            if now > end:
                errors.append(f"the SIL node processes did not finish within {timeout_s:g} s")
                break
            if failed_at is None and any(p.poll() for p in procs.values()):
                failed_at = now  # one failed: the other may wait for it in vain
            if failed_at is not None and now - failed_at > PEER_EXIT_GRACE_S:
                break
            time.sleep(0.05)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    for role, p in procs.items():
        logs[role].seek(0)
        err = logs[role].read()
        logs[role].close()
        if p.returncode:
            errors.append(f"{role} node exit {p.returncode}: {err.strip()[-500:]}")
    return errors


def run_vm(run: SilRun, out: Path, *, timeout_s: float = 600.0) -> tuple[NodeResult, NodeResult, dict]:
    """The two-process lock-step run inside the QEMU guest on its vcan0; returns results + guest info.

    With the C controller (``run.controller == "c"``, as ``activebelt sil --controller c`` gives it)
    the controller node is the C firmware program: built here (a missing or failing compiler is a
    one-line InputError before any boot) and carried in the initramfs; with ``run.plant == "c"`` the
    plant node is the C plant program, carried the same way. Real time in the guest needs both
    programs (a Python node under emulation cannot keep any clock) and only shows that the rig runs:
    emulated timing is no figure.
    """
    from hil.vm import GUEST_BIN, VmUnavailable, run_in_vm
    from sim.model.clib import load

    if run.design_path is None:
        raise ValueError("run_vm needs run.design_path")
    programs, fw_args = {}, []
    if run.controller == "c":
        from rt.config import load_design_or_set
        from sim.codegen.c_main import PROGRAM, build_firmware

        _refuse_ctrl_faults(run)
        programs[PROGRAM] = build_firmware(load_design_or_set(run.design_path))
        fw_args = ["--firmware", f"{GUEST_BIN}/{PROGRAM}"]
    if run.plant == "c":
        from hil.plant_program import refuse_link_faults
        from sim.codegen.c_plant import PROGRAM as PLANT_PROGRAM
        from sim.codegen.c_plant import build_plant

        refuse_link_faults(run)
        programs[PLANT_PROGRAM] = build_plant()
        fw_args += ["--plant-program", f"{GUEST_BIN}/{PLANT_PROGRAM}"]
    if run.mode != "lockstep" and not (run.plant == "c" and run.controller == "c"):
        raise InputError(VM_REALTIME_NEEDS_PROGRAMS)
    load()  # the guest's root is read-only: the plant library must already be built on the host
    raw = Path(out).resolve() / "vm_nodes"
    raw.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "hil.runner", "guest", "--pulse", absolute_pulse_spec(run.pulse_spec),
            "--design", str(Path(run.design_path).resolve()), "--faults", run.faults_spec,
            "--seed", str(run.seed), "--mode", run.mode, "--precrash", run.precrash,
            "--occupant", run.occupant, "--out", str(raw)]
    if run.key_path is not None:
        argv += ["--key", str(Path(run.key_path).expanduser().resolve())]
    if run.t_end_s is not None:
        argv += ["--t-end-s", repr(run.t_end_s)]
    argv += fw_args
    try:
        res = run_in_vm(argv, cwd=str(REPO), env=_guest_env(), out_dir=raw, timeout_s=timeout_s,
                        programs=programs)
    except VmUnavailable as exc:
        raise InputError(f"--bus vm: {exc}") from None
    if res.returncode:
        raise InputError(f"--bus vm: the guest run failed (exit {res.returncode}): "
                         f"{(res.stderr_text or res.stdout_text).strip()[-600:]}")
    info = {"kernel": res.kernel_version, "guest_wall_s": round(res.wall_s, 2),
            "controller_node": "C firmware program" if programs else "python -m hil.controller_node"}
    return NodeResult.load(raw / "plant.npz"), NodeResult.load(raw / "ctrl.npz"), info


def _guest_env() -> dict[str, str]:
    """Environment of the guest run: the host's plant-library cache (the guest root is read-only,
    so nothing may need compiling there) and OpenBLAS pinned to its AVX2 kernels (``Haswell``):
    OpenBLAS picks its kernels by CPU, and the observer's matrix-vector products must round the
    same way as on the host for the traces to be identical (AVX-512 and AVX2 kernels of this
    OpenBLAS give the same double results; the SSE3 ones do not)."""
    from sim.common.cbuild import cache_dir

    return {"ACTIVEBELT_CACHE": str(cache_dir()), "OPENBLAS_CORETYPE": "Haswell"}


def _guest_main(argv: list[str]) -> int:
    """``python -m hil.runner guest ...``: inside the guest, the two-process run on socketcan:vcan0."""
    ap = argparse.ArgumentParser(prog="python -m hil.runner guest")
    ap.add_argument("--pulse", required=True)
    ap.add_argument("--design", required=True)
    ap.add_argument("--faults", default="")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mode", default="lockstep")
    ap.add_argument("--t-end-s", type=float, default=None)
    ap.add_argument("--precrash", default="on")
    ap.add_argument("--occupant", default="h3-50m")
    ap.add_argument("--key", default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--firmware", default=None, help="the C firmware program as the controller node")
    ap.add_argument("--plant-program", default=None, help="the C plant program as the plant node")
    a = ap.parse_args(argv)
    run = SilRun(a.pulse, design={}, design_path=Path(a.design), faults_spec=a.faults, seed=a.seed,
                 mode=a.mode, t_end_s=a.t_end_s, precrash=a.precrash, occupant=a.occupant,
                 key_path=None if a.key is None else Path(a.key),
                 controller="c" if a.firmware else "python", plant="c" if a.plant_program else "python")
    try:
        run_processes(run, Path(a.out), "socketcan:vcan0",
                      firmware=Path(a.firmware) if a.firmware else None,
                      plant_program=Path(a.plant_program) if a.plant_program else None)
    except InputError as exc:
        print(f"guest: {exc}", file=sys.stderr)
        return 2
    return 0


# ------------------------------------------------------------------------------- results


def replay(log_path, design, key: bytes | None = None) -> list[tuple[int, int, bytes]]:
    """Feed the logged plant->controller frames (``ctrl_rx``) through a fresh controller node
    running the run's SecOC ``key`` (None: ``rt.secoc.TEST_KEY``; a run with ``--key`` replays
    with the same key: it verifies the frames the same way and signs its commands the same).

    Parameters
    ----------
    log_path : path
        frames.log (candump) or frames.blf of a SIL run.
    design : dict or path
        The design the run used.

    Returns
    -------
    list of (tick, frame_id, bytes)
        Every frame the fresh node sends, SilSync excluded; for a lock-step run it equals the
        logged ``ctrl_tx`` data frames bit for bit.
    """
    msgs = read_log(log_path, channel_names=dict(enumerate(ls.CHANNEL_NAMES)))
    by_tick: dict[int, list[tuple[int, bytes]]] = {}
    last = 0
    for m in msgs:
        tick = round(m.timestamp * TICKS_PER_S)
        if m.channel in ("ctrl_rx", "ctrl_tx"):
            last = max(last, tick)
        if m.channel == "ctrl_rx" and m.arbitration_id not in ls.SYNC_IDS:
            by_tick.setdefault(tick, []).append((m.arbitration_id, bytes(m.data)))
    from rt.secoc import TEST_KEY

    node = FirmwareSide(design, record_ticks=last + 1, key=TEST_KEY if key is None else key)
    out = []
    for k in range(last + 1):
        out.extend((k, fid, data) for fid, data in node.cycle(k, by_tick.get(k, ())))
    return out


def logged_commands(log_path) -> list[tuple[int, int, bytes]]:
    """The ``ctrl_tx`` data frames of a log as (tick, frame_id, bytes)."""
    return [(round(m.timestamp * TICKS_PER_S), m.arbitration_id, bytes(m.data))
            for m in read_log(log_path, channel_names=dict(enumerate(ls.CHANNEL_NAMES)))
            if m.channel == "ctrl_tx" and m.arbitration_id not in ls.SYNC_IDS]


__all__ = ["SilRun", "NodeResult", "run_in_process", "run_processes", "run_vm", "replay", "logged_commands",
           "merged_rows", "write_frames", "absolute_pulse_spec"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["guest"]:
        return _guest_main(argv[1:])
    print("usage: python -m hil.runner guest ... (the SIL runs with `activebelt sil`)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
