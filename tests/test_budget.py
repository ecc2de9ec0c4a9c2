"""Tests of hil/budget.py: bus figures against hand formulas, the execution-time figures' shape (not
their size: benchmarks/bench_budget.py prints them against the tick), the latency chain and the CLI."""

from __future__ import annotations

import json
import math
import shutil
from fractions import Fraction as F

import pytest
from designs import make_design

from hil import budget
from rt.config import load_design
from rt.enums import TICK_S
from rt.errors import InputError

US = F(1, 10**6)

# Hand figures for this DBC: CAN FD, 11-bit IDs, bit-rate switch, 1 / 8 Mbit/s; the six SecOC-secured
# frames are 12 bytes, CtrlStatus 8. Worst-case bits: nominal phase SOF..BRS 17 + 4 stuff, CRC delimiter 1,
# ACK 2 + EOF 7 + IFS 3 = 34; data phase ESI + DLC 5, 8 n data bits, floor((22 + 8 n - 1) / 4) - 4 more
# dynamic stuff bits, CRC field 28 - 1 = 27: 113 bits for n = 8 (64 + 17), 153 for n = 12 (96 + 25).
S = 34 * US + F(113, 8) * US  # 48.125 us, 8 bytes
A = 34 * US + F(153, 8) * US  # 53.125 us, 12 bytes
PERIODS = {"ActuatorCmd": 200 * US, "BeltEncoder": 200 * US, "CrashSensor": 1000 * US,
           "ActuatorStatus": 1000 * US, "CtrlStatus": 10_000 * US, "PreCrash": 10_000 * US,
           "OccupantClass": 100_000 * US}
TX = {name: (S if name == "CtrlStatus" else A) for name in PERIODS}
# Blocking is A (a 12-byte frame already on the bus) except for the lowest priority (OccupantClass). Up
# to CrashSensor a busy period holds one instance of each higher-priority frame: R = A + (m + 1) A.
# ActuatorStatus queues A + 3 A = 212.5 us > 200 us, so the two 200 us frames come twice: queueing
# A + 2 A + 2 A + A = 6 A, R = 7 A. CtrlStatus queues A + 2 A + 2 A + A + A = 7 A: R = 7 A + S.
# PreCrash queues A + 2 A + 2 A + A + A + S = 7 A + S = 420 us > 400 us, so the 200 us frames come a
# third time: A + 3 A + 3 A + A + A + S = 9 A + S, R = 10 A + S; OccupantClass 0 + 3 A + 3 A + A + A
# + S + A = 9 A + S, R = 10 A + S.
WCRT = {"ActuatorCmd": 2 * A, "BeltEncoder": 3 * A, "CrashSensor": 4 * A, "ActuatorStatus": 7 * A,
        "CtrlStatus": 7 * A + S, "PreCrash": 10 * A + S, "OccupantClass": 10 * A + S}


@pytest.fixture(scope="module")
def report():
    """The budget of the 28-state synthetic design (fast: no design run), 20000 steps."""
    dd = make_design(14)
    return budget.run_budget(20_000, design=(dd, "tests/designs.py"), c_steps=100_000)


def test_bus_figures_equal_the_hand_formulas(report):
    assert S == F(48125, 10**9) and A == F(53125, 10**9)
    assert report["bus_load_worst_case"] == float(sum(TX[n] / t for n, t in PERIODS.items())) == 0.64815625
    assert [f["name"] for f in report["frames"]] == list(PERIODS)
    for f in report["frames"]:
        assert f["period_s"] == float(PERIODS[f["name"]])
        assert f["tx_time_s"] == float(TX[f["name"]])
        assert f["wcrt_s"] == float(WCRT[f["name"]]), f["name"]
    assert report["schedulable"]


def test_execution_time_figures_are_complete(report):
    """Every timed loop ran its steps and reports ordered, positive figures. How they compare with the
    100 us tick is printed by benchmarks/bench_budget.py (a loaded machine must not fail the suite)."""
    assert report["nx"] == 28 and report["period_us"] == 100
    assert report["core_end_state"]["state"] == 2  # stayed ACTIVE: realistic frames, no fault
    for key, n in (("step_time_us", 20_000), ("node_cycle_us", 20_000), ("c_step_us", 100_000),
                   ("c_step_f32_us", 100_000)):
        s = report[key]
        assert s["n"] == n, (key, s)
        assert 0 < s["median"] <= s["p99"] <= s["p999"] <= s["max"], (key, s)
        assert 0 < s["mean"] <= s["max"], (key, s)
    for key in ("c_step_us", "c_step_f32_us"):
        assert report[key]["loop_mean"] > 0, key
    assert report["c_step_us"]["clock_overhead_us"] >= 0
    assert report["fraction_of_period"] == {
        k: round(report[k]["p999"] / 100, 4) for k in ("step_time_us", "node_cycle_us", "c_step_us")}


def test_latency_chain_by_hand(report):
    """The chain uses the design's stated budget (50 us), not the measured node cycle; the synthetic
    design states no measurement age, the bus gives 2 ticks: the chain says so."""
    lc = report["latency_chain"]
    des = load_design(make_design(14))
    # BeltEncoder WCRT 3 A = 159.375 us: read at the tick boundary 200 us after the sample
    assert lc["core_tick"] == lc["measurement_age_ticks"] == 2 == math.ceil(WCRT["BeltEncoder"] / (100 * US))
    assert lc["assumed_measurement_age_ticks"] == des.sensors.encoder_age_ticks == 0
    assert not lc["measurement_age_ok"]
    assert lc["exec_budget_us"] == des.schedule.exec_budget_us == 50.0
    assert lc["command_delay_ticks"] == math.ceil((50 * US + WCRT["ActuatorCmd"]) / (100 * US)) == 2
    assert lc["assumed_command_delay_ticks"] == des.actuator.delay_ticks + 1 == 2
    assert lc["command_delay_ok"]
    assert not lc["ok"]
    assert lc["end_to_end_s"] == pytest.approx((lc["core_tick"] + lc["command_delay_ticks"]) * TICK_S)


def test_measured_node_cycle_is_a_figure_against_the_stated_budget(report):
    e = report["exec_budget"]
    assert e["stated_us"] == 50.0 and e["node_cycle_p999_us"] == report["node_cycle_us"]["p999"]
    assert e["fits"] == (e["node_cycle_p999_us"] <= 50.0)  # either way: a benchmark figure, no verdict


def test_shipped_design_passes_the_latency_chain():
    from rt._generated import design_tables
    from sim.design.can_timing import analyse_dbc

    des = load_design(design_tables)
    lc = budget.latency_chain(des, analyse_dbc())
    assert lc["measurement_age_ok"] and lc["command_delay_ok"] and lc["ok"], lc
    assert lc["measurement_age_ticks"] == des.sensors.encoder_age_ticks >= 1


def test_a_design_made_for_a_faster_bus_is_exceeded():
    """A design whose schedule states a 0 us ActuatorCmd WCRT (delay_ticks 0, a command within one
    tick) and no encoder age, checked against this DBC's schedule: both delays are exceeded."""
    from rt.config import design_hash
    from sim.design.can_timing import analyse_dbc

    d = make_design(14)
    d["schedule"]["command_wcrt_us"] = 0.0
    d["actuator"]["delay_ticks"] = 0
    d["hash"] = design_hash(d)
    lc = budget.latency_chain(load_design(d), analyse_dbc())
    assert lc["command_delay_ticks"] == 2 > lc["assumed_command_delay_ticks"] == 1
    assert not lc["command_delay_ok"] and not lc["ok"]


def test_steps_below_the_minimum_is_an_input_error():
    with pytest.raises(InputError, match="--steps"):
        budget.run_budget(10, design=(make_design(3), "x"))


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_cli_prints_valid_json_with_the_keys(monkeypatch, capsys):
    """``activebelt budget --json`` in process, on the synthetic design: the command's own design
    (``hil.budget.budget_design``, the one design made now) is the design tests' subject."""
    from activebelt.__main__ import main

    monkeypatch.setattr(budget, "budget_design", lambda path=None: (make_design(14), "tests/designs.py"))
    assert main(["budget", "--json", "--steps", "2000"]) == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("nx", "step_time_us", "bus_load_worst_case", "frames", "node_cycle_us", "c_step_us",
                "latency_chain", "period_us"):
        assert key in r, key
    assert set(r["step_time_us"]) >= {"median", "p99", "p999", "max"}
    assert r["period_us"] == 100 and r["step_time_us"]["n"] == 2000
    assert r["design"]["source"] == "tests/designs.py"
    assert all(set(f) >= {"name", "period_s", "wcrt_s"} for f in r["frames"])


def _sizes_set() -> dict:
    """Members of 2, 3 and 4 masses (4, 6 and 8 states), MID (3 masses) the fallback."""
    from rt.config import make_design_set
    from rt.enums import OCCUPANT_LARGE, OCCUPANT_MID, OCCUPANT_SMALL

    return make_design_set({OCCUPANT_SMALL: make_design(4), OCCUPANT_MID: make_design(3),
                            OCCUPANT_LARGE: make_design(2)}, OCCUPANT_MID,
                           generator="tests")


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_a_design_set_is_timed_member_by_member_and_reports_its_slowest(monkeypatch):
    """Each member runs its own step (Python, node, and the set's C step dispatching on
    ``ab_state_t.member``); each figure at the top is the member's with the largest p99.9."""
    from rt.config import load_design_or_set

    timed = {"core": [], "node": []}
    core, node = budget.core_step_times, budget.node_cycle_times

    def core_rec(d, steps):
        timed["core"].append(load_design_or_set(d).hash)
        return core(d, steps)

    def node_rec(d, steps):
        timed["node"].append(load_design_or_set(d).hash)
        return node(d, steps)

    monkeypatch.setattr(budget, "core_step_times", core_rec)
    monkeypatch.setattr(budget, "node_cycle_times", node_rec)
    s = _sizes_set()
    r = budget.run_budget(2000, design=(s, "tests"), c_steps=20_000)
    ms = r["members"]
    assert [(m["member"], m["nx"], m["reference"], m["classes"]) for m in ms] == [
        (0, 8, "online", ["SMALL"]), (1, 6, "online", ["MID"]), (2, 4, "online", ["LARGE"])]
    # the Python core and the node ran each member's own design, in the members' order
    assert timed["core"] == timed["node"] == [m["hash"] for m in ms] == [
        s["classes"][c]["hash"] for c in ("1", "2", "3")]
    assert r["nx"] == 8 and r["design"] == {"hash": s["hash"], "source": "tests", "members": 3}
    for key in ("step_time_us", "node_cycle_us", "c_step_us"):
        top = max(ms, key=lambda m, key=key: m[key]["p999"])
        assert r[key] == {**top[key], "member": top["member"]}, key
        assert all(m[key]["n"] == (20_000 if key == "c_step_us" else 2000) for m in ms), key
    # the float32 step is the fallback member's alone (the set's C holds no other)
    assert [("c_step_f32_us" in m) for m in ms] == [False, True, False]
    assert r["c_step_f32_us"] == {**ms[1]["c_step_f32_us"], "member": 1}
    assert all(m["core_end_state"]["state"] == 2 for m in ms)  # each stayed ACTIVE, no fault
    assert r["core_end_state"] == {"state": 2, "faults_seen": 0}


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_the_c_harness_runs_the_member_it_is_given():
    """Run with the same inputs, each member of the set's C step ends at the force its own design's
    C step ends at, bit for bit: the harness sets ``ab_state_t.member`` before the resets, and the
    set's members are numbered as ``rt.core.core_members`` numbers them. 300 ticks: mid-reference,
    before the release takes every force to the same end."""
    import ctypes

    import numpy as np

    s = _sizes_set()
    a = -200.0 + np.arange(200.0)
    per = np.zeros(300, dtype=np.int64)

    def end(d, member):
        so = budget.c_step_library(d)
        so.ab_time_steps(300, 0, member, a, a.size, so.ab_n_ref(), 0, 0.0, per)  # double precision
        return ctypes.c_double.in_dll(so, "ab_sink").value

    own = [end(s["classes"][c], 0) for c in ("1", "2", "3")]
    assert len(set(own)) == 3, own  # the members' designs differ
    assert [end(s, i) for i in (0, 1, 2)] == own


@pytest.mark.parametrize("change, message", [
    ({"member": 3}, "member 3: the design has 3 member(s), numbered 0 to 2"),
    ({"member": -1}, "member -1: the design has 3 member(s), numbered 0 to 2"),
    ({"a_veh_mps2": []}, "a_veh_mps2: expected a non-empty 1-D array of finite m/s^2"),
    ({"a_veh_mps2": [float("nan")]}, "a_veh_mps2: expected a non-empty 1-D array of finite m/s^2"),
    ({"steps": 0}, "steps 0: expected an integer >= 1"),
    ({"warm_steps": -1}, "warm_steps -1: expected an integer >= 0"),
    ({"episode_ticks": 0}, "episode_ticks 0: expected an integer >= 1"),
])
def test_the_c_harness_refuses_what_its_c_would_index_or_divide_by(change, message):
    """A member the set does not hold would be timed as member 0 (the step's dispatch default), an
    empty acceleration or an episode of no ticks would have the C harness read past its array or
    divide by zero: each is refused before any C is built or run (the library argument is never
    touched)."""
    kwargs = {"steps": 10, "a_veh_mps2": [-100.0], "warm_steps": 0, "member": 0, **change}
    with pytest.raises(InputError) as e:
        budget.time_c_steps(_sizes_set(), library=object(), **kwargs)
    assert str(e.value) == message


def test_cli_refuses_a_bad_design_file_in_one_line(tmp_path, capsys):
    from activebelt.__main__ import main

    bad = tmp_path / "design.json"
    bad.write_text('{"version": 6}')
    assert main(["budget", "--design", str(bad), "--steps", "2000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("activebelt: error:"), err
    assert main(["budget", "--design", str(tmp_path / "missing.json")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_cli_times_a_design_set_file_and_lists_its_members(tmp_path, capsys):
    from activebelt.__main__ import main

    f = tmp_path / "set.json"
    f.write_text(json.dumps(_sizes_set()))
    assert main(["budget", "--design", str(f), "--steps", "1000"]) == 0
    out = capsys.readouterr().out
    assert "a set of 3 members (the slowest member's figures), nx <= 8" in out
    rows = [line.split() for line in out.splitlines() if line.startswith("  member ")]
    assert [(r[1], r[5].rstrip(","), r[6].rstrip(","), r[7]) for r in rows] == [
        ("0", "8", "online", "SMALL"), ("1", "6", "online", "MID"), ("2", "4", "online", "LARGE")]


def test_cli_refuses_a_bad_step_count_before_the_design_is_made(monkeypatch, capsys):
    from activebelt.__main__ import main

    def never(path=None):
        raise AssertionError("the design was made")

    monkeypatch.setattr(budget, "budget_design", never)
    assert main(["budget", "--steps", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--steps 10 must be an integer in [1000, 10000000]" in err[0], err
