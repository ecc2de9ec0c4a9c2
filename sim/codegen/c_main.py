"""The generated C core as a standalone firmware program on SocketCAN or ``ipc`` (``ab_firmware``).

``templates/ab_main.c.in`` is a small hand-written main around the C core of ``sim.codegen.c_firmware``
(tables, step, codec, E2E: the same sources, the same floating-point flags): it opens a raw CAN FD
socket (``CAN_RAW_FD_FRAMES``) on the interface named on its command line (``--iface IF`` or ``--bus
socketcan:IF``), or joins the ``ipc`` link of ``hil.ipc_bus`` (``--bus ipc:NAME``: a host without vcan),
through the frame I/O shared with the plant program (``templates/ab_canio.h.in``), and runs the core either

* lock-step with the SIL plant node: the SilSync handshake of ``hil.lockstep`` /
  ``hil.node_glue.ctrl_lockstep`` (READY until the plant's tick 0, then per tick the plant's frames,
  one core step, the command frames and SilSyncCtrl, until END), so ``sil --bus vm --controller c``
  closes the loop against the Python plant node over the guest's vcan0; or
* free-running for ``--ticks N`` on absolute 100 us deadlines (``clock_nanosleep`` with
  ``TIMER_ABSTIME`` on ``CLOCK_MONOTONIC`` to ``--spin-us`` before each, then a spin on the clock:
  ``ab_io_wait_until`` in ``templates/ab_clock.h.in``), pinned and at ``SCHED_FIFO`` where granted, recording
  each tick's lateness and the ticks that ended after the next deadline (for a real host or hardware;
  in an emulated guest the timing means nothing).

Either way it writes a record file at the end (:func:`read_records`): what the Python controller
node leaves in its ``ctrl.npz`` (the cycle records of ``sim.loop.firmware_side.FirmwareSide``, every
frame it saw, the core's and the bus's counters), from which ``hil.runner`` builds the same node
result. The program is linked statically (``-static``, libcrypto included) so a busybox guest runs it
as it is.

SecOC: the core is keyed once before the bus opens, from ``--key FILE`` (read as ``rt.secoc.load_key``
reads it: a regular file of hex text, whitespace and one ``0x`` allowed, 16 or 32 bytes; a bad file is
one error line, exit 2, naming the path and never the content) or, without it, ``rt.secoc.TEST_KEY``
from the generated defines. The record's ``key_insecure`` counter says which ran (by value, as
``sim.loop.firmware_side.key_label``); ``--check-key`` keys the core, prints that and exits.
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path
from string import Template

import numpy as np

from rt import core as rt_core
from rt import enums, secoc
from rt.config import Design
from rt.enums import TICK_NS
from rt.errors import InputError
from rt.timing import BUDGET_NS
from sim.codegen import c_firmware
from sim.codegen.c_core import KEY_STATUS
from sim.common import cbuild
from sim.loop.firmware_side import TEST_KEY_LABEL, FirmwareSide

GENERATOR = "sim/codegen/c_main.py"
TEMPLATE = Path(__file__).resolve().parent / "templates" / "ab_main.c.in"
#: the frame I/O of the C node programs (SocketCAN and ipc), hand-written, shared with ``sim.codegen.c_plant``
#: (``.in``: packaged with the templates; written as it is, ``ab_canio.h``)
CANIO = Path(__file__).resolve().parent / "templates" / "ab_canio.h.in"
CANIO_HEADER = "ab_canio.h"
#: the clock it includes (the host floor's too: ``hil.host_floor``), written as it is
CLOCK = Path(__file__).resolve().parent / "templates" / "ab_clock.h.in"
CLOCK_HEADER = "ab_clock.h"
MAIN_SOURCE = "ab_main.c"
PROGRAM = "ab_firmware"
#: the core's floating-point flags (without the shared-object ones), and a static program
CFLAGS = (*c_firmware.CFLAGS, "-static")
#: libraries after the sources: the core's (SecOC's libcrypto, libm). Static libcrypto 3 needs no
#: -lpthread / -ldl on glibc >= 2.34 (both are in libc.a there); they are harmless where they exist
LDLIBS = (*c_firmware.C_LINK_FLAGS, "-lpthread", "-ldl")

#: defaults of the program for use on its own; the SIL runner passes hil.node_glue's values
DEFAULT_TIMEOUT_S = 60.0
DEFAULT_START_TIMEOUT_S = 180.0
DEFAULT_READY_PERIOD_S = 0.05
DEFAULT_RX_MAX = 256
TX_CAPACITY = 8  # sim.loop.firmware_side.FirmwareSide's TxBatch
PENDING_MAX = 1024  # frames held between two core steps; more are dropped and counted
ERROR_CHARS = 128

REC_MAGIC = b"ABFWREC1"
# 2: SecOC's counters (key_insecure, auth_*) and the bus channel; 3: the occupant's counters; 4: the spin
# before each deadline (spin_ns); 5: the mass of the frame that chose the design (occupant_mass_used_dkg)
REC_VERSION = 5
#: record channels of the program (hil.runner maps them to the node's and the bus recorder's): what the
#: core took in, what it produced, and the data frames the program put on the bus (no faults: the same)
REC_RX, REC_TX, REC_BUS = 0, 1, 2
#: the program's counters, in file order (AB_CNT_<NAME> in the C)
COUNTERS = ("rx_e2e_errors", "rx_repeated", "rx_ignored", "tx_errors", "tick_slips", "overruns",
            "faults_seen", "rx_dropped", "precrash_rejected", "ref_source", "bus_tx", "bus_rx",
            "bus_errors", "bus_rx_limited", "ticks", "deadline_overruns", "unrecorded",
            "rows_unrecorded", "cpu", "fifo", "spin_ns", "key_insecure", "auth_rejected", "auth_sign_errors",
            # the core's rejections per rt.secoc status (OK is no rejection), as CCore.auth_rejected_by
            *(f"auth_{n.lower()}" for n in secoc.STATUS_NAMES[1:]),
            # what the core used for the occupant (rt.core: class, source, mass in 0.1 kg or -1, frames)
            "occupant_class", "occupant_source", "occupant_mass_dkg", "occupant_frames", "occupant_rejected",
            "occupant_switches", "occupant_mass_used_dkg")
CYCLE_DTYPE = np.dtype([(n, np.int64) for n in ("tick", "state", "mode", "status", "faults")]
                       + [(n, np.float64) for n in ("f_cmd_n", "a_chest_est_mps2", "a_ref_mps2",
                                                     "deflection_est_m")]
                       + [(n, np.int64) for n in ("t_rx_ns", "t_step_ns", "t_tx_ns", "core_step_ns",
                                                   "lateness_ns")])
ROW_DTYPE = np.dtype([("tick", np.int64), ("channel", np.int64), ("frame_id", np.int64),
                      ("length", np.int64), ("data", np.uint8, (rt_core.FRAME_BYTES,))])


def _out_struct() -> str:
    """``ab_main_out_t``: the C core's output struct, from the one mirror of it in sim.codegen.c_firmware
    (scalars and fixed-length arrays of its C types; anything else is a generator error)."""
    ctype = c_firmware.C_TYPE_NAMES
    lines = []
    for name, t in c_firmware.CoreOut._fields_:
        n = getattr(t, "_length_", None)
        base = t._type_ if n is not None else t
        if base not in ctype:
            raise InputError(f"sim.codegen.c_firmware.CoreOut.{name}: type {t.__name__} has no C mirror "
                             f"in {GENERATOR}")
        lines.append(f"    {ctype[base]} {name}" + (f"[{n}];" if n is not None else ";"))
    body = "\n".join(lines)
    return f"typedef struct {{\n{body}\n}} ab_main_out_t;"


def _defines() -> list[tuple[str, str, str]]:
    rx_capacity = inspect.signature(FirmwareSide).parameters["rx_capacity"].default
    out = [("AB_MAIN_FRAME_BYTES", str(rt_core.FRAME_BYTES), "bytes per frame row (rt.core)"),
           ("AB_MAIN_RX_CAPACITY", str(rx_capacity), "frames per core step (FirmwareSide's RxBatch)"),
           ("AB_MAIN_TX_CAPACITY", str(TX_CAPACITY), ""),
           ("AB_MAIN_PENDING_MAX", str(PENDING_MAX), "frames held between two steps"),
           ("AB_MAIN_ERROR_CHARS", str(ERROR_CHARS), ""),
           ("AB_MAIN_TICK_NS", f"{TICK_NS}LL", "the core's tick (rt.enums)"),
           ("AB_MAIN_BUDGET_NS", f"{BUDGET_NS}LL", "core step budget in real time (rt.timing)"),
           ("AB_MAIN_START_DELAY_NS", "100000000LL", "free-running without --start-ns: tick 0 in 0.1 s"),
           ("AB_MAIN_TIMEOUT_S", repr(DEFAULT_TIMEOUT_S), "lock-step: peer silence that ends the run, s"),
           ("AB_MAIN_READY_PERIOD_S", repr(DEFAULT_READY_PERIOD_S), "READY repeat period, s"),
           ("AB_MAIN_START_TIMEOUT_S", repr(DEFAULT_START_TIMEOUT_S), "lock-step: the plant's start-up, s"),
           ("AB_MAIN_RX_MAX", str(DEFAULT_RX_MAX), "bus reads per receive call"),
           ("AB_MAIN_INITIAL_TICKS", "4096", "lock-step record buffers, grown as needed"),
           ("AB_MAIN_ROWS_PER_TICK", "12", "frame rows reserved per tick (rx, tx, bus)"),
           ("AB_ST_OVERRUN", f"{rt_core.ST_OVERRUN}LL", "rt.core step bit"),
           ("AB_FAULT_OVERRUN", f"{enums.FAULT_OVERRUN}LL", "CtrlStatus_Faults bit"),
           ("AB_STATE_ACTIVE", str(enums.ACTIVE), "CtrlStatus_State")]
    # SecOC key: the published test key and the key-file rules of rt.secoc (parse_key, load_key)
    out += [("AB_MAIN_TEST_KEY", "{" + ", ".join(f"0x{b:02x}u" for b in secoc.TEST_KEY) + "}",
             "rt.secoc.TEST_KEY: published, insecure"),
            ("AB_MAIN_TEST_KEY_LABEL", json.dumps(TEST_KEY_LABEL),
             "how outputs name it (sim.loop.firmware_side)"),
            ("AB_MAIN_KEY_LENGTHS", "{" + ", ".join(f"{n}u" for n in secoc.KEY_LENGTHS) + "}", "key bytes"),
            ("AB_MAIN_KEY_MAX", f"{max(secoc.KEY_LENGTHS)}u", ""),
            ("AB_MAIN_KEY_FILE_MAX", str(secoc.MAX_KEY_FILE_BYTES), "bytes of a key file"),
            ("AB_MAIN_KEY_OK", str(KEY_STATUS.index("OK")), "ab_core_set_key's success")]
    out += [(f"AB_PHASE_{n}", str(getattr(enums, f"PHASE_{n}")), "SilSync*_Phase" * (n == "RUN"))
            for n in ("RUN", "END", "ABORT", "READY")]
    out += [("AB_REC_MAGIC", '"' + REC_MAGIC.decode() + '"', "record file"),
            ("AB_REC_VERSION", f"{REC_VERSION}LL", ""), ("AB_REC_RX", str(REC_RX), "record channels"),
            ("AB_REC_TX", str(REC_TX), ""), ("AB_REC_BUS", str(REC_BUS), "")]
    out += [(f"AB_CNT_{n.upper()}", str(i), "counters, file order" * (i == 0))
            for i, n in enumerate(COUNTERS)]
    out.append(("AB_CNT_N", str(len(COUNTERS)), ""))
    first = COUNTERS.index(f"auth_{secoc.STATUS_NAMES[1].lower()}")
    out += [("AB_CNT_AUTH_BY_STATUS", str(first), "counter of rt.secoc status 1; the others follow"),
            ("AB_MAIN_N_STATUS", str(len(secoc.STATUS_NAMES)), "rt.secoc statuses")]
    return out


def render_main(design: Design) -> str:
    """``ab_main.c`` (it does not depend on the design: the tables are the core's)."""
    defs = "\n".join(f"#define {n} {v}" + (f" /* {why} */" if why else "") for n, v, why in _defines())
    banner = (f"/* Generated by {GENERATOR}: the C core as a CAN FD node on SocketCAN or ipc (lock-step\n"
              " * SIL or free-running on absolute deadlines). Do not edit: edit templates/ab_main.c.in. */")
    return Template(TEMPLATE.read_text(encoding="utf-8")).substitute(
        BANNER=banner, DEFINES=defs, OUT_STRUCT=_out_struct())


def render_sources(design: Design) -> dict[str, str]:
    """Every C file of the firmware program: the core's (``sim.codegen.c_firmware``) plus ``ab_main.c``."""
    files = c_firmware.render_sources(design)
    files[MAIN_SOURCE] = render_main(design)
    files[CANIO_HEADER] = CANIO.read_text(encoding="utf-8")
    files[CLOCK_HEADER] = CLOCK.read_text(encoding="utf-8")
    return files


def build_firmware(design: Design, *, cache: Path | None = None) -> Path:
    """Compile (or take from the cache: ``cache``, default ``sim.common.cbuild.cache_dir()``) the static
    firmware program of ``design``; its path.

    Raises
    ------
    InputError
        No C compiler (``$CC``, default gcc), or the compile or the static link failed (one line: the
        first error; ``sim.common.cbuild``).
    """
    return cbuild.build_program("the C firmware", PROGRAM, render_sources(design),
                                (*c_firmware.SOURCES, MAIN_SOURCE), CFLAGS, LDLIBS, folder=cache,
                                explain=_explain)


def _explain(stderr: str) -> str | None:
    if c_firmware.libcrypto_missing(stderr):
        return ("the C firmware needs OpenSSL 3 libcrypto's headers and static library "
                "(libcrypto.a) for SecOC (Debian/Ubuntu: apt-get install libssl-dev)")
    return None


def read_records(path: Path) -> dict:
    """The record file of one firmware run.

    Returns
    -------
    dict
        ``cycles`` (structured array, :data:`CYCLE_DTYPE`: per core step the fields of
        ``sim.loop.firmware_side.RECORD_FIELDS`` plus ``core_step_ns`` and ``lateness_ns``, ns),
        ``rows`` (:data:`ROW_DTYPE`: every frame seen, channel :data:`REC_RX` / :data:`REC_TX` /
        :data:`REC_BUS`),
        ``counters`` (name -> int, :data:`COUNTERS`) and ``last_error`` (the bus's latest error).

    Raises
    ------
    InputError
        Missing, truncated or of another format version.
    """
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"C firmware record {path} missing or unreadable: {exc}") from None
    head = np.frombuffer(raw, dtype=np.int64, count=5, offset=8) if len(raw) >= 48 else None
    if head is None or raw[:8] != REC_MAGIC or int(head[0]) != REC_VERSION or int(head[1]) != len(COUNTERS):
        raise InputError(f"C firmware record {path}: not a version {REC_VERSION} record of this build")
    n_cyc, n_rows, n_err = (int(x) for x in head[2:5])
    at = 48
    counters = np.frombuffer(raw, dtype=np.int64, count=len(COUNTERS), offset=at)
    at += 8 * len(COUNTERS)
    last_error = raw[at:at + n_err].split(b"\0", 1)[0].decode(errors="replace")
    at += n_err
    if len(raw) != at + n_cyc * CYCLE_DTYPE.itemsize + n_rows * ROW_DTYPE.itemsize:
        raise InputError(f"C firmware record {path} is truncated")
    cycles = np.frombuffer(raw, dtype=CYCLE_DTYPE, count=n_cyc, offset=at)
    rows = np.frombuffer(raw, dtype=ROW_DTYPE, count=n_rows, offset=at + n_cyc * CYCLE_DTYPE.itemsize)
    return {"cycles": cycles.copy(), "rows": rows.copy(),
            "counters": {k: int(v) for k, v in zip(COUNTERS, counters, strict=True)},
            "last_error": last_error}
