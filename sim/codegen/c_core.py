"""Generate ``ab_core.c``: the whole firmware step of ``rt.core.Core`` in C (double build).

The file is ``templates/ab_core.c.in`` with three parts filled in from the design, the DBC's frame
tables and the ``rt`` modules that define each number (no number is copied by hand):

* ``#define``s: the ``ST_*`` step bits, ``MAX_CATCHUP_TICKS``, ``V_HOLD_MPS`` and the PreCrash
  plausibility limits (``rt.core``), states, modes, fault bits, pyro and PreCrash values
  (``rt.enums``, the DBC's value tables), the E2E statuses (``rt.e2e``) and the alive-counter window
  of ``rt.codec.FrameCodec``'s default, the rx streams (``rt.state_machine``), and the design's
  safety, sensor and actuator numbers, each computed with the same double expression as the ``rt``
  class that uses it;
* the codec of the frames the core uses (``rt.core``'s signal lists): per rx frame the E2E check of
  ``rt.codec`` (length, CRC8, alive counter) and the physical values from cantools' C unpacker with
  the scaling ``rt.codec`` applies (``raw / (1/scale)`` where 1/scale is an integer), per tx frame
  the raw values rounded half to even and saturated as ``rt.codec`` does (cantools' encoders do
  not saturate), packed by cantools and protected by ``ab_e2e_protect``.

* SecOC (``templates/ab_core_secoc.c.in``, ``rt.secoc``'s layout, freshness rule and statuses as
  defines, the secured frames and data IDs from the frame tables): verify before the E2E decode,
  sign after the encode, HMAC-SHA-256 from OpenSSL 3 libcrypto with the key set once
  (``ab_core_set_key``).

The C entry points (``ab_core_configure``, ``ab_core_set_key``, ``ab_core_activate``, ``ab_core_deactivate``,
``ab_core_trigger``, ``ab_core_step``) and their contract are in the template; ``sim.codegen.c_firmware``
builds and calls them.
"""

from __future__ import annotations

import hashlib
import inspect
import math
from pathlib import Path
from string import Template

from rt import core as rt_core
from rt import e2e, enums
from rt import observer as rt_observer
from rt import secoc as rt_secoc
from rt import state_machine as rt_sm
from rt.codec import FrameCodec, raw_limits
from rt.errors import InputError
from sim.codegen.c_literals import c_double as _d

GENERATOR = "sim/codegen/c_core.py"
TEMPLATES = Path(__file__).resolve().parent / "templates"

_KINDS = {"ideal": 0, "semi-active": 1}  # anything else is a motor (rt.core)
#: ab_core_set_key's return codes (index = value; sim.codegen.c_firmware reads them from here)
KEY_STATUS = ("OK", "LENGTH", "CRYPTO")


def _lit(x: float) -> str:
    """C double literal; infinities as math.h's INFINITY (an actuator limit the kind does not have)."""
    x = float(x)
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return _d(x)


def _snake(name: str) -> str:
    """cantools' C name of a frame or signal (the same function its generator uses)."""
    from cantools.database.can.c_source import camel_to_snake_case

    return camel_to_snake_case(name)


def _ctype(sig: tuple) -> str:
    """The cantools struct field type of a signal (its length rounded up to 8/16/32/64 bits)."""
    n = next(b for b in (8, 16, 32, 64) if sig[2] <= b)
    return f"{'int' if sig[3] else 'uint'}{n}_t"


def _frames() -> dict[str, dict]:
    from rt._generated.frames import FRAMES

    return {f["name"]: f for f in FRAMES}


def _e2e_length(f: dict) -> int:
    """Bytes the frame's E2E CRC covers (the table's ``e2e_length``; the length if it has none)."""
    return int(f.get("e2e_length", f["length"]))


def _secoc_signals(f: dict) -> tuple[str, ...]:
    """A secured frame's freshness and MAC signals (written by SecOC after the encode, not the core)."""
    return (f"{f['name']}_Freshness", f"{f['name']}_MAC") if f.get("secured") else ()


#: the core's frames in slot order: rx streams first (rt.core.RX_SIGNALS), then its tx frames
def _core_frames() -> tuple[str, ...]:
    return (*rt_core.RX_SIGNALS, *rt_core.TX_SIGNALS)


def _secoc_slots(frames: dict) -> dict[str, int]:
    """Secured frame of the core -> its slot (index into the C's freshness state), checked against
    rt.secoc's layout: SECURED_LENGTH bytes, the CRC over the authentic PDU, the freshness and MAC
    signals where rt.secoc reads and writes them, a 16-bit data ID."""
    s = rt_secoc
    ids = rt_secoc.secured_data_ids(frames.values())
    slots = {}
    for name in _core_frames():
        f = frames[name]
        if int(f["frame_id"]) not in ids:
            continue
        sigs = {g[0]: g for g in f["signals"]}
        fv, mac = _secoc_signals(f)
        want = {fv: (8 * s.FV_OFFSET, s.FV_TRUNC_BITS), mac: (8 * s.MAC_OFFSET, 8 * s.MAC_BYTES)}
        got = {k: (sigs[k][1], sigs[k][2]) if k in sigs else None for k in want}
        if int(f["length"]) != s.SECURED_LENGTH or _e2e_length(f) != s.AUTHENTIC_LENGTH or got != want:
            raise InputError(f"secured frame {name!r}: length {f['length']}, e2e_length {_e2e_length(f)}, "
                             f"SecOC signals {got}; rt.secoc needs {s.SECURED_LENGTH}, "
                             f"{s.AUTHENTIC_LENGTH}, {want}")
        slots[name] = len(slots)
    return slots


def _secoc_defines(frames: dict) -> list[tuple[str, str, str]]:
    """rt.secoc's layout, freshness rule and statuses; the core's secured slots."""
    s = rt_secoc
    did, pdu, fv = 0x1234, bytes(range(1, 1 + s.AUTHENTIC_LENGTH)), 0x0102030405060708
    msg = s.mac_input(did, pdu, fv)
    fv_bytes = len(msg) - 2 - s.AUTHENTIC_LENGTH
    if msg != did.to_bytes(2, "big") + pdu + fv.to_bytes(fv_bytes, "big"):
        raise InputError("rt.secoc's MAC input is no longer data ID | PDU | freshness, big-endian: "
                         "update ab_core_secoc.c.in")
    slots = _secoc_slots(frames)
    out = [("AB_SECOC_SECURED_LENGTH", str(s.SECURED_LENGTH), "rt.secoc: bytes of a secured frame"),
           ("AB_SECOC_AUTHENTIC_LENGTH", str(s.AUTHENTIC_LENGTH), "the E2E-protected PDU"),
           ("AB_SECOC_FV_OFFSET", str(s.FV_OFFSET), "truncated freshness byte"),
           ("AB_SECOC_FV_MASK", f"{(1 << s.FV_TRUNC_BITS) - 1}u", "its bits"),
           ("AB_SECOC_MAC_OFFSET", str(s.MAC_OFFSET), "truncated MAC"),
           ("AB_SECOC_MAC_BYTES", str(s.MAC_BYTES), ""),
           ("AB_SECOC_FV_BYTES", str(fv_bytes), "full freshness value in the MAC input"),
           ("AB_SECOC_MSG_BYTES", str(len(msg)), "MAC input: data ID, PDU, freshness"),
           ("AB_SECOC_TAG_BYTES", str(hashlib.sha256().digest_size), "HMAC-SHA-256 tag"),
           ("AB_SECOC_FV_AHEAD_TICKS", f"{s.FV_AHEAD_TICKS}LL", "sender's clock ahead of ours, ticks"),
           ("AB_SECOC_ACCEPT_TICKS", f"{s.ACCEPT_TICKS}LL", "oldest accepted frame, ticks back"),
           ("AB_SECOC_KEY_LENGTH_A", f"{s.KEY_LENGTHS[0]}u", "key bytes"),
           ("AB_SECOC_KEY_LENGTH_B", f"{s.KEY_LENGTHS[-1]}u", ""),
           ("AB_SECOC_N_STATUS", str(len(s.STATUS_NAMES)), "")]
    if len(s.KEY_LENGTHS) not in (1, 2):
        raise InputError(f"rt.secoc.KEY_LENGTHS {s.KEY_LENGTHS}: ab_core_set_key takes one or two lengths")
    for k, name in enumerate(s.STATUS_NAMES):
        if getattr(s, f"SECOC_{name}") != k:
            raise InputError(f"rt.secoc.STATUS_NAMES[{k}] is {name!r} but SECOC_{name} is not {k}")
        out.append((f"AB_SECOC_{name}", str(k), "verify/sign statuses" * (k == 0)))
    out += [(f"AB_KEY_{n}", str(k), "ab_core_set_key" * (k == 0)) for k, n in enumerate(KEY_STATUS)]
    out.append(("AB_SECOC_N_SLOTS", str(max(1, len(slots))), "secured frames of the core (>= 1 for C)"))
    out += [(f"AB_SECOC_SLOT_{_snake(n).upper()}", str(slots.get(n, "(-1)")), "-1: not secured" * (i == 0))
            for i, n in enumerate(_core_frames())]
    return out


def _secoc(frames: dict) -> str:
    """The SecOC part of ab_core.c (its template) and the rx stream -> slot table."""
    slots = _secoc_slots(frames)
    ids = [int(frames[n]["e2e_data_id"]) for n in slots] or [0]
    tpl = Template((TEMPLATES / "ab_core_secoc.c.in").read_text(encoding="utf-8"))
    by_stream = {v: n for n, v in _stream_values().items()}
    if sorted(by_stream) != list(range(len(by_stream))):
        raise InputError(f"rx streams {sorted(by_stream)} are not 0..{len(by_stream) - 1}")
    row = ", ".join(f"AB_SECOC_SLOT_{_snake(by_stream[k]).upper()}" for k in sorted(by_stream))
    return (tpl.substitute(SECOC_DATA_IDS=", ".join(f"0x{i:04X}u" for i in ids))
            + f"\n/* rx stream (AB_STREAM_*) -> its SecOC slot, -1: not secured */\n"
            f"static const int ab_core_stream_slot[AB_CORE_N_STREAMS] = {{{row}}};\n")


def _defines(d) -> list[tuple[str, str, str]]:
    s, sen, act = d.safety, d.sensors, d.actuator
    frames = _frames()
    max_lost = inspect.signature(FrameCodec).parameters["max_lost"].default
    out = [(f"AB_{k}", str(getattr(rt_core, k)), "rt.core step bit" if i == 0 else "")
           for i, k in enumerate(sorted((k for k in vars(rt_core) if k.startswith("ST_")),
                                        key=lambda k: getattr(rt_core, k)))]
    out += [("AB_CORE_MAX_CATCHUP_TICKS", str(rt_core.MAX_CATCHUP_TICKS), "missed ticks predicted across"),
            ("AB_CORE_FRAME_BYTES", str(rt_core.FRAME_BYTES), "bytes per rx/tx row"),
            ("AB_CORE_V_HOLD_MPS", _lit(rt_core.V_HOLD_MPS), "a brake below this pay-out speed holds, m/s"),
            ("AB_CORE_V_CLOSE_MAX_MPS", _lit(rt_core.V_CLOSE_MAX_MPS), "plausible PreCrash speed, m/s"),
            ("AB_CORE_SIGMA_MAX_MPS", _lit(rt_core.SIGMA_MAX_MPS), "plausible PreCrash sigma, m/s")]
    for name in ("INIT", "STANDBY", "ACTIVE", "SAFE"):
        out.append((f"AB_STATE_{name}", str(getattr(enums, name)), "CtrlStatus_State" * (name == "INIT")))
    for name in ("OFF", "STANDBY", "ACTIVE", "SAFE"):
        out.append((f"AB_MODE_{name}", str(getattr(enums, f"MODE_{name}")), ""))
    out += [("AB_PYRO_HOLD", str(enums.PYRO_HOLD), ""), ("AB_PYRO_FIRE", str(enums.PYRO_FIRE), ""),
            ("AB_PRECRASH_VALID", str(enums.PRECRASH_VALID), "PreCrash_Status"),
            ("AB_OCCUPANT_VALID", str(enums.OCCUPANT_VALID), "OccupantClass_Status")]
    for i, name in enumerate(enums.FAULT_NAMES):
        bit = getattr(enums, "FAULT_" + name)
        out.append((f"AB_FAULT_{name}", f"{bit}LL", "CtrlStatus_Faults" * (i == 0)))
    out.append(("AB_FAULTS_INFO", f"{rt_sm.FAULTS_INFO}LL", "faults reported only (no SAFE)"))
    out += _secoc_defines(frames)
    for name in ("OK", "REPEATED", "OK_SOME_LOST", "WRONG_SEQUENCE", "ERROR_CRC", "ERROR_LENGTH"):
        out.append((f"AB_E2E_{name}", str(getattr(e2e, f"E2E_{name}")), "rt.e2e" if name == "OK" else ""))
    out += [("AB_CORE_MAX_DELTA", str(1 + int(max_lost)), "alive-counter step still OK_SOME_LOST"),
            ("AB_STREAM_ACCEL", str(rt_sm.STREAM_ACCEL), "rx streams"),
            ("AB_STREAM_ENCODER", str(rt_sm.STREAM_ENCODER), ""),
            ("AB_STREAM_ACTUATOR", str(rt_sm.STREAM_ACTUATOR), ""),
            ("AB_STREAM_PRECRASH", str(rt_core.STREAM_PRECRASH), ""),
            ("AB_STREAM_OCCUPANT", str(rt_core.STREAM_OCCUPANT), ""),
            ("AB_CORE_N_STREAMS", str(1 + max(_stream_values().values())), ""),
            ("AB_CORE_MAX_RX_SIGNALS", str(max(len(v) for v in rt_core.RX_SIGNALS.values())), "")]
    for name in ("ActuatorCmd", "CtrlStatus"):
        up = _snake(name).upper()
        cyc = int(frames[name]["cycle_ticks"])
        if cyc < 1:
            raise InputError(f"frame {name!r} has cycle_ticks {cyc}, needs >= 1")
        out += [(f"AB_CORE_CYCLE_{up}", str(cyc), f"{name} every ... ticks"),
                (f"AB_CORE_LENGTH_{up}", str(int(frames[name]["length"])), "bytes")]
    # the state machine's numbers, as rt.state_machine.StateMachine computes them
    out += [("AB_CORE_DETECT_DV_MPS", _lit(s.crash_detect_dv_mps), "crash: velocity change in window, m/s"),
            ("AB_CORE_N_WIN", str(s.crash_detect_window_ticks // sen.accel_period_ticks), "a_veh samples"),
            ("AB_CORE_ACCEL_PERIOD_S", _lit(sen.accel_period_ticks * d.ts_s), "a_veh sample period, s"),
            ("AB_CORE_DETECT_DELAY_TICKS", str(s.crash_detect_delay_ticks), ""),
            ("AB_CORE_ARMED_N", str(s.crash_detect_armed_window_ticks // sen.accel_period_ticks),
             "armed rule: newest a_veh samples (0: never armed)"),
            ("AB_CORE_ARMED_DV_MPS", _lit(s.crash_detect_armed_dv_mps), "armed rule: speed lost, m/s"),
            ("AB_CORE_PRECRASH_ARM_MPS", _lit(s.precrash_arm_mps), "a PreCrash closing speed that arms, m/s"),
            # rt.observer.AccelAge: the crash sensor's stated delay made up for
            ("AB_CORE_ACCEL_DELAY_S", _lit(sen.accel_delay_s), "crash sensor's stated delay, s"),
            ("AB_CORE_AGE_GAP_TICKS", str(rt_observer.AccelAge.MAX_GAP_PERIODS * sen.accel_period_ticks),
             "longest sample gap with a slope, ticks"),
            ("AB_CORE_ENCODER_TIMEOUT_TICKS", str(s.encoder_timeout_ticks), ""),
            ("AB_CORE_ACCEL_TIMEOUT_TICKS", str(s.accel_timeout_ticks), ""),
            ("AB_CORE_ACTUATOR_TIMEOUT_TICKS", str(s.actuator_timeout_ticks), ""),
            ("AB_CORE_E2E_WINDOW_TICKS", f"{s.e2e_window_ticks}LL", ""),
            ("AB_CORE_RING_N", str(s.e2e_error_budget + 1), "E2E errors kept per stream (budget + 1)"),
            ("AB_CORE_RECOVERY_TICKS", str(max(s.encoder_timeout_ticks, s.accel_timeout_ticks,
                                                s.actuator_timeout_ticks, s.e2e_window_ticks)),
             "fault-free ticks before SAFE recovers to STANDBY")]
    # the core's own numbers (rt.core.Core.configure)
    kind = _KINDS.get(act.kind, 2)
    out += [("AB_CORE_KIND_IDEAL", "0", "actuator kinds"), ("AB_CORE_KIND_BRAKE", "1", ""),
            ("AB_CORE_KIND_MOTOR", "2", ""), ("AB_CORE_KIND", str(kind), f"this design's: {act.kind}"),
            ("AB_CORE_F_MEAS_MIN_N", _lit(0.0), "plausible load-cell reading, N (the maximum: a member's)"),
            ("AB_CORE_ALPHA", _lit(math.exp(-2.0 * math.pi * act.bandwidth_hz * d.ts_s)), "device lag/tick"),
            ("AB_CORE_DF_DEV_N", _lit(act.f_rate_max_n_per_s * d.ts_s), "device rate limit per tick, N"),
            ("AB_CORE_ACT_F_MIN_N", _lit(act.f_min_n), "device range, N"),
            ("AB_CORE_ACT_F_MAX_N", _lit(act.f_max_n), ""),
            ("AB_CORE_P_MAX_W", _lit(act.p_max_w), "motor power, W"),
            ("AB_CORE_V_MAX_MPS", _lit(act.v_max_mps), "motor no-load speed, m/s"),
            ("AB_CORE_HAS_PYRO", "1" if act.has_pyro else "0", "a pretensioner fired at detection"),
            ("AB_CORE_PYRO_TICKS", str(int(round(act.pyro_time_s / d.ts_s)) if act.has_pyro else 0), ""),
            ("AB_CORE_PYRO_STALL_N", _lit(act.pyro_stall_n), "pretensioner stall force, N")]
    # the occupant class (rt.core: the OccupantClass frame and the selection of a member)
    frames_by = _frames()
    out += [("AB_CORE_OCC_MASS_MAX_KG", _lit(rt_core.OCCUPANT_MASS_MAX_KG), "plausible mass estimate, kg"),
            ("AB_CORE_OCC_STALE_TICKS",
             f"{rt_core.OCCUPANT_STALE_CYCLES * int(frames_by['OccupantClass']['cycle_ticks'])}LL",
             "an OccupantClass frame is used this long, ticks"),
            ("AB_CORE_OCC_CLASS_VALUES", str(rt_core.OCCUPANT_CLASS_VALUES), "OccupantClass_Class values")]
    out += [(f"AB_OCC_{n.upper()}", str(getattr(rt_core, f"OCC_{n.upper()}")), "occupant source" * (i == 0))
            for i, n in enumerate(("frame", "absent", "stale", "invalid", "unknown"))]
    for i, n in enumerate(rt_core.OCCUPANT_SOURCE_NAMES):
        if getattr(rt_core, f"OCC_{n.split('_')[0].upper()}") != i:
            raise InputError(f"rt.core.OCCUPANT_SOURCE_NAMES[{i}] is {n!r}, not the OCC_* of value {i}")
    return out


def _members(loaded) -> str:
    """The core's members (``rt.core.core_members``): per member the numbers rt.core.Core's ``_use``
    rebinds, the member of each OccupantClass_Class value and the fallback."""
    members, member_of, fb, fb_class = rt_core.core_members(loaded)
    rows = []
    nx_max = max(m.nx for m in members)
    for i, d in enumerate(members):
        c = d.controller
        age = d.reference.precrash_max_age_ticks if d.reference.kind != "table" else 0
        # the row padded to the set's most states: the loop reads only the member's own nx
        c_row = ", ".join(_lit(float(x)) for x in [*d.model.C[0], *[0.0] * (nx_max - d.nx)])
        rows.append(f"    {{ /* member {i}: design sha256 {d.hash} */\n"
                    f"        {_lit(c.f_pretension_n)}, {_lit(c.f_fallback_n)}, {_lit(c.f_min_n)}, "
                    f"{_lit(c.f_max_n)},\n"
                    f"        {_lit(1.25 * c.f_max_n)}, {_lit(float(d.model.u_eq[0]))}, "
                    f"{_lit(float(d.model.u_eq[1]))}, {age}LL, {d.nx},\n"
                    f"        {{{c_row}}}}},")
    of = ", ".join(str(m) for m in member_of)
    return ("/* per member of the design (set): the numbers of its design the core reads (rt.core) */\n"
            "typedef struct {\n"
            "    double f_pretension_n, f_fallback_n; /* STANDBY and SAFE commands, N */\n"
            "    double f_min_n, f_max_n; /* the command's limits, N */\n"
            "    double f_meas_max_n;   /* plausible load-cell reading, N (1.25 f_max_n) */\n"
            "    double f_rewind_n;     /* the rewind spring's pull: the equilibrium force u_eq[0], N */\n"
            "    double a_eq_mps2;      /* u_eq[1] */\n"
            "    int64_t precrash_max_age_ticks; /* PreCrash used if this recent */\n"
            "    int nx;                /* its observer's states (a pay-out bias state is one more) */\n"
            "    double c_row[AB_NX_MAX]; /* the observer's pay-out row C[0] (its first nx) */\n"
            "} ab_core_member_t;\n\n"
            f"#define AB_CORE_N_MEMBERS {len(members)}\n"
            f"#define AB_CORE_FALLBACK_MEMBER {fb}\n"
            f"#define AB_CORE_FALLBACK_CLASS {fb_class}LL /* the class run without a valid frame */\n"
            "static const ab_core_member_t ab_core_members[AB_CORE_N_MEMBERS] = {\n"
            + "\n".join(rows) + "\n};\n"
            "/* OccupantClass_Class value -> member (-1: the design (set) holds no design for it) */\n"
            f"static const int ab_core_member_of_class[AB_CORE_OCC_CLASS_VALUES] = {{{of}}};\n"
            "/* the member the core runs now (in a function with the core c) */\n"
            "#define AB_M (ab_core_members[c->s.member])\n")


def _decoder(name: str, f: dict) -> str:
    """``ab_core_decode_<frame>``: rt.codec's E2E check, then the core's signals into v[]."""
    sn = _snake(name)
    sigs = {s[0]: s for s in f["signals"]}
    lines = [f"static int ab_core_decode_{sn}(ab_core_t *c, const uint8_t *data, int64_t ln, double *v)",
             "{",
             f"    struct activebelt_can_{sn}_t m;",
             f"    int st = ab_core_e2e_check(c, AB_STREAM_{_STREAM[name]}, AB_E2E_DATA_ID_{sn.upper()}, "
             f"{int(f['length'])}u, {_e2e_length(f)}u, data, ln);",
             "    if (st == AB_E2E_OK || st == AB_E2E_OK_SOME_LOST) {",
             f"        (void)activebelt_can_{sn}_unpack(&m, data, {int(f['length'])}u);"]
    for k, sname in enumerate(rt_core.RX_SIGNALS[name]):
        if sname not in sigs:
            raise InputError(f"frame {name!r} has no signal {sname!r}")
        _n, _start, _nbits, _signed, scale, offset, *_ = sigs[sname]
        x = f"(double)m.{_snake(sname)}"
        inv = round(1 / scale) if scale else 0
        if scale == 1:
            expr = x
        elif inv and float(inv) * scale == 1.0 and abs(1 / scale - inv) < 1e-9 * inv:
            expr = f"{x} / {_d(float(inv))}"  # as rt.codec: a raw limit decodes to the DBC's literal
        else:
            expr = f"{x} * {_d(float(scale))}"
        if offset != 0:
            expr += f" + {_d(float(offset))}"
        lines.append(f"        v[{k}] = {expr};")
    lines += ["    }", "    return st;", "}", ""]
    return "\n".join(lines)


def _encoder(name: str, f: dict, tx_index: int) -> str:
    """``ab_core_encode_<frame>``: rt.codec's rounding and saturation, cantools' pack, E2E protect."""
    sn = _snake(name)
    used = rt_core.TX_SIGNALS[name]
    e2e_sigs = (f"{name}_CRC", f"{name}_Counter", *_secoc_signals(f))  # the codec's and SecOC's
    for s in f["signals"]:
        if s[0] not in used and s[0] not in e2e_sigs:
            raise InputError(f"frame {name!r}: signal {s[0]!r} is not set by the core")
    args = ", ".join(f"double v{k}" for k in range(len(used)))
    lines = [f"static void ab_core_encode_{sn}(ab_core_t *c, {args}, uint8_t *out)", "{",
             f"    struct activebelt_can_{sn}_t m;", f"    uint8_t ctr = c->tx_counter[{tx_index}];",
             "    int64_t r;", f"    (void)activebelt_can_{sn}_init(&m);"]
    sigs = {s[0]: s for s in f["signals"]}
    for k, sname in enumerate(used):
        if sname not in sigs:
            raise InputError(f"frame {name!r} has no signal {sname!r}")
        _n, _start, _nbits, _signed, scale, offset, lo, hi, _unit = sigs[sname]
        raw_lo, raw_hi = raw_limits(lo, hi, scale, offset)
        v = f"v{k}"
        expr = v if offset == 0 else f"({v} - {_d(float(offset))})"
        if scale != 1:
            expr = f"{expr} / {_d(float(scale))}"
        lines += [
            f"    if ({_d(float(lo) - abs(scale))} <= {v} && {v} <= {_d(float(hi) + abs(scale))}) {{",
            f"        r = (int64_t)nearbyint({expr}); /* half to even, as Python's round */",
            f"        r = r < {raw_lo}LL ? {raw_lo}LL : r > {raw_hi}LL ? {raw_hi}LL : r;",
            f"    }} else if ({v} != {v}) {{",
            f"        r = {raw_lo}LL;",
            "    } else {",
            f"        r = {v} < {_d(float(lo))} ? {raw_lo}LL : {raw_hi}LL;",
            "    }",
            f"    m.{_snake(sname)} = ({_ctype(sigs[sname])})r;",
        ]
    n = int(f["length"])
    lines += [f"    m.{_snake(name + '_Counter')} = ctr;",
              f"    (void)activebelt_can_{sn}_pack(out, &m, {n}u);",
              f"    ab_e2e_protect(AB_E2E_DATA_ID_{sn.upper()}, out, {_e2e_length(f)}u, ctr);",
              f"    c->tx_counter[{tx_index}] = (uint8_t)(ctr + 1u < AB_E2E_COUNTER_MODULO ? ctr + 1u : 0u);",
              "}", ""]
    return "\n".join(lines)


def _stream_values() -> dict[str, int]:
    """rx frame -> its stream number (rt.state_machine's, rt.core's for PreCrash and OccupantClass)."""
    return {n: getattr(rt_core if k in ("PRECRASH", "OCCUPANT") else rt_sm, f"STREAM_{k}")
            for n, k in _STREAM.items()}


_STREAM = {"BeltEncoder": "ENCODER", "CrashSensor": "ACCEL", "ActuatorStatus": "ACTUATOR",
           "PreCrash": "PRECRASH", "OccupantClass": "OCCUPANT"}


def render_core(loaded) -> str:
    """``ab_core.c`` for a validated design or design set (``rt.config.Design`` / ``DesignSet``; a
    set's shared numbers are its fallback member's, every member's own are in ``ab_core_members``)."""
    from rt.config import DesignSet

    d = loaded.fallback if isinstance(loaded, DesignSet) else loaded
    frames = _frames()
    for name in (*rt_core.RX_SIGNALS, *rt_core.TX_SIGNALS):
        if name not in frames:
            raise InputError(f"the DBC has no frame {name!r}")
    if set(rt_core.RX_SIGNALS) != set(_STREAM):
        raise InputError(f"rt.core's rx frames {sorted(rt_core.RX_SIGNALS)} differ from ab_core.c's")
    defs = "\n".join(f"#define {n} {v}" + (f" /* {why} */" if why else "") for n, v, why in _defines(d))
    codec = "\n".join([*(_decoder(n, frames[n]) for n in rt_core.RX_SIGNALS),
                       *(_encoder(n, frames[n], i) for i, n in enumerate(rt_core.TX_SIGNALS))])
    what = "Design set" if isinstance(loaded, DesignSet) else "Design"
    banner = (f"/* Generated by {GENERATOR}: the firmware step of rt.core.Core in C (double).\n"
              f" * {what} sha256 {loaded.hash}. Mirrors rt/core.py, rt/state_machine.py and rt/codec.py.\n"
              " * Do not edit: regenerate with `activebelt codegen --design FILE --out DIR`. */")
    tpl = Template((TEMPLATES / "ab_core.c.in").read_text(encoding="utf-8"))
    return tpl.substitute(BANNER=banner, DEFINES=defs, MEMBERS=_members(loaded), SECOC=_secoc(frames),
                          CODEC=codec)
