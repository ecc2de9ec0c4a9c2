"""The planned space per occupant (``sim.design.settings.PLAN_SPACE_FRACTION``) is the tuning's optimum.

Each occupant's ``s_plan_fraction`` was chosen on the training pulses by
``sim.design.tuning.online_score`` (ranked by its ``key``: the pulses beyond the space, then the
score) on a grid of step 0.03. Here the shipped value ranks no worse than either neighbour on that
grid, with the same function on the same pulses: a change to the plant, the observer or the plan
that moves the optimum fails this test (re-tune with ``benchmarks/tune_online.py``) instead of
leaving a stale value in the firmware.

The comparison is exact (<=): every run is deterministic (seeded sensor noise, a fixed-step
integration). Where a neighbour leaves the space on as many pulses, the shipped value's score is
lower by 0.006 (the 5th female) to 0.017 (the 95th male), about 10^13 times a double's rounding of
a CTI ratio near 1; the other neighbours leave the space on more pulses. The closest call is a
count: the 95th male at 1.18 leaves his space on ncap56 by 0.03 mm, 10^11 times the rounding of an
excursion of 0.25 m.
"""

from __future__ import annotations

import functools

import pytest

from sim.crash.pulses import parse_pulse
from sim.design.settings import PLAN_SPACE_FRACTION, TRAINING_PULSES, DesignSettings, occupant_settings
from sim.design.tuning import online_score, production_summaries
from sim.model.occupants import OCCUPANTS
from sim.model.plant import occupant_model

#: the tuning grid's step (sim.design.settings, PLAN_SPACE_FRACTION)
STEP = 0.03
DEFAULT = DesignSettings().s_plan_fraction


@functools.cache
def _production(name: str) -> tuple:
    return production_summaries([parse_pulse(p) for p in TRAINING_PULSES], occupant_model(name))


def _score(name: str, fraction: float):
    return _score_at(name, round(fraction, 6))  # the grid's values, not their binary neighbours


@functools.cache
def _score_at(name: str, fraction: float):
    plant = occupant_model(name)
    settings = occupant_settings(plant.occupant, s_plan_fraction=fraction)
    assert settings.s_plan_fraction == fraction  # the explicit value wins over the occupant's
    return online_score(settings, plant, [parse_pulse(p) for p in TRAINING_PULSES], _production(name))


@pytest.mark.parametrize("name", OCCUPANTS)
def test_each_occupant_plans_the_space_its_tuning_chose(name):
    shipped = occupant_settings(occupant_model(name).occupant).s_plan_fraction
    assert shipped == PLAN_SPACE_FRACTION.get(name, DEFAULT)
    chosen = _score(name, shipped)
    for f in (shipped - STEP, shipped + STEP):
        other = _score(name, f)
        # the fraction reaches the runs (else every key would tie and the ranking test nothing)
        assert [s["cti"] for s in other.summaries] != [s["cti"] for s in chosen.summaries]
        assert chosen.key <= other.key, (
            f"{name}: s_plan_fraction {f:.2f} ranks {other.key}, before the shipped "
            f"{shipped:.2f}'s {chosen.key}: re-tune (benchmarks/tune_online.py)")


def test_the_5th_female_plans_less_space_than_the_class_default_and_keeps_more_of_hers():
    # her observer reads her excursion only 2-8 % high, so the class default ran her past her space
    own, default = _score("h3-05f", PLAN_SPACE_FRACTION["h3-05f"]), _score("h3-05f", DEFAULT)
    assert own.pulses_over_space < default.pulses_over_space
    assert own.over_space_m < 0.5 * default.over_space_m
