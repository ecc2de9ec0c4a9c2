"""The SIL controller node: the rt firmware core behind CAN frames, with per-cycle records.

Per tick k: the frames received since tick k-1 go into the core's preallocated ``RxBatch``,
``Core.step(k)`` decodes, estimates, decides and encodes, and the ``TxBatch`` frames are sent. The
pure :meth:`ControllerNode.cycle` does the first two; the bus glue (``hil.runner``) receives and
sends and reports its times through :meth:`ControllerNode.record_io`. Because ``cycle`` is a pure
function of the tick and the frames, a logged run can be replayed through a fresh node
(:func:`hil.runner.replay`) and must give the logged commands bit for bit.

Lock-step runs (simulated time) configure the core with an unlimited execution budget: an
overrun there would only say the host was busy, and it would leak wall-clock timing into
CtrlStatus frames (overrun count, OVERRUN fault bit) and break replay. The step times are still
measured and reported. Real-time runs use the core's budget (``rt.timing.BUDGET_NS``).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from rt.config import Design, load_design
from rt.core import Core, RxBatch, TxBatch
from rt.state_machine import ACTIVE

UNLIMITED_BUDGET_NS = 1 << 62
RECORD_FIELDS = ("tick", "state", "mode", "status", "faults", "f_cmd_n", "a_chest_est_mps2", "a_ref_mps2",
                 "deflection_est_m", "t_rx_ns", "t_step_ns", "t_tx_ns")


class ControllerNode:
    """The firmware core plus the bookkeeping of one controller process.

    Parameters
    ----------
    design : dict, path or rt.config.Design
    budget_ns : int or None
        Core execution budget per step (ns); None: unlimited (lock-step, replay).
    record_ticks : int
        Cycles recorded in the preallocated buffers (100 us each; later cycles run unrecorded,
        counted in ``unrecorded``).
    rx_capacity : int
        Frames the node takes per tick; more are dropped and counted (``rx.dropped``).
    start_tick : int
        Tick of ``Core.activate`` (the first cycle may run at this tick).

    Real-time contract of :meth:`cycle` (the hot path): no I/O, no locks, never raises for any
    frame (ids, lengths, contents: ``RxBatch.push`` refuses what it cannot hold and the core
    checks everything it decodes); bounded work (at most ``rx_capacity`` pushes, one core step,
    at most two frames out); writes its record into preallocated arrays. It allocates only the
    payload ``bytes`` it returns (python-can needs its own objects anyway).
    """

    def __init__(self, design, *, budget_ns: int | None = None, record_ticks: int = 1 << 16,
                 rx_capacity: int = 32, start_tick: int = 0) -> None:
        des = design if isinstance(design, Design) else load_design(design)
        self.design = des
        self.core = Core(budget_ns=UNLIMITED_BUDGET_NS if budget_ns is None else budget_ns)
        self.core.configure(des)
        self.rx = RxBatch(rx_capacity)
        self.tx = TxBatch(8)
        self.rec = np.zeros(record_ticks, dtype=[(f, np.int64 if f in ("tick", "state", "mode", "status",
                                                                         "faults") or f.startswith("t_")
                                                  else np.float64) for f in RECORD_FIELDS])
        self.n = 0
        self.unrecorded = 0
        self.rx_rejected = 0
        self.core.activate(start_tick)

    def cycle(self, tick: int, frames) -> list[tuple[int, bytes]]:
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
            if not push(fid, data, n):
                self.rx_rejected += 1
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
        """Store the glue's receive and send times (ns) of the cycle just run."""
        i = self.n - 1
        if 0 <= i < len(self.rec) and self.unrecorded == 0:
            self.rec[i]["t_rx_ns"], self.rec[i]["t_tx_ns"] = rx_ns, tx_ns

    def records(self) -> np.ndarray:
        """The recorded cycles (a structured array view, fields ``RECORD_FIELDS``)."""
        return self.rec[: self.n]


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.controller_node --bus SPEC --design FILE [--lockstep] [--ticks N] --out DIR``.

    Against real hardware (e.g. ``--bus pcan:PCAN_USBBUS1`` and a real actuator) run it without
    ``--lockstep``: the core then runs on the host clock at 10 kHz with absolute deadlines.
    """
    from hil.runner import add_node_arguments, run_node_process

    ap = argparse.ArgumentParser(prog="python -m hil.controller_node", description=__doc__.splitlines()[0])
    add_node_arguments(ap, plant=False)
    return run_node_process("ctrl", ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
