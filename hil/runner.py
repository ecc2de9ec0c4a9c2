"""SIL runner: the plant node and the controller node over a CAN bus, lock-step or real time.

Ways to run (``SilRun.bus``):

* ``virtual`` (python-can's in-process bus): both nodes in this process. Lock-step alternates them
  per tick; real time runs both on one thread's absolute-deadline schedule.
* ``socketcan:CHANNEL`` or any python-can interface: the nodes are two processes
  (``python -m hil.plant_node`` / ``python -m hil.controller_node``), lock-step through the
  ``SilSync`` handshake (``hil.lockstep``) or each on its own absolute deadlines (real time).
* ``vm``: the two-process lock-step run inside the QEMU guest on its real vcan0 (``hil.vm``); the
  guest writes the node files into the out folder and the host assembles them.

Each node leaves its records (truth or controller cycles, every frame it saw, counters) as an
``.npz``; :func:`assemble` turns the pair into the trace, the summary figures and frames.log/BLF,
the same way whatever the transport, so lock-step runs give identical traces over every bus.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil import lockstep as ls
from sim.errors import InputError

# hil.plant_node (the model: scipy, sympy) and hil.controller_node are imported where used, so a
# controller process or the guest's launcher does not pay for the plant's imports (tens of
# seconds under QEMU TCG).

REPO = Path(__file__).resolve().parents[1]
T_IMPORT = time.monotonic()  # for the node processes' wall-time report
LOCKSTEP_TIMEOUT_S = 60.0  # silence after which a lock-step peer counts as gone (TCG guests are slow)
READY_PERIOD_S = 0.05
REALTIME_START_S = 3.0  # two processes: both import numpy/scipy before the common start time


@dataclass
class SilRun:
    """One SIL run's inputs. ``design_path`` must exist for process and vm runs (the nodes load it)."""

    pulse_spec: str
    design: dict
    design_path: Path | None = None
    faults_spec: str = ""
    seed: int = 1
    mode: str = "lockstep"
    bus: str = "virtual"
    t_end_s: float | None = None

    def pulse(self):
        from sim.pulses import parse_pulse

        p = parse_pulse(self.pulse_spec)
        return p.with_duration(self.t_end_s) if self.t_end_s is not None else p

    def faults(self):
        from hil.faults import parse_faults

        return parse_faults(self.faults_spec)


@dataclass
class NodeResult:
    """What one node leaves: arrays by name and JSON-able counters."""

    arrays: dict[str, np.ndarray]
    info: dict = field(default_factory=dict)

    def save(self, path: Path) -> None:
        np.savez(path, info=np.array(json.dumps(self.info, sort_keys=True)), **self.arrays)

    @classmethod
    def load(cls, path: Path) -> NodeResult:
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files if k != "info"}
                info = json.loads(str(z["info"]))
        except OSError as exc:
            raise InputError(f"SIL node output {path} missing or unreadable: {exc}") from None
        return cls(arrays, info)


# ------------------------------------------------------------------------------- node sides


class _Side:
    """Bus glue of one node: pending rx frames, the frame record, the link injector, the SilSync."""

    rx_ch = tx_ch = 0

    def __init__(self, port: ls.BusPort, link, own_id: int, peer_id: int) -> None:
        self.port, self.link = port, link
        self.sync = ls.SyncCodec(own_id, peer_id)
        self.record = ls.FrameRecord()
        self.pending: list[tuple[int, bytes]] = []
        self._rx_tick = 0

    def _sink(self, fid: int, data: bytes) -> None:
        if fid in ls.SYNC_IDS:
            if self.sync.decode(data)[1] != ls.READY:  # READY repeats a variable number of times
                self.record.rows.append((self._rx_tick, self.rx_ch, fid, data))
            return
        self.pending.append((fid, data))

    def take(self, tick: int) -> list[tuple[int, bytes]]:
        rx, self.pending = self.pending, []
        self.record.add(tick, self.rx_ch, rx)
        return rx

    def send(self, tick: int, produced, *, sync_phase: int | None) -> int:
        """Log ``produced``, apply the link's faults, send; then the SilSync (lock-step)."""
        self.record.add(tick, self.tx_ch, produced)
        wire = self.link.apply(tick, produced) if self.link is not None else produced
        for fid, data in wire:
            self.port.send(fid, data)
        if sync_phase is not None:
            s = self.sync.encode(tick, sync_phase, len(wire))
            self.record.rows.append((tick, self.tx_ch, self.sync.own_id, s))
            self.port.send(self.sync.own_id, s)
        return len(wire)

    def collect(self, tick: int, rx_tick: int, timeout_s: float = LOCKSTEP_TIMEOUT_S) -> int:
        """Lock-step: receive until the peer's SilSync(tick); frames are consumed at ``rx_tick``."""
        self._rx_tick = rx_tick
        return ls.wait_sync(self.port.recv, self.sync, tick, self._sink, timeout_s=timeout_s)

    def drain(self, rx_tick: int) -> None:
        self._rx_tick = rx_tick
        self.port.drain(self._sink)

    def link_counts(self) -> dict:
        return dict(self.link.counts) if self.link is not None else {}


class PlantSide(_Side):
    rx_ch, tx_ch = ls.PLANT_RX, ls.PLANT_TX

    def __init__(self, node, port, link) -> None:
        super().__init__(port, link, ls.PLANT_SYNC_ID, ls.CTRL_SYNC_ID)
        self.node = node

    def tick(self, k: int, lockstep: bool) -> None:
        out = self.node.step(k, self.take(k))
        last = k == self.node.n_ticks - 1
        self.send(k, out, sync_phase=(ls.END if last else ls.RUN) if lockstep else None)

    def result(self, pacer: ls.Pacer | None = None) -> NodeResult:
        n = self.node
        arrays = dict(n.truth(), **self.record.arrays())
        info = {"role": "plant", "cmd_rx": n.cmd_rx, "failed_at": n.failed_at, "link": self.link_counts(),
                "clamped_encodes": n.clamped,
                "bus_stats": vars(self.port.stats), "pending_delayed": self.link.pending if self.link else 0}
        if pacer is not None:
            info["pacer"] = pacer.figures()
        return NodeResult(arrays, info)


class CtrlSide(_Side):
    rx_ch, tx_ch = ls.CTRL_RX, ls.CTRL_TX

    def __init__(self, node, port, link) -> None:
        super().__init__(port, link, ls.CTRL_SYNC_ID, ls.PLANT_SYNC_ID)
        self.node = node
        self.rx_ns = 0

    def tick(self, k: int, sync_phase: int | None) -> None:
        out = self.node.cycle(k, self.take(k))  # times itself (ControllerNode.rec t_step_ns)
        t1 = time.perf_counter_ns()
        self.send(k, out, sync_phase=sync_phase)
        self.node.record_io(self.rx_ns, time.perf_counter_ns() - t1)

    def result(self, pacer: ls.Pacer | None = None) -> NodeResult:
        core = self.node.core
        rec = self.node.records()
        arrays = {f"ctrl_{k}": rec[k].copy() for k in rec.dtype.names}
        arrays["core_step_ns"] = core.timer.samples()
        arrays.update(self.record.arrays())
        info = {"role": "ctrl", "link": self.link_counts(), "bus_stats": vars(self.port.stats),
                "core": {"rx_e2e_errors": core.rx_e2e_errors, "rx_repeated": core.rx_repeated,
                         "rx_ignored": core.rx_ignored, "tx_errors": core.tx_errors,
                         "tick_slips": core.tick_slips, "overruns": core.overruns,
                         "faults_seen": core.faults_seen, "rx_rejected": self.node.rx_rejected,
                         "rx_dropped": self.node.rx.dropped},
                "pending_delayed": self.link.pending if self.link else 0}
        if pacer is not None:
            info["pacer"] = pacer.figures()
        return NodeResult(arrays, info)


# ------------------------------------------------------------------------------- loops


def plant_lockstep(side: PlantSide, timeout_s: float = LOCKSTEP_TIMEOUT_S) -> None:
    """Two-process plant loop: wait for READY, then per tick step, send, wait for SilSyncCtrl(k)."""
    ls.wait_ready(side.port.recv, side.sync, timeout_s=timeout_s)
    n = side.node.n_ticks
    for k in range(n):
        side.tick(k, lockstep=True)
        side.collect(k, k + 1, timeout_s)
    side.take(n)  # the controller's last output: logged, never consumed


def ctrl_lockstep(side: CtrlSide, timeout_s: float = LOCKSTEP_TIMEOUT_S) -> None:
    """Two-process controller loop: announce READY until tick 0 arrives, then run until END."""
    t_end = time.monotonic() + timeout_s
    while True:
        # a throw-away codec: READY repeats a variable number of times and must not move the
        # SilSync counter (the logs of two runs must be identical)
        ready = ls.SyncCodec(side.sync.own_id, side.sync.peer_id).encode(0, ls.READY)
        side.port.send(side.sync.own_id, ready)
        try:
            phase = side.collect(0, 0, READY_PERIOD_S)
            break
        except ls.SyncTimeout:
            if time.monotonic() > t_end:
                raise
    k = 0
    while True:
        side.rx_ns = 0
        side.tick(k, phase)
        if phase == ls.END:
            return
        k += 1
        t0 = time.perf_counter_ns()
        phase = side.collect(k, k, timeout_s)
        side.rx_ns = time.perf_counter_ns() - t0  # includes waiting for the plant


def run_in_process(run: SilRun) -> tuple[NodeResult, NodeResult]:
    """Both nodes in this process over two python-can ``virtual`` buses on a private channel."""
    import uuid

    import can

    from hil.controller_node import ControllerNode
    from hil.plant_node import PlantNode

    pulse, faults = run.pulse(), run.faults()
    chan = f"activebelt-sil-{uuid.uuid4().hex[:8]}"  # concurrent runs must not hear each other
    with can.Bus(interface="virtual", channel=chan) as bp, can.Bus(interface="virtual", channel=chan) as bc:
        plant = PlantSide(PlantNode(pulse, run.design, seed=run.seed, faults=faults), ls.BusPort(bp),
                          ls.make_link(faults, "plant->ctrl", run.seed))
        realtime = run.mode == "realtime"
        ctrl = CtrlSide(ControllerNode(run.design, budget_ns=_budget(realtime)), ls.BusPort(bc),
                        ls.make_link(faults, "ctrl->plant", run.seed))
        n = plant.node.n_ticks
        if not realtime:
            for k in range(n):
                plant.tick(k, lockstep=True)
                phase = ctrl.collect(k, k, 1.0)
                ctrl.tick(k, phase)
                plant.collect(k, k + 1, 1.0)
            plant.take(n)  # the controller's last output: logged, never consumed
            return plant.result(), ctrl.result()
        pacer = ls.Pacer(time.monotonic_ns() + 1_000_000, n)
        for k in range(n):
            pacer.wait(k)
            plant.drain(k)
            plant.tick(k, lockstep=False)
            t0 = time.perf_counter_ns()
            ctrl.drain(k)
            ctrl.rx_ns = time.perf_counter_ns() - t0
            ctrl.tick(k, None)
            pacer.done(k)
        plant.drain(n)
        plant.take(n)  # the controller's last output: logged, never consumed
        return plant.result(), ctrl.result(pacer)  # one thread: one schedule


def _budget(realtime: bool) -> int | None:
    from rt.timing import BUDGET_NS

    return BUDGET_NS if realtime else None


# ------------------------------------------------------------------------------- processes


def add_node_arguments(ap: argparse.ArgumentParser, *, plant: bool) -> None:
    """Command-line options of ``python -m hil.plant_node`` / ``hil.controller_node``."""
    from hil.bus import SPEC_HELP

    ap.add_argument("--bus", required=True, help=SPEC_HELP)
    ap.add_argument("--design", required=True, help="design.json")
    if plant:
        ap.add_argument("--pulse", default="ncap56")
        ap.add_argument("--t-end-s", type=float, default=None, help="pulse window end (s)")
    else:
        ap.add_argument("--ticks", type=int, default=None,
                        help="real time: ticks to run (default: until interrupted)")
    ap.add_argument("--faults", default="", help="fault spec (hil/faults.py) for this node's outgoing link")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--lockstep", action="store_true", help="SilSync handshake with the peer node")
    ap.add_argument("--start-ns", type=int, default=None,
                    help="real time: CLOCK_MONOTONIC ns of tick 0 (default: now + 0.1 s)")
    ap.add_argument("--phase-us", type=float, default=0.0, help="real time: offset of this node's ticks (us)")
    ap.add_argument("--timeout-s", type=float, default=LOCKSTEP_TIMEOUT_S)
    ap.add_argument("--out", required=True, help="folder for the node's .npz (and frames.log)")


def run_node_process(role: str, args) -> int:
    """Main of one node process; writes ``<out>/<role>.npz``. Errors -> one line, exit 2."""
    import can

    from hil.bus import open_bus, parse_bus_spec
    from hil.faults import parse_faults
    from rt.config import load_design

    try:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        design = load_design(args.design)
        faults = parse_faults(args.faults)
        spec = parse_bus_spec(args.bus)
        if spec.kind in ("vm", "virtual"):
            raise InputError(f"--bus {args.bus}: a node process needs a shared bus (socketcan, pcan, ...)")
        if role == "plant":
            from sim.pulses import parse_pulse

            pulse = parse_pulse(args.pulse)  # bad input fails here, before the bus opens
            if args.t_end_s is not None:
                pulse = pulse.with_duration(args.t_end_s)
        bus = open_bus(spec)
    except (InputError, ValueError, OSError) as exc:
        print(f"{role} node: error: {exc}", file=sys.stderr)
        return 2
    side = pacer = None
    try:
        port = ls.BusPort(bus)
        realtime = not args.lockstep
        if role == "plant":
            from hil.plant_node import PlantNode

            side = PlantSide(PlantNode(pulse, design, seed=args.seed, faults=faults), port,
                             ls.make_link(faults, "plant->ctrl", args.seed))
            n = side.node.n_ticks
        else:
            from hil.controller_node import ControllerNode

            side = CtrlSide(ControllerNode(design, budget_ns=_budget(realtime)), port,
                            ls.make_link(faults, "ctrl->plant", args.seed))
            n = args.ticks
        pacer = None
        t_loop = time.monotonic()
        if not realtime:
            (plant_lockstep if role == "plant" else ctrl_lockstep)(side, args.timeout_s)
        else:
            start = args.start_ns if args.start_ns is not None else time.monotonic_ns() + 100_000_000
            pacer = ls.Pacer(start + int(args.phase_us * 1e3), n if n is not None else 1 << 20)
            _realtime_loop(side, pacer, n)
        res = side.result(pacer)
        res.info["loop_wall_s"] = round(time.monotonic() - t_loop, 3)
        res.info["process_wall_s"] = round(time.monotonic() - T_IMPORT, 3)
        res.save(out / f"{role}.npz")
        if role == "ctrl" and not args.lockstep:
            write_frames(side.record.rows, out / "frames")  # a stand-alone controller keeps its own log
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


def _realtime_loop(side, pacer: ls.Pacer, n: int | None) -> None:
    k = 0
    while n is None or k < n:
        pacer.wait(k)
        t0 = time.perf_counter_ns()
        side.drain(k)
        if isinstance(side, PlantSide):
            side.tick(k, lockstep=False)
        else:
            side.rx_ns = time.perf_counter_ns() - t0
            side.tick(k, None)
        pacer.done(k)
        k += 1


def run_processes(run: SilRun, out: Path, bus: str, *,
                  timeout_s: float = 600.0) -> tuple[NodeResult, NodeResult]:
    """The two nodes as separate processes on ``bus`` (python-can spec, e.g. ``socketcan:vcan0``)."""
    if run.design_path is None:
        raise ValueError("run_processes needs run.design_path")
    out.mkdir(parents=True, exist_ok=True)
    for role in ("plant", "ctrl"):
        (out / f"{role}.npz").unlink(missing_ok=True)
    common = ["--bus", bus, "--design", str(run.design_path), "--faults", run.faults_spec,
              "--seed", str(run.seed), "--out", str(out)]
    plant_args = ["--pulse", run.pulse_spec] + (["--t-end-s", repr(run.t_end_s)] if run.t_end_s else [])
    if run.mode == "lockstep":
        common.append("--lockstep")
        ctrl_args: list[str] = []
    else:
        start = time.monotonic_ns() + int(REALTIME_START_S * 1e9)
        common += ["--start-ns", str(start)]
        ctrl_args = ["--ticks", str(run.pulse().a_mps2.size), "--phase-us", "50"]
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    procs = {
        "ctrl": subprocess.Popen([sys.executable, "-m", "hil.controller_node", *common, *ctrl_args],
                                 cwd=REPO, env=env, stderr=subprocess.PIPE, text=True),
        "plant": subprocess.Popen([sys.executable, "-m", "hil.plant_node", *common, *plant_args],
                                  cwd=REPO, env=env, stderr=subprocess.PIPE, text=True),
    }
    errors = []
    try:
        for role, p in procs.items():
            _, err = p.communicate(timeout=timeout_s)
            if p.returncode:
                errors.append(f"{role} node exit {p.returncode}: {err.strip()[-500:]}")
    except subprocess.TimeoutExpired:
        errors.append(f"the SIL node processes did not finish within {timeout_s:g} s")
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    if errors:
        raise InputError("; ".join(errors))
    return NodeResult.load(out / "plant.npz"), NodeResult.load(out / "ctrl.npz")


def run_vm(run: SilRun, out: Path, *, timeout_s: float = 600.0) -> tuple[NodeResult, NodeResult, dict]:
    """The two-process lock-step run inside the QEMU guest on its vcan0; returns results + guest info."""
    from hil.vm import VmUnavailable, run_in_vm
    from sim.model.clib import load

    if run.design_path is None:
        raise ValueError("run_vm needs run.design_path")
    load()  # the guest's root is read-only: the plant library must already be built on the host
    raw = Path(out).resolve() / "vm_nodes"
    raw.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "hil.runner", "guest", "--pulse", run.pulse_spec, "--design",
            str(Path(run.design_path).resolve()), "--faults", run.faults_spec, "--seed", str(run.seed),
            "--mode", run.mode, "--out", str(raw)]
    if run.t_end_s is not None:
        argv += ["--t-end-s", repr(run.t_end_s)]
    try:
        res = run_in_vm(argv, cwd=str(REPO), env=_guest_env(), out_dir=raw, timeout_s=timeout_s)
    except VmUnavailable as exc:
        raise InputError(f"--bus vm: {exc}") from None
    if res.returncode:
        raise InputError(f"--bus vm: the guest run failed (exit {res.returncode}): "
                         f"{(res.stderr_text or res.stdout_text).strip()[-600:]}")
    info = {"kernel": res.kernel_version, "guest_wall_s": round(res.wall_s, 2)}
    return NodeResult.load(raw / "plant.npz"), NodeResult.load(raw / "ctrl.npz"), info


def _guest_env() -> dict[str, str]:
    """Environment of the guest run: the host's plant-library cache (the guest root is read-only,
    so nothing may need compiling there) and OpenBLAS pinned to its AVX2 kernels (``Haswell``):
    OpenBLAS picks its kernels by CPU, and the observer's matrix-vector products must round the
    same way as on the host for the traces to be identical (AVX-512 and AVX2 kernels of this
    OpenBLAS give the same double results; the SSE3 ones do not)."""
    from sim.model.clib import cache_dir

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
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    run = SilRun(a.pulse, design={}, design_path=Path(a.design), faults_spec=a.faults, seed=a.seed,
                 mode=a.mode, t_end_s=a.t_end_s)
    try:
        run_processes(run, Path(a.out), "socketcan:vcan0")
    except InputError as exc:
        print(f"guest: {exc}", file=sys.stderr)
        return 2
    return 0


# ------------------------------------------------------------------------------- results


def merged_rows(plant: NodeResult, ctrl: NodeResult) -> list[tuple[int, int, int, bytes]]:
    """Both nodes' frame rows in one deterministic order: by tick, then channel (plant_rx,
    plant_tx, ctrl_rx, ctrl_tx: the causal order inside a tick), then as recorded."""
    rows = ls.rows_from_arrays(plant.arrays) + ls.rows_from_arrays(ctrl.arrays)
    order = sorted(range(len(rows)), key=lambda i: (rows[i][0], rows[i][1], i))
    return [rows[i] for i in order]


def write_frames(rows, base: Path) -> None:
    """``<base>.log`` (candump) and ``<base>.blf`` of the rows (timestamps = tick * 100 us)."""
    from hil.framelog import FrameLogger

    with FrameLogger(base, channels=ls.CHANNEL_NAMES) as log:
        for tick, ch, fid, data in rows:
            log.log(tick, ls.CHANNEL_NAMES[ch], fid, data, is_rx=ch in (ls.PLANT_RX, ls.CTRL_RX))


def replay(log_path, design) -> list[tuple[int, int, bytes]]:
    """Feed the logged plant->controller frames (``ctrl_rx``) through a fresh controller node.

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
    from hil.controller_node import ControllerNode
    from hil.framelog import read_log

    msgs = read_log(log_path, channel_names=dict(enumerate(ls.CHANNEL_NAMES)))
    by_tick: dict[int, list[tuple[int, bytes]]] = {}
    last = 0
    for m in msgs:
        tick = round(m.timestamp * 10_000)
        if m.channel in ("ctrl_rx", "ctrl_tx"):
            last = max(last, tick)
        if m.channel == "ctrl_rx" and m.arbitration_id not in ls.SYNC_IDS:
            by_tick.setdefault(tick, []).append((m.arbitration_id, bytes(m.data)))
    node = ControllerNode(design, record_ticks=last + 1)
    out = []
    for k in range(last + 1):
        out.extend((k, fid, data) for fid, data in node.cycle(k, by_tick.get(k, ())))
    return out


def logged_commands(log_path) -> list[tuple[int, int, bytes]]:
    """The ``ctrl_tx`` data frames of a log as (tick, frame_id, bytes)."""
    from hil.framelog import read_log

    return [(round(m.timestamp * 10_000), m.arbitration_id, bytes(m.data))
            for m in read_log(log_path, channel_names=dict(enumerate(ls.CHANNEL_NAMES)))
            if m.channel == "ctrl_tx" and m.arbitration_id not in ls.SYNC_IDS]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["guest"]:
        return _guest_main(argv[1:])
    print("usage: python -m hil.runner guest ... (the SIL runs with `activebelt sil`)", file=sys.stderr)
    return 2



if __name__ == "__main__":
    sys.exit(main())
