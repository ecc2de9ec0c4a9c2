"""Tests of rt.timing and of how the core uses it: the ring of step times, the summary, the overrun
count and its status and fault bits.

Nothing here asserts how fast a step is (the machine may be loaded): the execution-time figures
against the 100 us tick are printed by benchmarks/bench_budget.py.
"""

from __future__ import annotations

import numpy as np
from rt_rig import Rig, make_design

from rt import state_machine as smm
from rt.config import load_design
from rt.core import ST_OVERRUN
from rt.timing import StepTimer, summarize


def test_step_timer_ring_and_summary():
    t = StepTimer(4, budget_ns=100)
    for v in (10, 200, 30, 40, 50, 60):
        t.record(v)
    assert t.overruns == 1 and t.count == 6 and t.max_ns == 200
    assert t.samples().tolist() == [30, 40, 50, 60]
    s = summarize(t.samples())
    assert s["median_ns"] == 45.0 and s["max_ns"] == 60 and s["n"] == 4
    assert summarize(np.array([], dtype=np.int64))["n"] == 0


def test_core_times_every_step_of_a_28_state_run():
    """The core records one positive sample per step; the summary is ordered. How large the samples
    are is for benchmarks/bench_budget.py."""
    des = load_design(make_design(14))
    assert des.nx == 28
    r = Rig(des)
    r.core.activate(0)
    r.core.trigger(0)
    r.step(3000)
    t = r.core.timer.samples()
    assert t.dtype == np.int64 and t.shape == (3000,) and r.core.timer.count == 3000
    assert np.all(t > 0) and r.core.timer.max_ns == t.max()
    s = summarize(t[500:])
    assert s["n"] == 2500 and 0 < s["median_ns"] <= s["p99_ns"] <= s["p999_ns"] <= s["max_ns"]
    assert r.core.state == smm.ACTIVE and r.core.timer.overruns == 0  # the rig's 1 s budget


def test_an_overrun_is_flagged_and_informational(design):
    """With a 1 ns budget every step overruns: ST_OVERRUN on each, FAULT_OVERRUN in the faults, and
    the core stays ACTIVE (an overrun is reported, it does not go SAFE)."""
    r = Rig(design, budget_ns=1)
    r.core.activate(0)
    r.core.trigger(0)
    status = [r.step() for _ in range(50)]
    assert all(st & ST_OVERRUN for st in status)
    assert r.core.timer.overruns == r.core.timer.count == 50
    assert r.core.faults & smm.FAULT_OVERRUN and r.core.state == smm.ACTIVE
