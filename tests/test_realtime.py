"""Real-time and lock-step SIL in two node processes over the ``ipc`` interface (hil.ipc_bus)."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from activebelt.sil_run import run_sil
from hil import node_glue
from hil import runner as hr
from hil.runner import SilRun
from sim.crash.pulses import parse_pulse
from sim.design.design_file import design_for
from sim.design.json_file import design_text


@pytest.fixture(scope="module")
def design(plant, tmp_path_factory):
    """(design dict, design.json path) for ncap56."""
    des = design_for(parse_pulse("ncap56"), plant=plant)
    path = tmp_path_factory.mktemp("design") / "design.json"
    path.write_text(design_text(des))
    return des, path


def test_realtime_sil_in_two_processes_writes_the_deadline_figures(design, plant, tmp_path):
    des, path = design
    run = SilRun("ncap56", des, design_path=path, mode="realtime", t_end_s=0.05, bus="ipc")
    _trace, s = run_sil(run, tmp_path, bus_kind="ipc", bus_text="ipc", plant_model=plant)
    n = s["ticks_plant"]
    assert s["realtime_mode"].startswith("two processes")
    assert s["ticks"] == n == s["ticks_controller"] == 501
    assert 0 <= s["overruns"] <= n
    for role in ("ctrl", "plant"):
        node = s["realtime"][role]
        assert node["ticks"] == n and 0 <= node["overruns"] <= n
        lat = node["lateness_us"]
        assert all(math.isfinite(lat[k]) and lat[k] >= 0 for k in ("median", "p99", "p999", "max"))
        assert lat["median"] <= lat["p99"] <= lat["p999"] <= lat["max"]
        # granted or refused, the node says which
        assert node["priority"] == "SCHED_FIFO 10" or node["priority"].startswith("SCHED_OTHER, FIFO refused")
        assert node["affinity"] and node["affinity"] == s["affinity"][role]
    assert s["lateness_us"] == s["realtime"]["ctrl"]["lateness_us"]
    assert s["priority"] == s["realtime"]["ctrl"]["priority"]
    cpus = dict(zip(("plant", "ctrl"), hr.node_cpus()[:2], strict=True))
    for role, cpu in cpus.items():
        if s["realtime"][role]["affinity_note"].startswith("pinned"):
            assert s["affinity"][role] == [cpu]  # each node on the core the runner gave it
    assert len(s["load_avg"]["start"]) == len(s["load_avg"]["end"]) == 3
    assert s["bus_stats"]["ctrl"]["rx"] > 0 and s["bus_stats"]["plant"]["rx"] > 0  # the frames crossed


def test_lockstep_over_ipc_gives_the_in_process_trace(design, plant, tmp_path):
    des, path = design
    files = {}
    for kind in ("virtual", "ipc"):
        run = SilRun("ncap56", des, design_path=path, mode="lockstep", t_end_s=0.03, bus=kind)
        run_sil(run, tmp_path / kind, bus_kind=kind, bus_text=kind, plant_model=plant)
        files[kind] = {f: (tmp_path / kind / f).read_bytes() for f in ("frames.log", "trace.csv")}
    assert files["ipc"]["frames.log"] == files["virtual"]["frames.log"]  # the same frames, byte for byte
    assert files["ipc"]["trace.csv"] == files["virtual"]["trace.csv"]


def test_a_host_that_refuses_priority_and_affinity_gives_a_stated_fallback(monkeypatch):
    def refuse(*_a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(node_glue.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(node_glue.os, "sched_setaffinity", refuse)
    host = node_glue.realtime_host(0, 10)
    assert host["priority"].startswith("SCHED_OTHER, FIFO refused: ")
    assert "Operation not permitted" in host["priority"]
    assert host["affinity_note"].startswith("pinning to core 0 refused")
    assert host["affinity"]  # what the process may still run on
    assert node_glue.realtime_host(None, 0)["priority"] == "SCHED_OTHER (FIFO not asked)"


def test_a_failed_node_process_does_not_leave_its_peer_waiting(monkeypatch, tmp_path):
    monkeypatch.setattr(hr, "PEER_EXIT_GRACE_S", 0.1)
    logs = {r: (tmp_path / f"{r}.err").open("w+") for r in ("ctrl", "plant")}
    procs = {
        "ctrl": subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"], stderr=logs["ctrl"]),
        "plant": subprocess.Popen([sys.executable, "-c", "import sys; sys.exit('plant node: error: boom')"],
                                  stderr=logs["plant"]),
    }
    errors = hr._wait_nodes(procs, logs, timeout_s=120)
    assert all(p.poll() is not None for p in procs.values())  # the waiting one was ended
    assert any(e.startswith("plant node exit 1") and "boom" in e for e in errors)


@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="gcc not installed")
def test_realtime_with_the_c_step_in_the_controller_node(design, plant, tmp_path):
    """``sil --mode realtime --controller c`` over ipc: the controller process runs the C core (the
    node inherits the choice), on its own schedule, and says so; the loop still closes."""
    import sim.codegen.c_firmware  # noqa: F401 (registers the C core)

    des, path = design
    run = SilRun("ncap56", des, design_path=path, mode="realtime", t_end_s=0.05, bus="ipc", controller="c")
    _trace, s = run_sil(run, tmp_path, bus_kind="ipc", bus_text="ipc", plant_model=plant)
    assert s["controller"]["controller_impl"] == "c"
    assert s["realtime_mode"].startswith("two processes")
    assert s["ticks"] == s["ticks_plant"] == 501
    assert s["step_time_core"]["n"] == s["ticks_controller"] == 501
    assert s["bus_stats"]["ctrl"]["rx"] > 0 and s["bus_stats"]["plant"]["rx"] > 0
