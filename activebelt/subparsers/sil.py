"""``activebelt sil``: one software-in-the-loop crash run over CAN (``activebelt.api.sil``).

Writes summary.json, trace.csv, frames.log/.blf, plot.png and design.json. The node processes
(``--bus socketcan:...``, ``vm``) run in another folder, so every path is made absolute once, before
anything uses it (``--out`` here, the pulse and the design file by ``activebelt.api.run_spec``).
"""

from __future__ import annotations

from pathlib import Path

from activebelt.options import add_actuator, add_key, add_precrash, seed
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

    from activebelt.api import announce, run_spec, sil, write_run_folder
    from hil.bus import parse_bus_spec
    from sim.common.run_folder import RunFolder

    folder = RunFolder(_absolute(args.out))  # checks the path only: a failed check leaves nothing
    bus = parse_bus_spec(args.bus)
    if bus.notice:
        print(f"activebelt: {bus.notice}")
    spec = run_spec(pulse=args.pulse, restraint="controlled", design=args.design,
                    design_per_pulse=args.design_per_pulse, actuator=args.actuator, precrash=args.precrash,
                    seed=args.seed, bus=bus, mode=args.mode, faults=args.faults,
                    # callers that build args by hand may omit these two
                    controller=getattr(args, "controller", "python"), key=getattr(args, "key", None))
    announce(spec)
    with folder:
        result = sil(spec, folder)
        s = write_run_folder(folder, result)
    keys = ("bus", "mode", "peak_chest_accel_g", "chest_a3ms_g", "chest_excursion_max_m", "belt_force_max_n",
            "wall_s")
    ran = result.spec
    brief = {"actuator": ran.actuator.label, "design_kind": s["design_kind"], "precrash": ran.precrash.text,
             **{k: s[k] for k in keys if k in s}}
    brief["final_state"] = s["controller"]["final_state"]
    brief["controller_impl"] = s["controller"].get("controller_impl", ran.controller)
    brief["secoc_key"] = ran.key_label
    print(json.dumps(brief))
    return 0
