"""sim.crash.baselines: the production belt and the clairvoyant adaptive load limiter."""

from __future__ import annotations

import numpy as np
import pytest

from sim.crash.baselines import ADAPTIVE_LEVELS_N, LOW_LIMIT_N, best_adaptive, low_limiter, production
from sim.crash.pulses import parse_pulse
from sim.crash.restraint import PRODUCTION, Passive, parse_restraint
from sim.crash.simulate import simulate
from sim.injury.metrics import trace_injury_summary

PULSE = "ncap56"


def _summary(tr):
    return trace_injury_summary(tr)


def test_production_spec_is_the_4_kn_limiter_with_100_mm_pretensioner():
    assert parse_restraint("production") == PRODUCTION
    assert parse_restraint(PRODUCTION.spec) == PRODUCTION
    assert (PRODUCTION.load_limit_n, PRODUCTION.pretensioner_m) == (4000.0, 0.1)


def test_production_run_limits_force_and_pretensions(plant):
    b = production(parse_pulse(PULSE), plant)
    tr = b.trace
    assert b.name == "production" and b.restraint == PRODUCTION
    # the limiter holds the belt force at its level (the locked retractor's damper may add a little)
    assert np.max(tr.f_belt_n) <= 1.02 * PRODUCTION.load_limit_n
    fire = plant.rp[3]  # the pretensioner fires at the plant's pretensioner_fire_s
    before = tr.time_s < fire
    assert np.all(tr.x_belt_m[before] >= -1e-6)  # nothing pulled in before it fires
    stroke = tr.time_s <= plant.rp[4]  # until the end of its stroke time
    assert np.min(tr.x_belt_m[stroke]) < -0.005  # it pulls webbing in ...
    assert np.min(tr.x_belt_m[stroke]) >= -PRODUCTION.pretensioner_m - 1e-3  # ... no more than its stroke
    assert b.summary == _summary(tr)


@pytest.mark.parametrize("spec", ["ncap56", "halfsine:dv_kph=50,duration_ms=90"])
def test_best_adaptive_is_the_lowest_cti_level_within_the_space(plant, spec):
    pulse = parse_pulse(spec)
    b = best_adaptive(pulse, plant)
    runs = {ll: _summary(simulate(pulse, Passive(ll, PRODUCTION.pretensioner_m), plant=plant))
            for ll in ADAPTIVE_LEVELS_N}
    ok = {ll: s for ll, s in runs.items() if s["chest_excursion_max_m"] <= 0.2}
    assert ok, "some level keeps the excursion within 0.2 m on these pulses"
    assert b.restraint.load_limit_n in ok
    assert b.restraint.pretensioner_m == PRODUCTION.pretensioner_m
    assert b.summary["cti"] == min(s["cti"] for s in ok.values())
    assert b.summary["chest_excursion_max_m"] <= 0.2
    # production is one of the settings the adaptive limiter may choose
    prod = production(pulse, plant).summary
    if prod["chest_excursion_max_m"] <= 0.2:
        assert b.summary["cti"] <= prod["cti"]


def test_best_adaptive_without_a_level_in_the_space_takes_the_smallest_excursion(plant):
    pulse = parse_pulse(PULSE)
    b = best_adaptive(pulse, plant, s0_m=0.01, levels_n=(2000.0, 6000.0))
    other = _summary(simulate(pulse, Passive(2000.0, 0.1), plant=plant))
    assert b.restraint.load_limit_n == 6000.0
    assert b.summary["chest_excursion_max_m"] < other["chest_excursion_max_m"]


def test_the_low_limiter_is_2_kn_with_the_pretensioner_and_a_level_of_the_adaptive_grid(plant):
    pulse = parse_pulse(PULSE)
    b = low_limiter(pulse, plant)
    assert b.name == "low-limiter"
    assert b.restraint == Passive(LOW_LIMIT_N, PRODUCTION.pretensioner_m) and LOW_LIMIT_N == 2000.0
    assert b.summary["belt_force_max_n"] <= LOW_LIMIT_N * 1.3  # the pretensioner's stall, then the limiter
    assert LOW_LIMIT_N in ADAPTIVE_LEVELS_N and min(ADAPTIVE_LEVELS_N) == 1000.0
    # the clairvoyant choice can take it, so it is never worse where the low limiter keeps the space
    a = best_adaptive(pulse, plant)
    if b.summary["chest_excursion_max_m"] <= 0.2:
        assert a.summary["cti"] <= b.summary["cti"]
