"""``activebelt sensitivity``: the paper's sensitivity analysis (its section 4) on the design model.

Open-loop runs: the belt force is a fixed history (``open-loop:FILE.csv``) and the vehicle
acceleration a fixed pulse, so a changed plant parameter shows in the outputs without a controller
smoothing it out. Each perturbed run is compared with the nominal run by the error signals
``e_chest = a_chest - a_chest_nominal`` (m/s^2) and ``e_belt = x_belt - x_belt_nominal`` (mm) over the
whole time grid, with two criteria each: the infinity norm ``max |e(t_i)|`` and the RMSE
``sqrt(sum |e(t_i)|^2 / n)``. The paper's bounds (default): 20 and 10 m/s^2 for e_chest, 10 and 5 mm
for e_belt. Factors are varied one at a time over their levels (``oat``) and together by Saltelli's
scheme for first-order and total Sobol indices of each criterion (``sobol``, SALib).

The spec (``examples/sensitivity.toml`` documents it)::

    [sensitivity]
    pulse = "fw50"
    force = "passive:load_limit_kn=4,pretensioner_mm=100"  # a restraint whose nominal belt force is
                                                            # replayed, or a CSV file time_s,f_belt_n
    methods = ["oat", "sobol"]
    samples = 8                                             # Saltelli base sample (power of 2)
    [factors]                                               # plant parameters, as --plant-param
    rib_k_npm = { min = "x0.5", max = "x2", levels = 5 }

Writes, besides the campaign's results.parquet and campaign.json: ``force.csv`` (the history
replayed), ``sensitivity.json``, ``table.md`` (like the paper's Table 1) and ``fig6.png`` (RMSE of
e_chest and e_belt against each factor's level, like its Fig. 6).
"""

from __future__ import annotations

import functools
import json
import math
import os
from pathlib import Path

import numpy as np

from activebelt.campaign import sampling
from activebelt.campaign.cases import Case, argv_of, case_key, check_cases, code_version, make_cases
from activebelt.campaign.command import execute
from activebelt.campaign.options import check_where
from activebelt.campaign.report import sobol_table
from activebelt.campaign.runner import record_of, run_case
from activebelt.campaign.spec import (
    MODELS,
    Factor,
    Spec,
    load_spec,
    parse_factor,
    pulse_file,
    round_value,
)
from activebelt.campaign.store import Store, write_atomic
from rt.errors import InputError

CRITERIA = ("e_chest_inf_mps2", "e_chest_rmse_mps2", "e_belt_inf_mm", "e_belt_rmse_mm")
PAPER_BOUNDS = {
    "e_chest_inf_mps2": 20.0,
    "e_chest_rmse_mps2": 10.0,
    "e_belt_inf_mm": 10.0,
    "e_belt_rmse_mm": 5.0,
}
METHODS = ("oat", "sobol")
_KEYS = {"name", "pulse", "force", "model", "methods", "samples", "seed", "bounds"}


def error_criteria(nominal_trace: str, out_dir: str) -> dict:
    """The four criteria of the run in ``out_dir`` against the nominal trace (a worker's post step)."""
    from sim.crash.trace import read_trace_csv

    nom, run = read_trace_csv(nominal_trace), read_trace_csv(Path(out_dir) / "trace.csv")
    if nom["time_s"].shape != run["time_s"].shape:
        raise InputError("the run and the nominal run have different time grids")
    e_chest = run["a_chest_mps2"] - nom["a_chest_mps2"]
    e_belt_mm = (run["x_belt_m"] - nom["x_belt_m"]) * 1e3
    return {
        "e_chest_inf_mps2": float(np.max(np.abs(e_chest))),
        "e_chest_rmse_mps2": float(np.sqrt(np.mean(e_chest**2))),
        "e_belt_inf_mm": float(np.max(np.abs(e_belt_mm))),
        "e_belt_rmse_mm": float(np.sqrt(np.mean(e_belt_mm**2))),
    }


def within(criteria: dict, bounds: dict) -> bool:
    return all(criteria.get(k) is not None and criteria[k] <= bounds[k] for k in CRITERIA)


def load(path: str) -> tuple[Spec, dict]:
    """(the campaign-like Spec of the runs, the [sensitivity] settings) of a sensitivity file."""
    base = load_spec(path, allowed_tables={"sensitivity", "factors"}, plain_factors=False)
    where = f"sensitivity file {path}"
    s = base.raw.get("sensitivity")
    if not isinstance(s, dict):
        raise InputError(f"{where}: needs a [sensitivity] table (pulse, force, methods ...)")
    unknown = sorted(set(s) - _KEYS)
    if unknown:
        raise InputError(
            f"{where}: [sensitivity]: unknown key {unknown[0]!r} (known: {', '.join(sorted(_KEYS))})"
        )
    for k in ("pulse", "force"):
        if not isinstance(s.get(k), str) or not s[k].strip():
            raise InputError(f'{where}: [sensitivity] needs {k} = "..."')
    methods = s.get("methods", ["oat"])
    if not isinstance(methods, list) or not methods or not set(methods) <= set(METHODS):
        raise InputError(f"{where}: methods must be a non-empty list of {', '.join(METHODS)}")
    model = s.get("model", "nonlinear")
    if model not in MODELS:
        raise InputError(f"{where}: model {model!r} is not one of {', '.join(MODELS)}")
    samples = s.get("samples")
    if "sobol" in methods and (
        isinstance(samples, bool) or not isinstance(samples, int) or samples < 1 or samples & (samples - 1)
    ):
        raise InputError(f"{where}: methods with sobol need samples = N, a power of 2 (Saltelli's scheme)")
    seed = s.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"{where}: seed must be an integer >= 0")
    bounds = dict(PAPER_BOUNDS)
    b = s.get("bounds", {})
    if not isinstance(b, dict) or set(b) - set(PAPER_BOUNDS):
        raise InputError(f"{where}: bounds is a table of {', '.join(PAPER_BOUNDS)}")
    for k, v in b.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
            raise InputError(f"{where}: bound {k} must be a number > 0")
        bounds[k] = float(v)
    table = base.raw.get("factors")
    if not isinstance(table, dict) or not table:
        raise InputError(f"{where}: needs a [factors] table of plant parameters (as --plant-param takes)")
    factors = tuple(parse_factor(f"plant.{k}", v, where, plant=True) for k, v in table.items())
    fixed = [f.name for f in factors if not f.varies]
    if fixed:
        raise InputError(f"{where}: factor {fixed[0][6:]!r} has one value; give a range or levels")
    force = s["force"].strip()
    pulse = pulse_file(s["pulse"].strip(), os.path.dirname(base.path))
    if force.lower().endswith(".csv"):
        force = force if os.path.isabs(force) else os.path.join(os.path.dirname(base.path), force)
        force = os.path.abspath(force)
    settings = {"pulse": pulse, "force": force, "methods": list(methods), "bounds": bounds}
    spec = Spec(
        path=base.path,
        raw=base.raw,
        factors=factors,
        sampling="sobol" if "sobol" in methods else "grid",
        samples=samples,
        seed=seed,
        model=model,
        name=s.get("name", base.name),
    )
    return spec, settings


def _run_here(inputs: dict, store: Store, spec: Spec) -> dict:
    """One ``simulate`` case run in this process (the force source and the nominal run, which the
    others need)."""
    argv = argv_of("simulate", inputs)
    case = Case(index=-1, factors={}, run="simulate", inputs=inputs, key=case_key(argv, code_version()))
    rec = store.get(case.key)
    if rec is None:
        rec = record_of(case, run_case(case.run, case.inputs, store.run_dir(case.key)), code_version())
        store.put(rec)
    if rec["status"] != "ok":
        raise InputError(f"the run {' '.join(argv)} failed: {rec['error']}")
    return rec


def _force_file(settings: dict, spec: Spec, store: Store) -> str:
    """The belt-force history to replay: the given CSV, or force.csv from a nominal run of ``force``."""
    from sim.crash.restraint import parse_restraint
    from sim.crash.trace import read_trace_csv

    if settings["force"].lower().endswith(".csv"):
        parse_restraint(f"open-loop:{settings['force']}")  # a bad file: one line, before any run
        return settings["force"]
    rec = _run_here({"pulse": settings["pulse"], "restraint": settings["force"], "model": spec.model}, store,
                    spec)
    tr = read_trace_csv(Path(store.run_dir(rec["key"])) / "trace.csv")
    text = "time_s,f_belt_n\n" + "".join(
        f"{t:.10g},{f:.10g}\n" for t, f in zip(tr["time_s"], tr["f_belt_n"], strict=True)
    )
    path = store.root / "force.csv"
    if not path.is_file() or path.read_text() != text:
        write_atomic(path, text)
    return str(path)


def oat_samples(factors: tuple[Factor, ...]) -> list[dict]:
    """Each factor over its grid levels, the others nominal (absent)."""
    return [{"method": "oat", f.name: v} for f in factors for v in f.grid()]


def _relative_level(f: Factor, v: float, nominal: dict) -> float:
    """A level as a factor on the nominal value (for the plot's common axis)."""
    if f.relative:
        return float(v)
    nom = nominal[f.name[6:]]
    return float(v) / nom if nom else math.nan


def write_table(path: Path, oat: list[dict], bounds: dict, sobol: dict | None) -> None:
    """table.md: per factor the largest criteria over its levels (like the paper's Table 1), each level."""
    head = (
        "| factor | levels | e_chest inf (m/s^2) | e_chest RMSE (m/s^2) | e_belt inf (mm) | e_belt RMSE (mm) "
        "| within bounds |"
    )
    sep = "| --- | --- | --- | --- | --- | --- | --- |"
    lines = [
        "# Sensitivity of a_chest and x_belt (open loop, against the nominal run)",
        "",
        "Bounds: " + ", ".join(f"{k} <= {v:g}" for k, v in bounds.items()) + ".",
        "",
        "## Largest error over each factor's levels",
        "",
        head,
        sep,
    ]
    by_factor: dict[str, list[dict]] = {}
    for r in oat:
        by_factor.setdefault(r["factor"], []).append(r)
    for name, rs in by_factor.items():
        ok = [r for r in rs if r["criteria"]]
        worst = {k: max(r["criteria"][k] for r in ok) for k in CRITERIA} if ok else {}
        cells = " | ".join(f"{worst[k]:.3g}" if worst else "failed" for k in CRITERIA)
        lines.append(f"| {name} | {len(rs)} | {cells} | {'yes' if ok and within(worst, bounds) else 'no'} |")
    lines += ["", "## Each level", "", head.replace("| levels |", "| level |"), sep]
    for r in oat:
        c = r["criteria"]
        cells = " | ".join(f"{c[k]:.3g}" for k in CRITERIA) if c else "failed: " + str(r["error"]) + " | | |"
        lines.append(
            f"| {r['factor']} | {r['level']} | {cells} | {'yes' if c and within(c, bounds) else 'no'} |"
        )
    if sobol:
        lines += [""] + sobol_table(sobol, "criterion", "a run failed or the criterion is constant")
    write_atomic(path, "\n".join(lines) + "\n")


def plot_fig6(path: Path, oat: list[dict], bounds: dict) -> None:
    """RMSE of e_chest and e_belt against each factor's level (as a factor on its nominal value)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    names = list(dict.fromkeys(r["factor"] for r in oat))
    for ax, key, label in (
        (axes[0], "e_chest_rmse_mps2", "RMSE of e_chest (m/s^2)"),
        (axes[1], "e_belt_rmse_mm", "RMSE of e_belt (mm)"),
    ):
        for name in names:
            pts = sorted(
                (r["relative_level"], r["criteria"][key])
                for r in oat
                if r["factor"] == name and r["criteria"]
            )
            if pts:
                ax.plot(*zip(*pts, strict=True), "o-", label=name)
        ax.axhline(bounds[key], color="k", ls="--", lw=1, label="bound")
        ax.set_xlabel("level (x nominal)")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(f".tmp-{path.name}")
    fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    tmp.replace(path)


def run(args) -> int:
    """The ``sensitivity`` subcommand."""
    from sim.crash.pulses import parse_pulse
    from sim.model.params import load_params

    spec, settings = load(args.spec)
    where = f"sensitivity file {spec.path}"
    check_where(args)  # --out, --workers / --scheduler: before the nominal runs, which are work
    n_oat = sum(sampling.levels_count(f) for f in spec.factors) if "oat" in settings["methods"] else 0
    n_sobol = spec.samples * (len(spec.factors) + 2) if "sobol" in settings["methods"] else 0
    sampling.check_case_count(n_oat + n_sobol + 2, args.max_cases, where)  # + the two nominal runs
    parse_pulse(settings["pulse"])
    # every factor's values, alone on the nominal plant, and the force source through the run's own
    # check (activebelt.api.run_spec), before any run
    force_text = (f"open-loop:{settings['force']}" if settings["force"].lower().endswith(".csv")
                  else settings["force"])
    check_cases(make_cases(spec, [{"pulse": settings["pulse"], "restraint": force_text}]), spec)
    store = Store(args.out)
    store.check_writable()
    force = _force_file(settings, spec, store)
    common = {"pulse": settings["pulse"], "restraint": f"open-loop:{force}"}
    nominal = _run_here({**common, "model": spec.model}, store, spec)
    nominal_trace = str(Path(store.run_dir(nominal["key"])) / "trace.csv")
    samples = (
        [{"method": "oat", **common, **s} for s in oat_samples(spec.factors)]
        if "oat" in settings["methods"]
        else []
    )
    if "sobol" in settings["methods"]:
        samples += [
            {"method": "sobol", **common, **s}
            for s in sampling.saltelli(spec.factors, spec.samples, spec.seed)
        ]
    cases = make_cases(spec, samples)
    check_cases(cases, spec)
    outcome = execute(
        spec,
        cases,
        store,
        workers=args.workers,
        scheduler=args.scheduler,
        limit=args.limit,
        retry_failed=args.retry_failed,
        post=functools.partial(error_criteria, nominal_trace),
        kind="sensitivity",
        quiet=args.quiet,
    )
    nominal_values = load_params().as_dict()
    factor_of = {f.name: f for f in spec.factors}
    oat = []
    for r in outcome.rows[:n_oat]:
        name = next(
            k[len("factor.") :] for k, v in r.items() if k.startswith("factor.plant.") and v is not None
        )
        level = r[f"factor.{name}"]
        crit = {k: r[k] for k in CRITERIA} if r["status"] == "ok" else None
        oat.append(
            {
                "factor": name[6:],
                "level": f"x{level:g}" if factor_of[name].relative else level,
                "relative_level": round_value(_relative_level(factor_of[name], level, nominal_values)),
                "criteria": crit,
                "within_bounds": bool(crit and within(crit, settings["bounds"])),
                "status": r["status"],
                "error": r["error"],
                "key": r["key"],
            }
        )
    sobol = None
    if "sobol" in settings["methods"] and outcome.meta["complete"]:
        sob_rows = outcome.rows[n_oat:]
        sobol = {
            k: sampling.sobol_indices(spec.factors, [r.get(k) for r in sob_rows], spec.seed) for k in CRITERIA
        }
        sobol = {k: (None if v is None else {f[6:]: s for f, s in v.items()}) for k, v in sobol.items()}
    result = {
        "pulse": settings["pulse"],
        "force": settings["force"],
        "force_file": force,
        "model": spec.model,
        "bounds": settings["bounds"],
        "nominal_key": nominal["key"],
        "methods": settings["methods"],
        "oat": oat,
        "sobol": sobol,
        "sobol_samples": spec.samples if sobol is not None else None,
        "counts": outcome.meta["counts"],
        "complete": outcome.meta["complete"],
        "code_version": outcome.meta["code_version"],
    }
    write_atomic(store.root / "sensitivity.json", json.dumps(result, indent=2, sort_keys=True) + "\n")
    write_table(store.root / "table.md", oat, settings["bounds"], sobol)
    plot_fig6(store.root / "fig6.png", oat, settings["bounds"])
    print(
        json.dumps(
            {
                "out": str(store.root),
                **outcome.meta["counts"],
                "within_bounds": sum(r["within_bounds"] for r in oat),
                "oat_runs": len(oat),
            }
        )
    )
    return 0
