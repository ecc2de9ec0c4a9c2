"""The force plan's prediction tables (``reference.kind = "force-plan"``, ``rt.reference``).

On the design's discrete model ``x+ = A x + B du`` (deviations; ``du = [f - f_eq, a_veh]``) the chest
excursion ``i h`` ticks ahead (``h`` the sample period) is

    e_i = e0 A^(ih) x + sum_(k < ih) e0 A^(ih - 1 - k) B du_k

so a force held from now on and a vehicle acceleration held for the first ``j`` ticks add

    g_i = sum_(m < ih) e0 A^m B[:, 0]        (m per N)
    c_j = sum_(m < j)  e0 A^m B[:, 1]        (m per m/s^2; the vehicle's share is c_ih - c_(ih - j))

``e0`` is the observer's excursion row (``reference.excursion_rows[0]``). The products are
:func:`rt.linalg.matmul`'s, summed in index order, so the tables are the same bits on every CPU
(docs/ARCHITECTURE.md, "The same file on every CPU").
"""

from __future__ import annotations

import numpy as np

from rt.errors import InputError
from rt.linalg import matmul

__all__ = ["force_plan_tables"]


def force_plan_tables(a, b, e0, *, step_ticks: int, n_samples: int) -> dict:
    """The ``plan_rows``, ``plan_force_gain`` and ``plan_vehicle_gain`` of a force-plan design.

    Parameters
    ----------
    a, b : array_like, shapes (nx, nx) and (nx, 2)
        The design's discrete model (ZOH at the tick).
    e0 : array_like, shape (nx,)
        The excursion row (m per unit state).
    step_ticks, n_samples : int
        Sample period (ticks) and number of samples of the prediction.

    Returns
    -------
    dict
        ``plan_rows`` (n, nx), ``plan_force_gain`` (n,), ``plan_vehicle_gain`` (n + 1,) as lists, the
        design file's keys.

    Raises
    ------
    InputError
        A model on which a force does not hold the chest back at every sample (``g_i >= 0``): the
        plan's level would not exist.

    Examples
    --------
    A unit mass pulled by the force, its excursion the position (1 ms ticks):

    >>> import numpy as np
    >>> a = np.array([[1.0, 1e-3], [0.0, 1.0]]); b = np.array([[0.0, -5e-7], [-1e-3, -1e-3]])
    >>> t = force_plan_tables(a, b, [1.0, 0.0], step_ticks=2, n_samples=2)
    >>> [round(g, 9) for g in t["plan_force_gain"]]
    [-1e-06, -6e-06]
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    r = np.asarray(e0, dtype=float).reshape(1, -1)
    rows, gains, veh = [], [], [0.0]
    g = c = 0.0
    for j in range(1, step_ticks * n_samples + 1):
        rb = matmul(r, b)
        g += float(rb[0, 0])
        c += float(rb[0, 1])
        r = matmul(r, a)
        if j % step_ticks == 0:
            rows.append([float(v) for v in r[0]])
            gains.append(g)
            veh.append(c)
    if not all(v < 0.0 for v in gains):
        raise InputError("force plan: on this model a belt force does not hold the chest back at every "
                         "sample of the horizon (a gain >= 0); shorten plan_horizon_s")
    return {"plan_rows": rows, "plan_force_gain": gains, "plan_vehicle_gain": veh}
