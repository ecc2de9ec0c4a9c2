"""Matrix products whose every bit is fixed by the operands: the same on every CPU, and the C core's.

``np.dot`` and ``@`` go through BLAS, whose kernel (chosen per CPU at load time, or by
``OPENBLAS_CORETYPE``) and thread count decide the summation order, and so the last digits. The
firmware core must give the same bits as the generated C core, whose loops sum each row left to
right from 0.0 with ``-ffp-contract=off`` (one rounding per product, one per sum). Both functions
here do exactly that with elementwise numpy operations only (one IEEE rounding each, whatever the
SIMD width), so a Python run, a C run and a run on another CPU agree bit for bit:

* :func:`matmul` for configure time (fused observer matrices, derived gains);
* :class:`RowDot` for a step: ``out = G v`` into preallocated buffers, allocating nothing.

The order is the C loop's: ``acc = 0.0; for j: acc += g[i][j] * v[j]``; ``tests/test_rt_linalg.py``
checks both against a plain Python loop, so a numpy that changed its loops would fail there first.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RowDot", "matmul"]


def matmul(a, b) -> np.ndarray:
    """``a @ b`` with each entry summed over k in index order from 0.0 (the C loop's order).

    Parameters
    ----------
    a : array_like, shape (n, k)
    b : array_like, shape (k, m)

    Returns
    -------
    ndarray, shape (n, m)
        Bit-identical on every CPU and to ``for k: acc += a[i][k] * b[k][j]`` in C.

    Examples
    --------
    >>> matmul([[1.0, 2.0]], [[3.0], [4.0]])
    array([[11.]])
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[0]:
        raise ValueError(f"matmul: shapes {a.shape} and {b.shape} do not chain")
    out = np.zeros((a.shape[0], b.shape[1]))
    term = np.empty_like(out)
    for k in range(a.shape[1]):
        np.multiply(a[:, k : k + 1], b[k : k + 1, :], out=term)
        out += term
    return out


class RowDot:
    """``out = G v`` for a fixed ``G``, rows summed left to right from 0.0, allocating no array.

    Parameters
    ----------
    g : array_like, shape (n, m)
        The matrix (copied).

    Notes
    -----
    ``np.matmul`` hands a matrix to BLAS only when one of its strides is one element; otherwise it
    runs its own loop, ``out = 0; for j: out += g[i, j] * v[j]``, the C core's. So ``G`` is kept as
    every other column of a buffer twice as wide (a stride of two elements): the product is then
    exact C-loop arithmetic on every CPU, at about 2.4 us for 33 x 38 instead of BLAS's 0.9 us, and
    writes ``out`` without an array temporary (numpy's ufunc bookkeeping, a few hundred bytes, is
    freed at once). ``tests/test_rt_linalg.py`` checks the order against a Python loop.
    """

    def __init__(self, g) -> None:
        g = np.asarray(g, dtype=float)
        if g.ndim != 2:
            raise ValueError(f"RowDot: G must be 2-D, got shape {g.shape}")
        n, m = g.shape
        # a single row would go to numpy's inner product, which calls BLAS ddot even with strides:
        # a zero row below it keeps the product a matrix one
        rows = max(n, 2)
        self._buf = np.zeros((rows, 2 * m))
        self._g = self._buf[:, ::2]  # no unit stride: numpy's own loop, not BLAS
        self._g[:n] = g
        self._w = np.zeros(rows)
        self._head = self._w[:n]
        self._pad = rows != n
        self.shape = g.shape

    @property
    def g(self) -> np.ndarray:
        """The matrix (a read-only copy)."""
        out = np.array(self._g[: self.shape[0]])
        out.flags.writeable = False
        return out

    def __call__(self, v: np.ndarray, out: np.ndarray) -> None:
        """``out[:] = G v`` (``v`` (m,), ``out`` (n,))."""
        if self._pad:
            np.matmul(self._g, v, out=self._w)
            np.copyto(out, self._head)
        else:
            np.matmul(self._g, v, out=out)
