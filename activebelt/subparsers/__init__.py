"""The subcommands of ``activebelt``, one module each, in the order ``activebelt --help`` lists them.

Each module has ``add_parser(subparsers)``, which adds its options and sets ``func=run``, and
``run(args) -> int``, the exit status. A module imports the library inside ``run``: building the
parser then stays cheap (no scipy or matplotlib for ``--help`` or an argument error).
"""

from __future__ import annotations

from activebelt.subparsers import (
    bound,
    budget,
    campaign,
    codegen,
    compare,
    design,
    profile,
    sensitivity,
    sil,
    simulate,
)

COMMANDS = (simulate, profile, bound, design, sil, codegen, budget, campaign, sensitivity, compare)
