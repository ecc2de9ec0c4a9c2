"""Linearization of the design model about the pre-crash equilibrium: the 28-state LTI model.

``dx/dt = A dx + B du``, ``y = C dx + D du`` with ``dx = x - x_eq``, ``du = [f_belt - f_eq, a_veh]``
and outputs ``y = [a_chest_mps2, x_belt_m, chest_deflection_m, chest_excursion_m]`` (the paper's
three, plus the excursion for reports). At rest the velocity terms of Lagrange's equations are
quadratic in the velocities and drop out, so

    A = [[0, I], [M^-1 dQ/dq, M^-1 dQ/dqd]],   B = [[0], [M^-1 dQ/du]]

with the analytic Jacobians of the generated code. ``check_against_finite_differences`` compares
them with central differences of the nonlinear state derivative.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from rt.enums import TICK_S
from sim.common.exact_linalg import inv, matmul
from sim.model.derive import NQ
from sim.model.plant import IDX, NX, DesignModel

OUTPUTS = ("a_chest_mps2", "x_belt_m", "chest_deflection_m", "chest_excursion_m")
INPUTS = ("f_belt_n", "a_veh_mps2")


@dataclass(frozen=True)
class LinearModel:
    """The continuous LTI model and its operating point.

    Attributes
    ----------
    A, B, C, D : ndarray
        Continuous-time matrices (28 x 28, 28 x 2, 4 x 28, 4 x 2), SI units.
    x_eq : ndarray
        Equilibrium state (28,).
    u_eq : ndarray
        Equilibrium inputs [f_belt_n, a_veh_mps2] = [pretension, 0].
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    x_eq: np.ndarray
    u_eq: np.ndarray

    @property
    def ss(self) -> control.StateSpace:
        return control.ss(self.A, self.B, self.C, self.D, inputs=list(INPUTS), outputs=list(OUTPUTS),
                          name="activebelt_lti")

    def discrete(self, dt_s: float = TICK_S) -> control.StateSpace:
        """Zero-order-hold discretization (python-control ``sample_system``; the design uses
        ``sim.common.exact_linalg.zoh``, the same matrices within rounding and the same bits on every CPU)."""
        return control.sample_system(self.ss, dt_s, method="zoh")

    @property
    def packed(self) -> np.ndarray:
        """The layout the C integrator takes for its linear-model option."""
        return np.concatenate([self.x_eq, self.u_eq, self.A.ravel(), self.B.ravel(), self.C[0], self.D[0],
                               [0.0]])


def _excursion_row(model: DesignModel, x_eq: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """d(sternum x)/dx by central differences: geometry only, error O(h^2) ~ 1e-12 m."""
    row = np.zeros(NX)
    for j in range(NQ):
        xp, xm = x_eq.copy(), x_eq.copy()
        xp[j] += h
        xm[j] -= h
        row[j] = (model.points(xp)["chest_pulley"][0] - model.points(xm)["chest_pulley"][0]) / (2 * h)
    return row


def linearize(model: DesignModel) -> LinearModel:
    """Analytic linearization about the static equilibrium with the belt pretension."""
    eq = model.equilibrium()
    x_eq = eq.x
    q = x_eq[:NQ]
    M = model.mass_matrix(x_eq)
    dq, dqd, du = model.jacobians(q)
    # sim.common.exact_linalg, not LAPACK/BLAS: the same bits on every CPU (the design is hashed)
    Minv = inv(M)
    A = np.zeros((NX, NX))
    A[:NQ, NQ:] = np.eye(NQ)
    A[NQ:, :NQ] = matmul(Minv, dq)
    A[NQ:, NQ:] = matmul(Minv, dqd)
    B = np.zeros((NX, 2))
    B[NQ:, :] = matmul(Minv, du)
    Js, _, axis = model.sensor(x_eq)
    # a_chest = axis . (Js qdd + vp) + a_veh * axis_x; at rest qdd = 0 and vp is quadratic in qd
    row = matmul(axis[None, :], Js)
    C = np.zeros((4, NX))
    D = np.zeros((4, 2))
    C[0] = matmul(row, A[NQ:, :])[0]
    D[0] = matmul(row, B[NQ:, :])[0] + np.array([0.0, axis[0]])
    C[1, IDX["x_s"]] = 1.0
    C[2, IDX["s_st"]] = -1.0
    C[3] = _excursion_row(model, x_eq)
    return LinearModel(A=A, B=B, C=C, D=D, x_eq=x_eq, u_eq=np.array([eq.f_belt_n, 0.0]))


def finite_difference_jacobians(model: DesignModel, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference A and B of the nonlinear state derivative at the equilibrium."""
    eq = model.equilibrium()
    u0 = np.array([eq.f_belt_n, 0.0])
    A = np.zeros((NX, NX))
    B = np.zeros((NX, 2))
    for j in range(NX):
        xp, xm = eq.x.copy(), eq.x.copy()
        xp[j] += h
        xm[j] -= h
        A[:, j] = (model.xdot(xp, *u0) - model.xdot(xm, *u0)) / (2 * h)
    for j, hu in enumerate((1e-3, 1e-3)):
        up, um = u0.copy(), u0.copy()
        up[j] += hu
        um[j] -= hu
        B[:, j] = (model.xdot(eq.x, *up) - model.xdot(eq.x, *um)) / (2 * hu)
    return A, B
