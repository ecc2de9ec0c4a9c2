"""``activebelt design --out DIR [--pulse P] [--integral-only] [--plan KIND] [--plan-mass-exponent P]
[--rest-jerk-g-per-s J]``:
design observer and controller, write DIR/design.json (sim.design). Without ``--pulse``: the
firmware's one design (the on-line reference, ``rt.reference``); with it: the per-pulse
(clairvoyant) design whose reference is computed from the whole pulse, the yardstick."""

from __future__ import annotations

from activebelt.options import add_actuator, add_occupant, resolve_actuator


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("design", help="observer and controller design -> design.json")
    p.add_argument("--pulse", default=None,
                   help="make the per-pulse (clairvoyant) design for this pulse, the yardstick (default: "
                        "the one design, with the reference planned on line from the sensors)")
    p.add_argument("--out", required=True)
    p.add_argument("--payout-bias-m", type=float, default=None,
                   help="observer pay-out bias state: random-walk step std per tick, m (0: none; default: "
                        "the occupant's tuned value, 1e-3 for the 95th male, else none; see "
                        "sim/design/observer.py)")
    add_actuator(p)
    add_occupant(p)
    p.add_argument("--objective", choices=("cti", "a3ms"), default=None,
                   help="cti: reference and force limit for the combined thoracic index with the chest "
                        "deflection held at 35 mm; a3ms: the paper's chest-deceleration reference alone "
                        "(default: cti, a3ms for --actuator ideal)")
    p.add_argument("--plan", choices=("ride-down", "force"), default=None,
                   help="what the one design's on-line plan sets: ride-down a chest deceleration the PI "
                        "controller tracks; force the belt force, the lowest level keeping the predicted "
                        "excursion in the space (rt/reference.py; default: the occupant's, "
                        "sim.design.settings.OCCUPANT_TUNING: force for the 5th female and the 95th male, "
                        "ride-down for the 50th male; the occupant's planned space stays the one tuned for "
                        "its own plan)")
    p.add_argument("--plan-mass-exponent", type=plan_mass_exponent, default=None, metavar="P|none",
                   help="a force plan's mass rule: an occupant whose OccupantClass mass estimate is r times "
                        "the design model's (r in [1, --plan-mass-ratio-max]) gets the planned space over "
                        "r**P and r times the force increment (P in [0, 4]; none: no rule; default: the "
                        "occupant's, 1.5 for the 5th female, 1.25 for the 95th male, else none; "
                        "rt/reference.py)")
    p.add_argument("--plan-mass-ratio-max", type=float, default=None, metavar="R",
                   help="the largest mass ratio the rule takes, in [1, 2] (default 1.1)")
    p.add_argument("--rest-jerk-g-per-s", type=rest_jerk, default=None, metavar="J|none",
                   help="a force plan's rising rest: the stiffest rest of the pulse it assumes builds up "
                        "from each re-plan at J g/s (0.102 to 1.02e6; none: it starts at once; default: the "
                        "occupant's, 750 for the 5th female, 1500 for the 95th male, else none; "
                        "rt/reference.py)")
    p.add_argument("--integral-only", action="store_true",
                   help="Kp = 0: the paper's pure integral controller (default: PI, Kp by the "
                        "gain-margin rule of sim/design/controller.py)")
    p.add_argument("--family", action="store_true",
                   help="the one design for every occupant: a design set with one design per occupant class "
                        "(the firmware runs the class the OccupantClass frame reports, the small occupant's "
                        "without one; sim/design/family.py)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def plan_mass_exponent(text: str):
    """``--plan-mass-exponent``: a number, or ``none`` (no mass rule), kept apart from "not given"
    (argparse names this function in its one-line error for anything else)."""
    if text.strip().lower() == "none":
        return "none"
    return float(text)


def rest_jerk(text: str):
    """``--rest-jerk-g-per-s``: a number, or ``none`` (the stiffest rest at once), kept apart from
    "not given" (argparse names this function in its one-line error for anything else)."""
    return plan_mass_exponent(text)


def _mass_rule(args, plan: str) -> dict:
    """The settings' changes of the force plan's options (``--plan-mass-exponent``,
    ``--plan-mass-ratio-max``, ``--rest-jerk-g-per-s``); a one-line InputError where they cannot apply
    (a per-pulse design, a ride-down plan: neither has a force plan)."""
    from rt.errors import InputError

    given = {k: v for k, v in (("plan_mass_exponent", args.plan_mass_exponent),
                               ("plan_mass_ratio_max", args.plan_mass_ratio_max),
                               ("rest_jerk_g_per_s", getattr(args, "rest_jerk_g_per_s", None)))
             if v is not None}
    if not given:
        return {}
    opt = "--" + next(iter(given)).replace("_", "-")
    if args.pulse is not None:
        raise InputError(f"{opt} is the one design's force plan's: not with --pulse")
    if plan != "force":
        raise InputError(f"{opt} is a force plan's: the occupant's plan is {plan} (add --plan force)")
    for k in ("plan_mass_exponent", "rest_jerk_g_per_s"):
        if given.get(k) == "none":
            given[k] = None
    return given


def _fmt(v, spec: str) -> str:
    """``v`` formatted by ``spec`` when it is a number (a margin may be ``"inf"`` or None)."""
    return format(v, spec) if isinstance(v, int | float) else str(v)


def _family(args, pulse, actuator, bias: float | None) -> int:
    """``--family``: the design set of the one design per occupant, written as design.json."""
    from activebelt.campaign.progress import progress
    from rt.errors import InputError
    from sim.common.files import output_folder
    from sim.design.family import family_design_set
    from sim.design.json_file import write_design

    given = [o for o, v in (("--pulse", pulse is not None), ("--plan", args.plan is not None),
                            ("--objective", args.objective is not None),
                            ("--integral-only", args.integral_only), ("--payout-bias-m", bias is not None),
                            ("--plan-mass-exponent", getattr(args, "plan_mass_exponent", None) is not None),
                            ("--plan-mass-ratio-max", getattr(args, "plan_mass_ratio_max", None) is not None),
                            ("--rest-jerk-g-per-s", getattr(args, "rest_jerk_g_per_s", None) is not None),
                            ("--occupant", getattr(args, "occupant", "h3-50m") != "h3-50m")) if v]
    if given:
        raise InputError(f"--family makes the default one design per occupant: not with {given[0]}")
    with progress(desc="designing the family (one design per occupant; up to a minute each)",
                  quiet=getattr(args, "quiet", False)):
        d = family_design_set(actuator)
    path = write_design(output_folder(args.out) / "design.json", d)
    who = ", ".join(f"class {c}: {n}" for c, n in d["meta"]["occupants"].items())
    print(f"{path}: design set of the one design per occupant ({who}), fallback class "
          f"{d['fallback_class']}, actuator {actuator.label}")
    return 0


def run(args) -> int:
    """Write ``args.out``/design.json (the one design, or the per-pulse one for ``args.pulse``) and
    print a one-line summary."""
    import math
    from dataclasses import replace

    from activebelt.campaign.progress import progress
    from activebelt.options import check_out
    from rt.errors import InputError
    from sim.common.constants import G0
    from sim.common.files import output_folder
    from sim.common.run_folder import RunFolder
    from sim.crash.pulses import parse_pulse
    from sim.design.design_file import make_design
    from sim.design.json_file import write_design
    from sim.design.settings import occupant_settings
    from sim.model.plant import occupant_model

    if args.pulse is not None and args.plan is not None:
        raise InputError("--plan is the one design's on-line plan: not with --pulse (a per-pulse design's "
                         "reference is the clairvoyant table)")
    pulse = None if args.pulse is None else parse_pulse(args.pulse)
    actuator = resolve_actuator(args.actuator, None)
    bias = None if args.payout_bias_m is None else float(args.payout_bias_m)
    if bias is not None and not (math.isfinite(bias) and bias >= 0.0):
        raise InputError(f"--payout-bias-m must be finite and >= 0 m, got {bias!r}")
    check_out(args.out)  # an unusable folder before the (slow) design, which creates it at the end
    RunFolder(args.out)
    if getattr(args, "family", False):
        return _family(args, pulse, actuator, bias)
    plant = occupant_model(getattr(args, "occupant", "h3-50m"))
    # the occupant's tuned noise model (the one design's; a per-pulse design's is plain), unless
    # --payout-bias-m is given
    st = occupant_settings(plant.occupant, per_pulse=pulse is not None,
                           proportional=not args.integral_only, actuator=actuator, objective=args.objective,
                           **({} if args.plan is None else {"plan": args.plan}))
    rule = _mass_rule(args, st.plan)
    if rule:
        st = replace(st, **rule)
    if bias is not None:
        st = replace(st, noise=replace(st.noise, sigma_bias_m=bias))
    with progress(desc="designing (observer, gains, reference; up to a minute)",
                  quiet=getattr(args, "quiet", False)):
        d = make_design(pulse, plant=plant, settings=st)
    path = write_design(output_folder(args.out) / "design.json", d)
    st = d["meta"]["settings"]
    mg = st["margins"]
    c = d["controller"]
    r = d["reference"]
    if r["kind"] == "table":
        ref = (f"per-pulse (clairvoyant) design for {pulse.name}, a_opt = {r['a_opt_mps2']:.1f} m/s^2 "
               f"({r['a_opt_mps2'] / G0:.1f} g)")
    else:
        what = "force plan" if r["kind"] == "force-plan" else "reference"
        rule = (f", mass rule r**{r['plan_mass_exponent']:g} for r in [1, {r['plan_mass_ratio_max']:g}]"
                if "plan_mass_exponent" in r else "")
        if r["kind"] == "force-plan":
            rule += (f", rest {r['a_bar_min_mps2'] / G0:g} g" + (
                f" rising at {r['rest_jerk_mps3'] / G0:g} g/s" if "rest_jerk_mps3" in r else " at once"))
        ref = (f"one design ({what} on line: space {r['s_plan_m']:.3f} m{rule}, worst case "
               f"{r['v_design_mps'] * 3.6:.0f} km/h without PreCrash), f_max = {c['f_max_n']:.0f} N")
    print(f"{path}: {ref}, occupant {plant.occupant.name}, actuator {actuator.label}, "
          f"objective {st['objective']}, "
          f"K = {c['k_n_per_mps']:.4g} N/(m/s), "
          f"Kp = {c['kp_n_per_mps2']:.4g} N/(m/s^2), "
          f"GM = {_fmt(mg['gm_db'], '.2f')} dB, "
          f"PM = {_fmt(mg['pm_deg'], '.1f')} deg, paper K 5e5 closed loop "
          f"{'stable' if st['paper_k_margins']['stable'] else 'UNSTABLE'}, nx = {d['sizes']['nx']}")
    return 0
