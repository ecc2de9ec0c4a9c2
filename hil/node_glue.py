"""Bus glue of the SIL nodes: each node's side of the bus, its lock-step and real-time loops.

A node is a pure per-tick object (``sim.loop.plant_side.PlantSide`` or
``sim.loop.firmware_side.FirmwareSide``);
its bus side here owns what the bus adds: the pending received frames, the record of every frame
the node saw, the link's fault injector and the SilSync handshake (``hil.lockstep``). Each node
leaves its records as a :class:`NodeResult` (an ``.npz``), which ``hil.runner`` assembles the same
way whatever the transport.
"""

from __future__ import annotations

import gc
import json
import os
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil import lockstep as ls
from hil.framelog import FrameLogger
from rt.errors import InputError
from rt.timing import BUDGET_NS

LOCKSTEP_TIMEOUT_S = 60.0  # silence after which a lock-step peer counts as gone (TCG guests are slow)
READY_PERIOD_S = 0.05
#: a peer's start-up is waited for this many times the lock-step timeout: in a TCG guest on a loaded
#: host a Python node's imports alone can take longer than LOCKSTEP_TIMEOUT_S (silence once running is
#: still a gone peer after timeout_s)
START_TIMEOUT_FACTOR = 3


def budget_ns(realtime: bool) -> int | None:
    """The core's execution budget: the firmware's in real time, unlimited in simulated time."""
    return BUDGET_NS if realtime else None


@dataclass
class NodeResult:
    """What one node leaves: arrays by name and JSON-able counters."""

    arrays: dict[str, np.ndarray]
    info: dict = field(default_factory=dict)

    def save(self, path: Path) -> None:
        """Write ``path`` (.npz) whole or not at all: a temporary name, then a rename (an interrupted
        node must not leave a truncated file that looks like a result)."""
        path = Path(path)
        tmp = path.with_name(f".tmp-{os.getpid()}.{path.name}")
        try:
            with open(tmp, "wb") as f:
                np.savez(f, info=np.array(json.dumps(self.info, sort_keys=True)), **self.arrays)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    @classmethod
    def load(cls, path: Path) -> NodeResult:
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files if k != "info"}
                info = json.loads(str(z["info"]))
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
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
        """Log ``produced``, apply the link's faults, send; then the SilSync (lock-step).

        The bus recorder's rows (channels ``bus`` and ``attack``) are every frame this side puts
        on the bus, as it goes out: the log does not depend on what a receiver had room for.
        """
        self.record.add(tick, self.tx_ch, produced)
        if self.link is not None:
            wire = self.link.apply(tick, produced)
            flags = self.link.attack_flags
        else:
            wire, flags = produced, ()
        rows, port = self.record.rows, self.port
        for i, (fid, data) in enumerate(wire):
            rows.append((tick, ls.ATTACK if flags and flags[i] else ls.BUS, fid, data))
            port.send(fid, data)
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


class PlantBusSide(_Side):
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
                "secoc_key": "TEST KEY (insecure)" if n.frames.auth.insecure else "key set",
                "clamped_encodes": n.clamped,
                "bus_stats": vars(self.port.stats), "pending_delayed": self.link.pending if self.link else 0}
        if pacer is not None:
            info["pacer"] = pacer.figures()
        return NodeResult(arrays, info)


class CtrlBusSide(_Side):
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
                "core": self.node.counters(),
                "pending_delayed": self.link.pending if self.link else 0}
        if pacer is not None:
            info["pacer"] = pacer.figures()
        return NodeResult(arrays, info)


# ------------------------------------------------------------------------------- loops


def plant_lockstep(side: PlantBusSide, timeout_s: float = LOCKSTEP_TIMEOUT_S) -> None:
    """Two-process plant loop: wait for READY, then per tick step, send, wait for SilSyncCtrl(k)."""
    ls.wait_ready(side.port.recv, side.sync, timeout_s=START_TIMEOUT_FACTOR * timeout_s)
    n = side.node.n_ticks
    for k in range(n):
        side.tick(k, lockstep=True)
        side.collect(k, k + 1, timeout_s)
    side.take(n)  # the controller's last output: logged, never consumed


def ctrl_lockstep(side: CtrlBusSide, timeout_s: float = LOCKSTEP_TIMEOUT_S) -> None:
    """Two-process controller loop: announce READY until tick 0 arrives (the plant's start-up: up to
    ``START_TIMEOUT_FACTOR * timeout_s``), then run until END."""
    t_end = time.monotonic() + START_TIMEOUT_FACTOR * timeout_s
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


RT_PRIORITY = 10  # SCHED_FIFO priority of a real-time node: above every SCHED_OTHER task, below the kernel's
#: busy-wait before a deadline of a Python node under SCHED_FIFO (ns). A node must not spin most of
#: each period: the kernel throttles real-time tasks that take more than sched_rt_runtime_us of every
#: sched_rt_period_us (95 % by default), which stops a spinning node for ~50 ms once a second, and a
#: Python node's own work takes most of a tick already.
FIFO_SPIN_NS = 10_000
#: busy-wait before each deadline of a compiled node program (the C firmware, the C plant) and of the
#: host floor measured on its core (ns; ``ab_io_wait_until`` in ``sim/codegen/templates/ab_clock.h.in``).
#: Sleeping alone, a SCHED_FIFO loop on this project's 2-core VM wakes 24 us late at the median and
#: 55-90 us at p99 (the host floor with no spin), and the C plant's heaviest ticks take 45-80 us of
#: work: together they overran 2-6 % of the ticks. With 50 us of spin a program sleeps through the rest
#: of the tick after its work: busy 80 % of its core at 30 us of work, and throttled (the 95 % above)
#: only where its work averages more than 45 us over a whole second; the C plant's averages 30 us over
#: a crash, the C firmware's under 5 us.
PROGRAM_SPIN_NS = 50_000


def node_spins_ns(run) -> dict[str, tuple[int, int]]:
    """The busy-wait before each deadline (ns) of each node of a real-time process run (``run``: a
    ``hil.runner.SilRun``), by role (``plant``, ``ctrl``), as (under ``SCHED_FIFO``, without it): a
    compiled program's ``PROGRAM_SPIN_NS`` either way (``--spin-us``), a Python node's ``FIFO_SPIN_NS``
    or ``ls.Pacer``'s ``SPIN_NS`` (its own choice once it knows what it was granted:
    ``hil.node_process``). The host floor on a node's core waits the same way
    (``hil.host_floor.measure_for_run``)."""
    program, python = (PROGRAM_SPIN_NS, PROGRAM_SPIN_NS), (FIFO_SPIN_NS, ls.SPIN_NS)
    plant_c = run.plant == "c"
    return {"plant": program if plant_c else python,
            "ctrl": program if plant_c and run.controller == "c" else python}


def realtime_host(cpu: int | None, priority: int = RT_PRIORITY) -> dict:
    """Pin this process to ``cpu`` and ask for ``SCHED_FIFO`` ``priority``; never raises.

    Parameters
    ----------
    cpu : int or None
        Core to run on (None: leave the affinity as it is).
    priority : int
        ``SCHED_FIFO`` priority, 1..99; 0 keeps ``SCHED_OTHER`` without asking.

    Returns
    -------
    dict
        ``affinity`` (the cores this process may run on afterwards), ``affinity_note`` (what was
        asked and, on refusal, why) and ``priority`` (``"SCHED_FIFO 10"`` or ``"SCHED_OTHER, FIFO
        refused: <reason>"``): a host that refuses either runs on as it was, and says so.
    """
    note = "unchanged"
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            note = f"pinned to core {cpu}"
        except (OSError, AttributeError, ValueError) as exc:
            note = f"pinning to core {cpu} refused: {exc}"
    try:
        affinity = sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError):
        affinity = []
    if priority <= 0:
        prio = "SCHED_OTHER (FIFO not asked)"
    else:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            prio = f"SCHED_FIFO {priority}"
        except (OSError, AttributeError, ValueError) as exc:
            prio = f"SCHED_OTHER, FIFO refused: {exc}"
    return {"affinity": affinity, "affinity_note": note, "priority": prio}


def fifo_granted(host: dict) -> bool:
    """Whether ``realtime_host`` got ``SCHED_FIFO``."""
    return host.get("priority", "").startswith("SCHED_FIFO")


def leave_realtime() -> None:
    """Back to ``SCHED_OTHER`` once the loop is over (writing files must not hold a core)."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def realtime_loop(side, pacer: ls.Pacer, n: int | None) -> None:
    """One node on its absolute deadlines for ``n`` ticks (None: until interrupted).

    Everything configured so far is frozen out of the collector and the collector is off during the
    loop (a collection costs milliseconds: a burst of overruns); it is back on afterwards.
    """
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        k = 0
        while n is None or k < n:
            pacer.wait(k)
            t0 = time.perf_counter_ns()
            side.drain(k)
            if isinstance(side, PlantBusSide):
                side.tick(k, lockstep=False)
            else:
                side.rx_ns = time.perf_counter_ns() - t0
                side.tick(k, None)
            pacer.done(k)
            k += 1
    finally:
        gc.enable()
        gc.unfreeze()


def merged_rows(plant: NodeResult, ctrl: NodeResult) -> list[tuple[int, int, int, bytes]]:
    """Both nodes' frame rows in one deterministic order: by tick, then channel (plant_rx,
    plant_tx, ctrl_rx, ctrl_tx: the causal order inside a tick), then as recorded."""
    rows = ls.rows_from_arrays(plant.arrays) + ls.rows_from_arrays(ctrl.arrays)
    order = sorted(range(len(rows)), key=lambda i: (rows[i][0], rows[i][1], i))
    return [rows[i] for i in order]


def write_frames(rows, base: Path, *, key_label: str = "TEST KEY (insecure)") -> None:
    """``<base>.log`` (candump) and ``<base>.blf`` of the rows (timestamps = tick * 100 us); the
    sidecar ``<base>.json`` names the SecOC key the run used (``key_label``: never the key itself)."""
    meta = {"log": "activebelt SIL frames", "secoc_key": key_label}
    with FrameLogger(base, channels=ls.CHANNEL_NAMES, metadata=meta) as log:
        for tick, ch, fid, data in rows:
            log.log(tick, ls.CHANNEL_NAMES[ch], fid, data, is_rx=ch in (ls.PLANT_RX, ls.CTRL_RX))


