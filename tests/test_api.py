"""The library front door (activebelt.api): a run's settings travel in its spec only.

Two runs with different firmware cores and different SecOC keys run at once in one process, on two
threads, and each gives exactly (bit for bit) the trace it gives alone: no setting reaches a run
from the environment or a module global. A bad input is a one-line InputError from the builder,
before any work. The module docstring's example (the README's) runs as written.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest

from activebelt import api
from rt.errors import InputError

OTHER_KEY = bytes(range(0x40, 0x60))  # 32 bytes, not rt.secoc.TEST_KEY

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


def _columns(result) -> dict[str, np.ndarray]:
    tr = result.trace
    cols = {"time_s": tr.time_s, "a_chest_mps2": tr.a_chest_mps2, "f_belt_n": tr.f_belt_n,
            "x_belt_m": tr.x_belt_m, "chest_deflection_m": tr.chest_deflection_m}
    cols.update(tr.extra)
    return cols


def _assert_identical(a, b) -> None:
    """Bit equality of every trace column (NaN where NaN) and of the summary's JSON text."""
    ca, cb = _columns(a), _columns(b)
    assert ca.keys() == cb.keys()
    for name in ca:
        assert np.array_equal(ca[name], cb[name], equal_nan=True), name
    assert json.dumps(a.summary, sort_keys=True) == json.dumps(b.summary, sort_keys=True)


def _run_at_once(specs: dict) -> tuple[dict, list]:
    """``api.simulate`` of each spec on its own thread, all started at one barrier; (results, errors)."""
    barrier = threading.Barrier(len(specs))
    results: dict = {}
    errors: list = []

    def run(name):
        try:
            barrier.wait()
            results[name] = api.simulate(specs[name])
        except BaseException as exc:  # reported by the caller, not lost in the thread
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(name,), name=f"run-{name}") for name in specs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return results, errors


@needs_gcc
def test_two_runs_with_different_cores_and_keys_run_at_once(one_design):
    """A Python-core run with the test key and a C-core run with another key, first alone, then
    together on two threads (started at one barrier, twice over): each concurrent run equals its
    lone run exactly, and each thread built the core its own spec names. A key that leaked from one
    run into the other would change the other's trace (a key mismatch between its plant and
    firmware rejects every secured frame); the C core's trace equals the Python core's bit for bit,
    so which core each thread built is recorded at the registry (``register_core``)."""
    import sim.codegen.c_firmware as c_firmware
    from rt.core import Core
    from sim.loop.firmware_side import register_core

    built: list[tuple[str, str]] = []

    def recording(name, factory):
        def make(**kw):
            built.append((threading.current_thread().name, name))
            return factory(**kw)
        return make

    register_core("python", recording("python", Core))
    register_core("c", recording("c", c_firmware.CCore))
    try:
        _two_runs_at_once(one_design, built)
    finally:
        register_core("python", Core)
        register_core("c", c_firmware.CCore)


def _two_runs_at_once(one_design, built: list) -> None:
    specs = {"python": api.run_spec(pulse="ncap56", restraint="controlled", design=one_design),
             "c": api.run_spec(pulse="ncap56", restraint="controlled", design=one_design, controller="c",
                               key=OTHER_KEY)}
    assert specs["python"].key != specs["c"].key
    alone = {name: api.simulate(spec) for name, spec in specs.items()}
    assert alone["python"].summary["controller_impl"] == "python"
    assert alone["c"].summary["controller_impl"] == "c"
    assert alone["python"].summary["secoc_key"] == "TEST KEY (insecure)"
    assert alone["c"].summary["secoc_key"] == "key set"
    assert [name for _, name in built] == ["python", "c"]
    for _ in range(2):
        built.clear()
        together, errors = _run_at_once(specs)
        assert not errors, errors
        assert sorted(built) == [("run-c", "c"), ("run-python", "python")]
        for name in specs:
            _assert_identical(together[name], alone[name])


@pytest.mark.parametrize("kwargs, message", [
    ({"restraint": "passive", "feedback": "true"}, "--feedback applies to --restraint controlled only"),
    ({"restraint": "passive", "controller": "c"}, "--controller applies to --restraint controlled only"),
    ({"restraint": "controlled", "controller": "c", "feedback": "true"}, "--feedback true needs"),
    ({"restraint": "passive", "design": "design.json"}, "--design applies to --restraint controlled only"),
    ({"restraint": "passive", "actuator": "ideal"}, "--actuator applies to --restraint controlled only"),
    ({"restraint": "passive", "precrash": "off"}, "--precrash applies to --restraint controlled only"),
    ({"restraint": "passive", "design_per_pulse": True}, "--design-per-pulse applies to"),
    ({"restraint": "passive", "key": b"k" * 16}, "--key applies to --restraint controlled only"),
    ({"restraint": "controlled", "model": "linear"}, "runs on the nonlinear plant only"),
    ({"restraint": "controlled", "design": "x.json", "design_per_pulse": True}, "exclude each other"),
    ({"restraint": "controlled", "controller": "fortran"}, "controller 'fortran'"),
    ({"restraint": "controlled", "occupant": "child"}, "occupant 'child'"),
    ({"restraint": "controlled", "key": b"short"}, "SecOC key: 5 bytes"),
    ({"restraint": "controlled", "seed": -1}, "seed -1"),
    ({"restraint": "passive", "bus": "virtual"}, "runs the controlled belt"),
    ({"restraint": "passive", "faults": "drop:rate=0.5"}, "--faults applies to a SIL run"),
    ({"restraint": "controlled", "bus": "ipc", "key": OTHER_KEY}, "take the SecOC key as a file"),
    ({"restraint": "bogus"}, "bogus"),
])
def test_a_bad_input_is_one_line_before_any_work(kwargs, message, monkeypatch):
    """The builder refuses each bad input or combination with one line naming it, and makes no design
    and runs nothing on the way."""
    import sim.design.design_file as design_file
    import sim.loop.closed_loop as closed_loop

    monkeypatch.setattr(design_file, "make_design", lambda *a, **k: pytest.fail("a design was made"))
    monkeypatch.setattr(closed_loop, "run_closed_loop", lambda *a, **k: pytest.fail("a run started"))
    with pytest.raises(InputError) as err:
        api.run_spec(pulse="ncap56", **kwargs)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_sil_run_takes_a_pulse_object_only_if_its_name_gives_its_samples():
    """The node processes parse the pulse from its name: a parsed pulse passes, the same name on
    other samples (a pulse changed in code) is refused before any work."""
    from dataclasses import replace

    from sim.crash.pulses import parse_pulse

    pulse = parse_pulse("halfsine:dv_kph=40,duration_ms=80")
    spec = api.run_spec(pulse=pulse, restraint="controlled", bus="virtual")
    assert spec.pulse is pulse and spec.pulse_text == pulse.name
    with pytest.raises(InputError, match="nodes parse the pulse from its text") as err:
        api.run_spec(pulse=replace(pulse, a_mps2=0.5 * pulse.a_mps2), restraint="controlled",
                     bus="virtual")
    assert "\n" not in str(err.value)
    assert api.run_spec(pulse=replace(pulse, a_mps2=0.5 * pulse.a_mps2), restraint="controlled").bus is None


def test_the_spec_holds_parsed_inputs_and_room_for_more():
    """A spec holds the parsed pulse, restraint, pre-crash sensor and key (read once); the occupant
    and the plant implementation have their one value today."""
    from sim.crash.pulses import Pulse
    from sim.crash.restraint import Controlled

    spec = api.run_spec(pulse="ncap56", restraint="controlled", precrash="off", key=OTHER_KEY)
    assert isinstance(spec.pulse, Pulse) and isinstance(spec.restraint, Controlled)
    assert spec.precrash.text == "off" and spec.key == OTHER_KEY and spec.key_label == "key set"
    assert (spec.occupant, spec.plant_impl, spec.controller) == ("h3-50m", "python", "python")
    assert spec.design is None and spec.bus is None and spec.plant is spec.design_plant
    with pytest.raises(InputError, match="sil"):
        api.simulate(api.run_spec(pulse="ncap56", restraint="controlled", bus="virtual"))


def _readme_example() -> str:
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```python\n(.*?)```", text, re.S)
    assert block is not None, "README.md has no Python example"
    return block.group(1)


def test_the_readme_example_is_the_docstring_example_and_runs(one_design):
    """The README's Python example is the one of ``activebelt.api``'s docstring, and it runs as
    written: its lines print the CTI and a3ms of the same run made here, and the trace's end."""
    block = re.search(r"::\n\n((?:    .*\n|\n)+)", api.__doc__)
    assert block is not None
    code = "\n".join(line[4:] for line in block.group(1).splitlines()).strip() + "\n"
    assert code == _readme_example()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md example", "exec"), {})
    first, second = out.getvalue().splitlines()
    direct = api.simulate(api.run_spec(pulse="ncap56", restraint="controlled"))
    assert first == (f"CTI {direct.summary['cti']:.3f}, "
                     f"a3ms {direct.summary['chest_a3ms_g']:.1f} g")
    assert math.isfinite(direct.summary["cti"]) and 0 < direct.summary["cti"] < 2
    assert second.startswith(f"{direct.trace.time_s[-1]:.3f} s, peak belt force ")
