"""Model-to-model comparisons with the paper's error criteria (infinity norm and RMSE)."""

from __future__ import annotations

import numpy as np

from sim.crash.pulses import Pulse
from sim.crash.restraint import Passive
from sim.crash.simulate import open_loop_like, simulate
from sim.model.linear import LinearModel, linearize
from sim.model.plant import DesignModel

# the paper's bounds (section 4.1): chest acceleration m/s^2, belt displacement m
BOUNDS = {"a_inf": 20.0, "a_rmse": 10.0, "x_inf": 10e-3, "x_rmse": 5e-3}


def error_norms(e: np.ndarray) -> tuple[float, float]:
    """Infinity norm and RMSE of an error signal."""
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e**2)))


def linear_vs_nonlinear(
    pulse: Pulse,
    *,
    plant: DesignModel | None = None,
    lti: LinearModel | None = None,
    restraint: Passive | None = None,
    t_end_s: float | None = None,
) -> dict:
    """Feed both models the same open-loop inputs (the passive run's belt force and the pulse).

    The window is [0, te] by default (te = minimum vehicle velocity): the paper compares the crash
    phase, and after te the belt unloads and goes slack, which no linear model follows.
    """
    plant = plant if plant is not None else DesignModel()
    lti = lti if lti is not None else linearize(plant)
    passive = simulate(pulse, restraint or Passive(), plant=plant)
    ol = open_loop_like(passive)
    nl = simulate(pulse, ol, plant=plant)
    lin = simulate(pulse, ol, plant=plant, model="linear", lti=lti)
    t_end = pulse.te_s if t_end_s is None else t_end_s
    k = int(round(t_end / pulse.dt_s)) + 1
    a_inf, a_rmse = error_norms(nl.a_chest_mps2[:k] - lin.a_chest_mps2[:k])
    x_inf, x_rmse = error_norms(nl.x_belt_m[:k] - lin.x_belt_m[:k])
    res = {
        "pulse": pulse.name,
        "t_end_s": t_end,
        "a_inf": a_inf,
        "a_rmse": a_rmse,
        "x_inf": x_inf,
        "x_rmse": x_rmse,
        "peak_a_chest_mps2": float(np.max(np.abs(nl.a_chest_mps2[:k]))),
    }
    res["meets_paper_bounds"] = all(res[key] <= bound for key, bound in BOUNDS.items())
    return res
