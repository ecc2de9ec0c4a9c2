"""Benchmarks run in their quick mode, so that none goes stale (a changed API fails here, not in
``make bench``). The figures of a quick run are no measurement; only that the script runs to its
table and exits 0 is asserted."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

QUICK = {
    "bench_core_vs_filterpy.py": (["--quick"], "ratio filterpy / rt"),
}


@pytest.mark.parametrize("script", sorted(QUICK))
def test_benchmark_runs_in_quick_mode(script):
    args, marker = QUICK[script]
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert marker in proc.stdout, proc.stdout[-2000:]
