"""rt.linalg: the products of the firmware core, bit for bit the C loops' (``acc = 0.0; for j: acc +=
g[i][j] * v[j]``), checked against that loop written in Python (Python floats are IEEE doubles with
one rounding per operation, as the C built with ``-ffp-contract=off``)."""

from __future__ import annotations

import numpy as np
import pytest

from rt.linalg import RowDot, matmul


def _c_loop(g, v):
    out = []
    for row in g:
        acc = 0.0
        for gij, vj in zip(row, v, strict=True):
            acc += float(gij) * float(vj)
        out.append(acc)
    return np.array(out)


SHAPES = [(33, 38), (1, 31), (2, 31), (5, 200), (1, 3), (4, 1), (31, 31)]


@pytest.mark.parametrize("shape", SHAPES)
def test_rowdot_sums_each_row_left_to_right_from_zero(shape):
    rng = np.random.default_rng(sum(shape))
    # spread magnitudes so that the summation order decides the last bits (BLAS's would differ)
    g = rng.standard_normal(shape) * 10.0 ** rng.integers(-8, 8, size=shape)
    v = rng.standard_normal(shape[1]) * 10.0 ** rng.integers(-4, 4, size=shape[1])
    out = np.empty(shape[0])
    RowDot(g)(v, out)
    assert np.array_equal(out, _c_loop(g, v))


def test_rowdot_copies_its_matrix_and_reports_its_shape():
    g = np.arange(6.0).reshape(2, 3)
    r = RowDot(g)
    g[0, 0] = 99.0
    assert r.shape == (2, 3) and r.g[0, 0] == 0.0 and not r.g.flags.writeable


def test_matmul_is_the_c_triple_loop():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((9, 31)) * 10.0 ** rng.integers(-6, 6, size=(9, 31))
    b = rng.standard_normal((31, 7))
    ref = np.array([[sum((a[i, k] * b[k, j] for k in range(31)), 0.0) for j in range(7)] for i in range(9)])
    assert np.array_equal(matmul(a, b), ref)
    with pytest.raises(ValueError, match="do not chain"):
        matmul(a, b.T)

