"""``activebelt design --pulse P --out DIR [--integral-only]``: design observer and controller, write
DIR/design.json."""

from __future__ import annotations

import math

from sim.design.design_file import DesignSettings, make_design, write_design
from sim.design.observer import NoiseModel
from sim.errors import InputError
from sim.files import output_folder
from sim.pulses import parse_pulse


def _fmt(v, spec: str) -> str:
    return format(v, spec) if isinstance(v, (int, float)) else str(v)


def cmd_design(args) -> int:
    """Write ``args.out``/design.json for ``args.pulse`` and print a one-line summary."""
    pulse = parse_pulse(args.pulse)
    bias = float(getattr(args, "payout_bias_m", 0.0))
    if not (math.isfinite(bias) and bias >= 0.0):
        raise InputError(f"--payout-bias-m must be finite and >= 0 m, got {bias!r}")
    out = output_folder(args.out)  # before the (slow) design
    st = DesignSettings(noise=NoiseModel(sigma_bias_m=bias),
                        proportional=not getattr(args, "integral_only", False))
    d = make_design(pulse, settings=st)
    path = write_design(out / "design.json", d)
    st = d["meta"]["settings"]
    mg = st["margins"]
    c = d["controller"]
    print(f"{path}: K = {c['k_n_per_mps']:.4g} N/(m/s), Kp = {c['kp_n_per_mps2']:.4g} N/(m/s^2), "
          f"GM = {_fmt(mg['gm_db'], '.2f')} dB, "
          f"PM = {_fmt(mg['pm_deg'], '.1f')} deg, a_opt = {d['reference']['a_opt_mps2']:.1f} m/s^2 "
          f"({d['reference']['a_opt_mps2'] / 9.80665:.1f} g), paper K 5e5 closed loop "
          f"{'stable' if st['paper_k_margins']['stable'] else 'UNSTABLE'}, nx = {d['sizes']['nx']}")
    return 0
