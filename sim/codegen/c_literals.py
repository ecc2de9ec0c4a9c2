"""Exact C double literals for the generated C (``c_tables``: the coefficient tables and the step;
``c_core``: the firmware core)."""

from __future__ import annotations

import math

from rt.errors import InputError


def c_double(x: float) -> str:
    """C double literal, exact (repr round-trips; C parses decimal correctly rounded)."""
    x = float(x)
    if not math.isfinite(x):
        raise InputError(f"non-finite coefficient {x!r}")
    s = repr(x)
    return f"({s})" if s.startswith("-") else s
