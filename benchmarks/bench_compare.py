"""The controlled belt with real actuators against the belts cars carry (issue 10's goals), as a table.

For each pulse (ncap56, odb64, fw50, which the design choices were tuned on, and two it was not:
``halfsine:dv_kph=50,duration_ms=90`` and ``trapezoid:dv_kph=56,duration_ms=100``) and each
actuator kind (``electric``, ``semi-active``), each with the design made for that pulse and kind
(``sim.analysis.compare.design_for_kind``): the controlled run's CTI and a3ms change against ``production``,
its chest deflection against production's, its excursion against 0.2 m and its CTI against
``best-adaptive``. Goals: CTI and a3ms >= 15 % below production, deflection <= production's,
excursion <= 0.2 m, CTI <= best-adaptive's.

``--bound`` adds the optimal-control CTI bound (``sim.analysis.force_bound``, objective ``cti``, the
kind's force range, 35 mm deflection limit) per pulse and kind: the yardstick for what is
reachable. It is slow (``--bound-evals`` crash runs per search, ~35 ms each). Not a test; the
asserted part is tests/test_compare.py.

Usage: ``.venv/bin/python benchmarks/bench_compare.py [--bound] [--bound-evals N] [--pulse SPEC ...]
[--quick]``

``--quick``: one pulse (ncap56 unless ``--pulse``), the electric kind only, run with the shipped one
design (``rt._generated.design_tables``, ``benchmarks/quick_design.py``; made now only if those tables
are stale) instead of a design made for the pulse, and no bound. For the test that keeps the script
from going stale: its table is then a smoke run, not the comparison.
"""

from __future__ import annotations

import argparse
import time

PULSES = ("ncap56", "odb64", "fw50", "halfsine:dv_kph=50,duration_ms=90",
          "trapezoid:dv_kph=56,duration_ms=100")
KINDS = ("electric", "semi-active")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bound", action="store_true")
    ap.add_argument("--bound-evals", type=int, default=1500)
    ap.add_argument("--pulse", action="append", default=None)
    ap.add_argument("--quick", action="store_true",
                    help="one pulse, electric only, the shipped one design, no bound (a smoke run)")
    args = ap.parse_args(argv)

    from sim.analysis.compare import compare, goal_margins, summarize
    from sim.crash.pulses import parse_pulse
    from sim.devices.actuator_kinds import default_spec
    from sim.model.plant import DesignModel

    plant = DesignModel()
    kinds, designs, bound = KINDS, (), args.bound
    if args.quick:
        from quick_design import quick_one_design

        kinds, designs, bound = ("electric",), (quick_one_design(plant)[0],), False
    head = (f"{'pulse':<38}{'restraint':<28}{'CTI':>7}{'a3ms g':>8}{'D mm':>7}{'exc m':>7}"
            f"{'dCTI %':>8}{'da3ms %':>8}  goals missed")
    print(head)
    t0 = time.perf_counter()
    for spec in args.pulse or PULSES[:1 if args.quick else None]:
        pulse = parse_pulse(spec)
        rows = summarize(compare(pulse, plant=plant, actuators=[default_spec(k) for k in kinds],
                                 designs=designs, bound=bound, bound_evals=args.bound_evals))
        prod = next(r.summary for r in rows if r.restraint == "production")
        adaptive = next(r.summary for r in rows if r.restraint == "best-adaptive")
        for r in rows:
            s = r.summary
            missed = ""
            if r.restraint == "controlled":
                g = goal_margins(s, prod, adaptive)
                missed = ", ".join(f"{k} by {-v:.3g}" for k, v in g.items() if v < 0) or "none"
            label = r.label
            if r.restraint == "best-adaptive":
                label += f" {r.setting['load_limit_n'] / 1e3:g} kN"
            d_cti = 100 * (s["cti"] / prod["cti"] - 1)
            d_a3 = 100 * (s["chest_a3ms_g"] / prod["chest_a3ms_g"] - 1)
            print(f"{spec:<38}{label:<28}{s['cti']:7.3f}{s['chest_a3ms_g']:8.1f}"
                  f"{s['chest_deflection_max_mm']:7.1f}{s['chest_excursion_max_m']:7.3f}"
                  f"{d_cti:8.1f}{d_a3:8.1f}  {missed}")
    print(f"# {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
