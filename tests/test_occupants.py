"""The occupant family (issue 23): the packaged Hybrid III 5th female, 50th male and 95th male.

Three parameter files in ``sim/params`` with the same plant parameter names (their values and sources
differ; the scaling rule is derived in the header of ``hybrid3_05f.toml`` and ``hybrid3_95m.toml``)
and an ``[occupant]`` section each. The Done-when of the issue: the 5th's and 95th's passive runs on
a 48-56 km/h pulse lie within bands from published figures, chest acceleration, deflection and
excursion against the 50th's in the same belt.

The runs: the production belt (100 mm pretensioner + 4 kN load limiter, ``PRODUCTION``) for all
three, on ncap56 (56 km/h rigid barrier, US NCAP), fw50 (50 km/h rigid barrier, the speed of Euro
NCAP's full-width test with the 5th female) and a 48 km/h haversine (FMVSS 208's belted speed for
the 5th). The belt, seat and pulse are the same for the three: only the occupant changes.

The bands. No published same-belt comparison of these dummies with numbers was retrievable here
(Tavakoli & Brelin-Fornari 2015, SAE 2015-01-1460, and El-Jawahri et al. 2017, SAE WCX 2017, ran the
5th and the 50th in the same belts; Hynd et al. 2012, IRCOBI IRC-12-19, the 5th and 95th: only their
abstracts were read). So each band is built from published figures in three parts, as
``[min(P, Q) x r50 - V, max(P, Q) x r50 + V]`` with r50 the 50th's value in the same run:

* P, the Mertz scaling prediction (Mertz 1984 normalisation; Mertz, Irwin & Melvin 1989, SAE 890756,
  the basis of the 5th and 95th dummies): with lambda_L and lambda_m of the ``[occupant]`` sections
  (published stature and mass ratios) and equal modulus, time scales by lambda_T = sqrt(lambda_m /
  lambda_L), so in a restraint and pulse scaled with the occupant the chest acceleration scales by
  lambda_L / lambda_T^2 = lambda_L^2 / lambda_m (5th 1.17, 95th 0.89) and deflection and excursion by
  lambda_L (0.857, 1.07).
* Q, what the SAME (unscaled) belt does instead, from the same published ratios or a published limit:

  - acceleration: the 5th, lighter on the same stiff belt, rides down with the vehicle: Q = 1 (her
    chest follows the car's pulse at least as closely as his); the 95th is held by the same capped
    limiter force on lambda_m the mass: Q = 1 / lambda_m = 0.77.
  - deflection: the 5th, Q = 0.825, the ratio of her published equal-risk limits to his (FMVSS 208,
    52/63 mm; Euro NCAP 18/22 and 34/42 mm give 0.81-0.82; Eppinger et al.'s scaling by chest
    depth); the 95th, the same capped belt force on a rib lambda_L stiffer: Q = 1 / lambda_L = 0.93.
  - excursion: the 5th, Q = lambda_m (0.63; the belt stretched in proportion to the load she puts
    on it), and the band's top is his own excursion (a lighter occupant in the same belt and seat
    loads it less and is not let further forward: the test requires her below him); the 95th,
    Q = lambda_L x lambda_m (1.39): the scaled excursion times the factor by which his kinetic energy
    exceeds the 50th's, the most the same limiter's pay-out (energy over a fixed force) can add. This
    last bound is this project's engineering bound, not a published figure.
* V, how far one dummy size's chest readings spread in the same crash: two builds of the Hybrid III
  5th female in identical 40-56 km/h rigid-barrier tests differed by up to 11 mm in sternum
  deflection and about 15 g in the 3 ms chest acceleration (Tylko et al. 2006, Stapp, SAE
  2006-22-0015). No published spread of excursion was found: V = 0 there.

The bands are wide (the acceleration band reaches about half the 50th's value either side) because that is
what the published figures allow: the scaling holds only for a scaled belt and pulse, the belt here is
the 50th's, and the dummies themselves reproduce a chest reading within 11 mm and 15 g. Tighter
checks are the published directions: the 5th loads the same belt less than the 50th (the load
limiter did more for the 50th than for the 5th: Tavakoli & Brelin-Fornari 2015), and the 95th pays
out more webbing and moves further than the 50th on the same limiter (the issue's premise; Ekambaram,
Frampton & Jackson 2019, Traffic Inj. Prev., on load limits and occupant size).
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from sim.crash.pulses import parse_pulse
from sim.crash.restraint import PRODUCTION
from sim.crash.simulate import simulate
from sim.injury.metrics import trace_injury_summary
from sim.model.linear import finite_difference_jacobians, linearize
from sim.model.params import load_params
from sim.model.plant import DesignModel

FILES = {"h3-05f": "hybrid3_05f.toml", "h3-50m": "hybrid3_50th.toml", "h3-95m": "hybrid3_95m.toml"}
CLASS_IDS = {"h3-05f": 1, "h3-50m": 2, "h3-95m": 3}
UNITS = {"total_mass_kg": "kg", "stature_m": "m", "sitting_height_m": "m", "length_scale": "1",
         "mass_scale": "1", "cti_a_int_g": "g", "cti_d_int_m": "m", "deflection_design_m": "m",
         "deflection_regulatory_m": "m", "deflection_ncap_good_m": "m", "deflection_ncap_poor_m": "m",
         "space_m": "m"}
OCCUPANT_KEYS = ("name", "label", "class_id", *UNITS)
# the 48-56 km/h pulses of the Done-when (module docstring)
PULSES = {"ncap56": "ncap56", "fw50": "fw50", "hv48": "haversine:dv_kph=48,duration_ms=100"}
# Tylko et al. 2006: the same crash, two builds of one dummy size (module docstring)
SPREAD = {"a3ms": 15.0, "deflection": 11.0, "excursion": 0.0}
# the 50th's margin between the excursion space and the rim (paper: S0 0.2 m, rim 0.2505 m)
RIM_MARGIN_M = 0.2505 - 0.2


def _path(name):
    return resources.files("sim.params").joinpath(FILES[name])


def _raw(name) -> dict:
    return tomllib.loads(_path(name).read_text())


def _section(name) -> dict:
    return _raw(name)["occupant"]


def _value(name, key) -> float:
    return float(_section(name)[key]["value"])


# ---------------------------------------------------------------- the [occupant] sections
@pytest.mark.parametrize("name", FILES)
def test_occupant_section_has_the_schema_with_value_unit_and_source(name):
    sec = _section(name)
    assert tuple(sec) == OCCUPANT_KEYS
    assert sec["name"] == name
    assert isinstance(sec["label"], str) and sec["label"].startswith("Hybrid III ")
    assert sec["class_id"] == CLASS_IDS[name]
    for key, unit in UNITS.items():
        entry = sec[key]
        assert set(entry) == {"value", "unit", "source"}, key
        assert entry["unit"] == unit, key
        assert isinstance(entry["source"], str) and len(entry["source"]) > 10, key
        v = entry["value"]
        assert isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0, key


def test_class_ids_are_distinct_and_the_names_the_registry_knows():
    ids = [_section(n)["class_id"] for n in FILES]
    assert sorted(ids) == [1, 2, 3]
    assert {_section(n)["name"] for n in FILES} == set(FILES)


@pytest.mark.parametrize("name", FILES)
def test_body_masses_sum_to_the_total_mass(name):
    # the 50th's bodies sum to 78.02 kg against its 78.2 kg (segment masses rounded, 0.23 %); the 95th's
    # are the 50th's x lambda_m (the same 0.23 %); the 5th's are NHTSA's segments to 0.01 kg
    bodies = _raw(name)["bodies"]
    total = sum(b["mass_kg"]["value"] for k, b in bodies.items() if k != "spool")
    assert total == pytest.approx(_value(name, "total_mass_kg"), rel=0.003)


@pytest.mark.parametrize("name", ["h3-05f", "h3-95m"])
def test_scales_are_the_stated_ratios_against_the_50th(name):
    assert _value(name, "length_scale") == pytest.approx(
        _value(name, "stature_m") / _value("h3-50m", "stature_m"), rel=2e-3)
    assert _value(name, "mass_scale") == pytest.approx(
        _value(name, "total_mass_kg") / _value("h3-50m", "total_mass_kg"), rel=2e-3)


def test_injury_references_follow_the_size():
    small, mid, large = ("h3-05f", "h3-50m", "h3-95m")
    for key in ("cti_d_int_m", "deflection_design_m", "deflection_regulatory_m", "deflection_ncap_good_m",
                "deflection_ncap_poor_m", "space_m"):
        assert _value(small, key) < _value(mid, key) < _value(large, key), key
    for name in FILES:
        assert _value(name, "deflection_ncap_good_m") < _value(name, "deflection_ncap_poor_m")
        assert _value(name, "deflection_design_m") < _value(name, "deflection_regulatory_m")


@pytest.mark.parametrize("name", FILES)
def test_space_keeps_the_50th_margin_to_the_rim(name):
    rim = _raw(name)["interior"]["sternum_to_rim_m"]["value"]
    assert _value(name, "space_m") == pytest.approx(rim - RIM_MARGIN_M, abs=1e-4)


# ---------------------------------------------------------------- the plant parameters
def test_the_family_has_the_50th_parameter_names_and_layout():
    ref = load_params()
    ref_raw = _raw("h3-50m")
    for name in FILES:
        p = load_params(_path(name))
        assert p.names == ref.names, name
        raw = _raw(name)
        for section in ("bodies", "points", "joints", "contacts", "belt", "retractor", "interior"):
            assert list(raw[section]) == list(ref_raw[section]), (name, section)


@pytest.mark.parametrize("name", ["h3-05f", "h3-95m"])
def test_the_car_is_the_50th_car(name):
    """The vehicle-fixed belt points move by one offset (her H-point against his), and the rim
    distance by the sternum's forward shift in the car."""
    mine, his = _raw(name)["belt"], _raw("h3-50m")["belt"]
    shifts = [np.subtract(his[k]["value"], mine[k]["value"]) for k in ("retractor_m", "dring_m", "anchor_m")]
    for s in shifts[1:]:
        np.testing.assert_allclose(s, shifts[0], atol=2e-4)
    lam = _value(name, "length_scale")
    st = his["chest_pulley_m"]["value"][0]
    rim = _raw(name)["interior"]["sternum_to_rim_m"]["value"]
    assert rim == pytest.approx(0.2505 - (shifts[0][0] + (lam - 1.0) * st), abs=2e-4)


@pytest.fixture(scope="module")
def models():
    return {name: DesignModel(load_params(_path(name))) for name in FILES}


@pytest.mark.parametrize("name", FILES)
def test_equilibrium_and_linearization(models, name):
    m = models[name]
    assert m.occupant.name == name
    eq = m.equilibrium()
    assert eq.residual < 1e-9
    assert np.linalg.eigvalsh(m.mass_matrix(eq.x)).min() > 0
    lti = linearize(m)
    a_fd, b_fd = finite_difference_jacobians(m)
    assert np.max(np.abs(lti.A - a_fd)) <= 1e-6 * np.max(np.abs(a_fd))
    assert np.max(np.abs(lti.B - b_fd)) <= 1e-6 * np.max(np.abs(b_fd))
    assert np.linalg.eigvals(lti.A).real.max() < 0  # the seated occupant at rest is stable


# ---------------------------------------------------------------- the passive runs against the bands
@pytest.fixture(scope="module")
def runs(models):
    out = {}
    for name, m in models.items():
        for pulse, spec in PULSES.items():
            tr = simulate(parse_pulse(spec), PRODUCTION, plant=m)
            out[name, pulse] = trace_injury_summary(tr, intercepts=m.occupant.intercepts)
    return out


def _figures(s) -> dict:
    return {"a3ms": s["chest_a3ms_g"], "deflection": s["chest_deflection_max_mm"],
            "excursion": s["chest_excursion_max_m"]}


def _ratios(name) -> dict:
    """(P, Q) of the module docstring, the band's ratio ends before the spread V."""
    lam_l, lam_m = _value(name, "length_scale"), _value(name, "mass_scale")
    mertz = {"a3ms": lam_l ** 2 / lam_m, "deflection": lam_l, "excursion": lam_l}
    if name == "h3-05f":
        same_belt = {"a3ms": 1.0, "deflection": 52.0 / 63.0, "excursion": lam_m}
        top = {"excursion": 1.0}
    else:
        same_belt = {"a3ms": 1.0 / lam_m, "deflection": 1.0 / lam_l, "excursion": lam_l * lam_m}
        top = {}
    out = {}
    for q in mertz:
        lo, hi = sorted((mertz[q], same_belt[q]))
        out[q] = (lo, max(hi, top.get(q, hi)))
    return out


@pytest.mark.parametrize("pulse", PULSES)
@pytest.mark.parametrize("name", ["h3-05f", "h3-95m"])
def test_passive_run_lies_within_the_published_bands(runs, name, pulse):
    mine, his = _figures(runs[name, pulse]), _figures(runs["h3-50m", pulse])
    for q, (lo, hi) in _ratios(name).items():
        band = (lo * his[q] - SPREAD[q], hi * his[q] + SPREAD[q])
        assert band[0] <= mine[q] <= band[1], (q, mine[q], band, his[q])


@pytest.mark.parametrize("pulse", PULSES)
def test_the_small_female_loads_the_same_belt_less(runs, pulse):
    small, mid = runs["h3-05f", pulse], runs["h3-50m", pulse]
    assert small["belt_force_max_n"] < mid["belt_force_max_n"]


@pytest.mark.parametrize("pulse", PULSES)
def test_the_large_male_pays_out_more_and_moves_further(runs, pulse):
    large, mid = runs["h3-95m", pulse], runs["h3-50m", pulse]
    assert large["belt_payout_max_mm"] > mid["belt_payout_max_mm"]
    assert large["chest_excursion_max_m"] > mid["chest_excursion_max_m"]


@pytest.mark.parametrize("pulse", PULSES)
def test_orders_where_both_published_predictions_agree(runs, pulse):
    """Where the scaling (P) and the same-belt figure (Q) both lie on one side of 1, the band without
    the dummies' spread is on that side: the 5th deflects and moves less than the 50th, the 95th's
    chest decelerates less (P 0.89, Q 0.77) and he moves further (P 1.07, Q 1.39)."""
    small, mid, large = (_figures(runs[n, pulse]) for n in ("h3-05f", "h3-50m", "h3-95m"))
    assert small["deflection"] < mid["deflection"]
    assert small["excursion"] < mid["excursion"] < large["excursion"]
    assert large["a3ms"] < mid["a3ms"]
