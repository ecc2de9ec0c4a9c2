"""Enumerations and the tick, taken from the DBC's generated tables (``rt/_generated/frames.py``).

The DBC (``can_dbc/activebelt.dbc``) is the one definition of every frame, signal and value table;
this module only gives the values of its tables names that code can import. Nothing here is a copy
of a number.
"""

from __future__ import annotations

from rt._generated.frames import TICK_US

#: the core's tick: 100 us (the DBC's schedule is in these ticks)
TICK_NS = TICK_US * 1000
TICK_S = TICK_US / 1e6  # division, not * 1e-6: 100 / 1e6 is exactly the double 1e-4
#: ticks per second (10 kHz)
TICKS_PER_S = 1_000_000 // TICK_US
