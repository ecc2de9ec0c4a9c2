"""The firmware side of the loop: the ``rt`` core behind frames, with a per-cycle record.

:class:`FirmwareSide` is what a controller node runs per tick, bus or no bus: the in-process loop
(``sim.frame_loop``), the SIL controller node (``hil.controller_node``), replay and the budget's
node cycle. It imports only ``rt`` and numpy, so a controller process stays light (no plant model).
"""

from __future__ import annotations

import time

import numpy as np

from rt.config import Design, load_design
from rt.core import Core, RxBatch, TxBatch
from rt.enums import ACTIVE, REF_SOURCE_NAMES

UNLIMITED_BUDGET_NS = 1 << 62
RECORD_FIELDS = ("tick", "state", "mode", "status", "faults", "f_cmd_n", "a_chest_est_mps2", "a_ref_mps2",
                 "deflection_est_m", "t_rx_ns", "t_step_ns", "t_tx_ns")
_INT_FIELDS = ("tick", "state", "mode", "status", "faults")

Frames = list[tuple[int, bytes]]


class FirmwareSide:
    """The firmware core plus the bookkeeping of one controller.

    Parameters
    ----------
    design : dict, path or rt.config.Design
    budget_ns : int or None
        Core execution budget per step (ns); None: unlimited (simulated time, replay: an overrun
        there would only say the host was busy, and would leak wall-clock timing into CtrlStatus).
    record_ticks : int
        Cycles recorded in the preallocated buffers (100 us each; later cycles run unrecorded,
        counted in ``unrecorded``).
    rx_capacity : int
        Frames the core takes per tick; more are dropped and counted (``rx.dropped``).
    start_tick : int
        Tick of ``Core.activate`` (the first cycle may run at this tick).

    Contract of :meth:`cycle` (the hot path): no I/O, no locks, never raises for any frame (ids,
    lengths, contents: ``RxBatch.push`` refuses what it cannot hold and the core checks everything
    it decodes); bounded work (at most ``rx_capacity`` pushes, one core step, at most two frames
    out); the record goes into preallocated arrays. It allocates the payload ``bytes`` it returns.
    """

    def __init__(self, design, *, budget_ns: int | None = None, record_ticks: int = 1 << 16,
                 rx_capacity: int = 32, start_tick: int = 0) -> None:
        des = design if isinstance(design, Design) else load_design(design)
        self.design = des
        self.core = Core(budget_ns=UNLIMITED_BUDGET_NS if budget_ns is None else budget_ns)
        self.core.configure(des)
        self.rx = RxBatch(rx_capacity)
        self.tx = TxBatch(8)
        self.rec = np.zeros(record_ticks, dtype=[(f, np.int64 if f in _INT_FIELDS or f.startswith("t_")
                                                  else np.float64) for f in RECORD_FIELDS])
        self.n = 0
        self.unrecorded = 0
        self.rx_rejected = 0  # payloads that are not buffers at all (RxBatch counts the rest)
        self.core.activate(start_tick)

    def cycle(self, tick: int, frames) -> Frames:
        """One controller tick: push ``frames`` (iterable of (frame_id, payload)), step the core.

        Returns
        -------
        list of (frame_id, bytes)
            The core's TxBatch, in send order.
        """
        t0 = time.perf_counter_ns()
        rx, tx, core = self.rx, self.tx, self.core
        push = rx.push
        for fid, data in frames:
            try:
                n = len(data)
            except TypeError:  # not a buffer at all: refuse like RxBatch.push refuses bad arguments
                self.rx_rejected += 1
                continue
            push(fid, data, n)  # a full batch or a bad frame is counted by the batch itself
        status = core.step(tick, rx, tx)
        out = [(int(tx.ids[i]), bytes(tx.rows[i][: int(tx.lengths[i])])) for i in range(tx.count)]
        dt = time.perf_counter_ns() - t0
        i = self.n
        if i < len(self.rec):
            r = self.rec[i]
            st = core.state
            r["tick"], r["state"], r["mode"] = tick, st, core.mode
            r["status"], r["faults"] = status, core.faults
            r["f_cmd_n"], r["a_chest_est_mps2"] = core.f_cmd_n, core.a_chest_est_mps2
            r["a_ref_mps2"] = core.a_ref_mps2 if st == ACTIVE else 0.0
            r["deflection_est_m"], r["t_step_ns"] = core.deflection_est_m, dt
            self.n = i + 1
        else:
            self.unrecorded += 1
        return out

    def record_io(self, rx_ns: int, tx_ns: int) -> None:
        """Store the bus glue's receive and send times (ns) of the cycle just run."""
        i = self.n - 1
        if 0 <= i < len(self.rec) and self.unrecorded == 0:
            self.rec[i]["t_rx_ns"], self.rec[i]["t_tx_ns"] = rx_ns, tx_ns

    def records(self) -> np.ndarray:
        """The recorded cycles (a structured array view, fields ``RECORD_FIELDS``)."""
        return self.rec[: self.n]

    def counters(self) -> dict:
        """The core's and the batch's counters (JSON-able)."""
        core = self.core
        return {"rx_e2e_errors": core.rx_e2e_errors, "rx_repeated": core.rx_repeated,
                "rx_ignored": core.rx_ignored, "tx_errors": core.tx_errors,
                "tick_slips": core.tick_slips, "overruns": core.overruns,
                "faults_seen": core.faults_seen, "rx_rejected": self.rx_rejected + self.rx.rejected,
                "rx_dropped": self.rx.dropped, "precrash_rejected": core.precrash_rejected,
                # what the reference used (CtrlStatus_RefSource): the last plan's, NONE if no crash
                "ref_source": REF_SOURCE_NAMES[core.reference.source]}
