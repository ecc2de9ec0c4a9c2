"""The gain-scheduled observer study (sim.design.observer_schedule): what scheduling the one linear filter
over local linearizations along the training pulses' closed loops buys, in one sensing for both.

The limits are the goals, not the figures measured: the paper's RMSE bound for the chest acceleration
(10 m/s^2), issue 22's 2 mm for the deflection, and an excursion error within 5 mm (a fortieth of the
50th's 0.2 m space: the planned space is then the space). The equilibrium filter's figures in the same
sensing (measured 24.1 / 19.7 m/s^2 RMSE, +34 / +27 mm excursion on ncap56 / hv56) are what the schedule
must remove; the schedule's points come from the training pulses, hv56 is held out.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.crash.pulses import parse_pulse
from sim.design.design_file import make_design
from sim.design.observer_schedule import SCHEDULE_PULSES, Sensing, estimate_errors, replay, schedule_points
from sim.loop.closed_loop import run_closed_loop
from sim.model.plant import occupant_model

BOUND_RMS_MPS2 = 10.0  # the paper's RMSE bound of the chest-acceleration estimate
DEFLECTION_MM = 2.0  # issue 22: a tenth of Euro NCAP's 20 mm sliding scale
EXCURSION_MM = 5.0  # a fortieth of the 50th's space


@pytest.fixture(scope="module")
def study():
    plant = occupant_model("h3-50m")
    design = make_design(None, plant=plant)
    models = schedule_points(plant, design, [parse_pulse(p) for p in SCHEDULE_PULSES])
    return plant, design, models


def _errors(r, tr, te):
    """RMSE of the chest acceleration (m/s^2), max |deflection error| and max |excursion error| (mm)."""
    # estimate_errors leaves NaN ticks out (the firmware's, before it runs); the study's has none
    assert all(np.isfinite(r[k][:te]).all() for k in ("a_chest_mps2", "deflection_m", "excursion_m"))
    _, rms, d_mm, (lo, hi) = estimate_errors(r["a_chest_mps2"], r["deflection_m"], r["excursion_m"], tr, te)
    return rms, d_mm, max(-lo, hi)


@pytest.mark.parametrize("spec", ["ncap56", "hv56"])
def test_the_schedule_reads_the_crash_the_equilibrium_filter_misreads(study, spec):
    plant, design, models = study
    assert len(models) == 1 + 8 * len(SCHEDULE_PULSES)
    pulse = parse_pulse(spec)
    tr = run_closed_loop(pulse, design, plant=plant)
    te = int(round(pulse.te_s / tr.dt_s))
    rms_eq, _d_eq, exc_eq = _errors(replay(tr, models[:1], plant), tr, te)
    rms, d_mm, exc_mm = _errors(replay(tr, models, plant), tr, te)
    assert rms <= BOUND_RMS_MPS2 and d_mm <= DEFLECTION_MM and exc_mm <= EXCURSION_MM, (rms, d_mm, exc_mm)
    # the one filter on the equilibrium's model misses the paper's bound and reads the excursion long
    assert rms_eq > BOUND_RMS_MPS2 and exc_eq > 4 * EXCURSION_MM, (rms_eq, exc_eq)


def test_a_replay_is_its_seed(study):
    plant, design, models = study
    tr = run_closed_loop(parse_pulse("ncap56").with_duration(0.05), design, plant=plant)
    a, b = replay(tr, models, plant), replay(tr, models, plant)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    c = replay(tr, models, plant, Sensing(seed=2))
    assert not np.array_equal(a["a_chest_mps2"], c["a_chest_mps2"])  # the crash sensor's noise is drawn
