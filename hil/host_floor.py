"""The host's floor for a real-time run, and whether the run kept real time.

The floor is a C loop that only waits for absolute 100 us deadlines, as the node on its core waits
for them (``ab_io_wait_until`` of the node programs' ``ab_clock.h``: ``clock_nanosleep`` with
``TIMER_ABSTIME`` on ``CLOCK_MONOTONIC`` until the node's spin before the deadline, then the clock read
until it; pinned, at the node's ``SCHED_FIFO`` priority where granted), and reads the clock on waking:
no node can start its ticks earlier than this loop wakes, so its lateness and its late wake-ups (after
the next deadline) are what the host allows any node on that core that waits that way.
:func:`measure_for_run` runs it on each node's core at the node's priority, both at once, just before
the run; :func:`verdict` compares each node with the floor of its core.

A run kept real time (``realtime_kept``) when every node ran all its ticks and its overruns (ticks
whose work ended after the next deadline) are at most :data:`OVERRUN_BAND` (1 percentage point, the
acceptance band of issue 25) above the floor's late wake-ups on its core: what the host itself
imposes is not the node's, anything beyond is the node's own lateness.
"""

from __future__ import annotations

import subprocess

from rt.errors import InputError
from sim.common import cbuild

#: a node may overrun this fraction of its ticks more than the floor woke late on its core
OVERRUN_BAND = 0.01
#: ticks of the floor measurement at most (1 s): enough for a p99 of 100 samples in its tail
FLOOR_TICKS_MAX = 10_000

FLOOR_C = r"""
#define _GNU_SOURCE
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "ab_clock.h"
static int cmp(const void *a, const void *b)
{
    long long x = *(const long long *)a, y = *(const long long *)b;
    return x < y ? -1 : x > y;
}
static double arg(int argc, char **argv, int i)
{
    double v = -1.0;
    if (i >= argc || !ab_io_number(argv[i], &v)) {
        fprintf(stderr, "floor: error: argument %d: expected a number\n", i);
        exit(2);
    }
    return v;
}
/* floor N CPU PRIO SPIN_FIFO SPIN_OTHER: N ticks of 100 us on core CPU (-1: as it is) at SCHED_FIFO PRIO
 * (0: not asked), each deadline waited for as the node on that core waits: a sleep, then SPIN_FIFO ns of
 * spin where SCHED_FIFO was granted, SPIN_OTHER ns where not */
int main(int argc, char **argv)
{
    long n = (long)arg(argc, argv, 1), over = 0, k;
    int cpu = (int)arg(argc, argv, 2), prio = (int)arg(argc, argv, 3), aff = 0, fifo = 0;
    long long spin_fifo = (long long)arg(argc, argv, 4), spin_other = (long long)arg(argc, argv, 5), spin;
    long long *late, d;
    if (argc != 6 || n < 1 || spin_fifo < 0 || spin_fifo >= 100000 || spin_other < 0
        || spin_other >= 100000) {
        fprintf(stderr, "floor: error: usage: floor N CPU PRIO SPIN_FIFO_NS SPIN_OTHER_NS\n");
        return 2;
    }
    late = malloc((size_t)n * sizeof *late);
    if (!late) {
        fprintf(stderr, "floor: error: out of memory for %ld ticks\n", n);
        return 2;
    }
    if (cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(cpu, &set);
        aff = sched_setaffinity(0, sizeof set, &set) == 0;
    }
    if (prio > 0) {
        struct sched_param p = {.sched_priority = prio};
        fifo = sched_setscheduler(0, SCHED_FIFO, &p) == 0;
    }
    spin = fifo ? spin_fifo : spin_other;
    d = ab_io_now_ns() + 1000000;
    for (k = 0; k < n; ++k) {
        d += 100000;
        late[k] = ab_io_wait_until(d, spin) - d;
        over += late[k] > 100000;
    }
    qsort(late, (size_t)n, sizeof *late, cmp);
    printf("%d %d %.3f %.3f %.3f %.3f %ld %ld %lld\n", aff, fifo, late[n / 2] / 1e3, late[n * 99 / 100] / 1e3,
           late[n * 999 / 1000] / 1e3, late[n - 1] / 1e3, over, n, spin);
    return 0;
}
"""


def floor_program():
    """The floor program, built by ``sim.common.cbuild`` (cached); InputError without a compiler."""
    from sim.codegen.c_main import CLOCK, CLOCK_HEADER

    sources = {"floor.c": FLOOR_C, CLOCK_HEADER: CLOCK.read_text(encoding="utf-8")}
    return cbuild.build_program("the host floor", "ab_host_floor", sources, ("floor.c",), ("-O2", "-std=c99"))


def _parse(text: str) -> dict:
    aff, fifo, p50, p99, p999, mx, over, n, spin = text.split()
    return {
        "pinned": aff == "1",
        "fifo": fifo == "1",
        "lateness_us": {"median": float(p50), "p99": float(p99), "p999": float(p999), "max": float(mx)},
        "overruns": int(over),
        "ticks": int(n),
        "spin_us": int(spin) / 1e3,  # the spin it waited with (its SCHED_FIFO one where that was granted)
    }


def measure(cores: dict[str, tuple[int | None, int, tuple[int, int]]], ticks: int) -> dict[str, dict]:
    """The floor on several cores at once: ``cores`` maps a name to (core or None, SCHED_FIFO priority
    or 0, (spin before each deadline in ns under SCHED_FIFO, without it)); each entry gets {pinned, fifo,
    lateness_us {median, p99, p999, max}, overruns, ticks, spin_us (the spin it waited with), core,
    priority}. InputError (one line) if the floor program fails."""
    exe = str(floor_program())
    procs = {
        name: subprocess.Popen(
            [exe, str(ticks), str(-1 if cpu is None else cpu), str(prio), *(str(int(s)) for s in spins)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name, (cpu, prio, spins) in cores.items()
    }
    out, errors = {}, []
    for name, p in procs.items():
        text, err = p.communicate()
        if p.returncode != 0:
            why = err.strip() or "no message"
            errors.append(f"the host floor on {name!r} failed (exit {p.returncode}): {why}")
            continue
        out[name] = {**_parse(text), "core": cores[name][0], "priority": cores[name][1]}
    if errors:
        raise InputError("; ".join(errors))
    return out


def measure_for_run(run, cpus: tuple[int | None, int | None]) -> dict[str, dict]:
    """The floor of a real-time run (``hil.runner.SilRun``): on each node's core (``cpus``: plant's,
    controller's, as ``hil.runner.node_cpus`` gives them) at the run's priority, waiting as the node
    waits (``hil.node_glue.node_spins_ns``), for the run's ticks (at most :data:`FLOOR_TICKS_MAX`)."""
    from hil.node_glue import node_spins_ns

    cpu_plant, cpu_ctrl = cpus
    n = min(int(run.pulse().a_mps2.size), FLOOR_TICKS_MAX)
    spin = node_spins_ns(run)
    return measure({"plant": (cpu_plant, run.rt_priority, spin["plant"]),
                    "ctrl": (cpu_ctrl, run.rt_priority, spin["ctrl"])}, n)


def stale_bounds_us(design) -> dict[str, float]:
    """Per node, the latest wake-up (us) after which its peer judges one of its streams stale.

    A stream sent every ``P`` ticks is stale at its receiver when ``tick - last > T`` (``T`` its
    timeout: ``rt.state_machine``'s for the sensor and status frames, ``PlantSide``'s command timeout
    for ActuatorCmd); a sender woken ``L`` ticks late stretches one gap to ``P + L``, so ``L <= T - P``
    keeps every stream fresh. The plant's bound is the tightest of its three streams.

    Parameters
    ----------
    design : rt.config.Design
    """
    from rt._generated.frames import FRAMES
    from rt.enums import TICK_NS
    from sim.loop.plant_side import CMD_TIMEOUT_TICKS

    cycle = {f["name"]: int(f["cycle_ticks"]) for f in FRAMES}
    s, sen = design.safety, design.sensors
    plant = min(
        s.encoder_timeout_ticks - sen.encoder_period_ticks,
        s.accel_timeout_ticks - sen.accel_period_ticks,
        s.actuator_timeout_ticks - cycle["ActuatorStatus"],
    )
    ctrl = CMD_TIMEOUT_TICKS - cycle["ActuatorCmd"]
    us = TICK_NS / 1e3
    return {"plant": plant * us, "ctrl": ctrl * us}


def verdict(nodes: dict[str, dict], floor: dict[str, dict], stale_us: dict[str, float] | None = None) -> dict:
    """Whether a real-time run kept time (module docstring): ``realtime_kept`` and, per node, its
    overrun fraction against the floor's late wake-ups on its core, its latest wake-up against the
    stale bound, and why it did not.

    Parameters
    ----------
    nodes : dict
        Per role (``plant``, ``ctrl``) the node's deadline figures: ``ticks``, ``overruns``, ``lateness_us``
        (``hil.lockstep.Pacer.figures``), and the ticks it should have run as ``ticks_expected``.
    floor : dict
        Per role :func:`measure`'s figures.
    stale_us : dict, optional
        Per role the latest wake-up its peer tolerates (:func:`stale_bounds_us`); None: not checked.
    """
    reasons, per = [], {}
    for role, node in nodes.items():
        fl = floor.get(role)
        ticks, expected = int(node.get("ticks", 0)), int(node.get("ticks_expected", node.get("ticks", 0)))
        frac = node.get("overruns", 0) / max(ticks, 1)
        fl_frac = fl["overruns"] / max(fl["ticks"], 1) if fl else 0.0
        late_max = float(node.get("lateness_us", {}).get("max", 0.0))
        bound = None if stale_us is None else stale_us.get(role)
        stalled = bound is not None and late_max > bound
        over = frac > fl_frac + OVERRUN_BAND
        ok = ticks == expected and ticks > 0 and not over and not stalled
        per[role] = {
            "overrun_fraction": round(frac, 5),
            "floor_overrun_fraction": round(fl_frac, 5),
            "lateness_p99_us": node.get("lateness_us", {}).get("p99"),
            "floor_lateness_p99_us": fl["lateness_us"]["p99"] if fl else None,
            "lateness_max_us": late_max,
            "stale_bound_us": bound,
            "kept": ok,
        }
        if ticks != expected:
            reasons.append(f"{role} node ran {ticks} of {expected} ticks")
        elif over:
            reasons.append(
                f"{role} node overran {100 * frac:.1f} % of its ticks, the host floor "
                f"{100 * fl_frac:.1f} % (allowed: {100 * OVERRUN_BAND:g} points more)"
            )
        if stalled:
            fl_max = fl["lateness_us"].get("max", 0.0) if fl else 0.0
            why = ""
            if fl_max > bound:  # the bare wait loop stalled as long: the host's stall, not the node's
                why = f" (the host floor itself woke {fl_max:.0f} us late: the host stalls)"
            reasons.append(f"{role} node woke {late_max:.0f} us late: past {bound:.0f} us its peer sees its "
                           f"frames stale{why}")
    return {"realtime_kept": not reasons, "realtime_nodes": per, "realtime_not_kept": reasons}
