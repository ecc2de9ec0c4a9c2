"""Tests of rt.observer: the fused predict/correct step against a plain loop of the documented
equations, convergence on the synthetic plant, and the NaN reset."""

from __future__ import annotations

import copy
import math

import numpy as np
from rt_rig import reference_observer, rehash

from rt.config import load_design
from rt.observer import Observer


def test_observer_matches_unfused_reference(design_dict):
    rng = np.random.default_rng(1)
    dd = copy.deepcopy(design_dict)
    # non-zero feedthroughs and equilibria so that every term of the fusion is exercised
    dd["model"]["D"] = [[1e-7, -2e-6]]
    dd["model"]["Dz"] = (np.array(dd["model"]["Dz"]) + rng.normal(size=(2, 2)) * 1e-3).tolist()
    dd["model"]["y_eq"] = [0.01]
    dd["model"]["z_eq"] = [-1.0, 0.002]
    des = load_design(rehash(dd))
    n = 3000
    u = np.column_stack([200.0 + rng.uniform(0, 8000, n), rng.normal(-200.0, 150.0, n)])
    y = rng.normal(0.05, 0.02, n)
    fresh = rng.random(n) < 0.5
    xr, zr = reference_observer(des, fresh, y, u)
    zs = reference_observer.zscale
    obs = Observer(des)
    obs.reset(u[0, 0], u[0, 1])
    for k in range(n):
        assert obs.step(bool(fresh[k]), float(y[k]), float(u[k, 0]), float(u[k, 1]))
        tol = 1e-12 * max(1.0, float(np.max(np.abs(xr[k]))))
        assert np.max(np.abs(obs.x - xr[k])) <= tol, k
        assert abs(obs.a_chest_mps2 - zr[k, 0]) <= 1e-12 * max(1.0, zs[k, 0])
        assert abs(obs.deflection_m - zr[k, 1]) <= 1e-12 * max(1.0, zs[k, 1])
    assert not obs.x.flags.writeable


def test_observer_converges_on_the_plant(design):
    """The estimate follows the simulated plant chest acceleration from the pay-out alone."""
    m = design.model
    obs = Observer(design)
    obs.reset(200.0)
    x = np.zeros(design.nx)
    err = []
    for k in range(3000):
        a = -300.0 * math.sin(math.pi * k / 1000) if k < 1000 else 0.0
        u = np.array([200.0 + 3.0 * k if k < 1000 else 3200.0, a])
        y = (m.C @ x)[0]
        obs.step(k % 2 == 0, y, float(u[0]), float(u[1]))
        z = m.Cz @ x + m.Dz @ (u - m.u_eq)
        err.append(obs.a_chest_mps2 - z[0])
        x = m.A @ x + m.B @ (u - m.u_eq)
    assert max(abs(e) for e in err[1500:]) < 1.0  # m/s^2, after the transient


def test_observer_nan_resets_and_reports(design):
    obs = Observer(design)
    obs.reset(200.0)
    obs.step(True, 0.01, 500.0, -10.0)
    obs._vb[obs._cur][0] = math.nan  # a corrupted state
    assert not obs.step(False, 0.0, 500.0, -10.0)
    assert np.all(np.isfinite(obs.x)) and math.isfinite(obs.a_chest_mps2)
    assert obs.step(False, 0.0, 500.0, -10.0)
