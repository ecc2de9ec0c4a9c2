"""Figures of a crash run: the channels against time and stick-figure snapshots of dummy and belt."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on CI or in the guest
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.metrics import G0  # noqa: E402
from sim.model.derive import BELT_PATH  # noqa: E402
from sim.model.plant import DesignModel  # noqa: E402
from sim.trace import Trace  # noqa: E402

_CHAINS = (("hip", "lumbar", "neck_lower", "neck_upper", "head_com", "head_top"),
           ("shoulder", "elbow", "hand"), ("hip", "knee", "heel"),
           ("lumbar", "chest_pulley", "neck_lower"), ("pelvis_back", "hip", "lap_pulley"))


def _stick(ax, pts: dict, colour, alpha: float, belt: bool = True) -> None:
    for chain in _CHAINS:
        xy = np.array([pts[n] for n in chain])
        ax.plot(xy[:, 0], xy[:, 1], "-o", color=colour, alpha=alpha, lw=2, ms=3)
    ax.add_patch(plt.Circle(tuple(pts["head_com"]), 0.09, fill=False, color=colour, alpha=alpha))
    if belt:
        xy = np.array([pts[n] for n in BELT_PATH])
        ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:orange", alpha=alpha, lw=1.5)


def plot_run(trace: Trace, path: str | Path, *, plant: DesignModel | None = None, title: str = "",
             snapshots_s: tuple[float, ...] = (0.0, 0.03, 0.06, 0.09, 0.12)) -> None:
    """Write a PNG: a_veh, a_chest (and estimate/reference), x_belt, deflection, belt force; snapshots."""
    fig = plt.figure(figsize=(14, 9))
    gs = fig.add_gridspec(3, 3)
    t_ms = trace.time_s * 1e3
    ax = fig.add_subplot(gs[0, 0])
    ax.plot(t_ms, trace.a_veh_mps2 / G0, label="a_veh")
    if "a_ref_mps2" in trace.extra:
        ax.plot(t_ms, trace.extra["a_ref_mps2"] / G0, "--", label="a_ref")
    ax.set_ylabel("vehicle accel [g]")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[0, 1])
    ax.plot(t_ms, trace.a_chest_mps2 / G0, label="a_chest (model)")
    for key, style in (("a_chest_est_mps2", ":"), ("a_ref_mps2", "--")):
        if key in trace.extra:
            ax.plot(t_ms, trace.extra[key] / G0, style, label=key.replace("_mps2", ""))
    ax.set_ylabel("chest accel [g]")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[1, 0])
    ax.plot(t_ms, trace.x_belt_m * 1e3)
    ax.set_ylabel("belt pay-out x_belt [mm]")
    ax = fig.add_subplot(gs[1, 1])
    ax.plot(t_ms, trace.chest_deflection_m * 1e3, label="deflection")
    ax.plot(t_ms, trace.chest_excursion_m * 1e3 / 10, label="excursion / 10")
    ax.set_ylabel("chest [mm]")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[2, 0])
    ax.plot(t_ms, trace.f_belt_n / 1e3)
    ax.set_ylabel("belt force [kN]")
    ax.set_xlabel("time [ms]")
    ax = fig.add_subplot(gs[2, 1])
    ax.plot(t_ms, trace.a_chest_mps2 - trace.a_veh_mps2)
    ax.set_ylabel("chest rel. accel [m/s^2]")
    ax.set_xlabel("time [ms]")
    for a in fig.axes:
        a.grid(alpha=0.3)
    if trace.states is not None:
        plant = plant if plant is not None else DesignModel()
        ax = fig.add_subplot(gs[:, 2])
        cmap = plt.get_cmap("viridis")
        for i, ts in enumerate(snapshots_s):
            k = int(round(ts / trace.dt_s))
            if k >= len(trace.time_s):
                continue
            _stick(ax, plant.points(trace.states[k]), cmap(i / max(1, len(snapshots_s) - 1)), 0.9)
            ax.text(0.02, 0.98 - 0.04 * i, f"t = {ts * 1e3:.0f} ms", transform=ax.transAxes,
                    color=cmap(i / max(1, len(snapshots_s) - 1)), va="top")
        ax.axhline(-0.341, color="grey", lw=1)
        ax.set_aspect("equal")
        ax.set_xlim(-0.6, 0.9)
        ax.set_ylim(-0.45, 1.0)
        ax.set_title("dummy and belt (vehicle frame)")
    fig.suptitle(title or f"{trace.meta.get('pulse', '')}  {trace.meta.get('restraint', '')}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
