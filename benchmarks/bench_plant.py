"""Plant speed: one 100 us step of the nonlinear design model, and a whole 0.2 s crash.

Targets (issue "Design model"): step median <= 30 us (so the plant node runs >= 3x faster than real
time), a 0.2 s crash simulation <= 0.1 s wall. Peer: scipy solve_ivp (DOP853, rtol 1e-8) on the same
model and inputs.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

from sim.model.plant import MODE_FORCE, MODE_LOCKED, DesignModel, Stepper
from sim.pulses import parse_pulse
from sim.restraint import Passive
from sim.simulate import simulate


def main() -> int:
    plant = DesignModel()
    pulse = parse_pulse("ncap56")
    a = pulse.a_mps2
    st = Stepper(plant)
    n = 20_000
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
    for _ in range(5):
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
    solve_ivp(rhs, (0, 0.2), eq.x, method="DOP853", rtol=1e-8, atol=1e-10, max_step=1e-4)
    ivp = time.perf_counter() - t0
    t0 = time.perf_counter()
    plant.run(eq.x, a[:2001], dt_s=1e-4, f_belt=f[:2000], mode=MODE_FORCE)
    fixed = time.perf_counter() - t0
    print(f"{'what':44s} {'figure':>12s} {'target':>10s}")
    print(f"{'plant step (Stepper.step, 2 RK4 sub-steps)':44s} {step_med:10.2f} us {'<= 30 us':>10s}")
    print(f"{'  faster than real time by':44s} {100.0 / step_med:11.1f}x {'>= 3x':>10s}")
    print(f"{'0.2 s crash, simulate(passive)':44s} {crash * 1e3:10.1f} ms {'<= 100 ms':>10s}")
    print(f"{'0.2 s crash, fixed-step C run (open loop)':44s} {fixed * 1e3:10.1f} ms")
    print(f"{'0.2 s crash, solve_ivp DOP853 rtol 1e-8':44s} {ivp * 1e3:10.1f} ms")
    print(f"{'  ratio solve_ivp / fixed-step':44s} {ivp / fixed:11.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
