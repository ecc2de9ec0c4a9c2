"""The SIL controller node: ``sim.loop.firmware_side.FirmwareSide`` (the ``rt`` core behind frames, with
per-cycle records) on a CAN bus.

Because a cycle is a pure function of the tick and the frames, a logged run can be replayed through
a fresh node (``hil.runner.replay``) and gives the logged commands bit for bit. Lock-step runs
(simulated time) give the core an unlimited execution budget: an overrun there would only say the
host was busy, and it would leak wall-clock timing into CtrlStatus frames and break replay. Real-time
runs use the core's budget (``rt.timing.BUDGET_NS``). Against real hardware (e.g. ``--bus
pcan:PCAN_USBBUS1`` and a real actuator) run it without ``--lockstep``: the core then runs on the
host clock at 10 kHz with absolute deadlines::

    python -m hil.controller_node --bus pcan:PCAN_USBBUS1 --design design.json --out DIR
"""

from __future__ import annotations

import sys

from hil.node_process import main as _node_main


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.controller_node --bus SPEC --design FILE [--lockstep] [--ticks N] --out DIR``."""
    return _node_main("ctrl", argv)


__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
