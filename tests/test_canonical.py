"""sim.design.canonical: the rounding of the scalars that still come from LAPACK, and the margin that
keeps it from flipping between CPUs (its module docstring derives both)."""

from __future__ import annotations

import math

import pytest

from sim.design.canonical import (
    GUARD_QUANTA,
    RESULT_DIGITS,
    boundary_distance,
    round_sig,
    round_tree,
    signless_zeros,
)


def test_round_sig_keeps_the_stated_digits_half_to_even():
    assert round_sig(9.812257528134257) == 9.81226
    assert round_sig(-0.036623294818947945) == -0.0366233
    assert round_sig(6227.332876603556) == 6227.33
    assert round_sig(1.234565e-300) == 1.23456e-300 or round_sig(1.234565e-300) == 1.23457e-300
    assert round_sig(2.5, 1) == 2.0 and round_sig(3.5, 1) == 4.0  # exact halves: to even
    assert round_sig(0.99999996) == 1.0 and round_sig(1.0000004) == 1.0  # both sides of a decade


def test_zero_and_non_finite_values_pass_and_lose_their_sign():
    assert math.copysign(1.0, round_sig(-0.0)) == 1.0
    assert round_sig(math.inf) == math.inf and math.isnan(round_sig(math.nan))
    t = signless_zeros({"a": [-0.0, 1.0, {"b": -0.0}], "c": "x", "d": 3})
    assert math.copysign(1.0, t["a"][0]) == 1.0 and math.copysign(1.0, t["a"][2]["b"]) == 1.0
    assert t["c"] == "x" and t["d"] == 3 and isinstance(t["d"], int)
    assert round_tree({"m": [1.2345678, True, 2], "s": "k"}) == {"m": [1.23457, True, 2], "s": "k"}


def test_boundary_distance_in_quanta():
    assert boundary_distance(1.0) == pytest.approx(0.5)  # on the grid: as far as can be
    assert boundary_distance(1.000005) < 1e-8  # half a quantum (1e-5 for 1.xxxxx at 6 digits) above 1
    assert boundary_distance(1.0000025) == pytest.approx(0.25, abs=1e-8)
    assert boundary_distance(9.999995e-3) < 1e-8  # quanta scale with the decade
    assert boundary_distance(0.0) == 0.5 and boundary_distance(math.inf) == 0.5


def test_every_rounded_value_of_the_one_design_is_far_from_a_rounding_boundary(plant):
    """The check the rounding rests on: each raw LAPACK scalar of the one design (the margins, the
    spectral radii, the K and Kp picks) lies at least GUARD_QUANTA (100 times the spread measured
    between OpenBLAS kernels) from where its rounding would flip."""

    from sim.design.design_file import control_design
    from sim.design.settings import DesignSettings

    cd = control_design(plant, DesignSettings())  # the one design's loop (the design cache's)
    vals = {f"picks.{k}": v for k, v in cd.picks_raw.items()}
    vals["observer_rho"] = cd.kd.rho
    for name in ("margins", "margins_integral", "margins_sweep", "paper_margins"):
        for k, v in getattr(cd, name).to_dict().items():
            if isinstance(v, float):
                vals[f"{name}.{k}"] = v
    assert {"picks.k_n_per_mps", "picks.kp_n_per_mps2", "observer_rho"} <= set(vals)
    assert len(vals) >= 20
    close = {k: boundary_distance(v, RESULT_DIGITS) for k, v in vals.items()
             if boundary_distance(v, RESULT_DIGITS) < GUARD_QUANTA}
    assert not close, close
