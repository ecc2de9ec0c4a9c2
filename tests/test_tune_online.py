"""benchmarks/tune_online.py: the one design's on-line settings ranked over the training pulses, at one
mass of the occupant or at several (``--mass 0.9,1,1.1``, each setting's counts summed over them:
``sim.design.tuning.ranking_key``), and its refusals of bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sim.crash.pulses import parse_pulse
from sim.design.settings import TRAINING_PULSES, occupant_settings
from sim.design.tuning import OnlineScore, baseline_summaries, online_score, ranking_key
from sim.model.occupants import body_mass_changes, body_mass_kg, occupant_params
from sim.model.plant import occupant_model
from sim.model.variation import varied_plant

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import tune_online  # noqa: E402


@pytest.mark.parametrize("mass, why", [("0", "0 is not a finite factor > 0"),
                                       ("1,-1", "-1 is not a finite factor > 0"),
                                       ("nan", "nan is not a finite factor > 0"),
                                       ("1,x", "'x' is not a number"),
                                       ("1,", "'' is not a number"),
                                       ("1,1.0", "1.0 is given twice")])
def test_a_bad_mass_is_refused_in_one_line_before_any_run(mass, why, monkeypatch, capsys):
    def never(*a, **k):
        raise AssertionError("a run was made")

    monkeypatch.setattr(tune_online, "baseline_summaries", never)
    assert tune_online.main(["--mass", mass]) == 2
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert out == "" and len(lines) == 1 and lines[0].startswith(f"tune_online: error: --mass {mass}: {why}")


def test_a_grid_point_the_settings_refuse_stops_before_any_run(monkeypatch, capsys):
    def never(*a, **k):
        raise AssertionError("a run was made")

    monkeypatch.setattr(tune_online, "baseline_summaries", never)
    # a cap below the SAFE level: the second point, so the check covers every point, not the first
    grid = '{"f_cap_n": [4000, 2000]}'
    assert tune_online.main(["--grid", grid]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        'tune_online: error: grid point {"f_cap_n": 2000}: design f_cap_n 2000'), lines


def test_the_script_runs_in_a_subprocess_and_refuses_bad_input_with_exit_2():
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "tune_online.py"), "--mass", "0"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip() == "tune_online: error: --mass 0: 0 is not a finite factor > 0"


def test_the_ranking_sums_each_part_over_the_masses():
    a = OnlineScore(1.25, 0.9, 0.035, 2, 3, ())
    b = OnlineScore(0.5, 0.5, 0.0, 0, 5, ())
    assert ranking_key([a, b]) == (-8, 2, 1.75)  # binary fractions: the sum is exact
    assert ranking_key([b]) == b.key
    with pytest.raises(ValueError):
        ranking_key([])


def test_several_masses_rank_on_each_masss_runs(monkeypatch, capsys):
    # one training pulse keeps it short. Each row's cells must be the setting's scores at each mass,
    # on the occupant made that much heavier (the plant the loops ran, here the 1.1 one's mass), with
    # the one design made for the nominal model, and the rows in the order of their summed keys
    pulses = TRAINING_PULSES[:1]
    monkeypatch.setattr(tune_online, "TRAINING_PULSES", pulses)
    calls = []

    def spy(settings, plant, ps, base, *, run_plant, design):
        r = online_score(settings, plant, ps, base, run_plant=run_plant, design=design)
        calls.append((settings.s_plan_fraction, body_mass_kg(run_plant.params), design["hash"], r))
        return r

    monkeypatch.setattr(tune_online, "online_score", spy)
    grid = '{"s_plan_fraction": [1.0, 1.15]}'
    assert tune_online.main(["--occupant", "h3-50m", "--mass", "1,1.1", "--grid", grid]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and "s_plan_fraction" in line]
    nominal = occupant_model("h3-50m")
    heavy = varied_plant(body_mass_changes(1.1), occupant_params("h3-50m"))[0]
    m1, m11 = body_mass_kg(nominal.params), body_mass_kg(heavy.params)
    assert m11 / m1 == pytest.approx(1.1, rel=1e-12)  # every body times 1.1: the sum too (rounding)
    assert [(f, m) for f, m, _, _ in calls] == [(1.0, m1), (1.0, m11), (1.15, m1), (1.15, m11)]
    assert calls[0][2] == calls[1][2] != calls[2][2] == calls[3][2]  # one design per setting
    expect = []
    for frac, scores in ((1.0, [c[3] for c in calls[:2]]), (1.15, [c[3] for c in calls[2:]])):
        assert scores[0].summaries != scores[1].summaries  # the heavier occupant's runs are other runs
        met, over, score = ranking_key(scores)
        cells = [f"{r.goals_met}, {r.pulses_over_space}, "
                 f"{sum(s['cti'] for s in r.summaries) / len(r.summaries):.3f}" for r in scores]
        expect.append(((met, over, score), f"| {-met} | {over} | {score:.3f} | "
                       f"{{\"s_plan_fraction\": {frac}}} | " + " | ".join(cells) + " |"))
    assert expect[0][0] != expect[1][0]  # the two settings rank apart, so the order is tested
    assert rows == [row for _, row in sorted(expect)]
    # and each score is the one the plain call gives (the design passed in is the one it would make)
    assert online_score(occupant_settings(nominal.occupant, s_plan_fraction=1.15), nominal,
                        [parse_pulse(p) for p in pulses], baseline_summaries([parse_pulse(p) for p in pulses],
                                                                             heavy),
                        run_plant=heavy).summaries == calls[3][3].summaries
