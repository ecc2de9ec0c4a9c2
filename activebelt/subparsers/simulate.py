"""``activebelt simulate``: one crash run of the design model -> summary.json, trace.csv, plot.png."""

from __future__ import annotations

from activebelt.options import add_actuator, add_key, add_precrash, resolve_actuator, seed
from sim.loop.firmware_side import CONTROLLERS


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("simulate", help="one crash run of the design model")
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
        "--design", default=None,
        help="design.json for --restraint controlled (default: the one crash-agnostic design, made now)"
    )
    add_actuator(p)
    add_precrash(p)
    p.add_argument("--seed", type=seed, default=1, help="sensor-noise seed (integer >= 0)")
    p.add_argument("--plant-param", action="append", metavar="NAME=VALUE|NAME=xFACTOR",
                   help="run on a plant with this parameter changed (repeatable); a controlled run keeps "
                        "the design of the nominal plant (robustness)")
    p.add_argument("--feedback", default="estimate", choices=("estimate", "true"),
                   help="controlled: integrate the observer's estimate (firmware) or the plant's true "
                        "chest acceleration (diagnosis)")
    p.add_argument("--controller", default="python", choices=CONTROLLERS,
                   help="controlled: the firmware core that runs, the rt Python core or the generated C core "
                        "(built with gcc on first use)")
    add_key(p)
    p.add_argument("--out", required=True)
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``args.pulse`` with ``args.restraint`` on the nominal or varied plant; print the brief figures."""
    from activebelt.options import announce_design, design_kind, design_target, resolve_key, resolve_precrash
    from activebelt.reporting import BRIEF_KEYS, brief, run_summary, write_run
    from rt.errors import InputError
    from sim.common.run_folder import RunFolder
    from sim.crash.pulses import parse_pulse
    from sim.crash.restraint import Controlled, parse_restraint
    from sim.crash.simulate import simulate
    from sim.design.design_file import design_actuator, design_for
    from sim.loop.closed_loop import run_closed_loop
    from sim.loop.firmware_side import use_controller, use_key
    from sim.model.plant import DesignModel
    from sim.model.variation import varied_plant

    controller = getattr(args, "controller", "python")  # callers that build args by hand may omit it
    if controller == "c":
        import sim.codegen.c_firmware  # noqa: F401 (registers the C core for FirmwareSide)
    pulse = parse_pulse(args.pulse)
    restraint = parse_restraint(args.restraint)
    controlled = isinstance(restraint, Controlled)
    if args.feedback != "estimate" and not controlled:
        raise InputError("--feedback applies to --restraint controlled only")
    if controller != "python" and not controlled:
        raise InputError("--controller applies to --restraint controlled only")
    if controller == "c" and args.feedback != "estimate":
        raise InputError("--feedback true needs --controller python (the C core has no feedback override)")
    if args.design is not None and not controlled:
        raise InputError("--design applies to --restraint controlled only")
    if args.actuator is not None and not controlled:
        raise InputError("--actuator applies to --restraint controlled only (a passive belt has its own "
                         "retractor, an open-loop force history an ideal force source)")
    key_arg = getattr(args, "key", None)  # callers that build args by hand may omit it
    for given, option in ((args.precrash is not None, "--precrash"),
                          (args.design_per_pulse, "--design-per-pulse"), (key_arg is not None, "--key")):
        if given and not controlled:
            raise InputError(f"{option} applies to --restraint controlled only")
    key, _key_path, key_text = resolve_key(key_arg) if controlled else (None, None, None)
    actuator = resolve_actuator(args.actuator, args.design) if controlled else None
    precrash = resolve_precrash(args.precrash) if controlled else None
    target = design_target(pulse, args.design, args.design_per_pulse) if controlled else None
    varied = varied_plant(args.plant_param)
    folder = RunFolder(args.out)  # checks the path only: a failed run leaves nothing
    plant = DesignModel()
    run_plant = plant if varied is None else varied[0]
    if controlled:
        if args.model != "nonlinear":
            raise InputError("--restraint controlled runs on the nonlinear plant only")
        # the design is made for (or checked against) the NOMINAL plant; a varied plant is the
        # mismatch the controller meets
        announce_design(target, pulse.name, args.design, plant, actuator)
        design = design_for(target, plant=plant, path=args.design, actuator=actuator)
        actuator = design_actuator(design)
        kind = design_kind(design, pulse.name)
    try:
        if controlled:
            # the loop's FirmwareSide runs this core; both sides sign and verify with this key
            with use_controller(controller), use_key(key):
                trace = run_closed_loop(pulse, design, plant=run_plant, seed=args.seed,
                                        feedback=args.feedback, precrash=precrash)
        else:
            trace = simulate(pulse, restraint, model=args.model, plant=run_plant)
    except FloatingPointError as exc:
        if varied is None:
            raise
        raise InputError(f"the run on the plant with {varied[1]} failed: {exc} (the fixed-step "
                         f"integrator cannot carry this plant)") from None
    if varied is not None:
        trace.meta["plant_changes"] = varied[1]
    if controlled:
        trace.meta.update(actuator=actuator.label, precrash=precrash.text, design_kind=kind,
                          controller_impl=controller, secoc_key=key_text)
    summary = run_summary(trace, pulse)
    title = f"{pulse.name}, {restraint.spec}" + (f", actuator {actuator.label}, {kind}" if controlled else "")
    write_run(folder, trace, summary, plant=run_plant, title=title)  # drawn with the geometry that ran
    print(brief(summary, (*BRIEF_KEYS, "design_kind", "precrash", "controller_impl", "secoc_key")))
    return 0
