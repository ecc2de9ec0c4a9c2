"""The SIL plant node: ``sim.loop.plant_side.PlantSide`` (the design model, its sensors and the belt-force
actuator, as frames) on a CAN bus.

Run it alone against a controller on a real or virtual bus::

    python -m hil.plant_node --bus socketcan:vcan0 --pulse ncap56 --design design.json --lockstep --out DIR

Link faults (drop, delay, ...) are applied on the wire (``hil.lockstep.make_link``); this node
applies the plant-side ones: ``actuator_fault`` (the status frame's fault flag).
"""

from __future__ import annotations

import sys

from hil.node_process import main as _node_main


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.plant_node --bus SPEC --pulse P --design FILE [--lockstep] --out DIR``."""
    return _node_main("plant", argv)


__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
