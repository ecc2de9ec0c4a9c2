"""The command line (``activebelt``, ``python -m activebelt``): outputs of a run, and one-line errors
(never a traceback) for bad input."""

import importlib
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from activebelt.reporting import BRIEF_KEYS
from sim.crash.trace import BASE_COLUMNS, read_trace_csv

REPO = Path(__file__).resolve().parents[1]


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "activebelt", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def test_the_console_script_is_the_main_of_python_m_activebelt():
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    module, _, func = scripts["activebelt"].partition(":")
    from activebelt.__main__ import main

    assert getattr(importlib.import_module(module), func) is main
    r = run("--help")
    assert r.returncode == 0, r.stderr
    for command in ("simulate", "profile", "bound", "design", "sil", "codegen", "budget"):
        assert command in r.stdout


def test_simulate_passive_writes_summary_trace_and_plot(tmp_path):
    out = tmp_path / "run"
    r = run("simulate", "--pulse", "ncap56", "--restraint", "passive", "--out", str(out))
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    for key in ("peak_chest_accel_g", "chest_a3ms_g", "chest_deflection_max_mm", "chest_excursion_max_m",
                "belt_payout_max_mm", "belt_force_max_n", "vc_max_mps", "cti"):
        assert np.isfinite(s[key]), key
    assert "cumulative" in s["a3ms_definition"]
    tr = read_trace_csv(out / "trace.csv")
    assert list(tr)[: len(BASE_COLUMNS)] == list(BASE_COLUMNS)
    np.testing.assert_allclose(np.diff(tr["time_s"]), 1e-4, atol=1e-9)
    assert (out / "plot.png").stat().st_size > 20_000
    assert s["belt_force_max_n"] == pytest.approx(tr["f_belt_n"].max(), rel=1e-6)
    assert s["complete"] is True  # summary.json is written last (sim.common.run_folder)
    assert json.loads(r.stdout) == {k: s[k] for k in BRIEF_KEYS if k in s}
    assert {"peak_chest_accel_g", "chest_a3ms_g", "chest_deflection_max_mm"} <= set(json.loads(r.stdout))


def test_design_integral_only_writes_kp_zero(tmp_path):
    """``activebelt design --integral-only``: the paper's pure integral controller, same K rule."""
    from rt.config import load_design

    out = tmp_path / "d"
    r = run("design", "--pulse", "ncap56", "--integral-only", "--out", str(out))
    assert r.returncode == 0, r.stderr
    d = load_design(out / "design.json")
    assert d.controller.kp_n_per_mps2 == 0.0 and d.controller.k_n_per_mps > 0
    assert "Kp = 0 N/(m/s^2)" in r.stdout and "GM = 6.0" in r.stdout


def test_design_sets_the_force_plans_mass_rule(tmp_path, monkeypatch):
    """``--plan-mass-exponent`` / ``--plan-mass-ratio-max`` reach the 95th male's one design's settings
    (a force plan; the design file's keys from them: tests/test_plan_mass.py), ``none`` drops the rule,
    and without them the occupant's own rule stays. The design itself is not made (a stand-in)."""
    import sim.design.design_file as design_file
    from activebelt.__main__ import main
    from sim.design.settings import OCCUPANT_TUNING

    seen = []

    def stand_in(pulse, *, plant, settings):
        seen.append((pulse, plant.occupant.name, settings.plan, settings.plan_mass_exponent,
                     settings.plan_mass_ratio_max, settings.rest_jerk_g_per_s))
        raise _Designed

    monkeypatch.setattr(design_file, "make_design", stand_in)
    for extra in (["--plan-mass-exponent", "1.5", "--plan-mass-ratio-max", "1.2"],
                  ["--plan-mass-exponent", "none", "--rest-jerk-g-per-s", "none"],
                  ["--rest-jerk-g-per-s", "900"], []):
        with pytest.raises(_Designed):
            main(["design", "--occupant", "h3-95m", *extra, "--out", str(tmp_path / "d"), "--quiet"])
    own = OCCUPANT_TUNING["h3-95m"]["plan_mass_exponent"]
    jerk = OCCUPANT_TUNING["h3-95m"]["rest_jerk_g_per_s"]
    assert seen == [(None, "h3-95m", "force", 1.5, 1.2, jerk), (None, "h3-95m", "force", None, 1.1, None),
                    (None, "h3-95m", "force", own, 1.1, 900.0), (None, "h3-95m", "force", own, 1.1, jerk)]


def test_open_loop_and_linear_model(tmp_path):
    f = tmp_path / "force.csv"
    t = np.arange(0, 0.2, 1e-3)
    np.savetxt(f, np.column_stack([t, 3000 * np.sin(np.pi * np.clip(t / 0.1, 0, 1))]), delimiter=",",
               header="time_s,f_belt_n", comments="")
    out = tmp_path / "lin"
    r = run("simulate", "--pulse", "halfsine:dv_kph=30,duration_ms=90", "--restraint", f"open-loop:{f}",
            "--model", "linear", "--out", str(out))
    assert r.returncode == 0, r.stderr
    tr = read_trace_csv(out / "trace.csv")
    assert tr["f_belt_n"].max() == pytest.approx(3000, rel=1e-3)


def _csv(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("case, expect", [
    ("nonmono", "is not after the previous"),
    ("nan", "not finite"),
    ("columns", "time_s"),
    ("short", "samples"),
    ("unknown", "unknown pulse"),
    ("spec", "not a number"),
])
def test_bad_pulses_give_one_line_errors(tmp_path, case, expect):
    rows = [f"{k * 1e-3:.3f},{-100.0 * np.sin(k / 10):.3f}" for k in range(40)]
    swapped = rows[:5] + [rows[6], rows[5]] + rows[7:]
    with_nan = rows[:20] + ["0.020,nan"] + rows[21:]
    pulse = {
        "nonmono": _csv(tmp_path, "a.csv", "time_s,accel_mps2\n" + "\n".join(swapped)),
        "nan": _csv(tmp_path, "b.csv", "time_s,accel_mps2\n" + "\n".join(with_nan)),
        "columns": _csv(tmp_path, "c.csv", "time,acc\n" + "\n".join(rows)),
        "short": _csv(tmp_path, "d.csv", "time_s,accel_mps2\n0,0\n0.001,-1\n"),
        "unknown": "ncap99",
        "spec": "halfsine:dv_kph=abc,duration_ms=90",
    }[case]
    r = run("simulate", "--pulse", pulse, "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("activebelt: error:")
    assert expect.lower() in lines[0].lower(), lines[0]


@pytest.mark.parametrize("restraint, expect", [
    ("passive:load_limit_kn=abc", "not a number"),
    ("passive:foo=1", "unknown key"),
    ("passive:load_limit_kn=90", "outside"),
    ("open-loop:/nonexistent/f.csv", "cannot read"),
    ("airbag", "unknown restraint"),
])
def test_bad_restraints_give_one_line_errors(tmp_path, restraint, expect):
    r = run("simulate", "--pulse", "ncap56", "--restraint", restraint, "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert expect in r.stderr


def test_negative_open_loop_force_is_rejected(tmp_path):
    f = _csv(tmp_path, "f.csv", "time_s,f_belt_n\n0,0\n0.1,-5\n")
    r = run("simulate", "--pulse", "ncap56", "--restraint", f"open-loop:{f}", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "cannot push" in r.stderr


@pytest.mark.parametrize("args, expect", [
    (("simulate", "--pulse", "ncap56", "--restraint", "passive", "--feedback", "true"),
     "--feedback applies to --restraint controlled only"),
    (("simulate", "--pulse", "ncap56", "--restraint", "passive", "--design", "no-such.json"),
     "--design applies to --restraint controlled only"),
    (("design", "--pulse", "ncap56", "--payout-bias-m=-1e-3"), "--payout-bias-m must be finite and >= 0"),
    (("design", "--pulse", "ncap56", "--payout-bias-m", "nan"), "--payout-bias-m must be finite and >= 0"),
    # given at all, even as 0: the family's designs are each occupant's own (the 95th male's has the state)
    (("design", "--family", "--payout-bias-m", "0"), "--family makes the default one design per occupant: "
     "not with --payout-bias-m"),
    (("bound", "--pulse", "ncap56", "--deflection-max-m=-0.01"), "deflection_max_m must be in"),
    (("bound", "--pulse", "ncap56", "--knot-s", "1e-6"), "knot_s must be >= the pulse step"),
])
def test_bad_options_of_the_new_commands_fail_before_any_output(tmp_path, args, expect):
    out = tmp_path / "o"
    r = run(*args, "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert expect in r.stderr and r.stderr.count("\n") == 1
    assert not out.exists()


def test_plant_param_runs_a_varied_plant_and_records_it(tmp_path):
    nominal, varied = tmp_path / "n", tmp_path / "v"
    assert run("simulate", "--pulse", "ncap56", "--out", str(nominal)).returncode == 0
    r = run("simulate", "--pulse", "ncap56", "--plant-param", "rib_k_npm=x1.5",
            "--plant-param", "pelvis_mass_kg=20", "--out", str(varied))
    assert r.returncode == 0, r.stderr
    sn = json.loads((nominal / "summary.json").read_text())
    sv = json.loads((varied / "summary.json").read_text())
    assert sv["plant_changes"] == "rib_k_npm=120000, pelvis_mass_kg=20" and "plant_changes" not in sn
    # a stiffer rib cage deflects less under the same belt
    assert sv["chest_deflection_max_mm"] < 0.9 * sn["chest_deflection_max_mm"]


@pytest.mark.parametrize("spec, expect", [
    (["nope=1"], "unknown plant parameter 'nope'"),
    (["rib_k_npm"], "expected NAME=VALUE or NAME=xFACTOR"),
    (["rib_k_npm=abc"], "is not a number or xFACTOR"),
    (["rib_k_npm=nan"], "must be finite"),
    (["pelvis_mass_kg=-5"], "pelvis_mass_kg must be > 0"),
    (["rib_k_npm=x-1"], "rib_k_npm must be >= 0"),
    (["pelvis_cushion_rear_k_npm=0", "pelvis_cushion_front_k_npm=0"], "static equilibrium not found"),
    (["sternum_mass_kg=0.0001"], "the fixed-step integrator cannot carry this plant"),
])
def test_bad_plant_params_give_one_line_errors(tmp_path, spec, expect):
    args = [a for s in spec for a in ("--plant-param", s)]
    r = run("simulate", "--pulse", "ncap56", *args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert expect in r.stderr and r.stderr.count("\n") == 1


def test_a_varied_plant_run_is_drawn_with_the_plant_that_ran(tmp_path, monkeypatch, capsys):
    """The plot draws the occupant with the geometry of the plant that ran, not the nominal one."""
    from activebelt import reporting
    from activebelt.__main__ import main
    from sim.model.params import load_params

    drawn = {}

    def plot_run(trace, path, plant=None, title=""):
        drawn["plant"] = plant
        Path(path).write_bytes(b"png")

    monkeypatch.setattr(reporting, "plot_run", plot_run)
    args = ["simulate", "--pulse", "ncap56", "--plant-param", "rib_k_npm=x1.5", "--out", str(tmp_path)]
    assert main(args) == 0
    capsys.readouterr()
    assert drawn["plant"].params["rib_k_npm"] == pytest.approx(1.5 * load_params()["rib_k_npm"], rel=1e-12)


@pytest.mark.parametrize("exc, code, line", [
    (FileNotFoundError(2, "No such file or directory", "/no/such/pulse.csv"), 2,
     "activebelt: error: /no/such/pulse.csv: No such file or directory"),
    (PermissionError(13, "Permission denied", "a.tmp", None, "b"), 2,
     "activebelt: error: a.tmp -> b: Permission denied"),
    (OSError("disk on fire"), 2, "activebelt: error: disk on fire"),
    (KeyboardInterrupt(), 130, "activebelt: interrupted"),
])
def test_os_errors_and_interrupts_end_in_one_line(monkeypatch, capsys, exc, code, line):
    from activebelt.__main__ import main
    from activebelt.subparsers import profile

    def fail(args):
        raise exc

    monkeypatch.setattr(profile, "run", fail)
    assert main(["profile", "--pulse", "ncap56"]) == code
    captured = capsys.readouterr()
    assert captured.err == line + "\n" and captured.out == ""


def test_a_design_error_is_one_line(monkeypatch, capsys):
    from activebelt.__main__ import main
    from activebelt.subparsers import codegen
    from rt.config import DesignError

    def fail(args):
        raise DesignError("design.json: schema version 1, expected 2")

    monkeypatch.setattr(codegen, "run", fail)
    assert main(["codegen", "--out", "x"]) == 2
    assert capsys.readouterr().err == "activebelt: error: design.json: schema version 1, expected 2\n"


# ------------------------------------------------- --precrash and --design-per-pulse (issue 11)
def test_precrash_and_design_per_pulse_are_options_of_simulate_and_sil():
    for command in ("simulate", "sil"):
        r = run(command, "--help")
        assert r.returncode == 0, r.stderr
        assert "--precrash" in r.stdout and "--design-per-pulse" in r.stdout


@pytest.mark.parametrize("args, expect", [
    (("simulate", "--pulse", "ncap56", "--restraint", "passive", "--precrash", "off"),
     "--precrash applies to --restraint controlled only"),
    (("simulate", "--pulse", "ncap56", "--restraint", "passive", "--design-per-pulse"),
     "--design-per-pulse applies to --restraint controlled only"),
    (("simulate", "--pulse", "ncap56", "--restraint", "controlled", "--precrash", "radar"),
     "unknown mode 'radar'"),
    (("simulate", "--pulse", "ncap56", "--restraint", "controlled", "--precrash", "on:scale=0"),
     "scale must be > 0"),
    (("simulate", "--pulse", "ncap56", "--restraint", "controlled", "--precrash", "on:sigma=1"),
     "unknown key 'sigma'"),
    (("simulate", "--pulse", "ncap56", "--restraint", "controlled", "--design", "d.json",
      "--design-per-pulse"), "--design and --design-per-pulse exclude each other"),
    (("sil", "--pulse", "ncap56", "--bus", "virtual", "--precrash", "off:scale=1"), "'off' takes no keys"),
    (("sil", "--pulse", "ncap56", "--bus", "virtual", "--precrash", "on:lost_after_contact_ms=-5"),
     "lost_after_contact_ms must be >= 0"),
    (("sil", "--pulse", "ncap56", "--bus", "virtual", "--design", "d.json", "--design-per-pulse"),
     "--design and --design-per-pulse exclude each other"),
    (("design", "--pulse", "ncap56", "--plan-mass-exponent", "1"),
     "--plan-mass-exponent is the one design's force plan's: not with --pulse"),
    (("design", "--plan-mass-ratio-max", "1.2"),
     "--plan-mass-ratio-max is a force plan's: the occupant's plan is ride-down (add --plan force)"),
    (("design", "--plan", "force", "--plan-mass-exponent", "9"),
     "design plan_mass_exponent 9.0: expected a number in [0, 4]"),
    (("design", "--occupant", "h3-95m", "--plan-mass-ratio-max", "3"),
     "design plan_mass_ratio_max 3.0: expected a number in [1, 2]"),
    (("design", "--family", "--plan-mass-exponent", "none"),
     "--family makes the default one design per occupant: not with --plan-mass-exponent"),
    (("design", "--rest-jerk-g-per-s", "1500"),
     "--rest-jerk-g-per-s is a force plan's: the occupant's plan is ride-down (add --plan force)"),
    (("design", "--occupant", "h3-95m", "--rest-jerk-g-per-s", "0"),
     "design rest_jerk_g_per_s 0.0: expected a number of g/s in [0.102, 1.02e+06]"),
    (("design", "--occupant", "h3-95m", "--rest-jerk-g-per-s", "fast"), "rest_jerk"),
    (("design", "--family", "--rest-jerk-g-per-s", "none"),
     "--family makes the default one design per occupant: not with --rest-jerk-g-per-s"),
])
def test_bad_precrash_and_design_choice_fail_before_any_output(tmp_path, args, expect):
    out = tmp_path / "o"
    r = run(*args, "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith("activebelt: error: ") and expect in r.stderr and r.stderr.count("\n") == 1
    assert not out.exists()


class _Designed(Exception):
    """Raised by the stand-in design_for: the test has what it needs."""


@pytest.mark.parametrize("command", ["simulate", "sil"])
@pytest.mark.parametrize("per_pulse", [False, True])
def test_the_design_is_made_for_no_pulse_unless_per_pulse(tmp_path, monkeypatch, command, per_pulse):
    """Without --design: the one design, ``design_for(None, ...)`` (-> ``make_design(None, ...)``);
    with --design-per-pulse: the pulse's own (clairvoyant) design."""
    from activebelt.__main__ import main
    from sim.design import design_file

    seen = {}

    def design_for(pulse, plant=None, path=None, actuator=None):
        seen.update(pulse=pulse, path=path)
        raise _Designed

    monkeypatch.setattr(design_file, "design_for", design_for)
    args = ["simulate", "--restraint", "controlled"] if command == "simulate" else ["sil", "--bus", "virtual"]
    args += ["--pulse", "fw50", "--out", str(tmp_path / "o")] + (["--design-per-pulse"] if per_pulse else [])
    with pytest.raises(_Designed):
        main(args)
    assert seen["path"] is None
    if per_pulse:
        assert seen["pulse"].name == "fw50"
    else:
        assert seen["pulse"] is None


def test_design_kind_says_what_the_design_was_made_for():
    from activebelt.options import DESIGN_ONE, DESIGN_PER_PULSE, design_kind

    assert design_kind({"meta": {"pulse": None}}, "fw50") == DESIGN_ONE == "one design"
    assert design_kind({"meta": {"pulse": "fw50"}}, "fw50") == DESIGN_PER_PULSE == "per-pulse (clairvoyant)"
    assert design_kind({"meta": {"pulse": "ncap56"}}, "fw50") == "design for ncap56"


def test_the_precrash_spec_reaches_the_plant_node_process(tmp_path, monkeypatch):
    """``sil`` over a shared bus: the plant node gets ``--precrash`` as the run's spec text; the
    controller node does not (it learns of the sensor from the frames only)."""
    import argparse

    import hil.runner as runner
    from hil.node_process import add_node_arguments
    from hil.runner import SilRun, run_processes

    argv = {}

    class Proc:
        returncode = 0

        def __init__(self, args, **kw):
            argv["plant" if "hil.plant_node" in args else "ctrl"] = list(args)

        def poll(self):
            return 0

    monkeypatch.setattr(runner.subprocess, "Popen", Proc)
    run = SilRun("fw50", design={}, design_path=tmp_path / "design.json",
                 precrash="on:scale=0.7,sigma_mps=0.5,lost_after_contact_ms=5")
    from rt.errors import InputError

    with pytest.raises(InputError, match="SIL node output"):  # the stand-in processes write no results
        run_processes(run, tmp_path / "nodes", "ipc")
    plant = argv["plant"]
    assert plant[plant.index("--precrash") + 1] == run.precrash
    assert "--precrash" not in argv["ctrl"]
    # the plant node's option, default on as the command's
    ap = argparse.ArgumentParser()
    add_node_arguments(ap, plant=True)
    assert ap.parse_args(["--bus", "x", "--design", "d", "--out", "o"]).precrash == "on"


def test_the_precrash_spec_reaches_the_guest_run(tmp_path, monkeypatch):
    """``--bus vm``: the guest's launcher takes ``--precrash``, the key file's path and the firmware
    program and hands them to its node processes (the C firmware, when given, as the controller)."""
    import hil.runner as runner

    seen = {}
    monkeypatch.setattr(runner, "run_processes",
                        lambda run, out, bus, firmware=None, plant_program=None:
                        seen.update(run=run, bus=bus, firmware=firmware))
    assert runner._guest_main(["--pulse", "fw50", "--design", str(tmp_path / "d.json"), "--precrash", "off",
                               "--out", str(tmp_path)]) == 0
    assert seen["run"].precrash == "off" and seen["bus"] == "socketcan:vcan0"
    assert seen["run"].key_path is None and seen["firmware"] is None
    key, fw = tmp_path / "k.hex", tmp_path / "ab_firmware"
    assert runner._guest_main(["--pulse", "fw50", "--design", str(tmp_path / "d.json"), "--key", str(key),
                               "--firmware", str(fw), "--out", str(tmp_path)]) == 0
    assert seen["run"].key_path == key and seen["firmware"] == fw


@pytest.mark.parametrize("content,expect", [
    (None, "cannot"),  # no such file
    ("not hex at all", "not a key: expected 32 or 64 hex digits"),
    ("00112233445566778899aabbccddeeff00", "a 17-byte key"),
])
@pytest.mark.parametrize("command", [("sil", "--bus", "virtual"), ("simulate", "--restraint", "controlled")])
def test_a_bad_key_file_is_a_one_line_error_before_anything_runs(tmp_path, content, expect, command):
    key = tmp_path / "k.key"
    if content is not None:
        key.write_text(content)
    out = tmp_path / "o"
    r = run(*command, "--pulse", "ncap56", "--key", str(key), "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert expect in r.stderr and r.stderr.count("\n") == 1
    assert not out.exists()
    if content is not None:
        assert content.split()[0] not in r.stderr or content.startswith("not")  # the digits never shown


def test_key_applies_to_controlled_runs_only(tmp_path):
    key = tmp_path / "k.key"
    key.write_text("ab" * 16)
    r = run("simulate", "--pulse", "ncap56", "--key", str(key), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "--key applies to --restraint controlled only" in r.stderr


def test_sil_names_the_test_key_as_insecure_and_a_key_file_by_its_path(tmp_path):
    r = run("sil", "--pulse", "ncap56", "--bus", "virtual", "--out", str(tmp_path / "t"))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.splitlines()[-1])["secoc_key"] == "TEST KEY (insecure)"
    s = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert s["secoc_key"] == "TEST KEY (insecure)"
    assert json.loads((tmp_path / "t" / "frames.json").read_text())["secoc_key"] == "TEST KEY (insecure)"
    key = tmp_path / "k.key"
    digits = "5a" * 32
    key.write_text(digits)
    r = run("sil", "--pulse", "ncap56", "--bus", "virtual", "--key", str(key), "--out", str(tmp_path / "k"))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.splitlines()[-1])["secoc_key"] == f"key file {key}"
    for f in ("summary.json", "frames.log", "frames.json", "trace.csv", "design.json"):
        assert digits not in (tmp_path / "k" / f).read_text()
    s = json.loads((tmp_path / "k" / "summary.json").read_text())
    assert s["rejected_frames"]["controller"]["total"] == 0  # both nodes ran the file's key
    assert s["controller"]["final_state"] == "ACTIVE"
