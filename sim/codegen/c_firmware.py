"""The generated C core (``ab_core.c``, double) behind the interface of ``rt.core.Core``.

:class:`CCore` is what ``sim.loop.firmware_side.FirmwareSide(controller="c")`` runs in place of the
Python core: the design's C files (``sim.codegen``: tables, observer/reference/controller step,
E2E, cantools' codec, the core step) are compiled at run time into a shared library by
``sim.common.cbuild`` (``$CC``, default gcc; cached by the hash of the sources and flags, as the
plant's C is), and called through ctypes. The C keeps its whole state in one caller-owned buffer,
so several cores share one library. The step's execution time is taken here, around the call (the
C does no I/O and reads no clock), into an ``rt.timing.StepTimer``; the overruns so far go into the
C step for CtrlStatus, as in ``rt.core``.

SecOC (``rt.secoc``) is in the C too: the secured rx frames are verified before their E2E decode and
ActuatorCmd is signed after its encode, with HMAC-SHA-256 from OpenSSL 3's libcrypto (the build links
:data:`C_LINK_FLAGS`; a missing libcrypto or its headers is a one-line ``InputError``). The key is set
once per configure (``ab_core_set_key``); each MAC re-initialises libcrypto's HMAC context with the key
kept. That context is libcrypto's: OpenSSL 3.0 copies its digest state with a malloc/free pair at
each re-initialisation and each final (two per MAC, measured with ``CRYPTO_set_mem_functions``); the
core's own step allocates nothing.

Not in the C: ``Core.override_feedback`` (a diagnosis input no frame carries) and a caller's codec.
Importing this module registers the C core as ``FirmwareSide(controller="c")``.
"""

from __future__ import annotations

import ctypes
import hmac
import time
import weakref
from operator import attrgetter
from pathlib import Path

import numpy as np

from rt.config import Design, DesignSet, load_design_or_set
from rt.core import ST_NOT_CONFIGURED, ST_OVERRUN, RxBatch, TxBatch
from rt.core import core_members as rt_core_members
from rt.enums import FAULT_OVERRUN, INIT
from rt.errors import InputError
from rt.secoc import KEY_LENGTHS, STATUS_NAMES, TEST_KEY
from rt.timing import BUDGET_NS, StepTimer
from sim.codegen.c_core import KEY_STATUS
from sim.common import cbuild
from sim.loop.firmware_side import register_core

#: the core's flags before the shared-object ones (``sim.common.cbuild``): the standalone firmware
#: program (``sim.codegen.c_main``) compiles the same sources with these
CFLAGS = cbuild.FP_CFLAGS
SOURCES = ("ab_design.c", "ab_step.c", "ab_core.c", "ab_e2e.c", "activebelt_can.c")
#: libraries the C core links, after the sources (SecOC's HMAC-SHA-256: OpenSSL 3 libcrypto); for every
#: build of ab_core.c
C_LINK_FLAGS = ("-lcrypto", "-lm")

#: the C types of :class:`CoreOut`'s fields (ctypes type -> C type name), for ``sim.codegen.c_main``'s
#: copy of the struct
C_TYPE_NAMES = {ctypes.c_double: "double", ctypes.c_int64: "int64_t"}
_D, _I = ctypes.c_double, ctypes.c_int64


class CoreOut(ctypes.Structure):
    """``ab_core_out_t`` of ab_core.c.in (same order; checked against the C's size at load): the one
    mirror of the C core's outputs, which :class:`CCore` reads and ``sim.codegen.c_main`` copies."""

    _fields_ = [(n, _D) for n in ("f_cmd_n", "a_chest_mps2", "deflection_m", "a_ref_mps2", "integral_mps",
                                  "f_in_n", "a_veh_mps2", "x_belt_m", "f_meas_n", "f_held_n", "pc_v_mps",
                                  "pc_sigma_mps")]
    _fields_ += [(n, _I) for n in ("pc_tick", "state", "mode", "faults", "faults_active", "faults_seen",
                                   "trigger_tick", "ref_source", "ref_done", "limited", "rx_e2e_errors",
                                   "rx_repeated", "rx_ignored", "tx_errors", "tick_slips",
                                   "precrash_rejected", "auth_rejected")]
    _fields_ += [("auth_by_status", _I * len(STATUS_NAMES)), ("auth_sign_errors", _I)]
    _fields_ += [("occupant_mass_kg", _D)]
    _fields_ += [(n, _I) for n in ("occupant_class", "occupant_source", "occupant_frames",
                                   "occupant_rejected", "occupant_switches")]
    _fields_ += [("occupant_mass_used_kg", _D)]


def render_sources(design: Design | DesignSet) -> dict[str, str]:
    """The C files of ``design`` (name -> text), from a loaded design (which may be a
    ``dataclasses.replace`` of a file's: the sources, not the hash, say what is built) or design set
    (every member's step, the selection by the OccupantClass frame: ``sim.codegen.c_core``)."""
    from sim.codegen import c_tables

    files = c_tables.render_design(design)
    files.update(c_tables.render_e2e())
    files.update(c_tables.render_can())
    return files


_LIBS: dict[Path, ctypes.CDLL] = {}


def libcrypto_missing(stderr: str) -> bool:
    """Whether a failed build of the C core's sources lacked OpenSSL's headers or libcrypto."""
    lines = stderr.splitlines()
    return any("openssl/" in ln and "No such file" in ln for ln in lines) or any(
        "cannot find -lcrypto" in ln for ln in lines)


def _explain(stderr: str) -> str | None:
    if libcrypto_missing(stderr):
        return ("the C core needs OpenSSL 3 libcrypto and its headers for SecOC "
                "(Debian/Ubuntu: apt-get install libssl-dev)")
    return None


def build(design: Design | DesignSet) -> ctypes.CDLL:
    """Compile (or take from the cache) and load the C core of ``design``.

    Raises
    ------
    InputError
        No C compiler (``$CC``, default gcc), or the compiler failed (one line, ``sim.common.cbuild``).
    """
    out = cbuild.build_shared("the C core (--controller c)", "libabcore", render_sources(design), SOURCES,
                              CFLAGS, C_LINK_FLAGS, explain=_explain)
    if out in _LIBS:
        return _LIBS[out]
    lib = ctypes.CDLL(str(out))
    vp = ctypes.c_void_p
    sig = {"ab_core_size": (ctypes.c_size_t, []), "ab_core_out_size": (ctypes.c_size_t, []),
           "ab_core_design_hash": (ctypes.c_char_p, []), "ab_core_x_hat": (vp, [vp]),
           "ab_core_member": (ctypes.c_int, [vp]),
           "ab_core_configure": (None, [vp]), "ab_core_activate": (None, [vp, _I]),
           "ab_core_deactivate": (None, [vp]), "ab_core_trigger": (ctypes.c_int, [vp, _I]),
           "ab_core_step": (_I, [vp, _I, vp, vp, vp, _I, _I, vp, vp, vp, _I, vp, _I]),
           "ab_core_set_key": (ctypes.c_int, [vp, ctypes.c_char_p, ctypes.c_size_t]),
           "ab_core_release": (None, [vp]),
           "ab_core_mac": (ctypes.c_int, [vp, ctypes.c_char_p, ctypes.c_size_t, vp])}
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    if lib.ab_core_out_size() != ctypes.sizeof(CoreOut):
        raise InputError(f"the C core's output struct has {lib.ab_core_out_size()} bytes, "
                         f"sim/codegen/c_firmware.py expects {ctypes.sizeof(CoreOut)}: regenerate")
    _LIBS[out] = lib
    return lib


class _RefView:
    """The reference's values that callers of ``Core.reference`` read (``rt.core_view.ReferenceView``)."""

    def __init__(self, out: CoreOut) -> None:
        self._o = out

    @property
    def source(self) -> int:
        return self._o.ref_source

    @property
    def done(self) -> bool:
        return bool(self._o.ref_done)


def _out_field(name: str, doc: str) -> property:
    """A read-only view of field ``name`` of the core's output struct (``CoreOut``, refreshed by each
    step)."""
    return property(attrgetter(f"_out.{name}"), doc=doc)


class CCore:
    """The generated C core with the interface of :class:`rt.core.Core` that the glue uses.

    ``configure(design, key=...)`` builds (or loads) the library, resets the C state and sets the SecOC
    key (as ``rt.core.Core.configure``; default ``rt.secoc.TEST_KEY``); ``activate``,
    ``deactivate``, ``trigger`` and ``step(tick, rx, tx)`` on ``rt.core``'s batches behave as
    ``rt.core.Core``'s (same ``ST_*`` bits, same frames); the views (``state``, ``mode``,
    ``f_cmd_n``, ``faults``, ``a_chest_est_mps2``, counters, ...) read the C state after a step. Both
    cores satisfy :class:`rt.core_view.CoreView`, the list of what this class mirrors
    (``tests/test_core_protocol.py``).
    """

    implementation = "c"

    def __init__(self, budget_ns: int = BUDGET_NS, timing_samples: int = 1 << 16) -> None:
        self._configured = False
        self.timer = StepTimer(timing_samples, budget_ns)
        self._bufs = None
        self._free = None
        self.key_insecure = False

    # ----------------------------------------------------------------------------- lifecycle

    def configure(self, design: Design | DesignSet | dict | str | Path, codec=None, *,
                  key: bytes = TEST_KEY) -> None:
        """Load the design, build the C core (InputError if that fails), reset its state, set the key.

        Raises
        ------
        InputError
            A caller's codec, a failed build, a key not 16 or 32 bytes, or libcrypto refusing it.
        """
        if codec is not None:
            raise InputError("the C core has its own generated codec: a caller's codec cannot be used")
        if self._configured and self.state != INIT:
            raise RuntimeError("configure() while active: call deactivate() first")
        key = bytes(key)
        if len(key) not in KEY_LENGTHS:
            raise InputError(f"SecOC key: {len(key)} bytes; 16 or 32 needed")
        d = design if isinstance(design, (Design, DesignSet)) else load_design_or_set(design)
        lib = build(d)
        if self._free is not None:
            self._free()  # the previous state's libcrypto objects
            self._configured = False
        #: as rt.core.Core: the single design, or the set's fallback member; the set (None: single)
        self.design = d.fallback if isinstance(d, DesignSet) else d
        self.design_set = d if isinstance(d, DesignSet) else None
        self._members = rt_core_members(d)[0]
        self._lib = lib
        self._mem = np.zeros(-(-lib.ab_core_size() // 8), dtype=np.float64)  # 8-byte aligned state
        self._c = self._mem.ctypes.data
        # the finalizer holds the library and the buffer, not self: libcrypto's objects go with the core
        self._free = weakref.finalize(self, lib.ab_core_release, self._mem.ctypes.data_as(ctypes.c_void_p))
        self._out = CoreOut.from_address(self._c)
        self._ref = _RefView(self._out)
        self._ntx = ctypes.c_int64(0)
        self._p_ntx = ctypes.addressof(self._ntx)
        self._step = lib.ab_core_step
        lib.ab_core_configure(self._c)
        x = ctypes.cast(lib.ab_core_x_hat(self._c), ctypes.POINTER(ctypes.c_double))
        # the C state holds the most states of any member (AB_NX_MAX); each member runs its first nx
        self._x = np.ctypeslib.as_array(x, shape=(max(m.nx for m in self._members),))
        self._x_ro = tuple(self._x[:m.nx] for m in self._members)
        for v in self._x_ro:
            v.flags.writeable = False
        rc = lib.ab_core_set_key(self._c, key, len(key))
        if rc != KEY_STATUS.index("OK"):
            self._free()
            why = KEY_STATUS[rc] if 0 <= rc < len(KEY_STATUS) else rc
            raise InputError(f"the C core could not set the SecOC key ({why}): libcrypto failed to set up "
                             "HMAC-SHA-256 with a re-usable key (OpenSSL >= 3.0.3 needed)")
        self.key_insecure = hmac.compare_digest(key, TEST_KEY)
        self._configured = True

    def mac(self, msg: bytes) -> bytes:
        """HMAC-SHA-256 of ``msg`` with the core's key, computed by the C (for tests against a reference)."""
        if not self._configured:
            raise RuntimeError("mac() before configure()")
        tag = ctypes.create_string_buffer(32)
        if self._lib.ab_core_mac(self._c, bytes(msg), len(msg), tag) != 0:
            raise InputError("libcrypto failed to compute an HMAC")
        return tag.raw

    def activate(self, tick: int) -> None:
        """INIT -> STANDBY at ``tick`` (the first step may be at ``tick``); timers start now."""
        if not self._configured:
            raise RuntimeError("activate() before configure()")
        self._lib.ab_core_activate(self._c, tick)
        self.timer.reset()

    def deactivate(self) -> None:
        """Any state -> INIT: OFF commands from the next step on; clears the SAFE latch."""
        if self._configured:
            self._lib.ab_core_deactivate(self._c)

    def trigger(self, tick: int) -> bool:
        """Request ACTIVE with the reference starting at ``tick`` (acts at the next step)."""
        return self._configured and bool(self._lib.ab_core_trigger(self._c, tick))

    def override_feedback(self, a_chest_mps2: float) -> None:
        """Not in the C core (a diagnosis input no frame carries): InputError."""
        raise InputError("the C core has no feedback override: use --controller python for --feedback true")

    def clear_feedback_override(self) -> None:
        """Nothing to clear (see :meth:`override_feedback`)."""

    # ----------------------------------------------------------------------------- hot path

    def _pointers(self, rx: RxBatch, tx: TxBatch) -> tuple:
        b = self._bufs
        if b is None or b[0] is not rx or b[1] is not tx:
            if not (rx.data.flags.c_contiguous and tx.data.flags.c_contiguous):
                raise ValueError("frame batches must hold C-contiguous arrays")
            b = (rx, tx, rx.ids.ctypes.data, rx.lengths.ctypes.data, rx.data.ctypes.data, rx.capacity,
                 tx.ids.ctypes.data, tx.lengths.ctypes.data, tx.data.ctypes.data, tx.capacity)
            self._bufs = b
        return b

    def step(self, tick: int, rx: RxBatch, tx: TxBatch) -> int:
        """Run one tick of the C core; returns ``rt.core``'s ``ST_*`` bits."""
        if not self._configured:
            return ST_NOT_CONFIGURED
        t_start = time.perf_counter_ns()
        _, _, ri, rl, rd, rc, ti, tl, td, tc = self._pointers(rx, tx)
        n = rx.count
        if type(n) is not int:
            n = -1  # the C flags it (ST_RX_BAD_BATCH) and takes no frame, as rt.core
        status = self._step(self._c, tick, ri, rl, rd, n, rc, ti, tl, td, tc, self._p_ntx,
                            self.timer.overruns)
        rx.count = 0
        tx.count = self._ntx.value
        if self.timer.record(time.perf_counter_ns() - t_start):
            status |= ST_OVERRUN
        return status

    # ----------------------------------------------------------------------------- views

    # the views that are one field of the C's output struct (CoreOut), as rt.core.Core has them
    mode = _out_field("mode", "ActuatorCmd_Mode of the last step.")
    f_cmd_n = _out_field("f_cmd_n", "Belt-force command of the last step (N).")
    a_chest_est_mps2 = _out_field("a_chest_mps2", "Estimated chest acceleration (m/s^2, J211 sign).")
    deflection_est_m = _out_field("deflection_m", "Estimated chest deflection (m, positive in compression).")
    a_ref_mps2 = _out_field("a_ref_mps2", "Reference used in the last ACTIVE step (m/s^2).")
    integral_mps = _out_field("integral_mps", "Controller integral of (a_chest - a_ref) (m/s).")
    f_in_n = _out_field("f_in_n", "Force the observer took as the actuator input in the last step (N).")
    a_veh_mps2 = _out_field("a_veh_mps2", "Last valid vehicle acceleration sample (m/s^2).")
    x_belt_m = _out_field("x_belt_m", "Last valid belt pay-out sample (m).")
    f_meas_n = _out_field("f_meas_n", "Last valid measured actuator force (N).")
    f_held_n = _out_field("f_held_n", "Force of the last ActuatorCmd sent (N).")
    trigger_tick = _out_field("trigger_tick",
                              "Tick at which ACTIVE started (reference time origin); very negative if never.")

    @property
    def state(self) -> int:
        return self._out.state if self._configured else INIT


    @property
    def faults(self) -> int:
        """As CtrlStatus_Faults: latched | active now | OVERRUN if any step overran since activate()."""
        if not self._configured:
            return 0
        o = self._out
        return o.faults | o.faults_active | (FAULT_OVERRUN if self.timer.overruns else 0)

    @property
    def faults_active(self) -> int:
        return self._out.faults_active if self._configured else 0

    @property
    def faults_seen(self) -> int:
        return self._out.faults_seen if self._configured else 0


    @property
    def reference(self) -> _RefView:
        return self._ref

    @property
    def precrash_mps(self) -> tuple[float, float, int]:
        o = self._out
        return o.pc_v_mps, o.pc_sigma_mps, o.pc_tick


    @property
    def x_hat(self) -> np.ndarray:
        """Read-only view of the C observer state (deviation from equilibrium): the running
        member's states, as rt.core.Core.x_hat."""
        return self._x_ro[self._lib.ab_core_member(self._c)]

    @property
    def overruns(self) -> int:
        return self.timer.overruns

    @property
    def limited(self) -> bool:
        return bool(self._out.limited)

    @property
    def design_used(self) -> Design:
        """The design (set member) the C core runs now (rt.core.Core.design_used)."""
        return self._members[self._lib.ab_core_member(self._c)]

    # the occupant class, as rt.core.Core's attributes of the same names
    occupant_mass_kg = _out_field("occupant_mass_kg", "Last VALID mass estimate, kg (NaN: none).")
    occupant_class = _out_field("occupant_class", "OccupantClass_Class whose design runs (latched).")
    occupant_source = _out_field("occupant_source", "rt.core.OCC_*: a valid frame, or why the fallback.")
    occupant_frames = _out_field("occupant_frames", "Valid OccupantClass frames taken.")
    occupant_rejected = _out_field("occupant_rejected", "OccupantClass frames refused (E2E, INVALID, range).")
    occupant_switches = _out_field("occupant_switches", "Member switches in STANDBY.")
    occupant_mass_used_kg = _out_field("occupant_mass_used_kg",
                                       "The selecting frame's mass estimate, kg (NaN: the fallback's).")
    rx_e2e_errors = property(lambda self: self._out.rx_e2e_errors)
    rx_repeated = property(lambda self: self._out.rx_repeated)
    rx_ignored = property(lambda self: self._out.rx_ignored)
    tx_errors = property(lambda self: self._out.tx_errors)
    tick_slips = property(lambda self: self._out.tick_slips)
    precrash_rejected = property(lambda self: self._out.precrash_rejected)
    auth_rejected = property(lambda self: self._out.auth_rejected)
    auth_sign_errors = property(lambda self: self._out.auth_sign_errors)

    @property
    def auth_rejected_by(self) -> dict[str, int]:
        """Rejected secured frames per ``rt.secoc`` status name (lower case; OK left out)."""
        return {n.lower(): int(self._out.auth_by_status[k]) for k, n in enumerate(STATUS_NAMES) if k}


register_core("c", CCore)
