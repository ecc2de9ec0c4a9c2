"""Plant speed: one 100 us step of the nonlinear design model, and a whole 0.2 s crash.

Targets (issue "Design model"): step median <= 30 us (so the plant node runs >= 3x faster than real
time), a 0.2 s crash simulation <= 0.1 s wall. Peer: scipy solve_ivp (DOP853, rtol 1e-8) on the same
model and inputs.

``--quick``: 2,000 steps, one crash run, and the peers (solve_ivp, the fixed-step run) over the first
10 ms only, for the test that keeps the script from going stale (its figures are then a smoke run, not
a measurement).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp

from sim.crash.pulses import parse_pulse
from sim.crash.restraint import Passive
from sim.crash.simulate import simulate
from sim.model.plant import MODE_FORCE, MODE_LOCKED, DesignModel, Stepper


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="2,000 steps, one crash run, peers over 10 ms (a smoke run, not a measurement)")
    quick = ap.parse_args(argv).quick
    n, n_runs, t_peer = (2_000, 1, 0.01) if quick else (20_000, 5, 0.2)
    n_peer = round(t_peer / 1e-4)
    plant = DesignModel()
    pulse = parse_pulse("ncap56")
    a = pulse.a_mps2
    st = Stepper(plant)
    times = np.empty(n)
    pc = time.perf_counter_ns
    for k in range(n):
        kk = k % 1500
        t0 = pc()
        st.step(kk * 1e-4, MODE_LOCKED, 0.0, a[kk], a[kk + 1])
        times[k] = pc() - t0
        if kk == 1499:
            st.x[:] = plant.equilibrium().x
            st.rs[0] = st.x[13]
    step_med = np.median(times) / 1e3
    runs = []
    for _ in range(n_runs):
        t0 = time.perf_counter()
        tr = simulate(pulse, Passive(), plant=plant)
        runs.append(time.perf_counter() - t0)
    crash = min(runs)
    # peer: the same crash (its belt force replayed) through solve_ivp
    f = tr.f_belt_n
    t = pulse.t_s
    eq = plant.equilibrium()

    def rhs(tt, x):
        return plant.xdot(x, f[min(int(tt / 1e-4), len(f) - 1)], np.interp(tt, t, a))

    t0 = time.perf_counter()
    solve_ivp(rhs, (0, t_peer), eq.x, method="DOP853", rtol=1e-8, atol=1e-10, max_step=1e-4)
    ivp = time.perf_counter() - t0
    t0 = time.perf_counter()
    plant.run(eq.x, a[:n_peer + 1], dt_s=1e-4, f_belt=f[:n_peer], mode=MODE_FORCE)
    fixed = time.perf_counter() - t0
    print(f"{'what':44s} {'figure':>12s} {'target':>10s}")
    print(f"{'plant step (Stepper.step, 2 RK4 sub-steps)':44s} {step_med:10.2f} us {'<= 30 us':>10s}")
    print(f"{'  faster than real time by':44s} {100.0 / step_med:11.1f}x {'>= 3x':>10s}")
    print(f"{'0.2 s crash, simulate(passive)':44s} {crash * 1e3:10.1f} ms {'<= 100 ms':>10s}")
    print(f"{f'{t_peer:g} s crash, fixed-step C run (open loop)':44s} {fixed * 1e3:10.1f} ms")
    print(f"{f'{t_peer:g} s crash, solve_ivp DOP853 rtol 1e-8':44s} {ivp * 1e3:10.1f} ms")
    print(f"{'  ratio solve_ivp / fixed-step':44s} {ivp / fixed:11.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
