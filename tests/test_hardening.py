"""Hostile and odd inputs (issue 24) through the real command line: each one line ``activebelt: error:
...`` and exit 2 before any work (nothing written), and the pieces that make long work visible and
bounded (progress off a terminal, a scheduler that never answers, paths from the spec's folder)."""

from __future__ import annotations

import io
import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "ACTIVEBELT_CODE_VERSION": "test-hardening"}

PULSE = 'shape = "halfsine"\ndv_kph = 20\nduration_ms = 30\n'
PASSIVE = PULSE + 'restraint = "passive:load_limit_kn=4,pretensioner_mm=100"\n'
SENS = ('[sensitivity]\npulse = "fw50"\nforce = "passive"\n[factors]\n'
        "rib_k_npm = {{ min = {lo}, max = {hi}, levels = 2 }}\n")


def cli(*args, timeout=120):
    """The command in a process of its own (what a user runs)."""
    return subprocess.run([sys.executable, "-m", "activebelt", *map(str, args)], capture_output=True,
                          text=True, cwd=REPO, timeout=timeout, env=ENV)


def main_of(*args):
    """The same command line through ``activebelt.__main__.main`` in this process (the refusals
    come before any work, so no process start is needed to see them): a ``cli``-like result."""
    import contextlib

    from activebelt.__main__ import main

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:
            code = exc.code
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def one_line_error(r, expect: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert r.stderr.startswith("activebelt: error: ") and r.stderr.count("\n") == 1, r.stderr[-2000:]
    assert "Traceback" not in r.stderr and expect in r.stderr, r.stderr
    return r.stderr


def _bad_design(tmp_path: Path) -> Path:
    from rt.config import FORMAT, VERSION

    p = tmp_path / "d.json"
    p.write_text(json.dumps({"format": FORMAT, "version": str(VERSION)}))  # the right number, as text
    return p


# (spec text, extra options, expected part of the one line); {dir} is the spec's folder
CAMPAIGN_CORPUS = {
    "random samples 1e9": ('[campaign]\nsampling = "random"\nsamples = 1000000000\n[factors]\n'
                           'shape = "halfsine"\ndv_kph = { min = 20, max = 30 , levels = 2 }\n'
                           "duration_ms = 30\n", (), "1000000000 cases, more than 1000000"),
    "sobol samples 2^40": ('[campaign]\nsampling = "sobol"\nsamples = 1099511627776\n[factors]\n'
                           'shape = "halfsine"\ndv_kph = { min = 20, max = 30, levels = 2 }\n'
                           "duration_ms = 30\n", (), "more than 1000000"),
    "grid above --max-cases": ("[factors]\n" + PULSE.replace("dv_kph = 20", "dv_kph = { min = 20, max = 30, "
                               "levels = 100 }").replace("duration_ms = 30", "duration_ms = { min = 20, "
                               "max = 90, levels = 100 }"), ("--max-cases", "9999"),
                               "10000 cases, more than 9999"),
    "sobol without a varying factor": ('[campaign]\nsampling = "sobol"\nsamples = 4\n[factors]\n' + PULSE,
                                       (), "needs at least one factor that varies"),
    "linear model, controlled belt": ('[campaign]\nmodel = "linear"\n[factors]\n' + PULSE
                                      + 'restraint = "controlled"\n', (), "nonlinear plant only"),
    "occupant mass 0": ("[factors]\n" + PULSE + "occupant_mass = [0, -1]\n", (), "must be > 0"),
    "plant x-1": ("[factors]\n" + PASSIVE + '[factors.plant]\nrib_k_npm = "x-1"\n', (), "must be >= 0"),
    "plant x0": ("[factors]\n" + PASSIVE + '[factors.plant]\nrib_k_npm = ["x0", "x1"]\n', (),
                 "static equilibrium not found"),
    "design file version string": ('[campaign]\ndesign = "d.json"\n[factors]\n' + PULSE
                                   + 'restraint = "controlled"\n', (), "version '6' is a str"),
    "corrupt design file": ('[campaign]\ndesign = "broken.json"\n[factors]\n' + PULSE
                            + 'restraint = "controlled"\n', (), "broken.json"),
    "keep an unknown key": ('[campaign]\nkeep = ["nope_key"]\n[factors]\n' + PASSIVE, (),
                            "keep: 'nope_key' is not a summary.json key"),
    "compare an unknown figure": ("[factors]\n" + PASSIVE + '[report]\ncompare = "no_such_metric"\n', (),
                                  "compare 'no_such_metric' is not a figure"),
    "baseline not a level": ("[factors]\n" + PASSIVE + '[report]\nbaseline = "controlled"\n', (),
                             "baseline 'controlled' is not a level"),
    "out empty": ("[factors]\n" + PASSIVE, ("--out", ""), "--out: empty path"),
    "workers 100000": ("[factors]\n" + PASSIVE, ("--workers", "100000"), "--workers 100000: at most"),
    "scheduler http": ("[factors]\n" + PASSIVE, ("--scheduler", "http://example"), "expected an address"),
    "scheduler empty": ("[factors]\n" + PASSIVE, ("--scheduler", ""), "expected an address"),
    "scheduler port 99999": ("[factors]\n" + PASSIVE, ("--scheduler", "tcp://127.0.0.1:99999"),
                             "a port 1..65535"),
}


@pytest.mark.parametrize("name", list(CAMPAIGN_CORPUS))
def test_campaign_refuses_a_hostile_input_in_one_line_before_any_work(tmp_path, name):
    text, options, expect = CAMPAIGN_CORPUS[name]
    _bad_design(tmp_path)
    (tmp_path / "broken.json").write_text("{not json")
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    args = ["campaign", spec, *(("--out", out) if "--out" not in options else ()), *options]
    if "--workers" not in options and "--scheduler" not in options:
        args += ["--workers", "1"]
    one_line_error(main_of(*args), expect)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.json", "d.json", "spec.toml"]


@pytest.mark.parametrize("text, options, expect", [
    (SENS.format(lo='"x-2"', hi='"x-1"'), (), "must be >= 0"),
    (SENS.format(lo='"x0.8"', hi='"x1.2"'), ("--scheduler", "http://example"), "expected an address"),
    (SENS.format(lo='"x0.8"', hi='"x1.2"'), ("--scheduler", "tcp://127.0.0.1:99999"), "a port 1..65535"),
    (SENS.format(lo='"x0.8"', hi='"x1.2"').replace("[sensitivity]\n", '[sensitivity]\nmethods = ["sobol"]\n'
                                                  "samples = 1099511627776\n"), (), "more than 1000000"),
])
def test_sensitivity_refuses_before_its_nominal_runs(tmp_path, text, options, expect):
    spec = tmp_path / "s.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    one_line_error(main_of("sensitivity", spec, "--out", out, *options), expect)
    assert not out.exists()  # no cases/, runs/ or force.csv of the nominal runs


def test_sensitivity_refuses_an_empty_out(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(SENS.format(lo='"x0.8"', hi='"x1.2"'))
    one_line_error(cli("sensitivity", spec, "--out", ""), "--out: empty path")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


@pytest.mark.parametrize("args, expect", [
    (("campaign", "x.toml", "--out", "o", "--limit", "0"), "argument --limit: 0 is below 1"),
    (("campaign", "x.toml", "--out", "o", "--workers", "0"), "argument --workers: 0 is below 1"),
    (("simulate", "--pulse", "fw50", "--seed", "-1", "--out", "o"), "argument --seed: -1 is below 0"),
    (("campaign", "x.toml"), "the following arguments are required: --out"),
    ((), "the following arguments are required: command"),
])
def test_argparse_refusals_are_the_one_line_of_every_other_refusal(args, expect):
    from activebelt.__main__ import main

    err = io.StringIO()
    with pytest.raises(SystemExit) as exc:
        import contextlib

        with contextlib.redirect_stderr(err):
            main(list(args))
    assert exc.value.code == 2
    text = err.getvalue()
    assert text.startswith("activebelt: error: ") and text.count("\n") == 1 and expect in text, text
    assert "usage:" not in text


@pytest.mark.parametrize("command", [("design",), ("bound", "--pulse", "fw50"),
                                     ("simulate", "--pulse", "fw50")])
def test_an_unusable_out_is_refused_before_the_work(tmp_path, command):
    from activebelt.__main__ import main

    link = tmp_path / "link"
    link.symlink_to(tmp_path / "nowhere" / "target")  # a broken link: following it would make nowhere/
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out, expect in ((link, "is a symbolic link"), (blocker / "sub", "is not a folder"),
                        ("/proc/1", "cannot write in /proc/1")):
        err = io.StringIO()
        import contextlib

        with contextlib.redirect_stderr(err):
            assert main([*command, "--out", str(out)]) == 2
        assert err.getvalue().startswith("activebelt: error: --out ") and expect in err.getvalue()
    assert not (tmp_path / "nowhere").exists()


def test_a_port_that_accepts_but_is_not_dask_is_refused_within_the_timeout():
    import time

    from activebelt.campaign.runner import probe_scheduler
    from rt.errors import InputError

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    held = []
    threading.Thread(target=lambda: held.append(srv.accept()), daemon=True).start()
    t0 = time.monotonic()
    try:
        with pytest.raises(InputError, match="cannot reach the dask scheduler.*no answer within 1 s"):
            probe_scheduler(f"tcp://127.0.0.1:{srv.getsockname()[1]}", timeout_s=1.0)
    finally:
        srv.close()
    assert time.monotonic() - t0 < 5


class _Pipe(io.StringIO):
    def isatty(self) -> bool:
        return False


def test_progress_off_a_terminal_is_a_line_every_interval_and_nothing_when_quiet():
    import time

    from activebelt.campaign.progress import progress

    pipe = _Pipe()
    with progress(3, desc="cases", unit="case", stream=pipe, interval_s=0.05) as bar:
        for _ in range(3):
            time.sleep(0.08)
            bar.set_postfix(failed=0, refresh=False)
            bar.update(1)
    lines = pipe.getvalue().splitlines()
    assert "\r" not in pipe.getvalue() and len(lines) >= 3
    assert lines[0].startswith("cases: 0/3 case") and lines[-1].startswith("cases: 3/3 case")
    assert "left" in lines[-1] and "failed=0" in lines[-1]
    # a step without a count (a design) still gives a line per interval: a slow step is not a hang
    slow = _Pipe()
    with progress(desc="designing", stream=slow, interval_s=0.05):
        time.sleep(0.3)
    assert len(slow.getvalue().splitlines()) >= 3 and "elapsed" in slow.getvalue()
    quiet = _Pipe()
    with progress(3, desc="cases", stream=quiet, quiet=True) as bar:
        bar.update(3)
    assert quiet.getvalue() == ""


def test_the_files_of_a_spec_resolve_from_its_folder(tmp_path, monkeypatch):
    from activebelt.campaign.spec import load_spec

    folder = tmp_path / "specs"
    folder.mkdir()
    (folder / "p.csv").write_text("time_s,accel_mps2\n")
    (folder / "spec.toml").write_text('[factors]\npulse = ["p.csv", "fw50"]\n'
                                      'restraint = ["open-loop:f.csv", "passive"]\n'
                                      '[report]\nbaseline = "open-loop:f.csv"\n')
    monkeypatch.chdir(tmp_path)  # elsewhere: a path from the current folder would be tmp_path/p.csv
    spec = load_spec("specs/spec.toml")
    assert spec.factor("pulse").levels == (str(folder / "p.csv"), "fw50")
    assert spec.factor("restraint").levels == (f"open-loop:{folder / 'f.csv'}", "passive")
    assert spec.report["baseline"] == f"open-loop:{folder / 'f.csv'}"


def test_a_design_version_given_as_text_is_named_as_text(tmp_path):
    from activebelt.__main__ import main

    err = io.StringIO()
    import contextlib

    with contextlib.redirect_stderr(err):
        assert main(["simulate", "--pulse", "fw50", "--restraint", "controlled", "--design",
                     str(_bad_design(tmp_path)), "--out", str(tmp_path / "o")]) == 2
    assert "version '6' is a str, expected the integer 6" in err.getvalue(), err.getvalue()


def test_a_summary_has_no_negative_zero():
    """A belt that only pays out (never below its start) has the retraction max(-min(x), 0) = -0.0,
    which summary.json printed as ``-0.0``."""
    from types import SimpleNamespace

    import numpy as np

    from activebelt.reporting import run_summary
    from sim.crash.pulses import parse_pulse

    t = np.arange(2000) * 1e-4
    ramp = np.linspace(0.0, 0.1, t.size)
    trace = SimpleNamespace(time_s=t, a_chest_mps2=np.sin(40 * t), chest_deflection_m=0.01 * ramp,
                            chest_excursion_m=ramp, x_belt_m=ramp, f_belt_n=1000 * ramp, states=None,
                            meta={})
    summary = run_summary(trace, parse_pulse("halfsine:dv_kph=20,duration_ms=30"))
    assert summary["webbing_retraction_max_mm"] == 0.0
    assert "-0.0" not in json.dumps(summary)


def test_every_key_a_real_summary_holds_is_a_key_keep_accepts(tmp_path):
    """``[campaign] keep`` is checked against a list of summary.json keys: each key of the summaries a
    passive run, a controlled run and a SIL run really write must be on it (a key added to a summary
    and not to the list would be refused as unknown)."""
    import activebelt.api as api
    from activebelt.campaign.report import RUN_KEYS, RUN_NUMBERS, summary_figures

    known = set(summary_figures()) | RUN_KEYS | RUN_NUMBERS
    specs = [api.run_spec(pulse="fw50"), api.run_spec(pulse="fw50", restraint="controlled"),
             api.run_spec(pulse="fw50", restraint="controlled", bus="virtual")]
    for i, spec in enumerate(specs):
        result = api.sil(spec, tmp_path / f"s{i}") if spec.bus is not None else api.simulate(spec)
        missing = sorted(set(result.summary) - known)
        assert not missing, (spec.restraint.spec, missing)
