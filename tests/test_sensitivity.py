"""``activebelt sensitivity``: open-loop runs against the nominal one, one-at-a-time and Sobol, through the
real command line on a local dask cluster."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from sim.crash.trace import read_trace_csv

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "ACTIVEBELT_CODE_VERSION": "test-sensitivity"}  # see tests/test_campaign.py

SPEC = """
[sensitivity]
pulse = "halfsine:dv_kph=30,duration_ms=40"
force = "passive:load_limit_kn=4,pretensioner_mm=100"
methods = {methods}
samples = 2
bounds = {{ e_belt_inf_mm = 0.5 }}
[factors]
rib_k_npm = ["x1.0", "x1.5"]
clavicle_k_npm = {{ min = "x0.8", max = "x1.25", levels = 2 }}
"""


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "activebelt", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
        env=ENV,
    )


def test_one_at_a_time_criteria_are_the_error_signals_norms(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.format(methods='["oat"]'))
    out = tmp_path / "out"
    r = cli("sensitivity", spec, "--out", out, "--workers", "1")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "sensitivity.json").read_text())
    assert s["bounds"] == {
        "e_chest_inf_mps2": 20.0,
        "e_chest_rmse_mps2": 10.0,
        "e_belt_inf_mm": 0.5,
        "e_belt_rmse_mm": 5.0,
    }
    assert [(o["factor"], o["level"]) for o in s["oat"]] == [
        ("rib_k_npm", "x1"),
        ("rib_k_npm", "x1.5"),
        ("clavicle_k_npm", "x0.8"),
        ("clavicle_k_npm", "x1.25"),
    ]
    nominal = read_trace_csv(out / "runs" / s["nominal_key"] / "trace.csv")
    # the nominal run replays force.csv, the belt force of a run with the passive belt
    nominal_summary = json.loads((out / "runs" / s["nominal_key"] / "summary.json").read_text())
    assert nominal_summary["restraint"] == f"open-loop:{out / 'force.csv'}"
    force = np.loadtxt(out / "force.csv", delimiter=",", skiprows=1)
    assert force.shape == (len(nominal["time_s"]), 2) and 0 < force[:, 1].max() <= 4000.0 + 1e-6
    same = s["oat"][0]  # x1.0 is the nominal plant: no error at all
    assert all(v == 0.0 for v in same["criteria"].values()) and same["within_bounds"]
    for o in s["oat"][1:]:
        run = read_trace_csv(out / "runs" / o["key"] / "trace.csv")
        e_chest = run["a_chest_mps2"] - nominal["a_chest_mps2"]
        e_belt = (run["x_belt_m"] - nominal["x_belt_m"]) * 1e3
        c = o["criteria"]
        assert c["e_chest_inf_mps2"] == np.max(np.abs(e_chest)) > 0
        assert np.isclose(c["e_chest_rmse_mps2"], np.sqrt(np.mean(e_chest**2)))
        assert np.isclose(c["e_belt_rmse_mm"], np.sqrt(np.mean(e_belt**2)))
        assert o["within_bounds"] == (
            c["e_belt_inf_mm"] <= 0.5
            and c["e_chest_inf_mps2"] <= 20
            and c["e_chest_rmse_mps2"] <= 10
            and c["e_belt_rmse_mm"] <= 5
        )
    table = (out / "table.md").read_text()
    assert "| rib_k_npm | 2 |" in table and "| clavicle_k_npm | x0.8 |" in table
    assert (out / "fig6.png").stat().st_size > 0
    # a rerun finds every run stored
    r = cli("sensitivity", spec, "--out", out, "--workers", "1")
    assert r.returncode == 0 and json.loads((out / "campaign.json").read_text())["counts"]["run_now"] == 0


def test_sobol_indices_of_each_criterion(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.format(methods='["sobol"]'))
    out = tmp_path / "out"
    r = cli("sensitivity", spec, "--out", out, "--workers", "2")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "sensitivity.json").read_text())
    assert s["counts"]["cases"] == 2 * (2 + 2)  # Saltelli: N (D + 2)
    assert set(s["sobol"]) == {"e_chest_inf_mps2", "e_chest_rmse_mps2", "e_belt_inf_mm", "e_belt_rmse_mm"}
    for idx in s["sobol"].values():
        assert set(idx) == {"rib_k_npm", "clavicle_k_npm"}
        assert all(np.isfinite(v["S1"]) and np.isfinite(v["ST"]) for v in idx.values())


def test_a_bad_sensitivity_spec_is_one_line_and_exit_2(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[sensitivity]\npulse = "fw50"\nforce = "passive"\n[factors]\nrib_k_npm = "x1.2"\n')
    r = cli("sensitivity", spec, "--out", tmp_path / "out", "--workers", "1")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "factor 'rib_k_npm' has one value" in r.stderr
