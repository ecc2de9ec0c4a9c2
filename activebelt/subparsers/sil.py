"""``activebelt sil``: one software-in-the-loop crash run over CAN (activebelt.sil_run).

Writes summary.json, trace.csv, frames.log/.blf, plot.png and design.json. The node processes
(``--bus socketcan:...``, ``vm``) run in another folder, so every path option is made absolute
here, once, before anything uses it.
"""

from __future__ import annotations

from pathlib import Path

from activebelt.options import add_actuator, add_key, add_precrash, resolve_actuator, seed
from hil.bus import SPEC_HELP
from sim.loop.firmware_side import CONTROLLERS


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("sil", help="software-in-the-loop crash run over CAN")
    p.add_argument("--pulse", default="ncap56")
    p.add_argument(
        "--bus", default="auto", help=SPEC_HELP
    )
    p.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime"))
    p.add_argument("--design", default=None,
                   help="design.json (default: the one crash-agnostic design, made now)")
    add_actuator(p)
    add_precrash(p)
    p.add_argument("--faults", default="", help="fault injection spec (see hil/faults.py)")
    p.add_argument("--seed", type=seed, default=1, help="sensor-noise seed (integer >= 0)")
    p.add_argument("--controller", default="python", choices=CONTROLLERS,
                   help="the controller node's core: the rt Python core or the generated C core (built with "
                        "gcc on first use); summary.json names it (controller.controller_impl)")
    add_key(p)
    p.add_argument("--out", required=True)
    p.set_defaults(func=run)


def _absolute(path: str | None) -> str | None:
    """``path`` made absolute; None and a blank path as they are (their checks name them)."""
    return path if path is None or not path.strip() else str(Path(path).expanduser().resolve())


def run(args) -> int:
    """Design (or read ``args.design``), run the SIL on ``args.bus``, write the files, print the brief."""
    import json

    from activebelt.options import announce_design, design_kind, design_target, resolve_key, resolve_precrash
    from activebelt.sil_run import run_sil
    from hil import lockstep as ls
    from hil.bus import parse_bus_spec
    from hil.faults import parse_faults
    from hil.runner import SilRun, absolute_pulse_spec
    from rt.errors import InputError
    from sim.common.run_folder import RunFolder
    from sim.crash.pulses import parse_pulse
    from sim.design.design_file import design_actuator, design_for, design_text
    from sim.loop.firmware_side import use_controller
    from sim.model.plant import DesignModel

    controller = getattr(args, "controller", "python")  # callers that build args by hand may omit it
    if controller == "c":
        import sim.codegen.c_firmware  # noqa: F401 (registers the C core for FirmwareSide)
    pulse_spec, design_arg = absolute_pulse_spec(args.pulse), _absolute(args.design)
    folder = RunFolder(_absolute(args.out))  # checks the path only: a failed check leaves nothing
    if args.mode not in ("lockstep", "realtime"):
        raise InputError(f"--mode {args.mode!r}: expected lockstep or realtime")
    spec = parse_bus_spec(args.bus)
    if spec.notice:
        print(f"activebelt: {spec.notice}")
    key, key_path, key_text = resolve_key(getattr(args, "key", None))  # before anything runs
    faults = parse_faults(args.faults)  # bad specs fail before the (slow) design and any file
    for direction in ls.DIRECTIONS:  # frame and signal names are checked by the injectors
        ls.make_link(faults, direction, args.seed, key)
    actuator = resolve_actuator(args.actuator, design_arg)  # a bad spec fails before the (slow) design
    precrash = resolve_precrash(args.precrash)
    pulse = parse_pulse(pulse_spec)
    target = design_target(pulse, design_arg, args.design_per_pulse)
    plant_model = DesignModel()
    announce_design(target, pulse.name, design_arg, plant_model, actuator)
    design = design_for(target, plant=plant_model, path=design_arg, actuator=actuator)
    actuator = design_actuator(design)
    kind = design_kind(design, pulse.name)
    with folder:
        design_path = folder.write_text("design.json", design_text(design))  # the node processes load it
        run = SilRun(pulse_spec, design, design_path=design_path, faults_spec=args.faults, seed=args.seed,
                     mode=args.mode, bus=spec.describe(), precrash=precrash.text, key_path=key_path)
        # the controller node's FirmwareSide runs this core, in this process or in the node processes
        # (they inherit the setting)
        with use_controller(controller):
            _trace, s = run_sil(run, folder, bus_kind=spec.kind, bus_text=spec.describe(),
                                plant_model=plant_model)
    keys = ("bus", "mode", "peak_chest_accel_g", "chest_a3ms_g", "chest_excursion_max_m", "belt_force_max_n",
            "wall_s")
    brief = {"actuator": actuator.label, "design_kind": kind, "precrash": precrash.text,
             **{k: s[k] for k in keys if k in s}}
    brief["final_state"] = s["controller"]["final_state"]
    brief["controller_impl"] = s["controller"].get("controller_impl", controller)
    brief["secoc_key"] = key_text
    print(json.dumps(brief))
    return 0
