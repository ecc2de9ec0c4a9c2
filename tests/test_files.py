"""Files in and files out: the one reader (rt.files) behind every input file, and RunFolder.

Each bad file is tried through the library function that reads it and, where the command line takes
that file, through the installed ``activebelt`` command as a user would run it: one line
``activebelt: error: ...``, exit status 2, no traceback, never a hang (FIFO cases run under a timeout).
"""

from __future__ import annotations

import copy
import errno
import gzip
import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import rt.errors
from rt.config import MODEL_FIELDS, DesignError, design_hash, load_design, read_design_json
from rt.errors import InputError
from rt.files import (
    MAX_CSV_BYTES,
    MAX_JSON_BYTES,
    MAX_JSON_DEPTH,
    loads_json,
    read_bytes,
    read_json,
    read_text,
    read_toml,
)
from sim.common.run_folder import RunFolder
from sim.crash.pulses import parse_pulse
from sim.crash.restraint import parse_restraint

REPO = Path(__file__).resolve().parents[1]
ACTIVEBELT = Path(sys.executable).parent / "activebelt"

FORCE_CSV = "time_s,f_belt_n\n0,100\n0.05,2000\n0.1,2000\n"
PULSE_T_S = [i * 1e-3 for i in range(150)]
PULSE_A_MPS2 = [-300.0 * math.sin(math.pi * t / 0.08) ** 2 if t < 0.08 else 0.0 for t in PULSE_T_S]
PULSE_CSV = "time_s,accel_mps2\n" + "".join(f"{t!r},{a!r}\n" for t, a in
                                              zip(PULSE_T_S, PULSE_A_MPS2, strict=True))


def cli(*args, cwd=None):
    """The installed console script, as a user runs it; a hang fails the test (timeout)."""
    return subprocess.run([str(ACTIVEBELT), *args], capture_output=True, text=True, cwd=cwd or REPO,
                          timeout=120)


def assert_one_line_error(r, *expect):
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("activebelt: error:")]
    assert len(lines) == 1, r.stderr
    for e in expect:
        assert e in lines[0], lines[0]
    return lines[0]


def one_line(exc) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def call_with_timeout(fn, timeout_s: float = 60.0, unblock=None):
    """Run ``fn`` in a thread; a call that does not return in time fails the test (after ``unblock``)."""
    box = {}

    def target():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the test thread
            box["exc"] = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(timeout_s)
    if th.is_alive():
        if unblock is not None:
            unblock()
        pytest.fail(f"{fn} did not return within {timeout_s} s (it blocks)")
    if "exc" in box:
        raise box["exc"]
    return box.get("value")


# ------------------------------------------------------------------------------------ fixtures

@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "pipe.csv"
    os.mkfifo(path)
    return path


def unblock_fifo(path):
    """Give a reader blocked in open() its writer and an immediate EOF (cleanup after a regression)."""
    def unblock():
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass
    return unblock


@pytest.fixture
def latin1_force_csv(tmp_path):
    path = tmp_path / "force.csv"
    path.write_bytes(b"# Kraft \xfcber Zeit\n" + FORCE_CSV.encode())  # latin-1 u-umlaut on line 1
    return path


@pytest.fixture
def gzip_force_csv(tmp_path):
    path = tmp_path / "force.csv"
    path.write_bytes(gzip.compress(FORCE_CSV.encode()))
    return path


@pytest.fixture
def bom_force_csv(tmp_path):
    path = tmp_path / "force.csv"
    path.write_bytes(b"\xef\xbb\xbf" + FORCE_CSV.encode())
    return path


def nested_json(depth: int) -> str:
    return "[" * depth + "]" * depth


# --------------------------------------------------------------------------------- one error type

def test_one_input_error_class_for_rt_and_sim():
    assert rt.errors.InputError is rt.errors.InputError
    assert issubclass(DesignError, InputError) and issubclass(InputError, ValueError)


def test_model_fields_are_one_list():
    from rt.config import Model
    from sim.design.observer import ObserverModel

    assert issubclass(ObserverModel, Model)  # the design's model is the core's record, not a copy of it
    ob_fields = set(ObserverModel.__dataclass_fields__)
    assert set(MODEL_FIELDS) <= ob_fields
    assert "A" in MODEL_FIELDS and "z_eq" in MODEL_FIELDS


# ---------------------------------------------------------------------------- not a regular file

@pytest.mark.parametrize("read", [
    lambda p: read_bytes(p, "test file", 1000),
    lambda p: parse_restraint(f"open-loop:{p}"),
    lambda p: parse_pulse(str(p)),
    lambda p: load_design(str(p)),
    lambda p: read_design_json(p),
])
def test_fifo_is_refused_at_once(fifo, read):
    with pytest.raises(InputError) as exc:
        call_with_timeout(lambda: read(fifo), unblock=unblock_fifo(fifo))
    assert "FIFO" in one_line(exc) and "not a regular file" in str(exc.value) and str(fifo) in str(exc.value)


@pytest.mark.parametrize("read", [
    lambda p: parse_restraint(f"open-loop:{p}"),
    lambda p: parse_pulse(str(p)),
    lambda p: load_design(str(p)),
])
def test_device_is_refused_not_read(read):
    if not os.path.exists("/dev/zero"):
        pytest.skip("no /dev/zero")
    with pytest.raises(InputError) as exc:
        call_with_timeout(lambda: read("/dev/zero"))
    assert "character device" in one_line(exc) and "not a regular file" in str(exc.value)


@pytest.mark.parametrize("read", [
    lambda p: parse_restraint(f"open-loop:{p}"),
    lambda p: parse_pulse(str(p)),
    lambda p: load_design(str(p)),
])
def test_directory_is_refused(tmp_path, read):
    with pytest.raises(InputError) as exc:
        read(tmp_path)
    assert "is a directory, not a regular file" in one_line(exc)


def test_missing_file_gives_the_system_reason(tmp_path):
    with pytest.raises(InputError) as exc:
        parse_restraint(f"open-loop:{tmp_path / 'none.csv'}")
    assert one_line(exc) == f"cannot read belt force file {tmp_path / 'none.csv'}: No such file or directory"


def test_size_cap_is_checked_before_reading(tmp_path):
    big = tmp_path / "big.csv"
    with open(big, "wb") as f:
        f.truncate(MAX_CSV_BYTES + 1)  # sparse: costs no disk, and must not be read
    for read in (lambda: parse_pulse(str(big)), lambda: parse_restraint(f"open-loop:{big}")):
        with pytest.raises(InputError) as exc:
            read()
        assert "larger than the 64 MiB allowed" in one_line(exc)
    big_json = tmp_path / "big.json"
    with open(big_json, "wb") as f:
        f.truncate(MAX_JSON_BYTES + 1)
    with pytest.raises(DesignError, match="larger than the 16 MiB allowed"):
        load_design(str(big_json))
    small = tmp_path / "s.txt"
    small.write_bytes(b"x" * 11)
    with pytest.raises(InputError, match="11 bytes, larger than the 10 bytes allowed"):
        read_bytes(small, "test file", 10)
    assert read_bytes(small, "test file", 11) == b"x" * 11


# ------------------------------------------------------------------------------------- encodings

def test_latin1_force_csv_is_refused_with_the_position(latin1_force_csv):
    with pytest.raises(InputError) as exc:
        parse_restraint(f"open-loop:{latin1_force_csv}")
    assert one_line(exc) == (f"belt force file {latin1_force_csv}: not UTF-8 text (byte 0xfc at line 1, "
                             "column 9; save it as UTF-8)")


def test_gzip_csv_is_named(gzip_force_csv, tmp_path):
    with pytest.raises(InputError) as exc:
        parse_restraint(f"open-loop:{gzip_force_csv}")
    assert one_line(exc).endswith("not UTF-8 text (gzip-compressed?)")
    pulse = tmp_path / "pulse.csv"
    pulse.write_bytes(gzip.compress(PULSE_CSV.encode()))
    with pytest.raises(InputError, match=r"pulse file .*pulse.csv: not UTF-8 text \(gzip-compressed\?\)"):
        parse_pulse(str(pulse))


def test_bom_csv_is_accepted_by_both_csv_readers(bom_force_csv, tmp_path):
    ol = parse_restraint(f"open-loop:{bom_force_csv}")
    assert ol.time_s.tolist() == [0.0, 0.05, 0.1] and ol.f_belt_n.tolist() == [100.0, 2000.0, 2000.0]
    p_bom, p_plain = tmp_path / "bom.csv", tmp_path / "plain.csv"
    p_bom.write_bytes(b"\xef\xbb\xbf" + PULSE_CSV.encode())
    p_plain.write_text(PULSE_CSV)
    assert np.array_equal(parse_pulse(str(p_bom)).a_mps2, parse_pulse(str(p_plain)).a_mps2)


def test_latin1_pulse_csv_is_refused_but_latin1_isomme_is_read(tmp_path):
    csv = tmp_path / "p.csv"
    csv.write_bytes(b"# Pr\xfcfstand\n" + PULSE_CSV.encode())
    with pytest.raises(InputError, match="not UTF-8 text"):
        parse_pulse(str(csv))
    values = PULSE_A_MPS2
    head = ("Data format edition number  :1.6\nLaboratory name             :Pr\xfcfstand\n"
            "Channel code                :10VEHCCG0000ACXD\nUnit                        :m/s**2\n"
            "Sampling interval           :0.001\nTime of first sample        :0.0\n"
            f"Number of samples           :{len(values)}\n")
    mme = tmp_path / "TEST.001"
    mme.write_bytes((head + "".join(f"{v!r}\n" for v in values)).encode("iso-8859-1"))
    p = parse_pulse(str(mme))
    assert p.accel_at(0.04) == pytest.approx(-300.0, rel=1e-6)


def test_nul_bytes_are_not_text(tmp_path):
    p = tmp_path / "f.csv"
    p.write_bytes(FORCE_CSV.encode() + b"\x00\x00")
    with pytest.raises(InputError, match="not text .NUL byte at line 5"):
        read_text(p, "test file", 1000)


# ------------------------------------------------------------------------------------------- JSON

def test_deeply_nested_json_is_an_input_error_not_a_recursion_error(tmp_path):
    p = tmp_path / "deep.json"
    p.write_text(nested_json(100))
    for read in (lambda: read_json(p, "design file"), lambda: load_design(str(p)),
                 lambda: read_design_json(p)):
        with pytest.raises(InputError) as exc:
            read()
        assert one_line(exc) == f"design file {p}: JSON nested deeper than {MAX_JSON_DEPTH} levels"
    p.write_text(nested_json(100_000))  # far past the interpreter's recursion limit
    with pytest.raises(InputError, match="nested deeper"):
        read_json(p, "design file")
    p.write_text("[" * 100_000)  # unbalanced: the parser would still descend
    with pytest.raises(InputError, match="nested deeper"):
        read_json(p, "design file")


def test_json_depth_limit_is_exact_and_ignores_brackets_in_strings():
    assert loads_json(nested_json(MAX_JSON_DEPTH), "x") == loads_json(nested_json(MAX_JSON_DEPTH), "x")
    with pytest.raises(InputError, match="nested deeper"):
        loads_json(nested_json(MAX_JSON_DEPTH + 1), "x")
    text = json.dumps({"a": "[[[[{{{{" * 40, "b": [[1, 2], {"c": "]]]]"}]})
    assert loads_json(text, "x", max_depth=3)["b"][1]["c"] == "]]]]"


def test_json_repeated_key_and_huge_integer_are_one_line_errors():
    with pytest.raises(InputError, match="key 'k' is repeated in one JSON object"):
        loads_json('{"a": {"k": 1, "k": 2}}', "x")
    with pytest.raises(InputError, match="not usable JSON"):
        loads_json("1" * 5000, "x")
    with pytest.raises(InputError, match=r"x is not JSON: Expecting value at line 2, column 1"):
        loads_json("[1,\n]", "x")


def test_latin1_design_json_is_refused(tmp_path):
    p = tmp_path / "d.json"
    p.write_bytes(b'{"generator": "Pr\xfcfstand"}')
    with pytest.raises(DesignError, match="not UTF-8 text"):
        load_design(str(p))


# ------------------------------------------------------------------------------------ design files

def rehashed(d: dict) -> dict:
    d = copy.deepcopy(d)
    d["hash"] = design_hash(d)
    return d


@pytest.mark.parametrize("meta", ["not an object", [1, 2], 3, None])
def test_design_meta_must_be_an_object(design_dict, meta, tmp_path):
    bad = copy.deepcopy(design_dict)
    bad["meta"] = meta
    bad = rehashed(bad)
    with pytest.raises(DesignError) as exc:
        load_design(bad)
    assert one_line(exc) == "design.meta must be an object"
    from sim.design.json_file import read_design

    p = tmp_path / "d.json"
    p.write_text(json.dumps(bad))
    with pytest.raises(InputError, match="design.meta must be an object"):
        read_design(p)
    good = copy.deepcopy(design_dict)
    good["meta"] = {"anything": [1, {"x": None}]}
    assert load_design(rehashed(good)).hash == design_hash(good)


def test_design_error_names_have_no_empty_part(design_dict):
    bad = copy.deepcopy(design_dict)
    del bad["reference"]
    with pytest.raises(DesignError) as exc:
        load_design(rehashed(bad))
    assert one_line(exc) == "design is missing key 'reference'"
    bad = copy.deepcopy(design_dict)
    bad["ts_s"] = "0.0001"
    with pytest.raises(DesignError) as exc:
        load_design(rehashed(bad))
    assert one_line(exc) == "design.ts_s must be a number"


def test_design_file_is_read_by_the_one_reader(design_dict, tmp_path):
    from sim.design.json_file import read_design_file

    p = tmp_path / "d.json"
    p.write_text(json.dumps(design_dict))
    assert read_design_file(p) == read_design_json(p) == design_dict
    assert load_design(str(p)).hash == design_dict["hash"]
    p.write_text("[1, 2]")
    with pytest.raises(DesignError, match="does not hold a JSON object"):
        read_design_file(p)


# ----------------------------------------------------------------------------------------- TOML

def test_toml_reader(tmp_path):
    p = tmp_path / "p.toml"
    p.write_bytes(b"\xef\xbb\xbf[mass]\npelvis_kg = 16.0\n")
    assert read_toml(p, "parameter file") == {"mass": {"pelvis_kg": 16.0}}
    p.write_bytes(b"name = 'Pr\xfcfstand'\n")
    with pytest.raises(InputError, match="parameter file .*: not UTF-8 text"):
        read_toml(p, "parameter file")
    p.write_text("a = " + nested_json(100) + "\n")
    with pytest.raises(InputError, match="nested deeper"):
        read_toml(p, "parameter file")
    p.write_text("a = = 1\n")
    with pytest.raises(InputError, match="is not TOML"):
        read_toml(p, "parameter file")


# ------------------------------------------------------------------------------ restraint specs

def test_repeated_passive_key_is_rejected():
    with pytest.raises(InputError) as exc:
        parse_restraint("passive:load_limit_kn=4,load_limit_kn=6")
    assert one_line(exc) == "restraint 'passive:load_limit_kn=4,load_limit_kn=6': load_limit_kn given twice"
    assert parse_restraint("passive:load_limit_kn=6,pretensioner_mm=80").load_limit_n == 6000.0


@pytest.mark.parametrize("body, message", [
    ("time_s,f_belt_n\n0,1\n0.1,abc\n", "line 5: f_belt_n 'abc' is not a number"),
    ("time_s,f_belt_n\n0,1\n0.1,2,3\n", "line 5: 3 columns, header has 2"),
    ("time_s,f_belt_n\n0,1\n0,2\n", "line 5: time is not strictly increasing"),
    ("time_s,f_belt_n\n0,1\n0.1,-5\n", "line 5: belt force must be >= 0 N"),
    ("time_s,f_belt_n\n0,1\n0.1,nan\n", "line 5: f_belt_n is not finite"),
    ("time_s,f_belt_n\n0,1\n0.1,6e4\n", "line 5: belt force above 50 kN"),
    ("t,f\n0,1\n", "line 3: header needs exactly one column 'time_s'"),
])
def test_open_loop_errors_name_the_file_line(tmp_path, body, message):
    p = tmp_path / "f.csv"
    p.write_text("# exported\n\n" + body)  # two lines before the header: data lines != file lines
    with pytest.raises(InputError) as exc:
        parse_restraint(f"open-loop:{p}")
    assert one_line(exc).startswith(f"belt force file {p} {message}")


# ------------------------------------------------------------------------------------ RunFolder

def test_run_folder_refuses_empty_and_non_folder_paths(tmp_path):
    for bad in ("", "  "):
        with pytest.raises(InputError, match="empty path"):
            RunFolder(bad)
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputError) as exc:
        RunFolder(f)
    assert one_line(exc) == f"output folder {f} exists and is not a folder"


def test_run_folder_creates_nothing_before_the_first_write(tmp_path):
    out = tmp_path / "a" / "b"
    run = RunFolder(out)
    with pytest.raises(InputError, match="check failed"):
        with run:
            raise InputError("check failed")
    assert not (tmp_path / "a").exists()


def test_run_folder_writes_atomically_and_summary_last(tmp_path, monkeypatch):
    import sim.common.run_folder as rf

    moved = []
    real_replace = os.replace

    def recording_replace(src, dst):
        assert Path(src).parent == Path(dst).parent and Path(src).name.startswith(".tmp-")
        moved.append(Path(dst).name)
        real_replace(src, dst)

    monkeypatch.setattr(rf.os, "replace", recording_replace)
    out = tmp_path / "out"
    seen_suffix = []
    with RunFolder(out) as run:
        run.write_text("a.txt", "hello\n")
        run.write_bytes("b.bin", b"\x00\x01")
        run.write_with("plot.png", lambda p: (seen_suffix.append(p.suffix), p.write_bytes(b"png")))
        run.finish({"peak_g": np.float64(25.5), "n": np.int64(3)})
    assert moved[-1] == "summary.json" and moved.index("plot.png") < len(moved) - 1
    assert seen_suffix == [".png"]  # savefig picks the format from the suffix
    assert (out / "a.txt").read_text() == "hello\n" and (out / "b.bin").read_bytes() == b"\x00\x01"
    summary = json.loads((out / "summary.json").read_text())
    assert summary == {"complete": True, "peak_g": 25.5, "n": 3}
    assert sorted(os.listdir(out)) == ["a.txt", "b.bin", "plot.png", "summary.json"]


@pytest.mark.parametrize("exc, reason", [
    (RuntimeError("solver diverged\nat t = 0.05 s"), "RuntimeError: solver diverged"),
    (InputError("pulse file p.csv: empty"), "pulse file p.csv: empty"),
    (KeyboardInterrupt(), "interrupted (KeyboardInterrupt)"),
])
def test_run_folder_exception_mid_run_leaves_an_incomplete_summary(tmp_path, exc, reason):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"complete": True, "peak_g": 30.0}))  # a stale run
    (out / "trace.csv").write_text("old\n")
    with pytest.raises(type(exc)):
        with RunFolder(out) as run:
            run.write_text("trace.csv", "new\n")
            run.write_with("plot.png", lambda p: (p.write_bytes(b"half"), (_ for _ in ()).throw(exc)))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["incomplete_reason"] == reason
    assert summary["files"] == ["trace.csv"] and "peak_g" not in summary
    assert sorted(os.listdir(out)) == ["summary.json", "trace.csv"]  # no temporary file, no plot.png


def test_run_folder_failure_before_any_write_keeps_an_older_run_intact(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    old = json.dumps({"complete": True})
    (out / "summary.json").write_text(old)
    with pytest.raises(InputError):
        with RunFolder(out):
            raise InputError("bad pulse")
    assert (out / "summary.json").read_text() == old


def test_run_folder_write_error_names_file_and_reason(tmp_path, monkeypatch):
    import sim.common.run_folder as rf

    real_replace = os.replace

    def full_disk(src, dst):
        if Path(dst).name == "plot.png":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_replace(src, dst)

    monkeypatch.setattr(rf.os, "replace", full_disk)
    out = tmp_path / "x"
    with pytest.raises(InputError) as exc:
        with RunFolder(out) as run:
            run.write_text("trace.csv", "t\n")
            run.write_with("plot.png", lambda p: p.write_bytes(b"png"))
            run.finish({})
    assert one_line(exc) == f"cannot write {out / 'plot.png'}: No space left on device"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and "No space left on device" in summary["incomplete_reason"]
    assert sorted(os.listdir(out)) == ["summary.json", "trace.csv"]


def test_run_folder_under_a_file_is_a_one_line_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")  # as root, chmod does not stop writes; a path under a file always fails
    run = RunFolder(blocker / "out")
    with pytest.raises(InputError) as exc:
        with run:
            run.write_text("summary-free.txt", "x")
    assert one_line(exc).startswith(f"cannot create output folder {blocker / 'out'}: ")


def test_run_folder_refuses_reserved_and_path_names(tmp_path):
    run = RunFolder(tmp_path / "o")
    for bad in ("summary.json", "a/b", "..", ""):
        with pytest.raises(ValueError):
            run.write_text(bad, "x")
    with pytest.raises(ValueError):
        run.finish({"complete": True})
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------------- the real CLI

@pytest.fixture
def fifo_design(tmp_path):
    path = tmp_path / "design.json"
    os.mkfifo(path)
    return path


def _simulate_open_loop(path, out):
    return cli("simulate", "--pulse", "ncap56", "--restraint", f"open-loop:{path}", "--out", str(out))


@pytest.mark.parametrize("make, expect", [
    (lambda tmp: _write(tmp / "f.csv", b"# \xfcber\n" + FORCE_CSV.encode()), "not UTF-8 text (byte 0xfc"),
    (lambda tmp: _write(tmp / "f.csv", gzip.compress(FORCE_CSV.encode())), "(gzip-compressed?)"),
    (lambda tmp: Path("/dev/zero"), "is a character device, not a regular file"),
    (lambda tmp: _fifo(tmp / "f.csv"), "is a FIFO (named pipe), not a regular file"),
    (lambda tmp: tmp, "is a directory, not a regular file"),
])
def test_cli_bad_open_loop_files(tmp_path, make, expect):
    path = make(tmp_path)
    out = tmp_path / "out"
    assert_one_line_error(_simulate_open_loop(path, out), "belt force file", expect)
    assert not out.exists()


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def test_cli_bom_open_loop_csv_runs(bom_force_csv, tmp_path):
    r = _simulate_open_loop(bom_force_csv, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "summary.json").is_file()


def test_cli_repeated_passive_key(tmp_path):
    r = cli("simulate", "--pulse", "ncap56", "--restraint", "passive:load_limit_kn=4,load_limit_kn=6",
            "--out", str(tmp_path / "o"))
    assert_one_line_error(r, "load_limit_kn given twice")


def test_cli_latin1_pulse_csv(tmp_path):
    p = _write(tmp_path / "p.csv", b"# Pr\xfcfung\n" + PULSE_CSV.encode())
    r = cli("simulate", "--pulse", str(p), "--restraint", "passive", "--out", str(tmp_path / "o"))
    assert_one_line_error(r, "pulse file", "not UTF-8 text")


@pytest.mark.parametrize("command", [
    ("simulate", "--pulse", "ncap56", "--restraint", "controlled"),
    ("sil", "--pulse", "ncap56", "--bus", "virtual"),
    ("codegen",),
])
def test_cli_latin1_design(tmp_path, command):
    p = _write(tmp_path / "d.json", b'{"generator": "Pr\xfcfstand"}')
    r = cli(*command, "--design", str(p), "--out", str(tmp_path / "o"))
    assert_one_line_error(r, "design file", "not UTF-8 text")
    assert not (tmp_path / "o").exists()


def test_cli_fifo_and_deep_design(tmp_path, fifo_design):
    r = cli("simulate", "--pulse", "ncap56", "--restraint", "controlled", "--design", str(fifo_design),
            "--out", str(tmp_path / "o"))
    assert_one_line_error(r, "is a FIFO (named pipe), not a regular file")
    deep = tmp_path / "deep.json"
    deep.write_text(nested_json(100))
    assert_one_line_error(cli("codegen", "--design", str(deep), "--out", str(tmp_path / "g")),
                          "JSON nested deeper than 64 levels")


@pytest.mark.parametrize("command", [
    ("simulate", "--pulse", "ncap56", "--restraint", "controlled"),
    ("sil", "--pulse", "ncap56", "--bus", "virtual"),
])
def test_cli_design_meta_not_an_object(tmp_path, design_dict, command):
    bad = copy.deepcopy(design_dict)
    bad["meta"] = "made by hand"
    p = tmp_path / "d.json"
    p.write_text(json.dumps(rehashed(bad)))
    r = cli(*command, "--design", str(p), "--out", str(tmp_path / "o"))
    assert_one_line_error(r, "design.meta must be an object")


# ----------------------------------------------------------------- runs that fail or are stopped


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def test_cli_write_error_is_one_line_and_marks_the_run_incomplete(tmp_path):
    """A write that fails (a file-size limit, as a full disk would: EFBIG instead of ENOSPC): one
    line naming the file, and summary.json says the run is not complete. (A plot.png that is a link
    to /dev/full no longer fails: files are written to a temporary name and renamed over it.)"""
    import resource

    def small_files():  # in the child: trace.csv or plot.png cannot be written, summary.json can
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    out = tmp_path / "o"
    r = subprocess.run([str(ACTIVEBELT), "simulate", "--pulse", "ncap56", "--out", str(out)],
                       capture_output=True, text=True, cwd=REPO, timeout=120, preexec_fn=small_files)
    line = assert_one_line_error(r, "cannot write", "File too large")
    failed = next(n for n in ("trace.csv", "plot.png") if n in line)
    s = _summary(out)
    assert s["complete"] is False and "File too large" in s["incomplete_reason"]
    assert not (out / failed).exists() and not [p for p in out.iterdir() if p.name.startswith(".tmp")]


def test_cli_interrupted_run_is_marked_incomplete(tmp_path, terminal_sigint):
    """Ctrl-C during a run: exit 130, one line (after the design's progress line), and summary.json says
    complete: false."""
    import shutil
    import signal
    import time

    from sim.common.cbuild import cache_dir

    # a cache with the built C libraries but no designs, so that the run is designing when it is
    # interrupted (a cached design would let it finish first)
    cache = tmp_path / "cache"
    cache.mkdir()
    for lib in cache_dir().glob("*.so"):
        shutil.copy2(lib, cache / lib.name)
    out = tmp_path / "o"
    p = subprocess.Popen([str(ACTIVEBELT), "simulate", "--pulse", "ncap56", "--restraint", "controlled",
                          "--out", str(out)], cwd=REPO, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "ACTIVEBELT_CACHE": str(cache)})
    try:
        # interrupt while the run is under way (it designs first: tens of seconds), at the latest
        # once it has started writing; a run that finished first makes the test inconclusive
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and p.poll() is None and not (out / "summary.json").exists():
            time.sleep(0.5)
            if time.monotonic() > deadline - 115:  # ~5 s in: well inside the design
                break
        if p.poll() is not None:
            pytest.skip("the run ended before it could be interrupted")
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    # the progress line of the design, then the one line of the interruption
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("designing ")]
    assert len(lines) == 1 and "interrupted" in lines[0] and "Traceback" not in err, err
    # interrupted before the first write: nothing new; after it: marked incomplete
    if out.exists() and (out / "summary.json").exists():
        assert _summary(out)["complete"] is False


@pytest.mark.parametrize("args, expect", [
    (("simulate", "--pulse", "ncap56", "--restraint", "controlled", "--model", "linear"),
     "controlled runs on the nonlinear plant only"),
    (("simulate", "--pulse", "ncap56", "--restraint", "controlled", "--design", "/nonexistent/d.json"),
     "No such file"),
    (("sil", "--pulse", "ncap56", "--bus", "virtual", "--faults", "value:signal=nope;value=1"),
     "unknown signal 'nope'"),
    (("sil", "--pulse", "ncap56", "--bus", "virtual", "--faults", "drop:rate=1;frame=Nope"),
     "unknown frame 'Nope'"),
    (("sil", "--pulse", "ncap56", "--bus", "virtual", "--faults", "drop:rate=1;frame=SilSyncPlant"),
     "SilSyncPlant"),
])
def test_cli_failed_checks_leave_nothing(tmp_path, args, expect):
    out = tmp_path / "o"
    assert_one_line_error(cli(*args, "--out", str(out)), expect)
    assert not out.exists()


def test_cli_failed_checks_keep_an_older_run(tmp_path):
    """A rerun into the folder of a finished run that fails its checks leaves the old run as it was
    (no design.json overwritten beside an older summary)."""
    out = tmp_path / "o"
    assert cli("simulate", "--pulse", "ncap56", "--out", str(out)).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    r = cli("sil", "--pulse", "ncap56", "--bus", "virtual", "--faults", "drop:rate=1;frame=Nope",
            "--out", str(out))
    assert_one_line_error(r, "unknown frame")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_cli_empty_out_is_refused(tmp_path):
    assert_one_line_error(cli("simulate", "--pulse", "ncap56", "--out", "", cwd=tmp_path), "empty path")
    assert list(tmp_path.iterdir()) == []


def test_node_processes_get_absolute_paths(tmp_path, monkeypatch):
    """Relative --design, pulse file and --out from another folder: the node processes (which run
    elsewhere) are started with absolute paths, and nothing is created inside the checkout."""
    import hil.runner as runner

    started = []

    class FakePopen:  # records the argv; the real processes need a shared bus this host may lack
        def __init__(self, argv, **kw):
            started.append((argv, kw))
            self.returncode = 1
            kw["stderr"].write("no bus here")  # the node's one error line

        def poll(self):
            return 1

        def kill(self):
            pass

        def wait(self, timeout=None):
            return 1

    work = tmp_path / "work"
    (work / "f").mkdir(parents=True)
    (work / "f" / "design.json").write_text("{}")
    (work / "f" / "p.csv").write_text(PULSE_CSV)
    monkeypatch.chdir(work)
    monkeypatch.setattr(runner.subprocess, "Popen", FakePopen)
    before = sorted(p.name for p in REPO.iterdir())
    run = runner.SilRun("f/p.csv", {}, design_path=Path("f/design.json"))
    with pytest.raises(InputError, match="no bus here"):
        runner.run_processes(run, Path("o/bus2"), "socketcan:vcan0", timeout_s=5)
    assert len(started) == 2
    for argv, kw in started:
        for opt in ("--design", "--out", "--pulse"):
            if opt in argv:
                value = argv[argv.index(opt) + 1]
                assert Path(value).is_absolute() and Path(value).is_relative_to(work), (opt, value)
        assert kw.get("cwd") in (None, str(work))
    assert (work / "o" / "bus2").is_dir()
    assert sorted(p.name for p in REPO.iterdir()) == before
