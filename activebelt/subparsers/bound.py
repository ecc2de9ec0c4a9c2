"""``activebelt bound``: the best belt-force history on the design model (sim.analysis.force_bound).

``--objective a3ms`` (default) minimises the chest deceleration, ``cti`` the Combined Thoracic Index
with the chest deflection held at ``--deflection-max-m`` (default 35 mm for ``cti``). ``--actuator``
gives the force range and rate of an actuator kind (default ``ideal``, the paper's 0-16 kN source).
By default (``--search ideal``) the bound is an open-loop force history within that range and rate,
so a kind's direction limits (a brake cannot pull in, a motor's power) and lag are not in it; the
force found is then commanded through the device, and ``device_cti`` and the other ``device_``
figures say how much of the bound the device gives. ``--search device`` commands every force history
of the search through the device: the device's own bound, two to four times the time.

``--start firmware`` lets the force change only from the tick the firmware's own rule detects the
crash (``sim.design.detection.firmware_detection_tick``: armed by PreCrash as the firmware is),
warm-started also from the one design's run and the fixed low limiter: the yardstick the one design
is judged against. The default
``per-pulse`` starts at the per-pulse (clairvoyant) design's detection (0.04 m/s in 2 ms), the
yardstick of the paper's setting.

``--plant-param`` runs the search on a changed occupant (a heavier or lighter one: the one design of
``--start firmware`` stays the nominal occupant's). The run itself is ``activebelt.bound_run``, which
a campaign's ``runner = "bound"`` also runs.

Writes force.csv (``time_s,f_belt_n``: the force held, which ``--restraint open-loop:`` takes), with
``--search device`` also command.csv (``time_s,f_cmd_n``: the device's command), summary.json,
trace.csv and plot.png.
"""

from __future__ import annotations

from activebelt.bound_run import BOUND_KEYS, KNOT_S, MAX_EVALS, OBJECTIVES, SEARCHES, STARTS, WARMS
from activebelt.options import add_occupant


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("bound",
                              help="lowest chest deceleration any belt force achieves (optimal control)")
    p.add_argument("--pulse", required=True)
    p.add_argument("--s0", type=float, default=None,
                   help="forward space S0 for the chest excursion, m (default: the occupant's; 0.2 m for "
                        "h3-50m)")
    p.add_argument("--knot-s", type=float, default=KNOT_S, help="knot spacing of the force history, s")
    p.add_argument("--max-evals", type=int, default=MAX_EVALS,
                   help="crash runs the search may use per warm start (~35 ms each)")
    p.add_argument("--deflection-max-m", type=float, default=None,
                   help="chest deflection limit, m (default: free for a3ms, the occupant's design limit for "
                        "cti: 0.035 m for h3-50m)")
    p.add_argument("--objective", default="a3ms", choices=OBJECTIVES,
                   help="minimise the chest a3ms or the Combined Thoracic Index")
    p.add_argument("--actuator", default="ideal", metavar="KIND[:key=value,...]",
                   help="force range and rate of this actuator kind (default: ideal)")
    p.add_argument("--warm", default="passive+controlled", choices=WARMS,
                   help="warm starts: the passive belts (best, production, best-adaptive), and the "
                        "controller's run (a design: up to a minute when not cached)")
    p.add_argument("--start", default="per-pulse", choices=STARTS,
                   help="the force may change from the per-pulse design's detection tick (default) or "
                        "from the firmware's own (the one design's rule); firmware also warm-starts "
                        "from the one design's run and the 2 kN low limiter")
    p.add_argument("--search", default="ideal", choices=SEARCHES,
                   help="each crash run of the search: the force held by an ideal source within the "
                        "actuator's range and rate (default), or commanded through the actuator itself "
                        "(its lag, power, direction and pretensioner: its own bound, 2-4x the time; "
                        "force.csv is then the force it held, command.csv its command)")
    add_occupant(p)
    p.add_argument("--plant-param", action="append", metavar="NAME=VALUE|NAME=xFACTOR",
                   help="search on a plant with this parameter changed (repeatable); the one design of "
                        "--start firmware stays the nominal occupant's")
    p.add_argument("--out", required=True)
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def run(args) -> int:
    """Search the force history for ``args.pulse``; write the files and print the brief figures."""
    from activebelt.bound_run import bound, bound_spec, write_bound_folder
    from activebelt.campaign.progress import progress
    from activebelt.options import check_out
    from activebelt.reporting import brief
    from sim.common.run_folder import RunFolder

    check_out(args.out)  # an unusable folder before the search (a minute), not after it
    spec = bound_spec(pulse=args.pulse, occupant=getattr(args, "occupant", None),
                      plant_params=args.plant_param, actuator=args.actuator, objective=args.objective,
                      start=args.start, warm=args.warm, s0_m=args.s0, deflection_max_m=args.deflection_max_m,
                      knot_s=args.knot_s, max_evals=args.max_evals, search=args.search)
    folder = RunFolder(args.out)  # checks the path only: a failed search leaves nothing
    with progress(desc="bound: warm starts (the passive belts)", quiet=getattr(args, "quiet", False)) as bar:
        result = bound(spec, bar)
    print(brief(write_bound_folder(folder, result), BOUND_KEYS))
    return 0
