"""The 14-DOF design model: equilibrium, energy, integrator accuracy, passive plausibility."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rt.enums import TICK_S
from sim.common.constants import G0
from sim.crash.pulses import parse_pulse
from sim.crash.restraint import Passive
from sim.crash.simulate import open_loop_like, simulate
from sim.injury.metrics import trace_injury_summary
from sim.model.plant import IDX, MODE_FORCE, NX, DesignModel, Stepper


def test_equilibrium_is_static_and_carries_the_pretension(plant):
    eq = plant.equilibrium()
    assert eq.residual < 1e-9
    xd = plant.xdot(eq.x, eq.f_belt_n, 0.0)
    assert np.max(np.abs(xd)) < 1e-9
    assert plant.belt(eq.x)["tension_retractor_n"] == pytest.approx(plant.pretension_n, rel=1e-9)
    # the seated dummy is pressed into the cushion and leans on the seat back: contacts loaded
    assert eq.x[IDX["z_p"]] < 0


def test_rest_without_pulse_drifts_less_than_1e9_m(plant):
    eq = plant.equilibrium()
    n = 2000
    xs, _, fb = plant.run(eq.x, np.zeros(n + 1), dt_s=TICK_S, f_belt=np.full(n, eq.f_belt_n), mode=MODE_FORCE)
    drift = np.max(np.abs(xs[:, :14] - eq.x[:14]))
    assert drift < 1e-9, drift


def test_energy_is_conserved_without_damping_and_friction():
    m = DesignModel(damping=False, friction=False)
    eq = m.equilibrium()
    x0 = eq.x.copy()
    rng = np.random.default_rng(3)
    x0[:14] += rng.normal(0, 5e-3, 14)      # perturbed pose
    x0[14:] += rng.normal(0, 0.05, 14)      # and velocities
    e0 = sum(m.energy(x0))
    n = 2000
    # no inputs: the spool is free (f_belt = 0), the vehicle at rest; fine steps for 1e-6
    xs, _, _ = m.run(x0, np.zeros(n + 1), dt_s=TICK_S, f_belt=np.zeros(n), mode=MODE_FORCE, substeps=8)
    energies = np.array([sum(m.energy(x)) for x in xs[::50]])
    ke0 = m.energy(x0)[0]
    rel = np.max(np.abs(energies - e0)) / abs(e0)
    assert rel < 1e-6, rel
    assert ke0 > 1e-3  # the test moves something
    # and the motion is not trivially small: the bodies really move
    assert np.max(np.abs(xs[:, :14] - x0[:14])) > 1e-3


def test_damping_dissipates():
    # friction off: with the fixed slip direction the capstan model is not passive when webbing
    # slides the other way; the constant spool force is a potential F x_s
    m = DesignModel(friction=False)
    eq = m.equilibrium()
    x0 = eq.x.copy()
    x0[14 + IDX["s_st"]] = 0.5
    n = 500
    xs, _, _ = m.run(x0, np.zeros(n + 1), dt_s=TICK_S, f_belt=np.full(n, eq.f_belt_n), mode=MODE_FORCE)
    e = [sum(m.energy(x)) + eq.f_belt_n * x[IDX["x_s"]] for x in xs[::25]]
    assert all(b <= a + 1e-9 for a, b in zip(e, e[1:], strict=False))
    assert e[-1] < e[0] - 0.05  # and it does dissipate


def test_fixed_step_matches_solve_ivp_over_a_crash(plant):
    pulse = parse_pulse("ncap56")
    passive = simulate(pulse, Passive(), plant=plant)
    n = int(0.15 / pulse.dt_s)
    t = pulse.t_s[: n + 1]
    a = pulse.a_mps2[: n + 1]
    f = passive.f_belt_n[:n]
    eq = plant.equilibrium()
    xs, ach, _ = plant.run(eq.x, a, dt_s=pulse.dt_s, f_belt=f, mode=MODE_FORCE)

    def rhs(tt, x):
        k = min(int(tt / pulse.dt_s), n - 1)
        return plant.xdot(x, f[k], np.interp(tt, t, a))

    ref = solve_ivp(rhs, (0, t[-1]), eq.x, method="DOP853", t_eval=t[1:], rtol=1e-10, atol=1e-12,
                    max_step=pulse.dt_s / 2)
    assert ref.success
    a_ref = np.array([plant.chest_accel(x, plant.xdot(x, f[min(k + 1, n - 1)], a[k + 1]), a[k + 1])
                      for k, x in enumerate(ref.y.T)])
    rms = np.sqrt(np.mean((ach - a_ref) ** 2))
    assert rms < 1.0, rms
    assert np.max(np.abs(xs[:, IDX["x_s"]] - ref.y[IDX["x_s"]])) < 1e-4


def test_stepper_matches_batch_run(plant):
    pulse = parse_pulse("ncap56")
    st = Stepper(plant)
    eq = plant.equilibrium()
    n = 300
    f = np.linspace(eq.f_belt_n, 3000.0, n)
    xs, _, _ = plant.run(eq.x, pulse.a_mps2[: n + 1], dt_s=TICK_S, f_belt=f, mode=MODE_FORCE)
    for k in range(n):
        st.step(k * TICK_S, MODE_FORCE, f[k], pulse.a_mps2[k], pulse.a_mps2[k + 1])
    np.testing.assert_array_equal(st.x, xs[-1])
    assert st.x.shape == (NX,)


@pytest.fixture(scope="module")
def passive_ncap(plant):
    return simulate(parse_pulse("ncap56"), Passive(load_limit_n=4000.0), plant=plant)


def test_passive_ncap56_is_plausible_for_a_belted_hybrid_iii(passive_ncap):
    tr = passive_ncap
    s = trace_injury_summary(tr)
    assert 30 <= s["peak_chest_accel_g"] <= 60, s
    assert 20 <= s["chest_deflection_max_mm"] <= 60, s
    assert s["chest_excursion_max_m"] < 0.35, s
    assert s["belt_force_max_n"] == pytest.approx(4000.0, rel=1e-6)  # the limiter is reached


def test_load_limiter_pays_out_and_never_rewinds(passive_ncap):
    xb = passive_ncap.x_belt_m
    assert xb.max() > 0.02
    f = passive_ncap.f_belt_n
    assert f.max() <= 4000.0 + 1e-9 and f.min() >= 0.0


def test_pretensioner_pulls_webbing_in(plant):
    pulse = parse_pulse("ncap56")
    tr = simulate(pulse, Passive(load_limit_n=4000.0, pretensioner_m=0.08), plant=plant)
    k = int(0.02 / pulse.dt_s)
    assert tr.x_belt_m[k] < -0.01  # webbing retracted by the pretensioner at 20 ms
    base = simulate(pulse, Passive(load_limit_n=4000.0), plant=plant)
    # without webbing slack in the model it stalls early, but couples the chest sooner
    k30 = int(0.03 / pulse.dt_s)
    assert tr.chest_excursion_m[k30] < base.chest_excursion_m[k30] - 0.005


def test_a_chest_is_negative_in_a_frontal_crash(passive_ncap):
    assert passive_ncap.a_chest_mps2.min() < -20 * G0
    assert passive_ncap.chest_excursion_m.max() > 0.05  # the chest moves forward


def test_open_loop_replay_reproduces_the_passive_run(plant, passive_ncap):
    pulse = parse_pulse("ncap56")
    rep = simulate(pulse, open_loop_like(passive_ncap), plant=plant)
    err = np.sqrt(np.mean((rep.a_chest_mps2 - passive_ncap.a_chest_mps2) ** 2))
    assert err < 10.0


def test_generated_equations_are_current(tmp_path):
    from sim.model import derive

    out = tmp_path / "eom.c"
    derive.main([str(out)])
    committed = (derive.OUT_DIR / "eom.c").read_text()
    assert out.read_text() == committed, "run 'python -m sim.model.derive' and commit sim/_generated/eom.c"
    assert derive.source_hash() in committed.splitlines()[3]
