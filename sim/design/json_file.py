"""``design.json`` as a file: its text, writing it, reading and checking it (light: no plant or
control imports).

The reader is ``rt.config.read_design_json`` (the firmware core's own, through ``rt.files``):
:func:`read_design_file` gives it the name the sim side has used, so a design file is read one way
everywhere; :func:`read_design` adds the schema check (``rt.config.load_design``) and the plant the
design was made for. :func:`design_text` is the one writer's text (sorted keys, hash checked).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

from rt.config import DesignError, design_hash, load_design, read_design_json
from rt.errors import InputError
from sim.devices.actuator_kinds import ActuatorSpec

if TYPE_CHECKING:
    from sim.model.plant import DesignModel

__all__ = ["design_actuator", "design_text", "read_design", "read_design_file", "write_design"]


def read_design_file(path) -> dict:
    """The JSON object of a design file (not yet validated).

    Raises
    ------
    InputError
        (``rt.config.DesignError``, a subclass) one line naming the file and the problem: cannot be
        read, not a regular file, too large, not UTF-8, not JSON, nested too deep, not an object.
    """
    return read_design_json(path)


def design_text(design: dict) -> str:
    """The text of ``design.json`` for ``design`` (a dict from ``sim.design.design_file.make_design``;
    hash checked)."""
    if design.get("hash") != design_hash(design):
        raise InputError("design dict hash does not match its content: re-create it with make_design")
    return json.dumps(design, indent=1, sort_keys=True) + "\n"


def write_design(path: str | Path, design: dict) -> Path:
    """Write ``design`` as JSON to ``path`` (atomically: a temporary file moved into place); returns
    the path. In a run folder use ``RunFolder.write_text(name, design_text(design))`` instead."""
    p = Path(path)
    text = design_text(design)
    tmp = p.with_name(f".tmp-{os.getpid()}.{p.name}")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, p)
    except OSError as exc:
        raise InputError(f"cannot write design file {p}: {exc.strerror or exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return p


def read_design(path: str | Path, plant: DesignModel | None = None) -> dict:
    """Read and check ``design.json``: format, version, hash and schema (``rt.config.load_design``)
    and, if ``plant`` is given, that it was made for these plant parameters.

    Raises
    ------
    InputError
        One line naming the problem.
    """
    p = Path(path)
    d = read_design_file(p)  # the one reader (rt.config.read_design_json); its errors name the file
    return check_design(d, plant=plant, name=f"design file {p}")


def check_design(d: dict, plant: DesignModel | None = None, actuator: ActuatorSpec | None = None,
                 name: str = "design") -> dict:
    """``d`` if it is a valid design (format, version, hash and schema: ``rt.config.load_design``),
    made for ``plant``'s parameters and ``actuator`` where they are given; else ``InputError``, one
    line beginning with ``name``'s problem. A design set (``rt.config.load_design_set``: one design
    per occupant class) is valid for a plant when the member of the plant's occupant's class was
    made for it, and for an actuator when its members were (they share one)."""
    from rt.config import FORMAT, VERSION, is_design_set, load_design_set

    if is_design_set(d):
        try:
            load_design_set(d)
        except DesignError as e:
            raise InputError(f"{name}: {e}") from None
        if plant is not None:
            member = d["classes"].get(str(plant.occupant.class_id))
            if member is None:
                raise InputError(f"{name}: the design set has no design for class {plant.occupant.class_id} "
                                 f"({plant.occupant.name})")
            check_design(member, plant=plant, name=f"{name} (class {plant.occupant.class_id})")
        if actuator is not None and design_actuator(d) != actuator:
            raise InputError(f"{name} was made for actuator {design_actuator(d).label}, not {actuator.label}")
        return d

    ver = d.get("version") if isinstance(d, dict) else None
    if isinstance(d, dict) and d.get("format") == FORMAT and (
            isinstance(ver, bool) or not isinstance(ver, int | type(None))):
        # rt.config's message shows the value unquoted: the string "6" would read "version 6 is not
        # supported (expected 6)"
        raise InputError(f"{name}: version {ver!r} is a {type(ver).__name__}, expected the integer {VERSION}")
    try:
        load_design(d)
    except DesignError as e:
        raise InputError(f"{name}: {e}") from None
    if plant is not None:
        made_for = d.get("meta", {}).get("plant_sha256")  # load_design checked meta is an object
        now = plant.params.sha256
        if made_for != now:
            raise InputError(f"design was made for plant {made_for} but the current plant parameters "
                             f"hash to {now}")
    if actuator is not None and design_actuator(d) != actuator:
        raise InputError(f"{name} was made for actuator {design_actuator(d).label}, not {actuator.label}")
    return d


def design_actuator(design: dict) -> ActuatorSpec:
    """The actuator a design file records (its ``actuator`` section as an ``ActuatorSpec``; of a
    design set, its members', which they share)."""
    return ActuatorSpec.from_design(base_member(design)["actuator"])


def base_member(design: dict) -> dict:
    """``design``, or of a design set its fallback class's member (what the members share is
    checked by ``rt.config.load_design_set``)."""
    from rt.config import is_design_set

    if is_design_set(design):
        return design["classes"][str(design["fallback_class"])]
    return design

