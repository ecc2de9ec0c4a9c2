"""sim.design.cache: a design is made once per inputs, and anything that could make another design
makes another key."""

from __future__ import annotations

import json
import os
import threading
from dataclasses import replace

import pytest

from sim.crash.pulses import parse_pulse
from sim.design.cache import cached, cached_design, code_fingerprint, design_key, loop_key
from sim.design.settings import DesignSettings


def _dump(obj):
    return json.dumps(obj).encode()


def _load(data):
    return json.loads(data)


def test_a_second_call_reads_what_the_first_made(tmp_path):
    calls = []

    def make():
        calls.append(1)
        return {"v": [1.5, -0.25]}

    path = tmp_path / "k.json"
    assert cached(path, make, _dump, _load) == {"v": [1.5, -0.25]}
    assert cached(path, make, _dump, _load) == {"v": [1.5, -0.25]}
    assert len(calls) == 1 and path.is_file()


def test_a_corrupt_or_refused_entry_is_made_anew(tmp_path):
    path = tmp_path / "k.json"
    path.write_text("{not json")
    assert cached(path, lambda: {"v": 1}, _dump, _load) == {"v": 1}
    assert json.loads(path.read_text()) == {"v": 1}
    # a design whose hash does not check is not taken
    (tmp_path / "d.json").write_text(json.dumps({"hash": "forged"}))
    d = cached_design("d", lambda: {"hash": "good"}, tmp_path, lambda x: x["hash"] == "good")
    assert d == {"hash": "good"}


def test_an_unstorable_result_or_an_unwritable_folder_still_gives_the_result(tmp_path):
    def unstorable(obj):
        raise TypeError("not JSON")

    assert cached(tmp_path / "k.json", lambda: {"v": 1}, unstorable, _load) == {"v": 1}
    assert not (tmp_path / "k.json").exists()
    blocker = tmp_path / "file"
    blocker.touch()  # a file where the cache folder should be: nothing can be written there
    assert cached(blocker / "k.json", lambda: {"v": 2}, _dump, _load) == {"v": 2}


def test_concurrent_callers_make_it_once(tmp_path):
    """Two callers start together; the first's make takes 0.5 s, so the second arrives while it
    runs (each opens its own lock file description: flock serializes them as it does processes).
    Without the lock both would make it."""
    import time

    calls, out = [], []
    start = threading.Barrier(2)

    def make():
        calls.append(1)
        time.sleep(0.5)
        return {"v": 7}

    def call():
        start.wait()
        out.append(cached(tmp_path / "k.json", make, _dump, _load))

    threads = [threading.Thread(target=call) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert out == [{"v": 7}, {"v": 7}] and len(calls) == 1


def test_the_loop_of_another_plant_step_is_made_for_it(plant, monkeypatch, tmp_path):
    """control_design's in-process and disk caches tell apart plants whose parameters hash the same
    but whose step differs (damping off)."""
    from sim.design import cache, design_file
    from sim.model.plant import DesignModel

    monkeypatch.setenv("ACTIVEBELT_CACHE", str(tmp_path))
    monkeypatch.setattr(cache, "_IN_PROCESS", {})
    made = []

    def fake(plant_, settings, k, kp):
        made.append(plant_)
        return object.__new__(design_file.ControlDesign)

    monkeypatch.setattr(design_file, "_control_design", fake)
    st = DesignSettings()
    undamped = DesignModel(plant.params, damping=False)
    assert undamped.params.sha256 == plant.params.sha256
    design_file.control_design(plant, st)
    design_file.control_design(plant, st)
    design_file.control_design(undamped, st)
    assert made == [plant, undamped]
    monkeypatch.setattr(cache, "_IN_PROCESS", {})  # a new process: from the disk cache, per plant
    design_file.control_design(undamped, st)
    design_file.control_design(plant, st)
    assert made == [plant, undamped]


def test_every_input_of_a_design_is_in_its_key(plant):
    from sim.model.plant import DesignModel

    st = DesignSettings()
    base = design_key(plant, st, None, None, None)
    assert base == design_key(plant, DesignSettings(), None, None, None)  # the same inputs
    other_plant = DesignModel(plant.params.replace(pretension_n=60.0))
    undamped = DesignModel(plant.params, damping=False)
    pulse = parse_pulse("ncap56")
    keys = {
        base,
        design_key(other_plant, st, None, None, None),
        design_key(undamped, st, None, None, None),  # the same parameters, another plant step
        design_key(plant, replace(st, gm_min_db=7.0), None, None, None),
        design_key(plant, st, 3000.0, None, None),
        design_key(plant, st, 3000.0, 5.0, None),
        design_key(plant, st, None, None, pulse),
        design_key(plant, st, None, None, parse_pulse("odb64")),
        loop_key(plant, st, None, None),
    }
    assert len(keys) == 9
    assert len(code_fingerprint()) == 64


@pytest.mark.parametrize("edit", ["sim/design/controller.py", "rt/observer.py", "can_dbc/activebelt.dbc"])
def test_an_edit_of_the_code_makes_another_key(tmp_path, edit):
    """The fingerprint covers the sources of sim/ and rt/ and the CAN database: made for a copy of the
    tree with one byte added to one file, it differs."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for pkg in ("sim", "rt", "can_dbc"):
        shutil.copytree(root / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    code = "from sim.design.cache import code_fingerprint; print(code_fingerprint())"

    def fingerprint():
        return subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                              check=True, env={**os.environ, "PYTHONPATH": str(tmp_path)}).stdout.strip()

    before = fingerprint()
    assert before == code_fingerprint()  # a copy of the same files: the same fingerprint
    with open(tmp_path / edit, "a") as f:
        f.write("\n")
    assert fingerprint() != before
