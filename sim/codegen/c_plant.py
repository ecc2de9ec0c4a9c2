"""The plant side as a compiled CAN FD node (``ab_plant``): the design model, its sensors, the actuator,
SecOC and the frame I/O of ``sim.loop.plant_side.PlantSide`` in C.

``templates/ab_plant.c.in`` is the hand-written program: the model's step is the C of the plant library
(``sim/_generated/eom.c``, ``sim/model/plant_step.c``: the same sources and floating-point flags as
``sim.model.clib``), the actuator is ``sim.devices.actuator``'s (ideal, semi-active, electric; delay
line, lag, rate and range, SAFE lock, pretensioner), the command handling is ``PlantSide._command``'s
(SecOC verify, E2E, timeout, refusal, the forged-command lock), the frames are encoded as ``rt.codec``
encodes them (tables generated here from the DBC tables), E2E-protected with the firmware's
``ab_e2e.c`` and signed as ``rt.secoc`` signs them. It speaks SocketCAN or ``ipc`` through the frame I/O
it shares with the firmware program (``templates/ab_canio.h.in``), lock-step (the plant's side of the
SilSync handshake, ``hil.node_glue.plant_lockstep``) or on absolute 100 us deadlines counting its
lateness and overruns (``hil.node_glue.realtime_loop``).

What does not depend on the loop is not recomputed in C: :func:`plant_inputs` steps the Python
plant's own sensor objects (``sim.devices.sensors.Accelerometer`` with the design's noise and the
run's seed, ``sim.devices.precrash.PreCrashRadar``) over the pulse and packs their readings with the
model's parameters, the equilibrium and the key; the program reads that from stdin (the key never
touches a file or a command line). So its sensor noise is the Python plant's sequence, sample for
sample.

Agreement with ``PlantSide`` (lock-step, the same controller frames in): every operation of a tick is
the Python side's in the same order on IEEE doubles (no contraction: ``-ffp-contract=off``; Python's
``round`` is ``nearbyint`` in the default rounding mode; ``min``/``max`` as Python picks; the
transcendental constants, ``exp`` of the lag, computed once in Python and passed in), so the bound of
the difference is 0: states, forces and every frame byte are equal (``tests/test_c_plant.py``).
"""

from __future__ import annotations

import hashlib
import math
from importlib import resources
from pathlib import Path
from string import Template

import numpy as np

from rt import e2e, enums, secoc
from rt._generated.frames import DBC_SHA256, FRAMES
from rt.codec import raw_limits
from rt.config import Design, DesignSet, load_design_or_set
from rt.enums import TICK_NS
from rt.errors import InputError
from sim.codegen import c_firmware, c_main, c_tables
from sim.common import cbuild

GENERATOR = "sim/codegen/c_plant.py"
TEMPLATE = Path(__file__).resolve().parent / "templates" / "ab_plant.c.in"
MAIN_SOURCE = "ab_plant.c"
PROGRAM = "ab_plant"
#: the plant library's floating-point flags, a static program (a busybox guest runs it as it is)
CFLAGS = (*cbuild.FP_CFLAGS, "-static")
LDLIBS = c_main.LDLIBS
#: what the program compiles: the model, the firmware's E2E, the main
SOURCES = ("eom.c", "plant_step.c", "ab_e2e.c", MAIN_SOURCE)

IN_MAGIC = b"ABPLIN01"
REC_MAGIC = b"ABPLREC1"
REC_VERSION = 3  # 2: the work of each tick (step_ns); 3: the spin before each deadline (spin_ns)
#: record channels (hil.runner maps them to the node's and the bus recorder's)
REC_RX, REC_TX, REC_BUS = 0, 1, 2
#: the program's lock-step defaults; the SIL runner passes hil.node_glue's values
DEFAULT_TIMEOUT_S, DEFAULT_START_TIMEOUT_S, DEFAULT_RX_MAX = 60.0, 180.0, 256
PENDING_MAX = 1024
ROWS_PER_TICK = 16  # rx, tx and bus rows of one tick (up to 5 frames out, a few in, the SilSync pair)
ERROR_CHARS = 128
#: the actuator kinds of the C (sim.devices.actuator.make_actuator's split)
KINDS = {"ideal": 0, "semi-active": 1, "electric": 2}
#: integer inputs, in file order (AB_PI_<NAME>)
INT_INPUTS = (
    "n_ticks",
    "enc_period",
    "enc_phase",
    "enc_age",
    "cmd_timeout_ticks",
    "e2e_budget",
    "e2e_window",
    "auth_budget",
    "auth_window",
    "fault_from_tick",
    "act_kind",
    "delay_ticks",
    "mode0",
    "substeps",
    "key_length",
    "occ_class",
    "occ_cycle",
)
#: counters of the record, in file order (AB_PC_<NAME>)
COUNTERS = (
    "cmd_ok",
    "cmd_repeated",
    "cmd_e2e_errors",
    "cmd_timeouts",
    "cmd_refused",
    "cmd_auth_rejected",
    "auth_mac",
    "auth_replay",
    "auth_stale",
    "auth_length",
    "auth_locked_at",
    "failed_at",
    "clamped_belt_encoder",
    "clamped_crash_sensor",
    "clamped_actuator_status",
    "clamped_pre_crash",
    "clamped_occupant_class",
    "bus_tx",
    "bus_rx",
    "bus_errors",
    "bus_rx_limited",
    "rx_dropped",
    "ticks",
    "deadline_overruns",
    "rows_unrecorded",
    "cpu",
    "fifo",
    "spin_ns",
)
#: the plant's frames: tx in PlantSide.step's order (and the clamped counters'), then ActuatorCmd in
TX_FRAMES = (("ENC", "BeltEncoder"), ("ACC", "CrashSensor"), ("ST", "ActuatorStatus"), ("PC", "PreCrash"),
             ("OC", "OccupantClass"))
_SIGNALS = {
    "CMD": ("ActuatorCmd", {"MODE": "ActuatorCmd_Mode", "F": "f_cmd_n", "PYRO": "ActuatorCmd_Pyro"}),
    "ENC": ("BeltEncoder", {"X": "x_belt_m", "STATUS": "BeltEncoder_Status"}),
    "ACC": ("CrashSensor", {"A": "a_veh_mps2", "STATUS": "CrashSensor_Status"}),
    "ST": (
        "ActuatorStatus",
        {"F": "f_meas_n", "MODE": "ActuatorStatus_Mode", "FAULT": "ActuatorStatus_Fault"},
    ),
    "PC": ("PreCrash", {"V": "v_close_mps", "SIGMA": "v_close_sigma_mps", "STATUS": "PreCrash_Status"}),
    "OC": (
        "OccupantClass",
        {"STATUS": "OccupantClass_Status", "CLASS": "OccupantClass_Class", "MASS": "OccupantClass_MassEst"},
    ),
    "SYNC_PLANT": (
        "SilSyncPlant",
        {"PHASE": "SilSyncPlant_Phase", "TICK": "SilSyncPlant_Tick", "FRAMES": "SilSyncPlant_Frames"},
    ),
    "SYNC_CTRL": ("SilSyncCtrl", {"PHASE": "SilSyncCtrl_Phase", "TICK": "SilSyncCtrl_Tick"}),
}
ROW_DTYPE = c_main.ROW_DTYPE


def _d(x: float) -> str:
    """A C double literal that reads back as ``x`` exactly (inf as INFINITY)."""
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return repr(float(x))


def _double_inputs(nx: int, n_p: int, n_rp: int) -> list[tuple[str, int]]:
    """(name, length) of the double inputs in file order (AB_PD_<NAME> is each one's offset)."""
    return [
        ("ts_s", 1),
        ("enc_q", 1),
        ("x_s0", 1),
        ("alpha", 1),
        ("df_n", 1),
        ("f_min_n", 1),
        ("f_max_n", 1),
        ("f_fallback_n", 1),
        ("f0_n", 1),
        ("f_start_n", 1),
        ("p_max_w", 1),
        ("v_max_mps", 1),
        ("pyro_stroke_m", 1),
        ("pyro_time_s", 1),
        ("pyro_stall_n", 1),
        ("f_max_ctrl_n", 1),
        ("f_belt0_n", 1),
        ("cmd_lo_n", 1),
        ("cmd_hi_n", 1),
        ("occ_mass_kg", 1),
        ("x0", nx),
        ("rp", n_rp),
        ("p", n_p),
    ]


def _codec_tables() -> tuple[str, list[tuple[str, str, str]]]:
    """The C signal tables of the plant's frames (as rt.codec compiles them) and their index defines."""
    by_name = {f["name"]: f for f in FRAMES}
    out, defs = [], []
    for key, (name, sigs) in _SIGNALS.items():
        f = by_name.get(name)
        if f is None:
            raise InputError(f"{GENERATOR}: the DBC has no frame {name!r}")
        skip = {f"{name}_CRC", f"{name}_Counter", f"{name}_Freshness", f"{name}_MAC"}
        rows = []
        for sname, start, nbits, signed, scale, offset, lo, hi, _unit in f["signals"]:
            raw_lo, raw_hi = raw_limits(lo, hi, scale, offset)
            inv = round(1 / scale) if scale else 0
            if scale == 1:
                kind, dk = 0, 1.0
            elif inv and float(inv) * scale == 1.0 and abs(1 / scale - inv) < 1e-9 * inv:
                kind, dk = 1, float(inv)  # as rt.codec: a raw limit decodes to the DBC's literal
            else:
                kind, dk = 2, float(scale)
            rows.append(
                f"    {{{start}, {nbits}, {int(bool(signed))}, {int(sname in skip)}, "
                f"{_d(float(lo) - abs(scale))}, {_d(float(hi) + abs(scale))}, {_d(float(lo))}, "
                f"{_d(float(scale))}, {_d(float(offset))}, {raw_lo}LL, {raw_hi}LL, {kind}, {_d(dk)}}},"
            )
        names = [s[0] for s in f["signals"]]
        for short, sname in sigs.items():
            if sname not in names:
                raise InputError(f"{GENERATOR}: frame {name!r} has no signal {sname!r}")
            defs.append((f"AB_SIG_{key}_{short}", str(names.index(sname)), ""))
        defs.append((f"AB_{key}_N_SIG", str(len(names)), f"signals of {name}"))
        ne = int(f.get("e2e_length", f["length"]))
        out.append(f"static const sig_t sig_{key.lower()}[] = {{\n" + "\n".join(rows) + "\n};")
        out.append(
            f"static const frame_t AB_FRAME_{key} = {{{int(f['frame_id'])}, {int(f['length'])}, {ne}, "
            f"{int(bool(f.get('secured')))}, {len(names)}, {int(f['e2e_data_id'])}u, sig_{key.lower()}}};"
        )
    defs.append(("AB_MAX_SIG", str(max(len(by_name[n]["signals"]) for n, _ in _SIGNALS.values())), ""))
    return "\n".join(out), defs


def _defines(nx: int, nq: int, ix_s: int, n_p: int, n_rp: int) -> list[tuple[str, str, str]]:
    from sim.loop.plant_side import STATUS_CYCLE_TICKS
    from sim.model.plant import MODE_FORCE, MODE_LOCKED

    out = [
        ("AB_NX", str(nx), "model state"),
        ("AB_NQ", str(nq), ""),
        ("AB_IX_S", str(ix_s), "x_s in q"),
        ("AB_NRP", str(n_rp), "retractor parameters"),
        ("AB_MODEL_FORCE", str(MODE_FORCE), "ab_step modes"),
        ("AB_MODEL_LOCKED", str(MODE_LOCKED), ""),
        ("AB_PARTS", "4", "EnvelopeActuator.PARTS"),
        ("AB_TICK_NS", f"{TICK_NS}LL", "the core's tick (rt.enums)"),
        ("AB_FRAME_BYTES", "64", "bytes per frame row"),
        ("AB_PENDING_MAX", str(PENDING_MAX), ""),
        ("AB_ROWS_PER_TICK", str(ROWS_PER_TICK), ""),
        ("AB_ERROR_CHARS", str(ERROR_CHARS), ""),
        ("AB_RING_MAX", "64", "ticks kept per budget window (budget + 1 <= this)"),
        ("AB_TIMEOUT_S", repr(DEFAULT_TIMEOUT_S), ""),
        ("AB_START_TIMEOUT_S", repr(DEFAULT_START_TIMEOUT_S), ""),
        ("AB_RX_MAX", str(DEFAULT_RX_MAX), ""),
        ("AB_KEY_MAX", str(max(secoc.KEY_LENGTHS)), ""),
        ("AB_STATUS_CYCLE_TICKS", str(STATUS_CYCLE_TICKS), "ActuatorStatus"),
        ("AB_N_MODES", str(len(enums.MODE_NAMES)), ""),
        ("AB_E2E_MAX_DELTA", "2", "rt.codec max_lost 1"),
    ]
    out += [
        (f"AB_MODE_{m}", str(getattr(enums, f"MODE_{m}")), "") for m in ("OFF", "STANDBY", "ACTIVE", "SAFE")
    ]
    out += [
        (f"AB_PHASE_{m}", str(getattr(enums, f"PHASE_{m}")), "") for m in ("RUN", "END", "ABORT", "READY")
    ]
    out += [
        (f"AB_ACT_FAULT_{m}", str(getattr(enums, f"ACT_FAULT_{m}")), "")
        for m in ("CMD_INVALID", "CMD_AUTH", "CMD_TIMEOUT", "CMD_E2E")
    ]
    out += [
        ("AB_ACT_FAULT_INJECTED", str(enums.ACT_FAULT_OVERCURRENT), "sim.loop.plant_side"),
        ("AB_SENSOR_OK", str(enums.SENSOR_OK), ""),
        ("AB_OCCUPANT_VALID", str(enums.OCCUPANT_VALID), "OccupantClass_Status"),
    ]
    out += [(f"AB_KIND_{k}", str(v), "") for k, v in (("IDEAL", 0), ("SEMI", 1), ("MOTOR", 2))]
    out += [
        (f"AB_E2E_{n}", str(getattr(e2e, f"E2E_{n}")), "rt.e2e")
        for n in ("OK", "REPEATED", "OK_SOME_LOST", "WRONG_SEQUENCE", "ERROR_CRC", "ERROR_LENGTH")
    ]
    out += [(f"AB_ENC_{n}", str(getattr(e2e, f"ENC_{n}")), "") for n in ("OK", "CLAMPED", "NAN")]
    out += [
        (f"AB_SECOC_{n}", str(k), "rt.secoc statuses" * (k == 0)) for k, n in enumerate(secoc.STATUS_NAMES)
    ]
    out += [
        ("AB_SECOC_SECURED_LENGTH", str(secoc.SECURED_LENGTH), ""),
        ("AB_SECOC_AUTHENTIC_LENGTH", str(secoc.AUTHENTIC_LENGTH), ""),
        ("AB_SECOC_FV_OFFSET", str(secoc.FV_OFFSET), ""),
        ("AB_SECOC_MAC_OFFSET", str(secoc.MAC_OFFSET), ""),
        ("AB_SECOC_MAC_BYTES", str(secoc.MAC_BYTES), ""),
        ("AB_SECOC_FV_MASK", f"{(1 << secoc.FV_TRUNC_BITS) - 1}u", ""),
        ("AB_SECOC_FV_AHEAD_TICKS", f"{secoc.FV_AHEAD_TICKS}LL", ""),
        ("AB_SECOC_ACCEPT_TICKS", f"{secoc.ACCEPT_TICKS}LL", ""),
    ]
    out += [
        (f"AB_TX_{k}", str(i), "tx frames, PlantSide.step's order" * (i == 0))
        for i, (k, _) in enumerate(TX_FRAMES)
    ]
    out += [("AB_N_TX_FRAMES", str(len(TX_FRAMES)), ""), ("AB_N_CLAMP", str(len(TX_FRAMES)), "")]
    out += [(f"AB_PI_{n.upper()}", str(i), "integer inputs" * (i == 0)) for i, n in enumerate(INT_INPUTS)]
    out.append(("AB_PI_N", str(len(INT_INPUTS)), ""))
    at = 0
    for name, n in _double_inputs(nx, n_p, n_rp):
        out.append((f"AB_PD_{name.upper()}", str(at), f"{n} values" if n > 1 else ""))
        at += n
    out.append(("AB_PD_N", str(at), ""))
    out += [(f"AB_PC_{n.upper()}", str(i), "record counters" * (i == 0)) for i, n in enumerate(COUNTERS)]
    out += [
        ("AB_PC_N", str(len(COUNTERS)), ""),
        ("AB_PC_CLAMPED_FIRST", str(COUNTERS.index("clamped_belt_encoder")), ""),
    ]
    out += [
        ("AB_IN_MAGIC", f'"{IN_MAGIC.decode()}"', ""),
        ("AB_REC_MAGIC", f'"{REC_MAGIC.decode()}"', ""),
        ("AB_REC_VERSION", f"{REC_VERSION}LL", ""),
        ("AB_REC_RX", str(REC_RX), "record channels"),
        ("AB_REC_TX", str(REC_TX), ""),
        ("AB_REC_BUS", str(REC_BUS), ""),
    ]
    return out


def _model_sources() -> dict[str, bytes]:
    """The plant library's sources (``sim.model.clib.SOURCES``), read as it reads them."""
    return {
        "eom.c": resources.files("sim._generated").joinpath("eom.c").read_bytes(),
        "plant_step.c": resources.files("sim.model").joinpath("plant_step.c").read_bytes(),
    }


def render_main(model) -> str:
    """``ab_plant.c`` for the design model ``model`` (its state and parameter sizes)."""
    from sim.model.derive import NQ
    from sim.model.plant import IDX, NX

    tables, sig_defs = _codec_tables()
    defs = _defines(NX, NQ, IDX["x_s"], len(model.p), len(model.rp)) + sig_defs
    text = "\n".join(f"#define {n} {v}" + (f" /* {why} */" if why else "") for n, v, why in defs)
    tpl = TEMPLATE.read_text(encoding="utf-8")
    banner = (
        f"/* Generated by {GENERATOR} from templates/ab_plant.c.in (sha256 "
        f"{hashlib.sha256(tpl.encode()).hexdigest()[:16]}) and the DBC tables (rt/_generated/frames.py, DBC\n"
        f" * sha256 {DBC_SHA256}): the SIL plant as a CAN FD node. Do not edit. */"
    )
    return Template(tpl).substitute(
        BANNER=banner, DEFINES=text, CODEC_TABLES=tables
    )


def render_sources(model) -> dict[str, str | bytes]:
    """Every file of the plant program. It takes a design's numbers as inputs (:func:`plant_inputs`), not
    as code, so one build serves every design; the E2E sources are the firmware's (from the DBC)."""
    files: dict[str, str | bytes] = dict(c_tables.render_e2e())
    files.update(_model_sources())
    files[c_main.CANIO_HEADER] = c_main.CANIO.read_text(encoding="utf-8")
    files[c_main.CLOCK_HEADER] = c_main.CLOCK.read_text(encoding="utf-8")
    files[MAIN_SOURCE] = render_main(model)
    return files


def build_plant(model=None, *, cache: Path | None = None) -> Path:
    """Compile (or take from the cache) the static plant program; its path.

    Raises
    ------
    InputError
        No C compiler, libcrypto's static library missing, or the build failed (one line).
    """
    from sim.model.plant import DesignModel

    model = model if model is not None else DesignModel()
    return cbuild.build_program(
        "the C plant",
        PROGRAM,
        render_sources(model),
        SOURCES,
        CFLAGS,
        LDLIBS,
        folder=cache,
        explain=_explain,
    )


def _explain(stderr: str) -> str | None:
    if c_firmware.libcrypto_missing(stderr):
        return (
            "the C plant needs OpenSSL 3 libcrypto's headers and static library (libcrypto.a) for "
            "SecOC (Debian/Ubuntu: apt-get install libssl-dev)"
        )
    return None


def plant_inputs(
    pulse,
    design,
    *,
    seed: int,
    precrash,
    fault_from_tick: int | None,
    key: bytes,
    model=None,
    occupant_class: int | None = None,
    occupant_mass_kg: float | None = None,
) -> bytes:
    """The program's stdin: the run's numbers, the Python plant's sensor sequences and the key.

    Built with the objects ``sim.loop.plant_side.PlantSide`` builds (the same constructor arguments),
    so the readings are that plant's, sample for sample.

    Parameters
    ----------
    pulse : sim.crash.pulses.Pulse
        On the 100 us grid (``t_end_s`` applied).
    design : dict, path or rt.config.Design
    seed : int
        Sensor-noise seed (the accelerometer's and the radar's streams, as PlantSide seeds them).
    precrash : sim.devices.precrash.PreCrashSpec
    fault_from_tick : int or None
        An injected actuator fault from this tick (ActuatorStatus OVERCURRENT).
    key : bytes
        SecOC key, 16 or 32 bytes.
    occupant_class, occupant_mass_kg : int, float, optional
        What the OccupantClass frame reports (``sim.loop.plant_side.PlantSide``'s parameters and
        defaults: the model's occupant's class and dummy mass).
    """
    from sim.devices.actuator import make_actuator
    from sim.devices.precrash import PreCrashRadar
    from sim.devices.sensors import Accelerometer, Encoder
    from sim.loop.plant_side import (
        CMD_AUTH_BUDGET,
        CMD_AUTH_WINDOW_TICKS,
        CMD_TIMEOUT_TICKS,
        F_CMD_RANGE_N,
        OCCUPANT_CYCLE_TICKS,
    )
    from sim.model.occupants import body_mass_kg
    from sim.model.plant import IDX, DesignModel, Stepper

    model = model if model is not None else DesignModel()
    occ = model.occupant.class_id if occupant_class is None else int(occupant_class)
    occ_kg = body_mass_kg(model.params) if occupant_mass_kg is None else float(occupant_mass_kg)
    des = design if isinstance(design, Design) else load_design_or_set(design)
    if isinstance(des, DesignSet):  # the member PlantSide takes for this class
        des = des.for_class(occ)
    if len(key) not in secoc.KEY_LENGTHS:
        raise InputError(f"the C plant takes a SecOC key of {secoc.KEY_LENGTHS} bytes")
    c, s, ts = des.controller, des.sensors, des.ts_s
    stepper = Stepper(model, dt_s=ts)
    eq = model.equilibrium()
    act = make_actuator(
        des.actuator,
        f_fallback_n=c.f_fallback_n,
        delay_ticks=des.actuator.delay_ticks,
        ts_s=ts,
        f0_n=c.f_pretension_n,
        f_start_n=float(eq.f_belt_n),
    )
    n = len(pulse.a_mps2)  # ticks 0..n-1
    acc = Accelerometer(s.accel_noise_mps2, s.accel_period_ticks, seed=seed, age_ticks=s.accel_age_ticks)
    enc = Encoder(s.encoder_resolution_m, s.encoder_period_ticks, age_ticks=s.encoder_age_ticks)
    radar = PreCrashRadar(precrash, pulse, seed=seed)
    a = np.asarray(pulse.a_mps2, dtype=np.float64)
    acc_val, acc_due = np.zeros(n), np.zeros(n, dtype=np.int64)
    pc_st, pc_v, pc_sig = np.full(n, -1, dtype=np.int64), np.zeros(n), np.zeros(n)
    for k in range(n):
        r = acc.step(k, float(a[k]))
        if r is not None:
            acc_val[k], acc_due[k] = r, 1
        p = radar.step(k)
        if p is not None:
            pc_st[k], pc_v[k], pc_sig[k] = p
    kind = KINDS.get(act.kind)
    if kind is None:
        raise InputError(f"the C plant has no actuator of kind {act.kind!r}")
    env = {
        "p_max_w": getattr(act, "p_max_w", 0.0),
        "v_max_mps": getattr(act, "v_max_mps", 0.0),
        "pyro_stroke_m": getattr(act, "pyro_stroke_m", 0.0),
        "pyro_time_s": getattr(act, "pyro_time_s", 0.0),
        "pyro_stall_n": getattr(act, "pyro_stall_n", 0.0),
    }
    ints = {
        "n_ticks": n,
        "enc_period": enc.period_ticks,
        "enc_phase": enc.phase,
        "enc_age": enc.age_ticks,
        "cmd_timeout_ticks": CMD_TIMEOUT_TICKS,
        "e2e_budget": des.safety.e2e_error_budget,
        "e2e_window": des.safety.e2e_window_ticks,
        "auth_budget": CMD_AUTH_BUDGET,
        "auth_window": CMD_AUTH_WINDOW_TICKS,
        "fault_from_tick": -1 if fault_from_tick is None else int(fault_from_tick),
        "act_kind": kind,
        "delay_ticks": act.delay_ticks,
        "mode0": act.mode,
        "substeps": stepper.substeps,
        "key_length": len(key),
        "occ_class": occ,
        "occ_cycle": OCCUPANT_CYCLE_TICKS,
    }
    if max(ints["e2e_budget"], ints["auth_budget"]) + 1 > 64:
        raise InputError("the C plant keeps 64 ticks per budget window: a budget above 63 does not fit")
    dbl = {
        "ts_s": ts,
        "enc_q": enc.resolution_m,
        "x_s0": float(stepper.x[IDX["x_s"]]),
        "alpha": act.alpha,
        "df_n": act.df_n,
        "f_min_n": act.f_min_n,
        "f_max_n": act.f_max_n,
        "f_fallback_n": c.f_fallback_n,
        "f0_n": act.f_n,
        "f_start_n": float(eq.f_belt_n),
        **env,
        "f_max_ctrl_n": c.f_max_n,
        "f_belt0_n": float(eq.f_belt_n),
        "cmd_lo_n": float(F_CMD_RANGE_N[0]),
        "cmd_hi_n": float(F_CMD_RANGE_N[1]),
        "occ_mass_kg": occ_kg,
        "x0": stepper.x,
        "rp": stepper.rp,
        "p": model.p,
    }
    layout = _double_inputs(len(stepper.x), len(model.p), len(stepper.rp))
    d = np.concatenate([np.atleast_1d(np.asarray(dbl[name], dtype=np.float64)) for name, _n in layout])
    i = np.array([ints[name] for name in INT_INPUTS], dtype=np.int64)
    head = np.array([len(INT_INPUTS), d.size, n], dtype=np.int64)
    return b"".join(
        [
            IN_MAGIC,
            head.tobytes(),
            i.tobytes(),
            d.tobytes(),
            a.tobytes(),
            acc_val.tobytes(),
            acc_due.tobytes(),
            pc_st.tobytes(),
            pc_v.tobytes(),
            pc_sig.tobytes(),
            bytes(key),
        ]
    )


def read_records(path: Path, nx: int) -> dict:
    """The record file of one plant program run.

    Returns
    -------
    dict
        ``states`` (n, nx), ``f_belt_n`` (n,), ``mode_applied`` (n,), ``lateness_ns`` (n,), ``step_ns``
        (n,: each tick's work, ns), ``pyro_fired_s``, ``rows`` (:data:`ROW_DTYPE`, channels
        :data:`REC_RX` / :data:`REC_TX` / :data:`REC_BUS`), ``counters`` (name -> int,
        :data:`COUNTERS`) and ``last_error``.

    Raises
    ------
    InputError
        Missing, truncated or of another format version.
    """
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"C plant record {path} missing or unreadable: {exc}") from None
    head = np.frombuffer(raw, dtype=np.int64, count=4, offset=8) if len(raw) >= 40 else None
    if head is None or raw[:8] != REC_MAGIC or int(head[0]) != REC_VERSION or int(head[1]) != len(COUNTERS):
        raise InputError(f"C plant record {path}: not a version {REC_VERSION} record of this build")
    n, n_rows = int(head[2]), int(head[3])
    at = 40
    cnt = np.frombuffer(raw, dtype=np.int64, count=len(COUNTERS), offset=at)
    at += 8 * len(COUNTERS)
    last_error = raw[at : at + ERROR_CHARS].split(b"\0", 1)[0].decode(errors="replace")
    at += ERROR_CHARS
    size = at + 8 + 8 * n * nx + 8 * n * 4 + n_rows * ROW_DTYPE.itemsize
    if len(raw) != size:
        raise InputError(f"C plant record {path} is truncated")

    def take(dtype, count):
        nonlocal at
        out = np.frombuffer(raw, dtype=dtype, count=count, offset=at).copy()
        at += out.nbytes
        return out

    fired = float(take(np.float64, 1)[0])
    states = take(np.float64, n * nx).reshape(n, nx)
    f_belt = take(np.float64, n)
    mode = take(np.int64, n)
    late = take(np.int64, n)
    step = take(np.int64, n)
    rows = take(ROW_DTYPE, n_rows)
    return {
        "states": states,
        "f_belt_n": f_belt,
        "mode_applied": mode,
        "lateness_ns": late,
        "step_ns": step,
        "pyro_fired_s": fired,
        "rows": rows,
        "counters": {k: int(v) for k, v in zip(COUNTERS, cnt, strict=True)},
        "last_error": last_error,
    }
