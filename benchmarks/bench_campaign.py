"""Campaign throughput on dask: cases per second with 1 and 2 local workers, and the machinery's per-case
overhead against a bare run.

Targets: >= 1.7x the cases per second with 2 workers as with 1 (on a 2-core machine), and a per-case
overhead of the campaign machinery (task, store, records) of <= 5 % of a bare run. The bare run is
what ``activebelt simulate`` executes, in a warm process of its own (``runner.simulate_once``:
simulate's parser and ``run``, writing summary.json, trace.csv and plot.png; a fresh Python process
per round, so no dask thread or setting of a campaign measured before shares it); the campaign's
cases write the same files. Cluster start-up, the workers' first imports and one warm-up run per
worker (the bare run has one too) are timed apart (``start_s``): they are paid once per campaign,
not per case.

The three measurements are repeated ``--rounds`` times (default 3), in alternating order (bare, 1, 2
workers; then 2, 1, bare; ...) so that a drift of the machine's load does not favour one side; each
round's overhead and speed-up are taken within the round, and the median over the rounds is the
figure, printed with the spread and the machine's load average (``os.getloadavg``) around each
measurement, since a 2-core machine shared with other work cannot show a 2x speed-up; not a test.
``--cases N`` per measurement (default 16). ``--quick``: 2 cases and 1 round (``--cases 2 --rounds 1``),
for the test that keeps the script from going stale: its figures are then a smoke run, not a
measurement (with 2 cases the per-case figures are mostly noise).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

os.environ.setdefault("ACTIVEBELT_CODE_VERSION", "bench-campaign")  # one version for client and workers

from activebelt.campaign.cases import Case, argv_of, case_key, code_version  # noqa: E402
from activebelt.campaign.runner import connect, run_cases, simulate_once, warm_up  # noqa: E402
from activebelt.campaign.store import Store  # noqa: E402


def cases(n: int) -> list[Case]:
    out = []
    for i in range(n):
        inputs = {"pulse": "halfsine:dv_kph=30,duration_ms=40",
                  "restraint": "passive:load_limit_kn=4,pretensioner_mm=100",
                  "plant_params": [f"thorax_mass_kg=x{0.8 + 0.4 * i / n:.6g}"]}
        key = case_key(argv_of("simulate", inputs), code_version())
        out.append(Case(index=i, factors={"i": i}, run="simulate", inputs=inputs, key=key))
    return out


def bare(cs: list[Case], root: Path) -> tuple[float, float]:
    """(wall, CPU) seconds per case of simulate_once in this (warm) process."""
    warm_up()
    simulate_once(cs[0], str(root / "warm"))
    t0, c0 = time.perf_counter(), time.process_time()
    for c in cs:
        err = simulate_once(c, str(root / c.key))
        assert err is None, err
    return (time.perf_counter() - t0) / len(cs), (time.process_time() - c0) / len(cs)


def campaign(cs: list[Case], root: Path, workers: int) -> tuple[float, float, float]:
    """(seconds of start-up, wall seconds per case, worker CPU seconds per case) of run_cases on a
    LocalCluster of ``workers`` (the CPU time of the worker processes, all their threads: the case's
    and the worker's own)."""
    store = Store(root)
    store.check_writable()
    t0 = time.perf_counter()
    with connect(workers, None) as (client, _):
        client.run(warm_up)
        # one throw-away run on every worker, as the bare run has one: a process's first run pays for
        # the first figure, the plant library's load and the caches, once per worker and campaign
        warm = str(root / "warm")
        client.run(lambda: simulate_once(cs[0], f"{warm}-{os.getpid()}"))
        c1 = client.run(time.process_time)
        t1 = time.perf_counter()
        counts = run_cases(client, cs, store)
        t2 = time.perf_counter()
        c2 = client.run(time.process_time)
    assert counts == {"ok": len(cs), "failed": 0}, counts
    return t1 - t0, (t2 - t1) / len(cs), sum(c2[w] - c1[w] for w in c1) / len(cs)


def load() -> list[float] | None:
    """The 1, 5 and 15 min load averages, or None where the system has none."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def bare_in_fresh_process(n: int, root: Path) -> tuple[float, float]:
    """:func:`bare` in a new Python process (``--bare-only``)."""
    r = subprocess.run(
        [sys.executable, __file__, "--bare-only", "--cases", str(n), "--root", str(root)],
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode != 0:
        raise SystemExit(f"bench_campaign: the bare run failed: {r.stderr.strip()[-500:]}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    return float(out["bare_s_per_case"]), float(out["bare_cpu_s_per_case"])


def _spread(values: list[float], scale: float = 1.0, fmt: str = ".1f") -> str:
    return f"{min(values) * scale:{fmt}} .. {max(values) * scale:{fmt}}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=16, help="cases per measurement (default 16)")
    ap.add_argument("--rounds", type=int, default=3, help="repetitions of the three measurements (default 3)")
    ap.add_argument("--bare-only", action="store_true", help=argparse.SUPPRESS)  # one bare measurement
    ap.add_argument("--root", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="2 cases, 1 round (a smoke run, not a measurement)")
    args = ap.parse_args(argv)
    if args.quick:
        args.cases, args.rounds = 2, 1
    n = args.cases
    if n < 1 or args.rounds < 1:
        ap.error("--cases and --rounds must be >= 1")
    cs = cases(n)
    if args.bare_only:
        wall_s, cpu_s = bare(cs, Path(args.root))
        print(json.dumps({"bare_s_per_case": wall_s, "bare_cpu_s_per_case": cpu_s}))
        return 0
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            fig: dict = {"load": {}, "start_s": {}, "cpu_s": {}}
            order = ("bare", "w1", "w2") if r % 2 == 0 else ("w2", "w1", "bare")
            for what in order:
                before = load()
                root = Path(tmp) / f"r{r}-{what}"
                if what == "bare":
                    fig["bare"], fig["cpu_s"]["bare"] = bare_in_fresh_process(n, root)
                else:
                    fig["start_s"][what], fig[what], fig["cpu_s"][what] = campaign(cs, root, int(what[1]))
                fig["load"][what] = [before, load()]
            fig["overhead_1_worker"] = fig["w1"] / fig["bare"] - 1.0
            fig["speedup_2_vs_1"] = fig["w1"] / fig["w2"]
            fig["cpu_overhead_1_worker"] = fig["cpu_s"]["w1"] / fig["cpu_s"]["bare"] - 1.0
            rounds.append(fig)
            print(
                f"round {r + 1}/{args.rounds}: bare {fig['bare'] * 1e3:.1f}, 1 worker {fig['w1'] * 1e3:.1f}, "
                f"2 workers {fig['w2'] * 1e3:.1f} ms/case; overhead {fig['overhead_1_worker'] * 100:+.1f} %, "
                f"speed-up {fig['speedup_2_vs_1']:.2f} x "
                f"(1-min load {min(v[0][0] for v in fig['load'].values() if v[0]):.2f} .. "
                f"{max(v[1][0] for v in fig['load'].values() if v[1]):.2f})",
                flush=True,
            )
    med = {k: statistics.median(f[k] for f in rounds)
           for k in ("bare", "w1", "w2", "overhead_1_worker", "speedup_2_vs_1", "cpu_overhead_1_worker")}
    first = rounds[0]["load"]
    print(f"cpus: {os.cpu_count()}; {n} cases x {args.rounds} rounds; "
          f"load averages (1, 5, 15 min) at the start: {first[next(iter(first))][0]}")
    print(f"bare run (warm process):    {med['bare'] * 1e3:8.1f} ms/case  (rounds: "
          f"{_spread([f['bare'] for f in rounds], 1e3)})")
    print(f"campaign, 1 worker:  {med['w1'] * 1e3:8.1f} ms/case {1 / med['w1']:6.2f} cases/s (rounds: "
          f"{_spread([f['w1'] for f in rounds], 1e3)}; start-up {rounds[0]['start_s']['w1']:.1f} s)")
    print(f"campaign, 2 workers: {med['w2'] * 1e3:8.1f} ms/case {1 / med['w2']:6.2f} cases/s (rounds: "
          f"{_spread([f['w2'] for f in rounds], 1e3)}; start-up {rounds[0]['start_s']['w2']:.1f} s)")
    print(f"speed-up 2 vs 1 workers:    {med['speedup_2_vs_1']:8.2f} x   (rounds: "
          f"{_spread([f['speedup_2_vs_1'] for f in rounds], fmt='.2f')}; "
          "target >= 1.7 x on an idle 2-core machine)")
    print(f"per-case overhead, 1 worker:{med['overhead_1_worker'] * 100:8.1f} %   (rounds: "
          f"{_spread([f['overhead_1_worker'] for f in rounds], 100)}; target <= 5 %)")
    # CPU seconds are less moved by other work on the machine than wall seconds (not immune: caches)
    print(f"  the same in CPU time:     {med['cpu_overhead_1_worker'] * 100:8.1f} %   (rounds: "
          f"{_spread([f['cpu_overhead_1_worker'] for f in rounds], 100)}; the worker process, all threads, "
          "against the bare process)")
    peak = max((v[1][0] for f in rounds for v in f["load"].values() if v[1]), default=None)
    if peak is not None and peak > 1.5:
        print(f"note: the machine was busy (1-min load up to {peak:.2f}): other work shares the cores, "
              "so the figures scatter and the 2-worker figure understates the speed-up")
    print(
        json.dumps(
            {
                "cases": n,
                "rounds": args.rounds,
                "cpus": os.cpu_count(),
                "bare_s_per_case": med["bare"],
                "w1_s_per_case": med["w1"],
                "w2_s_per_case": med["w2"],
                "speedup_2_vs_1": med["speedup_2_vs_1"],
                "overhead_1_worker": med["overhead_1_worker"],
                "cpu_overhead_1_worker": med["cpu_overhead_1_worker"],
                "per_round": rounds,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
