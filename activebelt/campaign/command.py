"""``activebelt campaign``: spec -> cases -> the missing ones run on dask -> results, campaign.json, report.

:func:`execute` is the machinery ``sensitivity`` shares: it runs what the store lacks and writes
results.parquet and campaign.json, also after an interruption (then with ``"interrupted": true``;
KeyboardInterrupt is re-raised for the exit status 130).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

from activebelt.campaign import sampling
from activebelt.campaign.cases import Case, check_cases, code_version, git_describe, make_cases
from activebelt.campaign.report import HIST_KEYS, plot_histograms, write_report
from activebelt.campaign.results import rows as result_rows
from activebelt.campaign.results import write_parquet
from activebelt.campaign.runner import connect, run_cases
from activebelt.campaign.spec import load_spec
from activebelt.campaign.store import Store, write_atomic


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
) -> Outcome:
    """Run the cases the store lacks (at most ``limit``), then write results.parquet and campaign.json."""
    t0 = time.perf_counter()
    unique = unique_cases(cases)
    todo = []
    for c in unique:
        rec = store.get(c.key)
        if rec is None or (retry_failed and rec.get("status") == "failed"):
            todo.append(c)
    todo = todo[:limit] if limit is not None else todo
    ran = {"ok": 0, "failed": 0}
    where = None
    interrupted = False
    try:
        if todo:
            with connect(workers, scheduler) as (client, where):
                ran = run_cases(client, todo, store, post=post)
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


def run(args) -> int:
    """The ``campaign`` subcommand (``args``: spec, out, workers, scheduler, limit, retry_failed)."""
    spec = load_spec(args.spec)
    cases = make_cases(spec, sampling.samples(spec))
    check_cases(cases, spec)
    store = Store(args.out)
    store.check_writable()
    outcome = execute(
        spec,
        cases,
        store,
        workers=args.workers,
        scheduler=args.scheduler,
        limit=args.limit,
        retry_failed=args.retry_failed,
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
    plot_histograms(outcome.rows, store.root / "histograms.png", title=spec.name)
    write_report(store.root / "report.md", spec, outcome.rows, outcome.meta, sobol=sobol)
    print(
        json.dumps(
            {"out": str(store.root), **outcome.meta["counts"], "wall_s": round(outcome.meta["wall_s"], 3)}
        )
    )
    return 0
