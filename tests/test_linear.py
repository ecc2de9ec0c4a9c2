"""The 28-state linear model: analytic Jacobians, discretization, agreement with the nonlinear model."""

import numpy as np
import pytest
from scipy.linalg import expm

from rt.enums import TICK_S
from sim.analysis.validation import BOUNDS, linear_vs_nonlinear
from sim.crash.pulses import parse_pulse
from sim.model.linear import finite_difference_jacobians, linearize


@pytest.fixture(scope="module")
def lti(plant):
    return linearize(plant)


def test_shapes_and_names(lti):
    ss = lti.ss
    assert ss.nstates == 28 and ss.ninputs == 2 and ss.noutputs == 4
    assert ss.input_labels == ["f_belt_n", "a_veh_mps2"]
    assert ss.output_labels[:3] == ["a_chest_mps2", "x_belt_m", "chest_deflection_m"]


def test_analytic_jacobians_match_finite_differences(plant, lti):
    A, B = finite_difference_jacobians(plant)
    assert np.max(np.abs(A - lti.A)) <= 1e-6 * np.max(np.abs(lti.A))
    assert np.max(np.abs(B - lti.B)) <= 1e-6 * np.max(np.abs(lti.B))


def test_linear_model_is_asymptotically_stable(lti):
    assert np.max(np.linalg.eigvals(lti.A).real) < 0


def test_output_rows_match_the_nonlinear_outputs(plant, lti):
    eq = plant.equilibrium()
    rng = np.random.default_rng(5)
    dx = rng.normal(0, 1e-5, 28)
    du = np.array([3.0, -2.0])
    x = eq.x + dx
    u = lti.u_eq + du
    xd = plant.xdot(x, *u)
    y_nl = plant.outputs(x, xd, u[1])
    y_lin = lti.C @ dx + lti.D @ du
    assert y_lin[0] == pytest.approx(y_nl["a_chest_mps2"], abs=1e-3 * max(1.0, abs(y_nl["a_chest_mps2"])))
    assert y_lin[1] == pytest.approx(y_nl["x_belt_m"], abs=1e-12)
    assert y_lin[2] == pytest.approx(y_nl["chest_deflection_m"], abs=1e-12)
    assert y_lin[3] == pytest.approx(y_nl["chest_excursion_m"], abs=1e-9)


def test_zoh_discretization_matches_the_matrix_exponential(lti):
    dt = TICK_S
    d = lti.discrete(dt)
    n, m = lti.B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = lti.A
    aug[:n, n:] = lti.B
    e = expm(aug * dt)
    np.testing.assert_allclose(d.A, e[:n, :n], rtol=0, atol=1e-10)
    np.testing.assert_allclose(d.B, e[:n, n:], rtol=0, atol=1e-10 * np.max(np.abs(e[:n, n:])))
    assert d.dt == dt


def test_errors_vanish_quadratically_with_severity(plant, lti):
    # the linearization is consistent: halving the severity quarters the model-to-model error
    r5 = linear_vs_nonlinear(parse_pulse("halfsine:dv_kph=5,duration_ms=80"), plant=plant, lti=lti)
    r10 = linear_vs_nonlinear(parse_pulse("halfsine:dv_kph=10,duration_ms=80"), plant=plant, lti=lti)
    assert 2.5 < r10["a_rmse"] / r5["a_rmse"] < 6.0
    assert r5["meets_paper_bounds"], r5


def test_paper_criteria_hold_in_the_linear_range(plant, lti):
    r = linear_vs_nonlinear(parse_pulse("halfsine:dv_kph=10,duration_ms=80"), plant=plant, lti=lti)
    assert r["a_inf"] <= BOUNDS["a_inf"] and r["a_rmse"] <= BOUNDS["a_rmse"], r
    assert r["x_inf"] <= BOUNDS["x_inf"] and r["x_rmse"] <= BOUNDS["x_rmse"], r
