"""``activebelt sensitivity``: the design model's sensitivity analysis (open loop, against the nominal)."""

from __future__ import annotations

from activebelt.campaign.options import add_run_options


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sensitivity",
        help="sensitivity of a_chest and x_belt to plant parameters (open loop, one-at-a-time and Sobol)",
    )
    add_run_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    """Run the sensitivity file ``args.spec`` into ``args.out`` (see activebelt.campaign.sensitivity)."""
    from activebelt.campaign import sensitivity
    from activebelt.campaign.options import workers_of

    args.workers = workers_of(args)
    return sensitivity.run(args)
