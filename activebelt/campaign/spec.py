"""The campaign file (TOML): its factors, sampling, runs and report, read and checked in one place.

A factor is a scalar (fixed for every case), a list of levels, or a range table
``{ min = .., max = .., levels = .. }`` (``levels`` evenly spaced values for the full grid; random and
Sobol sampling draw from [min, max]; an integer range without ``levels`` means every integer of it).
The factors a case can have (``FACTOR_DOC``) map onto the options of ``activebelt simulate`` (or of
``activebelt sil`` with ``runner = "sil"``, of ``activebelt bound`` with ``runner = "bound"``, whose
``[bound]`` table holds the search's settings); plant parameters are the flattened names
``--plant-param`` takes, under ``[factors.plant]``, with values in SI units or ``"xFACTOR"`` strings
(relative to the nominal value). ``design`` is ``"one"`` (the firmware's one design, made once per
campaign), ``"per-pulse"`` (clairvoyant) or a design.json path. ``examples/campaign_small.toml``
documents every key, docs/CAMPAIGNS.md is the reference.

Every problem is an :class:`rt.errors.InputError` with one line naming the file, found before any
case runs: unknown tables, keys or factors, an empty range or list, a pulse, restraint or plant change
that ``simulate`` would refuse.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field

from activebelt.bound_run import KNOT_S, MAX_EVALS, OBJECTIVES, SEARCHES, STARTS
from rt.errors import InputError
from sim.model.occupants import DUMMY_BODIES

SAMPLINGS = ("grid", "random", "sobol")
MODELS = ("nonlinear", "linear")
#: what runs each case: ``activebelt simulate``, ``activebelt sil --bus virtual`` (lock-step) or
#: ``activebelt bound`` (the force bound of the case's pulse, occupant and plant: minutes a case)
RUNNERS = ("simulate", "sil", "bound")
#: a bound campaign's search (its ``[bound]`` table, each key as ``activebelt bound`` takes it): the
#: yardstick of the goal table by default, the CTI bound from the firmware's own detection tick
BOUND_DEFAULTS = {"objective": "cti", "start": "firmware", "max_evals": MAX_EVALS, "knot_s": KNOT_S,
                  "search": "ideal"}
#: ``design = "one"``: the firmware's one design, made once per campaign (per actuator level and
#: occupant) into the campaign folder; ``"per-pulse"``: each controlled case designs for its own
#: pulse (clairvoyant)
DESIGN_ONE, DESIGN_PER_PULSE = "one", "per-pulse"
FACTOR_DOC = {
    "pulse": "full pulse specs (built-in name, shape:dv_kph=..,duration_ms=.., file); excludes shape/dv_kph/"
    "duration_ms",
    "shape": "parametric pulse shape (sim.crash.pulse_shapes.PARAMETRIC_SHAPES)",
    "dv_kph": "pulse delta-v, km/h",
    "duration_ms": "pulse duration, ms",
    "seed": "sensor-noise seed (integer >= 0)",
    "restraint": "restraint spec as --restraint takes it",
    "actuator": "actuator kind as --actuator takes it (controlled cases)",
    "precrash": "pre-crash sensor as --precrash takes it: off | on[:scale=..,sigma_mps=..,...] "
    "(controlled cases)",
    "occupant": "the Hybrid III occupant as --occupant takes it: h3-05f | h3-50m | h3-95m",
    "occupant_mass": "factor on the mass of every dummy body of the occupant (x0.9..1.1: a lighter or "
    "heavier occupant of its size)",
    "plant": 'table: flattened plant parameter -> value (SI) or "xFACTOR", as --plant-param takes',
}
NUMERIC = {"dv_kph", "duration_ms", "seed", "occupant_mass"}
STRINGS = {"pulse", "shape", "restraint", "actuator", "precrash", "occupant"}
#: the factors a sil case cannot take (activebelt sil runs the nominal plant, controlled)
NOT_SIL = ("occupant_mass", "plant.")
_TABLES = {"campaign", "factors", "report", "sensitivity", "bound"}
_CAMPAIGN_KEYS = {"name", "sampling", "samples", "seed", "model", "design", "keep", "runner"}
_REPORT_KEYS = {"excursion_limit_m", "baseline", "compare", "worst"}
DEFAULT_SEED = 1


@dataclass(frozen=True)
class Factor:
    """One factor: ``name`` (``plant.NAME`` for a plant parameter) and its levels or range.

    ``levels`` is the tuple of values for a list or scalar; a range has ``lo``/``hi`` and ``n_levels``
    (None: every integer of an integer range). ``relative`` marks a plant factor given as xFACTOR.
    """

    name: str
    levels: tuple = ()
    lo: float | None = None
    hi: float | None = None
    n_levels: int | None = None
    integer: bool = False
    relative: bool = False

    @property
    def is_range(self) -> bool:
        return self.lo is not None

    @property
    def varies(self) -> bool:
        return self.is_range or len(self.levels) > 1

    def grid(self) -> list:
        """The values of the full grid."""
        if not self.is_range:
            return list(self.levels)
        if self.n_levels is None:
            return list(range(int(self.lo), int(self.hi) + 1))
        if self.n_levels == 1:
            return [self.lo]
        step = (self.hi - self.lo) / (self.n_levels - 1)
        return [round_value(self.lo + i * step) for i in range(self.n_levels)]


@dataclass(frozen=True)
class Spec:
    """A checked campaign file."""

    path: str
    raw: dict
    factors: tuple[Factor, ...]
    sampling: str = "grid"
    samples: int | None = None
    seed: int = DEFAULT_SEED
    model: str = "nonlinear"
    #: DESIGN_ONE, DESIGN_PER_PULSE or the absolute path of a design.json for every controlled case
    design: str = DESIGN_ONE
    runner: str = "simulate"
    keep: tuple[str, ...] = ()
    report: dict = field(default_factory=dict)
    name: str = "campaign"
    #: ``runner = "bound"``: the search's settings (:data:`BOUND_DEFAULTS` and the ``[bound]`` table)
    bound: dict = field(default_factory=dict)

    @property
    def sha256(self) -> str:
        """Hash of the parsed spec (comments and layout do not change it)."""
        return hashlib.sha256(canonical_json(self.raw).encode()).hexdigest()

    def factor(self, name: str) -> Factor | None:
        return next((f for f in self.factors if f.name == name), None)


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def round_value(v: float) -> float:
    """A sampled value rounded to 10 significant digits: what a case records is what its argv says."""
    return float(f"{v:.10g}")


def _where(path: str) -> str:
    return f"campaign file {path}"


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputError(f"{where}: {v!r} is not a finite number")
    return v


def _plant_value(v, where: str) -> tuple[float, bool]:
    """(value, relative) of a plant value: a number (SI) or an ``"xFACTOR"`` string."""
    if isinstance(v, str):
        t = v.strip()
        if t[:1] in ("x", "X"):
            try:
                return _number(float(t[1:]), where), True
            except ValueError:
                pass
        raise InputError(f'{where}: {v!r} is not a number or "xFACTOR"')
    return _number(v, where), False


def parse_factor(name: str, value, where: str, plant: bool = False) -> Factor:
    """One factor from its TOML value (scalar, list or range table)."""
    w = f"{where}: factor {name!r}"
    kind_numeric = plant or name in NUMERIC
    integer = name == "seed"

    def one(v):
        if plant:
            return _plant_value(v, w)
        if kind_numeric:
            x = _number(v, w)
            if integer and (not isinstance(x, int) or x < 0):
                raise InputError(f"{w}: a seed is an integer >= 0, not {v!r}")
            return x, False
        if not isinstance(v, str) or not v.strip():
            raise InputError(f"{w}: {v!r} is not a non-empty string")
        return v.strip(), False

    if isinstance(value, dict):
        if not kind_numeric:
            raise InputError(f"{w}: a range needs a numeric factor; give a list of levels")
        extra = set(value) - {"min", "max", "levels"}
        if extra or "min" not in value or "max" not in value:
            raise InputError(
                f"{w}: a range is {{ min = .., max = .., levels = .. }}"
                + (f" (unknown key {sorted(extra)[0]!r})" if extra else "")
            )
        (lo, rel_lo), (hi, rel_hi) = one(value["min"]), one(value["max"])
        if rel_lo != rel_hi:
            raise InputError(f"{w}: min and max must both be values or both be xFACTOR")
        if not lo < hi:
            raise InputError(f"{w}: empty range (min {value['min']!r} must be below max {value['max']!r})")
        n = value.get("levels")
        if n is None:
            if not (isinstance(lo, int) and isinstance(hi, int)):
                raise InputError(f"{w}: a range of non-integers needs levels = N (N >= 2)")
            return Factor(name, lo=lo, hi=hi, integer=True, relative=rel_lo)
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise InputError(f"{w}: levels must be an integer >= 2, not {n!r} (a fixed value is a scalar)")
        if integer:
            raise InputError(f"{w}: a seed range is {{ min = .., max = .. }} (every integer of it)")
        return Factor(name, lo=float(lo), hi=float(hi), n_levels=n, relative=rel_lo)
    values = value if isinstance(value, list) else [value]
    if not values:
        raise InputError(f"{w}: empty list of levels")
    parsed = [one(v) for v in values]
    rels = {r for _, r in parsed}
    if len(rels) > 1:
        raise InputError(f"{w}: levels must all be values or all be xFACTOR")
    levels = tuple(v for v, _ in parsed)
    if len(set(levels)) != len(levels):
        raise InputError(f"{w}: a level is repeated")
    return Factor(name, levels=levels, integer=integer, relative=rels.pop())


def _check_keys(table: dict, known: set[str], where: str) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")


def parse_factors(table, where: str) -> tuple[Factor, ...]:
    """The ``[factors]`` table: plain factors, then ``plant.NAME`` ones, in file order."""
    if not isinstance(table, dict):
        raise InputError(f"{where}: [factors] must be a table")
    out = []
    for name, value in table.items():
        if name == "plant":
            if not isinstance(value, dict):
                raise InputError(f"{where}: [factors.plant] must be a table of plant parameters")
            out += [parse_factor(f"plant.{k}", v, where, plant=True) for k, v in value.items()]
        elif name in FACTOR_DOC:
            out.append(parse_factor(name, value, where))
        else:
            raise InputError(
                f"{where}: unknown factor {name!r} (known: {', '.join(FACTOR_DOC)}; plant "
                f"parameters go under [factors.plant])"
            )
    names = {f.name for f in out}
    if "pulse" in names and names & {"shape", "dv_kph", "duration_ms"}:
        raise InputError(f"{where}: give either factor 'pulse' or 'shape', 'dv_kph' and 'duration_ms'")
    if "pulse" not in names and not {"shape", "dv_kph", "duration_ms"} <= names:
        raise InputError(
            f"{where}: the pulse needs factor 'pulse' or all of 'shape', 'dv_kph', 'duration_ms'"
        )
    mass = "plant.{}_mass_kg"
    if "occupant_mass" in names and names & {mass.format(b) for b in DUMMY_BODIES}:
        raise InputError(
            f"{where}: 'occupant_mass' already scales every dummy body mass; do not vary one too"
        )
    return tuple(out)


def _positive_int(v, where: str, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise InputError(f"{where}: {what} must be an integer >= 1, not {v!r}")
    return v


def _design_path(v, path: str, where: str) -> str:
    if v is None or v in (DESIGN_ONE, DESIGN_PER_PULSE):
        return DESIGN_ONE if v is None else v
    if not isinstance(v, str) or not v.strip():
        raise InputError(f'{where}: design must be "one", "per-pulse" or a design.json path')
    p = v if os.path.isabs(v) else os.path.join(os.path.dirname(os.path.abspath(path)), v)
    if not os.path.isfile(p):
        raise InputError(
            f"{where}: design file {v!r} does not exist (paths are relative to the campaign file)"
        )
    return os.path.abspath(p)


def _check_sil(factors: tuple[Factor, ...], model: str, where: str) -> None:
    """What ``runner = "sil"`` refuses: a varied plant, a restraint other than controlled, the linear
    model (``activebelt sil`` runs the controlled belt on the nominal nonlinear plant)."""
    if model != "nonlinear":
        raise InputError(f'{where}: runner "sil" runs the nonlinear plant only (model = {model!r})')
    for f in factors:
        if f.name.startswith(NOT_SIL):
            raise InputError(
                f'{where}: runner "sil": factor {f.name!r} needs --plant-param, which activebelt sil '
                f'does not take (use runner = "simulate")'
            )
        if f.name == "restraint" and any(not is_controlled(str(v)) for v in f.levels):
            raise InputError(
                f'{where}: runner "sil" runs the controlled belt only (restraint = "controlled")'
            )


def _bound_settings(raw: dict, runner: str, design, model: str, factors: tuple[Factor, ...],
                    where: str) -> dict:
    """The ``[bound]`` table of ``runner = "bound"`` over :data:`BOUND_DEFAULTS`, and what that
    runner refuses: the linear model, a design other than the one design (the bound makes the
    occupant's own, as the controlled cases have it), and the factors a searched force history has
    no use for (a restraint, a pre-crash sensor, a sensor-noise seed)."""
    table = raw.get("bound")
    if runner != "bound":
        if table is not None:
            raise InputError(f'{where}: [bound] applies to runner = "bound" only')
        return {}
    if not isinstance(table if table is not None else {}, dict):
        raise InputError(f"{where}: [bound] must be a table")
    table = table or {}
    _check_keys(table, set(BOUND_DEFAULTS), f"{where}: [bound]")
    out = {**BOUND_DEFAULTS, **table}
    for key, allowed in (("objective", OBJECTIVES), ("start", STARTS), ("search", SEARCHES)):
        if out[key] not in allowed:
            raise InputError(f"{where}: [bound] {key} {out[key]!r} is not one of {', '.join(allowed)}")
    _positive_int(out["max_evals"], where, "[bound] max_evals")
    out["knot_s"] = _number(out["knot_s"], f"{where}: [bound] knot_s")
    if model != "nonlinear":
        raise InputError(f'{where}: runner "bound" searches on the nonlinear plant only (model = {model!r})')
    if design not in (None, DESIGN_ONE):
        raise InputError(f'{where}: runner "bound" warm-starts from the occupant\'s one design, which it '
                         f'makes itself: leave design out (or "one")')
    for f in factors:
        if f.name in ("restraint", "precrash", "seed"):
            raise InputError(f'{where}: runner "bound" searches the belt force itself: factor {f.name!r} '
                             f"does not apply")
    return out


def pulse_file(text: str, spec_dir: str) -> str:
    """A pulse level as the run takes it: a file path relative to the campaign file's folder made
    absolute (as a ``design`` path is), a built-in name or a parametric spec as it is. A relative
    path is one that exists there, or that looks like a file (a ``/`` or a ``.csv`` suffix)."""
    from sim.crash.pulses import (
        BUILTIN_PULSES,
        EVALUATION_PULSES,
        HELD_OUT_PULSES,
        MISUSE_PULSES,
        PARAMETRIC_SHAPES,
    )

    head = text.split(":", 1)[0].strip().lower()
    catalogue = text in EVALUATION_PULSES or text in HELD_OUT_PULSES or text in MISUSE_PULSES
    if (text in BUILTIN_PULSES or catalogue
            or (":" in text and head in PARAMETRIC_SHAPES) or os.path.isabs(text)):
        return text
    there = os.path.join(spec_dir, text)
    looks_like_file = "/" in text or os.sep in text or text.lower().endswith(".csv")
    return os.path.abspath(there) if os.path.exists(there) or looks_like_file else text


def restraint_file(text: str, spec_dir: str) -> str:
    """A restraint level with the force file of ``open-loop:FILE.csv`` made absolute from the
    campaign file's folder."""
    kind, sep, rest = text.partition(":")
    if kind.strip().lower() != "open-loop" or not sep or not rest.strip() or os.path.isabs(rest.strip()):
        return text
    return f"{kind}:{os.path.abspath(os.path.join(spec_dir, rest.strip()))}"


def _files_resolved(f: Factor, spec_dir: str) -> Factor:
    """``f`` with the file paths among its levels resolved from the campaign file's folder."""
    from dataclasses import replace

    resolve = {"pulse": pulse_file, "restraint": restraint_file}.get(f.name)
    if resolve is None:
        return f
    return replace(f, levels=tuple(resolve(v, spec_dir) for v in f.levels))


def is_controlled(restraint: str) -> bool:
    return restraint.strip().lower() == "controlled"


def load_spec(path: str, allowed_tables: set[str] | None = None, plain_factors: bool = True) -> Spec:
    """Read and check the campaign file ``path`` (the factors' values are checked by ``check_cases``).

    ``allowed_tables`` and ``plain_factors=False`` are for ``sensitivity``, which reads its own
    ``[sensitivity]`` and ``[factors]`` tables."""
    from rt.files import read_toml

    raw = read_toml(path, "campaign file")
    where = _where(path)
    _check_keys(raw, allowed_tables or (_TABLES - {"sensitivity"}), where)
    c = raw.get("campaign", {})
    if not isinstance(c, dict):
        raise InputError(f"{where}: [campaign] must be a table")
    _check_keys(c, _CAMPAIGN_KEYS, f"{where}: [campaign]")
    sampling = c.get("sampling", "grid")
    if sampling not in SAMPLINGS:
        raise InputError(f"{where}: sampling {sampling!r} is not one of {', '.join(SAMPLINGS)}")
    samples = c.get("samples")
    if sampling != "grid":
        samples = _positive_int(samples, where, f"samples (for sampling = {sampling!r})")
        if sampling == "sobol" and samples & (samples - 1):
            raise InputError(
                f"{where}: samples for sobol must be a power of 2 (Saltelli's scheme), not {samples}"
            )
    elif samples is not None:
        raise InputError(f"{where}: samples applies to random and sobol sampling only")
    seed = c.get("seed", DEFAULT_SEED)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"{where}: seed must be an integer >= 0, not {seed!r}")
    model = c.get("model", "nonlinear")
    if model not in MODELS:
        raise InputError(f"{where}: model {model!r} is not one of {', '.join(MODELS)}")
    keep = c.get("keep", [])
    if not isinstance(keep, list) or not all(isinstance(k, str) and k for k in keep):
        raise InputError(f"{where}: keep must be a list of summary.json keys")
    name = c.get("name", os.path.splitext(os.path.basename(path))[0])
    if not isinstance(name, str):
        raise InputError(f"{where}: name must be a string")
    report = raw.get("report", {})
    if not isinstance(report, dict):
        raise InputError(f"{where}: [report] must be a table")
    _check_keys(report, _REPORT_KEYS, f"{where}: [report]")
    if "excursion_limit_m" in report and report["excursion_limit_m"] != "occupant":
        lim = _number(report["excursion_limit_m"], f"{where}: [report] excursion_limit_m")
        if lim <= 0:
            raise InputError(f'{where}: [report] excursion_limit_m must be > 0 or "occupant" (each '
                             "case's occupant's space)")
    if "worst" in report:
        _positive_int(report["worst"], where, "[report] worst")
    runner = c.get("runner", "simulate")
    if runner not in RUNNERS:
        raise InputError(f"{where}: runner {runner!r} is not one of {', '.join(RUNNERS)}")
    factors = parse_factors(raw.get("factors", {}), where) if plain_factors else ()
    spec_dir = os.path.dirname(os.path.abspath(path))
    factors = tuple(_files_resolved(f, spec_dir) for f in factors)
    if "baseline" in report and isinstance(report["baseline"], str):
        report = {**report, "baseline": restraint_file(report["baseline"].strip(), spec_dir)}
    if sampling == "sobol" and plain_factors and not any(f.varies for f in factors):
        raise InputError(f"{where}: sampling = \"sobol\" needs at least one factor that varies")
    if runner == "sil":
        _check_sil(factors, model, where)
    bound = _bound_settings(raw, runner, c.get("design"), model, factors, where)
    return Spec(
        path=os.path.abspath(path),
        raw=raw,
        factors=factors,
        sampling=sampling,
        samples=samples,
        seed=seed,
        model=model,
        design=_design_path(c.get("design"), path, where),
        runner=runner,
        keep=tuple(keep),
        report=report,
        name=name,
        bound=bound,
    )
