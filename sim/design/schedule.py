"""The delays a design uses, derived from the DBC schedule and the controller node's stated budget.

A sample or a command crosses the bus in at most the frame's worst-case response time (WCRT,
``sim.design.can_timing.analyse_dbc``, Davis et al. 2007), and the core and the actuator act only at
tick boundaries, so in whole ticks (a frame that arrives exactly at a boundary is read there;
``rt.config.ticks_for``, with which the loader checks a design file's ticks against its figures)::

    encoder age     a_enc = ceil(WCRT_BeltEncoder / tick)        sample at tick k, used at k + a_enc
    crash-sensor age a_acc = ceil(WCRT_CrashSensor / tick)
    command delay   d_cmd = ceil((exec_budget + WCRT_ActuatorCmd) / tick)
                          core tick k -> the actuator applies the command at k + d_cmd
    actuator.delay_ticks = d_cmd - 1                             (rt.core adds the first tick)

``exec_budget_us`` is the controller node's stated execution budget per tick (receive, core step,
encode, queue the ActuatorCmd): a design parameter, not a measurement, so the design is the same
byte for byte on every machine. Whether a machine's node meets it is a benchmark figure
(``activebelt budget``). The figures follow the DBC: frames that grow (e.g. a SecOC MAC) lengthen
the WCRTs and, once a tick boundary is crossed, the delays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from rt.config import ticks_for
from rt.enums import TICK_US
from rt.errors import InputError

#: the frames whose WCRTs the delays are made of
ENCODER_FRAME, ACCEL_FRAME, COMMAND_FRAME = "BeltEncoder", "CrashSensor", "ActuatorCmd"
#: [E] the controller node's stated execution budget per tick (us). The generated C step takes
#: 0.35 us median on a desktop core (``activebelt budget``), a few us on a 200 MHz MCU; the node's
#: glue around it (read the CAN FD receive FIFO, E2E checks, encode and queue the ActuatorCmd) is
#: tens of us on an MCU. 50 us is half the tick: that fits with margin, and with the
#: ActuatorCmd's WCRT (106.25 us for its 12-byte SecOC frame) it keeps the command within 2 ticks.
EXEC_BUDGET_US = 50.0


@dataclass(frozen=True)
class ScheduleDelays:
    """The design's delays (ticks) and the figures they come from (us); see the module docstring."""

    exec_budget_us: float
    encoder_wcrt_us: float
    accel_wcrt_us: float
    command_wcrt_us: float

    @property
    def encoder_age_ticks(self) -> int:
        return ticks_for(self.encoder_wcrt_us)

    @property
    def accel_age_ticks(self) -> int:
        return ticks_for(self.accel_wcrt_us)

    @property
    def command_delay_ticks(self) -> int:
        return max(1, ticks_for(self.exec_budget_us + self.command_wcrt_us))

    @property
    def actuator_delay_ticks(self) -> int:
        """``actuator.delay_ticks``: the command delay beyond the core's own tick."""
        return self.command_delay_ticks - 1

    def to_design(self) -> dict:
        """The design file's ``schedule`` section (rt.config checks the derived ticks against it)."""
        return {"exec_budget_us": self.exec_budget_us, "encoder_wcrt_us": self.encoder_wcrt_us,
                "accel_wcrt_us": self.accel_wcrt_us, "command_wcrt_us": self.command_wcrt_us}


@cache
def _wcrts_us(path: str | None) -> dict:
    from sim.design.can_timing import analyse_dbc

    bus = analyse_dbc(path)
    frames = {f["name"]: f for f in bus["frames"]}
    out = {}
    for name in (ENCODER_FRAME, ACCEL_FRAME, COMMAND_FRAME):
        if name not in frames:
            raise InputError(f"the DBC has no frame {name}: cannot derive the design's delays")
        if not frames[name]["ok"]:
            raise InputError(f"frame {name} misses its deadline in the DBC schedule "
                             f"(WCRT {frames[name]['wcrt_s'] * 1e6:.1f} us): no delay can be derived")
        out[name] = frames[name]["wcrt_s"] * 1e6
    return out


def schedule_delays(exec_budget_us: float = EXEC_BUDGET_US,
                    dbc_path: str | Path | None = None) -> ScheduleDelays:
    """The delays for a stated node budget ``exec_budget_us`` (us, in (0, one tick]) on the DBC's schedule
    (``dbc_path``, default ``can_dbc/activebelt.dbc``).

    Raises
    ------
    InputError
        The budget is not in (0, one tick], or the DBC does not load or is not schedulable.
    """
    if (isinstance(exec_budget_us, bool) or not isinstance(exec_budget_us, (int, float))
            or not (math.isfinite(exec_budget_us) and 0 < exec_budget_us <= TICK_US)):
        raise InputError(f"execution budget {exec_budget_us!r} us must be in (0, {TICK_US}] us (one tick)")
    w = _wcrts_us(None if dbc_path is None else str(dbc_path))
    return ScheduleDelays(exec_budget_us=float(exec_budget_us), encoder_wcrt_us=w[ENCODER_FRAME],
                          accel_wcrt_us=w[ACCEL_FRAME], command_wcrt_us=w[COMMAND_FRAME])
