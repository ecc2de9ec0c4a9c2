"""The one tick loop: the plant side and the firmware core joined by an in-memory frame link.

:class:`sim.loop.firmware_side.FirmwareSide` is the ``rt`` core behind frames, with a per-cycle record;
:class:`sim.loop.plant_side.PlantSide` is the plant behind frames. The SIL's
nodes (``hil.plant_node``, ``hil.controller_node``) are these same objects with a bus around them;
:func:`run_frame_loop` joins them with a Python list instead, so the in-process closed loop, the
SIL over any bus and the budget's node cycle run one code path. The tick timeline is in
docs/ARCHITECTURE.md.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim.crash.simulate import make_trace
from sim.loop.firmware_side import RECORD_FIELDS, UNLIMITED_BUDGET_NS, FirmwareSide, Frames


def run_frame_loop(plant, firmware: FirmwareSide, *, feedback_true: bool = False,
                   link: Callable[[int, Frames], Frames] | None = None, stop_on_failure: bool = True) -> None:
    """Run ``plant`` (a :class:`sim.loop.plant_side.PlantSide`) and ``firmware`` over ticks 0..n.

    Per tick k the plant takes what the firmware sent at tick k-1 and produces its frames; the
    firmware takes those at tick k. The firmware's last output (tick n) is never consumed.

    Parameters
    ----------
    feedback_true : bool
        A diagnosis: the controller integrates the plant's TRUE chest acceleration at t_k instead of
        the observer's estimate (a core input no frame carries; see ``Core.override_feedback``).
    link : callable(tick, frames) -> frames, optional
        Applied to the plant's frames before the firmware sees them (e.g. to lose a sensor).
    stop_on_failure : bool
        Stop at the tick the plant's integration fails (``plant.failed_at``); the SIL nodes keep
        talking instead, since a peer on a bus cannot be stopped from here.
    """
    core = firmware.core
    if feedback_true:
        plant.track_chest = True
    to_plant: Frames = []
    for k in range(plant.n_ticks):
        a_true = plant.a_chest_mps2  # at t_k: the plant has not stepped yet
        to_ctrl = plant.step(k, to_plant)
        if link is not None:
            to_ctrl = link(k, to_ctrl)
        if feedback_true:
            core.override_feedback(a_true)
        to_plant = firmware.cycle(k, to_ctrl)
        if stop_on_failure and plant.failed_at is not None:
            return


def chest_accel_history(plant_model, truth: dict) -> np.ndarray:
    """True chest acceleration per row of a recorded run: row k+1 is that of the state at t_k+1
    under the force F_k the plant held and a_veh(t_k+1); row 0 is the equilibrium's."""
    xs, fb, a = truth["states"], truth["f_belt_n"], truth["a_veh_mps2"]
    eq = plant_model.equilibrium()
    n = len(truth["time_s"])
    ach = np.zeros(n)
    ach[0] = plant_model.chest_accel(eq.x, plant_model.xdot(eq.x, eq.f_belt_n, float(a[0])), float(a[0]))
    for k in range(1, n):
        ach[k] = plant_model.chest_accel(xs[k], plant_model.xdot(xs[k], fb[k], float(a[k])), float(a[k]))
    return ach


#: trace column -> controller record field
CONTROLLER_COLUMNS = {"a_chest_est_mps2": "a_chest_est_mps2", "a_ref_mps2": "a_ref_mps2",
                      "f_cmd_n": "f_cmd_n", "state": "state", "deflection_est_m": "deflection_est_m"}


def build_trace(truth: dict, records, plant_model, meta: dict):
    """The run's Trace: the plant's truth (rows 0..n at t_k) and the controller's values of its
    step k (estimate, reference, command, state) from its records.

    Parameters
    ----------
    truth : dict of ndarray
        ``PlantSide.truth()`` (or the same arrays from a node's side file).
    records : mapping field -> ndarray
        The controller's records by ``RECORD_FIELDS`` name (a structured array works).
    plant_model : DesignModel
        The model that ran (its geometry gives excursion and deflection).
    """
    t, a = truth["time_s"], truth["a_veh_mps2"]
    ach = chest_accel_history(plant_model, truth)
    tr = make_trace(plant_model, t, a, truth["states"], ach, truth["f_belt_n"], meta=meta)
    n = len(t)
    ticks = np.asarray(records["tick"])
    ok = (ticks >= 0) & (ticks < n)  # a real-time controller may have run other ticks
    for name, key in CONTROLLER_COLUMNS.items():
        col = np.zeros(n)
        col[ticks[ok]] = np.asarray(records[key])[ok]
        tr.extra[name] = col
    return tr


def failed_time_s(plant) -> float | None:
    """Time (s) at which the plant's integration failed, or None."""
    return None if plant.failed_at is None else (plant.failed_at + 1) * plant.design.ts_s


__all__ = ["FirmwareSide", "Frames", "run_frame_loop", "build_trace", "chest_accel_history", "failed_time_s",
           "RECORD_FIELDS", "UNLIMITED_BUDGET_NS"]
