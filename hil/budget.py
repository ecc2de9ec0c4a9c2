"""Bus load, response times and execution-time budget (``activebelt budget [--design FILE] [--json]
[--steps N]``).

Figures, all against the 100 us tick:

* bus: worst-case load and response times of the DBC schedule (``sim.design.can_timing.analyse_dbc``);
* ``step_time_us``: ``rt.core.Core.step`` as timed by the core itself (``rt.timing``), with
  realistic rx frames encoded by ``rt.codec`` on the DBC schedule (BeltEncoder every 2 ticks,
  CrashSensor and ActuatorStatus every 10, PreCrash every 100: VALID during the first 5 ms of each
  pulse, then NO_TARGET; OccupantClass every 1000: VALID, class MID), ACTIVE during a crash pulse;
* ``node_cycle_us``: the whole controller-node cycle (receive, ``FirmwareSide.cycle``: decode,
  step, encode, record; send) over two python-can ``virtual`` buses in one process (plant side
  untimed): the node's own code, with the receive and send its bus glue does;
* ``c_step_us``: the generated reference C step (``sim.codegen.c_tables``, double), compiled with
  -O2 (``sim.common.cbuild``: ``$CC``, default gcc) and timed inside C with ``clock_gettime`` per step
  by the one C timing harness, :func:`time_c_steps` (no ctypes overhead; each sample includes one
  clock read, ``clock_overhead_us``); ``c_step_f32_us``: the float32 delta-form step;
* ``latency_chain``: encoder sample at tick k -> BeltEncoder frame (WCRT) -> the core at the first
  tick boundary after arrival -> ActuatorCmd queued at the end of the node's STATED execution budget
  (the design's ``schedule.exec_budget_us``) -> frame (WCRT) -> the actuator applies it at the next
  tick boundary; the measurement age and the command delay are compared with those the design
  assumes (``sensors.encoder_age_ticks``; ``actuator.delay_ticks + 1``, rt.core). ``ok`` is the
  chain's verdict: a function of the design and the DBC only, never of the machine;
* ``exec_budget``: whether this machine's measured node cycle (p99.9) fits the stated budget: a
  benchmark figure, printed, not asserted (``fits``).

The design is the one design, made now (``budget_design``), or a design or design set file
(``activebelt budget --design FILE``). A design set is timed member by member: its core runs one
member's step per tick, so each execution figure is its slowest member's (:func:`run_budget`), except
``c_step_f32_us``, the fallback member's: a set's C holds its float32 step alone.
"""

from __future__ import annotations

import ctypes
import functools
import math
import operator
import time

import numpy as np

from rt.enums import (
    MODE_ACTIVE,
    OCCUPANT_MID,
    OCCUPANT_VALID,
    PRECRASH_NO_TARGET,
    PRECRASH_VALID,
    TICK_S,
    TICK_US,
)
from rt.errors import InputError
from sim.common import cbuild

PERIOD_US = TICK_US
TS_S = TICK_S
MIN_STEPS = 1000
MAX_STEPS = 10_000_000  # ~80 MB of int64 timings per measured loop
NODE_RECORD_TICKS = 1 << 16  # the node's record buffer in the budget (reused: bounded memory)
#: the C step's timing build: strict warnings, -O2 (a shared object: ``sim.common.cbuild`` adds -fPIC -shared)
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")
_C_SOURCES = ("ab_design.c", "ab_step.c", "harness.c")

# the one C timing harness (time_c_steps): times the generated step inside C, one clock read per
# step, inputs without libm
_C_HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "ab_design.h"

static long long now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long long)t.tv_sec * 1000000000LL + (long long)t.tv_nsec;
}

volatile double ab_sink;

long ab_n_ref(void)
{
    return AB_N_REF;
}

/* the controller and the reference from the start of an episode (a trigger), in both precisions */
static void restart(ab_state_t *s, ab_state_f_t *sf, double f, double dv0_mps)
{
    ab_controller_reset(s, f);
    ab_reference_reset(s, dv0_mps);
    ab_reference_precrash(s, 0.0, 0.0, 0);
    ab_controller_reset_f(sf, (float)f);
    ab_reference_reset_f(sf, (float)dv0_mps);
    ab_reference_precrash_f(sf, 0.0f, 0.0f, 0);
}

/* n steps of member `member`; step k at tick k % episode with a_veh[k % n_a] (m/s^2). each_episode:
   the restart at each tick 0 is timed with that step (a trigger in a run); otherwise it is done once,
   before the clock.
   per_step[k]: ns of step k (incl. one clock read); returns ns of the whole loop */
long long ab_time_steps(long n, int single, int member, const double *a_veh, long n_a, long episode,
                        int each_episode, double dv0_mps, long long *per_step)
{
    ab_state_t s;
    ab_state_f_t sf;
    long k, i = 0;
    double f = AB_F_PRETENSION_N;
    long long t0, t1, start;
    s.member = member; /* a design set's member (0: a single design); the float32 step is the fallback's */
    ab_observer_reset(&s, f, 0.0);
    ab_observer_reset_f(&sf, (float)f, 0.0f);
    if (!each_episode) {
        restart(&s, &sf, f, dv0_mps);
    }
    start = now_ns();
    t0 = start;
    for (k = 0; k < n; ++k) {
        long tick = k % episode;
        double y = (double)(k % 4096) * 1e-5;
        double a = a_veh[i];
        if (++i == n_a) {
            i = 0;
        }
        if (each_episode && tick == 0) {
            restart(&s, &sf, f, dv0_mps);
        }
        if (single) {
            f = ab_step_f(&sf, (k % AB_ENCODER_PERIOD_TICKS) == 0, (float)y, (float)f, (float)a, tick);
        } else {
            f = ab_step(&s, (k % AB_ENCODER_PERIOD_TICKS) == 0, y, f, a, tick);
        }
        t1 = now_ns();
        per_step[k] = t1 - t0;
        t0 = t1;
    }
    ab_sink = f;
    return t0 - start;
}

long long ab_clock_overhead(long n)
{
    long long best = -1, a, b;
    long k;
    for (k = 0; k < n; ++k) {
        a = now_ns();
        b = now_ns();
        if (best < 0 || b - a < best) {
            best = b - a;
        }
    }
    return best;
}
"""


def _stats_us(ns) -> dict:
    s = np.asarray(ns, dtype=np.float64) / 1e3
    if s.size == 0:
        return {"n": 0, "median": 0.0, "p99": 0.0, "p999": 0.0, "max": 0.0, "mean": 0.0}
    p50, p99, p999 = np.percentile(s, [50.0, 99.0, 99.9])
    return {"n": int(s.size), "median": round(float(p50), 4), "p99": round(float(p99), 4),
            "p999": round(float(p999), 4), "max": round(float(s.max()), 4), "mean": round(float(s.mean()), 4)}


# --------------------------------------------------------------------------------- the design


def budget_design(path=None) -> tuple[dict, str]:
    """The design the budget times and where it came from.

    Parameters
    ----------
    path : str or Path, optional
        A design or design set file; None: the one design, made now
        (``sim.codegen.py_tables.get_design``).

    Returns
    -------
    (dict, str)
        The design (set) and its source name.

    Raises
    ------
    InputError
        An unreadable file (one line).
    """
    from sim.codegen.py_tables import get_design

    return get_design(path)


# ------------------------------------------------------------------------------- Python core


class _Plant:
    """Sensor frames on the DBC schedule, encoded and signed as the plant side does
    (``sim.loop.plant_side.PlantFrames``, the test key): a crash pulse, then steady."""

    def __init__(self, design) -> None:
        from sim.devices.precrash import CYCLE_TICKS
        from sim.loop.plant_side import OCCUPANT_CYCLE_TICKS, PlantFrames

        self.frames_out = PlantFrames()
        self.precrash_cycle = CYCLE_TICKS
        self.occupant_cycle = OCCUPANT_CYCLE_TICKS
        lo, hi = design.safety.x_belt_range_m
        self.x_amp = 0.25 * min(abs(lo), abs(hi))
        self.a_peak = 0.5 * min(-design.safety.a_veh_range_mps2[0], 400.0)

    def frames(self, k: int):
        """(frame id, payload bytes) due at tick k."""
        t = (k % 2000) * TS_S
        pf = self.frames_out
        pf.tick = k  # the freshness value the frames are signed with (rt.secoc)
        out = []
        if k % 2 == 0:
            out.append(pf.encoder(self.x_amp * math.sin(30.0 * t)))
        if k % 10 == 0:
            out.append(pf.accel(-self.a_peak * math.sin(math.pi * t / 0.1) if t < 0.1 else 0.0))
        if k % 10 == 5:
            out.append(pf.status(2000.0, MODE_ACTIVE, 0))
        # a radar that loses its target at contact, as sim.devices.precrash's
        if k % self.precrash_cycle == 0:
            if t < 0.005:
                out.append(pf.precrash(PRECRASH_VALID, 15.0, 0.5))
            else:
                out.append(pf.precrash(PRECRASH_NO_TARGET, 0.0, 0.0))
        if k % self.occupant_cycle == 0:  # the seat's classification: a 50th male
            out.append(pf.occupant(OCCUPANT_VALID, OCCUPANT_MID, 78.2))
        return out


def _core(design_dict: dict, steps: int):
    from rt.core import Core, RxBatch, TxBatch

    core = Core(timing_samples=steps)
    core.configure(design_dict)
    core.activate(0)
    core.trigger(0)
    return core, RxBatch(16), TxBatch(8)


def core_step_times(design_dict, steps: int) -> tuple[np.ndarray, dict]:
    """ns per Core.step (the core's own timer) over ``steps`` ticks, and the final core state
    (``design_dict``: a design as ``rt.config.load_design_or_set`` takes it)."""
    from rt.config import base_design

    des = base_design(design_dict)
    plant = _Plant(des)
    core, rx, tx = _core(design_dict, steps)
    warm = min(1000, steps // 10)
    for k in range(steps + warm):
        if k == warm:
            core.timer.reset()
        for fid, data in plant.frames(k):
            rx.push(fid, data, len(data))
        core.step(k, rx, tx)
    return core.timer.samples(), {"state": int(core.state), "faults_seen": int(core.faults_seen)}


def node_cycle_times(design_dict, steps: int) -> np.ndarray:
    """ns per controller-node cycle: recv all -> ``FirmwareSide.cycle`` -> send, over python-can
    virtual buses.

    The cycle is the node's own code (``sim.loop.firmware_side.FirmwareSide``, which ``hil.controller_node``
    runs), with the glue ``hil.node_glue`` wraps around it: the frames received since the last tick go
    in, the frames it returns go out. The
    core is triggered at tick 0, as in ``core_step_times``, so the cycle runs ACTIVE. ``design_dict`` is
    a design or a design set as ``rt.config.load_design_or_set`` takes it (a set runs the member the
    frames' class selects, as the core does).
    """
    import can

    from hil.bus import make_frame
    from rt.config import base_design
    from rt.timing import BUDGET_NS
    from sim.loop.firmware_side import FirmwareSide

    des = base_design(design_dict)
    plant = _Plant(des)
    warm = min(1000, steps // 10)
    # the real-time node's execution budget (lock-step runs lift it), so overruns count as in a run
    node = FirmwareSide(design_dict, budget_ns=BUDGET_NS, record_ticks=min(steps + warm, NODE_RECORD_TICKS))
    node.core.trigger(0)
    chan = f"activebelt-budget-{time.monotonic_ns()}"
    plant_bus = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    node_bus = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    out = np.zeros(steps, dtype=np.int64)
    pc = time.perf_counter_ns
    try:
        for k in range(steps + warm):
            for fid, data in plant.frames(k):  # plant side: not timed
                plant_bus.send(make_frame(fid, data))
            t0 = pc()
            frames = []
            msg = node_bus.recv(0.0)
            while msg is not None:
                frames.append((msg.arbitration_id, msg.data))
                msg = node_bus.recv(0.0)
            for fid, data in node.cycle(k, frames):
                node_bus.send(make_frame(fid, data))
            t1 = pc()
            if k >= warm:
                out[k - warm] = t1 - t0
            while plant_bus.recv(0.0) is not None:  # the plant drains the commands: not timed
                pass
            if node.n == len(node.rec):  # untimed: every timed cycle writes its record, as in a run
                node.n = 0
    finally:
        plant_bus.shutdown()
        node_bus.shutdown()
    return out


# ---------------------------------------------------------------------------------------- C


def c_step_library(design_dict: dict) -> ctypes.CDLL:
    """The design's generated C tables and step with the timing harness, built by ``sim.common.cbuild``
    (strict flags, :data:`C_FLAGS`) and loaded.

    Raises
    ------
    InputError
        No C compiler, or the build failed (one line).
    """
    from sim.codegen.c_tables import render_all

    files = {**render_all(design_dict), "harness.c": _C_HARNESS}
    so = ctypes.CDLL(str(cbuild.build_shared("the C step timing (hil.budget)", "libabbudget", files,
                                             _C_SOURCES, C_FLAGS, ("-lm",))))
    so.ab_n_ref.argtypes = []
    so.ab_n_ref.restype = ctypes.c_long
    so.ab_time_steps.argtypes = [ctypes.c_long, ctypes.c_int, ctypes.c_int,
                                 np.ctypeslib.ndpointer(np.float64, flags="C"), ctypes.c_long, ctypes.c_long,
                                 ctypes.c_int, ctypes.c_double, np.ctypeslib.ndpointer(np.int64, flags="C")]
    so.ab_time_steps.restype = ctypes.c_longlong
    so.ab_clock_overhead.argtypes = [ctypes.c_long]
    so.ab_clock_overhead.restype = ctypes.c_longlong
    return so


def time_c_steps(design_dict: dict, steps: int, a_veh_mps2: np.ndarray, *, episode_ticks: int | None = None,
                 each_episode: bool = False, dv0_mps: float = 0.0, warm_steps: int, member: int = 0,
                 library: ctypes.CDLL | None = None, precisions=("double", "float32")) -> dict:
    """The double and float32 C steps of ``design_dict`` timed inside C (the one C timing harness).

    Parameters
    ----------
    design_dict : dict
        A design, or a design set: its ``ab_step.c`` holds every member's double step and the
        fallback member's float32 step (``sim.codegen.c_tables.render_step_set``).
    steps : int
        Timed steps per precision, after ``warm_steps`` untimed ones (caches, branch predictors).
    a_veh_mps2 : array of float
        Vehicle acceleration, m/s^2: step k reads ``a_veh_mps2[k % len]``.
    episode_ticks : int, optional
        Step k runs at tick ``k % episode_ticks`` (default: the design's reference length, ``AB_N_REF``).
    each_episode : bool
        Reset the controller and the reference at every tick 0, inside that step's time (a trigger);
        otherwise once, before the clock starts.
    dv0_mps : float
        The reference's initial velocity change at each reset, m/s.
    member : int
        The set's member whose double step is timed (``rt.core.core_members``' numbering; 0 for a
        single design). The float32 step is the fallback member's, whichever is given.
    library : ctypes.CDLL, optional
        :func:`c_step_library` of ``design_dict``, if already built (a set's members share one).
    precisions : tuple of str
        Which steps to time: ``"double"``, ``"float32"`` or both.

    Returns
    -------
    dict
        Per precision timed, ``double`` / ``float32``: (per-step ns as int64 array, each including one
        clock read; loop mean ns), and ``clock_ns``: the clock read's overhead, ns.

    Raises
    ------
    InputError
        Before any C is built or run: a ``member`` the design does not hold, an empty or non-finite
        ``a_veh_mps2``, ``steps`` < 1, ``warm_steps`` < 0 or ``episode_ticks`` < 1.
    """
    from rt.core import core_members
    from sim.codegen.py_tables import validate

    # checked here, not in C: the step's dispatch runs member 0 for a member the set does not hold
    # (a wrong member timed without a word), and the harness reads a_veh[0] and divides by the episode
    a = np.ascontiguousarray(a_veh_mps2, dtype=np.float64)
    n_members = len(core_members(validate(design_dict))[0])
    if not (_is_integer(member) and 0 <= member < n_members):
        raise InputError(f"member {member!r}: the design has {n_members} member(s), "
                         f"numbered 0 to {n_members - 1}")
    if a.ndim != 1 or a.size == 0 or not np.isfinite(a).all():
        raise InputError("a_veh_mps2: expected a non-empty 1-D array of finite m/s^2")
    for name, v, low in (("steps", steps, 1), ("warm_steps", warm_steps, 0)):
        if not (_is_integer(v) and v >= low):
            raise InputError(f"{name} {v!r}: expected an integer >= {low}")
    if episode_ticks is not None and not (_is_integer(episode_ticks) and episode_ticks >= 1):
        raise InputError(f"episode_ticks {episode_ticks!r}: expected an integer >= 1")
    so = library if library is not None else c_step_library(design_dict)
    episode = so.ab_n_ref() if episode_ticks is None else int(episode_ticks)
    res = {}
    for key, single in (("double", 0), ("float32", 1)):
        if key not in precisions:
            continue
        per = np.zeros(steps, dtype=np.int64)
        args = (single, int(member), a, a.size, episode, int(each_episode), float(dv0_mps), per)
        so.ab_time_steps(min(warm_steps, steps), *args)
        total = so.ab_time_steps(steps, *args)
        res[key] = (per, total / steps)
    res["clock_ns"] = float(so.ab_clock_overhead(10_000))
    return res


def _is_integer(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def c_step_times(design_dict: dict, steps: int, *, member: int = 0, library: ctypes.CDLL | None = None,
                 precisions=("double", "float32")) -> dict:
    """Per-step ns of the double and float32 C steps (:func:`time_c_steps`, of ``member`` of a set) on
    a vehicle acceleration ramp of -200..-1 m/s^2, ticks over the reference's length, the reference
    started once; and the clock overhead."""
    return time_c_steps(design_dict, steps, -200.0 + np.arange(200.0), warm_steps=10_000, member=member,
                        library=library, precisions=precisions)


# ------------------------------------------------------------------------------------ latency


def latency_chain(design, bus: dict) -> dict:
    """Worst-case sample -> actuator chain in ticks and seconds (see the module docstring), with the
    design's stated execution budget: the same figures on every machine.

    ``design`` is a validated ``rt.config.Design``; ``bus`` is ``analyse_dbc()`` (the schedule the
    design must meet, which may have changed since the design was made: then a delay can exceed the
    one assumed, and ``ok`` is False).
    """
    from rt.config import ticks_for

    frames = {f["name"]: f for f in bus["frames"]}
    w_enc, w_cmd = frames["BeltEncoder"]["wcrt_s"], frames["ActuatorCmd"]["wcrt_s"]
    budget_us = design.schedule.exec_budget_us
    sensor_ticks = ticks_for(w_enc * 1e6)  # a frame that arrives exactly at a boundary is read there
    cmd_ticks = max(1, ticks_for(budget_us + w_cmd * 1e6))
    assumed_cmd = design.actuator.delay_ticks + 1
    assumed_age = design.sensors.encoder_age_ticks
    return {
        "sample_tick": 0,
        "encoder_frame_wcrt_s": w_enc,
        "core_tick": sensor_ticks,
        "measurement_age_ticks": sensor_ticks,
        "assumed_measurement_age_ticks": assumed_age,  # the observer's model holds this age
        "measurement_age_ok": sensor_ticks == assumed_age,  # older or younger: the model is wrong
        "exec_budget_us": budget_us,
        "command_frame_wcrt_s": w_cmd,
        "command_delay_ticks": cmd_ticks,  # core tick -> actuator applies
        "assumed_command_delay_ticks": assumed_cmd,
        "command_delay_ok": cmd_ticks <= assumed_cmd,
        "ok": sensor_ticks == assumed_age and cmd_ticks <= assumed_cmd,
        "actuator_tick": sensor_ticks + cmd_ticks,
        "end_to_end_s": (sensor_ticks + cmd_ticks) * TS_S,
        "command_cycle_wait_ticks_max": frames["ActuatorCmd"]["period_s"] / TS_S - 1,  # odd-tick command
    }


def exec_budget_fit(design, node_p999_us: float) -> dict:
    """This machine's node cycle (p99.9, us) against the design's stated budget: a benchmark figure."""
    stated = design.schedule.exec_budget_us
    return {"stated_us": stated, "node_cycle_p999_us": node_p999_us, "fits": node_p999_us <= stated,
            "note": "benchmark figure of this machine, not a test: the design's delays use the stated budget"}


# -------------------------------------------------------------------------------------- report


def _member_figures(d: dict, des, i: int, steps: int, c_steps: int, so, fallback: bool) -> dict:
    """Member ``i`` (the validated design ``des``) of the design (set) ``d``: its Python step and node
    cycle, run as a single design (a set's core runs one member's step: the class is switched in
    STANDBY), and its double C step in the set's library ``so``; the float32 step only for the
    fallback member, the one the set's C holds in float32."""
    py, end = core_step_times(des, steps)
    node = _stats_us(node_cycle_times(des, steps))
    c = c_step_times(d, c_steps, member=i, library=so,
                     precisions=("double", "float32") if fallback else ("double",))
    out = {"step_time_us": _stats_us(py), "core_end_state": end,
           "node_cycle_us": {**node, "bus": "python-can virtual, in process"},
           "c_step_us": {**_stats_us(c["double"][0]), "loop_mean": round(c["double"][1] / 1e3, 4),
                         "clock_overhead_us": round(c["clock_ns"] / 1e3, 4)}}
    if fallback:
        out["c_step_f32_us"] = {**_stats_us(c["float32"][0]), "loop_mean": round(c["float32"][1] / 1e3, 4)}
    return out


def run_budget(steps: int = 100_000, design: tuple[dict, str] | None = None,
               c_steps: int | None = None) -> dict:
    """Every figure of the budget as a JSON-ready dict.

    For a design set every member is timed: the core runs one member's observer, reference and
    controller per step (``rt.core``), so the step's budget is its slowest member's. ``members``
    gives each member's figures (its classes, hash, states and reference kind), and each execution
    figure at the top is the member's with the largest p99.9 (``member`` names it). The C step is the
    set's own ``ab_step.c``, dispatching on ``ab_state_t.member``; its float32 step is the fallback
    member's. A single design is a set of one. ``core_end_state`` is ACTIVE only if every member's
    core ended ACTIVE (else the first member's that did not, with ``member``), its ``faults_seen``
    every member's together.
    """
    from rt.config import DesignSet, base_design
    from rt.core import core_members
    from rt.enums import ACTIVE, OCCUPANT_CLASS_NAMES
    from sim.codegen.py_tables import validate
    from sim.design.can_timing import analyse_dbc

    if not isinstance(steps, int) or not MIN_STEPS <= steps <= MAX_STEPS:
        raise InputError(f"--steps {steps} must be an integer in [{MIN_STEPS}, {MAX_STEPS}]")
    d, source = design if design is not None else budget_design()
    loaded = validate(d)
    des = base_design(loaded)  # the shared sections: tick, sensors, actuator, schedule
    members, member_of, fb, _fb_class = core_members(loaded)
    bus = analyse_dbc()
    so = c_step_library(d)
    per = []
    for i, m in enumerate(members):
        classes = [OCCUPANT_CLASS_NAMES[c] for c, j in enumerate(member_of) if j == i]
        per.append({"member": i, "classes": classes if isinstance(loaded, DesignSet) else ["every class"],
                    "hash": m.hash, "nx": m.nx, "reference": m.reference.kind,
                    **_member_figures(d, m, i, steps, c_steps or max(steps, 100_000), so, i == fb)})
    worst = {k: max(per, key=lambda r, k=k: r[k]["p999"])
             for k in ("step_time_us", "node_cycle_us", "c_step_us")}
    node_s = worst["node_cycle_us"]["node_cycle_us"]
    ends = [m["core_end_state"] for m in per]
    off = [m for m in per if m["core_end_state"]["state"] != ACTIVE]
    end = {"state": off[0]["core_end_state"]["state"] if off else ACTIVE,
           "faults_seen": functools.reduce(operator.or_, (e["faults_seen"] for e in ends), 0),
           **({"member": off[0]["member"]} if off else {})}
    report = {
        "period_us": PERIOD_US,
        "nx": max(m.nx for m in members),
        "design": {"hash": loaded.hash, "source": source, "members": len(members)},
        "bus_load_worst_case": bus["bus_load_worst_case"],
        "schedulable": bus["schedulable"],
        "frames": [{"name": f["name"], "frame_id": f["frame_id"], "period_s": f["period_s"],
                    "tx_time_s": f["tx_time_s"], "wcrt_s": f["wcrt_s"], "ok": f["ok"]}
                   for f in bus["frames"]],
        **{k: {**w[k], "member": w["member"]} for k, w in worst.items()},
        "core_end_state": end,
        "c_step_f32_us": {**per[fb]["c_step_f32_us"], "member": fb},
        "members": per,
        "latency_chain": latency_chain(des, bus),
        "exec_budget": exec_budget_fit(des, node_s["p999"]),
    }
    report["fraction_of_period"] = {k: round(report[k]["p999"] / PERIOD_US, 4)
                                    for k in ("step_time_us", "node_cycle_us", "c_step_us")}
    return report
