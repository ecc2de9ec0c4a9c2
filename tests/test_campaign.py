"""``activebelt campaign``: sampling, the store, and real dask clusters (a LocalCluster, and a scheduler
with workers started by the ``dask`` command line on 127.0.0.1), through the real command line."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from activebelt.campaign import sampling
from activebelt.campaign.spec import parse_factors

REPO = Path(__file__).resolve().parents[1]
DASK = str(Path(sys.executable).parent / "dask")
VOLATILE = {"wall_s", "worker", "command"}  # differ between two runs of the same case
# a fixed code version for the clients and workers of these tests: the checkout may be edited while they
# run (the computed version, a hash of the source tree, would then differ from one process to the next)
ENV = {**os.environ, "ACTIVEBELT_CODE_VERSION": "test-campaign"}

# tiny passive cases (~0.5 s each): short pulses
SPEC = """
[campaign]
name = "t"
[factors]
shape = "halfsine"
dv_kph = {{ min = 20, max = 30, levels = 2 }}
duration_ms = 30
restraint = "passive:load_limit_kn=4,pretensioner_mm=100"
occupant_mass = {masses}
{extra}
"""


def write_spec(tmp_path: Path, masses="[0.9, 1.1]", extra="", name="spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(SPEC.format(masses=masses, extra=extra))
    return p


def cli(*args, timeout=240, **kw):
    return subprocess.run(
        [sys.executable, "-m", "activebelt", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=timeout,
        env=ENV,
        **kw,
    )


def stable(rows):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


def read_rows(out: Path):
    from activebelt.campaign.results import read_parquet

    return read_parquet(out / "results.parquet")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout_s: float, what: str):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def dask_cluster():
    """``start(n_workers) -> (address, [worker Popen])``: a dask scheduler and workers on 127.0.0.1 (the
    ``dask`` command line, no nanny: a worker's pid is the worker), all killed at the end."""
    procs: list[subprocess.Popen] = []

    def start(n_workers: int):
        port = free_port()
        addr = f"tcp://127.0.0.1:{port}"
        procs.append(
            subprocess.Popen(
                [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                cwd=REPO,
                env=ENV,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        workers = []
        for i in range(n_workers):
            w = subprocess.Popen(
                [DASK, "worker", addr, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", f"w{i}"],
                cwd=REPO,
                env=ENV,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            procs.append(w)
            workers.append(w)
        return addr, workers

    yield start
    for p in reversed(procs):
        if p.poll() is None:
            p.kill()
        p.wait(timeout=30)


# ------------------------------------------------------------------------------------ sampling


def test_grid_random_and_saltelli_sample_counts_and_bounds():
    fs = parse_factors(
        {
            "shape": ["halfsine", "haversine"],
            "dv_kph": {"min": 20, "max": 40, "levels": 3},
            "duration_ms": 50,
            "seed": {"min": 1, "max": 3},
        },
        "t",
    )
    g = sampling.grid(fs)
    assert len(g) == 2 * 3 * 1 * 3
    assert {s["dv_kph"] for s in g} == {20.0, 30.0, 40.0} and {s["seed"] for s in g} == {1, 2, 3}
    r1, r2 = sampling.random_draws(fs, 50, seed=7), sampling.random_draws(fs, 50, seed=7)
    assert r1 == r2 != sampling.random_draws(fs, 50, seed=8)
    assert all(20 <= s["dv_kph"] <= 40 and s["seed"] in (1, 2, 3) and s["duration_ms"] == 50 for s in r1)
    sal = sampling.saltelli(fs, 8, seed=1)
    assert len(sal) == 8 * (3 + 2)  # three varying factors, first and total order
    assert {s["shape"] for s in sal} == {"halfsine", "haversine"} and {s["seed"] for s in sal} <= {1, 2, 3}


def test_a_case_key_changes_with_the_code_version_and_the_files_it_reads(tmp_path):
    from activebelt.campaign.cases import case_key

    design = tmp_path / "d.json"
    design.write_text("{}")
    argv = ["simulate", "--pulse", "fw50", "--restraint", "controlled", "--design", str(design)]
    k = case_key(argv, "v1")
    assert k == case_key(list(argv), "v1") != case_key(argv, "v2")
    design.write_text('{"changed": 1}')
    assert case_key(argv, "v1") != k


# ------------------------------------------------------------------------------- bad specs


@pytest.mark.parametrize(
    "extra, message",
    [
        ("colour = 'red'", "unknown factor 'colour'"),
        ("[factors.plant]\nrib_k_npm = { min = 'x1.2', max = 'x0.8', levels = 2 }", "empty range"),
        ("[factors.plant]\nno_such_param = 1.0", "unknown plant parameter 'no_such_param'"),
        ("seed = []", "empty list"),
    ],
)
def test_a_bad_spec_is_one_line_and_exit_2_before_any_case(tmp_path, extra, message):
    spec = write_spec(tmp_path, extra=extra)
    r = cli("campaign", spec, "--out", tmp_path / "out", "--workers", "1")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("activebelt: error: ") and r.stderr.count("\n") == 1, r.stderr
    assert message in r.stderr
    assert not (tmp_path / "out").exists()


def test_unreachable_scheduler_and_unwritable_out_are_one_line_errors(tmp_path):
    spec = write_spec(tmp_path)
    out = tmp_path / "out"
    r = cli("campaign", spec, "--out", out, "--scheduler", f"tcp://127.0.0.1:{free_port()}")
    assert r.returncode == 2 and r.stderr.startswith("activebelt: error: cannot reach the dask scheduler")
    assert r.stderr.count("\n") == 1
    assert not out.exists()  # nothing ran, no empty cases/ and runs/ either
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    r = cli("campaign", spec, "--out", blocker / "sub", "--workers", "1")
    assert r.returncode == 2 and r.stderr.startswith(f"activebelt: error: --out {blocker / 'sub'}: ")
    assert r.stderr.count("\n") == 1 and "is not a folder" in r.stderr


# ---------------------------------------------------------------------- runs on real clusters


def test_the_local_cluster_runs_its_workers_without_the_profiler_and_dask_malloc_trim(monkeypatch):
    """The campaign's own LocalCluster turns off what slows a CPU-bound case in a worker thread (the
    statistical profiler, the 20 ms tick, the 100 ms memory check, dask's MALLOC_TRIM_THRESHOLD_) for
    its workers only: the client's dask settings are as they were."""
    import dask
    import dask.distributed  # noqa: F401  (loads the distributed settings)

    from activebelt.campaign.runner import connect

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    before = dask.config.get("distributed.worker.profile.enabled")

    def settings(dask_worker):
        return {
            "profiler": "profile" in dask_worker.periodic_callbacks,
            "tick_s": dask_worker._tick_interval,
            "memory_check_s": dask_worker.memory_manager.memory_monitor_interval,
            "trim": os.environ.get("MALLOC_TRIM_THRESHOLD_"),
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        }

    import warnings

    taken = socket.socket()  # dask's default dashboard port, taken: no 4-line warning for the user
    try:
        taken.bind(("0.0.0.0", 8787))
        taken.listen(1)
    except OSError:
        pass  # taken already
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with connect(1, None, quiet=True) as (client, _):
                seen = list(client.run(settings).values())
    finally:
        taken.close()
    assert not [w for w in caught if "already in use" in str(w.message)]
    assert seen == [{"profiler": False, "tick_s": 0.5, "memory_check_s": 1.0, "trim": None,
                     "blas_threads": "1"}]
    assert dask.config.get("distributed.worker.profile.enabled") == before


def test_scheduler_with_two_workers_gives_the_rows_of_one_local_worker(tmp_path, dask_cluster):
    spec = write_spec(tmp_path)
    addr, _ = dask_cluster(2)
    r = cli("campaign", spec, "--out", tmp_path / "remote", "--scheduler", addr)
    assert r.returncode == 0, r.stderr
    r1 = cli("campaign", spec, "--out", tmp_path / "local", "--workers", "1")
    assert r1.returncode == 0, r1.stderr
    remote, local = read_rows(tmp_path / "remote"), read_rows(tmp_path / "local")
    assert len(remote) == 4 and all(row["status"] == "ok" for row in remote)
    assert stable(remote) == stable(local)
    assert len({row["worker"] for row in remote}) == 2  # both workers took cases
    meta = json.loads((tmp_path / "remote" / "campaign.json").read_text())
    assert meta["complete"] and meta["counts"]["ok"] == 4 and meta["cluster"] == addr
    # each row's summary is its run folder's summary.json
    for row in remote:
        s = json.loads((tmp_path / "remote" / "runs" / row["key"] / "summary.json").read_text())
        assert s["chest_a3ms_g"] == row["chest_a3ms_g"] and s["complete"]


def test_a_killed_worker_loses_no_case_and_runs_none_twice(tmp_path, dask_cluster):
    spec = write_spec(tmp_path, masses="[0.85, 0.95, 1.05, 1.15]")  # 8 cases
    addr, workers = dask_cluster(2)
    out = tmp_path / "out"
    camp = subprocess.Popen(
        [sys.executable, "-m", "activebelt", "campaign", str(spec), "--out", str(out), "--scheduler", addr],
        cwd=REPO,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for(
            lambda: (out / "cases").is_dir() and any((out / "cases").glob("*.json")), 180, "a first case"
        )
        workers[0].kill()
        stdout, stderr = camp.communicate(timeout=300)
    finally:
        if camp.poll() is None:
            camp.kill()
    assert camp.returncode == 0, stderr
    rows = read_rows(out)
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)
    assert len({r["key"] for r in rows}) == 8
    assert sorted(p.stem for p in (out / "cases").glob("*.json")) == sorted(r["key"] for r in rows)


def test_ctrl_c_leaves_a_consistent_store_and_a_rerun_runs_only_the_missing(tmp_path, terminal_sigint):
    # one case fails (a spool so light that the fixed-step integrator cannot carry the plant: the
    # run's own failure, which no check before the run can see); the others go on
    spec = write_spec(
        tmp_path, masses="[0.85, 0.95, 1.05]", extra="[factors.plant]\nspool_mass_kg = [0.3, 0.0001]"
    )
    out = tmp_path / "out"
    camp = subprocess.Popen(
        [sys.executable, "-m", "activebelt", "campaign", str(spec), "--out", str(out), "--workers", "1"],
        cwd=REPO,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    try:
        wait_for(
            lambda: (out / "cases").is_dir() and len(list((out / "cases").glob("*.json"))) >= 2,
            180,
            "two cases",
        )
        # Ctrl-C on a terminal: SIGINT to every process of the group, the dask workers too
        os.killpg(camp.pid, signal.SIGINT)
        _, stderr = camp.communicate(timeout=120)
    finally:
        if camp.poll() is None:
            os.killpg(camp.pid, signal.SIGKILL)
    assert camp.returncode == 130, stderr
    assert stderr.rstrip().endswith("activebelt: interrupted") and "Traceback" not in stderr, stderr
    records = {p.stem: json.loads(p.read_text()) for p in (out / "cases").glob("*.json")}  # each one whole
    assert not list((out / "cases").glob(".tmp-*"))
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["interrupted"] and not meta["complete"]
    stored = len(records)
    assert 2 <= stored and meta["counts"]["missing"] == 12 - stored
    # the cases that finished before the interrupt are counted as run now
    assert meta["counts"]["run_now_ok"] + meta["counts"]["run_now_failed"] == stored
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "cases").glob("*.json")}
    r = cli("campaign", spec, "--out", out, "--workers", "1")
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["complete"] and meta["counts"]["run_now"] == 12 - stored
    assert all((out / "cases" / n).stat().st_mtime_ns == t for n, t in mtimes.items())  # not rerun
    rows = read_rows(out)
    failed = [row for row in rows if row["status"] == "failed"]
    assert len(failed) == 6 and all(row["factor.plant.spool_mass_kg"] == 0.0001 for row in failed)
    assert all(row["error"] and "\n" not in row["error"] for row in failed)
    assert all(row["status"] == "ok" and row["chest_a3ms_g"] > 0 for row in rows if row not in failed)
    report = (out / "report.md").read_text()
    assert "## Failed cases" in report and "activebelt simulate --pulse" in report
    assert "![histograms](t-histograms.png)" in report and (out / "t-histograms.png").stat().st_size > 0


def test_limit_runs_part_and_the_rerun_completes(tmp_path):
    spec = write_spec(tmp_path, masses="1.0")  # 2 cases
    out = tmp_path / "out"
    r = cli("campaign", spec, "--out", out, "--workers", "1", "--limit", "1")
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["counts"]["ok"] == 1 and meta["counts"]["missing"] == 1 and not meta["complete"]
    assert [row["status"] for row in read_rows(out)].count("missing") == 1
    r = cli("campaign", spec, "--out", out, "--workers", "1")
    meta = json.loads((out / "campaign.json").read_text())
    assert r.returncode == 0 and meta["complete"] and meta["counts"]["run_now"] == 1
    # a case's rerun command is an ordinary simulate run that gives the same summary
    row = read_rows(out)[0]
    cmd = row["command"].split()
    assert cmd[:2] == ["activebelt", "simulate"]
    alone = tmp_path / "alone"
    rr = cli(*cmd[1:-1], alone)
    assert rr.returncode == 0, rr.stderr
    assert json.loads((alone / "summary.json").read_text())["chest_a3ms_g"] == row["chest_a3ms_g"]
    assert os.path.isdir(out / "runs" / row["key"])


# ------------------------------------------------------------------ designs, runners, pre-crash


def _spec_of(tmp_path: Path, text: str):
    from activebelt.campaign.spec import load_spec

    p = tmp_path / "s.toml"
    p.write_text(text)
    return load_spec(str(p))


def test_controlled_cases_get_the_campaign_design_and_passive_ones_drop_what_they_do_not_use(tmp_path):
    from activebelt.campaign.cases import make_cases, one_design_path, one_designs_needed

    spec = _spec_of(
        tmp_path,
        '[factors]\npulse = "fw50"\nseed = [1, 2]\nprecrash = ["on", "off"]\n'
        'actuator = ["electric", "semi-active"]\nrestraint = ["controlled", "passive"]\n',
    )
    assert spec.design == "one" and spec.runner == "simulate"
    cases = make_cases(spec, sampling.samples(spec), tmp_path / "designs")
    assert len(cases) == 16
    controlled = [c for c in cases if c.factors["restraint"] == "controlled"]
    passive = [c for c in cases if c.factors["restraint"] == "passive"]
    for c in controlled:
        a = c.argv
        design = a[a.index("--design") + 1]
        assert design == one_design_path(tmp_path / "designs", c.factors["actuator"])
        assert a[a.index("--precrash") + 1] == c.factors["precrash"]
        assert a[a.index("--seed") + 1] == str(c.factors["seed"])
    assert len({c.key for c in controlled}) == 8
    # a passive belt has no sensors, actuator or design: its 8 samples are one run
    assert all(not {"--seed", "--design", "--precrash", "--actuator"} & set(c.argv) for c in passive)
    assert len({c.key for c in passive}) == 1
    needed = one_designs_needed(cases)
    assert sorted(needed.values()) == [("electric", None), ("semi-active", None)] and len(set(needed)) == 2


def test_the_occupant_factor_gives_each_occupant_its_own_one_design(tmp_path):
    """An ``occupant`` factor reaches every case as --occupant (passive ones too: the plant differs)
    and each occupant's controlled cases get the one design made for that occupant's model."""
    from activebelt.campaign.cases import make_cases, one_design_path, one_designs_needed

    spec = _spec_of(tmp_path, '[factors]\npulse = "fw50"\noccupant = ["h3-05f", "h3-95m"]\n'
                              'restraint = ["controlled", "passive"]\n')
    cases = make_cases(spec, sampling.samples(spec), tmp_path / "designs")
    assert len(cases) == 4 and len({c.key for c in cases}) == 4
    for c in cases:
        a = c.argv
        assert a[a.index("--occupant") + 1] == c.factors["occupant"]
        if c.factors["restraint"] == "controlled":
            design = one_design_path(tmp_path / "designs", None, c.factors["occupant"])
            assert a[a.index("--design") + 1] == design
    assert sorted(one_designs_needed(cases).values()) == [(None, "h3-05f"), (None, "h3-95m")]
    # the default occupant's file keeps the name it had before occupants existed
    assert one_design_path(tmp_path, None).endswith("one-electric.json")


def test_per_pulse_and_file_designs_and_the_sil_runner(tmp_path):
    from activebelt.campaign.cases import make_cases

    common = '[factors]\npulse = ["fw50", "ncap56"]\nrestraint = "controlled"\n'
    per = _spec_of(tmp_path, '[campaign]\ndesign = "per-pulse"\n' + common)
    assert all("--design-per-pulse" in c.argv and "--design" not in c.argv for c in make_cases(
        per, sampling.samples(per), tmp_path / "d"))
    (tmp_path / "mine.json").write_text("{}")
    mine = _spec_of(tmp_path, '[campaign]\ndesign = "mine.json"\n' + common)
    assert {c.argv[c.argv.index("--design") + 1] for c in make_cases(mine, sampling.samples(mine))} == {
        str(tmp_path / "mine.json")
    }
    sil = _spec_of(tmp_path, '[campaign]\nrunner = "sil"\n[factors]\npulse = "fw50"\nseed = [1, 2]\n')
    argvs = [c.argv for c in make_cases(sil, sampling.samples(sil), tmp_path / "d")]
    assert all(a[:6] == ("sil", "--bus", "virtual", "--mode", "lockstep", "--pulse") for a in argvs)
    assert all("--restraint" not in a and "--model" not in a and "--design" in a for a in argvs)


def test_the_bound_runner_runs_activebelt_bound_with_its_table_on_each_crash(tmp_path):
    """``runner = "bound"``: each case is ``activebelt bound`` with the [bound] table over the
    defaults (the goal table's yardstick: CTI from the firmware's detection), the case's occupant
    and mass as --occupant / --plant-param, and the one design's actuator unless a factor names
    one; no design file (the bound makes the occupant's one design itself)."""
    from activebelt.campaign.cases import make_cases, one_designs_needed
    from activebelt.campaign.spec import BOUND_DEFAULTS

    spec = _spec_of(tmp_path, '[campaign]\nrunner = "bound"\n[bound]\nmax_evals = 7\n'
                              '[factors]\npulse = ["fw50", "hs30"]\noccupant = ["h3-05f", "h3-95m"]\n'
                              'occupant_mass = [1.0, 1.1]\n')
    assert spec.bound == {**BOUND_DEFAULTS, "max_evals": 7}
    assert (BOUND_DEFAULTS["objective"], BOUND_DEFAULTS["start"]) == ("cti", "firmware")
    cases = make_cases(spec, sampling.samples(spec), tmp_path / "designs")
    assert len(cases) == 8 and len({c.key for c in cases}) == 8
    for c in cases:
        a = c.argv
        assert a[0] == "bound" and "--restraint" not in a and "--design" not in a
        opt = {k: a[a.index(k) + 1] for k in ("--pulse", "--objective", "--start", "--max-evals",
                                                "--actuator", "--occupant", "--search")}
        assert opt == {"--pulse": c.factors["pulse"], "--objective": "cti", "--start": "firmware",
                       "--max-evals": "7", "--actuator": "electric", "--occupant": c.factors["occupant"],
                       "--search": "ideal"}
        m = c.factors["occupant_mass"]
        assert a.count("--plant-param") == 10 and f"thorax_mass_kg=x{m:g}" in a
    assert one_designs_needed(cases) == {}
    other = _spec_of(tmp_path, '[campaign]\nrunner = "bound"\n[factors]\npulse = "fw50"\n'
                               'actuator = "semi-active"\n')
    (c,) = make_cases(other, sampling.samples(other), tmp_path / "designs")
    assert c.argv[c.argv.index("--actuator") + 1] == "semi-active"
    assert c.argv[c.argv.index("--max-evals") + 1] == str(BOUND_DEFAULTS["max_evals"])


@pytest.mark.parametrize("text, message", [
    ('[campaign]\nrunner = "bound"\nmodel = "linear"\n', "nonlinear plant only"),
    ('bound = 3\n[campaign]\nrunner = "bound"\n', r"\[bound\] must be a table"),
    ('[campaign]\nrunner = "bound"\n[bound]\nmax_evals = 2.5\n', "max_evals must be an integer >= 1"),
    ('[campaign]\nrunner = "bound"\n[bound]\nstart = "late"\n', "start 'late' is not one of"),
    ('[campaign]\nrunner = "bound"\n[bound]\nknot_s = "4 ms"\n', "knot_s"),
    ('[campaign]\nrunner = "bound"\n[bound]\nsearch = "exact"\n', "search 'exact' is not one of"),
    ('[campaign]\nrunner = "bound"\n[factors]\nprecrash = "off"\n', "factor 'precrash' does not apply"),
])
def test_a_bound_campaign_refuses_what_its_runner_cannot_take(tmp_path, text, message):
    from rt.errors import InputError

    if "[factors]" not in text:
        text += '[factors]\npulse = "fw50"\n'
    else:
        text += 'pulse = "fw50"\n'
    with pytest.raises(InputError, match=message):
        _spec_of(tmp_path, text)


@pytest.mark.parametrize("name", ["campaign_small", "robustness", "family", "family_bound",
                                  "family_bound_sample"])
def test_every_example_campaign_file_reads_and_makes_its_cases(name, tmp_path):
    """The campaign files in examples/ are what the docs tell users to run: each one reads, and its
    grid makes the cases its header counts."""
    import re

    from activebelt.campaign.cases import make_cases
    from activebelt.campaign.spec import load_spec

    path = Path(__file__).resolve().parents[1] / "examples" / f"{name}.toml"
    spec = load_spec(str(path))
    cases = make_cases(spec, sampling.samples(spec), tmp_path / "designs")
    stated = re.findall(r"= ([0-9]+) cases", path.read_text())
    if stated:
        assert len(cases) == int(stated[-1])
    if name.startswith("family_bound"):
        assert spec.runner == "bound" and all(c.run == "bound" for c in cases)


def test_a_key_hashes_the_design_file_not_where_the_campaign_folder_is(tmp_path):
    from activebelt.campaign.cases import case_key

    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        (d / "one.json").write_text('{"same": 1}')
    argv = ["simulate", "--pulse", "fw50", "--restraint", "controlled", "--design"]
    assert case_key([*argv, str(a / "one.json")], "v") == case_key([*argv, str(b / "one.json")], "v")
    (b / "one.json").write_text('{"same": 2}')
    assert case_key([*argv, str(a / "one.json")], "v") != case_key([*argv, str(b / "one.json")], "v")


@pytest.mark.parametrize(
    "campaign, factors, message",
    [
        ('runner = "hil"', "", "runner 'hil' is not one of simulate, sil, bound"),
        ('runner = "bound"', 'restraint = "controlled"', "the belt force itself: factor 'restraint'"),
        ('runner = "bound"\ndesign = "per-pulse"', "", "leave design out"),
        ('[bound]\nmax_evals = 5', "", '[bound] applies to runner = "bound" only'),
        ('runner = "sil"', "occupant_mass = 1.1", "factor 'occupant_mass' needs --plant-param"),
        ('runner = "sil"', 'restraint = ["controlled", "passive"]', "runs the controlled belt only"),
        ('design = "nowhere.json"', "", "design file 'nowhere.json' does not exist"),
        ("", 'restraint = "controlled"\nprecrash = "maybe"', "case 0:"),
    ],
)
def test_bad_runner_design_or_precrash_is_one_line_and_exit_2(tmp_path, campaign, factors, message):
    p = tmp_path / "s.toml"
    p.write_text(f'[campaign]\n{campaign}\n[factors]\npulse = "fw50"\n{factors}\n')
    r = cli("campaign", p, "--out", tmp_path / "out", "--workers", "1")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("activebelt: error: ") and r.stderr.count("\n") == 1, r.stderr
    assert message in r.stderr
    assert not (tmp_path / "out").exists()


def test_a_sil_campaign_makes_the_one_design_once_and_runs_each_case_over_the_virtual_bus(tmp_path):
    spec = tmp_path / "sil.toml"
    spec.write_text(
        '[campaign]\nrunner = "sil"\n[factors]\nshape = "haversine"\ndv_kph = 30\nduration_ms = 70\n'
        "seed = [1, 2]\n"
    )
    out = tmp_path / "out"
    r = cli("campaign", spec, "--out", out, "--workers", "1", timeout=400)
    assert r.returncode == 0, r.stderr
    design = out / "designs" / "one-electric.json"
    assert design.is_file() and "making the one design" in r.stderr
    rows = read_rows(out)
    assert len(rows) == 2 and all(row["status"] == "ok" for row in rows), rows
    assert len({row["key"] for row in rows}) == 2
    for row in rows:
        assert row["bus"] == "virtual:activebelt" and row["mode"] == "lockstep"
        assert row["design_kind"] == "one design" and row["chest_a3ms_g"] > 0
        run = out / "runs" / row["key"]
        assert (run / "design.json").read_text() == design.read_text()  # the campaign's design ran
        assert (run / "frames.log").is_file() and json.loads((run / "summary.json").read_text())["complete"]
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["runner"] == "sil" and meta["design"] == "one" and meta["complete"]
    report = (out / "report.md").read_text()
    assert report.startswith(f"Made by `activebelt campaign {spec} --out {out} --workers 1`")
    # a rerun reuses the design and the stored cases
    mtime = design.stat().st_mtime_ns
    r2 = cli("campaign", spec, "--out", out, "--workers", "1")
    assert r2.returncode == 0, r2.stderr
    assert design.stat().st_mtime_ns == mtime and "making the one design" not in r2.stderr
    assert json.loads((out / "campaign.json").read_text())["counts"]["run_now"] == 0
    # a case's rerun command is an ordinary sil run that gives the same figures
    cmd = rows[1]["command"].split()
    assert cmd[:5] == ["activebelt", "sil", "--bus", "virtual", "--mode"]
    rr = cli(*cmd[1:-1], tmp_path / "alone")
    assert rr.returncode == 0, rr.stderr
    alone = json.loads((tmp_path / "alone" / "summary.json").read_text())
    assert alone["chest_a3ms_g"] == rows[1]["chest_a3ms_g"]


def test_the_report_says_which_design_ran_and_counts_the_criteria_per_restraint(tmp_path):
    from activebelt.campaign.report import write_report

    base = '[report]\nexcursion_limit_m = 0.2\nbaseline = "passive"\ncompare = "cti"\n'
    factors = '[factors]\npulse = "fw50"\nseed = [1, 2]\nrestraint = ["controlled", "passive"]\n'

    def row(case, restraint, seed, key, cti, exc):
        return {"case": case, "key": key, "status": "ok", "error": None, "factor.pulse": "fw50",
                "factor.seed": seed, "factor.restraint": restraint, "cti": cti,
                "chest_excursion_max_m": exc, "chest_a3ms_g": 30.0, "command": f"activebelt simulate {key}"}

    rows = [row(0, "controlled", 1, "c1", 0.5, 0.19), row(1, "controlled", 2, "c2", 0.9, 0.21),
            row(2, "passive", 1, "p", 0.7, 0.1), row(3, "passive", 2, "p", 0.7, 0.1)]
    meta = {"counts": {"cases": 4, "unique": 3, "ok": 4, "failed": 0, "missing": 0},
            "spec_sha256": "0" * 64, "code_version": "v"}
    for design, clairvoyant in (("per-pulse", True), ("one", False)):
        spec = _spec_of(tmp_path, f'[campaign]\ndesign = "{design}"\n{factors}{base}')
        write_report(tmp_path / "r.md", spec, rows, meta, command="activebelt campaign s.toml --out o")
        text = (tmp_path / "r.md").read_text()
        assert text.splitlines()[0] == "Made by `activebelt campaign s.toml --out o`"
        assert ("clairvoyant" in text) == clairvoyant and ("one crash-agnostic design" in text) != clairvoyant
        # controlled: 2 cases, 2 runs, 1 meets 0.2 m, 2 compared, 1 beats the passive CTI, 1 both
        assert "| 2 | 2 | 1 | 2 | 1 | 1 |" in text
        assert "| `passive` | 2 | 1 | 2 | 0 | 0 | 0 |" in text


def test_an_unreachable_scheduler_is_refused_before_the_one_design_is_made(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[factors]\npulse = "fw50"\nrestraint = "controlled"\n')
    out = tmp_path / "out"
    r = cli("campaign", p, "--out", out, "--scheduler", f"tcp://127.0.0.1:{free_port()}")
    assert r.returncode == 2 and r.stderr.startswith("activebelt: error: cannot reach the dask scheduler")
    assert r.stderr.count("\n") == 1 and "making the one design" not in r.stderr
    assert not (out / "designs").exists()


def test_ctrl_c_while_the_local_cluster_starts_stops_the_campaign(tmp_path, terminal_sigint):
    """A Ctrl-C in the seconds the local cluster takes to start is neither lost nor a traceback: the
    workers fork from a server that ignores SIGINT, the client holds the interrupt until the cluster
    can be closed, then stops with one line and exit 130 before any case ran."""
    spec = write_spec(tmp_path, masses="[0.85, 0.95, 1.05]")
    out = tmp_path / "out"
    camp = subprocess.Popen(
        [sys.executable, "-m", "activebelt", "campaign", str(spec), "--out", str(out), "--workers", "1"],
        cwd=REPO, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    try:
        first = camp.stderr.readline()  # printed just before the cluster starts
        assert "starting a local dask cluster" in first, first
        time.sleep(0.3)  # inside the start, which takes seconds
        os.killpg(camp.pid, signal.SIGINT)
        _, stderr = camp.communicate(timeout=120)
    finally:
        if camp.poll() is None:
            os.killpg(camp.pid, signal.SIGKILL)
    # 130 from the command, or -SIGINT when the signal lands after it has already returned (a shell
    # shows both as 130)
    assert camp.returncode in (130, -signal.SIGINT), stderr
    assert stderr.rstrip().endswith("activebelt: interrupted") and "Traceback" not in stderr, stderr
    ran = list((out / "cases").glob("*.json")) if (out / "cases").is_dir() else []
    assert ran == []  # stopped before the first case
