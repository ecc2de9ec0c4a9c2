"""Canonical numbers: what makes ``design.json`` the same file on every CPU.

A design is hashed, generated into tables and compared bit for bit, so its numbers must not depend on
the BLAS/LAPACK kernels and thread counts of the machine that made it. Two means, in this order:

1. **The same arithmetic.** Everything that lands in the model and the observer (linearization,
   equilibrium, ZOH discretization, Riccati equation, Kalman gain, ``L = A M``) is computed by
   ``sim.common.exact_linalg`` and ``rt.linalg``: elementwise IEEE operations in a fixed order, so those
   numbers are the same bits everywhere, at full double precision. Nothing there is rounded.
2. **Rounding what is left.** What still goes through LAPACK gives scalars only: the stability
   margins and crossover frequencies (frequency responses), the closed-loop spectral radii
   (eigenvalues), and the gains K and Kp that the rules pick by searching on the margins. Across the
   OpenBLAS kernels of one AMD EPYC (Haswell, Sandybridge, Prescott; 1 and 2 threads) these moved by
   at most 1.6e-12 relative (``margins_own_sweep.pm_deg``). They are written with
   :data:`RESULT_DIGITS` significant decimal digits (:func:`round_sig`): a quantum of 1e-6 to 1e-5
   relative, so the spread is at most 1.6e-6 of a quantum and a value flips to the neighbouring
   rounding only if it lies that close to a rounding boundary (a chance of about 3e-6 per value).
   :func:`boundary_distance` measures how far a value is; ``tests/test_canonical.py`` asserts that
   every rounded value of the shipped design lies at least :data:`GUARD_QUANTA` from a boundary.

Why 6 digits is safe: the margins are reports (a gain margin of 12.0607 dB is read to a tenth), and
K and Kp are the rules' picks on a smooth optimum (the Kp rule's Brent search stops at 1e-3 of its
interval), so a change of 5e-7 relative in either moves the loop by far less than the margins'
targets leave (GM >= 6 dB, PM >= 40 deg). The closed loop with the rounded gains is the one the
tests run.

Finally, -0.0 is written as 0.0 (JSON keeps the sign, and an exact zero may come out with either).
"""

from __future__ import annotations

import decimal
import math

__all__ = ["GUARD_QUANTA", "RESULT_DIGITS", "boundary_distance", "round_sig", "round_tree", "signless_zeros"]

#: significant decimal digits of the scalars that come from LAPACK (module docstring)
RESULT_DIGITS = 6
#: the distance from a rounding boundary, in quanta, that every rounded value must keep: 100 times
#: the largest kernel spread measured (1.6e-6 quanta at RESULT_DIGITS)
GUARD_QUANTA = 1.6e-4

_CTX = decimal.Context(prec=60)  # exact for any double's scaled value


def _scaled(x: float, digits: int) -> decimal.Decimal:
    """``x`` in units of its quantum, ``10^(e - digits + 1)`` with ``e`` the decade of ``|x|``
    (exact: a double is a finite decimal)."""
    d = decimal.Decimal(x)
    e = d.adjusted()  # floor(log10(|x|)), exactly
    return _CTX.scaleb(d, digits - 1 - e)


def round_sig(x: float, digits: int = RESULT_DIGITS) -> float:
    """``x`` rounded to ``digits`` significant decimal digits (half to even), as the double
    nearest to that decimal. Zero, and non-finite values, are returned as they are (-0.0 as 0.0).

    Examples
    --------
    >>> round_sig(9.812257528134257)
    9.81226
    """
    x = float(x)
    if x == 0.0 or not math.isfinite(x):
        return 0.0 if x == 0.0 else x
    d = decimal.Decimal(x)
    q = decimal.Decimal(1).scaleb(d.adjusted() - digits + 1)
    return float(d.quantize(q, rounding=decimal.ROUND_HALF_EVEN, context=_CTX))


def boundary_distance(x: float, digits: int = RESULT_DIGITS) -> float:
    """Distance of ``x`` from the nearest rounding boundary of :func:`round_sig`, in quanta (0 to
    0.5; 0.5 for zero and non-finite values, which are not rounded). The boundaries are the
    half-quantum points; a power of ten is none (values on both sides of it round to it)."""
    x = float(x)
    if x == 0.0 or not math.isfinite(x):
        return 0.5
    s = abs(_scaled(x, digits))
    frac = s - s.to_integral_value(rounding=decimal.ROUND_FLOOR)
    return float(abs(frac - decimal.Decimal("0.5")))


def round_tree(obj, digits: int = RESULT_DIGITS):
    """Every float in a nested dict / list rounded by :func:`round_sig` (other values unchanged)."""
    if isinstance(obj, dict):
        return {k: round_tree(v, digits) for k, v in obj.items()}
    if isinstance(obj, list):
        return [round_tree(v, digits) for v in obj]
    if isinstance(obj, float):
        return round_sig(obj, digits)
    return obj


def signless_zeros(obj):
    """Every -0.0 in a nested dict / list as 0.0."""
    if isinstance(obj, dict):
        return {k: signless_zeros(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [signless_zeros(v) for v in obj]
    if isinstance(obj, float) and obj == 0.0:
        return 0.0
    return obj
