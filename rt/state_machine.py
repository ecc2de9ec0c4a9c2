"""Mode logic of the core: INIT -> STANDBY -> ACTIVE, and SAFE on faults.

States (``CtrlStatus_State``; the actuator mode sent with each is in brackets)::

    INIT    0  configured, not active                        [OFF,     0 N]
    STANDBY 1  active, waiting for a crash                   [STANDBY, f_pretension_n]
    ACTIVE  2  crash detected: closed-loop force control     [ACTIVE,  controller output]
    SAFE    3  fault: locked retractor with load limiter     [SAFE,    f_fallback_n]

Transitions (checked once per tick, faults first)::

    INIT    -> STANDBY  activate(tick)
    STANDBY -> ACTIVE   crash_detect_delay_ticks after the vehicle lost at least crash_detect_dv_mps
                        within the last crash_detect_window_ticks (valid a_veh samples), or
                        trigger(tick); the reference clock starts at that tick

Crash detection is a velocity change over a sliding window, as restraint ECUs decide (not one
threshold on acceleration): ``dv_window = ts_a * sum(last n samples)`` with ``n =
crash_detect_window_ticks / accel_period_ticks`` and ``ts_a`` the sample period. A short, hard blow
(a door slam, a hammer on the sensor, a pothole) carries little velocity change however high its
peak, and the crash sensor's anti-alias filter keeps that change in the samples whatever the blow's
phase; a crash keeps losing speed. The window sum is kept running (one add and one subtract per
sample) and summed afresh once per window length, so rounding cannot drift.

Armed detection (the design's optional ``safety.precrash_arm_mps``): while a valid PreCrash sample
not older than ``reference.precrash_max_age_ticks`` reports a closing speed of at least
``precrash_arm_mps``, a second, quicker rule also fires: ``crash_detect_armed_dv_mps`` lost within
the last ``crash_detect_armed_window_ticks`` (the newest samples of the same window, summed newest
first). The radar says an object is closing fast; the crash sensor need only confirm contact, and
a few milliseconds sooner is the largest share of the one design's loss against its yardsticks
(``benchmarks/bench_decompose.py``). A misuse event under an armed rule (a pothole while a car ahead
closes, a near miss) still loses less than the armed threshold (a 10 g, 5 ms bump 0.31 m/s against
0.5 m/s; ``tests/test_misuse.py``), and a parking bump is below the arming speed.
    STANDBY -> SAFE     any fault (recoverable)
    ACTIVE  -> SAFE     any fault (latched)
    SAFE    -> STANDBY  only if SAFE was entered from STANDBY, no crash was detected or triggered since,
                        and no fault was present for ``recovery_ticks`` consecutive ticks
    any     -> INIT     deactivate()

Recovery policy: a restraint must not switch modes back and forth during a crash, so SAFE entered
from ACTIVE, or a SAFE during which a crash is detected or triggered, is latched until deactivate()
(a new ignition cycle). A fault in STANDBY (no crash going on) recovers to STANDBY after it has been
absent for ``recovery_ticks = max(encoder/accel/actuator timeouts, e2e_window_ticks)``: the time the
slowest detector needs to see the fault again. Crash detection keeps running in SAFE.

Fault bits (``CtrlStatus_Faults``, the DBC's value table, names and values from ``rt.enums``);
detection delay counted from the cause::

    ACCEL_E2E       1    more than e2e_error_budget CRC/sequence/length errors of CrashSensor frames
    ENCODER_E2E     2    ... of BeltEncoder frames      in the last e2e_window_ticks ticks
    ACTUATOR_E2E    4    ... of ActuatorStatus frames   (the step that decodes the error too many)
    ACCEL_STALE     8    no valid CrashSensor sample for > accel_timeout_ticks (at tick last + timeout + 1)
    ENCODER_STALE   16   same for BeltEncoder, encoder_timeout_ticks
    ACTUATOR_STALE  32   same for ActuatorStatus, actuator_timeout_ticks
    SENSOR          64   a sensor frame reports status != 0 (the step that decodes it)
    ACTUATOR        128  the last valid ActuatorStatus has a non-zero fault flag (from that step on)
    RANGE           256  x_belt_m / a_veh_mps2 NaN or outside the design ranges, f_meas_n NaN or
                         outside [0, 1.25 f_max_n] (the step that decodes it)
    OVERRUN         512  a step took longer than the budget: reported only, no SAFE (see below)
    ESTIMATE        1024 non-finite observer estimate (at most one tick after it arises)
    CLOCK           2048 step tick not after the previous one, or more than MAX_CATCHUP_TICKS (10)
                         ticks skipped (that step)
    COMMAND         4096 the final command guard caught a non-finite or out-of-range force (that step)
    AUTH            8192 a secured frame failed SecOC verification (rt.secoc; that step): reported
                         only, no SAFE (see below)

OVERRUN does not lead to SAFE: in this prototype the core runs on a desktop OS in CPython, where a
late step (GC, scheduler) says nothing about the estimate; a target build would add a watchdog.
AUTH does not lead to SAFE either: the core drops the frame before its E2E check, so it changes
nothing, and a fault an attacker could raise at will by sending forged frames must not be able to
force the restraint out of service. A flood that keeps the genuine frames away reaches SAFE through
the STALE timeouts.
"""

from __future__ import annotations

from rt.config import Design

# States and fault bits are the DBC's value tables (rt.enums); re-exported here for the importers
# that know them as rt.state_machine names.
from rt.enums import (  # noqa: F401
    ACTIVE,
    FAULT_ACCEL_E2E,
    FAULT_ACCEL_STALE,
    FAULT_ACTUATOR,
    FAULT_ACTUATOR_E2E,
    FAULT_ACTUATOR_STALE,
    FAULT_AUTH,
    FAULT_CLOCK,
    FAULT_COMMAND,
    FAULT_ENCODER_E2E,
    FAULT_ENCODER_STALE,
    FAULT_ESTIMATE,
    FAULT_NAMES,
    FAULT_OVERRUN,
    FAULT_RANGE,
    FAULT_SENSOR,
    INIT,
    SAFE,
    STANDBY,
    STATE_NAMES,
    fault_names,
)

#: faults that do not change the mode (reported only)
FAULTS_INFO = FAULT_OVERRUN | FAULT_AUTH
#: rx streams for :meth:`StateMachine.e2e_error`
STREAM_ACCEL, STREAM_ENCODER, STREAM_ACTUATOR = 0, 1, 2
_STREAM_FAULT = (FAULT_ACCEL_E2E, FAULT_ENCODER_E2E, FAULT_ACTUATOR_E2E)

_NEVER = -(1 << 62)  # a tick long before any real one


class StateMachine:
    """Mode and fault logic. The core reports samples and events; :meth:`update` decides.

    Attributes read by the core: ``state``, ``faults`` (latched since SAFE was entered, cleared on
    recovery), ``faults_active`` (present this tick), ``faults_seen`` (all since activate),
    ``trigger_tick`` (reference time origin), ``safe_latched``.
    """

    def __init__(self, design: Design) -> None:
        s = design.safety
        self._dv_thr = s.crash_detect_dv_mps
        self._n_win = s.crash_detect_window_ticks // design.sensors.accel_period_ticks
        self._tp = design.sensors.accel_period_ticks * design.ts_s
        self._delay = s.crash_detect_delay_ticks
        self._armed_thr = s.crash_detect_armed_dv_mps
        self._m_win = s.crash_detect_armed_window_ticks // design.sensors.accel_period_ticks
        self._win = [0.0] * self._n_win
        self._t_enc = s.encoder_timeout_ticks
        self._t_acc = s.accel_timeout_ticks
        self._t_act = s.actuator_timeout_ticks
        self._window = s.e2e_window_ticks
        # per rx stream, the ticks of its last budget+1 E2E errors (ring)
        self._rings = tuple([_NEVER] * (s.e2e_error_budget + 1) for _ in _STREAM_FAULT)
        self._ring_n = s.e2e_error_budget + 1
        self.recovery_ticks = max(self._t_enc, self._t_acc, self._t_act, self._window)
        self.state = INIT
        self._reset(0)

    def _reset(self, tick: int) -> None:
        self.faults = 0
        self.faults_active = 0
        self.faults_seen = 0
        self.last_encoder_tick = tick  # the timeouts run from activation: a grace period to start up
        self.last_accel_tick = tick
        self.last_actuator_tick = tick
        self._clear_window()
        self.trigger_tick = _NEVER
        self.safe_latched = False
        self._trigger_pending = False
        self._trigger_req = 0
        self._clear_ticks = 0
        for ring in self._rings:
            for i in range(len(ring)):
                ring[i] = _NEVER
        self._ring_i = [0, 0, 0]
        self._e2e_until = [_NEVER, _NEVER, _NEVER]

    def _clear_window(self) -> None:
        win = self._win
        for i in range(self._n_win):
            win[i] = 0.0
        self._wi = 0
        self._wsum = 0.0
        self.dv_window_mps = 0.0
        self.detect_tick = _NEVER

    def activate(self, tick: int) -> None:
        """INIT -> STANDBY with all timers started at ``tick``."""
        self._reset(tick)
        self.state = STANDBY

    def deactivate(self) -> None:
        """Any state -> INIT (clears the SAFE latch)."""
        self.state = INIT
        self.safe_latched = False
        self._trigger_pending = False

    def trigger(self, tick: int) -> bool:
        """Request crash mode with the reference starting at ``tick``; acts at the next update.
        Returns False (ignored) when not activated or already ACTIVE."""
        if self.state == INIT or self.state == ACTIVE:
            return False
        self._trigger_pending = True
        self._trigger_req = tick
        return True

    def accel_sample(self, a_veh_mps2: float, tick: int, armed: bool = False) -> None:
        """Take a valid vehicle-acceleration sample (finite, range-checked by the core) into the
        detection window; the first tick at which the window's velocity change reaches the
        threshold (or, ``armed``, the armed rule's: module docstring) is ``detect_tick``."""
        win = self._win
        i = self._wi
        self._wsum += a_veh_mps2 - win[i]
        win[i] = a_veh_mps2
        i += 1
        if i == self._n_win:
            i = 0
            s = 0.0
            for v in win:
                s += v
            self._wsum = s
        self._wi = i
        dv = self._wsum * self._tp
        self.dv_window_mps = dv
        if self.detect_tick != _NEVER:
            return
        if -dv >= self._dv_thr:
            self.detect_tick = tick
        elif armed and self._m_win > 0:
            n = self._n_win
            j = i
            sa = 0.0
            for _ in range(self._m_win):  # the newest samples, newest first
                j = j - 1 if j > 0 else n - 1
                sa += win[j]
            if -sa * self._tp >= self._armed_thr:
                self.detect_tick = tick

    def e2e_error(self, stream: int, tick: int) -> None:
        """Record one E2E error (CRC, sequence or length) of rx ``stream`` (``STREAM_*``) at ``tick``."""
        ri = self._ring_i
        ring = self._rings[stream]
        i = ri[stream]
        ring[i] = tick
        i += 1
        if i == self._ring_n:
            i = 0
        ri[stream] = i
        # ring[i] is now the oldest of the last budget+1 errors: the fault holds while it is in the
        # window, so keep that end tick and let update() compare one number per stream
        self._e2e_until[stream] = ring[i] + self._window

    def update(self, tick: int, events: int) -> int:
        """Evaluate faults (``events``: fault bits raised by the core this tick) and the transitions.
        Returns the new state."""
        state = self.state
        if state == INIT:
            return state
        act = events
        if tick - self.last_encoder_tick > self._t_enc:
            act |= FAULT_ENCODER_STALE
        if tick - self.last_accel_tick > self._t_acc:
            act |= FAULT_ACCEL_STALE
        if tick - self.last_actuator_tick > self._t_act:
            act |= FAULT_ACTUATOR_STALE
        until = self._e2e_until
        if tick < until[0]:
            act |= FAULT_ACCEL_E2E
        if tick < until[1]:
            act |= FAULT_ENCODER_E2E
        if tick < until[2]:
            act |= FAULT_ACTUATOR_E2E
        self.faults_active = act
        self.faults_seen |= act
        act &= ~FAULTS_INFO
        dt = self.detect_tick
        crash = (dt != _NEVER and tick - dt >= self._delay) or self._trigger_pending
        if state == STANDBY:
            if act:
                self.state = SAFE
                self.faults = act
                self._clear_ticks = 0
                self.safe_latched = crash  # a crash is going on: no way back
                self._trigger_pending = False
            elif crash:
                self.state = ACTIVE
                self.trigger_tick = self._trigger_req if self._trigger_pending else tick
                self._trigger_pending = False
        elif state == ACTIVE:
            if act:
                self.state = SAFE
                self.faults = act
                self.safe_latched = True
        else:  # SAFE
            self.faults |= act
            self._trigger_pending = False
            if crash:
                self.safe_latched = True
            if not self.safe_latched:
                self._clear_ticks = 0 if act else self._clear_ticks + 1
                if self._clear_ticks >= self.recovery_ticks:
                    self.state = STANDBY
                    self.faults = 0
                    self._clear_window()
        return self.state

    def force_safe(self, fault: int) -> None:
        """Go to SAFE now (latched) for a fault found after :meth:`update` (the command guard)."""
        if self.state != INIT:
            self.state = SAFE
            self.safe_latched = True
        self.faults |= fault
        self.faults_active |= fault
        self.faults_seen |= fault

