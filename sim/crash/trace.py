"""A crash run's time series on the 100 us grid, and its CSV form."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

BASE_COLUMNS = ("time_s", "a_veh_mps2", "a_chest_mps2", "x_belt_m", "chest_deflection_m",
                "chest_excursion_m", "f_belt_n")
CONTROLLED_COLUMNS = ("a_chest_est_mps2", "a_ref_mps2")


@dataclass
class Trace:
    """Unfiltered model outputs of one run (docs/REFERENCE.md conventions), one row per 100 us step.

    ``states`` (n, 28) is kept for drawing the dummy; ``extra`` holds further columns by name
    (``a_chest_est_mps2``, ``a_ref_mps2``, ... in a controlled run).
    """

    time_s: np.ndarray
    a_veh_mps2: np.ndarray
    a_chest_mps2: np.ndarray
    x_belt_m: np.ndarray
    chest_deflection_m: np.ndarray
    chest_excursion_m: np.ndarray
    f_belt_n: np.ndarray
    states: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def dt_s(self) -> float:
        return float(self.time_s[1] - self.time_s[0])

    def columns(self) -> dict[str, np.ndarray]:
        cols = {c: getattr(self, c) for c in BASE_COLUMNS}
        cols.update(self.extra)
        return cols

    def write_csv(self, path: str | Path) -> None:
        cols = self.columns()
        data = np.column_stack(list(cols.values()))
        np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.9g")


def read_trace_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a trace CSV by name (for tests and comparisons)."""
    with open(path) as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}
