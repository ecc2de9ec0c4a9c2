"""``activebelt campaign``: spec -> cases -> the missing ones run on dask -> results, campaign.json, report.

:func:`execute` is the machinery ``sensitivity`` shares: it runs what the store lacks and writes
results.parquet and campaign.json, also after an interruption (then with ``"interrupted": true``;
KeyboardInterrupt is re-raised for the exit status 130).
"""

from __future__ import annotations

import json
import shlex
import time
from dataclasses import dataclass

from activebelt.campaign import sampling
from activebelt.campaign.cases import (
    Case,
    check_cases,
    code_version,
    git_describe,
    make_cases,
    one_designs_needed,
)
from activebelt.campaign.designs import DESIGNS_DIR, ensure_one_designs
from activebelt.campaign.options import check_where
from activebelt.campaign.progress import progress
from activebelt.campaign.report import (
    HIST_KEYS,
    check_report_keys,
    histograms_name,
    plot_histograms,
    write_report,
)
from activebelt.campaign.results import rows as result_rows
from activebelt.campaign.results import write_parquet
from activebelt.campaign.runner import connect, run_cases
from activebelt.campaign.spec import DESIGN_ONE, load_spec
from activebelt.campaign.store import Store, write_atomic

#: campaigns of fewer cases are prepared (drawn, keyed, checked) within seconds: no progress line
PREPARE_QUIETLY = 20_000


@dataclass
class Outcome:
    """What :func:`execute` did: the rows of every case and campaign.json's content."""

    rows: list[dict]
    meta: dict
    interrupted: bool = False


def unique_cases(cases: list[Case]) -> list[Case]:
    seen: dict[str, Case] = {}
    for c in cases:
        seen.setdefault(c.key, c)
    return list(seen.values())


def execute(
    spec,
    cases: list[Case],
    store: Store,
    *,
    workers: int | None,
    scheduler: str | None,
    limit: int | None = None,
    retry_failed: bool = False,
    post=None,
    kind: str = "campaign",
    quiet: bool = False,
) -> Outcome:
    """Run the cases the store lacks (at most ``limit``), then write results.parquet and campaign.json
    (also after an interrupt, with the cases that finished before it; ``quiet``: no progress)."""
    t0 = time.perf_counter()
    unique = unique_cases(cases)
    todo = []
    for c in unique:
        rec = store.get(c.key)
        if rec is None or (retry_failed and rec.get("status") == "failed"):
            todo.append(c)
    todo = todo[:limit] if limit is not None else todo
    ran = {"ok": 0, "failed": 0}  # filled as cases complete: right after an interrupt too
    where = None
    interrupted = False
    try:
        if todo:
            with connect(workers, scheduler, quiet=quiet) as (client, where):
                run_cases(client, todo, store, post=post, counts=ran, quiet=quiet)
    except KeyboardInterrupt:
        interrupted = True
    table = result_rows(cases, store, spec.keep)
    status = [r["status"] for r in table]
    counts = {
        "cases": len(cases),
        "unique": len(unique),
        "ok": status.count("ok"),
        "failed": status.count("failed"),
        "missing": status.count("missing"),
        "run_now": len(todo),
        "run_now_ok": ran["ok"],
        "run_now_failed": ran["failed"],
    }
    meta = {
        "kind": kind,
        "spec_file": spec.path,
        "spec_sha256": spec.sha256,
        "spec": spec.raw,
        "runner": spec.runner,
        "design": spec.design,
        "code_version": code_version(),
        "git_describe": git_describe(),
        "cluster": where,
        "counts": counts,
        "complete": counts["missing"] == 0,
        "interrupted": interrupted,
        "wall_s": time.perf_counter() - t0,
    }
    write_parquet(table, store.root / "results.parquet")
    write_atomic(store.root / "campaign.json", json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n")
    if interrupted:
        raise KeyboardInterrupt
    return Outcome(rows=table, meta=meta)


def command_line(args) -> str:
    """The ``activebelt campaign`` command of ``args`` as one would type it (report.md's first line)."""
    argv = ["activebelt", "campaign", args.spec, "--out", args.out]
    if args.scheduler is not None:
        argv += ["--scheduler", args.scheduler]
    elif args.workers is not None:
        argv += ["--workers", str(args.workers)]
    if args.limit is not None:
        argv += ["--limit", str(args.limit)]
    if args.retry_failed:
        argv.append("--retry-failed")
    return shlex.join(argv)


def run(args) -> int:
    """The ``campaign`` subcommand (``args``: spec, out, workers, scheduler, limit, retry_failed,
    max_cases, quiet).

    Every check (spec, case count, cases, report keys, folder, workers or scheduler) comes before
    any work: the samples are drawn only when their count is within ``--max-cases``, the folder is
    made only when all is checked, the one design before the cases' keys are final (a key hashes
    the design file)."""
    spec = load_spec(args.spec)
    check_where(args)
    n = sampling.case_count(spec)
    sampling.check_case_count(n, args.max_cases, f"campaign file {spec.path}")
    check_report_keys(spec)
    # a million cases take a minute or two to draw, key and check: said, not silent
    with progress(desc=f"preparing {n} cases", quiet=args.quiet or n < PREPARE_QUIETLY):
        samples = sampling.samples(spec)
        store = Store(args.out)
        design_dir = store.root / DESIGNS_DIR
        cases = make_cases(spec, samples, design_dir)
        check_cases(cases, spec)
    store.check_writable()
    needed = one_designs_needed(cases) if spec.design == DESIGN_ONE else {}
    if needed:
        ensure_one_designs(needed, code_version(), quiet=args.quiet)
        cases = make_cases(spec, samples, design_dir)
    outcome = execute(
        spec,
        cases,
        store,
        workers=args.workers,
        scheduler=args.scheduler,
        limit=args.limit,
        retry_failed=args.retry_failed,
        quiet=args.quiet,
    )
    sobol = None
    if spec.sampling == "sobol" and outcome.meta["complete"]:
        sobol = {
            k: sampling.sobol_indices(spec.factors, [r.get(k) for r in outcome.rows], spec.seed)
            for k, _ in HIST_KEYS
        }
        outcome.meta["sobol"] = sobol
        write_atomic(
            store.root / "campaign.json",
            json.dumps(outcome.meta, indent=2, sort_keys=True, default=str) + "\n",
        )
    plot_histograms(outcome.rows, store.root / histograms_name(spec), title=spec.name)
    write_report(
        store.root / "report.md", spec, outcome.rows, outcome.meta, sobol=sobol, command=command_line(args)
    )
    print(
        json.dumps(
            {"out": str(store.root), **outcome.meta["counts"], "wall_s": round(outcome.meta["wall_s"], 3)}
        )
    )
    return 0
