"""Reading a design file's JSON object (light: no plant or control imports)."""

from __future__ import annotations

import json
from pathlib import Path

from sim.errors import InputError


def read_design_file(path) -> dict:
    """The JSON object of a design file (not yet validated); InputError one-liners otherwise."""
    p = Path(path)
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read design file {p}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"design file {p} is not JSON: {exc.msg} at line {exc.lineno}") from None
    if not isinstance(d, dict):
        raise InputError(f"design file {p} does not hold a JSON object")
    return d
