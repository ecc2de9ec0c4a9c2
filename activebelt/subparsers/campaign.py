"""``activebelt campaign``: many simulate (or sil) runs over sampled factors on dask -> results.parquet,
report.md (docs/CAMPAIGNS.md)."""

from __future__ import annotations

from activebelt.campaign.options import add_run_options


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "campaign", help="many simulate or sil runs over sampled factors, on dask.distributed"
    )
    add_run_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    """Run the campaign file ``args.spec`` into ``args.out`` (see activebelt.campaign.command)."""
    from activebelt.campaign import command
    from activebelt.campaign.options import workers_of

    args.workers = workers_of(args)
    return command.run(args)
