"""The options ``campaign`` and ``sensitivity`` share (argparse only: the parser stays cheap)."""

from __future__ import annotations

import argparse
import os

from activebelt.options import positive_int


def add_run_options(p: argparse.ArgumentParser) -> None:
    """SPEC, --out, where the cases run (--workers N | --scheduler ADDRESS), --limit, --retry-failed."""
    p.add_argument("spec", metavar="SPEC.toml", help="the campaign file (examples/ documents one)")
    p.add_argument(
        "--out",
        required=True,
        help="campaign folder: the store, results.parquet, campaign.json, "
        "report (a rerun into it runs only the missing cases)",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        metavar="N",
        help=f"a local dask cluster of N worker processes (default: {os.cpu_count() or 1}, the CPUs)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run on an existing dask cluster (dask scheduler / dask worker, dask-jobqueue, "
        "Kubernetes ...); the folder must be on a file system every worker sees",
    )
    p.add_argument(
        "--limit", type=positive_int, default=None, metavar="N", help="run at most N of the missing cases now"
    )
    p.add_argument("--retry-failed", action="store_true", help="run the failed cases again too")
    p.add_argument(
        "--max-cases", type=positive_int, default=None, metavar="N",
        help="refuse a campaign of more than N cases (default 1000000; checked before any sample is drawn)",
    )
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (cases done, failed, time left)")


def workers_of(args) -> int | None:
    """The local cluster's size (None with --scheduler)."""
    if args.scheduler is not None:
        return None
    return args.workers or os.cpu_count() or 1


def check_where(args) -> None:
    """The checks of where a campaign runs and writes, before any work (one-line InputErrors):
    ``--out`` (``activebelt.options.check_out``: creates nothing), ``--workers`` against the
    machine, ``--scheduler`` by dask's handshake under a deadline."""
    from activebelt.campaign.runner import check_workers, probe_scheduler
    from activebelt.options import check_out

    check_out(args.out)
    if args.scheduler is not None:
        probe_scheduler(args.scheduler)
    else:
        check_workers(args.workers)
