"""Figures of a crash run: the channels against time and stick-figure snapshots of dummy and belt."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on CI or in the guest
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.common.constants import G0  # noqa: E402
from sim.crash.trace import Trace  # noqa: E402
from sim.model.derive import BELT_PATH  # noqa: E402
from sim.model.plant import DesignModel  # noqa: E402

_CHAINS = (("hip", "lumbar", "neck_lower", "neck_upper", "head_com", "head_top"),
           ("shoulder", "elbow", "hand"), ("hip", "knee", "heel"),
           ("lumbar", "chest_pulley", "neck_lower"), ("pelvis_back", "hip", "lap_pulley"))


def _stick(ax, pts: dict, colour, alpha: float, dx: float = 0.0) -> None:
    for chain in _CHAINS:
        xy = np.array([pts[n] for n in chain])
        ax.plot(xy[:, 0] + dx, xy[:, 1], "-o", color=colour, alpha=alpha, lw=2, ms=3)
    hx, hz = pts["head_com"]
    ax.add_patch(plt.Circle((hx + dx, hz), 0.09, fill=False, color=colour, alpha=alpha))
    xy = np.array([pts[n] for n in BELT_PATH])
    ax.plot(xy[:, 0] + dx, xy[:, 1], "-", color="tab:orange", alpha=alpha, lw=1.5)


def plot_run(trace: Trace, path: str | Path, *, plant: DesignModel | None = None, title: str = "",
             snapshots_s: tuple[float, ...] = (0.0, 0.03, 0.06, 0.09, 0.12)) -> None:
    """Write a PNG: a_veh, a_chest (and estimate/reference), x_belt, deflection, belt force; snapshots."""
    fig = plt.figure(figsize=(15, 11))
    gs = fig.add_gridspec(3, 3, height_ratios=(1, 1, 1.1))
    t_ms = trace.time_s * 1e3
    panels = [
        ("vehicle accel [g]", [("a_veh", trace.a_veh_mps2 / G0, "-")]
         + ([("a_ref", trace.extra["a_ref_mps2"] / G0, "--")] if "a_ref_mps2" in trace.extra else [])),
        ("chest accel [g]", [("a_chest (model)", trace.a_chest_mps2 / G0, "-")]
         + [(k.replace("_mps2", ""), trace.extra[k] / G0, st)
            for k, st in (("a_chest_est_mps2", ":"), ("a_ref_mps2", "--")) if k in trace.extra]),
        ("belt force [kN]", [("f_belt", trace.f_belt_n / 1e3, "-")]),
        ("belt pay-out x_belt [mm]", [("x_belt", trace.x_belt_m * 1e3, "-")]),
        ("chest deflection [mm]", [("deflection", trace.chest_deflection_m * 1e3, "-")]),
        ("chest excursion [mm]", [("excursion", trace.chest_excursion_m * 1e3, "-")]),
    ]
    for i, (ylabel, lines) in enumerate(panels):
        ax = fig.add_subplot(gs[i // 3, i % 3])
        for label, y, style in lines:
            ax.plot(t_ms, y, style, label=label)
        ax.set_ylabel(ylabel)
        ax.set_xlabel("time [ms]")
        ax.grid(alpha=0.3)
        if len(lines) > 1:
            ax.legend(fontsize=8)
    if trace.states is not None:
        plant = plant if plant is not None else DesignModel()
        ax = fig.add_subplot(gs[2, :])
        step = 1.25  # metres between snapshots
        for i, ts in enumerate(snapshots_s):
            k = int(round(ts / trace.dt_s))
            if k >= len(trace.time_s):
                continue
            _stick(ax, plant.points(trace.states[0]), "0.75", 0.8, dx=i * step)  # the pre-crash pose
            _stick(ax, plant.points(trace.states[k]), "tab:blue", 0.95, dx=i * step)
            ax.text(i * step, 0.95, f"t = {ts * 1e3:.0f} ms", ha="center")
        ax.axhline(-0.341, color="grey", lw=1)
        ax.set_aspect("equal")
        ax.set_xlim(-0.5, (len(snapshots_s) - 1) * step + 0.85)
        ax.set_ylim(-0.45, 1.02)
        ax.set_title("dummy (blue) and belt (orange) in the vehicle frame; grey: pre-crash pose")
    fig.suptitle(title or f"{trace.meta.get('pulse', '')}  {trace.meta.get('restraint', '')}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
