"""``activebelt design --pulse P --out DIR [--integral-only]``: design observer and controller, write
DIR/design.json (sim.design)."""

from __future__ import annotations

from activebelt.options import add_actuator, resolve_actuator


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("design", help="observer and controller design -> design.json")
    p.add_argument("--pulse", default="ncap56", help="pulse whose reference profile the design carries")
    p.add_argument("--out", required=True)
    p.add_argument("--payout-bias-m", type=float, default=0.0,
                   help="observer pay-out bias state: random-walk step std per tick, m (0: none; "
                        "1e-3 for estimation-only use, see sim/design/observer.py)")
    add_actuator(p)
    p.add_argument("--objective", choices=("cti", "a3ms"), default=None,
                   help="cti: reference and force limit for the combined thoracic index with the chest "
                        "deflection held at 35 mm; a3ms: the paper's chest-deceleration reference alone "
                        "(default: cti, a3ms for --actuator ideal)")
    p.add_argument("--integral-only", action="store_true",
                   help="Kp = 0: the paper's pure integral controller (default: PI, Kp by the "
                        "gain-margin rule of sim/design/controller.py)")
    p.set_defaults(func=run)


def _fmt(v, spec: str) -> str:
    """``v`` formatted by ``spec`` when it is a number (a margin may be ``"inf"`` or None)."""
    return format(v, spec) if isinstance(v, int | float) else str(v)


def run(args) -> int:
    """Write ``args.out``/design.json for ``args.pulse`` and print a one-line summary."""
    import math

    from sim.design.design_file import DesignSettings, make_design, write_design
    from sim.design.observer import NoiseModel
    from sim.errors import InputError
    from sim.files import output_folder
    from sim.metrics import G0
    from sim.pulses import parse_pulse
    from sim.run_folder import RunFolder

    pulse = parse_pulse(args.pulse)
    actuator = resolve_actuator(args.actuator, None)
    bias = float(args.payout_bias_m)
    if not (math.isfinite(bias) and bias >= 0.0):
        raise InputError(f"--payout-bias-m must be finite and >= 0 m, got {bias!r}")
    RunFolder(args.out)  # checks the path only: the folder is made once the (slow) design exists
    st = DesignSettings(noise=NoiseModel(sigma_bias_m=bias), proportional=not args.integral_only,
                        actuator=actuator, objective=args.objective)
    d = make_design(pulse, settings=st)
    path = write_design(output_folder(args.out) / "design.json", d)
    st = d["meta"]["settings"]
    mg = st["margins"]
    c = d["controller"]
    a_opt = d["reference"]["a_opt_mps2"]
    print(f"{path}: actuator {actuator.label}, objective {st['objective']}, "
          f"K = {c['k_n_per_mps']:.4g} N/(m/s), "
          f"Kp = {c['kp_n_per_mps2']:.4g} N/(m/s^2), "
          f"GM = {_fmt(mg['gm_db'], '.2f')} dB, "
          f"PM = {_fmt(mg['pm_deg'], '.1f')} deg, a_opt = {a_opt:.1f} m/s^2 "
          f"({a_opt / G0:.1f} g), paper K 5e5 closed loop "
          f"{'stable' if st['paper_k_margins']['stable'] else 'UNSTABLE'}, nx = {d['sizes']['nx']}")
    return 0
