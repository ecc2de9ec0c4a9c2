"""Execution-time record of the real-time step: a preallocated ring of ns samples and an overrun count.

:meth:`StepTimer.record` is on the hot path (no allocation beyond Python ints); :meth:`StepTimer.samples`
and :func:`summarize` are for after the run and may allocate.
"""

from __future__ import annotations

import numpy as np

#: default execution budget per step (ns): half the 100 us tick, the rest is left to bus I/O
BUDGET_NS = 50_000


class StepTimer:
    """Ring buffer of the last ``n`` step execution times (int64 ns) and an overrun counter.

    Parameters
    ----------
    n : int
        Ring size (samples kept), >= 1.
    budget_ns : int
        A step longer than this counts as an overrun.
    """

    def __init__(self, n: int = 1 << 16, budget_ns: int = BUDGET_NS) -> None:
        if n < 1 or budget_ns < 1:
            raise ValueError("StepTimer needs n >= 1 and budget_ns >= 1")
        self.buf = np.zeros(n, dtype=np.int64)
        self.n = n
        self.budget_ns = budget_ns
        self.reset()

    def reset(self) -> None:
        """Forget all samples and overruns."""
        self.count = 0  # samples ever recorded (the ring holds the last min(count, n))
        self.overruns = 0
        self.max_ns = 0
        self._i = 0

    def record(self, dt_ns: int) -> bool:
        """Store one execution time; returns True if it was an overrun."""
        self.buf[self._i] = dt_ns
        i = self._i + 1
        self._i = 0 if i == self.n else i
        self.count += 1
        if dt_ns > self.max_ns:
            self.max_ns = dt_ns
        if dt_ns > self.budget_ns:
            self.overruns += 1
            return True
        return False

    def samples(self) -> np.ndarray:
        """The kept samples, oldest first (a copy)."""
        if self.count < self.n:
            return self.buf[: self.count].copy()
        return np.concatenate([self.buf[self._i :], self.buf[: self._i]])


def summarize(samples_ns: np.ndarray) -> dict:
    """Median, p99, p99.9 and max (ns) and the sample count of execution times; empty -> zeros."""
    s = np.asarray(samples_ns, dtype=np.int64)
    if s.size == 0:
        return {"n": 0, "median_ns": 0.0, "p99_ns": 0.0, "p999_ns": 0.0, "max_ns": 0}
    p50, p99, p999 = np.percentile(s, [50.0, 99.0, 99.9])
    return {"n": int(s.size), "median_ns": float(p50), "p99_ns": float(p99), "p999_ns": float(p999),
            "max_ns": int(s.max())}
