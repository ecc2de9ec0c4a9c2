"""The force plan's mass rule (``rt.reference.ForcePlanReference.occupant_mass``): at detection the
mass estimate of the OccupantClass frame that chose the design sets ``r = m / plan_mass_kg`` in ``[1,
plan_mass_ratio_max]``; the plan keeps the predicted excursion within ``s_plan_m / r**p`` and asks
``r`` times the force increment. Checked here: the design file's keys, the rule's arithmetic against
the same plan given that space, the core handing over the selecting frame's mass (and none without
one), the generated C core bit for bit, and what a wrong estimate can cost on the 95th male's one
design (docs/ARCHITECTURE.md, "The occupant's mass in the force plan")."""

from __future__ import annotations

import copy
import dataclasses
import functools
import math

import numpy as np
import pytest
from designs import with_reference

from rt.config import DesignError, load_design
from rt.reference import ForcePlanReference, OnlineReference
from sim.common import cbuild

needs_cc = pytest.mark.skipif(not cbuild.have_compiler(), reason="needs a C compiler")
EXPONENT = 1.25  # the 95th male's (sim.design.settings.OCCUPANT_TUNING)
MASS_KEYS = ("plan_mass_kg", "plan_mass_exponent", "plan_mass_ratio_max")


@functools.cache
def _rule_design() -> dict:
    """The 50th male's force plan with the mass rule (its observer and controller are the force plan's
    without it: the loop design does not read the rule)."""
    from sim.design.design_file import make_design
    from sim.design.settings import DesignSettings
    from sim.model.plant import DesignModel

    return make_design(None, plant=DesignModel(), settings=DesignSettings(plan="force",
                                                                          plan_mass_exponent=EXPONENT))


def rule_design() -> dict:
    return copy.deepcopy(_rule_design())


# ------------------------------------------------------------------------------ the design file
def test_the_design_file_carries_the_rule_against_the_mass_its_model_is_made_for():
    from sim.design.design_file import frame_mass_kg, make_design
    from sim.design.settings import DesignSettings
    from sim.model.occupants import body_mass_kg
    from sim.model.plant import DesignModel

    r = rule_design()["reference"]
    # the model's mass as the frame carries it (78.02 kg -> 78.0 kg): his own frame gives r = 1 exactly
    assert r["plan_mass_kg"] == frame_mass_kg(body_mass_kg(DesignModel().params)) == 78.0
    assert (r["plan_mass_exponent"], r["plan_mass_ratio_max"]) == (EXPONENT,
                                                                  DesignSettings().plan_mass_ratio_max)
    # without the rule the keys are absent (and not in the hash): a force plan of before reads as it was
    plain = make_design(None, plant=DesignModel(), settings=DesignSettings(plan="force"))
    assert not set(MASS_KEYS) & plain["reference"].keys()
    assert not {"plan_mass_exponent", "plan_mass_ratio_max"} & DesignSettings(plan="force").to_dict().keys()
    assert load_design(plain).reference.plan_mass_kg == 0.0  # no rule


@pytest.mark.parametrize("ref,match", [
    ({"plan_mass_exponent": None}, "needs all of plan_mass_kg, plan_mass_exponent, plan_mass_ratio_max"),
    ({"plan_mass_kg": None, "plan_mass_ratio_max": None}, "the mass rule needs all"),
    ({"plan_mass_kg": 0.0}, r"plan_mass_kg = 0.0 must be in \(0, 250.0\] kg"),
    ({"plan_mass_kg": -78.0}, "must be in"),
    ({"plan_mass_kg": 251.0}, "the OccupantClass frame's range"),  # no frame could ever exceed it
    ({"plan_mass_exponent": -0.5}, r"plan_mass_exponent = -0.5 must be in \[0, 4.0\]"),
    ({"plan_mass_exponent": 1e4}, "must be in"),  # r**p would overflow
    ({"plan_mass_ratio_max": 0.9}, r"plan_mass_ratio_max = 0.9 must be in \[1, 2.0\]"),
    ({"plan_mass_ratio_max": 1e300}, "must be in"),
    ({"plan_mass_ratio_max": "1.1"}, "must be a number"),
    ({"plan_mass_kg": math.inf}, "is not finite"),
])
def test_a_wrong_mass_rule_is_refused_in_one_line(ref, match):
    with pytest.raises(DesignError, match=match) as e:
        load_design(with_reference(rule_design(), **ref))
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("bad", [-1.0, 4.5, math.nan, math.inf, True, "1.25"])
def test_the_settings_refuse_a_wrong_exponent_or_maximum(bad):
    from rt.errors import InputError
    from sim.design.settings import DesignSettings

    with pytest.raises(InputError, match="plan_mass_exponent"):
        DesignSettings(plan="force", plan_mass_exponent=bad)
    with pytest.raises(InputError, match="plan_mass_ratio_max"):
        DesignSettings(plan="force", plan_mass_ratio_max=bad if bad != -1.0 else 0.99)


# ------------------------------------------------------------------------------ the arithmetic
def _plans(mass_kg: float):
    """The rule's plan given ``mass_kg`` and the same plan without the rule given the space the rule
    computed and an equilibrium force of 0 (so its force is the increment itself, exactly), stepped
    through the same 60 ms of a 25 g crash from a state of the design's scale."""
    d = load_design(rule_design())
    rule = ForcePlanReference(d)
    rule.reset(-1.5)
    rule.occupant_mass(mass_kg)
    r = d.reference
    spaced = ForcePlanReference(dataclasses.replace(d, reference=dataclasses.replace(
        r, s_plan_m=rule._s_plan, plan_mass_kg=0.0, plan_mass_exponent=0.0, plan_mass_ratio_max=1.0)))
    spaced._f_eq = 0.0  # f_plan_n = 0 + df: the increment, no rounding
    spaced.reset(-1.5)
    spaced.occupant_mass(mass_kg)  # no rule: r stays 1
    rng = np.random.default_rng(7)
    x = rng.standard_normal(d.nx) * 1e-3
    out = []
    for n in range(600):
        a_veh = -245.0
        xs = x * (1.0 + n / 100.0)
        rule.step(n, a_veh, xs)
        spaced.step(n, a_veh, xs)
        out.append((rule.f_plan_n, spaced.f_plan_n, rule.a_hold_mps2, spaced.a_hold_mps2, rule.a_ref_mps2,
                    spaced.a_ref_mps2))
    return d, rule, spaced, np.array(out)


def d_mass() -> float:
    return load_design(rule_design()).reference.plan_mass_kg


@pytest.mark.parametrize("ratio", [1.04, 1.1])
def test_the_rule_is_the_plan_of_the_smaller_space_with_r_times_the_force_increment(ratio):
    from sim.design.design_file import frame_mass_kg

    m = frame_mass_kg(ratio * d_mass())
    d, rule, spaced, out = _plans(m)
    r = d.reference
    assert 1.0 < rule.mass_ratio <= r.plan_mass_ratio_max and spaced.mass_ratio == 1.0
    assert rule.mass_ratio == pytest.approx(ratio, abs=0.05 / d_mass() + 1e-12)  # the frame's 0.1 kg LSB
    assert rule._s_plan < r.s_plan_m
    # the hand-over's A and the ride-down reference read the same space: the same doubles
    assert np.array_equal(out[:, 2], out[:, 3]) and np.array_equal(out[:, 4], out[:, 5])
    # the force: f_eq + r x the increment the smaller space needs, the same operations, bit for bit
    f_eq = float(d.model.u_eq[0])
    assert np.array_equal(out[:, 0], f_eq + out[:, 1] * rule.mass_ratio)
    assert np.any(out[:, 1] != 0.0) and np.any(out[:, 0] != f_eq + out[:, 1])  # the rule shows


@pytest.mark.parametrize("mass,ratio", [
    (math.nan, 1.0),   # no estimate (the fallback class)
    (0.0, 1.0),        # lighter than the model: the nominal plan (r is at least 1)
    (0.9, 1.0),
    (1.0, 1.0),        # the model's own occupant, as the frame carries him: exactly 1
    (1.05, "own"),
    (2.0, "max"),      # held at plan_mass_ratio_max
    (250.0, "max"),
])
def test_the_ratio_is_held_in_one_to_its_maximum(mass, ratio):
    from sim.design.design_file import frame_mass_kg
    from sim.model.occupants import body_mass_kg
    from sim.model.plant import DesignModel

    d = load_design(rule_design())
    r = d.reference
    m = frame_mass_kg(mass * body_mass_kg(DesignModel().params)) if mass in (0.9, 1.0, 1.05, 2.0) else mass
    assert r.plan_mass_kg == frame_mass_kg(body_mass_kg(DesignModel().params))
    ref = ForcePlanReference(d)
    ref.occupant_mass(m)
    if ratio == "max":
        assert ref.mass_ratio == r.plan_mass_ratio_max
    elif ratio == "own":
        assert 1.04 < ref.mass_ratio < 1.06 and ref._s_plan < r.s_plan_m
    else:
        assert (ref.mass_ratio, ref._s_plan) == (1.0, r.s_plan_m)  # the design's space, unrounded
    ref.reset(0.0)  # the next crash starts from the design's space
    assert (ref.mass_ratio, ref._s_plan) == (1.0, r.s_plan_m)


def test_a_design_without_the_rule_and_the_ride_down_plan_take_no_mass():
    plain = load_design(with_reference(rule_design(), plan_mass_kg=None, plan_mass_exponent=None,
                                 plan_mass_ratio_max=None))
    ref = ForcePlanReference(plain)
    ref.occupant_mass(300.0)
    assert (ref.mass_ratio, ref._s_plan) == (1.0, plain.reference.s_plan_m)
    from sim.design.design_file import make_design
    from sim.model.plant import DesignModel

    ride = OnlineReference(load_design(make_design(None, plant=DesignModel())))
    before = dict(vars(ride))
    ride.occupant_mass(300.0)
    assert set(vars(ride)) == set(before)
    assert all(vars(ride)[k] is before[k] for k in before)


# ------------------------------------------------------------------------------ in the loop, and in C
def _run(mass_kg, controller="python", design=None):
    import sim.codegen.c_firmware  # noqa: F401  (registers the C core)
    from sim.crash.pulses import parse_pulse
    from sim.loop.closed_loop import run_closed_loop
    from sim.model.plant import DesignModel

    return run_closed_loop(parse_pulse("ncap56").with_duration(0.08), design or rule_design(),
                           plant=DesignModel(), occupant_mass_kg=mass_kg, controller=controller)


def test_the_core_hands_the_plan_the_mass_of_the_frame_that_chose_the_design():
    # 0.8 and 0.99 of the model's mass: r = 1, the same crash bit for bit; 1.05: more force, sooner
    m0 = d_mass()
    light, near = _run(0.8 * m0), _run(0.99 * m0)
    for key in ("f_cmd_n", "a_ref_mps2", "a_chest_est_mps2", "state"):
        assert np.array_equal(light.extra[key], near.extra[key]), key
    heavy = _run(1.05 * m0)
    # the frame carries 0.1 kg steps (the DBC's LSB): the core hands over the decoded value
    assert heavy.meta["occupant_mass_used_kg"] == pytest.approx(1.05 * m0, abs=0.05 + 1e-9)
    assert float(np.sum(heavy.extra["f_cmd_n"])) > float(np.sum(near.extra["f_cmd_n"]))
    assert _excursion_m(heavy) < _excursion_m(near)
    # the model's own occupant (the plant's frame reports his mass): the design without the rule, bit for bit
    own = _run(None)
    plain = _run(None, design=with_reference(rule_design(), plan_mass_kg=None, plan_mass_exponent=None,
                                       plan_mass_ratio_max=None))
    for key in ("f_cmd_n", "a_ref_mps2", "a_chest_est_mps2", "state"):
        assert np.array_equal(own.extra[key], plain.extra[key]), key
    assert own.meta["occupant_mass_used_kg"] == d_mass()


def _excursion_m(trace) -> float:
    from sim.injury.metrics import trace_injury_summary

    return trace_injury_summary(trace)["chest_excursion_max_m"]


@needs_cc
@pytest.mark.parametrize("factor", [1.05, 2.0])
def test_the_c_core_applies_the_rule_bit_for_bit(factor):
    runs = {c: _run(factor * d_mass(), controller=c) for c in ("python", "c")}
    for key in ("f_cmd_n", "a_ref_mps2", "a_chest_est_mps2", "deflection_est_m", "state"):
        assert np.array_equal(runs["c"].extra[key], runs["python"].extra[key]), key
    assert runs["c"].meta["occupant_mass_used_kg"] == runs["python"].meta["occupant_mass_used_kg"]
    nominal = _run(d_mass() * 0.99, controller="c")
    assert not np.array_equal(nominal.extra["f_cmd_n"], runs["c"].extra["f_cmd_n"])


@needs_cc
def test_a_set_member_with_the_rule_runs_it_in_c(one_design):
    # LARGE (member 1 of the set) is the force plan with the rule, MID the ride-down one design: with
    # a LARGE frame 5 % heavier than the rule's model the set runs that design's own crash, in both cores
    import sim.codegen.c_firmware  # noqa: F401  (registers the C core)
    from rt.config import make_design_set
    from rt.enums import OCCUPANT_LARGE, OCCUPANT_MID
    from sim.crash.pulses import parse_pulse
    from sim.loop.closed_loop import run_closed_loop
    from sim.model.plant import DesignModel

    s = make_design_set({OCCUPANT_MID: one_design, OCCUPANT_LARGE: rule_design()}, OCCUPANT_MID,
                        generator="tests")
    pulse = parse_pulse("ncap56").with_duration(0.08)
    m = 1.05 * d_mass()
    single = _run(m)
    runs = {c: run_closed_loop(pulse, s, plant=DesignModel(), occupant_class=OCCUPANT_LARGE,
                               occupant_mass_kg=m, controller=c) for c in ("python", "c")}
    for key in ("f_cmd_n", "a_ref_mps2", "a_chest_est_mps2", "state"):
        assert np.array_equal(runs["python"].extra[key], single.extra[key]), key
        assert np.array_equal(runs["c"].extra[key], runs["python"].extra[key]), key
    assert runs["c"].meta["occupant_class_used"] == OCCUPANT_LARGE


# ------------------------------------------------------------------------------ the 95th male's one design
@pytest.fixture(scope="module")
def large():
    """The 95th male's model, his one design (the force plan with the rule) and production on ncap56."""
    from sim.crash.baselines import production
    from sim.crash.pulses import parse_pulse
    from sim.design.design_file import make_design
    from sim.model.plant import occupant_model

    plant = occupant_model("h3-95m")
    pulse = parse_pulse("ncap56")
    return plant, make_design(None, plant=plant), pulse, production(pulse, plant).summary


@pytest.mark.parametrize("mass_kg", [0.0, 250.0])
def test_a_wrong_mass_costs_the_95th_male_no_space_and_no_more_than_production(large, mass_kg):
    # an estimate too low gives the nominal plan (r = 1); one too high at most r = 1.1 (the rule's
    # maximum): more force, so less excursion, and a CTI still below production's
    from sim.injury.metrics import trace_injury_summary
    from sim.loop.closed_loop import run_closed_loop

    plant, design, pulse, prod = large
    assert load_design(design).reference.plan_mass_exponent == EXPONENT
    occ = plant.occupant
    s = trace_injury_summary(run_closed_loop(pulse, design, plant=plant, occupant_mass_kg=mass_kg),
                             intercepts=occ.intercepts)
    assert s["chest_excursion_max_m"] <= occ.space_m
    assert s["cti"] <= prod["cti"]
