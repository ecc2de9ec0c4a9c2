"""Generate ``docs/RESULTS.md`` and its plots from one run of the project's commands (``make results``).

Every figure in the document comes from this run: the ``activebelt`` commands (``design``,
``simulate``, ``sil``, ``budget``, optionally ``bound``) run as subprocesses, two at a time by
default, and the figures no command prints (best passive belt, linear against nonlinear model,
observer error of passive runs) come from the library functions the tests use, run by this script
as subprocesses of itself (``--part``). Nothing in the document is typed by hand.

Usage::

    python benchmarks/results.py                 # the default set, writes docs/RESULTS.md (~10 min, 2 cores)
    python benchmarks/results.py --quick         # one pulse, few cases, writes out/results-quick/RESULTS.md
    python benchmarks/results.py --with-bound    # adds `activebelt bound` per built-in pulse (~5 min each)
                                                 # and the family's held-out bounds (~1 h: family_bound.md)
    python benchmarks/results.py --with-bench    # adds benchmarks/bench_*.py (run alone, at the end)
    python benchmarks/results.py --rewrite       # the document again from the last run's files

Exit status: 0 all commands ran and the document is written; 1 some failed: the document is left
as it was and a partial one (failures listed, their cells ``n/a``) goes into the work folder; 2 bad
input; 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from anywhere: the project packages come first
    sys.path.insert(0, str(ROOT))

BUILTIN = ("ncap56", "odb64", "fw50")
#: pulses not used for tuning: the specs tests/test_closed_loop.py and tests/test_observer.py use
UNTUNED = ("halfsine:dv_kph=50,duration_ms=90", "trapezoid:dv_kph=56,duration_ms=100,rise_ms=20")
LABELS = {"halfsine:dv_kph=50,duration_ms=90": ("halfsine-50-90", "half-sine 50 km/h 90 ms"),
          "trapezoid:dv_kph=56,duration_ms=100,rise_ms=20": ("trapezoid-56-100",
                                                              "trapezoid 56 km/h 100 ms (20 ms ramps)")}
ROBUST_PULSES = ("ncap56", "fw50")
#: the ten body masses of the dummy (sim/params/hybrid3_50th.toml [bodies.*]; the spool is the retractor's)
BODY_MASSES = ("pelvis", "thorax", "sternum", "clavicle", "neck", "head", "upper_arm", "lower_arm", "thigh",
               "lower_leg")
CUSHION_K = ("pelvis_cushion_rear_k_npm", "pelvis_cushion_front_k_npm")
#: robustness cases: (row label, factor label, parameter names)
ROBUST_CASES = (("masses", "x1.1", [f"{b}_mass_kg" for b in BODY_MASSES]),
                ("masses", "x0.9", [f"{b}_mass_kg" for b in BODY_MASSES]),
                ("rib stiffness", "x1.2", ["rib_k_npm"]), ("rib stiffness", "x0.8", ["rib_k_npm"]),
                ("webbing EA", "x1.2", ["ea_n"]), ("webbing EA", "x0.8", ["ea_n"]),
                ("cushion stiffness", "x1.3", list(CUSHION_K)),
                ("cushion stiffness", "x0.7", list(CUSHION_K)))
QUICK_ROBUST = ROBUST_CASES[2:4]
# the closed-loop criteria of tests/test_closed_loop.py
PEAK_FACTOR, A3MS_FACTOR, S0_M, F_MAX_N = 1.15, 0.85, 0.2, 16000.0
# the paper's bounds (section 4.1): chest acceleration m/s^2; belt pay-out m (sim.analysis.validation.BOUNDS)
OBS_BOUND_INF, OBS_BOUND_RMS = 20.0, 10.0
BOUND_DEFLECTION_M = 0.06
MARKER = ".results-work"


class UsageError(Exception):
    """Bad input to this script: one line, exit 2."""


def label(spec: str) -> str:
    """Folder-safe short name of a pulse spec."""
    return LABELS.get(spec, (spec, spec))[0]


def title(spec: str) -> str:
    """Human name of a pulse spec."""
    return LABELS.get(spec, (spec, spec))[1]


# ---------------------------------------------------------------------------------------- the jobs


@dataclass
class Job:
    """One subprocess: a CLI command or a ``--part`` of this script.

    ``out`` is its output folder (relative to the work folder); ``after`` the jobs whose files it
    reads; ``exclusive`` jobs (timing figures) run alone, after all others.
    """

    name: str
    argv: list[str]
    out: str = ""
    after: tuple[str, ...] = ()
    exclusive: bool = False
    rc: int | None = None
    wall_s: float = 0.0
    note: str = ""
    load_1min: float | None = None  # the machine's load average when the job started

    @property
    def ok(self) -> bool:
        return self.rc == 0


def cli_prefix() -> list[str]:
    """How to call the ``activebelt`` command (the interpreter running this script)."""
    return [sys.executable, "-m", "activebelt"]


def plan(opts, work: Path) -> list[Job]:
    """Every job of the run, in a start order that keeps both cores busy (long jobs first)."""
    ab = cli_prefix()
    me = [sys.executable, str(Path(__file__).resolve())]
    w = work
    pulses = ("ncap56",) if opts.quick else BUILTIN + UNTUNED
    builtin = ("ncap56",) if opts.quick else BUILTIN
    jobs: list[Job] = []

    def cli(name, *args, after=(), exclusive=False, out=True):
        argv = [*ab, *args] + (["--out", str(w / name)] if out else [])
        jobs.append(Job(name, argv, name if out else "", tuple(after), exclusive))

    def part(name, what, specs, after=()):
        argv = [*me, "--part", what, "--dir", str(w / name)]
        for s in specs:
            argv += ["--pulse", s]
        jobs.append(Job(name, argv, name, tuple(after)))

    if opts.with_bound:  # ~5 min each: start them first
        for p in builtin:
            cli(f"bound/{label(p)}", "bound", "--pulse", p, "--deflection-max-m", str(BOUND_DEFLECTION_M))
    part("observer", "observer", pulses)
    # the paper's setting: the ideal force source unless asked otherwise (simulate takes the kind from
    # the design file); the actuators a car can carry are the compare section's
    act = ["--actuator", opts.actuator or "ideal"]
    for p in pulses:
        cli(f"design/{label(p)}", "design", "--pulse", p, *act)
        cli(f"design-int/{label(p)}", "design", "--pulse", p, "--integral-only", *act)
        part(f"best-passive/{label(p)}", "best-passive", [p])
    for p in builtin:
        part(f"linear/{label(p)}", "linear", [p])
        cli(f"passive/{label(p)}", "simulate", "--pulse", p, "--restraint", "passive")
    for p in pulses:
        d, di = str(w / f"design/{label(p)}/design.json"), str(w / f"design-int/{label(p)}/design.json")
        sim = ("simulate", "--pulse", p, "--restraint", "controlled")
        cli(f"ctrl/{label(p)}", *sim, "--design", d, after=[f"design/{label(p)}"])
        cli(f"int/{label(p)}", *sim, "--design", di, after=[f"design-int/{label(p)}"])
        cli(f"true/{label(p)}", *sim, "--design", d, "--feedback", "true", after=[f"design/{label(p)}"])
    for p in ("ncap56",) if opts.quick else ROBUST_PULSES:
        d = str(w / f"design/{label(p)}/design.json")
        for row, factor, names in QUICK_ROBUST if opts.quick else ROBUST_CASES:
            pp = [a for n in names for a in ("--plant-param", f"{n}={factor}")]
            cli(f"robust/{label(p)}/{row.replace(' ', '-')}-{factor}", "simulate", "--pulse", p,
                "--restraint", "controlled", "--design", d, *pp, after=[f"design/{label(p)}"])
    for p in pulses:
        cli(f"compare/{label(p)}", "compare", "--pulse", p)
    if not opts.quick:
        cli("sil/ncap56", "sil", "--pulse", "ncap56", "--bus", "virtual", "--design",
            str(w / "design/ncap56/design.json"), after=["design/ncap56"])
    if not opts.quick:  # the evaluations whose reports live in docs/results/ (minutes each)
        docs = ROOT / "docs" / "results"
        bench = ROOT / "benchmarks"
        cli("family", "campaign", str(ROOT / "examples" / "family.toml"), "--workers", "2", "--quiet")
        jobs.append(Job("family-report", [sys.executable, str(bench / "family_report.py"), str(w / "family"),
                                          "--out", str(docs / "family.md")], "", ("family",)))
        if opts.with_bound:  # the bounds of a sample of the family's held-out crashes: 22 min on 2 cores
            cli("family-bound", "campaign", str(ROOT / "examples" / "family_bound_sample.toml"), "--workers",
                "2", "--quiet")
            jobs.append(Job("family-bound-report", [
                sys.executable, str(bench / "family_report.py"), str(w / "family"), "--bound",
                str(w / "family-bound"), "--bounded-only", "--out", str(docs / "family_bound.md")], "",
                ("family", "family-bound")))
        for name, argv in (("agnostic", ["bench_agnostic.py", "--out", str(docs / "agnostic.md")]),
                           ("plans-eval", ["bench_plans.py", "--set", "eval", "--out",
                                           str(docs / "plans_eval.md")]),
                           ("plans-train", ["bench_plans.py", "--set", "train", "--out",
                                            str(docs / "plans_train.md")]),
                           ("decompose-train", ["bench_decompose.py", "--set", "train", "--out",
                                                str(docs / "decompose_train.md")])):
            jobs.append(Job(name, [sys.executable, str(bench / argv[0]), *argv[1:]]))
    # timing figures: alone on the machine, after everything else
    steps = ["--steps", "10000"] if opts.quick else []
    cli("budget", "budget", "--json", *steps, exclusive=True, out=False)
    if opts.with_bench:
        for b in sorted((ROOT / "benchmarks").glob("bench_*.py")):
            jobs.append(Job(f"bench/{b.stem}", [sys.executable, str(b)], "", (), True))
    return jobs


def _log(work: Path, job: Job, ext: str) -> Path:
    return work / "logs" / f"{job.name.replace('/', '__')}.{ext}"


def run_jobs(jobs: list[Job], n_parallel: int, work: Path) -> None:
    """Run the jobs, ``n_parallel`` at a time (exclusive ones alone); sets rc, wall_s and note."""
    (work / "logs").mkdir(parents=True, exist_ok=True)
    by_name = {j.name: j for j in jobs}
    pending = list(jobs)
    running: dict[str, tuple[subprocess.Popen, float, list]] = {}
    done = 0
    env = dict(os.environ, MPLBACKEND="Agg")
    try:
        while pending or running:
            for job in list(pending):
                deps = [by_name[d] for d in job.after]
                if any(d.rc is not None and not d.ok for d in deps):
                    failed = ", ".join(d.name for d in deps if not d.ok)
                    job.rc, job.note = -1, f"skipped: {failed} failed"
                    pending.remove(job)
                    done += 1
                    print(f"[{done}/{len(jobs)}] skip {job.name} ({job.note})", flush=True)
                    continue
                if not all(d.ok for d in deps):
                    continue
                others_left = any(not j.exclusive for j in pending) or running
                if job.exclusive and others_left:
                    continue
                if len(running) >= n_parallel or any(by_name[n].exclusive for n in running):
                    break
                files = [open(_log(work, job, "out"), "w"), open(_log(work, job, "err"), "w")]  # noqa: SIM115
                proc = subprocess.Popen(job.argv, cwd=ROOT, env=env, stdout=files[0], stderr=files[1],
                                        stdin=subprocess.DEVNULL)
                running[job.name] = (proc, time.monotonic(), files)
                job.load_1min = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
                pending.remove(job)
                if job.exclusive:
                    break
            time.sleep(0.1)
            for name, (proc, t0, files) in list(running.items()):
                if proc.poll() is None:
                    continue
                for f in files:
                    f.close()
                job = by_name[name]
                job.rc, job.wall_s = proc.returncode, time.monotonic() - t0
                if not job.ok:
                    job.note = _last_line(_log(work, job, "err")) or f"exit status {job.rc}"
                del running[name]
                done += 1
                print(f"[{done}/{len(jobs)}] {'ok  ' if job.ok else 'FAIL'} {name} ({job.wall_s:.1f} s)"
                      + ("" if job.ok else f": {job.note}"), flush=True)
    finally:  # interrupted: stop what this script started, each by its own handle
        for proc, _, _files in running.values():
            proc.terminate()
        for proc, _, files in running.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
            for f in files:
                f.close()


def _last_line(path: Path) -> str:
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:300] if lines else ""


# ---------------------------------------------------------------------------- parts (library figures)


def part_best_passive(specs: list[str], out: Path) -> dict:
    """``sim.crash.baselines.best_passive_belt`` (the passive belt to beat); its trace goes to trace.csv."""
    from sim.crash.baselines import best_passive_belt
    from sim.crash.pulses import parse_pulse
    from sim.model.plant import DesignModel

    (spec,) = specs
    level_n, tr, summary = best_passive_belt(parse_pulse(spec), DesignModel())
    tr.write_csv(out / "trace.csv")
    return {"pulse": spec, "load_limit_n": level_n, "summary": summary}


def part_linear(specs: list[str], out: Path) -> dict:
    """``sim.analysis.validation.linear_vs_nonlinear``: both models fed the passive run's inputs over
    [0, te]."""
    from sim.analysis.validation import linear_vs_nonlinear
    from sim.crash.pulses import parse_pulse

    (spec,) = specs
    return linear_vs_nonlinear(parse_pulse(spec))


def part_observer(specs: list[str], out: Path) -> dict:
    """Observer error on a passive 4 kN run, plain and with the pay-out bias state, computed as
    tests/test_observer.py does (``observe_trace`` seed 1, ``estimation_error`` over [0, te])."""
    from sim.crash.pulses import parse_pulse
    from sim.crash.restraint import Passive
    from sim.crash.simulate import simulate
    from sim.design.design_file import make_design
    from sim.design.observer import NoiseModel
    from sim.design.settings import DesignSettings
    from sim.loop.closed_loop import estimation_error, observe_trace
    from sim.model.plant import DesignModel

    plant = DesignModel()
    bias = DesignSettings(noise=NoiseModel(sigma_bias_m=1e-3))
    res = {}
    for spec in specs:
        pulse = parse_pulse(spec)
        tr = simulate(pulse, Passive(load_limit_n=4000.0), plant=plant)
        row = {"te_s": pulse.te_s}
        for key, settings in (("plain", None), ("bias", bias)):
            design = make_design(pulse, plant=plant, settings=settings)
            est = observe_trace(tr, design, seed=1)[:, 0]
            e_inf, e_rms = estimation_error(tr.a_chest_mps2, est, tr.time_s, pulse.te_s)
            row[key] = {"e_inf_mps2": e_inf, "e_rms_mps2": e_rms, "nx": design["sizes"]["nx"]}
        res[spec] = row
    return res


PARTS = {"best-passive": part_best_passive, "linear": part_linear, "observer": part_observer}


def run_part(what: str, specs: list[str], out: Path) -> int:
    from rt.errors import InputError

    out.mkdir(parents=True, exist_ok=True)
    try:
        res = PARTS[what](specs, out)
    except InputError as exc:
        print(f"results: error: {exc}", file=sys.stderr)
        return 2
    (out / "result.json").write_text(json.dumps(res, indent=1, sort_keys=True, default=float) + "\n")
    return 0


# ------------------------------------------------------------------------------------- reading back


class Results:
    """The run's files, read on demand; a missing or unreadable file gives None (shown as n/a)."""

    def __init__(self, work: Path, jobs: list[Job]):
        self.work = work
        self.jobs = {j.name: j for j in jobs}

    def _json(self, rel: str):
        try:
            return json.loads((self.work / rel).read_text())
        except (OSError, ValueError):
            return None

    def summary(self, name: str) -> dict | None:
        j = self.jobs.get(name)
        s = self._json(f"{name}/summary.json") if j is not None and j.ok else None
        return None if s is None or s.get("complete") is False else s  # a run folder left half-written

    def part(self, name: str):
        j = self.jobs.get(name)
        return self._json(f"{name}/result.json") if j is not None and j.ok else None

    def design(self, name: str) -> dict | None:
        j = self.jobs.get(name)
        return self._json(f"{name}/design.json") if j is not None and j.ok else None

    def trace(self, name: str) -> dict | None:
        from sim.crash.trace import read_trace_csv

        j = self.jobs.get(name)
        if j is None or not j.ok:
            return None
        try:
            return read_trace_csv(self.work / name / "trace.csv")
        except (OSError, ValueError):
            return None

    def stdout(self, name: str) -> str | None:
        j = self.jobs.get(name)
        if j is None or not j.ok:
            return None
        try:
            return _log(self.work, j, "out").read_text()
        except OSError:
            return None


def _g(v, fmt="{:.1f}"):
    return "n/a" if v is None else fmt.format(v)


def _get(d, *keys):
    for k in keys:
        if d is None:
            return None
        d = d.get(k) if isinstance(d, dict) else None
    return d


def _pct(new, ref):
    return None if new is None or ref is None else 100.0 * (new / ref - 1.0)


def _yes(ok):
    return "n/a" if ok is None else ("yes" if ok else "**no**")


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines + [""]


def _a_opt_g(design):
    from sim.common.constants import G0

    v = _get(design, "reference", "a_opt_mps2")
    return None if v is None else v / G0


def _force_ok(trace):
    import numpy as np

    if trace is None:
        return None
    f = trace["f_belt_n"]
    c = trace.get("f_cmd_n", f)
    return bool(np.min(f) >= 0.0 and np.max(f) <= F_MAX_N and np.min(c) >= 0.0 and np.max(c) <= F_MAX_N)


def _tracking_rms(design, trace):
    """RMS of the CFC 180 chest acceleration minus a_ref over [t1, te] after detection (m/s^2),
    as tests/test_closed_loop.py computes it."""
    import numpy as np

    from rt.enums import TICK_S
    from sim.injury.metrics import cfc_filter

    if design is None or trace is None:
        return None
    k0 = design["meta"]["settings"]["detection_tick"]
    r = design["reference"]
    k1, ke = k0 + int(round(r["t1_s"] / TICK_S)), k0 + int(round(r["te_s"] / TICK_S))
    e = cfc_filter(trace["a_chest_mps2"], TICK_S, 180.0)[k1:ke] - trace["a_ref_mps2"][k1:ke]
    return float(np.sqrt(np.mean(e * e)))


# ------------------------------------------------------------------------------------ the document


def machine_facts(rev_start: str, rev_end: str) -> list[str]:
    import numpy
    import scipy

    try:
        import control
        ctl = control.__version__
    except ImportError:
        ctl = "not installed"
    cpu = ""
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.lower().startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return [f"- machine: {os.cpu_count()} logical cores{', ' + cpu if cpu else ''}; "
            f"{platform.system()} {platform.release()} {platform.machine()}",
            f"- Python {platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}, "
            f"python-control {ctl}",
            f"- source: git revision {rev_start} as the run started"
            + ("" if rev_end == rev_start else
               f" (the checkout changed during the run; at its end: {rev_end})")]


def git_revision() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (no git checkout)"
    return f"`{rev}`" + (" with uncommitted changes" if dirty else "")


def sec_passive(r: Results, builtin) -> list[str]:
    rows = []
    for p in builtin:
        s = r.summary(f"passive/{label(p)}")
        cells = (("peak_chest_accel_g", "{:.1f} g"), ("chest_a3ms_g", "{:.1f} g"),
                 ("chest_deflection_max_mm", "{:.1f} mm"), ("chest_excursion_max_m", "{:.3f} m"),
                 ("belt_payout_max_mm", "{:.0f} mm"), ("belt_force_max_n", "{:.0f} N"))
        rows.append([f"`{p}`"] + [_g(_get(s, key), fmt) for key, fmt in cells])
    return (["## Passive belt", "",
             "`activebelt simulate --pulse P --restraint passive`: locked retractor, 4 kN load limiter, no "
             "pretensioner. Chest figures CFC 180; a3ms cumulative (FMVSS 208 S6.3).", ""]
            + _table(["pulse", "peak chest", "a3ms", "deflection", "excursion", "pay-out", "belt force max"],
                     rows))


def sec_linear(r: Results, builtin) -> list[str]:
    rows = []
    for p in builtin:
        d = r.part(f"linear/{label(p)}")
        x_inf, x_rms = _get(d, "x_inf"), _get(d, "x_rmse")
        a_in = None if d is None else d["a_inf"] <= OBS_BOUND_INF and d["a_rmse"] <= OBS_BOUND_RMS
        x_in = None if d is None else x_inf <= 10e-3 and x_rms <= 5e-3
        rows.append([f"`{p}`", _g(_get(d, "t_end_s") and 1e3 * d["t_end_s"], "{:.1f} ms"),
                     f"{_g(_get(d, 'a_inf'))} / {_g(_get(d, 'a_rmse'))}", _yes(a_in),
                     f"{_g(x_inf and 1e3 * x_inf)} / {_g(x_rms and 1e3 * x_rms)}", _yes(x_in)])
    return (["## Linear against nonlinear design model", "",
             "`sim.analysis.validation.linear_vs_nonlinear`: the 28-state linearization and the nonlinear "
              "model fed "
             "the same open-loop inputs (the passive run's belt force and the pulse), errors over [0, te] "
             "(te: minimum vehicle velocity). The paper's bounds: a_chest |e|inf <= 20 and RMSE <= 10 m/s^2, "
             "x_belt |e|inf <= 10 and RMSE <= 5 mm.", ""]
            + _table(["pulse", "te", "a_chest |e|inf / RMSE (m/s^2)", "within", "x_belt |e|inf / RMSE (mm)",
                      "within"], rows))


def _loop_row(r: Results, spec: str) -> dict:
    lab = label(spec)
    bp = r.part(f"best-passive/{lab}")
    d, di = r.design(f"design/{lab}"), r.design(f"design-int/{lab}")
    sc, si, st = r.summary(f"ctrl/{lab}"), r.summary(f"int/{lab}"), r.summary(f"true/{lab}")
    a_opt = _a_opt_g(d)
    sp = _get(bp, "summary")
    best = _get(sp, "chest_a3ms_g")

    def crit(s, trace):
        if s is None or a_opt is None or best is None:
            return None
        return {"peak": s["peak_chest_accel_g"] <= PEAK_FACTOR * a_opt,
                "a3ms": s["chest_a3ms_g"] <= A3MS_FACTOR * best,
                "excursion": s["chest_excursion_max_m"] <= S0_M, "force": _force_ok(trace)}

    return {"spec": spec, "bp": bp, "sp": sp, "best": best, "d": d, "di": di, "sc": sc, "si": si, "st": st,
            "a_opt": a_opt, "crit_pi": crit(sc, r.trace(f"ctrl/{lab}")),
            "crit_int": crit(si, r.trace(f"int/{lab}"))}


def _crit_text(c):
    if c is None:
        return "n/a"
    miss = [k for k, ok in c.items() if not ok]
    return "all four" if not miss else "**misses " + ", ".join(miss) + "**"


def _actuators(r: Results, specs) -> str:
    """The actuator kinds the run's designs record (the controlled runs use them)."""
    kinds = sorted({str(k) for p in specs for d in ("design", "design-int")
                    if (k := _get(r.design(f"{d}/{label(p)}"), "actuator", "kind")) is not None})
    if not kinds:
        return ""
    return f" Actuator: {', '.join(f'`{k}`' for k in kinds)} (the design files' `actuator.kind`)."


def sec_controlled(r: Results, specs, heading: str, intro: str) -> list[str]:
    intro += _actuators(r, specs)
    rows = []
    for spec in specs:
        x = _loop_row(r, spec)
        sc, si = x["sc"], x["si"]
        ll = _get(x["bp"], "load_limit_n")
        rows.append([f"`{spec}`" if spec in BUILTIN else title(spec), _g(x["a_opt"], "{:.1f} g"),
                     f"{_g(_get(sc, 'chest_a3ms_g'))} / {_g(_get(sc, 'peak_chest_accel_g'))} g / "
                     f"{_g(_get(sc, 'chest_excursion_max_m'), '{:.3f}')} m",
                     f"{_g(x['best'], '{:.1f} g')} ({_g(ll and ll / 1e3, '{:.1f} kN')})",
                     _g(_pct(_get(sc, "chest_a3ms_g"), x["best"]), "{:+.1f} %"), _crit_text(x["crit_pi"]),
                     f"{_g(_get(si, 'chest_a3ms_g'))} / {_g(_get(si, 'peak_chest_accel_g'))} g "
                     f"({_g(_pct(_get(si, 'chest_a3ms_g'), x['best']), '{:+.1f} %')})",
                     _crit_text(x["crit_int"])])
    return ([heading, "", intro, ""]
            + _table(["pulse", "a_opt", "PI: a3ms / peak / excursion", "best passive a3ms (limiter)",
                      "a3ms change", "PI criteria", "pure integral: a3ms / peak (change)",
                      "pure integral criteria"], rows))


def sec_compare(r: Results, specs) -> list[str]:
    """Issue 10's comparison: the production and best-adaptive passive belts against the controlled
    belt with each actuator a car could carry (`activebelt compare`), and each goal's margin."""
    from sim.analysis.compare import GOAL_REDUCTION, goal_margins

    head = ["pulse", "row", "CTI", "a3ms [g]", "deflection [mm]", "excursion [m]", "belt force max [kN]",
            "retraction [mm]", "power max [kW]", "goals missed (by how much)"]
    rows = []
    for spec in specs:
        data = r._json(f"compare/{label(spec)}/compare.json")
        if not data:
            rows.append([title(spec), "(compare failed)"] + [""] * (len(head) - 2))
            continue
        prod = next((x for x in data if x["restraint"] == "production"), None)
        adapt = next((x for x in data if x["restraint"] == "best-adaptive"), None)
        for x in data:
            missed = ""
            if x["restraint"] == "controlled" and prod and adapt:
                m = goal_margins(x, prod, adapt)
                missed = ", ".join(f"{k} ({v:+.3g})" for k, v in m.items() if v < 0) or "none"
            name = x["restraint"] + ("" if x["actuator"] == "passive" else f" ({x['actuator']})")
            rows.append([title(spec), name, _g(x.get("cti"), "{:.3f}"), _g(x.get("chest_a3ms_g")),
                         _g(x.get("chest_deflection_max_mm")), _g(x.get("chest_excursion_max_m"), "{:.3f}"),
                         _g(_get(x, "belt_force_max_n") and x["belt_force_max_n"] / 1e3, "{:.2f}"),
                         _g(x.get("webbing_retraction_max_mm"), "{:.0f}"),
                         _g(_get(x, "actuator_power_max_w") and x["actuator_power_max_w"] / 1e3, "{:.2f}"),
                         missed])
    intro = (f"`activebelt compare --pulse P`: the production belt (pyro pretensioner 100 mm + 4 kN load "
             f"limiter), the best adaptive limiter for that pulse (2-8 kN with the pretensioner, lowest CTI "
             f"with excursion <= 0.2 m), and the controlled belt with the `electric` and the `semi-active` "
             f"actuator, each with its own design for the pulse (objective CTI, chest deflection held at 35 "
             f"mm on the design model). Goals: CTI and a3ms at least {GOAL_REDUCTION:.0%} below production, "
             f"deflection <= production's, excursion <= 0.2 m, CTI <= best-adaptive's; a missed goal shows "
             f"its margin (CTI, g, mm or m; negative = missed). tests/test_compare.py holds every miss as a "
             f"strict xfail; `activebelt bound --objective cti --actuator K` is the yardstick of what the "
             f"envelope allows.\n\nWhy the misses: on this model the chest deflection follows the belt "
             f"force almost statically, so holding it at 35 mm caps the force, and under that cap the "
             f"chest deceleration is set mostly by the vehicle and the seat, not by the belt; the a3ms "
             f"goal is then out of reach where the bound with the deflection held stays above it "
             f"(ncap56), and the CTI goals where the bound sits near the best adaptive limiter. The "
             f"controller also follows an acceleration reference under a force cap, which gives a force "
             f"history close to a load limiter's; the excursion misses are the few millimetres the design"
             f" model's search left over 0.2 m. What each row's envelope allows is `activebelt bound "
             f"--pulse P --objective cti --actuator K --out DIR` (minutes per pulse: not part of this "
             f"run).")
    return ["## A restraint a car could carry: real actuators against the production belt", "", intro, ""] + \
        _table(head, rows) + [""]


def sec_limits(r: Results, specs) -> list[str]:
    rows = []
    for spec in specs:
        x = _loop_row(r, spec)
        rows.append([f"`{spec}`" if spec in BUILTIN else title(spec),
                     _g(x["a_opt"] and PEAK_FACTOR * x["a_opt"], "{:.1f} g"),
                     _g(x["best"] and A3MS_FACTOR * x["best"], "{:.1f} g"),
                     _g(_get(x["sc"], "chest_a3ms_g") and x["best"]
                        and 100.0 * (1.0 - x["sc"]["chest_a3ms_g"] / (A3MS_FACTOR * x["best"])), "{:.1f} %")])
    return (["The limits behind the criteria, and the PI loop's a3ms margin to the a3ms limit:", ""]
            + _table(["pulse", "peak limit 1.15 a_opt", "a3ms limit 0.85 x best passive", "PI a3ms margin"],
                     rows))


def sec_injury(r: Results, specs) -> list[str]:
    rows = []
    for spec in specs:
        x = _loop_row(r, spec)
        sp, sc = x["sp"], x["sc"]

        def pair(key, fmt, scale=1.0, sp=sp, sc=sc):
            a, b = _get(sp, key), _get(sc, key)
            return f"{_g(a and a * scale, fmt)} -> {_g(b and b * scale, fmt)}"

        rows.append([f"`{spec}`" if spec in BUILTIN else title(spec),
                     pair("chest_deflection_max_mm", "{:.1f}") + " mm", pair("vc_max_mps", "{:.2f}") + " m/s",
                     pair("cti", "{:.2f}"), pair("chest_excursion_max_m", "{:.3f}") + " m",
                     pair("belt_force_max_n", "{:.1f}", 1e-3) + " kN"])
    return (["## Injury figures: best passive -> controlled (PI)", "",
             "Deflection CFC 180, VC from the filtered deflection, CTI from a3ms and deflection "
             "(`sim.injury.metrics.injury_summary`).", ""]
            + _table(["pulse", "deflection", "VC", "CTI", "excursion", "belt force max"], rows))


def sec_feedback(r: Results, specs, with_bound: bool) -> list[str]:
    rows = []
    for spec in specs:
        x = _loop_row(r, spec)
        lab = label(spec)
        rms_e = _tracking_rms(x["d"], r.trace(f"ctrl/{lab}"))
        rms_t = _tracking_rms(x["d"], r.trace(f"true/{lab}"))
        row = [f"`{spec}`" if spec in BUILTIN else title(spec), _g(x["a_opt"], "{:.1f} g"),
               _g(_get(x["sc"], "chest_a3ms_g"), "{:.1f} g"), _g(_get(x["st"], "chest_a3ms_g"), "{:.1f} g"),
               _g(_pct(_get(x["st"], "chest_a3ms_g"), x["best"]), "{:+.1f} %"),
               f"{_g(rms_e)} / {_g(rms_t)}", _g(x["best"] and A3MS_FACTOR * x["best"], "{:.1f} g")]
        if with_bound:
            b = r.summary(f"bound/{lab}") if spec in BUILTIN else None
            row.append("n/a" if b is None else
                       f"{b['chest_a3ms_g']:.1f} g ({b['peak_chest_accel_g']:.1f} g, "
                       f"{b['chest_excursion_max_m']:.3f} m, {b['chest_deflection_max_mm']:.1f} mm)")
        rows.append(row)
    head = ["pulse", "a_opt", "a3ms, estimate fed back", "a3ms, true fed back",
            "true: change to best passive", "tracking RMS over [t1, te], estimate / true (m/s^2)",
            "0.85 x best passive"]
    text = ["## Estimate against true feedback", "",
            "The firmware integrates the observer's estimate; `activebelt simulate --restraint controlled "
            "--feedback true` integrates the plant's true chest acceleration instead (a diagnosis, same "
            "design). Tracking: CFC 180 chest acceleration minus a_ref from t1 to te after detection."]
    if with_bound:
        head.append("bound: a3ms (peak, excursion, deflection), deflection <= "
                    f"{BOUND_DEFLECTION_M * 1e3:.0f} mm")
        text.append(f"The bound is `activebelt bound --pulse P --deflection-max-m {BOUND_DEFLECTION_M}`: "
                    "the best belt-force history the local optimal-control search finds on the design model "
                    "(force free from the detection tick, no actuator lag; the deflection limit is a "
                    "penalty).")
    return text + [""] + _table(head, rows)


def sec_observer(r: Results, specs) -> list[str]:
    from sim.loop.closed_loop import estimation_error

    obs = r.part("observer")
    rows = []
    for spec in specs:
        o = _get(obs, spec)
        tr = r.trace(f"ctrl/{label(spec)}")
        sc = r.summary(f"ctrl/{label(spec)}")
        cl = None
        if tr is not None and sc is not None:
            cl = estimation_error(tr["a_chest_mps2"], tr["a_chest_est_mps2"], tr["time_s"], sc["pulse_te_s"])

        def cell(e_inf, e_rms):
            if e_inf is None:
                return "n/a"
            mark = "" if e_inf <= OBS_BOUND_INF and e_rms <= OBS_BOUND_RMS else " (outside)"
            return f"{e_inf:.1f} / {e_rms:.1f}{mark}"

        rows.append([f"`{spec}`" if spec in BUILTIN else title(spec),
                     cell(_get(o, "plain", "e_inf_mps2"), _get(o, "plain", "e_rms_mps2")),
                     cell(_get(o, "bias", "e_inf_mps2"), _get(o, "bias", "e_rms_mps2")),
                     cell(*(cl if cl is not None else (None, None)))])
    return (["## Observer error", "",
             "a_chest estimate against the nonlinear plant over [0, te], |e|inf / RMSE in m/s^2 (paper's "
             f"bounds {OBS_BOUND_INF:.0f} / {OBS_BOUND_RMS:.0f}); accelerometer noise 1 m/s^2 (seed 1), "
             "encoder 10 um. "
             "Passive runs: the firmware observer run alone on the recorded 4 kN run "
             "(`sim.loop.closed_loop.observe_trace`), with the plain observer and with the pay-out bias "
              "state "
             "(`activebelt design --payout-bias-m 1e-3`); controlled: the estimate of the PI run itself.", ""]
            + _table(["pulse", "passive 4 kN, plain", "passive 4 kN, pay-out bias",
                      "controlled, plain (firmware)"], rows))


def sec_robust(r: Results, pulses, cases) -> list[str]:
    from sim.common.constants import G0

    head = ["plant"] + [f"`{p}`" for p in pulses]
    nominal = [r.summary(f"ctrl/{label(p)}") for p in pulses]
    rows = [["nominal"] + [f"{_g(_get(s, 'chest_a3ms_g'))} / {_g(_get(s, 'peak_chest_accel_g'))}"
                           for s in nominal]]
    extra = {p: [] for p in pulses}
    seen = []
    for row, _factor, _names in cases:
        if row not in seen:
            seen.append(row)
    for row in seen:
        factors = [f for rw, f, _ in cases if rw == row]
        cells = []
        for p in pulses:
            parts = []
            for f in factors:
                s = r.summary(f"robust/{label(p)}/{row.replace(' ', '-')}-{f}")
                parts.append(f"{_g(_get(s, 'chest_a3ms_g'))} / {_g(_get(s, 'peak_chest_accel_g'))}")
                if s is not None:
                    extra[p].append(s)
            cells.append(", ".join(parts))
        rows.append([f"{row} {' / '.join(factors)}"] + cells)
    notes = []
    for p in pulses:
        d = r.design(f"design/{label(p)}")
        runs = extra[p]
        if not runs or d is None:
            continue
        exc = [s["chest_excursion_max_m"] for s in runs]
        fmax = max(s["belt_force_max_n"] for s in runs)
        peak_lim = PEAK_FACTOR * d["reference"]["a_opt_mps2"] / G0
        over = sum(s["peak_chest_accel_g"] > peak_lim for s in runs)
        notes.append(f"- `{p}`: excursion {min(exc):.3f}-{max(exc):.3f} m, belt force max "
                     f"{fmax / 1e3:.1f} kN, peak above 1.15 a_opt ({peak_lim:.1f} g) in {over} of "
                     f"{len(runs)} varied plants")
    masses = ", ".join(f"`{b}_mass_kg`" for b in BODY_MASSES)
    return (["## Robustness", "",
             "The design of the nominal plant run on a varied plant (`activebelt simulate --restraint "
             "controlled --design D --plant-param NAME=xFACTOR ...`), a3ms / peak in g. Masses: all ten "
             f"body masses ({masses}); cushion stiffness: {', '.join(f'`{n}`' for n in CUSHION_K)}; rib "
             "stiffness `rib_k_npm`; webbing EA `ea_n`.", ""] + _table(head, rows) + notes + [""])


def sec_margins(r: Results, pulses) -> list[str]:
    import math

    designs = [(p, r.design(f"design/{label(p)}"), r.design(f"design-int/{label(p)}")) for p in pulses]
    designs = [x for x in designs if x[1] is not None]
    if not designs:
        return ["## Design margins", "", "n/a (no design ran)", ""]

    def hz(w):
        return "none" if w is None or not math.isfinite(float(w)) else f"{float(w) / (2 * math.pi):.1f} Hz"

    def gains(d):
        c = d["controller"]
        return round(c["k_n_per_mps"], 9), round(c["kp_n_per_mps2"], 9)

    same = len({gains(d) for _, d, _ in designs}) == 1
    p0, d, di = designs[0]
    s = d["meta"]["settings"]
    rows = []
    for name, dd, m in (("PI (firmware)", d, s["margins"]),
                        ("pure integral (`--integral-only`)", di, _get(di, "meta", "settings", "margins")),
                        ("paper K, pure integral", None, s["paper_k_margins"])):
        if m is None:
            rows.append([name] + ["n/a"] * 6)
            continue
        k = s["paper_k_n_per_mps"] if dd is None else dd["controller"]["k_n_per_mps"]
        kp = 0.0 if dd is None else dd["controller"]["kp_n_per_mps2"]
        stable = m["stable"] if isinstance(m["stable"], bool) else str(m["stable"]).lower() == "true"
        rows.append([name, f"{k:.4g}", f"{kp:.3g}", _g(m["gm_db"], "{:.1f} dB"),
                     _g(m["pm_deg"], "{:.1f} deg"),
                     f"{hz(m.get('w_pc_rps'))} / {hz(m.get('w_gc_rps'))}",
                     f"{'stable' if stable else '**unstable**'}, rho {m['rho_cl']:.4f}"])
    return (["## Design margins", "",
             "`activebelt design --pulse P` (PI) and `--integral-only`; loop broken at the actuator input, "
             "lifted to the 200 us encoder period (the design file's `margin_definitions`). K is the largest "
             "gain whose pure integral loop keeps GM >= 6 dB and PM >= 40 deg; Kp the one with the largest "
             "GM at that K. "
             + (f"The gains are the same for every pulse of this run (the design of `{p0}` shown)."
                if same else f"The gains differ between pulses; the design of `{p0}` is shown."),
             ""]
            + _table(["controller", "K (N/(m/s))", "Kp (N/(m/s^2))", "GM", "PM",
                      "phase / gain crossover", "closed loop (spectral radius per 200 us)"], rows)
            + [f"K rule: {s['k_rule']}.", "", f"Kp rule: {s['kp_rule']}.", ""])


def sec_sil(r: Results) -> list[str]:
    import numpy as np

    a, b = r.trace("sil/ncap56"), r.trace("ctrl/ncap56")
    s = r.summary("sil/ncap56")
    if a is None or b is None or s is None:
        return ["## Software-in-the-loop against the in-process loop", "", "n/a (a run failed)", ""]
    n = min(len(a["time_s"]), len(b["time_s"]))
    da = a["a_chest_mps2"][:n] - b["a_chest_mps2"][:n]
    df = a["f_belt_n"][:n] - b["f_belt_n"][:n]

    def changes(t):
        st = t["state"][:n]
        return [(int(i), int(st[i - 1]), int(st[i])) for i in np.flatnonzero(np.diff(st)) + 1]

    same = changes(a) == changes(b)
    return (["## Software-in-the-loop against the in-process loop", "",
             "`activebelt sil --pulse ncap56 --bus virtual --design D` (lock-step, the frames over "
             "python-can's virtual bus) against `activebelt simulate --restraint controlled --design D` "
             "(the same design, in one process, no CAN quantization).", ""]
            + _table(["figure", "value"],
                     [["rows compared", f"{n} (SIL {len(a['time_s'])}, in-process {len(b['time_s'])})"],
                      ["a_chest RMSE / max difference", f"{np.sqrt(np.mean(da * da)):.3g} / "
                                                         f"{np.max(np.abs(da)):.3g} m/s^2"],
                      ["belt force max difference", f"{np.max(np.abs(df)):.3g} N"],
                      ["a3ms SIL / in-process",
                       f"{s['chest_a3ms_g']:.2f} / "
                       f"{_g(_get(r.summary('ctrl/ncap56'), 'chest_a3ms_g'), '{:.2f}')} g"],
                      ["same state transitions (tick, from, to)", "yes" if same else "**no**"],
                      ["controller final state", str(_get(s, "controller", "final_state"))]]))


def sec_budget(r: Results) -> list[str]:
    text = r.stdout("budget")
    try:
        b = json.loads(text) if text else None
    except ValueError:
        b = None
    if b is None:
        return ["## Timing budget", "", "n/a (`activebelt budget --json` failed)", ""]
    frames = [[f["name"], f"0x{f['frame_id']:03X}", f"{f['period_s'] * 1e6:.0f} us",
               f"{f['tx_time_s'] * 1e6:.2f} us", f"{f['wcrt_s'] * 1e6:.1f} us",
               "yes" if f["ok"] else "**no**"]
              for f in b["frames"]]
    ex = []
    for key, name in (("step_time_us", "Python `Core.step`"),
                      ("node_cycle_us", "controller-node cycle (virtual CAN)"),
                      ("c_step_us", "generated C step (double)"),
                      ("c_step_f32_us", "generated C step (float32)")):
        s = b[key]
        ex.append([name, f"{s['median']:.2f}", f"{s['p99']:.2f}", f"{s['p999']:.2f}", f"{s['max']:.1f}",
                   f"{100 * s['p999'] / b['period_us']:.1f} %"])
    lc = b["latency_chain"]
    load = r.jobs["budget"].load_1min
    return (["## Timing budget", "",
             "`activebelt budget --json`, run after every other command of this run, alone among them"
             + (f" (the machine's 1-min load average as it started: {load:.1f} on {os.cpu_count()} cores; "
                "execution times on a busy machine have long tails)" if load is not None else "")
             + ". Bus: worst-case load "
             f"{100 * b['bus_load_worst_case']:.1f} %, schedulable: "
             f"{'yes' if b['schedulable'] else '**no**'}.", ""]
            + _table(["frame", "id", "period", "transmission", "worst-case response", "meets period"], frames)
            + _table(["execution time (us)", "median", "p99", "p99.9", "max", "p99.9 / 100 us"], ex)
            + [f"Latency chain: encoder sample -> core {lc['core_tick']} tick(s); core -> actuator "
               f"{lc['command_delay_ticks']} tick(s) (the design assumes "
               f"{lc['assumed_command_delay_ticks']}: "
               f"{'ok' if lc['command_delay_ok'] else '**exceeded**'}); end to end "
               f"{lc['end_to_end_s'] * 1e6:.0f} us.", ""])


def sec_bench(r: Results, jobs: list[Job]) -> list[str]:
    out = ["## Benchmarks", "", "`benchmarks/bench_*.py`, each run alone; their own output:", ""]
    for j in jobs:
        if j.name.startswith("bench/"):
            text = r.stdout(j.name)
            load = "" if j.load_1min is None else f" (1-min load average as it started: {j.load_1min:.1f})"
            out += [f"`{j.name.split('/', 1)[1]}.py`{load}:", "", "```", (text or "n/a (failed)").rstrip(),
                    "```", ""]
    return out


def plot_pulse(r: Results, spec: str, path: Path) -> bool:
    """Chest acceleration (passive, PI, pure integral, reference), estimate against truth, belt force."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rt.enums import TICK_S
    from sim.common.constants import G0
    from sim.injury.metrics import cfc_filter

    lab = label(spec)
    bp_path = r.work / f"best-passive/{lab}/trace.csv"
    tc, ti = r.trace(f"ctrl/{lab}"), r.trace(f"int/{lab}")
    bp = r._json(f"best-passive/{lab}/result.json")
    if tc is None or ti is None or bp is None:
        return False
    from sim.crash.trace import read_trace_csv

    tp = read_trace_csv(bp_path)
    fig, ax = plt.subplots(3, 1, figsize=(7.5, 8), sharex=True)
    for t, name, style in ((tp, f"best passive ({bp['load_limit_n'] / 1e3:.1f} kN)", "C7"), (tc, "PI", "C0"),
                           (ti, "pure integral", "C1")):
        ax[0].plot(t["time_s"] * 1e3, cfc_filter(t["a_chest_mps2"], TICK_S, 180.0) / G0, style, label=name)
        ax[2].plot(t["time_s"] * 1e3, t["f_belt_n"] / 1e3, style, label=name)
    ax[0].plot(tc["time_s"] * 1e3, tc["a_ref_mps2"] / G0, "k--", lw=1, label="a_ref")
    ax[0].set_ylabel("chest accel CFC 180 [g]")
    ax[1].plot(tc["time_s"] * 1e3, tc["a_chest_mps2"] / G0, "C0", label="PI run: plant")
    ax[1].plot(tc["time_s"] * 1e3, tc["a_chest_est_mps2"] / G0, "C3:", label="PI run: observer estimate")
    ax[1].set_ylabel("chest accel [g]")
    ax[2].set_ylabel("belt force [kN]")
    ax[2].set_xlabel("time [ms]")
    ax[0].set_title(title(spec))
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=72, metadata={"Software": None})
    plt.close(fig)
    return True


def write_document(opts, jobs: list[Job], work: Path, doc: Path, run: dict) -> None:
    """The document from the run's files; ``run`` is what :func:`save_run` keeps (revisions, wall time)."""
    wall_s = run["wall_s"]
    r = Results(work, jobs)
    pulses = ("ncap56",) if opts.quick else BUILTIN + UNTUNED
    builtin = ("ncap56",) if opts.quick else BUILTIN
    untuned = () if opts.quick else UNTUNED
    args = " ".join(a for a in ("--quick" if opts.quick else "", "--with-bound" if opts.with_bound else "",
                                "--with-bench" if opts.with_bench else "",
                                f"--actuator {opts.actuator}" if opts.actuator else "") if a)
    make = "make results" + (f" RESULTS_ARGS='{args}'" if args else "")
    n_ok = sum(j.ok for j in jobs)
    lines = ["# Results", "",
             f"Generated by `{make}` (`python benchmarks/results.py{(' ' + args) if args else ''}`); do not "
             "edit by hand: every figure below comes from that run. "
             + ("**Quick mode: one pulse and few cases, for development.** " if opts.quick else "")
             + f"{n_ok} of {len(jobs)} commands succeeded, {opts.jobs} at a time, in {wall_s / 60:.1f} min.",
             ""]
    lines += machine_facts(run["rev_start"], run["rev_end"]) + [""]
    lines += ["Criteria (tests/test_closed_loop.py): peak chest acceleration (CFC 180) <= 1.15 a_opt; a3ms "
              "at least 15 % below the best passive belt (load limiter 2-10 kN in 0.5 kN steps, no "
              "pretensioner, the lowest a3ms keeping the excursion <= 0.2 m); chest excursion <= 0.2 m; belt "
              "force and command within [0, 16 kN]. a_opt is the design's reference level "
              "(`activebelt profile`, from the detection time).", ""]
    lines += sec_passive(r, builtin) + sec_linear(r, builtin)
    intro = ("Designed for each pulse (`activebelt design --pulse P`, PI controller) against the best "
             "passive belt, with the paper's pure integral controller at the same K (`activebelt design "
             "--integral-only`) beside it; every run `activebelt simulate --restraint controlled "
             "--design D`, sensor-noise seed 1.")
    lines += sec_controlled(r, builtin, "## Controlled against the best passive belt", intro)
    lines += sec_limits(r, builtin)
    if untuned:
        lines += sec_controlled(r, untuned, "## Pulses not used for tuning",
                                "The same comparison on two pulse shapes that played no part in choosing the "
                                "controller.")
        lines += sec_limits(r, untuned)
    lines += sec_injury(r, pulses) + sec_feedback(r, pulses, opts.with_bound) + sec_observer(r, pulses)
    lines += sec_compare(r, pulses)
    lines += sec_robust(r, ("ncap56",) if opts.quick else ROBUST_PULSES,
                        QUICK_ROBUST if opts.quick else ROBUST_CASES)
    lines += sec_margins(r, pulses)
    if not opts.quick:
        lines += sec_sil(r)
    lines += sec_budget(r)
    if opts.with_bench:
        lines += sec_bench(r, jobs)
    plots = doc.parent / "results"
    plots.mkdir(parents=True, exist_ok=True)
    figs = []
    for spec in pulses:
        png = plots / f"{label(spec)}.png"
        if plot_pulse(r, spec, png):
            figs.append(f"![{title(spec)}](results/{png.name})")
    if figs:
        lines += ["## Plots", "",
                  "Per pulse: chest acceleration of the best passive belt, the PI and the pure integral loop "
                  "with the reference; the PI run's observer estimate against the plant; the belt force.", ""]
        lines += [ln for f in figs for ln in (f, "")]
    failed = [j for j in jobs if not j.ok]
    if failed:
        lines += ["## Failures", ""] + [f"- `{j.name}` ({j.note or f'exit status {j.rc}'}): "
                                          f"`{_shown(j, work)}`" for j in failed] + [""]
    lines += ["## Commands run", "", "<details><summary>" + f"{len(jobs)} commands</summary>", "", "```"]
    lines += [_shown(j, work) for j in jobs] + ["```", "", "</details>", ""]
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text("\n".join(lines))


def _shown(job: Job, work: Path) -> str:
    """The command as a person would type it: ``activebelt ...`` and paths relative to the checkout."""
    argv = list(job.argv)
    if argv[:2] == [sys.executable, "-m"]:
        argv = ["activebelt"] + argv[3:]
    elif argv and argv[0] == sys.executable:
        argv = ["python"] + argv[1:]
    out = []
    for a in argv:
        try:
            a = str(Path(a).resolve().relative_to(ROOT)) if "/" in a else a
        except ValueError:
            pass
        out.append(a if a and all(c.isalnum() or c in "-_./=:,+" for c in a) else repr(a))
    return " ".join(out)


# ------------------------------------------------------------------------------------------- main


def _jobs_arg(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 1 <= n <= 16:
        raise argparse.ArgumentTypeError(f"{n} is not within 1..16")
    return n


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="benchmarks/results.py", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="one pulse, few cases (development); writes under out/")
    ap.add_argument("--with-bound", action="store_true",
                    help="also `activebelt bound` per built-in pulse (~5 min each)")
    ap.add_argument("--with-bench", action="store_true", help="also benchmarks/bench_*.py, each run alone")
    ap.add_argument("--jobs", type=_jobs_arg, default=2, help="commands at a time (default 2)")
    ap.add_argument("--actuator", default=None, metavar="KIND[:key=value,...]",
                    help="the designs' actuator (`activebelt design --actuator`; default: the command's)")
    ap.add_argument("--rewrite", action="store_true",
                    help="write the document again from the last finished run's files in --work (runs "
                         "nothing; that run's options apply)")
    ap.add_argument("--doc", default=None,
                    help="document to write (default docs/RESULTS.md; --quick: "
                         "out/results-quick/RESULTS.md); plots go to results/ beside it")
    ap.add_argument("--work", default=None,
                    help="folder for the commands' files (default out/results[-quick])")
    ap.add_argument("--part", choices=sorted(PARTS), help=argparse.SUPPRESS)
    ap.add_argument("--pulse", action="append", default=[], help=argparse.SUPPRESS)
    ap.add_argument("--dir", default=None, help=argparse.SUPPRESS)
    return ap


def prepare_work(work: Path) -> None:
    """Empty the work folder, which must be this script's own (marker file) or new."""
    if work.exists():
        if not work.is_dir():
            raise UsageError(f"--work {work} is not a folder")
        if any(work.iterdir()) and not (work / MARKER).exists():
            raise UsageError(f"--work {work} holds files this script did not write; give a new or empty "
                             f"folder")
        shutil.rmtree(work)
    try:
        work.mkdir(parents=True)
        (work / MARKER).write_text("files of benchmarks/results.py; emptied on every run\n")
    except OSError as exc:
        raise UsageError(f"cannot create --work {work}: {exc.strerror or exc}") from None


_RUN_FILE = "run.json"
_OPTIONS = ("quick", "with_bound", "with_bench", "jobs", "actuator")


def save_run(opts, jobs: list[Job], work: Path, rev_start: str, wall_s: float) -> dict:
    """Keep what the document needs besides the commands' files (for ``--rewrite``)."""
    run = {"rev_start": rev_start, "rev_end": git_revision(), "wall_s": wall_s,
           "options": {k: getattr(opts, k) for k in _OPTIONS},
           "jobs": [{"name": j.name, "rc": j.rc, "wall_s": j.wall_s, "note": j.note, "load_1min": j.load_1min}
                    for j in jobs]}
    (work / _RUN_FILE).write_text(json.dumps(run, indent=1) + "\n")
    return run


def load_run(work: Path):
    """The options, jobs (with their outcome) and run facts of the last finished run in ``work``."""
    try:
        run = json.loads((work / _RUN_FILE).read_text())
        saved = {j["name"]: j for j in run["jobs"]}
        opts = argparse.Namespace(**{"actuator": None, **run["options"]})
    except (OSError, ValueError, KeyError, TypeError):
        raise UsageError(f"--rewrite: no finished run in {work} (run without --rewrite first)") from None
    jobs = plan(opts, work)
    if {j.name for j in jobs} != set(saved):
        raise UsageError(f"--rewrite: the run in {work} was planned by another version of this script; "
                         f"run it again")
    for j in jobs:
        s = saved[j.name]
        j.rc, j.wall_s, j.note, j.load_1min = s["rc"], s["wall_s"], s["note"], s["load_1min"]
    return opts, jobs, run


def _terminated(signum, frame):
    raise KeyboardInterrupt  # SIGTERM: the same orderly stop as Ctrl-C (children ended in run_jobs)


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGTERM, _terminated)
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # started in the background by a shell
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        opts = build_parser().parse_args(argv)
        if opts.part:
            if not opts.pulse or opts.dir is None:
                raise UsageError("--part needs --pulse and --dir")
            return run_part(opts.part, opts.pulse, Path(opts.dir))
        suffix = "-quick" if opts.quick else ""
        work = Path(opts.work) if opts.work else ROOT / f"out/results{suffix}"
        doc = Path(opts.doc) if opts.doc else ROOT / ("out/results-quick/RESULTS.md" if opts.quick
                                                      else "docs/RESULTS.md")
        if doc.suffix.lower() != ".md":
            raise UsageError(f"--doc {doc}: expected a .md file")
        work = work.resolve()
        if opts.rewrite:
            opts, jobs, run = load_run(work)
        else:
            prepare_work(work)
            jobs = plan(opts, work)
            t0, rev = time.monotonic(), git_revision()
            run_jobs(jobs, opts.jobs, work)
            run = save_run(opts, jobs, work, rev, time.monotonic() - t0)
        failed = [j for j in jobs if not j.ok]
        # the committed document only ever comes from a complete run: a partial one stays in --work
        target = doc if not failed else work / "RESULTS.md"
        write_document(opts, jobs, work, target, run)
    except UsageError as exc:
        print(f"results: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("results: interrupted", file=sys.stderr)
        return 130
    if failed:
        print(f"results: {len(failed)} of {len(jobs)} commands failed; {doc} left as it was, the partial "
              f"document (failures listed) is {target}", file=sys.stderr)
        return 1
    print(f"results: wrote {doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
