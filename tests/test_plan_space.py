"""Each occupant's tuned settings (``sim.design.settings.OCCUPANT_TUNING``: the plan, the planned space,
the pretensioner's hand-over, the longest rest of a pulse, the force plan's assumed deceleration ahead
and the observer's pay-out bias state) are the tuning's optimum.

Each occupant's plan ("ride-down" or "force"), ``s_plan_fraction`` and ``hold_a_bar_g`` were chosen on
the training pulses by ``sim.design.tuning.online_score`` (ranked by its ``key``: the pulses on which
every goal the three belts can judge is met, then the pulses beyond the space, then the score) on a
grid of step 0.03 and 5 g. Here the shipped setting ranks no worse than either neighbouring fraction,
either neighbouring hand-over, and the other plan at the same three fractions, with the same function
on the same pulses: a change to the plant, the observer or the plans that moves the optimum fails this
test (re-tune with ``benchmarks/tune_online.py``) instead of leaving a stale choice in the firmware.

The comparison is exact (<=): every run is deterministic (seeded sensor noise, a fixed-step
integration). Where a neighbour ties on both counts, the score decides. The 5th female's settings
(``AT_MASSES``) were all ranked at the family's three masses, x0.9, x1 and x1.1 of her mass, and are
checked there (``_masses_key``: the counts summed over the masses); the others' at x1, their mass rule
at x1.1 and the 95th male's rising rest at the three masses. The neighbouring fractions and plans all
lose on a count (the closest: the 5th female's ride-down plan at 1.03 meets every goal on 13 runs
against her force plan's 15). The hand-over is a closer call: for the 50th male, 20 g and 30 g tie
the shipped 25 g on both counts and on the score to the last bit (the score's worst pulse does not
depend on it there); they move only the mean CTI (0.471 / 0.472 / 0.473). The 95th male's 20 g ranks
before 25 g on the score alone (0.7803 against 0.7809: his one training pulse beyond the space, fw50,
by 0.51 against 0.56 mm). An exact tie ranks equal (<= holds), and the rule keeps the class default
then. Every alternative's runs are checked to differ from the shipped ones, so no check can pass by
a tie of every run.
"""

from __future__ import annotations

import functools

import pytest

from sim.crash.pulses import parse_pulse
from sim.design.design_file import make_design
from sim.design.settings import OCCUPANT_TUNING, TRAINING_PULSES, DesignSettings, occupant_settings
from sim.design.tuning import baseline_summaries, online_score, ranking_key
from sim.model.occupants import OCCUPANTS, body_mass_changes, occupant_params
from sim.model.plant import occupant_model
from sim.model.variation import varied_plant

#: the tuning grid's steps (sim.design.settings.OCCUPANT_TUNING)
STEP = 0.03
HOLD_STEP_G = 5.0
REST_STEP_S = 0.03
FLOOR_STEP_G = 5.0
MASS_EXPONENT_STEP = 0.125
#: the mass the force plan's mass rule is tuned at (x the occupant's): the heaviest of the family
HEAVY = 1.1
DEFAULT = DesignSettings()
OTHER_PLAN = {"ride-down": "force", "force": "ride-down"}


@functools.cache
def _baselines(name: str):
    return baseline_summaries([parse_pulse(p) for p in TRAINING_PULSES], occupant_model(name))


def _grid(changes: dict) -> dict:
    """``changes`` at the grid's values, not their binary neighbours (0.19 - 0.03 is 0.16000000000000003)."""
    return {k: round(v, 6) if isinstance(v, float) else v for k, v in changes.items()}


def _score(name: str, **changes):
    # a hashable key for the cache
    return _score_at(name, tuple(sorted(_grid(changes).items())))


@functools.cache
def _score_at(name: str, changes: tuple):
    plant = occupant_model(name)
    settings = occupant_settings(plant.occupant, **dict(changes))
    for k, v in changes:
        assert getattr(settings, k) == v  # the explicit value wins over the occupant's
    return online_score(settings, plant, [parse_pulse(p) for p in TRAINING_PULSES], _baselines(name))


def _shipped_plan(name: str) -> str:
    return OCCUPANT_TUNING.get(name, {}).get("plan", DEFAULT.plan)


def _shipped(name: str) -> DesignSettings:
    shipped = occupant_settings(occupant_model(name).occupant)
    for k in ("plan", "s_plan_fraction", "hold_a_bar_g", "t_rest_max_s", "a_bar_min_g", "noise",
              "plan_mass_exponent", "rest_jerk_g_per_s"):
        assert getattr(shipped, k) == OCCUPANT_TUNING.get(name, {}).get(k, getattr(DEFAULT, k))
    return shipped


#: the occupants whose settings were all ranked at the family's three masses (``_masses_key``); the
#: others' at x1 (their mass rule at x1.1 and the 95th male's rising rest at the three masses)
AT_MASSES = ("h3-05f",)


def _key(name: str, **changes) -> tuple:
    """The ranking key of the one design made with ``changes`` where ``name``'s tuning ranked it, and
    its runs' CTIs."""
    if name in AT_MASSES:  # the grid's values at every mass, as _score takes them at x1
        return _masses_key(name, **_grid(changes))
    sc = _score(name, **changes)
    return sc.key, tuple(s["cti"] for s in sc.summaries)


def _ranks_first(name: str, alternatives: list[dict]) -> None:
    """The shipped setting's key is <= each alternative's (changes to it), whose runs differ from the
    shipped ones (else every key would tie and the ranking test nothing)."""
    chosen, ctis = _key(name)
    for changes in alternatives:
        other, other_ctis = _key(name, **changes)
        assert other_ctis != ctis, changes
        assert chosen <= other, (
            f"{name}: {changes} ranks {other}, before the shipped setting's {chosen}: "
            f"re-tune (benchmarks/tune_online.py)")


@pytest.mark.parametrize("name", OCCUPANTS)
def test_each_occupant_plans_the_space_its_tuning_chose(name):
    f = _shipped(name).s_plan_fraction
    _ranks_first(name, [{"s_plan_fraction": f - STEP}, {"s_plan_fraction": f + STEP}])


@pytest.mark.parametrize("name", OCCUPANTS)
def test_each_occupant_runs_the_plan_its_tuning_chose(name):
    shipped = _shipped(name)
    other, f = OTHER_PLAN[shipped.plan], shipped.s_plan_fraction
    _ranks_first(name, [{"plan": other, "s_plan_fraction": x} for x in (f - STEP, f, f + STEP)])


@pytest.mark.parametrize("name", OCCUPANTS)
def test_each_occupant_hands_over_where_its_tuning_chose(name):
    # the 5th female's 15 g ties her 20 g on both counts and on the score to the last bit (its runs
    # differ by at most 5e-4 of CTI): the rule keeps her 20 g
    h = _shipped(name).hold_a_bar_g
    _ranks_first(name, [{"hold_a_bar_g": h - HOLD_STEP_G}, {"hold_a_bar_g": h + HOLD_STEP_G}])


def test_the_5th_female_plans_less_space_than_the_class_default_and_keeps_more_of_hers():
    # her observer reads her excursion only 2-8 % high, so the class default ran her past her space
    own, default = _score("h3-05f"), _score("h3-05f", s_plan_fraction=DEFAULT.s_plan_fraction)
    assert own.pulses_over_space < default.pulses_over_space
    assert own.over_space_m < 0.5 * default.over_space_m


def test_the_5th_female_hands_over_sooner_than_the_class_default_and_meets_more_goals():
    # 20 g against the class default's 25 g: every goal on 15 runs against 14 over the three masses
    assert _key("h3-05f")[0][0] < _key("h3-05f", hold_a_bar_g=DEFAULT.hold_a_bar_g)[0][0]


def test_the_5th_female_takes_a_pulse_to_end_within_the_time_her_tuning_chose():
    # her force plan at the three masses: 0.19 s against 0.16 s, 0.22 s and none, all of which meet
    # every goal on as many runs with as many beyond her space: the score decides, by 1e-4 (the
    # floor binds on few samples; her ride-down plan had 0.13 s). 0.10 s meets every goal on fewer
    name = "h3-05f"
    t = _shipped(name).t_rest_max_s
    assert t == OCCUPANT_TUNING[name]["t_rest_max_s"]
    _ranks_first(name, [{"t_rest_max_s": t - REST_STEP_S}, {"t_rest_max_s": t + REST_STEP_S},
                        {"t_rest_max_s": None}])
    assert _key(name)[0][0] < _key(name, t_rest_max_s=0.10)[0][0]


@pytest.mark.parametrize("name", [n for n in OCCUPANTS if _shipped_plan(n) == "ride-down"
                                  and "t_rest_max_s" not in OCCUPANT_TUNING.get(n, {})])
def test_a_ride_down_occupant_without_the_longest_rest_ranks_no_worse_than_with_it(name):
    # the 50th male: 0.13 s and 0.16 s meet every goal on fewer training pulses (7 and 8 against 9).
    # The 95th male's force plan is not checked: its key and mean CTI are the same with it at 0.10-0.20 s
    # (docs/ARCHITECTURE.md, "The longest rest of a pulse")
    _ranks_first(name, [{"t_rest_max_s": 0.13}, {"t_rest_max_s": 0.16}])


@pytest.mark.parametrize("name", [n for n in OCCUPANTS if _shipped_plan(n) == "force"])
def test_a_force_plan_occupant_assumes_the_rest_of_a_pulse_its_tuning_chose(name):
    # the 95th male: 35 g against 30 g and 40 g (at the three masses the rising rest is ranked at,
    # 30 g ties it on both counts with a higher score and 40 g meets every goal on fewer runs)
    g = _shipped(name).a_bar_min_g
    _ranks_first(name, [{"a_bar_min_g": g - FLOOR_STEP_G}, {"a_bar_min_g": g + FLOOR_STEP_G}])


@pytest.mark.parametrize("name", [n for n in OCCUPANTS if "noise" in OCCUPANT_TUNING.get(n, {})])
def test_an_occupant_with_the_pay_out_bias_state_ranks_before_the_plain_observer(name):
    # the 95th male: his force plan with it meets every goal on more training pulses than without
    # (docs/ARCHITECTURE.md, "The pay-out bias state in the firmware")
    assert _shipped(name).noise.sigma_bias_m > 0
    _ranks_first(name, [{"noise": DEFAULT.noise}])
    assert _score(name).goals_met > _score(name, noise=DEFAULT.noise).goals_met


def _heavy(name: str):
    """The occupant at x1.1 of every body's mass, and the baselines on him."""
    return _at_mass(name, HEAVY)


@functools.cache
def _heavy_score(name: str, exponent: float | None):
    nominal = occupant_model(name)
    plant, base = _heavy(name)
    settings = occupant_settings(nominal.occupant, plan_mass_exponent=exponent)
    return online_score(settings, nominal, [parse_pulse(p) for p in TRAINING_PULSES], base, run_plant=plant)


@pytest.mark.parametrize("name", [n for n in OCCUPANTS if "plan_mass_exponent" in OCCUPANT_TUNING.get(n, {})
                                  and n not in AT_MASSES])
def test_a_force_plan_occupant_takes_his_mass_as_his_tuning_chose(name):
    # the 95th male at x1.1 of his mass, his one design made for x1 (the frame says 111.1 kg): the
    # shipped 1.25 against 1.125 (beyond his space on one training pulse), 1.375 (the same counts, a
    # higher score) and no rule (beyond it on eight). Lighter than the design's mass the rule does
    # nothing (r is at least 1), so x0.9 has nothing to rank
    p = _shipped(name).plan_mass_exponent
    assert p == OCCUPANT_TUNING[name]["plan_mass_exponent"]
    chosen = _heavy_score(name, p)
    for other in (p - MASS_EXPONENT_STEP, p + MASS_EXPONENT_STEP, None):
        alt = _heavy_score(name, other)
        assert [s["cti"] for s in alt.summaries] != [s["cti"] for s in chosen.summaries], other
        assert chosen.key <= alt.key, (f"{name}: exponent {other} ranks {alt.key} before the shipped "
                                       f"{p}'s {chosen.key}: re-tune")
    assert chosen.pulses_over_space < _heavy_score(name, None).pulses_over_space


#: the step of the mass rule's exponent on the three-mass grid (AT_MASSES)
MASS_EXPONENT_STEP_AT_MASSES = 0.25


@pytest.mark.parametrize("name", [n for n in AT_MASSES if "plan_mass_exponent" in OCCUPANT_TUNING.get(n, {})])
def test_an_occupant_ranked_at_three_masses_takes_the_mass_as_the_tuning_chose(name):
    # the 5th female: 1.5 against 1.25 (the same counts, a higher score), 1.75 (every goal on 14 runs
    # against 15) and no rule (14, 10), each over x0.9, x1 and x1.1 (the rule acts at x1.1 only)
    p = _shipped(name).plan_mass_exponent
    step = MASS_EXPONENT_STEP_AT_MASSES
    _ranks_first(name, [{"plan_mass_exponent": p - step}, {"plan_mass_exponent": p + step},
                        {"plan_mass_exponent": None}])


#: the masses (x the occupant's) the rising rest is ranked at: the family's three
MASSES = (0.9, 1.0, 1.1)
#: the tuning grid's step of the rising rest's rate (g/s)
RISE_STEP_G_PER_S = 250.0


@functools.cache
def _at_mass(name: str, mass: float):
    """The occupant at ``mass`` x every body's mass, and the baselines on him."""
    plant, _ = varied_plant(body_mass_changes(mass), occupant_params(name))
    return plant, baseline_summaries([parse_pulse(p) for p in TRAINING_PULSES], plant)


@functools.cache
def _masses_key(name: str, **changes) -> tuple:
    """``ranking_key`` of the one design made with ``changes`` over the family's three masses (x1 is
    ``_score``'s run), and the runs' CTIs."""
    nominal = occupant_model(name)
    settings = occupant_settings(nominal.occupant, **changes)
    design = make_design(None, plant=nominal, settings=settings)  # once for the other two masses
    pulses = [parse_pulse(p) for p in TRAINING_PULSES]
    scores = [_score(name, **changes) if m == 1.0 else
              online_score(settings, nominal, pulses, _at_mass(name, m)[1], run_plant=_at_mass(name, m)[0],
                           design=design) for m in MASSES]
    return ranking_key(scores), tuple(s["cti"] for sc in scores for s in sc.summaries)


@pytest.mark.parametrize("name", [n for n in OCCUPANTS if "rest_jerk_g_per_s" in OCCUPANT_TUNING.get(n, {})])
def test_a_force_plan_occupant_lets_the_rest_rise_at_the_rate_his_tuning_chose(name):
    # the 95th male over x0.9, x1 and x1.1: 1500 g/s meets every goal on 20 training runs (1 beyond his
    # space), 1250 g/s on as many with a higher score, 1750 g/s on 17, and the stiffest rest at once on
    # 14 (at 30 g at once, the earlier tuning: 17, 0); the 5th female: 750 g/s 15, 4, 500 g/s 10, 4,
    # 1000 g/s 11, 2 and at once 3, 2
    j = _shipped(name).rest_jerk_g_per_s
    chosen, ctis = _masses_key(name)
    for other in (j - RISE_STEP_G_PER_S, j + RISE_STEP_G_PER_S, None):
        alt, alt_ctis = _masses_key(name, rest_jerk_g_per_s=other)
        assert alt_ctis != ctis, other
        assert chosen <= alt, f"{name}: rate {other} ranks {alt} before the shipped {j}'s {chosen}: re-tune"
    assert chosen[0] < _masses_key(name, rest_jerk_g_per_s=None)[0][0]
