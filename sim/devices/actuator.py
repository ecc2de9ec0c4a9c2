"""Belt-force actuator model: transport delay, first-order lag, rate and range limits, SAFE lock.

Timeline (tick k = ``k * ts_s``): the core's step k produces a command (mode, force) and hands it to
:meth:`Actuator.command`. At the start of tick k + 1 + ``delay_ticks``, :meth:`Actuator.step` takes
it (one tick of computation/transport delay plus the actuator's own pure delay) and returns the force
that the plant holds over ``[t, t + ts_s)``::

    F_k = clip(alpha F_{k-1} + (1 - alpha) c,  F_{k-1} +- r ts,  [f_min, f_max]),  alpha = exp(-2 pi f_bw ts)

i.e. a first-order lag of bandwidth ``f_bw`` discretized for a force held per tick (the same
recursion the observer's design model uses, ``sim.design.observer``), then the rate limit ``r`` and
the range. Modes (``ActuatorCmd_Mode``):

* OFF (0): target 0 N (unpowered); STANDBY (1) and ACTIVE (2): target = commanded force.
* SAFE (3): the retractor locks with its load limiter at ``f_fallback_n``: the plant runs in
  ``MODE_LOCKED`` (spring-damper to a lock position, force capped by the limiter). The lock position
  is the current spool position minus the spring stretch that carries the force held at that moment
  (capped at the limiter level), so neither the webbing position nor the belt force jumps.
  The pretensioner of the passive retractor is disabled (it belongs to the passive belt).

:class:`Actuator` is the ``ideal`` kind (the paper's force source): :meth:`Actuator.step` works on a
``sim.model.plant.Stepper`` (it writes the stepper's retractor parameters and lock position on
entering SAFE) and returns what to pass to ``Stepper.step``; :meth:`Actuator.tick` runs the whole
tick. :class:`EnvelopeActuator` is a device a car could carry (``sim.devices.actuator_kinds``): the lagged
command above is its DEMAND, and the plant gives only the force the device can give:

* ``semi-active`` (pay-out brake): the retractor runs locked all the time, the brake level (the
  demand) as its load limiter: the webbing pays out only above that level, going in it is free
  (the lock follows it and only the rewind spring pulls: ``MODE_LOCKED``'s rewind rule);
* ``electric`` (motor): ``MODE_FORCE`` with force ``min(demand, envelope(v))``, the envelope
  ``ActuatorSpec.force_max_n`` of the webbing speed ``v``, re-evaluated every quarter tick; a
  quarter whose end speed the force would violate is re-run with the force the end speed allows
  (less pull means less speed in, so the re-run stays inside), so the force and speed at every
  quarter's ends are inside the envelope;
* the pyrotechnic pretensioner (both): fired by the ActuatorCmd_Pyro flag (latched, once), it
  pulls the lock position in at ``pyro_stroke_m / pyro_time_s`` for ``pyro_time_s`` until the belt
  force reaches ``pyro_stall_n`` (the passive retractor's pretensioner, ``MODE_LOCKED``), the
  retractor locked at ``max(demand, pyro_stall_n)`` meanwhile; the motor takes over after the
  stroke.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from rt.enums import MODE_ACTIVE, MODE_NAMES, MODE_OFF, MODE_SAFE, MODE_STANDBY, TICK_S  # noqa: F401 (MODE_NAMES re-exported)
from rt.errors import InputError
from sim.model.derive import NQ
from sim.model.plant import IDX, MODE_FORCE, MODE_LOCKED, NX, Stepper

#: the DBC's ActuatorCmd_Mode values (rt.enums) under the short names this module's users know
OFF, STANDBY, ACTIVE, SAFE = MODE_OFF, MODE_STANDBY, MODE_ACTIVE, MODE_SAFE
#: [E] actuator bandwidth (Hz): an electric belt-force actuator (motor + ball screw on the spool)
BANDWIDTH_HZ = 100.0
#: [E] force-rate limit (N/s): 0 -> 16 kN in 8 ms
F_RATE_MAX_N_PER_S = 2.0e6
F_MAX_N = 16000.0


def lag_alpha(bandwidth_hz: float, ts_s: float) -> float:
    """Pole of the per-tick first-order lag, ``exp(-2 pi f_bw ts)``."""
    return math.exp(-2.0 * math.pi * bandwidth_hz * ts_s)


class Actuator:
    """Belt-force actuator at the retractor.

    Parameters
    ----------
    bandwidth_hz : float
        First-order lag corner (Hz), > 0.
    f_rate_max_n_per_s : float
        Force-rate limit (N/s), > 0.
    f_max_n : float
        Largest force (N); the smallest is ``f_min_n`` (default 0: a belt cannot push).
    f_fallback_n : float
        Load-limiter level in SAFE (N).
    delay_ticks : int
        Pure delay beyond the one tick from command to effect.
    ts_s : float
        Tick (s); default the core's tick.
    f0_n : float
        Force held at the start (N), e.g. the pretension the core's STANDBY command asks for.
    mode0 : int
        Mode at the start.
    """

    def __init__(self, *, bandwidth_hz: float = BANDWIDTH_HZ, f_rate_max_n_per_s: float = F_RATE_MAX_N_PER_S,
                 f_max_n: float = F_MAX_N, f_fallback_n: float = 4000.0, delay_ticks: int = 0,
                 ts_s: float = TICK_S, f_min_n: float = 0.0, f0_n: float = 0.0, mode0: int = STANDBY) -> None:
        for name, v in (("bandwidth_hz", bandwidth_hz), ("f_rate_max_n_per_s", f_rate_max_n_per_s),
                        ("ts_s", ts_s)):
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"actuator: {name} must be > 0, got {v!r}")
        if not (0 <= f_min_n < f_max_n and f_min_n <= f_fallback_n <= f_max_n):
            raise InputError("actuator: needs 0 <= f_min_n < f_max_n and f_fallback_n in [f_min_n, f_max_n]")
        if isinstance(delay_ticks, bool) or not isinstance(delay_ticks, int) or delay_ticks < 0:
            raise InputError(f"actuator: delay_ticks must be an integer >= 0, got {delay_ticks!r}")
        if mode0 not in (OFF, STANDBY, ACTIVE, SAFE):
            raise InputError(f"actuator: unknown mode {mode0!r}")
        self.alpha = lag_alpha(bandwidth_hz, ts_s)
        self.bandwidth_hz = bandwidth_hz
        self.df_n = f_rate_max_n_per_s * ts_s
        self.f_min_n, self.f_max_n = float(f_min_n), float(f_max_n)
        self.f_fallback_n = float(f_fallback_n)
        self.delay_ticks = delay_ticks
        self.f_n = float(min(max(f0_n, f_min_n), f_max_n))  # force held over the current tick
        self.mode = mode0
        self.locked = False
        self._pending = (mode0, self.f_n, False)
        self._line: deque = deque([self._pending] * delay_ticks)

    kind = "ideal"
    #: tick (s) at which the pretensioner fired; None: not fired (or none)
    fired_at_s: float | None = None

    def command(self, mode: int, f_cmd_n: float, pyro: bool = False) -> None:
        """The core's command of this tick (takes effect 1 + delay_ticks ticks later); ``pyro``
        fires the pretensioner of a kind that has one (latched by the device once set)."""
        self._pending = (int(mode), float(f_cmd_n), bool(pyro))

    def tick(self, stepper: Stepper, t_s: float, a0: float, a1: float) -> float:
        """Run the plant over one tick from ``t_s`` with this actuator (vehicle acceleration ``a0``
        at ``t_s``, ``a1`` at the tick's end); returns the belt force at the end (N, NaN if the
        integration failed)."""
        mode_p, f_in = self.step(stepper)
        f_out = stepper.step(t_s, mode_p, f_in, a0, a1)
        self.after_step(f_out)
        return f_out

    def step(self, stepper: Stepper) -> tuple[int, float]:
        """Start of a tick: the plant mode and force for ``Stepper.step`` over this tick."""
        mode, f_cmd = self._next()
        if mode == SAFE:
            if not self.locked:
                self._lock(stepper)
            return MODE_LOCKED, 0.0
        if self.locked:  # SAFE -> STANDBY recovery: the motor takes over at the held force
            self.locked = False
        return MODE_FORCE, self._demand(mode, f_cmd)

    def _next(self) -> tuple[int, float]:
        """The command that reaches the device this tick (mode and force; fires the pretensioner)."""
        self._line.append(self._pending)
        mode, f_cmd, _pyro = self._line.popleft()
        self.mode = mode
        return mode, f_cmd

    def _demand(self, mode: int, f_cmd: float) -> float:
        """Lag, rate limit and range of the commanded force: the force the device aims at (N)."""
        target = 0.0 if mode == OFF else (f_cmd if math.isfinite(f_cmd) else self.f_n)
        f = self.alpha * self.f_n + (1.0 - self.alpha) * target
        f = min(max(f, self.f_n - self.df_n), self.f_n + self.df_n)
        self.f_n = min(max(f, self.f_min_n), self.f_max_n)
        return self.f_n

    def after_step(self, f_plant_n: float) -> None:
        """Report the force the plant held at the end of the tick (locked mode: the limiter's)."""
        if self.locked and math.isfinite(f_plant_n):
            self.f_n = f_plant_n

    def _lock(self, stepper: Stepper) -> None:
        rp = stepper.rp
        k_lock = rp[0]
        rp[2] = self.f_fallback_n  # load limiter at the fallback level
        rp[3] = rp[4] = math.inf  # no pretensioner
        rp[5] = 0.0
        f_hold = min(max(self.f_n, 0.0), self.f_fallback_n)
        # locked force = k (x_s - x_lock) + c v_s: place x_lock so that it equals f_hold right now
        v_s = stepper.x[NQ + IDX["x_s"]]
        stepper.rs[0] = stepper.x[IDX["x_s"]] - (f_hold - rp[1] * v_s) / k_lock
        self.locked = True

    @property
    def f_meas_n(self) -> float:
        """The force the actuator holds (N): what its force sensor reports."""
        return self.f_n


class EnvelopeActuator(Actuator):
    """A belt actuator a car could carry: ``semi-active`` (pay-out brake) or ``electric`` (motor),
    both with a pyrotechnic pretensioner (module docstring).

    Parameters
    ----------
    envelope : rt.config.Actuator or sim.devices.actuator_kinds.ActuatorSpec
        Kind and envelope: ``kind``, ``bandwidth_hz``, ``f_rate_max_n_per_s``, ``f_min_n``,
        ``f_max_n``, ``p_max_w`` / ``v_max_mps`` (electric), ``pyro_stroke_m``, ``pyro_time_s``,
        ``pyro_stall_n`` (m, s, N).
    f_fallback_n, delay_ticks, ts_s, f0_n, mode0
        As :class:`Actuator`; ``f0_n`` is the demand at the start (the STANDBY command).
    f_start_n : float
        The belt force at the start (N): the equilibrium's pretension.
    """

    #: parts of a tick the motor's envelope is re-evaluated in
    PARTS = 4

    def __init__(self, envelope, *, f_fallback_n: float = 4000.0, delay_ticks: int = 0, ts_s: float = TICK_S,
                 f0_n: float = 0.0, f_start_n: float = 0.0, mode0: int = STANDBY) -> None:
        kind = envelope.kind
        if kind not in ("semi-active", "electric"):
            raise InputError(f"actuator: EnvelopeActuator takes semi-active or electric, not {kind!r}")
        super().__init__(bandwidth_hz=envelope.bandwidth_hz, f_rate_max_n_per_s=envelope.f_rate_max_n_per_s,
                         f_max_n=envelope.f_max_n, f_fallback_n=f_fallback_n, delay_ticks=delay_ticks,
                         ts_s=ts_s, f_min_n=envelope.f_min_n, f0_n=f0_n, mode0=mode0)
        self.kind = kind
        self.ts_s = ts_s
        if kind == "electric":
            self.p_max_w, self.v_max_mps = float(envelope.p_max_w), float(envelope.v_max_mps)
        else:
            self.p_max_w = self.v_max_mps = 0.0  # a brake cannot reel in
        self.pyro_stroke_m = float(envelope.pyro_stroke_m or 0.0)
        self.pyro_time_s = float(envelope.pyro_time_s or 0.0)
        self.pyro_stall_n = float(envelope.pyro_stall_n or 0.0)
        self.fired_at_s = None
        self.f_phys_n = float(f_start_n)  # the belt force the device holds (its load cell)
        self._held = kind == "semi-active"  # the retractor runs locked (brake or pretensioner)
        self._x_save = np.zeros(NX)
        self._t_s = 0.0  # start of the current tick (s): when a pyro flag arriving now fires

    def force_max_n(self, v_payout_mps: float) -> float:
        """The envelope: the largest force at webbing speed ``v_payout_mps`` (m/s, + paying out); see
        ``sim.devices.actuator_kinds.ActuatorSpec.force_max_n``."""
        if v_payout_mps >= 0.0:
            return self.f_max_n
        v_in = -v_payout_mps
        if self.kind == "semi-active" or v_in >= self.v_max_mps:
            return 0.0
        return min(self.f_max_n, self.p_max_w / v_in)

    def pyro_active(self, t_s: float) -> bool:
        """The pretensioner is in its stroke at ``t_s``."""
        return self.fired_at_s is not None and self.fired_at_s <= t_s < self.fired_at_s + self.pyro_time_s

    def _next(self) -> tuple[int, float]:
        self._line.append(self._pending)
        mode, f_cmd, pyro = self._line.popleft()
        self.mode = mode
        if pyro and self.fired_at_s is None and self.pyro_stroke_m > 0.0:
            self.fired_at_s = self._t_s  # once: the device latches it
        return mode, f_cmd

    def tick(self, stepper: Stepper, t_s: float, a0: float, a1: float) -> float:
        self._t_s = t_s
        mode, f_cmd = self._next()
        rp = stepper.rp
        if mode == SAFE:
            if not self.locked:
                self._lock(stepper)
                self._held = True
            self._pyro_params(rp)
            f_out = stepper.step(t_s, MODE_LOCKED, 0.0, a0, a1)
        else:
            self.locked = False
            demand = self._demand(mode, f_cmd)
            pyro = self.pyro_active(t_s)
            if self.kind == "semi-active" or pyro:
                if not self._held:  # the motor hands over to the pretensioner: no jump in force
                    self._place_lock(stepper, self.f_phys_n)
                    self._held = True
                rp[2] = max(demand, self.pyro_stall_n) if pyro else demand
                self._pyro_params(rp)
                f_out = stepper.step(t_s, MODE_LOCKED, 0.0, a0, a1)
            else:
                self._held = False
                f_out = self._motor(stepper, t_s, demand, a0, a1)
        if math.isfinite(f_out):
            self.f_phys_n = f_out
        return f_out

    def _pyro_params(self, rp) -> None:
        """The C retractor's pretensioner entries: the fired stroke, or none."""
        if self.fired_at_s is None:
            rp[3] = rp[4] = math.inf
            rp[5] = 0.0
        else:
            rp[3] = self.fired_at_s
            rp[4] = self.fired_at_s + self.pyro_time_s
            rp[5] = self.pyro_stroke_m / self.pyro_time_s
            rp[6] = self.pyro_stall_n

    def _place_lock(self, stepper: Stepper, f_hold_n: float) -> None:
        rp = stepper.rp
        v_s = stepper.x[NQ + IDX["x_s"]]
        stepper.rs[0] = stepper.x[IDX["x_s"]] - (f_hold_n - rp[1] * v_s) / rp[0]

    def _lock(self, stepper: Stepper) -> None:
        rp = stepper.rp
        rp[2] = self.f_fallback_n
        self._place_lock(stepper, min(max(self.f_phys_n, 0.0), self.f_fallback_n))
        self.locked = True

    def _motor(self, stepper: Stepper, t_s: float, demand_n: float, a0: float, a1: float) -> float:
        """One tick of the motor in PARTS parts, each inside the envelope at both ends."""
        x = stepper.x
        iv = NQ + IDX["x_s"]
        n = self.PARTS
        h = self.ts_s / n
        f_out = math.nan
        for j in range(n):
            t0, aa, ab = t_s + j * h, a0 + (a1 - a0) * j / n, a0 + (a1 - a0) * (j + 1) / n
            f = min(demand_n, self.force_max_n(float(x[iv])))
            np.copyto(self._x_save, x)
            f_out = stepper.step_part(t0, h, MODE_FORCE, f, aa, ab)
            f_end = min(f, self.force_max_n(float(x[iv])))
            if f_end < f:  # the end speed allows less: re-run the part with that force
                np.copyto(x, self._x_save)
                f_out = stepper.step_part(t0, h, MODE_FORCE, f_end, aa, ab)
            if not math.isfinite(f_out):
                break
        return f_out

    @property
    def f_meas_n(self) -> float:
        """The belt force the device holds (N): what its load cell reports."""
        return self.f_phys_n


def make_actuator(envelope, *, f_fallback_n: float, delay_ticks: int, ts_s: float, f0_n: float,
                  f_start_n: float) -> Actuator:
    """The plant's actuator for a design's ``actuator`` section (``rt.config.Actuator``) or an
    ``ActuatorSpec``: :class:`Actuator` for ``ideal``, :class:`EnvelopeActuator` otherwise."""
    if envelope.kind == "ideal":
        return Actuator(bandwidth_hz=envelope.bandwidth_hz, f_rate_max_n_per_s=envelope.f_rate_max_n_per_s,
                        f_max_n=envelope.f_max_n, f_min_n=envelope.f_min_n, f_fallback_n=f_fallback_n,
                        delay_ticks=delay_ticks, ts_s=ts_s, f0_n=f0_n)
    return EnvelopeActuator(envelope, f_fallback_n=f_fallback_n, delay_ticks=delay_ticks, ts_s=ts_s,
                            f0_n=f0_n, f_start_n=f_start_n)
