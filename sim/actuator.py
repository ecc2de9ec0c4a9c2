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

:meth:`step` works on a ``sim.model.plant.Stepper`` (it writes the stepper's retractor parameters
and lock position on entering SAFE) and returns what to pass to ``Stepper.step``; the HIL plant node
uses it the same way.
"""

from __future__ import annotations

import math
from collections import deque

from rt.enums import MODE_ACTIVE, MODE_NAMES, MODE_OFF, MODE_SAFE, MODE_STANDBY, TICK_S  # noqa: F401 (MODE_NAMES re-exported)
from sim.errors import InputError
from sim.model.derive import NQ
from sim.model.plant import IDX, MODE_FORCE, MODE_LOCKED, Stepper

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
        self._pending = (mode0, self.f_n)
        self._line: deque = deque([self._pending] * delay_ticks)

    def command(self, mode: int, f_cmd_n: float) -> None:
        """The core's command of this tick (takes effect 1 + delay_ticks ticks later)."""
        self._pending = (int(mode), float(f_cmd_n))

    def step(self, stepper: Stepper) -> tuple[int, float]:
        """Start of a tick: the plant mode and force for ``Stepper.step`` over this tick."""
        self._line.append(self._pending)
        mode, f_cmd = self._line.popleft()
        self.mode = mode
        if mode == SAFE:
            if not self.locked:
                self._lock(stepper)
            return MODE_LOCKED, 0.0
        if self.locked:  # SAFE -> STANDBY recovery: the motor takes over at the held force
            self.locked = False
        target = 0.0 if mode == OFF else (f_cmd if math.isfinite(f_cmd) else self.f_n)
        f = self.alpha * self.f_n + (1.0 - self.alpha) * target
        f = min(max(f, self.f_n - self.df_n), self.f_n + self.df_n)
        self.f_n = min(max(f, self.f_min_n), self.f_max_n)
        return MODE_FORCE, self.f_n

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
