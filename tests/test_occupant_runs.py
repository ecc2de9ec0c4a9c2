"""``--occupant`` reaches every run: the plant that runs, the injury references of its summary, the
design made for it, the bound's space and deflection limit, the campaign factor and the plant nodes."""

from __future__ import annotations

import json

import pytest

from activebelt.__main__ import main
from activebelt.api import OCCUPANTS, run_spec, simulate
from sim.design.settings import occupant_settings
from sim.injury.metrics import cti
from sim.model.occupants import DEFAULT_OCCUPANT, occupant
from sim.model.plant import occupant_model


def test_the_default_occupant_is_the_50th_male_and_its_settings_are_the_defaults():
    from sim.design.settings import DesignSettings

    assert OCCUPANTS[0] == DEFAULT_OCCUPANT == "h3-50m" and set(OCCUPANTS) == {"h3-05f", "h3-50m", "h3-95m"}
    # the 50th's space and design limit are the settings' own defaults: its designs are unchanged
    assert occupant_settings(occupant("h3-50m")) == DesignSettings()
    small = occupant_settings(occupant("h3-05f"), f_cap_n=3000.0, f_fallback_n=3000.0)
    assert (small.s0_m, small.deflection_limit_m, small.f_cap_n) == (
        occupant("h3-05f").space_m, occupant("h3-05f").deflection_design_m, 3000.0)


def test_a_per_pulse_design_keeps_the_plain_observer_that_the_one_design_may_not():
    """The 95th male's one design has the pay-out bias state; his per-pulse (clairvoyant) designs,
    tracked by the PI controller on whose loop it makes things worse, keep the class default; every
    other setting is the same either way, and the 50th's are the defaults both ways."""
    from dataclasses import replace

    from sim.design.observer import NoiseModel
    from sim.design.settings import DesignSettings

    large = occupant("h3-95m")
    one, per_pulse = occupant_settings(large), occupant_settings(large, per_pulse=True)
    assert one.noise.sigma_bias_m > 0 and per_pulse.noise == NoiseModel() == DesignSettings().noise
    assert replace(one, noise=NoiseModel()) == per_pulse
    assert occupant_settings(occupant("h3-50m"), per_pulse=True) == DesignSettings()
    # an explicit noise model wins for either
    given = NoiseModel(sigma_bias_m=3e-4)
    assert occupant_settings(large, per_pulse=True, noise=given).noise == given


@pytest.mark.parametrize("name", ["h3-05f", "h3-95m"])
def test_a_passive_run_seats_the_occupant_and_its_summary_uses_its_references(name):
    spec = run_spec(pulse="ncap56", occupant=name)
    assert spec.plant.occupant.name == name and spec.occupant == name
    s = simulate(spec).summary
    occ = occupant(name)
    assert s["occupant"] == name and s["occupant_space_m"] == occ.space_m
    assert s["occupant_deflection_design_mm"] == pytest.approx(occ.deflection_design_m * 1e3)
    # the CTI is the occupant's: its intercepts, not the 50th's
    assert s["cti"] == pytest.approx(cti(s["chest_a3ms_g"], s["chest_deflection_max_mm"] * 1e-3,
                                         occ.intercepts), rel=1e-12)
    assert s["cti"] != pytest.approx(cti(s["chest_a3ms_g"], s["chest_deflection_max_mm"] * 1e-3), rel=1e-6)


def test_plant_changes_vary_the_occupant_not_the_50th():
    spec = run_spec(pulse="ncap56", occupant="h3-05f", plant_params=["head_mass_kg=x1.1"])
    base = occupant_model("h3-05f").params["head_mass_kg"]
    assert spec.plant.params["head_mass_kg"] == pytest.approx(1.1 * base)
    assert spec.plant.occupant.name == "h3-05f" and spec.design_plant.occupant.name == "h3-05f"


def test_an_unknown_occupant_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "o"
    with pytest.raises(SystemExit) as exc:  # argparse's choice check: its exit, one line
        main(["simulate", "--pulse", "ncap56", "--occupant", "h3-10y", "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("activebelt: error:") and err.count("\n") == 1 and "h3-05f" in err
    assert not out.exists()


def test_the_bound_takes_the_occupants_space_and_deflection_limit_unless_given(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bound", "--pulse", "hv48", "--occupant", "h3-05f", "--objective", "cti", "--max-evals", "2",
                 "--warm", "passive", "--quiet", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    occ = occupant("h3-05f")
    assert s["occupant"] == "h3-05f" and s["s0_m"] == occ.space_m
    assert s["deflection_max_m"] == occ.deflection_design_m
    out2 = tmp_path / "b2"
    assert main(["bound", "--pulse", "hv48", "--occupant", "h3-05f", "--objective", "cti", "--max-evals", "2",
                 "--warm", "passive", "--s0", "0.15", "--deflection-max-m", "0.03", "--quiet",
                 "--out", str(out2)]) == 0
    s2 = json.loads((out2 / "summary.json").read_text())
    assert (s2["s0_m"], s2["deflection_max_m"]) == (0.15, 0.03)
    capsys.readouterr()


def test_the_one_design_is_made_for_the_occupant():
    from sim.design.design_file import make_design

    plant = occupant_model("h3-95m")
    d = make_design(None, plant=plant)
    occ = plant.occupant
    assert d["meta"]["settings"]["s0_m"] == occ.space_m
    assert d["thorax"]["deflection_limit_m"] == occ.deflection_design_m
    assert d["meta"]["plant_sha256"] == plant.params.sha256
    # a design made for one occupant is refused for another's plant
    from rt.errors import InputError
    from sim.design.json_file import check_design

    with pytest.raises(InputError):
        check_design(d, plant=occupant_model("h3-50m"), name="design")


def test_sil_plant_nodes_seat_the_occupant(tmp_path):
    """The plant node process gets --occupant; the in-process SIL runs the occupant's model."""
    from hil.runner import SilRun

    run = SilRun("ncap56", design={}, occupant="h3-95m")
    assert run.occupant == "h3-95m"
    import argparse

    from hil.node_process import add_node_arguments

    ap = argparse.ArgumentParser()
    add_node_arguments(ap, plant=True)
    a = ap.parse_args(["--bus", "ipc:x", "--design", "d.json", "--out", "o", "--occupant", "h3-05f"])
    assert a.occupant == "h3-05f"
