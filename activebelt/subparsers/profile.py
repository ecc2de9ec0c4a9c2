"""``activebelt profile``: the optimal chest-deceleration reference of a pulse (sim.design.profile)."""

from __future__ import annotations

import json


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("profile", help="optimal chest-deceleration reference for a pulse")
    p.add_argument("--pulse", required=True)
    p.add_argument("--s0", type=float, default=0.2, help="forward space S0, m")
    p.add_argument("--s1", type=float, default=1e-3, help="rearward space S1, m")
    p.add_argument(
        "--te", type=float, default=None, help="end time te, s (default: minimum vehicle velocity)"
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    """Print the reference of ``args.pulse``: one JSON line (``--json``) or one line for people."""
    from sim.crash.pulses import parse_pulse
    from sim.design.profile import profile_from_pulse

    pulse = parse_pulse(args.pulse)
    kw = {"s0_m": args.s0, "s1_m": args.s1}
    if args.te is not None:
        kw["te_s"] = args.te
    d = profile_from_pulse(pulse, **kw).to_dict()
    if args.json:
        print(json.dumps(d))
    else:
        print(
            f"a_opt = {d['a_opt_mps2']:.1f} m/s^2, t1 = {d['t1_s'] * 1e3:.1f} ms, "
            f"t2 = {d['t2_s'] * 1e3:.1f} ms, te = {d['te_s'] * 1e3:.1f} ms, "
            f"max dx = {d['max_dx_m'] * 1e3:.1f} mm"
        )
    return 0
