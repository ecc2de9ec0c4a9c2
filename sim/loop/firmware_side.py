"""The firmware side of the loop: the ``rt`` core behind frames, with a per-cycle record.

:class:`FirmwareSide` is what a controller node runs per tick, bus or no bus: the in-process loop
(``sim.loop.frame_loop``), the SIL controller node (``hil.controller_node``), replay and the budget's
node cycle. It imports only ``rt`` and numpy, so a controller process stays light (no plant model);
with ``controller="c"`` it runs the generated C core (``sim.codegen.c_firmware.CCore``, built with gcc on
first use) in place of ``rt.core.Core``, through the same interface. A core other than rt's is
registered by its module (:func:`register_core`; importing ``sim.codegen.c_firmware`` registers "c"), so
this module never imports the code generators.

The core (``controller``) and the SecOC key (``rt.secoc``) of a run are arguments of
:class:`FirmwareSide`, given by whoever builds it (``activebelt.api`` for a run): no environment
variable or module global carries them, so two runs in one process may differ. A node process gets
the key file's path (``--key FILE``) and the core's name (``--controller``) as arguments and reads
the key itself, so the key is never in an argument list or the environment.
"""

from __future__ import annotations

import time

import numpy as np

from rt.config import Design, DesignSet, load_design_or_set
from rt.core import OCCUPANT_SOURCE_NAMES, Core, RxBatch, TxBatch
from rt.enums import ACTIVE, OCCUPANT_CLASS_NAMES, REF_SOURCE_NAMES
from rt.secoc import REJECT_REASONS, TEST_KEY

UNLIMITED_BUDGET_NS = 1 << 62
RECORD_FIELDS = ("tick", "state", "mode", "status", "faults", "f_cmd_n", "a_chest_est_mps2", "a_ref_mps2",
                 "deflection_est_m", "t_rx_ns", "t_step_ns", "t_tx_ns")
_INT_FIELDS = ("tick", "state", "mode", "status", "faults")

Frames = list[tuple[int, bytes]]

#: the core implementations: the ``rt`` core (the reference) and the generated C core
CONTROLLERS = ("python", "c")


def check_controller(name: str) -> str:
    """``name`` if it is one of :data:`CONTROLLERS`; else ValueError (one line)."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller {name!r}: expected one of {', '.join(CONTROLLERS)}")
    return name


#: how every output names the published test key
TEST_KEY_LABEL = "TEST KEY (insecure)"


def key_label(key: bytes | None, path=None) -> str:
    """What outputs say about the key: ``TEST KEY (insecure)`` or ``key file <path>`` (never the key)."""
    import hmac

    if key is None or hmac.compare_digest(bytes(key), TEST_KEY):
        return TEST_KEY_LABEL
    return f"key file {path}" if path is not None else "key set"


_CORES = {"python": Core}


def register_core(name: str, factory) -> None:
    """Make ``controller=name`` build ``factory(budget_ns=...)``: an unconfigured core with the
    interface of ``rt.core.Core``."""
    _CORES[check_controller(name)] = factory


def make_core(controller: str, budget_ns: int):
    """An unconfigured core of the named implementation (``configure(design, key=...)`` takes the
    SecOC key, the same for every implementation)."""
    factory = _CORES.get(check_controller(controller))
    if factory is None:
        raise ValueError(f"controller {controller!r} is not loaded: import sim.codegen.c_firmware first")
    return factory(budget_ns=budget_ns)


class FirmwareSide:
    """The firmware core plus the bookkeeping of one controller.

    Parameters
    ----------
    design : dict, path, rt.config.Design or rt.config.DesignSet
        A single design, or a design set (one design per occupant class: the core selects by the
        OccupantClass frame, ``rt.core.Core``).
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
    controller : {"python", "c"}
        The core: ``rt.core.Core``, or the generated C core (``sim.codegen.c_firmware.CCore``, the same
        interface, registered by importing that module; a missing or failing gcc is an ``InputError``).
    key : bytes
        The SecOC key (16 or 32 bytes) the core verifies and signs with (default: the published
        ``rt.secoc.TEST_KEY``).

    Contract of :meth:`cycle` (the hot path): no I/O, no locks, never raises for any frame (ids,
    lengths, contents: ``RxBatch.push`` refuses what it cannot hold and the core checks everything
    it decodes); bounded work (at most ``rx_capacity`` pushes, one core step, at most two frames
    out); the record goes into preallocated arrays. It allocates the payload ``bytes`` it returns.
    """

    def __init__(self, design, *, budget_ns: int | None = None, record_ticks: int = 1 << 16,
                 rx_capacity: int = 32, start_tick: int = 0, controller: str = "python",
                 key: bytes = TEST_KEY) -> None:
        des = design if isinstance(design, (Design, DesignSet)) else load_design_or_set(design)
        #: what the core was configured with: a Design, or a DesignSet
        self.design = des
        self.controller = check_controller(controller)
        self.core = make_core(self.controller, UNLIMITED_BUDGET_NS if budget_ns is None else budget_ns)
        key = bytes(key)
        self.core.configure(des, key=key)
        #: True when the core runs the published test key
        self.key_insecure = key == TEST_KEY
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
                "ref_source": REF_SOURCE_NAMES[core.reference.source],
                "controller_impl": self.controller, **auth_counters(core), **occupant_counters(core),
                "secoc_key": TEST_KEY_LABEL if self.key_insecure else "key set"}


def occupant_counters(core) -> dict:
    """What the firmware used for the occupant (JSON-able): ``occupant_class_used`` (the
    OccupantClass_Class value whose design it ran, latched at crash detection; 0 for a single
    design without a valid frame), its name, ``occupant_class_source`` (``frame``, or why the
    fallback class: ``absent``, ``stale``, ``invalid``, ``unknown_class``), ``occupant_design``
    (``set`` or ``single``: one design for every class), the last valid mass estimate (kg, None if
    none), the mass of the frame that chose the design (``occupant_mass_used_kg``, latched with the
    class: what a force plan's mass rule read; None with the fallback class) and the frame counters
    (valid frames, rejected frames, class switches)."""
    cls, src = int(core.occupant_class), int(core.occupant_source)
    mass = float(core.occupant_mass_kg)
    used = float(core.occupant_mass_used_kg)
    return {"occupant_class_used": cls,
            "occupant_class_name": (OCCUPANT_CLASS_NAMES[cls] if 0 <= cls < len(OCCUPANT_CLASS_NAMES)
                                    else str(cls)),
            "occupant_class_source": (OCCUPANT_SOURCE_NAMES[src] if 0 <= src < len(OCCUPANT_SOURCE_NAMES)
                                      else str(src)),
            "occupant_design": "set" if getattr(core, "design_set", None) is not None else "single",
            "occupant_mass_est_kg": mass if mass == mass else None,
            "occupant_mass_used_kg": used if used == used else None,
            "occupant_frames": int(core.occupant_frames), "occupant_rejected": int(core.occupant_rejected),
            "occupant_switches": int(core.occupant_switches)}


#: the reasons a secured frame is rejected (``rt.secoc`` statuses), as the counters name them
AUTH_REASONS = REJECT_REASONS


def auth_counters(core) -> dict:
    """``auth_rejected`` (total) and ``auth_rejected_by`` {mac, replay, stale, length} of a core
    (zeros for a core without SecOC counters)."""
    by = getattr(core, "auth_rejected_by", None)
    if isinstance(by, dict):
        by = {k: int(by.get(k, 0)) for k in AUTH_REASONS}
    else:
        by = {k: int(getattr(core, f"auth_rejected_{k}", 0)) for k in AUTH_REASONS}
    return {"auth_rejected": int(getattr(core, "auth_rejected", sum(by.values()))), "auth_rejected_by": by}
