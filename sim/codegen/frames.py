"""Generate ``rt/_generated/frames.py``, the firmware's frame tables, from the DBC.

The firmware (``rt``) must not import cantools, so the DBC is read here, at build time, and
flattened into plain tuples and dicts that ``rt.codec.FrameCodec`` compiles at configure time.
The output is deterministic (no date; floats by ``repr``; frames sorted by ID, signals in DBC file
order) so a test can regenerate it and compare bytes, and it names the DBC's sha256 so a stale
table is detected.

Run ``python -m sim.codegen.frames [--dbc PATH] [--out PATH] [--check]``.

Rules enforced here (an ``InputError`` names the offending frame or signal):
Intel byte order only (Motorola is rejected: the codec packs one little-endian word), integer
signals only (no float, no multiplexing), ``<Frame>_CRC`` at bits 0..7 and ``<Frame>_Counter`` at
bits 8..11, a ``GenMsgCycleTimeUs`` that is a whole number of 100 us core ticks, an ``E2EDataId``
in 0..65535, and DBC min/max representable in the signal's raw bits. A frame with the attribute
``SecOC`` 1 (``secured``) must be ``SECURED_LENGTH`` (12) bytes with ``<Frame>_Freshness`` at bits
64..71 and ``<Frame>_MAC`` at bits 72..95 (unsigned Intel), so every other signal lies in the
authentic PDU, bytes 0..7 (``e2e_length``: the bytes the E2E CRC covers; the frame length for unsecured
frames, which must not have those two signals).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

from rt.errors import InputError
from sim.codegen import write_or_check

REPO = Path(__file__).resolve().parents[2]
DBC_PATH = REPO / "can_dbc" / "activebelt.dbc"
OUT_PATH = REPO / "rt" / "_generated" / "frames.py"
GENERATOR = "sim/codegen/frames.py"
TICK_US = 100  # the firmware core's fixed step: 10 kHz

#: rt.secoc's layout (the generator runs at build time and must not import rt): authentic PDU
#: bytes 0..7, freshness byte 8, MAC bytes 9..11
SECURED_LENGTH = 12
AUTHENTIC_LENGTH = 8
SECOC_SIGNALS = (("Freshness", 64, 8), ("MAC", 72, 24))

SIGNAL_FIELDS = ("name", "start_bit", "length", "is_signed", "scale", "offset", "minimum", "maximum", "unit")


def _attr(msg, name: str):
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    if name not in attrs:
        raise InputError(f"frame {msg.name}: attribute {name} missing")
    return attrs[name].value


def _num(x) -> int | float:
    """Keep integral values as int so the emitted text does not depend on cantools' float/int choice."""
    f = float(x)
    return int(f) if f.is_integer() else f


def _raw_limits(sig) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _frame_table(msg) -> dict:
    if msg.is_extended_frame:
        raise InputError(f"frame {msg.name}: 29-bit IDs are not used on this bus")
    if msg.is_multiplexed():
        raise InputError(f"frame {msg.name}: multiplexed frames are not supported")
    cycle_us = _attr(msg, "GenMsgCycleTimeUs")
    if not isinstance(cycle_us, int) or cycle_us <= 0 or cycle_us % TICK_US:
        raise InputError(f"frame {msg.name}: GenMsgCycleTimeUs {cycle_us!r} is not a positive multiple of "
                         f"{TICK_US} us")
    data_id = _attr(msg, "E2EDataId")
    if not isinstance(data_id, int) or not 0 <= data_id <= 0xFFFF:
        raise InputError(f"frame {msg.name}: E2EDataId {data_id!r} not in 0..65535")
    names = [s.name for s in msg.signals]
    for want, start, length in ((f"{msg.name}_CRC", 0, 8), (f"{msg.name}_Counter", 8, 4)):
        if want not in names:
            raise InputError(f"frame {msg.name}: signal {want} missing")
        s = msg.get_signal_by_name(want)
        if (s.start, s.length, s.is_signed, s.byte_order) != (start, length, False, "little_endian"):
            raise InputError(f"frame {msg.name}: {want} must be unsigned Intel at bit {start}, {length} bits")
    secured = _secured(msg)
    e2e_length = _check_secoc(msg, names, secured)
    signals = []
    for s in msg.signals:
        if s.byte_order != "little_endian":
            raise InputError(f"signal {msg.name}.{s.name}: Motorola (big-endian) byte order is not "
                             "supported; use Intel (@1)")
        if s.is_float:
            raise InputError(f"signal {msg.name}.{s.name}: float signals are not supported")
        if s.start + s.length > 8 * msg.length:
            raise InputError(f"signal {msg.name}.{s.name}: bits {s.start}..{s.start + s.length - 1} outside "
                             f"the {msg.length}-byte payload")
        if s.minimum is None or s.maximum is None or not s.unit:
            raise InputError(f"signal {msg.name}.{s.name}: minimum, maximum and unit are required")
        lo, hi = _raw_limits(s)
        raw_min = (s.minimum - s.offset) / s.scale
        raw_max = (s.maximum - s.offset) / s.scale
        if not (lo - 1e-6 <= min(raw_min, raw_max) and max(raw_min, raw_max) <= hi + 1e-6):
            raise InputError(f"signal {msg.name}.{s.name}: range [{s.minimum}, {s.maximum}] does not fit "
                             f"{s.length} raw bits")
        signals.append((s.name, s.start, s.length, bool(s.is_signed), _num(s.scale), _num(s.offset),
                        _num(s.minimum), _num(s.maximum), s.unit))
    return {
        "name": msg.name,
        "frame_id": msg.frame_id,
        "is_fd": bool(msg.is_fd),
        "length": msg.length,
        "cycle_time_us": cycle_us,
        "cycle_ticks": cycle_us // TICK_US,
        "e2e_data_id": data_id,
        "senders": tuple(msg.senders),
        "sil_only": _sil_only(msg),
        "secured": secured,
        "e2e_length": e2e_length,
        "signals": tuple(signals),
    }


def _sil_only(msg) -> bool:
    """Attribute ``SilOnly`` 1: a SIL test-rig frame, never on a vehicle bus (absent means 0)."""
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    return "SilOnly" in attrs and int(attrs["SilOnly"].value) == 1


def _secured(msg) -> bool:
    """Attribute ``SecOC`` 1: the frame carries a SecOC authenticator (absent means 0)."""
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    return "SecOC" in attrs and int(attrs["SecOC"].value) == 1


def _check_secoc(msg, names: list[str], secured: bool) -> int:
    """The SecOC layout rules (module docstring); returns the E2E-protected length in bytes."""
    own = [f"{msg.name}_{suffix}" for suffix, _, _ in SECOC_SIGNALS]
    if not secured:
        for want in own:
            if want in names:
                raise InputError(f"frame {msg.name}: signal {want} in a frame without SecOC 1")
        return msg.length
    if msg.length != SECURED_LENGTH:
        raise InputError(f"frame {msg.name}: SecOC 1 needs a {SECURED_LENGTH}-byte payload, not {msg.length}")
    for want, (_suffix, start, length) in zip(own, SECOC_SIGNALS, strict=True):
        if want not in names:
            raise InputError(f"frame {msg.name}: SecOC 1 needs signal {want}")
        s = msg.get_signal_by_name(want)
        if (s.start, s.length, s.is_signed, s.byte_order) != (start, length, False, "little_endian"):
            raise InputError(f"frame {msg.name}: {want} must be unsigned Intel at bit {start}, {length} bits")
    # every other signal then lies in bytes 0..7: the two fill bytes 8..11, and cantools' strict
    # load refuses overlapping signals
    return AUTHENTIC_LENGTH


def _choices(msg) -> dict:
    return {s.name: tuple((int(k), str(v)) for k, v in sorted(s.choices.items()))
            for s in msg.signals if s.choices}


def load_tables(dbc_path: Path = DBC_PATH) -> tuple[tuple[dict, ...], dict, str]:
    """Read the DBC strictly with cantools and return (FRAMES, CHOICES, sha256 hex of the file)."""
    import cantools  # build-time only

    dbc_path = Path(dbc_path)
    try:
        blob = dbc_path.read_bytes()
        db = cantools.database.load_file(str(dbc_path), strict=True, sort_signals=None)
    except OSError as exc:
        raise InputError(f"cannot read DBC {dbc_path}: {exc.strerror or exc}") from None
    except Exception as exc:  # cantools raises several parse error types
        raise InputError(f"DBC {dbc_path} does not load: {str(exc).splitlines()[0] if str(exc) else exc!r}") \
            from None
    msgs = sorted(db.messages, key=lambda m: m.frame_id)
    frames = tuple(_frame_table(m) for m in msgs)
    choices = {m.name: _choices(m) for m in msgs}
    return frames, choices, hashlib.sha256(blob).hexdigest()


def render(dbc_path: Path = DBC_PATH) -> str:
    """The text of ``rt/_generated/frames.py`` for this DBC."""
    frames, choices, sha = load_tables(dbc_path)
    try:
        shown = Path(dbc_path).resolve().relative_to(REPO).as_posix()
    except ValueError:
        shown = Path(dbc_path).name
    lines = [
        f"# Generated by {GENERATOR} from {shown}; do not edit: change the DBC and run",
        f"# `python -m sim.codegen.frames`. DBC sha256 {sha}",
        '"""Frame and signal tables for the firmware codec (``rt.codec``), generated from the DBC.',
        "",
        "FRAMES: one dict per frame, sorted by frame ID; ``signals`` in DBC order, each a tuple",
        f"{SIGNAL_FIELDS!r}.",
        "``sil_only``: the DBC attribute SilOnly 1 (a SIL test-rig frame, never on a vehicle bus).",
        "``secured``: the DBC attribute SecOC 1 (a SecOC authenticator in bytes 8..11, ``rt.secoc``);",
        "``e2e_length``: the bytes the E2E CRC covers (the authentic PDU; the length if not secured).",
        "Units: scale/offset/minimum/maximum in the signal's unit; cycle_time_us in microseconds;",
        f"cycle_ticks in {TICK_US} us core ticks. CHOICES: frame -> signal -> ((raw value, label), ...).",
        '"""',
        "",
        f"GENERATOR = {GENERATOR!r}",
        f"DBC_FILE = {shown!r}",
        f"DBC_SHA256 = {sha!r}",
        f"TICK_US = {TICK_US!r}",
        f"SIGNAL_FIELDS = {SIGNAL_FIELDS!r}",
        "",
        "FRAMES = (",
    ]
    for f in frames:
        lines.append("    {")
        for key in ("name", "frame_id", "is_fd", "length", "cycle_time_us", "cycle_ticks", "e2e_data_id",
                    "senders", "sil_only", "secured", "e2e_length"):
            val = f[key]
            if key == "frame_id":
                text = f"0x{val:03X}"
            else:
                text = f"0x{val:04X}" if key == "e2e_data_id" else repr(val)
            lines.append(f"        {key!r}: {text},")
        lines.append("        'signals': (")
        lines.extend(f"            {s!r}," for s in f["signals"])
        lines.append("        ),")
        lines.append("    },")
    lines.append(")")
    lines.append("")
    lines.append("CHOICES = {")
    for fname, sigs in choices.items():
        lines.append(f"    {fname!r}: {{")
        for sname, vals in sigs.items():
            lines.append(f"        {sname!r}: (")
            lines.extend(f"            {v!r}," for v in vals)
            lines.append("        ),")
        lines.append("    },")
    lines.append("}")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.codegen.frames", description=__doc__.splitlines()[0])
    ap.add_argument("--dbc", type=Path, default=DBC_PATH, help="DBC file (default: %(default)s)")
    ap.add_argument("--out", type=Path, default=OUT_PATH, help="output module (default: %(default)s)")
    ap.add_argument("--check", action="store_true", help="exit 1 if the output is not up to date")
    args = ap.parse_args(argv)
    try:
        text = render(args.dbc)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return write_or_check(args.out, text.encode("utf-8"), args.check)


if __name__ == "__main__":
    raise SystemExit(main())
