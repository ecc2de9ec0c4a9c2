"""The compiled plant node (sim.codegen.c_plant), the C firmware on ipc, and whether a real-time run
says it kept time (hil.host_floor). Real gcc, real processes over the real ipc link: no mocks."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from activebelt.sil_run import run_sil
from hil import host_floor
from hil.node_glue import PROGRAM_SPIN_NS
from hil.runner import SilRun
from rt.errors import InputError
from sim.common import cbuild
from sim.design.json_file import design_text

pytestmark = pytest.mark.skipif(not cbuild.have_compiler(), reason="needs a C compiler")
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def design(one_design, tmp_path_factory):
    path = tmp_path_factory.mktemp("design") / "design.json"
    path.write_text(design_text(one_design))
    return one_design, path


def _run(design, out, **kw):
    des, path = design
    run = SilRun("ncap56", des, design_path=path, **kw)
    return run_sil(
        run, out, bus_kind=kw.get("bus", "virtual").split(":")[0], bus_text=kw.get("bus", "virtual")
    )


def test_lockstep_c_plant_gives_the_python_plants_run_bit_for_bit(design, plant, tmp_path):
    # the derived bound is 0 (sim.codegen.c_plant's docstring): the same IEEE operations in the same
    # order, the sensor sequences the Python plant's own; so every frame byte and every trace value agree
    files = {}
    for name, kw in (
        ("python", {"bus": "virtual"}),
        ("c", {"bus": "ipc", "plant": "c"}),
        ("c_c", {"bus": "ipc", "plant": "c", "controller": "c"}),
    ):
        kw.setdefault("controller", "python")
        _trace, s = _run(design, tmp_path / name, mode="lockstep", t_end_s=0.06, **kw)
        files[name] = {f: (tmp_path / name / f).read_bytes() for f in ("frames.log", "trace.csv")}
        assert s["controller"]["final_state"] == "ACTIVE"
        assert s["actuator_commands_rx"]["ok"] > 0 and s["plant_failed_at_tick"] is None
    for name in ("c", "c_c"):
        assert files[name] == files["python"], name


def test_c_plant_refuses_link_faults_and_a_bus_it_cannot_speak(design, tmp_path):
    with pytest.raises(InputError, match="plant->ctrl"):
        _run(
            design,
            tmp_path / "f",
            mode="lockstep",
            t_end_s=0.01,
            bus="ipc",
            plant="c",
            faults_spec="drop:rate=0.5;frame=BeltEncoder",
        )
    with pytest.raises(InputError, match="node process"):
        _run(design, tmp_path / "v", mode="lockstep", t_end_s=0.01, bus="virtual", plant="c")


def test_realtime_on_the_virtual_bus_is_refused_with_one_line(design, tmp_path):
    with pytest.raises(InputError, match="own clock in its own process"):
        _run(design, tmp_path / "v", mode="realtime", t_end_s=0.01, bus="virtual")


def test_realtime_c_firmware_against_the_c_plant_keeps_time_and_says_so(design, tmp_path):
    _trace, s = _run(
        design, tmp_path / "rt", mode="realtime", t_end_s=0.05, bus="ipc", plant="c", controller="c"
    )
    n = s["ticks_plant"]
    # on a loaded host (CI runs two test workers on two cores) a run may legitimately not keep time,
    # and then its frames may arrive stale and end it SAFE: what must hold is that it runs every tick,
    # reports each node against its own floor and stale bound, and that a run that kept time kept
    # its frames in time (ACTIVE to the end)
    assert s["controller"]["final_state"] in ("ACTIVE", "SAFE")
    for role in ("plant", "ctrl"):
        node, fl = s["realtime"][role], s["host_floor"][role]
        assert node["ticks"] == n and fl["ticks"] == n
        # each program records the spin it waited with, the floor says the one it used: the same wait
        assert node["spin_us"] == fl["spin_us"] == PROGRAM_SPIN_NS / 1e3
        v = s["realtime_nodes"][role]
        assert v["lateness_p99_us"] == node["lateness_us"]["p99"]
        assert v["lateness_max_us"] == node["lateness_us"]["max"]
        assert v["stale_bound_us"] is not None and v["stale_bound_us"] > 0
        assert v["kept"] == (v["overrun_fraction"] <= v["floor_overrun_fraction"] + host_floor.OVERRUN_BAND
                             and v["lateness_max_us"] <= v["stale_bound_us"])
    assert s["realtime_kept"] == all(v["kept"] for v in s["realtime_nodes"].values())
    assert s["realtime_kept"] == (not s["realtime_not_kept"])
    if s["realtime_kept"]:
        assert s["controller"]["final_state"] == "ACTIVE"


def test_the_spin_takes_the_sleeps_wake_up_lateness_out():
    # the same loop with and without the programs' spin, one after the other, pinned at SCHED_FIFO (so
    # other work on a loaded host cannot delay it: it preempts every SCHED_OTHER task). A sleep wakes
    # after its deadline by the host's timer path (microseconds on bare metal, tens on a VM). With the
    # spin, a tick whose sleep woke less than the spin late is left by one clock read at most: tens of
    # ns. So at the median (a host whose median wake-up is 50 us late has no real time to show) the
    # lateness is under 1 us with the spin, and above it without: the loop without work is that host
    cpu = sorted(os.sched_getaffinity(0))[-1]
    ticks = 2000
    sleep = host_floor.measure({"f": (cpu, 10, (0, 0))}, ticks)["f"]
    if not sleep["fifo"]:
        pytest.skip("SCHED_FIFO not granted (needs root, CAP_SYS_NICE or an rtprio limit)")
    spin = host_floor.measure({"f": (cpu, 10, (PROGRAM_SPIN_NS, 0))}, ticks)["f"]
    assert sleep["ticks"] == spin["ticks"] == ticks and spin["fifo"]
    assert sleep["spin_us"] == 0.0 and spin["spin_us"] == PROGRAM_SPIN_NS / 1e3  # the spin it waited with
    assert spin["lateness_us"]["median"] < 1.0 < sleep["lateness_us"]["median"]


def test_the_floor_refuses_bad_arguments_in_one_line():
    exe = str(host_floor.floor_program())
    for argv in (["10", "-1", "0", "abc", "0"], ["10", "-1", "0", "100000", "0"], ["10", "-1", "0"]):
        r = subprocess.run([exe, *argv], capture_output=True, text=True, timeout=30)
        assert r.returncode == 2 and r.stdout == "" and len(r.stderr.splitlines()) == 1, argv
        assert r.stderr.startswith("floor: error:")


@pytest.mark.parametrize("spin_us", ["-1", "100", "abc", "50us", ""])
@pytest.mark.parametrize("program", ["ab_plant", "ab_firmware"])
def test_the_programs_refuse_a_spin_outside_the_tick(design, program, spin_us, tmp_path):
    from rt.config import load_design_or_set
    from sim.codegen.c_main import build_firmware
    from sim.codegen.c_plant import build_plant

    exe, mode = (build_plant(), "--start-ns") if program == "ab_plant" else (
        build_firmware(load_design_or_set(design[0])), "--ticks")
    argv = [str(exe), "--bus", "ipc:x", "--out", str(tmp_path / "r"), mode, "1", "--spin-us", spin_us]
    r = subprocess.run(argv, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=60)
    assert r.returncode == 2 and r.stderr.startswith(f"{program}: error: bad or missing options")
    assert not (tmp_path / "r").exists()


def test_verdict_names_the_late_node():
    fl = {r: {"overruns": 10, "ticks": 1000, "lateness_us": {"p99": 20.0}} for r in ("plant", "ctrl")}
    ok = {
        "ticks": 1000,
        "ticks_expected": 1000,
        "overruns": 19,
        "lateness_us": {"p99": 30.0},
    }  # 1.9 % <= 1 + 1 %
    late = dict(ok, overruns=21)  # 2.1 %: beyond the floor's 1 % plus the 1-point band
    v = host_floor.verdict({"plant": late, "ctrl": ok}, fl)
    assert not v["realtime_kept"] and len(v["realtime_not_kept"]) == 1
    assert v["realtime_not_kept"][0].startswith("plant node overran 2.1 %")
    v = host_floor.verdict({"plant": ok, "ctrl": late}, fl)
    assert not v["realtime_kept"] and v["realtime_not_kept"][0].startswith("ctrl node")
    short = dict(ok, ticks=900)
    assert host_floor.verdict({"plant": ok, "ctrl": short}, fl)["realtime_not_kept"] == [
        "ctrl node ran 900 of 1000 ticks"
    ]
    assert host_floor.verdict({"plant": ok, "ctrl": ok}, fl)["realtime_kept"]
    # one stall past the stale bound decides the crash, however few overruns it costs
    stall = dict(ok, lateness_us={"p99": 30.0, "max": 1371.0})
    bounds = {"plant": 800.0, "ctrl": 800.0}
    v = host_floor.verdict({"plant": ok, "ctrl": stall}, fl, bounds)
    assert v["realtime_not_kept"] == [
        "ctrl node woke 1371 us late: past 800 us its peer sees its frames stale"
    ]
    fl_stall = dict(fl, ctrl=dict(fl["ctrl"], lateness_us={"p99": 20.0, "max": 1305.0}))
    v = host_floor.verdict({"plant": ok, "ctrl": stall}, fl_stall, bounds)
    assert v["realtime_not_kept"][0].endswith("(the host floor itself woke 1305 us late: the host stalls)")
    assert host_floor.verdict({"plant": ok, "ctrl": dict(stall, lateness_us={"max": 800.0})}, fl, bounds)[
        "realtime_kept"
    ]


def test_stale_bounds_follow_the_designs_timeouts(one_design):
    # encoder: stale after 10 ticks without a frame, one every 2: a wake-up 8 ticks late is the most
    # it bears; the plant's command timeout is 10 ticks, a command every 2 ticks: the same 8
    from rt.config import load_design

    des = load_design(one_design)
    b = host_floor.stale_bounds_us(des)
    s, sen = des.safety, des.sensors
    assert b["plant"] == 100.0 * min(
        s.encoder_timeout_ticks - sen.encoder_period_ticks,
        s.accel_timeout_ticks - sen.accel_period_ticks,
        s.actuator_timeout_ticks - 10,
    )
    assert b["ctrl"] == 800.0


def test_a_late_plant_node_is_reported_and_require_realtime_exits_1(design, tmp_path):
    # the Python plant node (the 14-DOF model stepped from Python at 10 kHz) cannot keep 100 us on this
    # kind of host (13-27 % overruns, issue 25): a real late node, reported as such; the controller is
    # the C firmware program, which keeps time
    des, path = design
    out = tmp_path / "late"
    cmd = [
        sys.executable,
        "-m",
        "activebelt",
        "sil",
        "--mode",
        "realtime",
        "--bus",
        "ipc",
        "--controller",
        "c",
        "--design",
        str(path),
        "--pulse",
        "ncap56",
        "--out",
        str(out),
        "--require-realtime",
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
    s = json.loads((out / "summary.json").read_text())
    # each node's floor waited as the node did (a Python node picks its spin by what it was granted)
    for role in ("plant", "ctrl"):
        assert s["realtime"][role]["spin_us"] == s["host_floor"][role]["spin_us"]
    # the node under test's own verdict: another node late too (a loaded host) does not hide it, and
    # a run where only the other node was late has no late plant node to report
    if s["realtime_nodes"]["plant"]["kept"]:
        pytest.skip("the Python plant kept 10 kHz on this host in this run: no late plant node to report")
    assert p.returncode == 1, p.stderr
    assert any(r.startswith("plant node") for r in s["realtime_not_kept"])
    assert "activebelt: the run did not keep real time: plant node" in p.stdout
    brief = json.loads(p.stdout.splitlines()[-2])
    assert brief["realtime_kept"] is False and set(brief["realtime"]) == {"plant", "ctrl"}


def test_a_late_controller_node_is_reported(design, tmp_path):
    # the Python core in the Python controller node against the C plant: the node is late (its cycle
    # costs more than a tick here); the plant program keeps time
    _trace, s = _run(
        design, tmp_path / "late", mode="realtime", t_end_s=0.1, bus="ipc", plant="c", controller="python"
    )
    for role in ("plant", "ctrl"):
        assert s["realtime"][role]["spin_us"] == s["host_floor"][role]["spin_us"]
    # as above: the controller node's own verdict decides whether there is a late node to report
    if s["realtime_nodes"]["ctrl"]["kept"]:
        pytest.skip("the Python core kept 10 kHz on this host in this run: no late controller node to report")
    assert not s["realtime_kept"]
    assert any(r.startswith("ctrl node") for r in s["realtime_not_kept"])


def test_sil_without_a_compiler_refuses_before_writing_anything(design, tmp_path):
    """(``design``: the plant library and the one design are in the build cache, whatever ran before.)"""
    cache = tmp_path / "cache"
    cache.mkdir()
    home = Path(cbuild.cache_dir())
    for p in home.iterdir():  # the plant library and the designs, but no C core and no programs
        if p.name == "designs" or p.name.startswith("libabplant-"):
            os.symlink(p, cache / p.name)
    out = tmp_path / "run"
    env = dict(os.environ, CC=str(tmp_path / "no-such-cc"), ACTIVEBELT_CACHE=str(cache))
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "activebelt",
            "sil",
            "--controller",
            "c",
            "--bus",
            "ipc",
            "--plant",
            "c",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=300,
    )
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("activebelt: error: ")
    assert "C compiler" in p.stderr
    assert not out.exists()
    shutil.rmtree(cache)


def test_the_program_regenerates_identically_and_says_from_what(plant):
    from rt._generated.frames import DBC_SHA256
    from sim.codegen import c_plant

    a, b = c_plant.render_sources(plant), c_plant.render_sources(plant)
    assert a == b
    head = a[c_plant.MAIN_SOURCE].splitlines()[:2]
    assert "Generated by sim/codegen/c_plant.py" in head[0] and DBC_SHA256 in head[1]


@pytest.mark.parametrize(
    "args, first",
    [
        (["--require-realtime"], "activebelt: error: --require-realtime applies to --mode realtime only"),
        (
            ["--mode", "realtime", "--bus", "virtual"],
            "activebelt: error: --mode realtime runs each node on its own clock",
        ),
        (["--plant", "c", "--bus", "virtual"], "activebelt: error: --plant c speaks SocketCAN and ipc"),
        (
            ["--mode", "realtime", "--bus", "vm"],
            "activebelt: error: --bus vm --mode realtime needs --controller c --plant c",
        ),
    ],
)
def test_sil_refuses_what_cannot_keep_time_in_one_line_before_any_work(tmp_path, args, first):
    out = tmp_path / "run"
    p = subprocess.run(
        [sys.executable, "-m", "activebelt", "sil", *args, "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert p.returncode == 2 and p.stderr.startswith(first), p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not out.exists()
