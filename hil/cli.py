"""The ``activebelt`` command line: a thin layer over pure functions of sim, rt and hil.

Every bad input ends in one line ``activebelt: error: ...`` on stderr and exit status 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sim.errors import InputError
from sim.files import output_folder


def write_run(out: Path, trace, summary: dict, plant=None, title: str = "") -> None:
    """summary.json, trace.csv and plot.png of one run."""
    from sim.plot import plot_run

    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    trace.write_csv(out / "trace.csv")
    plot_run(trace, out / "plot.png", plant=plant, title=title)


def run_summary(trace, pulse) -> dict:
    from sim.metrics import injury_summary

    s = injury_summary(
        trace.time_s,
        trace.a_chest_mps2,
        trace.chest_deflection_m,
        trace.chest_excursion_m,
        trace.x_belt_m,
        trace.f_belt_n,
    )
    s.update({k: v for k, v in trace.meta.items() if isinstance(v, str | int | float | bool)})
    s["pulse_description"] = pulse.description
    s["pulse_delta_v_mps"] = pulse.delta_v_mps
    s["pulse_te_s"] = pulse.te_s
    return s


def varied_plant(specs: list[str] | None):
    """The plant with ``--plant-param NAME=VALUE`` / ``NAME=xFACTOR`` changes, or None for none.

    The equilibrium is solved here, so that a change the model cannot stand (a negative mass, a
    seat that cannot carry the occupant) is an InputError naming the changes, not a traceback.
    """
    from sim.model.params import load_params
    from sim.model.plant import DesignModel

    if not specs:
        return None
    base = load_params()
    values = base.as_dict()
    changes = {}
    for spec in specs:
        name, eq, text = spec.partition("=")
        name, text = name.strip(), text.strip()
        if not eq or not name or not text:
            raise InputError(f"--plant-param {spec!r}: expected NAME=VALUE or NAME=xFACTOR")
        if name not in values:
            raise InputError(f"--plant-param {spec!r}: unknown plant parameter '{name}' "
                             f"(the names are the flattened keys of sim/params/hybrid3_50th.toml)")
        try:
            changes[name] = float(text[1:]) * values[name] if text[0] in "xX" else float(text)
        except ValueError:
            raise InputError(f"--plant-param {spec!r}: {text!r} is not a number or xFACTOR") from None
    plant = DesignModel(base.replace(**changes))  # checks each value by its unit (finite, sign)
    label = ", ".join(f"{k}={v:g}" for k, v in changes.items())
    try:
        plant.equilibrium()
    except (RuntimeError, FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        raise InputError(f"plant with {label}: {exc}") from None
    return plant, label


def cmd_simulate(args) -> int:
    from sim.model.plant import DesignModel
    from sim.pulses import parse_pulse
    from sim.restraint import Controlled, parse_restraint
    from sim.simulate import simulate

    pulse = parse_pulse(args.pulse)
    restraint = parse_restraint(args.restraint)
    if args.feedback != "estimate" and not isinstance(restraint, Controlled):
        raise InputError("--feedback applies to --restraint controlled only")
    varied = varied_plant(args.plant_param)
    out = output_folder(args.out)
    plant = DesignModel()
    run_plant = plant if varied is None else varied[0]
    if isinstance(restraint, Controlled):
        from sim.closed_loop import run_closed_loop
        from sim.design.design_file import design_for

        if args.model != "nonlinear":
            raise InputError("--restraint controlled runs on the nonlinear plant only")
        # the design is made for (or checked against) the NOMINAL plant; a varied plant is the
        # mismatch the controller meets
        design = design_for(pulse, plant=plant, path=args.design)
    try:
        if isinstance(restraint, Controlled):
            trace = run_closed_loop(pulse, design, plant=run_plant, seed=args.seed, feedback=args.feedback)
        else:
            trace = simulate(pulse, restraint, model=args.model, plant=run_plant)
    except FloatingPointError as exc:
        if varied is None:
            raise
        raise InputError(f"the run on the plant with {varied[1]} failed: {exc} (the fixed-step "
                         f"integrator cannot carry this plant)") from None
    if varied is not None:
        trace.meta["plant_changes"] = varied[1]
    summary = run_summary(trace, pulse)
    write_run(out, trace, summary, plant=plant)
    print(
        json.dumps(
            {
                k: summary[k]
                for k in (
                    "peak_chest_accel_g",
                    "chest_a3ms_g",
                    "chest_deflection_max_mm",
                    "chest_excursion_max_m",
                    "belt_force_max_n",
                )
            }
        )
    )
    return 0


def cmd_profile(args) -> int:
    from sim.profile import profile_from_pulse
    from sim.pulses import parse_pulse

    pulse = parse_pulse(args.pulse)
    kw = {"s0_m": args.s0, "s1_m": args.s1}
    if args.te is not None:
        kw["te_s"] = args.te
    prof = profile_from_pulse(pulse, **kw)
    d = prof.to_dict()
    if args.json:
        print(json.dumps(d))
    else:
        print(
            f"a_opt = {d['a_opt_mps2']:.1f} m/s^2, t1 = {d['t1_s'] * 1e3:.1f} ms, "
            f"t2 = {d['t2_s'] * 1e3:.1f} ms, te = {d['te_s'] * 1e3:.1f} ms, "
            f"max dx = {d['max_dx_m'] * 1e3:.1f} mm"
        )
    return 0


def cmd_bound(args) -> int:
    """Best belt-force history on the design model (sim.force_bound): force.csv, summary, plot."""
    from sim.closed_loop import best_passive_belt
    from sim.design.design_file import TS_S, DesignSettings, detection_tick
    from sim.force_bound import check_options, force_bound
    from sim.model.plant import DesignModel
    from sim.profile import profile_from_pulse
    from sim.pulses import parse_pulse

    pulse = parse_pulse(args.pulse)
    check_options(pulse, s0_m=args.s0, knot_s=args.knot_s, max_evals=args.max_evals,
                  deflection_max_m=args.deflection_max_m)
    settings = DesignSettings(s0_m=args.s0)
    # the force may change from the firmware's detection tick on (a pulse it never detects: error)
    t_det = float(pulse.t_s[0]) + detection_tick(pulse, settings) * TS_S
    try:  # the design's a_opt (reference from the detection tick), as the closed-loop criteria use
        a_opt_g = profile_from_pulse(pulse, s0_m=args.s0, t0_s=t_det).a_opt_mps2 / 9.80665
    except InputError:  # no feasible reference in this space: no controller start either
        a_opt_g = None
    out = output_folder(args.out)
    plant = DesignModel()
    ll, tr_p, sp = best_passive_belt(pulse, plant, s0_m=args.s0)
    starts = [("passive", tr_p)]
    if args.warm == "passive+controlled" and a_opt_g is not None:
        from sim.closed_loop import run_closed_loop
        from sim.design.design_file import make_design

        design = make_design(pulse, plant=plant, settings=settings)
        starts.append(("controlled", run_closed_loop(pulse, design, plant=plant)))
    b = force_bound(pulse, plant=plant, s0_m=args.s0, knot_s=args.knot_s, max_evals=args.max_evals,
                    deflection_max_m=args.deflection_max_m, t_start_s=t_det,
                    warm_starts=[(tr.time_s, tr.f_belt_n) for _, tr in starts])
    np.savetxt(out / "force.csv", np.column_stack([b.time_s, b.f_belt_n]), delimiter=",",
               header="time_s,f_belt_n", comments="", fmt="%.9g")
    summary = run_summary(b.trace, pulse)
    summary.update({"objective_g": b.objective_g, "warm_objective_g": b.warm_objective_g,
                    "n_eval": b.n_eval, "knot_s": args.knot_s, "s0_m": args.s0, "t_start_s": t_det,
                    "deflection_max_m": args.deflection_max_m, "warm_start": starts[b.start][0],
                    "best_passive_load_limit_n": ll, "best_passive_a3ms_g": sp["chest_a3ms_g"],
                    "a_opt_g": a_opt_g})
    write_run(out, b.trace, summary, plant=plant, title=f"force bound, {pulse.name}")
    keys = ("chest_a3ms_g", "peak_chest_accel_g", "chest_excursion_max_m", "chest_deflection_max_mm",
            "best_passive_a3ms_g", "a_opt_g", "n_eval", "warm_start")
    print(json.dumps({k: summary[k] for k in keys}))
    return 0


def _seed(text: str) -> int:
    """A sensor-noise seed: an integer >= 0 (numpy's SeedSequence takes no negative seeds)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} is negative")
    return v


def _lazy(module: str, func: str):
    def run(args):
        import importlib

        return getattr(importlib.import_module(module), func)(args)

    return run


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="activebelt", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="one crash run of the design model")
    p.add_argument(
        "--pulse", required=True, help="built-in name, shape:dv_kph=..,duration_ms=.., CSV or ISO-MME path"
    )
    p.add_argument(
        "--restraint",
        default="passive",
        help="passive[:load_limit_kn=..,pretensioner_mm=..] | open-loop:FILE.csv | controlled",
    )
    p.add_argument("--model", default="nonlinear", choices=("nonlinear", "linear"))
    p.add_argument(
        "--design", default=None, help="design.json for --restraint controlled (default: designed now)"
    )
    p.add_argument("--seed", type=_seed, default=1, help="sensor-noise seed (integer >= 0)")
    p.add_argument("--plant-param", action="append", metavar="NAME=VALUE|NAME=xFACTOR",
                   help="run on a plant with this parameter changed (repeatable); a controlled run keeps "
                        "the design of the nominal plant (robustness)")
    p.add_argument("--feedback", default="estimate", choices=("estimate", "true"),
                   help="controlled: integrate the observer's estimate (firmware) or the plant's true "
                        "chest acceleration (diagnosis)")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("profile", help="optimal chest-deceleration reference for a pulse")
    p.add_argument("--pulse", required=True)
    p.add_argument("--s0", type=float, default=0.2, help="forward space S0, m")
    p.add_argument("--s1", type=float, default=1e-3, help="rearward space S1, m")
    p.add_argument(
        "--te", type=float, default=None, help="end time te, s (default: minimum vehicle velocity)"
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_profile)

    p = sub.add_parser("bound", help="lowest chest deceleration any belt force achieves (optimal control)")
    p.add_argument("--pulse", required=True)
    p.add_argument("--s0", type=float, default=0.2, help="forward space S0 for the chest excursion, m")
    p.add_argument("--knot-s", type=float, default=0.004, help="knot spacing of the force history, s")
    p.add_argument("--max-evals", type=int, default=3000, help="crash runs the search may use (~35 ms each)")
    p.add_argument("--deflection-max-m", type=float, default=None,
                   help="chest deflection limit, m (default: free)")
    p.add_argument("--warm", default="passive+controlled", choices=("passive", "passive+controlled"),
                   help="warm starts: the best passive belt, and the controller's run (a design, ~15 s)")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_bound)

    p = sub.add_parser("design", help="observer and controller design -> design.json")
    p.add_argument("--pulse", default="ncap56", help="pulse whose reference profile the design carries")
    p.add_argument("--out", required=True)
    p.add_argument("--payout-bias-m", type=float, default=0.0,
                   help="observer pay-out bias state: random-walk step std per tick, m (0: none; "
                        "1e-3 for estimation-only use, see sim/design/observer.py)")
    p.add_argument("--integral-only", action="store_true",
                   help="Kp = 0: the paper's pure integral controller (default: PI, Kp by the "
                        "gain-margin rule of sim/design/controller.py)")
    p.set_defaults(func=_lazy("sim.design.cli", "cmd_design"))

    p = sub.add_parser("sil", help="software-in-the-loop crash run over CAN")
    p.add_argument("--pulse", default="ncap56")
    p.add_argument(
        "--bus", default="auto", help="auto | virtual | socketcan:CHANNEL | vm | INTERFACE:CHANNEL"
    )
    p.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime"))
    p.add_argument("--design", default=None)
    p.add_argument("--faults", default="", help="fault injection spec (see hil/faults.py)")
    p.add_argument("--seed", type=_seed, default=1, help="sensor-noise seed (integer >= 0)")
    p.add_argument("--out", required=True)
    p.set_defaults(func=_lazy("hil.sil_cli", "cmd_sil"))

    p = sub.add_parser("codegen", help="C and Python coefficient tables from a design")
    p.add_argument("--design", default=None)
    p.add_argument("--out", required=True)
    p.set_defaults(func=_lazy("sim.codegen.cli", "cmd_codegen"))

    p = sub.add_parser("budget", help="bus load, response times and execution-time budget")
    p.add_argument("--json", action="store_true")
    p.add_argument("--steps", type=int, default=100_000)
    p.set_defaults(func=_lazy("hil.budget", "cmd_budget"))
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"activebelt: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("activebelt: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
