"""Argument types that more than one subcommand takes."""

from __future__ import annotations

import argparse


def int_at_least(minimum: int):
    """An argparse type: an integer >= ``minimum``, else a one-line error naming the value."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{v} is below {minimum}")
        return v

    return parse


#: a sensor-noise seed: an integer >= 0 (numpy's SeedSequence takes no negative seeds)
seed = int_at_least(0)
#: a count of workers, cases, ...
positive_int = int_at_least(1)


ACTUATOR_HELP = ("controlled belt's actuator: ideal | semi-active | electric[:key=value,...] (keys such as "
                 "f_max_kn, p_max_kw, v_max_mps, pyro_stroke_mm; sim/params/actuators.toml; "
                 "default electric, or the kind a --design file records)")


def add_actuator(p) -> None:
    """The ``--actuator KIND[:key=value,...]`` option (parsed by the command: its errors are one
    line through ``sim.actuator_kinds.parse_actuator``)."""
    p.add_argument("--actuator", default=None, metavar="KIND[:key=value,...]", help=ACTUATOR_HELP)


def resolve_actuator(text: str | None, design_path: str | None):
    """The ``ActuatorSpec`` a controlled run uses: ``--actuator`` if given (a ``--design`` file must
    then record the same), else the kind the design file records, else the default (electric).
    Returns None when the design file decides (read later, with its checks)."""
    from sim.actuator_kinds import DEFAULT_CONTROLLED, default_spec, parse_actuator

    if text is not None:
        return parse_actuator(text)
    return None if design_path is not None else default_spec(DEFAULT_CONTROLLED)
