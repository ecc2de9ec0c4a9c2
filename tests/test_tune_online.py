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
from sim.model.occupants import body_mass_changes, occupant_params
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
def test_a_bad_mass_is_refused_in_one_line_before_any_run(mass, why):
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "tune_online.py"), "--mass", mass],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"tune_online: error: --mass {mass}: {why}"), proc.stderr


def test_the_ranking_sums_each_part_over_the_masses():
    a = OnlineScore(1.25, 0.9, 0.035, 2, 3, ())
    b = OnlineScore(0.5, 0.5, 0.0, 0, 5, ())
    assert ranking_key([a, b]) == (-8, 2, 1.75)  # binary fractions: the sum is exact
    assert ranking_key([b]) == b.key
    with pytest.raises(ValueError):
        ranking_key([])


def test_several_masses_rank_on_each_masss_runs(monkeypatch, capsys):
    # two training pulses keep it short; the ranking's cells must be the settings' scores at each
    # mass, on the occupant made that much heavier, with the design made for the nominal model
    pulses = TRAINING_PULSES[:2]
    monkeypatch.setattr(tune_online, "TRAINING_PULSES", pulses)
    grid = '{"s_plan_fraction": [1.15]}'
    assert tune_online.main(["--occupant", "h3-50m", "--mass", "1,1.1", "--grid", grid]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("| ") and "s_plan_fraction" in line)
    plant = occupant_model("h3-50m")
    ps = [parse_pulse(p) for p in pulses]
    settings = occupant_settings(plant.occupant, s_plan_fraction=1.15)
    scores = []
    for m in (1.0, 1.1):
        runs = plant if m == 1.0 else varied_plant(body_mass_changes(m), occupant_params("h3-50m"))[0]
        scores.append(online_score(settings, plant, ps, baseline_summaries(ps, runs), run_plant=runs))
    assert scores[0].summaries != scores[1].summaries  # the heavier occupant's runs are other runs
    met, over, score = ranking_key(scores)
    cells = [f"{r.goals_met}, {r.pulses_over_space}, "
             f"{sum(s['cti'] for s in r.summaries) / len(r.summaries):.3f}" for r in scores]
    assert row == (f"| {-met} | {over} | {score:.3f} | {{\"s_plan_fraction\": 1.15}} | "
                   + " | ".join(cells) + " |")
