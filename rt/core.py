"""The 10 kHz firmware core: frame checks, observer, controller, state machine, timing.

The glue code (``hil``) owns the bus and the clock. Per tick it pushes the frames received since
the last tick into an :class:`RxBatch`, calls :meth:`Core.step` and sends what is in the
:class:`TxBatch`.

SecOC (``rt.secoc``): the core verifies every secured frame it receives (BeltEncoder, CrashSensor,
ActuatorStatus, PreCrash, OccupantClass) with its own tick before the E2E check, and signs the ActuatorCmd it
sends after encoding it. A frame that fails verification is dropped: no decode, no state change,
no E2E counter update; it is counted (``auth_rejected``, ``auth_rejected_by``) and raises the AUTH
fault bit for that step (reported only: ``rt.state_machine``). So crash detection, the observer and
the state machine only ever see authenticated frames.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from rt._generated.frames import FRAMES
from rt.config import Design, DesignSet, load_design_or_set
from rt.controller import Controller
from rt.e2e import E2E_ERROR_LENGTH, E2E_OK, E2E_OK_SOME_LOST, E2E_REPEATED, ENC_CLAMPED, ENC_NAN, ENC_OK
from rt.enums import (
    ACTIVE,
    FAULT_ACTUATOR,
    FAULT_AUTH,
    FAULT_CLOCK,
    FAULT_COMMAND,
    FAULT_ESTIMATE,
    FAULT_OVERRUN,
    FAULT_RANGE,
    FAULT_SENSOR,
    INIT,
    MODE_ACTIVE,
    MODE_OFF,
    MODE_SAFE,
    MODE_STANDBY,
    OCCUPANT_CLASSES,
    OCCUPANT_EMPTY_OR_UNKNOWN,
    OCCUPANT_MASS_MAX_KG,
    OCCUPANT_VALID,
    PRECRASH_VALID,
    PYRO_FIRE,
    PYRO_HOLD,
    SAFE,
    STANDBY,
)
from rt.linalg import RowDot
from rt.observer import AccelAge, Observer
from rt.reference import ForcePlanReference, OnlineReference, TableReference
from rt.secoc import SECOC_OK, STATUS_NAMES, TEST_KEY, Authenticator, secured_data_ids
from rt.state_machine import STREAM_ACCEL, STREAM_ACTUATOR, STREAM_ENCODER, StateMachine
from rt.timing import BUDGET_NS, StepTimer

# the actuator mode sent with each state (rt.state_machine's table), indexed by the state value
_MODE_OF_STATE = tuple({INIT: MODE_OFF, STANDBY: MODE_STANDBY, ACTIVE: MODE_ACTIVE, SAFE: MODE_SAFE}[s]
                       for s in range(4))

# Core.step return bits (0 = nominal)
ST_NOT_CONFIGURED = 1 << 0  # configure() not called: nothing done
ST_INACTIVE = 1 << 1        # state INIT: frames decoded and OFF commands sent, no estimation
ST_SAFE = 1 << 2            # state SAFE after this step
ST_NEW_FAULT = 1 << 3       # a fault bit not active in the previous step is active now
ST_ENCODER_FRESH = 1 << 4   # the observer was corrected with a fresh encoder sample
ST_RX_ERROR = 1 << 5        # an E2E error (CRC, sequence, length) in this step's rx frames
ST_RX_BAD_BATCH = 1 << 6    # rx.count was not in [0, capacity] (clamped)
ST_TX_FULL = 1 << 7         # a due frame did not fit into tx
ST_TX_ENCODE = 1 << 8       # the codec refused to encode a due frame
ST_OVERRUN = 1 << 9         # this step took longer than the budget
ST_TICK_SLIP = 1 << 10      # tick advanced by more than one since the previous step
MAX_CATCHUP_TICKS = 10      # missed ticks the observer predicts across; more is FAULT_CLOCK (SAFE)
ST_BAD_TICK = 1 << 11       # tick not after the previous one: CLOCK fault, only SAFE sent
ST_LIMITED = 1 << 12        # controller output cut by saturation or rate limit
ST_TRIGGERED = 1 << 13      # entered ACTIVE in this step
ST_RX_AUTH = 1 << 14        # a secured rx frame failed SecOC verification (dropped) in this step

#: [E] pay-out speed (m/s) below which a brake is taken as holding (its force is then the belt's, read
#: from the load cell): ten encoder counts (10 um) per encoder period (200 us) is 0.05 m/s
V_HOLD_MPS = 0.05
_KIND_IDEAL, _KIND_BRAKE, _KIND_MOTOR = 0, 1, 2

FRAME_BYTES = 64  # CAN FD maximum payload


class ConfigureError(ValueError):
    """The codec's frame table does not fit the core (missing frame or signal, bad cycle)."""


class FrameBatch:
    """Preallocated batch of CAN frames (used as :class:`RxBatch` and :class:`TxBatch`).

    Attributes
    ----------
    capacity : int
        Maximum number of frames.
    count : int
        Frames held, rows ``0 .. count-1`` of ``ids``, ``lengths`` and ``data``.
    ids : ndarray of int64, (capacity,)
        CAN identifiers.
    lengths : ndarray of int64, (capacity,)
        Payload lengths in bytes (0..64).
    data : ndarray of uint8, (capacity, 64)
        Payloads; bytes past the length are zero.
    dropped, rejected : int
        Pushes refused because the batch was full / because the arguments were invalid.
    """

    def __init__(self, capacity: int = 32) -> None:
        if capacity < 1:
            raise ValueError("a frame batch needs capacity >= 1")
        self.capacity = capacity
        self.count = 0
        self.ids = np.zeros(capacity, dtype=np.int64)
        self.lengths = np.zeros(capacity, dtype=np.int64)
        self.data = np.zeros((capacity, FRAME_BYTES), dtype=np.uint8)
        self.rows = tuple(self.data[i] for i in range(capacity))  # views made once
        self.views = tuple(memoryview(r) for r in self.rows)  # byte views for the codec, made once
        self.dropped = 0
        self.rejected = 0

    def clear(self) -> None:
        """Empty the batch (counters are kept)."""
        self.count = 0

    def push(self, frame_id, data, length) -> bool:
        """Append a frame; returns False (and counts it) when full or the arguments are invalid.

        ``data`` is bytes, bytearray, a 1-D byte memoryview or a 1-D uint8 ndarray holding at least
        ``length`` bytes; ``frame_id`` an int in [0, 2**29); ``length`` an int in [0, 64]. Never raises.
        """
        n = self.count
        if type(n) is not int or not 0 <= n < self.capacity:
            self.dropped += 1
            return False
        if not (isinstance(frame_id, (int, np.integer)) and isinstance(length, (int, np.integer))
                and 0 <= frame_id < (1 << 29) and 0 <= length <= FRAME_BYTES):
            self.rejected += 1
            return False
        row = self.rows[n]
        if isinstance(data, np.ndarray):
            if data.dtype != np.uint8 or data.ndim != 1 or data.shape[0] < length:
                self.rejected += 1
                return False
            row[:length] = data[:length]
        elif isinstance(data, (bytes, bytearray, memoryview)):
            mv = memoryview(data)
            if mv.ndim != 1 or mv.itemsize != 1 or not mv.c_contiguous or mv.nbytes < length:
                self.rejected += 1
                return False
            if length:
                row[:length] = np.frombuffer(mv, dtype=np.uint8, count=length)
        else:
            self.rejected += 1
            return False
        row[length:] = 0
        self.ids[n] = frame_id
        self.lengths[n] = length
        self.count = n + 1
        return True

    def frame(self, i: int) -> tuple[int, bytes]:
        """(id, payload bytes) of frame ``i`` (for glue code and tests; allocates)."""
        return int(self.ids[i]), bytes(self.rows[i][: int(self.lengths[i])])


class RxBatch(FrameBatch):
    """Frames received since the last step (filled by the glue, consumed by :meth:`Core.step`)."""


class TxBatch(FrameBatch):
    """Frames to send this tick (cleared and filled by :meth:`Core.step`)."""


#: per received frame, the (value, status) signals the step reads (sim.codegen.c_core renders the C
#: core's decode from this table)
RX_SIGNALS = {
    "BeltEncoder": ("x_belt_m", "BeltEncoder_Status"),
    "CrashSensor": ("a_veh_mps2", "CrashSensor_Status"),
    "ActuatorStatus": ("f_meas_n", "ActuatorStatus_Fault"),
    "PreCrash": ("v_close_mps", "v_close_sigma_mps", "PreCrash_Status"),
    "OccupantClass": ("OccupantClass_Class", "OccupantClass_MassEst", "OccupantClass_Status"),
}
#: rx stream of the optional pre-crash sensor: no timeout, no E2E fault (the firmware works without
#: it); a bad frame only makes the core stop trusting the last value
STREAM_PRECRASH = 3
#: rx stream of the seat's occupant classification (OccupantClass): optional as PreCrash (no timeout,
#: no E2E fault); without a valid, fresh frame the core runs its design set's fallback class
STREAM_OCCUPANT = 4
#: plausible PreCrash values (m/s): a closing speed above 100 m/s or a sigma above 10 m/s is refused
V_CLOSE_MAX_MPS, SIGMA_MAX_MPS = 100.0, 10.0
#: an OccupantClass frame is used for this many of its cycles (3 x 100 ms = 300 ms: two lost frames
#: in a row are ridden through; a classifier silent for longer is not trusted)
OCCUPANT_STALE_CYCLES = 3
#: OccupantClass_Class values the core tells apart (the signal's 4 bits); any other is unknown
OCCUPANT_CLASS_VALUES = 16
#: where the class the core runs came from (``Core.occupant_source``): a valid, fresh frame, or the
#: fallback class because the frame is absent (none since activate), stale (the last valid one older
#: than OCCUPANT_STALE_CYCLES cycles, and nothing newer within them), invalid (the latest frame failed
#: SecOC or E2E, or said INVALID or an implausible mass) or of an unknown class (EMPTY_OR_UNKNOWN, or
#: a class the design set does not hold)
OCC_FRAME, OCC_ABSENT, OCC_STALE, OCC_INVALID, OCC_UNKNOWN = 0, 1, 2, 3, 4
OCCUPANT_SOURCE_NAMES = ("frame", "absent", "stale", "invalid", "unknown_class")
#: per sent frame, the signals the step writes (the C core's encode is rendered from this table too)
TX_SIGNALS = {
    "ActuatorCmd": ("f_cmd_n", "ActuatorCmd_Mode", "ActuatorCmd_Pyro"),
    "CtrlStatus": ("a_chest_est_mps2", "CtrlStatus_State", "CtrlStatus_Overruns", "CtrlStatus_Faults",
                   "CtrlStatus_RefSource"),
}


def core_members(loaded: Design | DesignSet) -> tuple[tuple[Design, ...], tuple[int, ...], int, int]:
    """How a core runs a design or a design set: ``(members, member_of_class, fallback_member,
    fallback_class)``. ``members`` are the distinct designs (a set's by hash, in class order: two
    classes with the same design share one, so nothing switches between them), ``member_of_class``
    the member per OccupantClass_Class value 0..OCCUPANT_CLASS_VALUES-1 (-1: not held, an unknown
    class). A single design is every class's (1..3), with fallback class EMPTY_OR_UNKNOWN (0). The
    Python core and the generated C core (``sim.codegen.c_core``) both number members this way."""
    member_of = [-1] * OCCUPANT_CLASS_VALUES
    if isinstance(loaded, DesignSet):
        designs, by_class = loaded.members()
        for cls, i in by_class.items():
            member_of[cls] = i
        return designs, tuple(member_of), by_class[loaded.fallback_class], loaded.fallback_class
    for cls in OCCUPANT_CLASSES:  # one design for every class: the frame is read, nothing switches
        member_of[cls] = 0
    return (loaded,), tuple(member_of), 0, OCCUPANT_EMPTY_OR_UNKNOWN


class _Member:
    """One member of the design (set) as the core runs it: its observer, controller and reference and
    the numbers of its design the step reads. Built at configure time for every member; a class switch
    only rebinds the core's attributes to another member's (``Core._use``)."""

    __slots__ = ("design", "obs", "ctrl", "ref", "pc_age", "f_min", "f_max", "f_pre", "f_fb", "fm_hi",
                 "f_rw", "c_row")

    def __init__(self, d: Design) -> None:
        self.design = d
        self.obs = Observer(d)
        self.ctrl = Controller(d)
        self.ref = {"online": OnlineReference, "force-plan": ForcePlanReference}.get(
            d.reference.kind, TableReference)(d)
        self.pc_age = d.reference.precrash_max_age_ticks if d.reference.kind != "table" else 0
        c = d.controller
        self.f_min, self.f_max = c.f_min_n, c.f_max_n
        self.f_pre, self.f_fb = c.f_pretension_n, c.f_fallback_n
        # a belt cannot push, and the actuator cannot exceed its maximum by more than a sensor's
        # overshoot: readings outside [0, 1.25 f_max] are implausible (RANGE fault)
        self.fm_hi = 1.25 * c.f_max_n
        self.f_rw = float(d.model.u_eq[0])  # the rewind spring's pull: the equilibrium force
        self.c_row = RowDot(d.model.C[:1])  # the observer's pay-out estimate row


class Core:
    """Firmware core with a ros2_control-like lifecycle: ``configure`` -> ``activate`` -> ``step``...

    Real-time contract of :meth:`step` (the only hot-path method):

    - allocates no arrays and keeps no new objects (numpy work goes into buffers made by
      :meth:`configure`; Python floats and ints are transient); no I/O, no logging, no locks;
    - never raises for any content of the rx batch (ids, lengths, bytes, count) or any int tick;
      there is no try/except: every value is checked before use (NaN compares false);
    - bounded work: at most ``rx.capacity`` verifications and decodes, two encodes, one signature;
    - the force that leaves the core is finite and in ``[f_min_n, f_max_n]``, whatever happens
      upstream (a last guard clamps it and raises the COMMAND fault);
    - returns a bit field of ``ST_*`` flags (0 = nominal); the mode is in :attr:`state`.

    Everything that may fail (design checks, codec look-ups, allocation) happens in :meth:`configure`.
    ``activate``, ``deactivate`` and ``trigger`` are cheap and do not allocate either, but are not
    meant for the tick loop. The core is not thread-safe: one thread calls everything.

    Per step, in this order: consume rx (SecOC verification of the secured frames, then decode,
    E2E and value checks; ``rx.count`` is set to 0),
    observer (input ``u_k`` = force of the last ActuatorCmd queued ``1 + actuator.delay_ticks``
    ticks ago, i.e. the force held at the actuator input, and the last valid ``a_veh`` with the
    sensor's stated delay made up for, ``rt.observer.AccelAge``; see :mod:`rt.observer`), state
    machine (faults, crash detection, trigger), reference and controller (ACTIVE only;
    :mod:`rt.reference`, :mod:`rt.controller`),
    command guard, encode the frames due at this tick (``tick % cycle_ticks == 0``) into tx (cleared
    first), timing. In SAFE the observer assumes the fallback force (the limiter level): the
    estimate is then indicative only. A non-increasing tick raises the CLOCK fault, drops the rx
    frames and sends only a SAFE ActuatorCmd. A tick that skips up to ``MAX_CATCHUP_TICKS`` ticks
    makes the observer predict across the missed ones first (bounded work); a longer gap raises
    the CLOCK fault. A fault found in a step is reacted to in that step's command state; the
    ActuatorCmd carrying it goes out at the next tick the schedule sends one (within 200 us).

    Occupant class (the OccupantClass frame, 100 ms, from the seat's classification system). With a
    design set (``rt.config.load_design_set``) the core builds every class's observer, controller and
    reference at configure time. While in STANDBY, after the receive phase, it selects
    (``occupant_class``, ``occupant_source``, ``rt.core.OCCUPANT_SOURCE_NAMES``):

    - the class of the latest valid OccupantClass frame, if that frame is at most
      ``OCCUPANT_STALE_CYCLES`` (3) cycles = 300 ms old and no authenticated frame since made it
      untrusted. Valid: it passed SecOC and E2E, says VALID with a mass in [0, 250] kg, and its
      class is one the set holds (1 SMALL, 2 MID, 3 LARGE). Source ``frame``.
    - otherwise the set's ``fallback_class``, the source saying why: ``absent`` (no frame since
      activate), ``stale`` (nothing for 3 cycles), ``invalid`` (the latest frame, within 3 cycles,
      failed SecOC or E2E, or said INVALID or an implausible mass), ``unknown_class`` (it said
      EMPTY_OR_UNKNOWN or a class the set has no design for). A frame failing SecOC changes no
      class (as every secured frame, it is dropped: an attacker cannot switch the tuning), it only
      names the reason once the last valid frame has gone stale.

    A change of member switches observer, controller, reference and their numbers in that step,
    before the estimate (``_switch``: the observer restarts at the new equilibrium from the input
    it took last, the controller and reference are reset as at activate). At crash detection
    (ACTIVE) the class is latched for the rest of the crash, and a SAFE keeps the class it was
    entered with. A single design is the design of every class: the frame is read and reported
    (its class, source ``frame``; class 0 with the fallback reasons), nothing switches.

    Why one fixed fallback class, and which one (docs/ARCHITECTURE.md, "The occupant class in the
    firmware"): without a trustworthy frame the core knows nothing of the occupant, so it must run
    the one design whose worst case over every occupant is acceptable: the one whose constraints
    bind hardest, the least space ahead and the lowest deflection limit (the 5th-percentile
    female's, SMALL, in issue 23's family). Its plan stops any occupant within that least space,
    which lies within every larger occupant's own (a larger occupant then gets more chest
    deceleration than his own design would ask, not more excursion), while a larger class's design,
    run for a small occupant sitting closer, plans with space she does not have. The set names the
    class (``fallback_class``, chosen by the design side); the evaluation over every wrong-class
    pair is what confirms the choice. Latching at detection keeps the tuning from changing during
    the crash, whatever the frame does then.
    """

    def __init__(self, budget_ns: int = BUDGET_NS, timing_samples: int = 1 << 16) -> None:
        self._configured = False
        self.timer = StepTimer(timing_samples, budget_ns)

    # ----------------------------------------------------------------------------- lifecycle

    def configure(self, design: Design | DesignSet | dict | str | Path, codec=None, *,
                  key: bytes = TEST_KEY) -> None:
        """Load and check the design, build (or take) the frame codec and allocate everything.

        Parameters
        ----------
        design : Design, DesignSet, dict or path
            The design (``rt.config.load_design``) or a design set (``rt.config.load_design_set``:
            one design per occupant class, selected in STANDBY by the OccupantClass frame; see the
            class docstring). A single design runs for every class.
        codec : FrameCodec, optional
            A frame codec (default: one of the generated tables).
        key : bytes
            The SecOC key, 16 or 32 bytes (``rt.secoc``); the default is the published, insecure
            :data:`rt.secoc.TEST_KEY` (:attr:`key_insecure` says so). The core keeps only the
            HMAC state derived from it.

        Raises
        ------
        DesignError
            Bad design (see :func:`rt.config.load_design`).
        ConfigureError
            The codec lacks a frame or signal the core needs, or a cycle is not >= 1 tick.
        InputError
            The key is not 16 or 32 bytes (the message does not hold the key).
        RuntimeError
            Called while active (deactivate first).
        """
        if self._configured and self._sm.state != INIT:
            raise RuntimeError("configure() while active: call deactivate() first")
        loaded = load_design_or_set(design)
        designs, member_of, fb_member, fb_class = core_members(loaded)
        d = designs[fb_member]
        # the secured frames are the DBC's (SecOC 1), whatever codec the caller brings
        auth = Authenticator(key, secured_data_ids(FRAMES))
        if codec is None:
            from rt.codec import FrameCodec  # imported here: the codec module is optional for tests

            codec = FrameCodec()
        #: the design the core runs without a valid OccupantClass frame: the single design, or the
        #: set's fallback class's (its tick, sensors, safety, actuator and schedule are every member's)
        self.design = d
        #: the design set (None: a single design)
        self.design_set = loaded if isinstance(loaded, DesignSet) else None
        self.codec = codec
        self._auth = auth
        #: True when the core runs the published test key (every output must say so)
        self.key_insecure = auth.insecure
        self._idx, self._pos, self._nsig = {}, {}, {}
        for name, sigs in {**RX_SIGNALS, **TX_SIGNALS}.items():
            self._lookup(name, sigs)
        # one decode buffer for all rx frames (the codec caches a view of the buffer it was given
        # last; values of one frame are read before the next frame is decoded)
        self._v_rx = np.zeros(max(self._nsig[n] for n in RX_SIGNALS), dtype=np.float64)
        # one buffer for both transmitted frames: the codec caches a view of the last values array
        # it was given, so alternating two arrays would make it build a new view per encode
        self._v_cmd = np.zeros(max(self._nsig["ActuatorCmd"], self._nsig["CtrlStatus"]), dtype=np.float64)
        self._v_stat = self._v_cmd
        self._cyc_cmd = self._cycle("ActuatorCmd")
        self._cyc_status = self._cycle("CtrlStatus")
        # per tx frame: (codec index, encode buffer, numpy view of it, CAN id, length)
        self._tx = {}
        for n in TX_SIGNALS:
            idx = self._idx[n]
            buf = bytearray(FRAME_BYTES)
            ln = int(codec.length(idx))
            if not 0 <= ln <= FRAME_BYTES:
                raise ConfigureError(f"frame {n!r} has length {ln}, outside 0..{FRAME_BYTES}")
            self._tx[n] = (idx, buf, np.frombuffer(buf, dtype=np.uint8), int(codec.frame_id(idx)), ln)
        self._tx_fail = 0
        self._rx_events = 0  # the fault events of the last receive phase (step)

        # every member's observer, controller and reference, made now: a class switch allocates nothing
        self._members = tuple(_Member(des) for des in designs)
        self._member_of_class = member_of
        self._fb_member, self._fb_class = fb_member, fb_class
        self._oc_stale = OCCUPANT_STALE_CYCLES * self._cycle("OccupantClass")
        self._age = AccelAge(d.sensors.accel_delay_s, d.sensors.accel_period_ticks, d.ts_s)
        self._arm_v = d.safety.precrash_arm_mps  # 0: detection is never armed
        self._sm = StateMachine(d)
        s = d.safety
        self._x_lo, self._x_hi = s.x_belt_range_m
        self._a_lo, self._a_hi = s.a_veh_range_mps2
        self._fm_lo = 0.0
        self._use(fb_member)
        self._nd = 1 + d.actuator.delay_ticks
        self._f_hist = [0.0] * self._nd  # force held at the actuator input, per step, ring
        act = d.actuator
        self._kind = {"ideal": _KIND_IDEAL, "semi-active": _KIND_BRAKE}.get(act.kind, _KIND_MOTOR)
        # the device model for the observer's input (class docstring): the plant's lag, rate and
        # range on the command give the demand; the envelope of the kind gives the force
        self._alpha = math.exp(-2.0 * math.pi * act.bandwidth_hz * d.ts_s)
        self._df_dev = act.f_rate_max_n_per_s * d.ts_s
        self._a_min, self._a_max = act.f_min_n, act.f_max_n
        self._p_max, self._v_max = act.p_max_w, act.v_max_mps
        self._has_pyro = act.has_pyro
        self._pyro_ticks = int(round(act.pyro_time_s / d.ts_s)) if act.has_pyro else 0
        self._stall = act.pyro_stall_n
        self._ts = d.ts_s
        self._enc_p = d.sensors.encoder_period_ticks
        self._yh = np.zeros(1)  # the observer's pay-out estimate (one-element product buffer)
        self._flatten()
        self._configured = True
        self._go_init()

    def _lookup(self, name: str, sigs: tuple[str, ...]) -> None:
        codec = self.codec
        idx = _find_frame(codec, name)
        names = list(codec.signal_names(idx))
        pos = []
        for sig in sigs:
            if sig not in names:
                raise ConfigureError(f"frame {name!r} has no signal {sig!r}")
            pos.append(names.index(sig))
        self._idx[name] = idx
        self._pos[name] = tuple(pos)
        self._nsig[name] = int(codec.n_signals(idx))

    def _cycle(self, name: str) -> int:
        cyc = int(self.codec.cycle_ticks(self._idx[name]))
        if cyc < 1:
            raise ConfigureError(f"frame {name!r} has cycle_ticks {cyc}, needs >= 1")
        return cyc

    def _flatten(self) -> None:
        """Plain attributes for the hot path (a dict look-up per use would cost more than the work)."""
        codec = self.codec
        # CAN id -> rx stream: a dict look-up instead of a codec call per frame
        self._stream_of = {int(codec.frame_id(self._idx["BeltEncoder"])): STREAM_ENCODER,
                           int(codec.frame_id(self._idx["CrashSensor"])): STREAM_ACCEL,
                           int(codec.frame_id(self._idx["ActuatorStatus"])): STREAM_ACTUATOR,
                           int(codec.frame_id(self._idx["PreCrash"])): STREAM_PRECRASH,
                           int(codec.frame_id(self._idx["OccupantClass"])): STREAM_OCCUPANT}
        self._decode = codec.decode
        self._verify = self._auth.verify
        self._sign = self._auth.sign
        # rx streams whose frames carry an authenticator; ActuatorCmd is signed
        self._secured_rx = frozenset(fid for fid in self._stream_of if self._auth.secured(fid))
        self._sign_cmd = self._auth.secured(self._tx["ActuatorCmd"][3])
        self._sign_stat = self._auth.secured(self._tx["CtrlStatus"][3])
        self._tx_cmd, self._tx_stat = (self._tx[n] for n in TX_SIGNALS)
        self._p_enc, self._p_acc, self._p_act, self._p_pc, self._p_occ = (self._pos[n] for n in RX_SIGNALS)
        self._p_cmd, self._p_stat = (self._pos[n] for n in TX_SIGNALS)

    def _use(self, i: int) -> None:
        """Run member ``i`` from now on: rebind the observer, controller, reference and the numbers of
        its design the step reads (no allocation; ``_switch`` re-initialises what must be)."""
        m = self._members[i]
        self._member = i
        self._obs, self._ctrl, self._ref = m.obs, m.ctrl, m.ref
        self._pc_age = m.pc_age
        self._f_min, self._f_max, self._f_pre, self._f_fb = m.f_min, m.f_max, m.f_pre, m.f_fb
        self._fm_hi, self._f_rw, self._c_row = m.fm_hi, m.f_rw, m.c_row

    def _switch(self, i: int) -> None:
        """STANDBY, another class selected: member ``i`` from this step on. Its observer restarts at
        the equilibrium with the input the previous one took last (it predicts from what acts now; the
        estimate converges again within the observer's settling time, long before a crash follows a
        change of occupant), its controller and reference are reset as ``activate`` resets them, and
        the pay-out speed restarts from the new estimate."""
        old = self._obs
        self._use(i)
        self._obs.restart(old)
        self._ctrl.reset(self._f_pre)
        self._ref.reset(0.0)
        self._y_prev = 0.0
        self.occupant_switches += 1

    def _reset_occupant(self) -> None:
        """No OccupantClass frame seen: the fallback class, source absent."""
        self._oc_ok_tick = -(1 << 62)  # tick of the latest valid frame (very negative: none)
        self._oc_ok_member = self._fb_member
        self._oc_ok_class = self._fb_class
        self._oc_ok_mass_kg = math.nan  # its mass estimate
        self.occupant_mass_used_kg = math.nan  # the selecting frame's mass (NaN: the fallback's)
        self._oc_rx_tick = -(1 << 62)  # tick of the latest frame received, whatever its outcome
        self._oc_rx = OCC_ABSENT  # its outcome (OCC_FRAME, OCC_INVALID or OCC_UNKNOWN)
        self.occupant_class = self._fb_class
        self.occupant_source = OCC_ABSENT
        self.occupant_mass_kg = math.nan
        self.occupant_frames = 0
        self.occupant_rejected = 0
        self.occupant_switches = 0

    def _go_init(self) -> None:
        self._use(self._fb_member)
        self._reset_occupant()
        self._sm.deactivate()
        self._last_tick = None
        self.f_cmd_n = 0.0
        self.mode = MODE_OFF
        self._f_held = 0.0
        self._a_veh = 0.0
        self._x_belt = 0.0
        self._f_meas = 0.0
        self._act_fault = False
        self._prev_faults = 0
        self._hist_i = 0
        self._f_in = 0.0
        self._fb_override = False
        self._a_fb = 0.0
        self._pyro = PYRO_HOLD
        self._pyro_tick = -(1 << 62)
        self._f_lag = 0.0
        self._f_dev = 0.0
        self._y_prev = 0.0
        self._t_prev = 0
        self._v_est = 0.0
        self._pc_v = 0.0
        self._pc_sigma = 0.0
        self._pc_tick = -(1 << 62)
        self.precrash_rejected = 0
        self.rx_e2e_errors = 0
        self.rx_repeated = 0
        self.rx_ignored = 0
        self.tx_errors = 0
        self.tick_slips = 0
        self._restart_auth()

    def _restart_auth(self) -> None:
        """A restart of SecOC: forget the accepted freshness values (the next genuine frame of each
        stream re-synchronises) and the rejection counts."""
        self._auth.reset()
        self.auth_rejected = 0
        #: rejections per rt.secoc status (index = status; 0 unused)
        self._auth_by = [0] * len(STATUS_NAMES)
        self.auth_sign_errors = 0
        self._fv_sent = -1  # freshness of the last signed frame: a sender never repeats one

    def activate(self, tick: int) -> None:
        """INIT -> STANDBY at ``tick`` (the first step may be at ``tick``); timers start now."""
        if not self._configured:
            raise RuntimeError("activate() before configure()")
        self._use(self._fb_member)  # no OccupantClass frame yet: the fallback class
        self._reset_occupant()
        self._sm.activate(tick)
        self._last_tick = tick - 1
        self._obs.reset(self._f_pre)
        self._ctrl.reset(self._f_pre)
        hist = self._f_hist
        for i in range(self._nd):
            hist[i] = self._f_pre  # assume the actuator already holds the standby force
        self._hist_i = 0
        self._f_held = self._f_pre
        self.f_cmd_n = self._f_pre
        self.mode = MODE_STANDBY
        self._pyro = PYRO_HOLD
        self._pyro_tick = -(1 << 62)
        self._f_lag = self._f_pre
        self._f_dev = self._f_rw if self._kind == _KIND_BRAKE else self._f_pre
        self._y_prev = 0.0
        self._t_prev = tick
        self._v_est = 0.0
        if self._kind != _KIND_IDEAL:
            self._obs.reset(self._f_dev)  # the force the device holds, not the brake's floor
        self._a_veh = 0.0
        self._age.reset()
        self._act_fault = False
        self._prev_faults = 0
        self._pc_tick = -(1 << 62)
        self._ref.reset(0.0)
        self.timer.reset()
        self._restart_auth()

    def deactivate(self) -> None:
        """Any state -> INIT: OFF commands from the next step on; clears the SAFE latch."""
        if self._configured:
            self._go_init()

    def override_feedback(self, a_chest_mps2: float) -> None:
        """Diagnosis input: the controller integrates ``a_chest_mps2`` (m/s^2, J211 sign) instead of
        the observer's estimate from the next step on, until :meth:`clear_feedback_override` or
        deactivate(). No frame carries it: a firmware build never calls it. The observer still
        runs and reports its estimate; a non-finite value is caught by the command guard."""
        self._a_fb = float(a_chest_mps2)
        self._fb_override = True

    def clear_feedback_override(self) -> None:
        """Back to the observer's estimate as the controller's feedback."""
        self._fb_override = False

    def trigger(self, tick: int) -> bool:
        """Request ACTIVE with the reference starting at ``tick`` (acts at the next step).
        Ignored (False) unless STANDBY or a recoverable SAFE (which it latches)."""
        return self._configured and self._sm.trigger(tick)

    # ----------------------------------------------------------------------------- hot path

    def step(self, tick: int, rx: RxBatch, tx: TxBatch) -> int:
        """Run one tick. See the class docstring for the contract; returns ``ST_*`` bits.

        The phases: tick checks (:meth:`_catch_up` across missed ticks), :meth:`_receive`,
        :meth:`_estimate`, the state machine's update, :meth:`_command`, :meth:`_transmit`, report.
        Each phase method returns its ``ST_*`` bits, or fault events for the state machine; the
        receive phase, which has both, leaves its events in ``_rx_events`` (a returned pair would be
        a tuple per step). The report stays inline: a method call costs about as much as its work.
        """
        if not self._configured:
            return ST_NOT_CONFIGURED
        t_start = time.perf_counter_ns()
        tx.count = 0
        last = self._last_tick
        if last is not None and not tick > last:
            return self._bad_tick(rx, tx, t_start, tick)
        status = 0
        events = 0
        if last is not None and tick - last > 1:
            status = ST_TICK_SLIP
            events = self._catch_up(tick, last)
        self._last_tick = tick
        status |= self._receive(tick, rx)
        events |= self._rx_events
        sm = self._sm
        prev_state = sm.state
        if prev_state == STANDBY:
            self._select(tick)
        if prev_state != INIT:
            events |= self._estimate(tick, (status & ST_ENCODER_FRESH) != 0)
        state = sm.update(tick, events)
        status |= self._command(tick, prev_state, state)
        state = sm.state  # the command guard may have forced SAFE
        status |= self._transmit(tick, tx, state)
        # report (the step's time last: everything above is in it)
        fa = sm.faults_active
        if fa & ~self._prev_faults:
            status |= ST_NEW_FAULT
        self._prev_faults = fa
        if state == SAFE:
            status |= ST_SAFE
        elif state == INIT:
            status |= ST_INACTIVE
        if self.timer.record(time.perf_counter_ns() - t_start):
            status |= ST_OVERRUN
        return status

    def _select(self, tick: int) -> None:
        """STANDBY: the class of the latest valid OccupantClass frame if it is at most
        ``OCCUPANT_STALE_CYCLES`` cycles old, else the fallback class, and why (``occupant_source``);
        switch members if that changes the member. Outside STANDBY the class stays as it was: latched
        at crash detection (ACTIVE, and SAFE from it) and through a SAFE entered from STANDBY."""
        if tick - self._oc_ok_tick <= self._oc_stale:
            src = OCC_FRAME
            mi = self._oc_ok_member
            self.occupant_class = self._oc_ok_class
            self.occupant_mass_used_kg = self._oc_ok_mass_kg
        else:
            mi = self._fb_member
            self.occupant_class = self._fb_class
            self.occupant_mass_used_kg = math.nan
            rx = self._oc_rx
            if self._oc_rx_tick == -(1 << 62):
                src = OCC_ABSENT
            elif rx == OCC_FRAME or tick - self._oc_rx_tick > self._oc_stale:
                src = OCC_STALE
            else:
                src = rx  # the latest frame, still recent, was invalid or of an unknown class
        self.occupant_source = src
        if mi != self._member:
            self._switch(mi)

    def _catch_up(self, tick: int, last: int) -> int:
        """A tick slip: count it and predict across the missed ticks, so the estimate stays on time;
        more than ``MAX_CATCHUP_TICKS`` of them is the CLOCK fault. Returns the fault events."""
        self.tick_slips += 1
        missed = tick - last - 1
        if missed > MAX_CATCHUP_TICKS:
            return FAULT_CLOCK  # the estimate cannot be trusted after that long a gap
        events = 0
        if self._sm.state != INIT:
            f_in = self._f_hist[self._hist_i]
            for i in range(missed):
                u = f_in if self._kind == _KIND_IDEAL else self._device_input(f_in, last + 1 + i)
                if not self._obs.step(False, 0.0, u, self._age.a_mps2):
                    events |= FAULT_ESTIMATE
        return events

    def _receive(self, tick: int, rx: RxBatch) -> int:
        """Consume rx: SecOC verification of the secured frames, then decode, E2E and value checks;
        ``rx.count`` is set to 0. A valid encoder sample goes to ``_x_belt`` (``ST_ENCODER_FRESH``).
        Returns the ``ST_*`` bits; the fault events go to ``_rx_events``."""
        sm = self._sm
        status = 0
        events = 0
        fresh = False
        y = 0.0
        n = rx.count
        if type(n) is not int or not 0 <= n <= rx.capacity:
            status |= ST_RX_BAD_BATCH
            n = 0 if type(n) is not int or n < 0 else rx.capacity
        decode = self._decode
        stream_of = self._stream_of.get
        secured = self._secured_rx
        ids, lens, rows = rx.ids, rx.lengths, rx.views
        vals = self._v_rx
        for j in range(n):
            fid = ids.item(j)
            stream = stream_of(fid, -1)
            if stream < 0:
                self.rx_ignored += 1  # other traffic, our own tx echoed, unknown ids
                continue
            ln = lens.item(j)
            if fid in secured:
                # SecOC first: a forged, replayed or stale frame never reaches the decoder, so it
                # changes no value, no E2E counter and no fault window
                a = self._verify(fid, rows[j], ln, tick)
                if a != SECOC_OK:
                    self.auth_rejected += 1
                    self._auth_by[a] += 1
                    events |= FAULT_AUTH
                    status |= ST_RX_AUTH
                    if stream == STREAM_OCCUPANT:  # reported as the latest frame, changes no class
                        self._oc_rx_tick = tick
                        self._oc_rx = OCC_INVALID
                    continue
            e2e = decode(fid, rows[j], ln, vals) if 0 <= ln <= FRAME_BYTES else E2E_ERROR_LENGTH
            if e2e == E2E_OK or e2e == E2E_OK_SOME_LOST:
                if stream == STREAM_ENCODER:
                    p = self._p_enc
                    x = vals.item(p[0])
                    if vals.item(p[1]) != 0.0:  # the sensor flags its own sample (NaN counts too)
                        events |= FAULT_SENSOR
                    elif self._x_lo <= x <= self._x_hi:  # false for NaN
                        y = x
                        fresh = True
                        sm.last_encoder_tick = tick
                    else:
                        events |= FAULT_RANGE
                elif stream == STREAM_ACCEL:
                    p = self._p_acc
                    a = vals.item(p[0])
                    if vals.item(p[1]) != 0.0:
                        events |= FAULT_SENSOR
                    elif self._a_lo <= a <= self._a_hi:
                        self._a_veh = a
                        self._age.sample(a, tick)
                        sm.accel_sample(a, tick, self._arm_v > 0.0 and self._pc_v >= self._arm_v
                                        and tick - self._pc_tick <= self._pc_age)
                        sm.last_accel_tick = tick
                    else:
                        events |= FAULT_RANGE
                elif stream == STREAM_PRECRASH:
                    p = self._p_pc
                    vc = vals.item(p[0])
                    sg = vals.item(p[1])
                    if vals.item(p[2]) != PRECRASH_VALID:  # NO_TARGET or anything else: nothing to use
                        pass
                    elif 0.0 <= vc <= V_CLOSE_MAX_MPS and 0.0 <= sg <= SIGMA_MAX_MPS:
                        self._pc_v = vc
                        self._pc_sigma = sg
                        self._pc_tick = tick
                    else:
                        self.precrash_rejected += 1
                        self._pc_tick = -(1 << 62)
                elif stream == STREAM_OCCUPANT:
                    self._occupant(tick, vals)
                else:
                    p = self._p_act
                    fm = vals.item(p[0])
                    if self._fm_lo <= fm <= self._fm_hi:
                        self._f_meas = fm
                        self._act_fault = vals.item(p[1]) != 0.0
                        sm.last_actuator_tick = tick
                    else:
                        events |= FAULT_RANGE
            elif e2e == E2E_REPEATED:
                self.rx_repeated += 1  # same counter again: no new data, not an error
            elif stream == STREAM_PRECRASH:  # an optional sensor: distrust its value, no fault
                self._pc_tick = -(1 << 62)
                self.precrash_rejected += 1
                self.rx_e2e_errors += 1
                status |= ST_RX_ERROR
            elif stream == STREAM_OCCUPANT:  # optional too: distrust the last class, no fault
                self._oc_rx_tick = tick
                self._oc_rx = OCC_INVALID
                self._oc_ok_tick = -(1 << 62)
                self.occupant_rejected += 1
                self.rx_e2e_errors += 1
                status |= ST_RX_ERROR
            else:  # wrong sequence, CRC, length, or anything else the codec may return
                sm.e2e_error(stream, tick)
                self.rx_e2e_errors += 1
                status |= ST_RX_ERROR
        rx.count = 0
        if fresh:
            self._x_belt = y
            status |= ST_ENCODER_FRESH
        if self._act_fault:
            events |= FAULT_ACTUATOR
        self._rx_events = events
        return status

    def _occupant(self, tick: int, vals: np.ndarray) -> None:
        """An authenticated, E2E-valid OccupantClass frame: valid (status VALID, a plausible mass) and
        of a class the design (set) holds, it is the latest valid frame; else it makes the last one
        untrusted (invalid, or unknown class). The mass of a VALID frame is kept for the report."""
        p = self._p_occ
        oc = vals.item(p[0])
        om = vals.item(p[1])
        self._oc_rx_tick = tick
        if vals.item(p[2]) != OCCUPANT_VALID or not 0.0 <= om <= OCCUPANT_MASS_MAX_KG:  # NaN: false
            self._oc_rx = OCC_INVALID
            self._oc_ok_tick = -(1 << 62)
            self.occupant_rejected += 1
            return
        self.occupant_mass_kg = om
        mi = self._member_of_class[int(oc)] if 0.0 <= oc < OCCUPANT_CLASS_VALUES else -1
        if mi < 0:  # EMPTY_OR_UNKNOWN, or a class the set has no design for
            self._oc_rx = OCC_UNKNOWN
            self._oc_ok_tick = -(1 << 62)
            return
        self._oc_rx = OCC_FRAME
        self._oc_ok_tick = tick
        self._oc_ok_member = mi
        self._oc_ok_class = int(oc)
        self._oc_ok_mass_kg = om
        self.occupant_frames += 1

    def _estimate(self, tick: int, fresh: bool) -> int:
        """The observer's step on ``u_k = [force held nd ticks ago, last valid a_veh]`` (through the
        device model for a kind with an envelope), corrected with ``_x_belt`` if ``fresh``. Returns
        the fault events."""
        f_in = self._f_hist[self._hist_i]
        if self._kind != _KIND_IDEAL:
            f_in = self._device_input(f_in, tick)
        self._f_in = f_in
        if not self._obs.step(fresh, self._x_belt if fresh else 0.0, f_in, self._age.a_mps2):
            return FAULT_ESTIMATE
        if fresh and self._kind != _KIND_IDEAL:
            self._pay_out_speed(tick)
        return 0

    def _command(self, tick: int, prev_state: int, state: int) -> int:
        """The force of ``state`` (ACTIVE: reference and controller, reset at the trigger), then the
        last guard; sets ``f_cmd_n`` and ``mode``. Returns the ``ST_*`` bits."""
        sm = self._sm
        status = 0
        if state == ACTIVE:
            ctrl = self._ctrl
            ref = self._ref
            if prev_state != ACTIVE:
                ctrl.reset(self.f_cmd_n)
                ref.reset(sm.dv_window_mps)
                # the last VALID closing speed, if it is recent enough at detection
                ref.precrash(self._pc_v, self._pc_sigma, sm.trigger_tick - self._pc_tick <= self._pc_age)
                # the mass of the frame that chose the design (a force plan's mass rule reads it)
                ref.occupant_mass(self.occupant_mass_used_kg)
                status |= ST_TRIGGERED
                if self._has_pyro:
                    self._pyro = PYRO_FIRE  # crash detected: fire the pretensioner (kept set)
            obs = self._obs
            n_ref = tick - sm.trigger_tick
            a_fb = self._a_fb if self._fb_override else obs.a_chest_mps2
            ar = ref.step(n_ref, self._a_veh, obs.x)
            # the pretensioner's hand-over (rt.controller): the commands that reach the device
            # while it strokes hold at least the belt force the load cell reads, while the chest
            # decelerates less than a stiff rest of the pulse would need (rt.reference a_hold)
            k = tick - self._pyro_tick
            f_hold = self._f_meas if 0 <= k < self._pyro_ticks and -a_fb < ref.a_hold_mps2 else 0.0
            f = ctrl.step(n_ref, ar, ref.done, a_fb, obs.deflection_m, ref.f_plan_n, f_hold)
            if ctrl.limited:
                status |= ST_LIMITED
        elif state == STANDBY:
            f = self._f_pre
        elif state == SAFE:
            f = self._f_fb
        else:
            f = 0.0
        # last guard: nothing non-finite or out of range leaves the core
        if not self._f_min <= f <= self._f_max:
            sm.force_safe(FAULT_COMMAND)
            state = sm.state
            f = self._f_fb if state != INIT else 0.0
        self.f_cmd_n = f
        self.mode = _MODE_OF_STATE[state]
        return status

    def _transmit(self, tick: int, tx: TxBatch, state: int) -> int:
        """Encode the frames due at ``tick`` into tx (the command and the status), then record the
        force the actuator holds from now on for the observer's input. Returns the ``ST_*`` bits."""
        status = 0
        if tick % self._cyc_cmd == 0:
            f = self.f_cmd_n
            mode = self.mode
            v = self._v_cmd
            p = self._p_cmd
            v[p[0]] = f
            v[p[1]] = mode
            v[p[2]] = self._pyro
            if self._put(tx, self._tx_cmd, v, tick, self._sign_cmd):
                self._f_held = f if mode != MODE_OFF else 0.0
                if self._pyro == PYRO_FIRE and self._pyro_tick < 0:
                    self._pyro_tick = tick  # the device fires it 1 + delay_ticks ticks from now
            else:
                status |= self._tx_fail
        if tick % self._cyc_status == 0:
            v = self._v_stat
            p = self._p_stat
            v[p[0]] = self._obs.a_chest_mps2
            v[p[1]] = state
            v[p[2]] = self.timer.overruns
            v[p[3]] = self.faults
            v[p[4]] = self._ref.source if state == ACTIVE else 0
            if not self._put(tx, self._tx_stat, v, tick, self._sign_stat):
                status |= self._tx_fail
        if state != INIT:
            self._f_hist[self._hist_i] = self._f_held
            hi = self._hist_i + 1
            self._hist_i = 0 if hi == self._nd else hi
        return status

    def _device_input(self, c: float, tick: int) -> float:
        """The observer's force input for a device with an envelope: the command that the design
        model's lag (``F_k = alpha F_k-1 + (1 - alpha) c_k``) maps onto the force the device gives
        at ``tick``, so the model's force state follows the device, not the command.

        The demand is the plant's lag, rate limit and range on the held command ``c``; the force is
        the kind's: the brake gives its level while paying out, only the rewind spring (the
        equilibrium force) while webbing goes in, and the belt's own force (the last load-cell
        reading, within those two) while holding; the motor ``min(demand, envelope(v))``; in the
        pretensioner's stroke at least its stall force. ``v`` is the pay-out speed from the
        observer's pay-out estimate (:meth:`_pay_out_speed`). Scalar work only."""
        a = self._alpha
        fl = self._f_lag
        d = a * fl + (1.0 - a) * c
        d = min(max(d, fl - self._df_dev), fl + self._df_dev)
        d = min(max(d, self._a_min), self._a_max)
        if not d == d:  # NaN (c is the core's own guarded command; kept for the contract)
            d = fl
        self._f_lag = d
        v = self._v_est
        if self._kind == _KIND_BRAKE:
            if v > V_HOLD_MPS:
                f = d
            elif v < -V_HOLD_MPS:
                f = self._f_rw
            else:
                f = min(max(self._f_meas, self._f_rw), max(d, self._f_rw))
        elif v >= 0.0:
            f = d
        elif -v >= self._v_max:
            f = 0.0
        else:
            f = min(d, self._p_max / -v)
        k = tick - self._pyro_tick - self._nd
        if 0 <= k < self._pyro_ticks:
            f = max(f, self._stall)
        fp = self._f_dev
        self._f_dev = f
        return (f - a * fp) / (1.0 - a)

    def _pay_out_speed(self, tick: int) -> None:
        """Pay-out speed (m/s) from the observer's pay-out estimate ``C x`` between two encoder
        corrections (the estimate follows the encoder at those ticks)."""
        self._c_row(self._obs.x, self._yh)
        yh = self._yh.item(0)
        dt = (tick - self._t_prev) * self._ts
        if 0 < tick - self._t_prev <= 4 * self._enc_p:
            self._v_est = (yh - self._y_prev) / dt
        else:  # corrections stopped for a while: no speed is known, take the device as holding
            self._v_est = 0.0
        self._y_prev = yh
        self._t_prev = tick

    def _put(self, tx: TxBatch, frame: tuple, values: np.ndarray, tick: int, sign: bool) -> bool:
        """Encode ``frame`` (a ``self._tx`` entry) into tx, and sign it if ``sign``; on failure the
        reason is in ``_tx_fail``.

        The freshness value is the step's tick, or one after the last signed value if the tick did
        not advance (the CLOCK reaction's SAFE command): a receiver takes each value once only."""
        n = tx.count
        if not 0 <= n < tx.capacity:
            self._tx_fail = ST_TX_FULL
            self.tx_errors += 1
            return False
        idx, buf, npv, fid, ln = frame
        rc = self.codec.encode(idx, values, buf)
        if rc != ENC_OK and rc != ENC_CLAMPED and rc != ENC_NAN:
            self._tx_fail = ST_TX_ENCODE  # nothing was written
            self.tx_errors += 1
            return False
        if sign:
            fv = tick if tick > self._fv_sent else self._fv_sent + 1
            if self._sign(fid, buf, fv) != SECOC_OK:  # an unsigned frame would only be dropped
                self._tx_fail = ST_TX_ENCODE
                self.tx_errors += 1
                self.auth_sign_errors += 1
                return False
            self._fv_sent = fv
        np.copyto(tx.rows[n], npv)
        tx.ids[n] = fid
        tx.lengths[n] = ln
        tx.count = n + 1
        return True

    def _bad_tick(self, rx: RxBatch, tx: TxBatch, t_start: int, tick: int) -> int:
        """Tick not after the previous one: CLOCK fault, SAFE, send only the SAFE command now."""
        rx.count = 0
        sm = self._sm
        sm.force_safe(FAULT_CLOCK)
        status = ST_BAD_TICK | ST_NEW_FAULT
        if sm.state == SAFE:
            status |= ST_SAFE
            f, mode = self._f_fb, MODE_SAFE
        else:
            status |= ST_INACTIVE
            f, mode = 0.0, MODE_OFF
        self.f_cmd_n, self.mode = f, mode
        v, p = self._v_cmd, self._p_cmd
        v[p[0]] = f
        v[p[1]] = mode
        v[p[2]] = self._pyro
        if not self._put(tx, self._tx_cmd, v, tick, self._sign_cmd):
            status |= self._tx_fail
        if self.timer.record(time.perf_counter_ns() - t_start):
            status |= ST_OVERRUN
        return status

    # ----------------------------------------------------------------------------- views

    @property
    def state(self) -> int:
        """Current state (``rt.state_machine.INIT/STANDBY/ACTIVE/SAFE``)."""
        return self._sm.state if self._configured else INIT

    @property
    def faults(self) -> int:
        """Fault bits as sent in CtrlStatus_Faults: latched since SAFE was entered | active now
        | OVERRUN if any step overran since activate()."""
        if not self._configured:
            return 0
        ov = FAULT_OVERRUN if self.timer.overruns else 0
        return self._sm.faults | self._sm.faults_active | ov

    @property
    def faults_active(self) -> int:
        """Fault conditions present in the last step."""
        return self._sm.faults_active if self._configured else 0

    @property
    def faults_seen(self) -> int:
        """Every fault bit seen since activate()."""
        return self._sm.faults_seen if self._configured else 0

    @property
    def a_chest_est_mps2(self) -> float:
        """Estimated chest acceleration (m/s^2, J211 sign)."""
        return self._obs.a_chest_mps2

    @property
    def deflection_est_m(self) -> float:
        """Estimated chest deflection (m, positive in compression)."""
        return self._obs.deflection_m

    @property
    def a_ref_mps2(self) -> float:
        """Reference used in the last ACTIVE step (m/s^2)."""
        return self._ctrl.a_ref_mps2

    @property
    def reference(self) -> OnlineReference | TableReference:
        """The reference object (read its attributes: ``source``, ``w_mps``, ``a_target_mps2``...)."""
        return self._ref

    @property
    def precrash_mps(self) -> tuple[float, float, int]:
        """Last valid PreCrash (closing speed m/s, sigma m/s, tick; tick very negative if none)."""
        return self._pc_v, self._pc_sigma, self._pc_tick

    @property
    def integral_mps(self) -> float:
        """Controller integral of (a_chest - a_ref) (m/s)."""
        return self._ctrl.integral_mps

    @property
    def x_hat(self) -> np.ndarray:
        """Read-only view of the observer state (deviation from equilibrium)."""
        return self._obs.x

    @property
    def f_in_n(self) -> float:
        """Force the observer took as the actuator input in the last step (N)."""
        return self._f_in

    @property
    def a_veh_mps2(self) -> float:
        """Last valid vehicle acceleration sample (m/s^2)."""
        return self._a_veh

    @property
    def x_belt_m(self) -> float:
        """Last valid belt pay-out sample (m)."""
        return self._x_belt

    @property
    def f_meas_n(self) -> float:
        """Last valid measured actuator force (N)."""
        return self._f_meas

    @property
    def f_held_n(self) -> float:
        """Force of the last ActuatorCmd sent (N)."""
        return self._f_held

    @property
    def trigger_tick(self) -> int:
        """Tick at which ACTIVE started (reference time origin); very negative if never."""
        return self._sm.trigger_tick

    @property
    def auth_rejected_by(self) -> dict[str, int]:
        """Secured frames dropped since configure/activate, per reason: ``mac`` (forged, corrupted or
        another key), ``replay`` (freshness not after the last accepted), ``stale`` (older than the
        acceptance window), ``length``, ``error_argument`` (``rt.secoc`` statuses). Allocates: not
        for the tick loop."""
        return {name.lower(): self._auth_by[k] for k, name in enumerate(STATUS_NAMES) if k}

    @property
    def overruns(self) -> int:
        """Steps longer than the budget since activate()."""
        return self.timer.overruns

    @property
    def design_used(self) -> Design:
        """The design (set member) the core runs now: the class of ``occupant_class``'s, latched at
        crash detection."""
        return self._members[self._member].design


def _find_frame(codec, name: str) -> int:
    """Index of frame ``name``: the frame whose signals include ``<name>_CRC`` (the DBC prefixes every
    frame's E2E signals with the frame name, and the codec interface has no frame-name look-up).
    Configure time only: probes indices until the codec refuses one."""
    key = name + "_CRC"
    found = []
    for i in range(_MAX_FRAMES):
        try:
            names = codec.signal_names(i)
        except (IndexError, KeyError, ValueError):
            break
        if key in names:
            found.append(i)
    if len(found) != 1:
        raise ConfigureError(f"the frame table has {len(found)} frames named {name!r} (by signal {key!r})")
    return found[0]


_MAX_FRAMES = 256
