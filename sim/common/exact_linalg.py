"""Linear algebra whose every bit is fixed by the operands: the same result on every CPU.

LAPACK and BLAS (``np.linalg``, ``scipy.linalg``, python-control) pick their kernels per CPU and
their summation order per kernel and thread count, so the last digits of a design moved with the
machine (on one AMD EPYC, 868 numbers of ``design.json`` differed between two OpenBLAS kernels, by up
to 1e-10 relative after the Riccati equation's amplification). The design path (linearization,
equilibrium, ZOH discretization, Kalman gain) uses these instead: elementwise numpy operations only,
each one IEEE rounding whatever the SIMD width, in a fixed order (``rt.linalg.matmul``: sums in index
order), with partial pivoting decided by the same numbers everywhere. They are as accurate as the
LAPACK routines they replace (Gaussian elimination with partial pivoting; Higham's scaling and
squaring with the [13/13] Pade approximant; the structure-preserving doubling algorithm), and
``tests/test_exact_linalg.py`` holds them to those routines within derived bounds.

What is left to LAPACK in a design (frequency responses, eigenvalues, the Kp search on the margins)
gives scalars only, which ``sim.design.canonical`` rounds to a stated number of digits.
"""

from __future__ import annotations

import math

import numpy as np

from rt.linalg import matmul

__all__ = ["dare", "expm", "inv", "matmul", "solve", "zoh"]


def solve(a, b) -> np.ndarray:
    """``a^-1 b`` by Gaussian elimination with partial pivoting (first largest pivot on ties).

    Parameters
    ----------
    a : array_like (n, n)
    b : array_like (n,) or (n, m)

    Raises
    ------
    np.linalg.LinAlgError
        A zero pivot (``a`` singular to working precision).
    """
    a = np.array(a, dtype=float)
    x = np.array(b, dtype=float)
    vec = x.ndim == 1
    if vec:
        x = x[:, None]
    n = a.shape[0]
    if a.shape != (n, n) or x.shape[0] != n:
        raise ValueError(f"solve: shapes {a.shape} and {np.shape(b)} do not match")
    for k in range(n):
        p = k + int(np.argmax(np.abs(a[k:, k])))
        if a[p, k] == 0.0:
            raise np.linalg.LinAlgError("solve: singular matrix")
        if p != k:
            a[[k, p]] = a[[p, k]]
            x[[k, p]] = x[[p, k]]
        f = a[k + 1 :, k] / a[k, k]
        a[k + 1 :, k:] -= np.multiply.outer(f, a[k, k:])
        x[k + 1 :] -= np.multiply.outer(f, x[k])
    for k in range(n - 1, -1, -1):  # back substitution, column by column
        x[k] /= a[k, k]
        x[:k] -= np.multiply.outer(a[:k, k], x[k])
    return x[:, 0] if vec else x


def inv(a) -> np.ndarray:
    """``a^-1`` (:func:`solve` with the identity)."""
    a = np.asarray(a, dtype=float)
    return solve(a, np.eye(a.shape[0]))


#: Higham (2005), "The scaling and squaring method for the matrix exponential revisited", Table 2.3:
#: the [13/13] Pade coefficients and the 1-norm up to which it is accurate to double precision
_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
           129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
           40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152


def expm(a) -> np.ndarray:
    """Matrix exponential: scaling by ``2^-s`` until the 1-norm is within ``theta_13``, the [13/13]
    Pade approximant, then ``s`` squarings (Higham 2005, algorithm 2.3, for every norm: the
    lower-degree shortcuts save time only). Backward error within the unit roundoff."""
    a = np.asarray(a, dtype=float)
    n = a.shape[0]
    norm1 = float(np.max(np.add.reduce(np.abs(a), axis=0)))
    s = max(0, math.ceil(math.log2(norm1 / _THETA13))) if norm1 > _THETA13 else 0
    a = a * (0.5 ** s)  # a power of two: exact
    b = _PADE13
    ident = np.eye(n)
    a2 = matmul(a, a)
    a4 = matmul(a2, a2)
    a6 = matmul(a2, a4)
    u = matmul(a, matmul(a6, b[13] * a6 + b[11] * a4 + b[9] * a2) + b[7] * a6 + b[5] * a4 + b[3] * a2
               + b[1] * ident)
    v = matmul(a6, b[12] * a6 + b[10] * a4 + b[8] * a2) + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * ident
    r = solve(v - u, v + u)
    for _ in range(s):
        r = matmul(r, r)
    return r


def zoh(a, b, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization of ``dx/dt = a x + b u`` over ``dt_s``: ``(Ad, Bd)`` from the
    exponential of ``[[a, b], [0, 0]] dt_s`` (as ``scipy.signal.cont2discrete(method="zoh")``)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = a.shape[0], b.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * dt_s
    aug[:n, n:] = b * dt_s
    e = expm(aug)
    return e[:n, :n], e[:n, n:]


def dare(a, b, q, r, *, max_iter: int = 60) -> np.ndarray:
    """Stabilizing solution ``X`` of ``X = a' X a - a' X b (r + b' X b)^-1 b' X a + q`` by the
    structure-preserving doubling algorithm (Chu, Fan and Lin 2005).

    With ``A_0 = a``, ``G_0 = b r^-1 b'``, ``H_0 = q``, each step squares the closed loop::

        W = I + G H;  A' = A W^-1 A;  G' = G + A W^-1 G A';  H' = H + A' H W^-1 A

    and ``H`` converges to ``X`` quadratically once ``A_k`` (the closed loop to the power ``2^k``)
    is small. It stops when a step changes ``H`` by no more than the unit roundoff times its size.

    Raises
    ------
    RuntimeError
        No convergence in ``max_iter`` steps (no stabilizing solution).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    h = np.array(q, dtype=float)
    g = matmul(b, solve(np.atleast_2d(r), b.T))
    n = a.shape[0]
    ident = np.eye(n)
    with np.errstate(over="ignore", invalid="ignore"):
        return _sda(a, h, g, ident, max_iter)


def _sda(a, h, g, ident, max_iter):
    """The doubling steps of :func:`dare` (floating-point warnings off: a divergence is detected)."""
    for _ in range(max_iter):
        w = ident + matmul(g, h)
        if not np.all(np.isfinite(w)):
            break  # diverged: no stabilizing solution
        wa = solve(w, a)  # W^-1 A
        wg = solve(w, g)  # W^-1 G
        at = a.T
        h_new = h + matmul(at, matmul(h, wa))
        g = g + matmul(a, matmul(wg, at))
        a = matmul(a, wa)
        h_new = 0.5 * (h_new + h_new.T)
        g = 0.5 * (g + g.T)
        dh = float(np.max(np.abs(h_new - h)))
        h = h_new
        if dh <= 2.0 ** -52 * float(np.max(np.abs(h))):
            return h
    raise RuntimeError(f"dare: no convergence in {max_iter} doubling steps (no stabilizing solution?)")
