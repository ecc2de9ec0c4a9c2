"""``activebelt budget [--design FILE] [--json] [--steps N]``: bus load, response times and execution-time
budget (the figures and how they are measured: ``hil.budget``). A design set (``activebelt design
--family``) is timed member by member; each execution figure is its slowest member's."""

from __future__ import annotations

import json


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("budget", help="bus load, response times and execution-time budget")
    p.add_argument("--design", default=None, metavar="FILE",
                   help="design or design set file (default: the one design, made now); a set's every "
                        "member is timed")
    p.add_argument("--json", action="store_true")
    p.add_argument("--steps", type=int, default=100_000)
    p.set_defaults(func=run)


def _text(r: dict) -> str:
    """The report of ``hil.budget.run_budget`` for people."""
    n = r["design"]["members"]
    lines = [f"design {r['design']['source']} ({r['design']['hash'][:12]}), "
             + (f"a set of {n} members (the slowest member's figures), nx <= {r['nx']}, " if n > 1
                else f"nx = {r['nx']}, ") + f"period {r['period_us']} us",
             f"bus: worst-case load {100 * r['bus_load_worst_case']:.2f} %, schedulable {r['schedulable']}"]
    for f in r["frames"]:
        lines.append(f"  {f['name']:<15} T {f['period_s'] * 1e6:8.1f} us  C {f['tx_time_s'] * 1e6:7.3f} us  "
                     f"WCRT {f['wcrt_s'] * 1e6:8.3f} us")
    lines.append(f"{'execution (us)':<26}{'median':>9}{'p99':>9}{'p99.9':>9}{'max':>9}  p99.9/period")
    for key, label in (("step_time_us", "Python Core.step"), ("node_cycle_us", "node cycle (virtual CAN)"),
                       ("c_step_us", "C step (double)"), ("c_step_f32_us", "C step (float32)")):
        s = r[key]
        # a space before every figure: a loaded machine's 10 ms would fill a 9-wide column
        lines.append(f"{label:<26} {s['median']:8.3f} {s['p99']:8.3f} {s['p999']:8.3f} {s['max']:8.2f}"
                     f"  {s['p999'] / r['period_us']:.1%}" + (f"  (member {s['member']})" if n > 1 else ""))
    if len(r["members"]) > 1:
        lines.append(f"{'per member, p99.9 (us)':<26}{'Python':>9}{'node':>9}{'C':>9}"
                     "  states, reference, classes")
        for m in r["members"]:
            lines.append(f"  member {m['member']:<18}{m['step_time_us']['p999']:8.3f}"
                         f" {m['node_cycle_us']['p999']:8.3f} {m['c_step_us']['p999']:8.3f}  {m['nx']}, "
                         f"{m['reference']}, {' '.join(m['classes'])}")
    lc, e = r["latency_chain"], r["exec_budget"]
    lines.append(f"latency: sample -> core {lc['core_tick']} ticks (design assumes "
                 f"{lc['assumed_measurement_age_ticks']}: {'ok' if lc['measurement_age_ok'] else 'WRONG'}), "
                 f"core -> actuator {lc['command_delay_ticks']} ticks with the stated "
                 f"{lc['exec_budget_us']:g} us node budget "
                 f"(design assumes {lc['assumed_command_delay_ticks']}: "
                 f"{'ok' if lc['command_delay_ok'] else 'EXCEEDED'}), "
                 f"end to end {lc['end_to_end_s'] * 1e6:.0f} us")
    lines.append(f"measured node cycle p99.9 {e['node_cycle_p999_us']:.1f} us vs stated budget "
                 f"{e['stated_us']:g} us: {'fits' if e['fits'] else 'does not fit'} "
                 "(a figure of this machine)")
    return "\n".join(lines)


def run(args) -> int:
    """Measure the budget of ``args.design`` (None: the one design, made now) over ``args.steps``
    ticks; print it as JSON (``--json``) or text. A bad file or step count is refused first."""
    from hil.budget import budget_design, run_budget

    # without a file run_budget checks the steps before it makes the design (which takes a while)
    r = run_budget(args.steps, design=None if args.design is None else budget_design(args.design))
    print(json.dumps(r, indent=1) if args.json else _text(r))
    return 0
