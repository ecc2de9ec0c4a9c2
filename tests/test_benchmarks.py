"""Benchmarks run in their quick mode, so that none goes stale (a changed API fails here, not in
``make bench``). The figures of a quick run are no measurement; only that the script runs to its
table and exits 0 is asserted."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: script -> (its quick-mode arguments, a line its output prints at the end of its table)
QUICK = {
    "bench_agnostic.py": (["--quick"], "## Fire / no-fire boundary"),
    "bench_budget.py": (["--quick"], "node cycle / Core.step (medians)"),
    "bench_c_core.py": (["--quick"], '"python_over_c_core_step"'),
    "bench_c_vs_python.py": (["--quick"], "ratios online / table"),
    "bench_campaign.py": (["--quick"], "speed-up 2 vs 1 workers:"),
    "bench_codec_vs_cantools.py": (["--quick"], "decode BeltEncoder"),
    "bench_compare.py": (["--quick"], "controlled (electric)"),
    "bench_decompose.py": (["--quick"], "| ncap56 | "),
    "bench_observer_schedule.py": (["--quick"], "| h3-50m | mean RMSE equilibrium / scheduled |"),
    "bench_core_vs_filterpy.py": (["--quick"], "ratio filterpy / rt"),
    "bench_plans.py": (["--quick"], "| largest excursion (m) |"),
    "bench_plant.py": (["--quick"], "ratio solve_ivp / fixed-step"),
    "bench_profile.py": (["--quick"], "best of 1 [ms]"),
    "bench_realtime.py": (["--quick"], "Python core (rt.core): 0.2 s of 10 kHz real time"),
    "bench_secoc.py": (["--quick"], "with SecOC      median"),
}
#: seconds a quick run may take (a 2-core machine shared with other work)
TIMEOUT_S = 600


def test_every_benchmark_has_a_quick_run():
    assert sorted(QUICK) == sorted(p.name for p in (ROOT / "benchmarks").glob("bench_*.py"))


@pytest.mark.parametrize("script", sorted(QUICK))
def test_benchmark_runs_in_quick_mode(script):
    args, marker = QUICK[script]
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert marker in proc.stdout, proc.stdout[-2000:]
