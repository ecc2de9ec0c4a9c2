"""Tests of the code generators (sim/codegen/c_tables.py, py_tables.py, cli.py) and of the float32 error
analysis (sim/codegen/float32_error.py).

The generated C is compiled with the real gcc at ``-std=c99 -Wall -Wextra -Werror -pedantic -O2``
(cantools' codec included: it needs no -Wno-... with gcc 12), loaded with ctypes and driven by a
closed-loop input sequence of 2000 ticks (tests/designs.py: a synthetic closed loop with model error,
the rt core's reference and its inputs recorded) on 6- and 28-state synthetic designs with the on-line
reference (with and without a PreCrash estimate) and on a 6-state design with the per-pulse table.
"""

from __future__ import annotations

import ctypes
import datetime
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import cantools
import numpy as np
import pytest
from designs import closed_loop_sequence, make_design, reference_intermediates

from activebelt.subparsers.codegen import generate
from rt._generated.frames import FRAMES
from rt.codec import FrameCodec
from rt.config import design_hash, load_design
from rt.core import Core
from rt.e2e import crc8_sae_j1850, frame_crc
from rt.enums import REF_CRASH_SENSOR, REF_PRECRASH
from rt.errors import InputError
from sim.codegen import c_tables, float32_error, py_tables
from sim.common import cbuild

REPO = Path(__file__).resolve().parents[1]
DBC = REPO / "can_dbc" / "activebelt.dbc"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2",
          "-ffp-contract=off"]  # one rounding per operation, as Python's floats: the double step is exact
N_TICKS = 2000

pytestmark = pytest.mark.skipif(not cbuild.have_compiler(), reason="no C compiler")

# test driver: runs the reference step over a recorded sequence, in double and in float32
SHIM = r"""
#include <stddef.h>
#include "ab_design.h"
#include "ab_e2e.h"
#include "activebelt_can.h"

int shim_nx(void) { return AB_NX; }

/* fed_ar NULL: the whole step (observer, the build's own reference, controller); else observer and
 * controller with the reference fed from fed_ar / fed_done (the recorded double reference) */
#define SHIM_RUN(NAME, STATE, T, SFX)                                                            \
void NAME(long n, const int *fresh, const double *y, const double *f, const double *a,          \
          const long *nn, double f0, double dv0, double pc_v, double pc_sigma, int pc_ok,        \
          const double *fed_ar, const int *fed_done, double *x_out, double *z_out,              \
          double *f_out, double *i_out, int *lim_out, double *ar_out, int *done_out)            \
{                                                                                                \
    STATE s;                                                                                     \
    long k;                                                                                      \
    int i;                                                                                       \
    ab_observer_reset##SFX(&s, (T)f0, (T)0);                                                     \
    ab_controller_reset##SFX(&s, (T)f0);                                                         \
    ab_reference_reset##SFX(&s, (T)0);                                                           \
    ab_reference_precrash##SFX(&s, (T)0, (T)0, 0);                                               \
    for (k = 0; k < n; ++k) {                                                                    \
        if (nn[k] == 0) { /* the trigger, in rt.core's order */                                  \
            ab_controller_reset##SFX(&s, s.f_cmd_n);                                             \
            ab_reference_reset##SFX(&s, (T)dv0);                                                 \
            ab_reference_precrash##SFX(&s, (T)pc_v, (T)pc_sigma, pc_ok);                         \
        }                                                                                        \
        if (fed_ar == NULL) {                                                                    \
            f_out[k] = (double)ab_step##SFX(&s, fresh[k], (T)y[k], (T)f[k], (T)a[k], nn[k]);     \
            done_out[k] = nn[k] >= 0 ? s.ref.done : 0;                                           \
        } else {                                                                                 \
            (void)ab_observer_step##SFX(&s, fresh[k], (T)y[k], (T)f[k], (T)a[k]);                \
            f_out[k] = nn[k] >= 0 ? (double)ab_controller_step##SFX(&s, nn[k], (T)fed_ar[k],     \
                                                                    fed_done[k], (T)0) : s.f_cmd_n; \
            done_out[k] = fed_done[k];                                                           \
        }                                                                                        \
        for (i = 0; i < AB_NX; ++i) {                                                            \
            x_out[k * AB_NX + i] = (double)s.x[i];                                               \
        }                                                                                        \
        z_out[2 * k] = (double)s.a_chest_mps2;                                                   \
        z_out[2 * k + 1] = (double)s.deflection_m;                                               \
        i_out[k] = (double)s.integral_mps;                                                       \
        lim_out[k] = s.limited;                                                                  \
        ar_out[k] = nn[k] >= 0 ? (double)s.a_ref_mps2 : 0.0;                                     \
    }                                                                                            \
}
SHIM_RUN(shim_run, ab_state_t, double, )
SHIM_RUN(shim_run_f, ab_state_f_t, float, _f)

int shim_pack_cmd(double f, double mode, unsigned counter, uint8_t *out)
{
    struct activebelt_can_actuator_cmd_t m;
    int rc;
    (void)activebelt_can_actuator_cmd_init(&m);
    m.f_cmd_n = activebelt_can_actuator_cmd_f_cmd_n_encode(f);
    m.actuator_cmd_mode = activebelt_can_actuator_cmd_actuator_cmd_mode_encode(mode);
    rc = activebelt_can_actuator_cmd_pack(out, &m, ACTIVEBELT_CAN_ACTUATOR_CMD_LENGTH);
    ab_e2e_protect(AB_E2E_DATA_ID_ACTUATOR_CMD, out, SHIM_E2E_ACTUATOR_CMD, (uint8_t)counter);
    return rc;
}

int shim_pack_status(double a, double state, double overruns, double faults, unsigned counter, uint8_t *out)
{
    struct activebelt_can_ctrl_status_t m;
    int rc;
    (void)activebelt_can_ctrl_status_init(&m);
    m.a_chest_est_mps2 = activebelt_can_ctrl_status_a_chest_est_mps2_encode(a);
    m.ctrl_status_state = activebelt_can_ctrl_status_ctrl_status_state_encode(state);
    m.ctrl_status_overruns = activebelt_can_ctrl_status_ctrl_status_overruns_encode(overruns);
    m.ctrl_status_faults = activebelt_can_ctrl_status_ctrl_status_faults_encode(faults);
    rc = activebelt_can_ctrl_status_pack(out, &m, ACTIVEBELT_CAN_CTRL_STATUS_LENGTH);
    ab_e2e_protect(AB_E2E_DATA_ID_CTRL_STATUS, out, SHIM_E2E_CTRL_STATUS, (uint8_t)counter);
    return rc;
}

/* out: [x_belt_m, status, counter]; returns -1 on a CRC error */
int shim_unpack_encoder(const uint8_t *data, double *out)
{
    struct activebelt_can_belt_encoder_t m;
    if (!ab_e2e_crc_ok(AB_E2E_DATA_ID_BELT_ENCODER, data, SHIM_E2E_BELT_ENCODER)) {
        return -1;
    }
    if (activebelt_can_belt_encoder_unpack(&m, data, ACTIVEBELT_CAN_BELT_ENCODER_LENGTH) != 0) {
        return -2;
    }
    out[0] = activebelt_can_belt_encoder_x_belt_m_decode(m.x_belt_m);
    out[1] = activebelt_can_belt_encoder_belt_encoder_status_decode(m.belt_encoder_status);
    out[2] = activebelt_can_belt_encoder_belt_encoder_counter_decode(m.belt_encoder_counter);
    return 0;
}

int shim_unpack_crash(const uint8_t *data, double *out)
{
    struct activebelt_can_crash_sensor_t m;
    if (!ab_e2e_crc_ok(AB_E2E_DATA_ID_CRASH_SENSOR, data, SHIM_E2E_CRASH_SENSOR)) {
        return -1;
    }
    if (activebelt_can_crash_sensor_unpack(&m, data, ACTIVEBELT_CAN_CRASH_SENSOR_LENGTH) != 0) {
        return -2;
    }
    out[0] = activebelt_can_crash_sensor_a_veh_mps2_decode(m.a_veh_mps2);
    out[1] = activebelt_can_crash_sensor_crash_sensor_status_decode(m.crash_sensor_status);
    return 0;
}

int shim_unpack_actstatus(const uint8_t *data, double *out)
{
    struct activebelt_can_actuator_status_t m;
    if (!ab_e2e_crc_ok(AB_E2E_DATA_ID_ACTUATOR_STATUS, data, SHIM_E2E_ACTUATOR_STATUS)) {
        return -1;
    }
    if (activebelt_can_actuator_status_unpack(&m, data, ACTIVEBELT_CAN_ACTUATOR_STATUS_LENGTH) != 0) {
        return -2;
    }
    out[0] = activebelt_can_actuator_status_f_meas_n_decode(m.f_meas_n);
    out[1] = activebelt_can_actuator_status_actuator_status_mode_decode(m.actuator_status_mode);
    out[2] = activebelt_can_actuator_status_actuator_status_fault_decode(m.actuator_status_fault);
    return 0;
}

unsigned shim_crc8(const uint8_t *data, size_t n) { return ab_crc8_sae_j1850(data, n, AB_CRC8_INIT); }
"""


def build(design_dict: dict, folder: Path) -> ctypes.CDLL:
    """Generate, compile with the strict flags, load."""
    generate(design_dict, "tests/designs.py", folder)
    # the bytes each frame's CRC covers (the authentic PDU of a secured frame), from the frame table
    e2e = "".join(f"#define SHIM_E2E_{re.sub(r'(?<!^)(?=[A-Z])', '_', f['name']).upper()} "
                  f"{int(f.get('e2e_length', f['length']))}u\n" for f in FRAMES)
    (folder / "shim.c").write_text(e2e + SHIM)
    srcs = ["ab_design.c", "ab_step.c", "ab_e2e.c", "activebelt_can.c", "shim.c"]
    files = {f.name: f.read_bytes() for f in folder.iterdir() if f.suffix in (".c", ".h")}
    so = ctypes.CDLL(str(cbuild.build_shared("the codegen shim", "libab", files, srcs, CFLAGS, ("-lm",),
                                             folder=folder)))
    dp, ip, lp = (np.ctypeslib.ndpointer(t, flags="C") for t in (np.float64, np.int32, np.int64))
    for fn in (so.shim_run, so.shim_run_f):
        fn.argtypes = [ctypes.c_long, ip, dp, dp, dp, lp, ctypes.c_double, ctypes.c_double, ctypes.c_double,
                       ctypes.c_double, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, dp, dp, dp, dp, ip,
                       dp, ip]
        fn.restype = None
    u8 = np.ctypeslib.ndpointer(np.uint8, flags="C")
    so.shim_pack_cmd.argtypes = [ctypes.c_double, ctypes.c_double, ctypes.c_uint, u8]
    so.shim_pack_status.argtypes = [ctypes.c_double] * 4 + [ctypes.c_uint, u8]
    for fn in (so.shim_unpack_encoder, so.shim_unpack_crash, so.shim_unpack_actstatus):
        fn.argtypes = [u8, dp]
    so.shim_crc8.argtypes = [u8, ctypes.c_size_t]
    so.shim_crc8.restype = ctypes.c_uint
    return so


def run_c(so, seq, nx: int, single: bool, fed: bool = False) -> dict:
    """Run the C step over the recorded sequence; ``fed``: the controller is given the recorded
    (double) reference instead of the build's own."""
    n = len(seq["fresh"])
    out = {"x": np.zeros((n, nx)), "z": np.zeros((n, 2)), "f": np.zeros(n), "integral": np.zeros(n),
           "limited": np.zeros(n, np.int32), "a_ref": np.zeros(n), "done": np.zeros(n, np.int32)}
    fed_ar = np.ascontiguousarray(seq["a_ref"], np.float64)
    fed_done = np.ascontiguousarray(seq["done"], np.int32)
    v, sg, ok = seq["pc"]
    (so.shim_run_f if single else so.shim_run)(
        n, seq["fresh"], seq["y"], seq["f_in"], seq["a_in"], seq["n"], seq["f0"], seq["dv0"], v, sg, int(ok),
        fed_ar.ctypes.data if fed else None, fed_done.ctypes.data if fed else None,
        out["x"], out["z"], out["f"], out["integral"], out["limited"], out["a_ref"], out["done"])
    return out


#: (n_mass, Kp, k_d, reference kind, PreCrash radar, the plan's longest rest of a pulse in s) of the
#: test designs
CASES = {"nx6": (3, None, 0.0, "online", True, None), "nx28": (14, None, 0.0, "online", False, None),
         "nx6_kp0": (3, 0.0, 0.0, "online", True, None), "nx6_kd": (3, None, 2.0e5, "online", True, None),
         "nx6_table": (3, None, 0.0, "table", True, None), "nx6_rest": (3, None, 0.0, "online", True, 0.05)}


@pytest.fixture(scope="module", params=list(CASES.values()), ids=list(CASES))
def case(request, tmp_path_factory):
    """(design dict, Design, compiled C, closed-loop sequence); Kp None: the synthetic design's own
    (nonzero) Kp, 0.0: the pure integral controller (the behaviour before Kp existed); k_d > 0: the
    chest-deflection limit acts (the chain's deflection output is turned to compression-positive,
    as the real design's, so that its deflection exceeds the 35 mm limit); the on-line reference
    with and without a PreCrash radar, with the longest rest of a pulse, and the per-pulse table."""
    n_mass, kp, kd, kind, precrash, t_rest = request.param
    dd = make_design(n_mass, kind)
    if t_rest is not None:
        dd["reference"]["t_rest_max_s"] = t_rest
    if kp is not None:
        dd["controller"]["kp_n_per_mps2"] = kp
    if kd > 0.0:
        m = dd["model"]
        for key in ("Cz", "Dz"):
            m[key][1] = [-v for v in m[key][1]]
        m["z_eq"][1] = -m["z_eq"][1]
        dd["thorax"]["k_deflection_n_per_m"] = kd
    dd["hash"] = design_hash(dd)
    des = load_design(dd)
    assert (des.controller.kp_n_per_mps2 > 0.0) == (kp is None)
    so = build(dd, tmp_path_factory.mktemp(f"cgen{n_mass}"))
    seq = closed_loop_sequence(des, n_mass, N_TICKS, precrash=precrash)
    if kd > 0.0:  # the limit really acts in this run
        assert seq["z"][:, 1].max() > des.thorax.deflection_limit_m + 0.01
    return dd, des, so, seq


def _scale(a: np.ndarray) -> np.ndarray:
    """Per-component signal range over the run (the denominator of 'relative')."""
    return np.maximum(np.abs(a).max(axis=0), 1e-300)


# --------------------------------------------------------------------------- the C step


def test_sequence_is_a_realistic_crash(case):
    _, des, so, seq = case
    assert so.shim_nx() == des.nx
    assert seq["n"].max() > 1000 and seq["fresh"].sum() == N_TICKS // 2
    f = seq["f"]
    assert f.max() > 5000.0 and seq["limited"].any() and not seq["limited"].all()  # limits exercised
    assert seq["a_in"].min() < -250.0 and np.abs(seq["z"][:, 0]).max() > 100.0
    assert seq["dv0"] < -des.safety.crash_detect_dv_mps  # detected on the window's velocity change
    done = np.nonzero(seq["done"])[0]
    assert done.size and seq["n"][done[0]] < seq["n"].max() - 100  # the reference ends, then the release
    if des.reference.kind == "online":
        act = seq["n"] >= 0
        r = des.reference
        # re-plans change the target, the jerk limit shapes the onset, the pulse ends, the plan rides
        # the occupant down and ends (done) before te_max_s
        assert len(np.unique(seq["a_target"][act & (seq["replan"] == 1)])) > 20
        step = np.abs(np.diff(seq["a_ref"]))
        assert np.sum(np.isclose(step, r.jerk_max_mps3 * des.ts_s, rtol=1e-9)) > 50
        assert seq["pulse_over"].any() and seq["n"][done[0]] < int(round(r.te_max_s / des.ts_s))
        src = set(seq["source"][act & ~seq["done"].astype(bool)][1:].tolist())
        assert src == ({REF_PRECRASH} if seq["pc"][2] else {REF_CRASH_SENSOR})


def test_double_c_step_matches_python_rt(case):
    """The double C step does the Python core's operations in its order (the fused observer product
    summed left to right, the reference and the controller statement by statement; built with
    -ffp-contract=off): the same bits, on any CPU."""
    _, des, so, seq = case
    c = run_c(so, seq, des.nx, single=False)
    for key in ("x", "z", "f", "integral", "a_ref"):
        assert np.array_equal(c[key], seq[key]), (key, np.max(np.abs(c[key] - seq[key])))
    assert np.array_equal(c["limited"], seq["limited"])
    assert np.array_equal(c["done"], seq["done"])  # the same release tick


def test_float32_delta_step_within_the_derived_bound(case):
    """The float32 observer and controller, the controller FED the recorded double reference (rounded
    once to float32: the bound's ``u |a_ref|``), against float32_error.float32_error_bound. The float32
    build's own reference is bounded on its own (test_float32_online_reference_within_its_bound);
    fed to this controller its error would add at most ``K Ts sum E_ref + Kp E_ref`` to the force
    (first order), which the open-loop replay does not correct as the closed loop would."""
    _, des, so, seq = case
    c = run_c(so, seq, des.nx, single=True, fed=True)
    ref = reference_intermediates(des, seq)
    b = float32_error.float32_error_bound(des, ref)
    # float32 and double may take different anti-windup branches only where the bound allows it
    differ = c["limited"] != seq["limited"]
    assert np.all(b["flip_possible"][differ]), np.nonzero(differ & ~b["flip_possible"])
    err_x = np.abs(c["x"] - seq["x"]).max(axis=0)
    err_z = np.abs(c["z"] - seq["z"]).max(axis=0)
    err_f = np.abs(c["f"] - seq["f"])
    err_i = np.abs(c["integral"] - seq["integral"])
    # the observer bound holds over the whole run (its inputs are the recorded ones) ...
    assert np.all(err_x <= b["x"]), (err_x / b["x"]).max()
    assert np.all(err_z <= b["z"]), (err_z, b["z"])
    # ... the controller bound until float32 may first take the other anti-windup branch
    v = b["valid_ticks"]
    assert v > 200 and np.any(seq["limited"][:v])  # covers the rate-limited rise of the force
    assert np.all(err_i[:v] <= b["integral"][:v]) and np.all(err_f[:v] <= b["f"][:v])
    # meaningful: states and estimates below 1 % of each signal's range, force below 1 % of f_max
    assert np.all(b["x"] <= 0.01 * _scale(seq["x"])), (b["x"] / _scale(seq["x"])).max()
    assert np.all(b["z"] <= 0.01 * _scale(seq["z"])), b["z"] / _scale(seq["z"])
    assert b["f"][:v].max() <= 0.01 * des.controller.f_max_n, b["f"][:v].max()
    # after v no bound is claimed; the observed force error stays tiny all the same
    assert err_f.max() <= 1e-3 * des.controller.f_max_n, err_f.max()
    own = run_c(so, seq, des.nx, single=True)  # the whole float32 step with its own reference
    if des.reference.kind == "table":  # its table is the same float32 numbers as the fed reference
        for key in ("x", "z", "f", "integral", "a_ref", "limited", "done"):
            assert np.array_equal(own[key], c[key]), key
    assert np.abs(own["f"] - seq["f"]).max() <= 1e-3 * des.controller.f_max_n


def test_float32_online_reference_within_its_bound(case):
    """The float32 on-line reference (``ab_reference_step_f`` on the float32 observer state) against
    the double run, within float32_error.online_reference_float32_bound (derived per operation, first
    order in u; the observer state's error from float32_error_bound)."""
    _, des, so, seq = case
    if des.reference.kind != "online":
        pytest.skip("a table reference is the float32 rounding of the table (the fed test covers it)")
    c = run_c(so, seq, des.nx, single=True)
    b = float32_error.float32_error_bound(des, reference_intermediates(des, seq))
    rb = float32_error.online_reference_float32_bound(des, seq, b["x"])
    v = rb["valid_ticks"]
    act = seq["n"] >= 0
    err = np.abs(c["a_ref"] - seq["a_ref"])
    assert np.all(err[:v] <= rb["a_ref"][:v]), np.max(err[:v] - rb["a_ref"][:v])
    # the bound covers the whole reference, its end included, and the decisions agree there
    k_done = int(np.argmax(seq["done"]))
    assert v > k_done and np.array_equal(c["done"][:v], seq["done"][:v])
    assert np.sum(act[:v]) > 1000
    # meaningful: below 0.1 % of the largest reference the plan may ask for
    assert rb["a_ref"][:v].max() <= 1e-3 * des.reference.a_max_mps2, rb["a_ref"][:v].max()
    if des.reference.t_rest_max_s is not None:  # the floor W / t_rest binds at some re-plans, not all
        from rt.reference import OnlineReference

        ref, binds = OnlineReference(des), []
        for k in np.nonzero(act[:v])[0]:
            n = int(seq["n"][k])
            if n == 0:
                ref.reset(seq["dv0"])
                ref.precrash(*seq["pc"])
            ref.step(n, float(seq["a_in"][k]), seq["x"][k])
            if n % des.reference.replan_ticks == 0 and not ref.pulse_over:
                binds.append(ref.a_mean_mps2 > ref.a_bar_mps2)
        assert any(binds) and not all(binds), (sum(binds), len(binds))


def test_kp_is_carried_and_applied_like_k(case):
    dd, des, _, _ = case
    files = c_tables.render_all(dd, DBC)
    h, step = files["ab_design.h"].splitlines(), files["ab_step.c"]
    kp = des.controller.kp_n_per_mps2
    i_k = next(i for i, line in enumerate(h) if line.startswith("#define AB_K_N_PER_MPS "))
    kp_line = f"#define AB_KP_N_PER_MPS2 {c_tables._d(kp)} /* proportional gain, N/(m/s^2)"
    assert h[i_k + 1].startswith(kp_line)  # next to K
    ff = dd["controller"]["f_pretension_n"]
    for lit in (c_tables._d, c_tables._f):  # double and float32 variants
        k_lit, kp_lit = lit(des.controller.k_n_per_mps), lit(kp)
        assert f"f_u = {lit(ff)} + {k_lit} * cand + {kp_lit} * e;" in step


def test_online_parameters_are_defines_with_units(case):
    dd, des, _, _ = case
    h = c_tables.render_all(dd, DBC)["ab_design.h"]
    online = des.reference.kind == "online"
    assert f"#define AB_REF_ONLINE {int(online)} " in h
    assert f"#define AB_N_REF {c_tables.n_ref(des)} " in h
    if online:
        r = des.reference
        for name, v in (("S_PLAN", r.s_plan_m), ("A_MAX", r.a_max_mps2), ("DA", r.jerk_max_mps3 * des.ts_s)):
            line = next(x for x in h.splitlines() if x.startswith(f"#define AB_REF_{name} "))
            assert line.split()[2] == c_tables._d(v) and re.search(r"(m|m/s|m/s\^2) \*/$", line), line
        assert f"#define AB_REF_REPLAN_TICKS {r.replan_ticks} " in h and "ab_excursion_rows_f[2][AB_NX]" in h
        assert "ab_a_ref" not in h
    else:
        assert "ab_a_ref_f[AB_N_REF]" in h and "AB_REF_S_PLAN" not in h


# ------------------------------------------------------------------------ CAN codec and E2E


def test_c_crc8_matches_rt_e2e(case):
    so = case[2]
    chk = np.frombuffer(b"123456789", dtype=np.uint8).copy()
    assert so.shim_crc8(chk, 9) == 0x4B == crc8_sae_j1850(b"123456789")
    rng = np.random.default_rng(5)
    for n in (0, 1, 7, 8, 64):
        data = rng.integers(0, 256, n, dtype=np.uint8)
        assert so.shim_crc8(data, n) == crc8_sae_j1850(data.tobytes())


def test_cantools_c_codec_round_trips_against_cantools_python(case):
    so = case[2]
    db = cantools.database.load_file(str(DBC), strict=True)
    codec = FrameCodec()
    idx = {n: codec.names.index(n) for n in codec.names}
    rng = np.random.default_rng(7)
    tab = {f["name"]: f for f in FRAMES}
    n_cmd, n_stat = int(tab["ActuatorCmd"]["length"]), int(tab["CtrlStatus"]["length"])
    ne = {n: int(f.get("e2e_length", f["length"])) for n, f in tab.items()}  # the CRC'd bytes
    # a secured frame's SecOC bytes (zero from the codecs; random on receive: the C must not use them)
    secoc = {n: {f"{n}_Freshness": 0, f"{n}_MAC": 0} if f.get("secured") else {} for n, f in tab.items()}

    def sec_rx(name: str) -> dict:
        return {k: int(rng.integers(0, 256 if k.endswith("Freshness") else 1 << 24)) for k in secoc[name]}

    out = np.zeros(n_cmd, np.uint8)
    out_st = np.zeros(n_stat, np.uint8)
    got = np.zeros(4)
    for i in range(500):
        # C packs (controller tx) -> cantools Python decodes; bytes equal rt.codec's (CRC included)
        f = float(rng.uniform(0.0, 20000.0))
        if i % 5 == 0:
            f = round(f * 2) / 2  # exactly on the LSB grid
        mode = int(rng.integers(0, 4))
        ctr = i % 15
        assert so.shim_pack_cmd(f, mode, ctr, out) == n_cmd
        dec = db.decode_message("ActuatorCmd", out.tobytes(), scaling=True, decode_choices=False)
        assert dec["f_cmd_n"] == round(f / 0.5) * 0.5 and dec["ActuatorCmd_Mode"] == mode
        assert dec["ActuatorCmd_Counter"] == ctr
        assert dec["ActuatorCmd_CRC"] == frame_crc(0x1101, out.tobytes(), ne["ActuatorCmd"])
        assert all(dec[k] == 0 for k in secoc["ActuatorCmd"])  # left to SecOC
        buf = bytearray(n_cmd)
        codec._tx[idx["ActuatorCmd"]] = ctr
        cmd = np.zeros(codec.n_signals(idx["ActuatorCmd"]))  # by name: the frame may grow signals
        names = codec.signal_names(idx["ActuatorCmd"])
        cmd[names.index("ActuatorCmd_Mode")], cmd[names.index("f_cmd_n")] = mode, f
        assert codec.encode(idx["ActuatorCmd"], cmd, buf) == 0
        assert bytes(buf) == out.tobytes()

        a, st, ov, fl = float(rng.uniform(-1000, 1000)), int(rng.integers(0, 4)), int(rng.integers(0, 256)), \
            int(rng.integers(0, 65536))
        assert so.shim_pack_status(a, st, ov, fl, ctr, out_st) == n_stat
        dec = db.decode_message("CtrlStatus", out_st.tobytes(), decode_choices=False)
        assert dec["a_chest_est_mps2"] == pytest.approx(round(a / 0.05) * 0.05, abs=1e-9)
        assert (dec["CtrlStatus_State"], dec["CtrlStatus_Overruns"], dec["CtrlStatus_Faults"]) == (st, ov, fl)

        # cantools Python encodes (plant tx, CRC by rt.e2e) -> C unpacks and checks the CRC
        x = float(rng.uniform(-0.15, 0.5))
        data = bytearray(db.encode_message("BeltEncoder", {"BeltEncoder_CRC": 0, "BeltEncoder_Counter": ctr,
                                                            "BeltEncoder_Status": i % 2, "x_belt_m": x,
                                                            **sec_rx("BeltEncoder")}))
        data[0] = frame_crc(0x1102, data, ne["BeltEncoder"])
        arr = np.frombuffer(bytes(data), np.uint8).copy()
        assert so.shim_unpack_encoder(arr, got) == 0
        ref = db.decode_message("BeltEncoder", bytes(data), decode_choices=False)
        assert got[0] == pytest.approx(ref["x_belt_m"], abs=1e-12) and got[1] == i % 2 and got[2] == ctr
        arr[3] ^= 0x10
        assert so.shim_unpack_encoder(arr, got) == -1  # a flipped bit fails the C CRC check

        av = float(rng.uniform(-1000, 1000))
        data = bytearray(db.encode_message("CrashSensor", {"CrashSensor_CRC": 0, "CrashSensor_Counter": ctr,
                                                            "CrashSensor_Status": 0, "a_veh_mps2": av,
                                                            **sec_rx("CrashSensor")}))
        data[0] = frame_crc(0x1103, data, ne["CrashSensor"])
        assert so.shim_unpack_crash(np.frombuffer(bytes(data), np.uint8).copy(), got) == 0
        assert got[0] == pytest.approx(db.decode_message("CrashSensor", bytes(data))["a_veh_mps2"], abs=1e-12)

        fm, fault = float(rng.uniform(0, 20000)), int(rng.integers(0, 64))
        data = bytearray(db.encode_message("ActuatorStatus", {
            "ActuatorStatus_CRC": 0, "ActuatorStatus_Counter": ctr, "ActuatorStatus_Mode": 2,
            "f_meas_n": fm, "ActuatorStatus_Fault": fault, **sec_rx("ActuatorStatus")}))
        data[0] = frame_crc(0x1104, data, ne["ActuatorStatus"])
        assert so.shim_unpack_actstatus(np.frombuffer(bytes(data), np.uint8).copy(), got) == 0
        ref = db.decode_message("ActuatorStatus", bytes(data), decode_choices=False)
        assert (got[0], got[1], got[2]) == (pytest.approx(ref["f_meas_n"]), 2, fault)


# ---------------------------------------------------------------------- determinism, Python module


@pytest.mark.parametrize("kind", ["online", "table"])
def test_regeneration_gives_identical_bytes(tmp_path, kind):
    dd = make_design(3, kind)
    a, b = generate(dd, "tests/designs.py", tmp_path / "a"), generate(dd, "tests/designs.py", tmp_path / "b")
    assert [p.name for p in a] == [p.name for p in b] and len(a) == 9
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes() == pb.read_bytes(), pa.name
    # key order of the input does not matter either
    shuffled = {k: dd[k] for k in reversed(list(dd))}
    assert py_tables.render(shuffled, "tests/designs.py") == (tmp_path / "a" / "design_tables.py").read_text()
    text = "".join(p.read_text() for p in a)
    assert dd["hash"] in text and "cantools version" in text
    # no date of any form: ISO dates, day/month/year, month names, the current year
    assert not re.search(r"\b(19|20)\d\d[-/.](0?[1-9]|1[0-2])[-/.]\d\d?\b", text)
    assert not re.search(r"\b\d\d?[-/.](0?[1-9]|1[0-2])[-/.](19|20)\d\d\b", text)
    assert not re.search(r"\b(Jan|Feb|Mar|Apr|May|Jun|Jul|Aug|Sep|Oct|Nov|Dec)[a-z]* +\d", text)
    assert str(datetime.date.today().year) not in text


def _load_module(path: Path):
    spec = importlib.util.spec_from_file_location(f"gen_{path.parent.name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_python_table_module_loads_into_the_core(tmp_path):
    dd = make_design(14)
    p = tmp_path / "design_tables.py"
    p.write_text(py_tables.render(dd, "tests/designs.py"))
    mod = _load_module(p)
    assert mod.DESIGN_HASH == dd["hash"] and mod.NX == 28 and mod.GENERATOR == "sim/codegen/py_tables.py"
    d = load_design(mod.as_dict())  # re-verifies the hash: every float came back exact
    assert d.hash == dd["hash"] and np.array_equal(d.model.A, np.array(dd["model"]["A"]))
    core = Core()
    core.configure(mod.as_dict())
    assert core.design.hash == dd["hash"]
    src = p.read_text()
    assert "import" not in src.split('"""', 2)[2]  # rt may load it: no imports at all
    res = subprocess.run([sys.executable, "-m", "ruff", "check", "--isolated", "--select", "E9,F", str(p)],
                         capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0, res.stdout


def test_bad_design_is_a_one_line_input_error(tmp_path):

    bad = make_design(3)
    bad["controller"]["k_n_per_mps"] = -1.0
    (tmp_path / "bad.json").write_text(__import__("json").dumps(bad))
    for arg in (str(tmp_path / "bad.json"), str(tmp_path / "missing.json")):
        res = subprocess.run([sys.executable, "-m", "activebelt", "codegen", "--design", arg, "--out",
                              str(tmp_path / "o")], capture_output=True, text=True, cwd=REPO)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert res.stderr.startswith("activebelt: error: ")


def test_negative_kp_is_rejected_by_codegen(tmp_path):
    bad = make_design(3)
    bad["controller"]["kp_n_per_mps2"] = -1.0
    bad["hash"] = design_hash(bad)  # a consistent file: the Kp check itself must reject it
    msg = "design.controller.kp_n_per_mps2 = -1.0 must be >= 0"
    for render in (lambda: c_tables.render_all(bad, DBC), lambda: py_tables.render(bad, "bad.json")):
        with pytest.raises(InputError, match=re.escape(msg)):
            render()
    (tmp_path / "bad.json").write_text(__import__("json").dumps(bad))
    res = subprocess.run([sys.executable, "-m", "activebelt", "codegen", "--design",
                          str(tmp_path / "bad.json"), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith("activebelt: error: ") and msg in res.stderr
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_cli_writes_all_files(tmp_path):
    import json

    (tmp_path / "d.json").write_text(json.dumps(make_design(3)))
    res = subprocess.run([sys.executable, "-m", "activebelt", "codegen", "--design", str(tmp_path / "d.json"),
                          "--out", str(tmp_path / "out")], capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0, res.stderr
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == ["ab_core.c", "ab_design.c", "ab_design.h", "ab_e2e.c", "ab_e2e.h", "ab_step.c",
                     "activebelt_can.c", "activebelt_can.h", "design_tables.py"]
    assert "DESIGN_SOURCE = 'd.json'" in (tmp_path / "out" / "design_tables.py").read_text()


def test_repo_design_tables_equal_a_fresh_regeneration():
    path = REPO / "rt" / "_generated" / "design_tables.py"
    if not path.exists():
        pytest.skip("rt/_generated/design_tables.py is not generated yet: the real design.json does not "
                    "exist yet (sim/design); run `python -m sim.codegen.py_tables` once it does")
    mod = _load_module(path)
    assert mod.DESIGN_SOURCE == py_tables.ONE_DESIGN  # the firmware's one design, not a per-pulse one
    design = py_tables.design_from_source(mod.DESIGN_SOURCE)
    assert design["reference"]["kind"] == "online" and design["meta"]["pulse"] is None
    assert path.read_text() == py_tables.render(design, mod.DESIGN_SOURCE), \
        "stale: run `python -m sim.codegen.py_tables`"
