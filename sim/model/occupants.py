"""The occupant family: the Hybrid III 5th female, 50th male and 95th male of the design model.

Each occupant is one plant parameter file in ``sim/params`` (the same names, its own values) whose
``[occupant]`` section holds what is not a plant parameter: the name a run is given, the class the
seat's occupant-classification system reports (the ``OccupantClass`` frame), the occupant's stated
size, and its injury references (CTI intercepts, chest-deflection limits, the space ahead of the
chest). Sources and scaling rules are in the files and in docs/REFERENCE.md, "The occupant family". The
design model seating one is ``sim.model.plant.occupant_model``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from importlib import resources

from rt.errors import InputError
from sim.model.params import load_params

__all__ = ["Occupant", "OCCUPANTS", "DEFAULT_OCCUPANT", "body_mass_changes", "body_mass_kg", "occupant",
           "occupant_of", "occupant_params"]
#: the dummy's bodies in a plant parameter file (the spool is the retractor's)
DUMMY_BODIES = ("pelvis", "thorax", "sternum", "clavicle", "neck", "head", "upper_arm", "lower_arm", "thigh",
                "lower_leg")

#: name -> packaged parameter file; the first is the default occupant
_FILES = {"h3-50m": "hybrid3_50th.toml", "h3-05f": "hybrid3_05f.toml", "h3-95m": "hybrid3_95m.toml"}
#: the names a run can seat, the default first
OCCUPANTS = tuple(_FILES)
DEFAULT_OCCUPANT = OCCUPANTS[0]

_NUMBERS = ("total_mass_kg", "stature_m", "sitting_height_m", "length_scale", "mass_scale", "cti_a_int_g",
            "cti_d_int_m", "deflection_design_m", "deflection_regulatory_m", "deflection_ncap_good_m",
            "deflection_ncap_poor_m", "space_m")


@dataclass(frozen=True)
class Occupant:
    """One occupant's identity and injury references (SI units but the CTI's g).

    Attributes
    ----------
    name : str
        ``h3-05f``, ``h3-50m`` or ``h3-95m``.
    label : str
        E.g. "Hybrid III 5th percentile female".
    class_id : int
        The class an occupant-classification system reports for it (``OccupantClass_Class``).
    total_mass_kg, stature_m, sitting_height_m : float
        The dummy's stated size.
    length_scale, mass_scale : float
        Its length and mass against the 50th male (the scaling rule's lambda_L and lambda_m).
    cti_a_int_g, cti_d_int_m : float
        CTI intercepts: ``CTI = a3ms / cti_a_int_g + d_max / cti_d_int_m``.
    deflection_design_m : float
        The firmware's design limit of the chest deflection (35 mm for the 50th).
    deflection_regulatory_m, deflection_ncap_good_m, deflection_ncap_poor_m : float
        The regulatory limit (FMVSS 208) and Euro NCAP's higher and lower performance limits,
        reported beside the design limit.
    space_m : float
        The excursion space ahead of the chest (S0; 0.2 m for the 50th, the paper's).
    sources : dict
        Each number's source text, by key.
    """

    name: str
    label: str
    class_id: int
    total_mass_kg: float
    stature_m: float
    sitting_height_m: float
    length_scale: float
    mass_scale: float
    cti_a_int_g: float
    cti_d_int_m: float
    deflection_design_m: float
    deflection_regulatory_m: float
    deflection_ncap_good_m: float
    deflection_ncap_poor_m: float
    space_m: float
    sources: dict

    @property
    def intercepts(self) -> tuple[float, float]:
        """``(A_int_g, D_int_m)``: what ``sim.injury.metrics.cti`` takes."""
        return self.cti_a_int_g, self.cti_d_int_m

    def summary(self) -> dict:
        """The keys a run summary carries for its occupant."""
        return {"occupant": self.name, "occupant_label": self.label,
                "occupant_deflection_design_mm": self.deflection_design_m * 1e3,
                "occupant_deflection_regulatory_mm": self.deflection_regulatory_m * 1e3,
                "occupant_space_m": self.space_m}


def occupant_of(raw: dict, where: str) -> Occupant | None:
    """The occupant a parsed plant file describes (its ``[occupant]`` section); None without one.

    Raises
    ------
    InputError
        A section with a missing or non-finite entry, or a non-positive number.
    """
    sec = raw.get("occupant")
    if sec is None:
        return None
    if not isinstance(sec, dict):
        raise InputError(f"{where}: [occupant] must be a table")
    for key in ("name", "label"):
        if not isinstance(sec.get(key), str) or not sec[key]:
            raise InputError(f"{where}: [occupant] needs a text '{key}'")
    cid = sec.get("class_id")
    if isinstance(cid, bool) or not isinstance(cid, int) or not 1 <= cid <= 15:
        raise InputError(f"{where}: [occupant] class_id must be an integer 1..15")
    values, sources = {}, {}
    for key in _NUMBERS:
        e = sec.get(key)
        if not isinstance(e, dict) or not {"value", "unit", "source"} <= set(e):
            raise InputError(f"{where}: [occupant] '{key}' needs value, unit and source")
        v = e["value"]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not v > 0:
            raise InputError(f"{where}: [occupant] '{key}' must be a finite number > 0")
        values[key], sources[key] = float(v), str(e["source"])
    return Occupant(name=sec["name"], label=sec["label"], class_id=cid, sources=sources, **values)


def occupant(name: str) -> Occupant:
    """A packaged occupant by name.

    Raises
    ------
    InputError
        An unknown name (the message lists the known ones).
    """
    if name not in _FILES:
        raise InputError(f"unknown occupant {name!r}: one of {', '.join(OCCUPANTS)}")
    return _packaged(name)


@cache
def _packaged(name: str) -> Occupant:
    path = resources.files("sim.params").joinpath(_FILES[name])
    params = load_params(path) if name != DEFAULT_OCCUPANT else load_params()
    occ = occupant_of(params.raw, f"sim/params/{_FILES[name]}")
    if occ is None or occ.name != name:
        raise InputError(f"sim/params/{_FILES[name]}: its [occupant] section does not name {name!r}")
    return occ


def occupant_params(name: str):
    """The packaged plant parameters of an occupant (``sim.model.params.PlantParams``)."""
    occupant(name)
    if name == DEFAULT_OCCUPANT:
        return load_params()
    return load_params(resources.files("sim.params").joinpath(_FILES[name]))


def body_mass_kg(params) -> float:
    """The dummy's mass in a plant's parameters (kg): the sum of its bodies, the spool left out (what
    a seat-weight classification estimates, of a varied occupant too)."""
    return float(math.fsum(params[f"{b}_mass_kg"] for b in DUMMY_BODIES))


def body_mass_changes(factor) -> list[str]:
    """The plant changes (``--plant-param`` specs, ``sim.model.variation``) that scale every body's
    mass by ``factor`` (a number, or its text as given): the occupant of the same size heavier or
    lighter, as a campaign's ``occupant_mass`` factor varies him."""
    return [f"{b}_mass_kg=x{factor}" for b in DUMMY_BODIES]
