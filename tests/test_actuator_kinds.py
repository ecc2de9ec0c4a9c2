"""Actuator kinds: the spec parser, the TOML defaults, the design round trip and the envelope math."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from rt.errors import InputError
from sim.devices.actuator import EnvelopeActuator
from sim.devices.actuator_kinds import (
    DEFAULT_CONTROLLED,
    KINDS,
    PARAMS_FILE,
    ActuatorSpec,
    default_spec,
    parse_actuator,
)


def test_defaults_are_the_toml_values():
    raw = tomllib.loads(PARAMS_FILE.read_text())
    for kind in KINDS:
        spec = default_spec(kind)
        for name, entry in raw[kind].items():
            assert getattr(spec, name) == entry["value"], (kind, name)
            assert entry["unit"] and entry["source"]
    assert DEFAULT_CONTROLLED == "electric"
    assert default_spec("semi-active").p_max_w is None and default_spec("ideal").pyro_stroke_m is None


@pytest.mark.parametrize("text, field, value", [
    ("electric:p_max_kw=2", "p_max_w", 2000.0),
    ("electric:v_max_mps=1.5,f_max_kn=6", "v_max_mps", 1.5),
    ("semi-active:f_min_kn=1", "f_min_n", 1000.0),
    ("semi-active:pyro_time_ms=15", "pyro_time_s", 0.015),
    ("semi-active:pyro_stroke_mm=80", "pyro_stroke_m", 0.08),
    ("ideal:f_max_kn=10", "f_max_n", 10000.0),
])
def test_parse_in_user_units(text, field, value):
    spec = parse_actuator(text)
    assert getattr(spec, field) == pytest.approx(value, rel=1e-12)
    kind, _, keys = spec.label.partition(":")
    assert kind == spec.kind and set(keys.split(",")) == set(text.split(":")[1].split(","))
    assert parse_actuator(spec.label) == spec  # the label is a spec that gives the same device


def test_label_of_a_default_is_the_kind_and_the_limit_is_allowed():
    assert parse_actuator("electric").label == "electric"
    assert parse_actuator("electric:p_max_kw=3,v_max_mps=2").label == "electric"
    stroke = parse_actuator("semi-active:pyro_stroke_mm=100").pyro_stroke_m
    assert stroke == default_spec("semi-active").pyro_stroke_m


@pytest.mark.parametrize("kind", KINDS)
def test_design_round_trip(kind):
    spec = parse_actuator(kind)
    d = spec.to_design()
    assert d["kind"] == kind and all(isinstance(v, float) for k, v in d.items() if k != "kind")
    assert ActuatorSpec.from_design({**d, "delay_ticks": 0}) == spec
    with pytest.raises(InputError, match="p_max_w"):
        ActuatorSpec.from_design({**d, "p_max_w": 1.0} if kind != "electric" else
                                 {k: v for k, v in d.items() if k != "p_max_w"})


BAD = [
    ("", "empty actuator spec"),
    ("hydraulic", "unknown kind 'hydraulic'"),
    ("electric:f_min_kn=1", "unknown key 'f_min_kn' for electric"),
    ("semi-active:p_max_kw=1", "unknown key 'p_max_kw' for semi-active"),
    ("electric:p_max_kw=2,p_max_kw=2", "p_max_kw given twice"),
    ("electric:p_max_kw", "p_max_kw needs a value"),
    ("electric:p_max_kw=abc", "is not a number"),
    ("electric:p_max_kw=nan", "finite number > 0"),
    ("electric:v_max_mps=inf", "finite number > 0"),
    ("electric:p_max_kw=0", "finite number > 0"),
    ("electric:f_max_kn=-1", "finite number > 0"),
    ("electric:p_max_kw=3.5", "above the electric limit 3"),
    ("electric:v_max_mps=2.5", "above the electric limit 2"),
    ("semi-active:f_max_kn=9", "above the semi-active limit 8"),
    ("semi-active:pyro_stroke_mm=120", "above the semi-active limit 100"),
    ("semi-active:pyro_time_ms=5", "below the semi-active limit 10"),
    ("semi-active:f_min_kn=0.2", "below the semi-active limit 0.5"),
    ("semi-active:f_min_kn=8", "must be below f_max_n"),
    ("ideal:f_max_kn=20", "above the ideal limit 16"),
]


@pytest.mark.parametrize("text, msg", BAD)
def test_bad_specs_one_line(text, msg):
    with pytest.raises(InputError) as e:
        parse_actuator(text)
    assert msg in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("args", [
    ["simulate", "--pulse", "ncap56", "--restraint", "controlled", "--actuator", "electric:p_max_kw=nan"],
    ["simulate", "--pulse", "ncap56", "--restraint", "controlled", "--actuator", "rocket"],
    ["simulate", "--pulse", "ncap56", "--restraint", "passive", "--actuator", "electric"],
    ["design", "--pulse", "ncap56", "--actuator", "semi-active:f_max_kn=0"],
    ["sil", "--pulse", "ncap56", "--bus", "virtual", "--actuator", "electric:v_max_mps=-2"],
])
def test_bad_actuator_through_the_cli(args, tmp_path):
    r = subprocess.run([sys.executable, "-m", "activebelt", *args, "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("activebelt: error: ") and "actuator" in lines[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", ["electric", "electric:p_max_kw=1.5,v_max_mps=1.2,f_max_kn=5"])
def test_reel_in_envelope_closed_form(kind):
    """At a constant reel-in speed v the motor gives F = min(f_max, P_max / v) below v_max and 0 at
    or above it; holding and paying out, f_max. The plant's actuator and the spec agree."""
    spec = parse_actuator(kind)
    act = EnvelopeActuator(spec, f0_n=50.0, f_start_n=50.0)
    for v_in in np.linspace(0.01, 3.0, 300):
        want = min(spec.f_max_n, spec.p_max_w / v_in) if v_in < spec.v_max_mps else 0.0
        assert spec.force_max_n(-v_in) == pytest.approx(want, rel=1e-12, abs=0.0)
        assert act.force_max_n(-v_in) == pytest.approx(want, rel=1e-12, abs=0.0)
        assert want * v_in <= spec.p_max_w * (1 + 1e-12)
    for v_out in (0.0, 0.5, 5.0):
        assert spec.force_max_n(v_out) == act.force_max_n(v_out) == spec.f_max_n


def test_brake_cannot_pull_and_ideal_can():
    brake, ideal = default_spec("semi-active"), default_spec("ideal")
    assert brake.force_max_n(-0.1) == 0.0 and brake.force_max_n(0.1) == brake.f_max_n
    assert ideal.force_max_n(-20.0) == ideal.f_max_n
    assert math.isclose(default_spec("electric").force_max_n(-1.0), 3000.0)
