"""sim.common.exact_linalg against the LAPACK routines it replaces, within the rounding-error bounds of the
algorithms (u = 2^-53 the unit roundoff), and its determinism (the same bits whatever BLAS kernel:
tests/test_reproducible.py checks that on the design itself)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from sim.common.exact_linalg import dare, expm, inv, solve, zoh

U = 2.0 ** -53


def _well_conditioned(rng, n):
    return rng.standard_normal((n, n)) + n * np.eye(n) * 0.5


@pytest.mark.parametrize("n", [1, 3, 14, 31])
def test_solve_agrees_with_lapack_within_the_forward_error_bound(n):
    """Both are Gaussian elimination with partial pivoting (LAPACK's blocked): each forward error is
    at most kappa(A) * gamma_3n * rho relative (Higham 2002, thm 9.4 with 9.2; growth rho <= 2 for
    these diagonally weighted matrices), so they differ by at most twice that."""
    rng = np.random.default_rng(n)
    a = _well_conditioned(rng, n)
    b = rng.standard_normal((n, 3))
    x = solve(a, b)
    kappa = np.linalg.cond(a, np.inf)
    gamma = 3 * n * U / (1 - 3 * n * U)
    bound = 2 * kappa * gamma * 2.0
    assert np.max(np.abs(x - np.linalg.solve(a, b))) <= bound * np.max(np.abs(x))
    assert np.array_equal(solve(a, b[:, 0]), x[:, 0])  # a vector is one column of the same arithmetic
    assert np.max(np.abs(inv(a) @ a - np.eye(n))) <= bound * n


def test_solve_refuses_a_singular_matrix():
    with pytest.raises(np.linalg.LinAlgError):
        solve(np.array([[1.0, 2.0], [2.0, 4.0]]), np.ones(2))


@pytest.mark.parametrize("scale", [0.01, 1.0, 30.0])
def test_expm_agrees_with_scipy(scale):
    """Both are Higham's scaling and squaring with backward error <= u; for these normal-ish random
    matrices the exponential's relative condition number is about ||A||_1 (Higham 2008, sec. 10.2),
    and each squaring can double the relative error, so each is within ||A||_1 * 2^s * n * u."""
    rng = np.random.default_rng(7)
    n = 20
    a = rng.standard_normal((n, n)) * scale / np.sqrt(n)
    norm1 = np.max(np.sum(np.abs(a), axis=0))
    s = max(0, int(np.ceil(np.log2(norm1 / 5.371920351148152))))
    ref = sla.expm(a)
    bound = 2 * max(norm1, 1.0) * 2 ** s * n * U
    assert np.max(np.abs(expm(a) - ref)) <= bound * np.max(np.abs(ref))


def test_zoh_is_the_exponential_of_the_augmented_matrix():
    rng = np.random.default_rng(2)
    a = rng.standard_normal((6, 6)) * 50.0
    b = rng.standard_normal((6, 2))
    ad, bd = zoh(a, b, 1e-4)
    e = sla.expm(np.block([[a * 1e-4, b * 1e-4], [np.zeros((2, 8))]]))
    norm1 = np.max(np.sum(np.abs(a * 1e-4), axis=0))
    bound = 2 * max(norm1, 1.0) * 8 * U  # as test_expm_agrees_with_scipy, no squaring at this norm
    assert np.max(np.abs(ad - e[:6, :6])) <= bound * np.max(np.abs(ad))
    assert np.max(np.abs(bd - e[:6, 6:])) <= bound * np.max(np.abs(bd))


@pytest.mark.parametrize("rho", [0.5, 0.99, 0.9999])
def test_dare_solves_the_riccati_equation(rho):
    """The residual of X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q, evaluated in floating point, is at
    least the rounding of its terms: ours must be within n u times the sum of their magnitudes (as
    LAPACK's Schur-method solution's is). The two solutions then agree within the DARE's first-order
    condition: a solution with residual E is off by dX = Lc^-1(E), where Lc(Y) = Y - Ac' Y Ac is the
    Riccati operator's derivative at the closed loop Ac = A - B (R + B'XB)^-1 B'XA, so
    |X - X_ref| <= ||Lc^-1||_inf (|E| + |E_ref| + 2 e_eval), with e_eval = 8 n u * scale the rounding
    of evaluating a residual (its 3 products of length n and 4 sums, as above)."""
    rng = np.random.default_rng(11)
    n = 12
    a = rng.standard_normal((n, n))
    a *= rho / np.max(np.abs(np.linalg.eigvals(a)))
    b = rng.standard_normal((n, 1))
    q = np.eye(n) * 1e-2
    r = np.array([[1.0]])
    x = dare(a, b, q, r)
    ref = sla.solve_discrete_are(a, b, q, r)

    def terms(xx):
        axa = a.T @ xx @ a
        k = a.T @ xx @ b @ np.linalg.solve(r + b.T @ xx @ b, b.T @ xx @ a)
        return axa, k

    axa, k = terms(x)
    scale = np.max(np.abs(axa)) + np.max(np.abs(k)) + np.max(np.abs(x)) + np.max(np.abs(q))
    assert np.max(np.abs(axa - k + q - x)) <= 8 * n * U * scale / (1.0 - rho ** 2)
    def residual(xx):
        axa_, k_ = terms(xx)
        return np.max(np.abs(axa_ - k_ + q - xx))

    ac = a - b @ np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)
    lc = np.eye(n * n) - np.kron(ac.T, ac.T)  # vec(Y - Ac' Y Ac), column-major vec
    lc_inv = np.max(np.sum(np.abs(np.linalg.inv(lc)), axis=1))
    e_eval = 8 * n * U * scale
    assert np.max(np.abs(x - ref)) <= lc_inv * (residual(x) + residual(ref) + 2 * e_eval)


def test_dare_refuses_an_unstabilizable_pair():
    a = np.diag([2.0, 0.5])
    b = np.array([[0.0], [1.0]])  # the unstable mode is not reachable
    with pytest.raises(RuntimeError, match="no convergence"):
        dare(a, b, np.eye(2), np.array([[1.0]]), max_iter=40)
