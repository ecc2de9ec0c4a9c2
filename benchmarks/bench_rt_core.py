"""Step-time measurement of rt.core on the 28-state synthetic design (prints, no assertions)."""
import gc, sys, time
sys.path.insert(0, "/work/main/tests"); sys.path.insert(0, "/work/main")
import numpy as np
from test_rt_core import Rig, make_design
from rt.config import load_design
from rt.observer import Observer
from rt.controller import Controller
from rt.timing import summarize

des = load_design(make_design(14))
obs, ctrl = Observer(des), Controller(des)
obs.reset(200.0); ctrl.reset(200.0)
N = 100_000
t = np.zeros(N, np.int64); pc = time.perf_counter_ns
gc.disable()
for k in range(N):
    t0 = pc()
    obs.step(k % 2 == 0, 0.001, 500.0, -200.0)
    ctrl.step(k % 1400, obs.a_chest_mps2)
    t[k] = pc() - t0
s = summarize(t[1000:]); print(f"observer+controller nx=28: median {s['median_ns']/1e3:.2f} us  p99 {s['p99_ns']/1e3:.2f}  p99.9 {s['p999_ns']/1e3:.2f}  max {s['max_ns']/1e3:.1f}")
t2 = np.zeros(N, np.int64)
for k in range(N):
    t0 = pc(); obs.step(False, 0.0, 500.0, -200.0); t2[k] = pc() - t0
s = summarize(t2[1000:]); print(f"observer predict-only: median {s['median_ns']/1e3:.2f} us")

# full core step: one BeltEncoder decode per 2 ticks (+CrashSensor/ActuatorStatus per 10), ActuatorCmd encode per 2
r = Rig(des); r.core.activate(0); r.core.trigger(0); r.a_veh = -300.0
r.step(2000)
r.core.timer.reset()
r.step(N)
s_all = r.core.timer.samples()
ticks = np.arange(r.tick - len(s_all), r.tick)
for name, sel in (("all ticks", np.ones(len(s_all), bool)), ("ticks with 1 decode + 1 encode (k%10 in 2,4,6,8)", np.isin(ticks % 10, [2, 4, 6, 8])),
                  ("ticks with no rx, no tx (odd, not 5)", (ticks % 2 == 1) & (ticks % 10 != 5))):
    s = summarize(s_all[sel]); print(f"Core.step {name}: n={s['n']} median {s['median_ns']/1e3:.2f} us  p99 {s['p99_ns']/1e3:.2f}  p99.9 {s['p999_ns']/1e3:.2f}  max {s['max_ns']/1e3:.1f}")
print("overruns (>50 us):", r.core.overruns, "state", r.core.state)
