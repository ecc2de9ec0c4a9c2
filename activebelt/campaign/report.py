"""report.md and <name>-histograms.png of a campaign: figures over the cases, the criteria, the worst
cases. The plot is named after the campaign so that report.md and its plot can be copied side by side
into a folder of results (docs/results/) and the report's link still holds.

The criteria of ``[report]`` in the spec: ``excursion_limit_m`` (a case meets it when
``chest_excursion_max_m`` is at most the limit) and ``baseline`` (a restraint level of the factor
``restraint``: every other case is compared, on ``compare`` (default ``chest_a3ms_g``, lower is
better), with the baseline case of the same other factors; the sensor-noise seed is ignored in the
match when no baseline has the same seed, a passive belt having no sensors).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from activebelt.bound_run import DEVICE_KEYS
from activebelt.campaign.results import FACTOR_PREFIX

HIST_KEYS = (
    ("chest_a3ms_g", "chest a3ms (g)"),
    ("cti", "CTI (-)"),
    ("chest_excursion_max_m", "chest excursion max (m)"),
)
STAT_KEYS = (
    "peak_chest_accel_g",
    "chest_a3ms_g",
    "cti",
    "chest_deflection_max_mm",
    "chest_excursion_max_m",
    "belt_force_max_n",
)
DEFAULT_WORST = 5
#: what a summary.json holds besides the injury and actuator figures (``activebelt.reporting``: the
#: run's meta data and the pulse's; a controlled run's firmware; a SIL run's bus and nodes)
RUN_KEYS = frozenset({
    "actuator", "complete", "controller_impl", "design_hash", "design_kind", "feedback", "model",
    "plant_changes", "precrash", "pulse", "pulse_description", "ref_source", "restraint", "secoc_key",
    "actuator_commands_rx", "bus", "bus_stats", "controller", "fault_counters", "faults_spec", "frames",
    "mode", "plant_clamped_encodes", "plant_failed_at_tick", "rejected_frames", "step_time_core",
    "step_time_cycle", "step_time_receive", "step_time_send", "step_time_plant", "plant_impl",
    "realtime", "realtime_kept", "realtime_mode", "realtime_nodes", "realtime_not_kept", "host_floor",
    "occupant", "occupant_label", "occupant_class_name", "occupant_class_source", "occupant_design",
    # a bound's (activebelt.bound_run)
    "objective", "start", "search", "warm_start", "warm_starts", "occupant_design_hash", "force_range_n",
    "device_failed",
})
#: the numbers among them (a comparison needs a number)
RUN_NUMBERS = frozenset({"pulse_delta_v_mps", "pulse_te_s", "seed", "trigger_tick", "k_n_per_mps",
                         "kp_n_per_mps2", "wall_s", "ticks_controller", "ticks_plant", "pyro_fired_s",
                         "occupant_deflection_design_mm", "occupant_deflection_regulatory_mm",
                         "occupant_space_m", "adaptive_level_n", "occupant_class_used",
                         "occupant_mass_used_kg",
                         # a bound's (activebelt.bound_run)
                         "objective_g", "warm_objective_g", "n_eval", "knot_s", "max_evals", "s0_m",
                         "t_start_s", "deflection_max_m", "best_passive_load_limit_n", "best_passive_a3ms_g",
                         "a_opt_g"} | {f"device_{k}" for k in DEVICE_KEYS})


def summary_figures() -> dict[str, bool]:
    """``{key: is a number}`` of the injury and actuator figures every run's summary.json holds: the
    names as ``sim.injury.metrics`` gives them (computed on a still synthetic trace, so a figure
    added there is known here)."""
    from sim.injury.metrics import MIN_FILTER_SAMPLES, actuator_summary, injury_summary

    t = np.arange(max(MIN_FILTER_SAMPLES, 100)) * 1e-4
    z = np.zeros_like(t)
    s = injury_summary(t, z, z, z, z, z)
    s.update(actuator_summary(t, z, z, z))
    return {k: isinstance(v, int | float) and not isinstance(v, bool) for k, v in s.items()}


def check_report_keys(spec) -> None:
    """InputError (one line) for a ``keep`` key or a ``compare`` figure that no summary.json has, or
    a ``baseline`` that is not a level of the factor ``restraint``: found before any case runs, not
    as a table without figures or a report of "0 compared"."""
    from rt.errors import InputError

    where = f"campaign file {spec.path}"
    figures = summary_figures()
    known = set(figures) | RUN_KEYS | RUN_NUMBERS
    for k in spec.keep:
        if k not in known:
            raise InputError(f"{where}: [campaign] keep: {k!r} is not a summary.json key (such as "
                             f"{', '.join(sorted(k for k, n in figures.items() if n)[:4])} ...)")
    metric = spec.report.get("compare")
    numbers = {k for k, n in figures.items() if n} | RUN_NUMBERS
    if metric is not None and (not isinstance(metric, str) or metric not in numbers):
        raise InputError(f"{where}: [report] compare {metric!r} is not a figure of summary.json "
                         f"(one of {', '.join(sorted(numbers))})")
    if spec.keep and metric is not None and metric not in spec.keep:
        raise InputError(f"{where}: [report] compare {metric!r} is not among the keys [campaign] keep")
    baseline = spec.report.get("baseline")
    if baseline is not None:
        f = spec.factor("restraint")
        levels = [str(v) for v in f.levels] if f is not None else []
        if baseline not in levels:
            raise InputError(f"{where}: [report] baseline {baseline!r} is not a level of the factor "
                             f"'restraint' ({', '.join(map(repr, levels)) or 'no such factor'})")


#: ``excursion_limit_m = "occupant"``: each case against its own occupant's space
OCCUPANT_SPACE = "occupant"


def _num(v) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def _ok(rows):
    return [r for r in rows if r["status"] == "ok"]


def _restraint_of(r) -> str | None:
    return r.get(FACTOR_PREFIX + "restraint")


def compare_with_baseline(rows: list[dict], baseline: str, metric: str) -> list[dict]:
    """Per non-baseline ok row with a baseline: ``{"row", "baseline_row", "beats"}``."""
    factor_cols = [k for k in (rows[0] if rows else {}) if k.startswith(FACTOR_PREFIX)]
    others = [k for k in factor_cols if k != FACTOR_PREFIX + "restraint"]
    no_seed = [k for k in others if k != FACTOR_PREFIX + "seed"]
    base = [r for r in _ok(rows) if _restraint_of(r) == baseline]
    exact = {tuple(r[k] for k in others): r for r in base}
    loose = {tuple(r[k] for k in no_seed): r for r in base}
    out = []
    for r in _ok(rows):
        if _restraint_of(r) == baseline:
            continue
        b = exact.get(tuple(r[k] for k in others)) or loose.get(tuple(r[k] for k in no_seed))
        if b is not None and math.isfinite(_num(r.get(metric))) and math.isfinite(_num(b.get(metric))):
            out.append({"row": r, "baseline_row": b, "beats": _num(r[metric]) < _num(b[metric])})
    return out


def criteria(rows: list[dict], report: dict) -> dict:
    """The criteria's counts, per restraint level: cases, distinct runs (cases that differ only in
    what a restraint does not use are one run), meeting the excursion limit, beating the baseline,
    both."""
    limit = report.get("excursion_limit_m")
    baseline = report.get("baseline")
    metric = report.get("compare", "chest_a3ms_g")
    comps = {id(c["row"]): c for c in compare_with_baseline(rows, baseline, metric)} if baseline else {}
    out: dict[str, dict] = {}
    for r in _ok(rows):
        level = _restraint_of(r) or "(fixed)"
        c = out.setdefault(
            level,
            {"cases": 0, "runs": set(), "meet_excursion": 0, "compared": 0, "beat_baseline": 0,
             "meet_and_beat": 0},
        )
        c["cases"] += 1
        c["runs"].add(r["key"])
        space = _num(r.get("occupant_space_m")) if limit == OCCUPANT_SPACE else limit
        meets = limit is not None and _num(r.get("chest_excursion_max_m")) <= space
        c["meet_excursion"] += int(meets)
        comp = comps.get(id(r))
        if comp is not None:
            c["compared"] += 1
            c["beat_baseline"] += int(comp["beats"])
            c["meet_and_beat"] += int(comp["beats"] and meets)
    for c in out.values():
        c["runs"] = len(c["runs"])
    return {"excursion_limit_m": limit, "baseline": baseline, "compare": metric, "by_restraint": out}


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def plot_histograms(rows: list[dict], path: str | Path, title: str = "") -> None:
    """Histograms of a3ms, CTI and excursion over the ok cases, one colour per restraint level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = _ok(rows)
    levels = sorted({_restraint_of(r) or "(fixed)" for r in ok})
    fig, axes = plt.subplots(1, len(HIST_KEYS), figsize=(4.2 * len(HIST_KEYS), 3.4))
    for ax, (key, label) in zip(axes, HIST_KEYS, strict=True):
        data = [[_num(r.get(key)) for r in ok if (_restraint_of(r) or "(fixed)") == lv] for lv in levels]
        data = [[v for v in d if math.isfinite(v)] for d in data]
        finite = [v for d in data for v in d]
        if finite:
            lo, hi = min(finite), max(finite)
            bins = np.linspace(lo, hi if hi > lo else lo + 1e-9, 21)
            for lv, d in zip(levels, data, strict=True):
                ax.hist(d, bins=bins, alpha=0.6, label=lv)
        ax.set_xlabel(label)
        ax.set_ylabel("cases")
    if len(levels) > 1:
        axes[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    tmp = Path(path).with_name(f".tmp-{Path(path).name}")
    fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    tmp.replace(path)


def histograms_name(spec) -> str:
    """The file name of the campaign's histograms: ``<name>-histograms.png`` (name made file-safe)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", spec.name).strip("._") + "-histograms.png"


def design_text(spec) -> str:
    """What the controlled cases of ``spec`` ran, in words (report.md)."""
    from activebelt.campaign.spec import DESIGN_ONE, DESIGN_PER_PULSE

    if spec.design == DESIGN_ONE:
        return ("the firmware's one crash-agnostic design (reference planned on line), made once for the "
                "campaign (`designs/` in the campaign folder)")
    if spec.design == DESIGN_PER_PULSE:
        return ("a per-pulse design for each case's pulse, known in advance: **clairvoyant**, a "
                "yardstick rather than what a firmware could do")
    return f"the design file `{Path(spec.design).name}`"


def level_label(level: str, spec) -> str:
    """A restraint level as the report shows it (the controlled belt says which design it ran)."""
    from activebelt.campaign.spec import DESIGN_PER_PULSE, is_controlled

    if is_controlled(level) and spec.design == DESIGN_PER_PULSE:
        return f"`{level}` (per-pulse design, clairvoyant)"
    return f"`{level}`"


def _runs_text(spec, runner: str) -> str:
    """What each case ran (the report's second paragraph)."""
    if runner == "bound":
        b = spec.bound
        warm = "the occupant's one design" if b["start"] == "firmware" else "the per-pulse design"
        return (f"Each case is one `activebelt bound` run: the belt-force history with the lowest "
                f"{b['objective']} found on the design model from the {b['start']} detection tick "
                f"(knots every {b['knot_s'] * 1e3:g} ms, at most about {b['max_evals']} crash runs per warm "
                f"start), warm-started from the passive belts (summary.json's warm_starts) and {warm}; "
                + ("each crash run of the search commands the force through the case's actuator (its own "
                   "bound)." if b["search"] == "device" else "the force is an ideal source's within the "
                   "actuator's range and rate, then replayed through the actuator (device_cti, ...)."))
    return ("Each case is one `activebelt "
            + ("sil --bus virtual --mode lockstep` run (the SIL over python-can's virtual bus)"
               if runner == "sil" else "simulate` run")
            + f"; the controlled cases ran {design_text(spec)}.")


def write_report(path: str | Path, spec, rows: list[dict], meta: dict, sobol: dict | None = None,
                 command: str | None = None) -> None:
    """report.md of the campaign (``meta``: campaign.json's content; ``command``: the command line
    that made it, the report's first line)."""
    from activebelt.campaign.store import write_atomic

    ok, failed = _ok(rows), [r for r in rows if r["status"] == "failed"]
    counts = meta["counts"]
    runner = getattr(spec, "runner", "simulate")
    lines = [f"Made by `{command}`", ""] if command else []
    lines += [
        f"# Campaign {spec.name}",
        "",
        f"Spec `{Path(spec.path).name}` (sha256 {meta['spec_sha256'][:12]}), sampling {spec.sampling}, "
        f"code {meta['code_version']}.",
        "",
        _runs_text(spec, runner),
        "",
        f"Cases: {counts['cases']} ({counts['unique']} distinct runs): {counts['ok']} ok, "
        f"{counts['failed']} failed, {counts['missing']} missing"
        + (
            " (the campaign is incomplete: rerun the same command to run the missing cases)"
            if counts["missing"]
            else ""
        )
        + ".",
        "",
        "## Figures over the ok cases",
        "",
        "| figure | n | min | median | max |",
        "| --- | --- | --- | --- | --- |",
    ]
    for k in STAT_KEYS:
        v = np.array([_num(r.get(k)) for r in ok])
        v = v[np.isfinite(v)]
        if v.size:
            lines.append(f"| {k} | {v.size} | {v.min():.4g} | {np.median(v):.4g} | {v.max():.4g} |")
    lines += ["", f"![histograms]({histograms_name(spec)})", ""]
    crit = criteria(rows, spec.report)
    if crit["excursion_limit_m"] is not None or crit["baseline"]:
        lines += ["## Criteria", ""]
        if crit["excursion_limit_m"] is not None:
            lim = crit["excursion_limit_m"]
            lines.append("- meets: chest_excursion_max_m <= " + (
                "the occupant's space (occupant_space_m)" if lim == OCCUPANT_SPACE else f"{lim:g} m"))
        if crit["baseline"]:
            lines.append(
                f"- beats: lower {crit['compare']} than the case with restraint `{crit['baseline']}` "
                "and the same other factors"
            )
        lines += [
            "",
            "| restraint | cases | distinct runs | meet | compared | beat | meet and beat |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for lv, c in crit["by_restraint"].items():
            lines.append(
                f"| {level_label(lv, spec)} | {c['cases']} | {c['runs']} | {c['meet_excursion']} | "
                f"{c['compared']} | "
                f"{c['beat_baseline']} | {c['meet_and_beat']} |"
            )
        lines.append("")
    if sobol:
        lines += sobol_table(sobol, "output", "a case failed or the output is constant") + [""]
    worst = int(spec.report.get("worst", DEFAULT_WORST))
    compared = spec.report.get("compare", "chest_a3ms_g")
    worst_keys = dict.fromkeys(("chest_a3ms_g", compared, "chest_excursion_max_m"))
    for key in worst_keys:
        ranked = sorted((r for r in ok if math.isfinite(_num(r.get(key)))), key=lambda r: -_num(r[key]))
        if not ranked:
            continue
        lines += [
            f"## Worst {min(worst, len(ranked))} cases by {key}",
            "",
            f"| case | restraint | {key} | rerun alone |",
            "| --- | --- | --- | --- |",
        ]
        lines += [
            f"| {r['case']} | {_fmt(_restraint_of(r) or '(fixed)')} | {_fmt(r[key])} | `{r['command']}` |"
            for r in ranked[:worst]
        ]
        lines.append("")
    if failed:
        lines += ["## Failed cases", "", "| case | error | rerun alone |", "| --- | --- | --- |"]
        lines += [f"| {r['case']} | {r['error']} | `{r['command']}` |" for r in failed[:20]]
        if len(failed) > 20:
            lines.append(f"| ... | {len(failed) - 20} more in results.parquet | |")
        lines.append("")
    write_atomic(Path(path), "\n".join(lines))


def sobol_table(sobol: dict, what: str, why_missing: str) -> list[str]:
    """Markdown lines of SALib's indices: ``{output: {factor: {S1, S1_conf, ST, ST_conf}} or None}``
    (None: not computed, for ``why_missing``); ``what`` names the first column."""
    lines = ["## Sobol indices (SALib; first order S1, total ST)", "",
             f"| {what} | factor | S1 | ST |", "| --- | --- | --- | --- |"]
    for out, idx in sobol.items():
        if idx is None:
            lines.append(f"| {out} | (not computed: {why_missing}) | | |")
            continue
        for f, s in idx.items():
            lines.append(f"| {out} | {f} | {s['S1']:.3f} ± {s['S1_conf']:.3f} | "
                         f"{s['ST']:.3f} ± {s['ST_conf']:.3f} |")
    return lines
