"""``activebelt bound``: the best belt-force history on the design model (sim.force_bound).

Writes force.csv (``time_s,f_belt_n``, which ``--restraint open-loop:`` takes), summary.json,
trace.csv and plot.png.
"""

from __future__ import annotations

BRIEF_KEYS = ("chest_a3ms_g", "peak_chest_accel_g", "chest_excursion_max_m", "chest_deflection_max_mm",
              "best_passive_a3ms_g", "a_opt_g", "n_eval", "warm_start")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("bound",
                              help="lowest chest deceleration any belt force achieves (optimal control)")
    p.add_argument("--pulse", required=True)
    p.add_argument("--s0", type=float, default=0.2, help="forward space S0 for the chest excursion, m")
    p.add_argument("--knot-s", type=float, default=0.004, help="knot spacing of the force history, s")
    p.add_argument("--max-evals", type=int, default=3000, help="crash runs the search may use (~35 ms each)")
    p.add_argument("--deflection-max-m", type=float, default=None,
                   help="chest deflection limit, m (default: free)")
    p.add_argument("--warm", default="passive+controlled", choices=("passive", "passive+controlled"),
                   help="warm starts: the best passive belt, and the controller's run (a design, ~15 s)")
    p.add_argument("--out", required=True)
    p.set_defaults(func=run)


def run(args) -> int:
    """Search the force history for ``args.pulse``; write the files and print the brief figures."""
    import numpy as np

    from activebelt.reporting import brief, run_summary, write_run
    from rt.enums import TICK_S
    from sim.closed_loop import best_passive_belt, run_closed_loop
    from sim.design.design_file import DesignSettings, detection_tick, make_design
    from sim.errors import InputError
    from sim.force_bound import check_options, force_bound
    from sim.metrics import G0
    from sim.model.plant import DesignModel
    from sim.profile import profile_from_pulse
    from sim.pulses import parse_pulse
    from sim.run_folder import RunFolder

    pulse = parse_pulse(args.pulse)
    check_options(pulse, s0_m=args.s0, knot_s=args.knot_s, max_evals=args.max_evals,
                  deflection_max_m=args.deflection_max_m)
    settings = DesignSettings(s0_m=args.s0)
    # the force may change from the firmware's detection tick on (a pulse it never detects: error)
    t_det = float(pulse.t_s[0]) + detection_tick(pulse, settings) * TICK_S
    try:  # the design's a_opt (reference from the detection tick), as the closed-loop criteria use
        a_opt_g = profile_from_pulse(pulse, s0_m=args.s0, t0_s=t_det).a_opt_mps2 / G0
    except InputError:  # no feasible reference in this space: no controller start either
        a_opt_g = None
    folder = RunFolder(args.out)  # checks the path only: a failed search leaves nothing
    plant = DesignModel()
    ll, tr_p, sp = best_passive_belt(pulse, plant, s0_m=args.s0)
    starts = [("passive", tr_p)]
    if args.warm == "passive+controlled" and a_opt_g is not None:
        design = make_design(pulse, plant=plant, settings=settings)
        starts.append(("controlled", run_closed_loop(pulse, design, plant=plant)))
    b = force_bound(pulse, plant=plant, s0_m=args.s0, knot_s=args.knot_s, max_evals=args.max_evals,
                    deflection_max_m=args.deflection_max_m, t_start_s=t_det,
                    warm_starts=[(tr.time_s, tr.f_belt_n) for _, tr in starts])
    summary = run_summary(b.trace, pulse)
    summary.update({"objective_g": b.objective_g, "warm_objective_g": b.warm_objective_g,
                    "n_eval": b.n_eval, "knot_s": args.knot_s, "s0_m": args.s0, "t_start_s": t_det,
                    "deflection_max_m": args.deflection_max_m, "warm_start": starts[b.start][0],
                    "best_passive_load_limit_n": ll, "best_passive_a3ms_g": sp["chest_a3ms_g"],
                    "a_opt_g": a_opt_g})
    force = np.column_stack([b.time_s, b.f_belt_n])
    with folder:
        folder.write_with("force.csv", lambda p: np.savetxt(p, force, delimiter=",", header="time_s,f_belt_n",
                                                            comments="", fmt="%.9g"))
        write_run(folder, b.trace, summary, plant=plant, title=f"force bound, {pulse.name}")
    print(brief(summary, BRIEF_KEYS))
    return 0
