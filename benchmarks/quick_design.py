"""The design of the benchmarks' ``--quick`` runs: the firmware's one design as shipped
(``rt._generated.design_tables``, generated from ``make_design(None)`` for the nominal plant and the
default electric actuator), so that a smoke run does not spend the up to a minute of a design. Where the
shipped tables do not load (another design schema) or were made for other plant parameters than
today's (stale tables), the design is made now instead (slow), with a note on stderr. Not a
benchmark (no ``bench_`` prefix: ``make bench`` and ``benchmarks/results.py --with-bench`` do not
run it)."""

from __future__ import annotations

import sys


def shipped_one_design(plant=None) -> dict | None:
    """The shipped one design (checked by ``rt.config.load_design``), or None if it does not load or
    was made for other plant parameters than ``plant``'s (default: the nominal design model)."""
    from rt._generated import design_tables
    from rt.config import DesignError, load_design
    from sim.model.plant import DesignModel

    plant = plant if plant is not None else DesignModel()
    try:
        d = design_tables.as_dict()
        load_design(d)
    except DesignError:
        return None
    return d if d.get("meta", {}).get("plant_sha256") == plant.params.sha256 else None


def quick_one_design(plant=None) -> tuple[dict, str]:
    """``(design, source)``: the shipped one design, else ``make_design(None, plant=plant)``."""
    d = shipped_one_design(plant)
    if d is not None:
        return d, "rt._generated.design_tables (shipped make_design(None))"
    from sim.design.design_file import make_design

    print("quick: the shipped design tables do not fit today's schema or plant; making the one design "
          "(up to a minute)", file=sys.stderr, flush=True)
    return make_design(None, plant=plant), "make_design(None)"
