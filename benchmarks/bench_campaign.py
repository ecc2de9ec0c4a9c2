"""Campaign throughput on dask: cases per second with 1 and 2 local workers, and the machinery's per-case
overhead against a bare run.

Targets: >= 1.7x the cases per second with 2 workers as with 1 (on a 2-core machine), and a per-case
overhead of the campaign machinery (task, store, records) of <= 5 % of a bare run. The bare run is
what ``activebelt simulate`` executes, in a warm process (``runner.simulate_once``: simulate's parser
and ``run``, writing summary.json, trace.csv and plot.png); the campaign's cases write the same files.
Cluster start-up, the workers' first imports and one warm-up run per worker (the bare run has one
too) are timed apart (``start_s``): they are paid once per campaign, not per case. Prints each
figure with the machine's load average (``os.getloadavg``) when
it was measured, since a 2-core machine shared with other work cannot show a 2x speed-up; not a test.
``--cases N`` (default 12).
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

os.environ.setdefault("ACTIVEBELT_CODE_VERSION", "bench-campaign")  # one version for client and workers

from activebelt.campaign.cases import Case, case_key, code_version  # noqa: E402
from activebelt.campaign.runner import connect, run_cases, simulate_once, warm_up  # noqa: E402
from activebelt.campaign.store import Store  # noqa: E402


def cases(n: int) -> list[Case]:
    out = []
    for i in range(n):
        argv = (
            "simulate",
            "--pulse",
            "halfsine:dv_kph=30,duration_ms=40",
            "--restraint",
            "passive:load_limit_kn=4,pretensioner_mm=100",
            "--plant-param",
            f"thorax_mass_kg=x{0.8 + 0.4 * i / n:.6g}",
        )
        out.append(Case(index=i, factors={"i": i}, argv=argv, key=case_key(argv, code_version())))
    return out


def bare(cs: list[Case], root: Path) -> float:
    """Seconds per case of simulate_once in this (warm) process."""
    warm_up()
    simulate_once([*cs[0].argv, "--out", str(root / "warm")])
    t0 = time.perf_counter()
    for c in cs:
        err = simulate_once([*c.argv, "--out", str(root / c.key)])
        assert err is None, err
    return (time.perf_counter() - t0) / len(cs)


def campaign(cs: list[Case], root: Path, workers: int) -> tuple[float, float]:
    """(seconds of start-up, seconds per case) of run_cases on a LocalCluster of ``workers``."""
    store = Store(root)
    store.check_writable()
    t0 = time.perf_counter()
    with connect(workers, None) as (client, _):
        client.run(warm_up)
        # one throw-away run on every worker, as the bare run has one: a process's first run pays for
        # the first figure, the plant library's load and the caches, once per worker and campaign
        warm = str(root / "warm")
        client.run(lambda: simulate_once([*cs[0].argv, "--out", f"{warm}-{os.getpid()}"]))
        t1 = time.perf_counter()
        counts = run_cases(client, cs, store)
        t2 = time.perf_counter()
    assert counts == {"ok": len(cs), "failed": 0}, counts
    return t1 - t0, (t2 - t1) / len(cs)


def load() -> list[float] | None:
    """The 1, 5 and 15 min load averages, or None where the system has none."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _load_text(before, after) -> str:
    """``load <1-min average before> -> <after>`` (the 1-min figure: the one a run of seconds moves)."""
    if before is None or after is None:
        return "load n/a"
    return f"load {before[0]:.2f} -> {after[0]:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=12)
    n = ap.parse_args(argv).cases
    cs = cases(n)
    loads = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        loads["start"] = load()
        bare_s = bare(cs, root / "bare")
        loads["bare"] = load()
        start1, per1 = campaign(cs, root / "w1", 1)
        loads["w1"] = load()
        start2, per2 = campaign(cs, root / "w2", 2)
        loads["w2"] = load()
    speedup = per1 / per2
    overhead = per1 / bare_s - 1.0
    print(f"cpus: {os.cpu_count()}; load averages (1, 5, 15 min) at the start: {loads['start']}")
    print(f"bare run (warm process):    {bare_s * 1e3:8.1f} ms/case "
          f"({_load_text(loads['start'], loads['bare'])})")
    print(f"campaign, 1 worker:  {per1 * 1e3:8.1f} ms/case {1 / per1:6.2f} cases/s (start-up {start1:.1f} s, "
          f"{_load_text(loads['bare'], loads['w1'])})")
    print(f"campaign, 2 workers: {per2 * 1e3:8.1f} ms/case {1 / per2:6.2f} cases/s (start-up {start2:.1f} s, "
          f"{_load_text(loads['w1'], loads['w2'])})")
    print(f"speed-up 2 vs 1 workers:    {speedup:8.2f} x   (target >= 1.7 x on an idle 2-core machine)")
    print(f"per-case overhead, 1 worker:{overhead * 100:8.1f} %   (target <= 5 %)")
    if loads["start"] is not None and loads["start"][0] > 0.5:
        print(f"note: the machine was busy (1-min load {loads['start'][0]:.2f} at the start): other work "
              "shares the cores, so the 2-worker figure understates the speed-up")
    print(
        json.dumps(
            {
                "cases": n,
                "cpus": os.cpu_count(),
                "bare_s_per_case": bare_s,
                "w1_s_per_case": per1,
                "w2_s_per_case": per2,
                "speedup_2_vs_1": speedup,
                "overhead_1_worker": overhead,
                "load_avg": loads,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
