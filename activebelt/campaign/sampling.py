"""From factors to samples: the full grid, random draws with a seed, or Saltelli's scheme (SALib).

A sample is a dict ``{factor name: value}`` over every factor of the spec (fixed ones included), in
the spec's order. For Sobol sampling a list factor is one variable over [0, n_levels) whose integer
part picks the level, and an integer range one over [min, max + 1): Saltelli's scheme needs
continuous inputs.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from activebelt.campaign.spec import Factor, round_value


def grid(factors: tuple[Factor, ...]) -> list[dict]:
    """Every combination of the factors' grid values (the last factor varies fastest)."""
    names = [f.name for f in factors]
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*(f.grid() for f in factors))]


def _fixed(f: Factor):
    return f.grid()[0]


def problem(factors: tuple[Factor, ...]) -> dict:
    """SALib's problem over the varying factors (bounds per the module docstring)."""
    varied = [f for f in factors if f.varies]
    bounds = []
    for f in varied:
        if not f.is_range:
            bounds.append([0.0, float(len(f.levels))])
        elif f.integer:
            bounds.append([float(f.lo), float(f.hi) + 1.0])
        else:
            bounds.append([float(f.lo), float(f.hi)])
    return {"num_vars": len(varied), "names": [f.name for f in varied], "bounds": bounds}


def _value(f: Factor, x: float):
    """The factor's value at the unit-scaled ``x`` of ``problem``'s bounds."""
    if not f.is_range:
        return f.levels[min(int(math.floor(x)), len(f.levels) - 1)]
    if f.integer:
        return min(int(math.floor(x)), int(f.hi))
    return round_value(x)


def _from_matrix(factors: tuple[Factor, ...], x: np.ndarray) -> list[dict]:
    varied = [f for f in factors if f.varies]
    out = []
    for row in x:
        values = {f.name: _value(f, v) for f, v in zip(varied, row, strict=True)}
        out.append({f.name: values[f.name] if f.varies else _fixed(f) for f in factors})
    return out


def random_draws(factors: tuple[Factor, ...], n: int, seed: int) -> list[dict]:
    """``n`` independent uniform draws over the ranges and levels (numpy's default generator)."""
    p = problem(factors)
    rng = np.random.default_rng(seed)
    lo, hi = (np.array([b[i] for b in p["bounds"]]) for i in (0, 1))
    x = lo + rng.random((n, p["num_vars"])) * (hi - lo) if p["num_vars"] else np.zeros((n, 0))
    return _from_matrix(factors, x)


def saltelli(factors: tuple[Factor, ...], n: int, seed: int) -> list[dict]:
    """Saltelli's scheme (SALib ``sample.sobol``, first and total order): n * (D + 2) samples."""
    from SALib.sample import sobol

    p = problem(factors)
    if p["num_vars"] == 0:
        raise ValueError("Sobol sampling needs at least one factor that varies")
    x = sobol.sample(p, n, calc_second_order=False, scramble=True, seed=seed)
    return _from_matrix(factors, x)


#: the most cases a campaign makes unless ``--max-cases`` allows more (each case's record, key and row
#: are held in memory: a million is some gigabytes)
MAX_CASES = 10**6


def levels_count(f: Factor) -> int:
    """How many values the full grid takes for ``f`` (without making them)."""
    if not f.is_range:
        return len(f.levels)
    if f.n_levels is None:
        return int(f.hi) - int(f.lo) + 1
    return f.n_levels


def case_count(spec) -> int:
    """The number of samples :func:`samples` would make (counted, not drawn)."""
    if spec.sampling == "grid":
        return math.prod(levels_count(f) for f in spec.factors)
    if spec.sampling == "random":
        return spec.samples
    return spec.samples * (sum(f.varies for f in spec.factors) + 2)


def check_case_count(n: int, max_cases: int | None, where: str) -> None:
    """InputError (one line) when ``n`` cases exceed ``max_cases`` (default :data:`MAX_CASES`):
    refused before any sample is drawn."""
    from rt.errors import InputError

    limit = MAX_CASES if max_cases is None else max_cases
    if n > limit:
        raise InputError(f"{where}: {n} cases, more than {limit} (raise the cap with --max-cases N)")


def samples(spec) -> list[dict]:
    """The samples of a checked spec, by its sampling."""
    if spec.sampling == "grid":
        return grid(spec.factors)
    if spec.sampling == "random":
        return random_draws(spec.factors, spec.samples, spec.seed)
    return saltelli(spec.factors, spec.samples, spec.seed)


def sobol_indices(factors: tuple[Factor, ...], y: np.ndarray, seed: int) -> dict | None:
    """First-order and total Sobol indices of output ``y`` (in Saltelli sample order), or None when an
    output is missing (failed case) or constant.

    Returns ``{factor: {"S1", "S1_conf", "ST", "ST_conf"}}``.
    """
    from SALib.analyze import sobol

    y = np.asarray(y, dtype=float)
    if not np.all(np.isfinite(y)) or np.ptp(y) == 0.0:
        return None
    p = problem(factors)
    r = sobol.analyze(p, y, calc_second_order=False, seed=seed, print_to_console=False)
    return {
        name: {k: float(r[k][i]) for k in ("S1", "S1_conf", "ST", "ST_conf")}
        for i, name in enumerate(p["names"])
    }
