"""Real time at 10 kHz: 10 s of the SIL with the Python controller node, two processes over ``ipc``.

The plant node and the controller node run as two processes joined by the ``ipc`` python-can
interface (``hil.ipc_bus``; this host has no vcan), each pinned to its own core at ``SCHED_FIFO``
where the host grants it, on absolute 100 us deadlines (``hil.lockstep.Pacer``). Printed per node:
the lateness of the tick starts (p50, p99, p99.9, max) and the overruns (ticks whose work ended after
the next deadline), with the host's load average before and after the run.

Goal (issue 13): lateness p99 <= 50 us and overruns <= 1 % over 10 s -- for the generated C step in
the controller node, which does not exist yet; the Python core's figures here are the baseline.
The figures depend on what else runs on the host: on a shared machine they are a bound of what the
rig does under that load, not of the firmware.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from activebelt.sil_run import run_sil
from hil.runner import SilRun
from sim.design.design_file import design_for, design_text
from sim.model.plant import DesignModel
from sim.pulses import parse_pulse

T_RUN_S = 10.0
GOAL_P99_US = 50.0
GOAL_OVERRUN_FRACTION = 0.01


def _node_line(role: str, node: dict) -> str:
    lat, n = node["lateness_us"], max(node["ticks"], 1)
    return (f"  {role:<10} lateness p50 {lat['median']:8.1f} us  p99 {lat['p99']:8.1f} us  "
            f"p99.9 {lat['p999']:8.1f} us  max {lat['max']:9.1f} us  overruns {node['overruns']:6d}/"
            f"{node['ticks']} ({100.0 * node['overruns'] / n:.2f} %)  {node['priority']}, "
            f"cores {node['affinity']}")


def main() -> int:
    plant = DesignModel()
    pulse = parse_pulse("ncap56")
    design = design_for(pulse, plant=plant)
    with tempfile.TemporaryDirectory(prefix="bench_realtime_") as tmp:
        out = Path(tmp)
        path = out / "design.json"
        path.write_text(design_text(design))
        run = SilRun("ncap56", design, design_path=path, mode="realtime", t_end_s=T_RUN_S, bus="ipc")
        t0 = time.monotonic()
        _trace, s = run_sil(run, out / "run", bus_kind="ipc", bus_text="ipc", plant_model=plant)
        wall = time.monotonic() - t0
    load = s["load_avg"]
    ctrl, plant_node = s["realtime"]["ctrl"], s["realtime"]["plant"]
    frac = ctrl["overruns"] / max(ctrl["ticks"], 1)
    print(f"bench_realtime: {T_RUN_S:g} s of 10 kHz real time, Python controller node, "
          f"{s['realtime_mode']}, over ipc (no vcan on this host); run wall {wall:.1f} s")
    print(f"  host: {load['cpus']} cores; load average (1/5/15 min) {load['start']} at start, "
          f"{load['end']} at end -- a shared machine: other work competed for the cores")
    print(_node_line("controller", ctrl))
    print(_node_line("plant", plant_node))
    met = ctrl["lateness_us"]["p99"] <= GOAL_P99_US and frac <= GOAL_OVERRUN_FRACTION
    print(f"  goal (issue 13, for the generated C step, not built yet): controller lateness p99 <= "
          f"{GOAL_P99_US:g} us and overruns <= {100 * GOAL_OVERRUN_FRACTION:g} %; the Python core "
          f"(baseline): p99 {ctrl['lateness_us']['p99']:.1f} us, overruns {100 * frac:.2f} %, "
          f"{'within' if met else 'outside'} the goal")
    print(f"  controller final state {s['controller']['final_state']}; bus errors "
          f"ctrl {s['bus_stats']['ctrl']['errors']}, plant {s['bus_stats']['plant']['errors']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
