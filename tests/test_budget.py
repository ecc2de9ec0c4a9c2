"""Tests of hil/budget.py: bus figures against hand formulas, execution times with generous margins
(a noisy 2-core machine), the latency chain and the CLI."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from fractions import Fraction as F
from pathlib import Path

import pytest
from designs import make_design

from hil import budget
from rt.config import load_design

REPO = Path(__file__).resolve().parents[1]
US = F(1, 10**6)

# Hand figures for this DBC: five 8-byte CAN FD frames, 11-bit IDs, bit-rate switch, 1 / 8 Mbit/s.
# Worst-case bits: nominal phase SOF..BRS 17 + 4 stuff, CRC delimiter 1, ACK 2 + EOF 7 + IFS 3 = 34;
# data phase ESI + DLC 5, 64 data bits, 17 more dynamic stuff bits, CRC field 28 - 1 = 27 -> 113.
C = 34 * US + F(113, 8) * US  # 48.125 us
PERIODS = {"ActuatorCmd": 200 * US, "BeltEncoder": 200 * US, "CrashSensor": 1000 * US,
           "ActuatorStatus": 1000 * US, "CtrlStatus": 10_000 * US}
# Equal C for all, so blocking is C except for the lowest priority, and every busy period holds one
# instance of each higher-priority frame (4 C < 200 us): R_m = B + (m + 1) C.
WCRT = {"ActuatorCmd": 2 * C, "BeltEncoder": 3 * C, "CrashSensor": 4 * C, "ActuatorStatus": 5 * C,
        "CtrlStatus": 5 * C}


@pytest.fixture(scope="module")
def report():
    """The budget of the 28-state synthetic design (fast: no design run), 20000 steps."""
    dd = make_design(14)
    return budget.run_budget(20_000, design=(dd, "tests/designs.py"), c_steps=100_000)


def test_bus_figures_equal_the_hand_formulas(report):
    assert C == F(48125, 10**9)
    assert report["bus_load_worst_case"] == float(sum(C / t for t in PERIODS.values())) == 0.5823125
    assert [f["name"] for f in report["frames"]] == list(PERIODS)
    for f in report["frames"]:
        assert f["period_s"] == float(PERIODS[f["name"]])
        assert f["tx_time_s"] == float(C)
        assert f["wcrt_s"] == float(WCRT[f["name"]]), f["name"]
    assert report["schedulable"]


def test_execution_times_fit_the_tick(report):
    assert report["nx"] == 28 and report["period_us"] == 100
    s = report["step_time_us"]
    assert s["n"] == 20_000 and s["median"] <= 20.0 and s["p99"] <= 50.0, s
    assert report["core_end_state"]["state"] == 2  # stayed ACTIVE: realistic frames, no fault
    n = report["node_cycle_us"]
    assert n["n"] == 20_000 and n["median"] >= s["median"] and n["median"] <= 100.0, n
    c = report["c_step_us"]
    assert c["n"] == 100_000 and c["median"] <= 10.0 and c["loop_mean"] <= 10.0, c
    assert report["c_step_f32_us"]["median"] <= 10.0


def test_latency_chain_by_hand(report):
    lc = report["latency_chain"]
    des = load_design(make_design(14))
    # BeltEncoder WCRT 144.375 us: read at the tick boundary 200 us after the sample
    assert lc["core_tick"] == 2 == math.ceil(3 * 48.125 / 100)
    exec_us = report["node_cycle_us"]["p999"]
    assert lc["command_delay_ticks"] == math.ceil((exec_us + 96.25) / 100)
    assert lc["assumed_command_delay_ticks"] == des.actuator.delay_ticks + 1 == 2
    assert lc["command_delay_ok"] == (lc["command_delay_ticks"] <= 2)
    assert lc["end_to_end_s"] == pytest.approx((lc["core_tick"] + lc["command_delay_ticks"]) * 1e-4)


def test_steps_below_the_minimum_is_an_input_error():
    from sim.errors import InputError

    with pytest.raises(InputError, match="--steps"):
        budget.run_budget(10, design=(make_design(3), "x"))


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_cli_prints_valid_json_with_the_keys():
    res = subprocess.run([sys.executable, "-m", "hil", "budget", "--json", "--steps", "20000"],
                         capture_output=True, text=True, cwd=REPO, timeout=600)
    assert res.returncode == 0, res.stderr
    r = json.loads(res.stdout)
    for key in ("nx", "step_time_us", "bus_load_worst_case", "frames", "node_cycle_us", "c_step_us",
                "latency_chain", "period_us"):
        assert key in r, key
    assert set(r["step_time_us"]) >= {"median", "p99", "p999", "max"}
    assert r["period_us"] == 100 and r["step_time_us"]["n"] == 20_000
    assert all(set(f) >= {"name", "period_s", "wcrt_s"} for f in r["frames"])
