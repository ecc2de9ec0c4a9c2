"""Allocation-free frame codec with E2E protection for the 10 kHz core.

``FrameCodec`` compiles the generated DBC tables (``rt._generated.frames``) at configure time into
one straight-line Python function per frame and direction (constants inlined, CRC unrolled), because
in CPython the interpretive overhead of a generic per-signal loop costs as much as the work itself.
At run time ``decode``/``encode`` do integer and float arithmetic on one Python int holding the
little-endian payload, write through a cached ``memoryview`` of the caller's float64 buffer (about
half the cost of numpy item assignment), never raise, and return status codes.

Frame layout (docs/ARCHITECTURE.md): byte 0 CRC8 SAE-J1850 over the 16-bit E2E data ID (low byte
first) then bytes 1..e2e_length-1; byte 1 bits 0..3 alive counter 0..14; Intel signals. For an
unsecured frame ``e2e_length`` is its length; a secured frame (table ``secured``, the DBC's
``SecOC 1``) is 12 bytes whose CRC covers the authentic PDU, bytes 0..7 (``e2e_length`` 8), and
whose bytes 8..11 hold the SecOC freshness and MAC. The codec does not do SecOC (``rt.secoc`` does:
verify before decode, sign after encode): encode leaves bytes 8..11 zero and does not take the
``<Frame>_Freshness`` / ``<Frame>_MAC`` values; decode requires the full 12 bytes and reports
those two signals' raw values like any other.

E2E receive check, after AUTOSAR E2E profile 1 (``E2E_P01Check``), per frame, with
``delta = (counter - last_counter) mod 15``:

* ID unknown -> ``E2E_UNKNOWN_ID``; length wrong -> ``E2E_ERROR_LENGTH``; CRC wrong ->
  ``E2E_ERROR_CRC``; caller's buffers unusable -> ``E2E_ERROR_ARGUMENT``. In all these ``out`` and
  the counter state are untouched.
* first CRC-valid frame after configure/``reset`` -> ``E2E_OK`` (profile 1's INITIAL).
* delta 0 -> ``E2E_REPEATED``; delta 1 -> ``E2E_OK``; delta 2..1+max_lost -> ``E2E_OK_SOME_LOST``;
  a larger delta, or the never-sent counter 15, -> ``E2E_WRONG_SEQUENCE``.
* Unlike profile 1 (which keeps its reference until re-synchronised), a wrong sequence takes the
  received counter as the new reference at once (counter 15 excepted), so one glitch costs one
  frame; how many bad frames to tolerate is the state machine's decision (as in profile 4's E2E
  state machine), not the codec's.
* For every CRC-valid frame (statuses 0..3) ``out`` is written; the caller decides whether to use
  repeated or out-of-sequence data. A frame that never arrives has no status here: the core's
  state machine notices the silence itself (the ``*_STALE`` fault bits, ``rt.state_machine``).

The status codes are defined in ``rt.e2e`` and re-exported here.

Encode rounds each physical value to the raw integer with Python's ``round`` of
``(value - offset) / scale`` (half to even, exactly as cantools does), saturates the raw value to the
raw integers inside the DBC [minimum, maximum] (``ENC_CLAMPED``; so a value within half an LSB of a
limit is not "clamped"), sends NaN as the signal's minimum (``ENC_NAN``; for ``f_cmd_n`` that is
0 N, the safe value), and sets the alive counter (0..14, +1 per encoded frame) and the CRC.

Decode computes ``raw / (1/scale)`` where 1/scale is an integer (all signals of this DBC), so a
raw limit decodes to exactly the DBC's minimum/maximum literal; otherwise ``raw * scale + offset``.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from rt._generated.frames import FRAMES
from rt.e2e import (  # noqa: F401 (the status codes are re-exported: rt.codec is where callers look)
    E2E_ERROR_ARGUMENT,
    E2E_ERROR_CRC,
    E2E_ERROR_LENGTH,
    E2E_OK,
    E2E_OK_SOME_LOST,
    E2E_REPEATED,
    E2E_UNKNOWN_ID,
    E2E_WRONG_SEQUENCE,
    ENC_CLAMPED,
    ENC_ERROR_ARGUMENT,
    ENC_NAN,
    ENC_OK,
    TABLE,
    XOR_OUT,
    data_id_state,
)

COUNTER_MODULO = 15  # alive counter 0..14; 15 is never sent
_U64 = struct.Struct("<Q")
_U64_ZERO32 = struct.Struct("<QI")  # a secured frame: the authentic PDU, then bytes 8..11 zero
_CAUGHT = (TypeError, ValueError, IndexError, OverflowError, AttributeError, KeyError)


def _float_view(buf):
    """Writable 1-D float64 memoryview of ``buf``, or None."""
    try:
        mv = memoryview(buf)
    except TypeError:
        return None
    if mv.format != "d" or mv.ndim != 1 or mv.readonly:
        return None
    return mv


def raw_limits(lo, hi, scale, offset) -> tuple[int, int]:
    """Raw integers whose physical values lie within [lo, hi] (scale > 0 per the generator)."""
    a, b = (lo - offset) / scale, (hi - offset) / scale
    a, b = min(a, b), max(a, b)
    return math.ceil(a - 1e-9), math.floor(b + 1e-9)


def _e2e_length(f: dict) -> int:
    """Bytes the CRC covers (tables without the key, e.g. a test's, are unsecured: the length)."""
    return int(f.get("e2e_length", f["length"]))


def _secoc_signals(f: dict) -> tuple[str, ...]:
    """Names of the SecOC signals of a secured frame (left to ``rt.secoc`` on encode)."""
    return (f"{f['name']}_Freshness", f"{f['name']}_MAC") if f.get("secured") else ()


def _decoder_source(f: dict, idx: int, max_delta: int) -> str:
    """Source of ``dec_<idx>(data, length, out) -> status`` for frame ``f`` (out: float64 memoryview)."""
    n, sigs, name = f["length"], f["signals"], f["name"]
    ne = _e2e_length(f)
    c0 = data_id_state(f["e2e_data_id"])
    lines = [
        f"def dec_{idx}(data, length, out, rx=rx, t=TABLE):",
        f"    if length != {n}:",
        f"        return {E2E_ERROR_LENGTH}",
        "    have = len(data)",
        f"    if have < {n}:",
        f"        return {E2E_ERROR_LENGTH}",
        f"    if len(out) < {len(sigs)}:",
        f"        return {E2E_ERROR_ARGUMENT}",
        f"    c = t[{c0} ^ data[1]]",
    ]
    lines += [f"    c = t[c ^ data[{i}]]" for i in range(2, ne)]
    lines += [
        f"    c ^= {XOR_OUT}",
        "    if c != data[0]:",
        f"        return {E2E_ERROR_CRC}",
        f"    w = int.from_bytes(data if have == {n} else data[:{n}], 'little')",
        "    ctr = (w >> 8) & 15",
        f"    last = rx[{idx}]",
        f"    if ctr >= {COUNTER_MODULO}:",
        f"        status = {E2E_WRONG_SEQUENCE}",
        "    else:",
        f"        rx[{idx}] = ctr",
        "        if last < 0:",
        f"            status = {E2E_OK}",
        "        else:",
        f"            d = (ctr - last) % {COUNTER_MODULO}",
        f"            status = {E2E_OK} if d == 1 else ({E2E_REPEATED} if d == 0 else "
        f"({E2E_OK_SOME_LOST} if d <= {max_delta} else {E2E_WRONG_SEQUENCE}))",
    ]
    for k, (sname, start, nbits, signed, scale, offset, *_rest) in enumerate(sigs):
        if sname == f"{name}_CRC":
            lines.append(f"    out[{k}] = c")
            continue
        if sname == f"{name}_Counter":
            lines.append(f"    out[{k}] = ctr")
            continue
        lines.append(f"    x = (w >> {start}) & {(1 << nbits) - 1}")
        if signed:
            lines.append(f"    if x >= {1 << (nbits - 1)}:")
            lines.append(f"        x -= {1 << nbits}")
        inv = round(1 / scale) if scale else 0
        if scale == 1:
            expr = "x"
        elif inv and float(inv) * scale == 1.0 and abs(1 / scale - inv) < 1e-9 * inv:
            # x / 100000 is the double nearest the decimal value (x * 1e-05 may be 1 ulp off), so
            # a raw limit decodes to exactly the DBC's minimum/maximum literal
            expr = f"x / {float(inv)!r}"
        else:
            expr = f"x * {float(scale)!r}"
        if offset != 0:
            expr += f" + {float(offset)!r}"
        lines.append(f"    out[{k}] = {expr}")
    lines.append("    return status")
    return "\n".join(lines) + "\n"


def _encoder_source(f: dict, idx: int) -> str:
    """Source of ``enc_<idx>(values, out) -> status`` for frame ``f`` (values: float64 memoryview)."""
    n, sigs, name = f["length"], f["signals"], f["name"]
    ne = _e2e_length(f)
    skip = (f"{name}_CRC", f"{name}_Counter", *_secoc_signals(f))
    c0 = data_id_state(f["e2e_data_id"])
    lines = [
        f"def enc_{idx}(values, out, tx=tx, t=TABLE, pack=pack, pack12=pack12):",
        f"    if len(out) < {n} or len(values) < {len(sigs)}:",
        f"        return {ENC_ERROR_ARGUMENT}",
        f"    st = {ENC_OK}",
        f"    ctr = tx[{idx}]",
        "    w = ctr << 8",
    ]
    for k, (sname, start, nbits, _signed, scale, offset, lo, hi, _unit) in enumerate(sigs):
        if sname in skip:
            continue
        raw_lo, raw_hi = raw_limits(lo, hi, scale, offset)
        expr = "v" if offset == 0 else f"(v - {float(offset)!r})"
        if scale != 1:
            expr = f"{expr} / {float(scale)!r}"
        # saturate in the raw domain: a value within half an LSB of a limit is not "clamped";
        # the wide pre-check keeps inf and huge values away from round()
        lines += [
            f"    v = values[{k}]",
            f"    if {float(lo) - abs(scale)!r} <= v <= {float(hi) + abs(scale)!r}:",  # False for NaN
            f"        r = round({expr})",
            f"        if r < {raw_lo}:",
            f"            r = {raw_lo}",
            f"            st |= {ENC_CLAMPED}",
            f"        elif r > {raw_hi}:",
            f"            r = {raw_hi}",
            f"            st |= {ENC_CLAMPED}",
            "    elif v != v:",
            f"        r = {raw_lo}",
            f"        st |= {ENC_NAN}",
            "    else:",
            f"        r = {raw_lo} if v < {float(lo)!r} else {raw_hi}",
            f"        st |= {ENC_CLAMPED}",
            f"    w |= (r & {(1 << nbits) - 1}) << {start}",
        ]
    lines.append(f"    c = t[{c0} ^ ((w >> 8) & 255)]")
    lines += [f"    c = t[c ^ ((w >> {8 * i}) & 255)]" for i in range(2, ne)]
    lines.append(f"    w |= c ^ {XOR_OUT}")
    if n == 8:
        lines.append("    pack(out, 0, w)")
    elif n == 12 and ne == 8:  # secured: w holds the authentic PDU only, bytes 8..11 become zero
        lines.append("    pack12(out, 0, w, 0)")
    else:
        lines.append(f"    out[:{n}] = w.to_bytes({n}, 'little')")
    lines.append(f"    tx[{idx}] = ctr + 1 if ctr < {COUNTER_MODULO - 1} else 0")
    lines.append(f"    return {ENC_NAN} if st & {ENC_NAN} else st")
    return "\n".join(lines) + "\n"


class FrameCodec:
    """Encoder/decoder for every frame of the DBC tables.

    Parameters
    ----------
    frames : sequence of dict, optional
        Frame tables in the form of ``rt._generated.frames.FRAMES`` (the default).
    max_lost : int, optional
        Frames that may be lost between two receptions and still give ``E2E_OK_SOME_LOST``
        (profile 1's MaxDeltaCounter - 1), 0..13. Default 1.

    Notes
    -----
    The codec keeps a memoryview of the last ``out`` (decode) and ``values`` (encode) array it was
    given, so pass the same preallocated arrays every tick: a new array costs one memoryview.
    Configuration errors (bad tables) raise ``ValueError`` here, never at run time.
    """

    def __init__(self, frames=FRAMES, max_lost: int = 1):
        if not 0 <= int(max_lost) <= COUNTER_MODULO - 2:
            raise ValueError(f"max_lost {max_lost} not in 0..{COUNTER_MODULO - 2}")
        frames = tuple(frames)
        self.names = tuple(f["name"] for f in frames)
        self._index = {}
        for idx, f in enumerate(frames):
            fid = int(f["frame_id"])
            if fid in self._index:
                raise ValueError(f"frame ID 0x{fid:X} appears twice")
            if int(f["length"]) < 2:
                raise ValueError(f"frame {f['name']}: length {f['length']} leaves no room for CRC, counter")
            if not 2 <= _e2e_length(f) <= int(f["length"]):
                raise ValueError(f"frame {f['name']}: e2e_length {_e2e_length(f)} not in 2..{f['length']}")
            ne = _e2e_length(f)
            own = _secoc_signals(f)
            for s in f["signals"]:
                if s[0] not in own and s[1] + s[2] > 8 * ne:
                    raise ValueError(f"signal {s[0]} lies outside the E2E-protected bytes of {f['name']}")
            names = [s[0] for s in f["signals"]]
            for need in (f"{f['name']}_CRC", f"{f['name']}_Counter"):
                if need not in names:
                    raise ValueError(f"frame {f['name']}: signal {need} missing")
            for s in f["signals"]:
                if s[1] + s[2] > 8 * int(f["length"]):
                    raise ValueError(f"signal {s[0]} does not fit frame {f['name']}")
            self._index[fid] = idx
        self._ids = tuple(int(f["frame_id"]) for f in frames)
        self._len = tuple(int(f["length"]) for f in frames)
        self._cycle = tuple(int(f["cycle_ticks"]) for f in frames)
        self._secured = tuple(bool(f.get("secured", False)) for f in frames)
        self._e2e_len = tuple(_e2e_length(f) for f in frames)
        self._signames = tuple(tuple(s[0] for s in f["signals"]) for f in frames)
        # tolerance 1e-6 LSB: float fuzz only, a raw value one LSB outside is still caught
        self._limits = tuple(tuple((float(s[6]) - 1e-6 * abs(s[4]), float(s[7]) + 1e-6 * abs(s[4]))
                                   for s in f["signals"]) for f in frames)
        self._rx = [-1] * len(frames)  # last received counter per frame, -1: waiting for the first
        self._tx = [0] * len(frames)  # next counter to send per frame
        ns = {"rx": self._rx, "tx": self._tx, "TABLE": TABLE, "pack": _U64.pack_into,
              "pack12": _U64_ZERO32.pack_into}
        src = "".join(_decoder_source(f, i, 1 + int(max_lost)) + _encoder_source(f, i)
                      for i, f in enumerate(frames))
        exec(compile(src, f"<rt.codec tables for {len(frames)} frames>", "exec"), ns)
        self._dec = tuple(ns[f"dec_{i}"] for i in range(len(frames)))
        self._enc = tuple(ns[f"enc_{i}"] for i in range(len(frames)))
        self._dec_by_id = {fid: self._dec[i] for fid, i in self._index.items()}
        self.source = src  # kept for review and debugging
        # memoryview caches: the core passes the same buffers every tick
        self._out_obj = self._out_mv = None
        self._val_obj = self._val_mv = None

    # ---- configuration-time queries -----------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return len(self.names)

    def frame_name(self, frame_idx: int) -> str:
        return self.names[frame_idx]

    def index_of(self, frame_id: int) -> int:
        """Frame index for a CAN ID, -1 if the ID is not in the DBC."""
        return self._index.get(frame_id, -1)

    def signal_names(self, frame_idx: int) -> tuple[str, ...]:
        """Signal names in DBC order (the layout of ``decode``'s ``out`` and ``encode``'s ``values``)."""
        return self._signames[frame_idx]

    def n_signals(self, frame_idx: int) -> int:
        return len(self._signames[frame_idx])

    def frame_id(self, frame_idx: int) -> int:
        return self._ids[frame_idx]

    def length(self, frame_idx: int) -> int:
        """Payload length in bytes."""
        return self._len[frame_idx]

    def cycle_ticks(self, frame_idx: int) -> int:
        """Transmission period in 100 us core ticks."""
        return self._cycle[frame_idx]

    def secured(self, frame_idx: int) -> bool:
        """True if the frame carries a SecOC authenticator (the DBC's ``SecOC 1``)."""
        return self._secured[frame_idx]

    def e2e_length(self, frame_idx: int) -> int:
        """Bytes the E2E CRC covers (8 for a secured frame: the authentic PDU)."""
        return self._e2e_len[frame_idx]

    def reset(self) -> None:
        """Forget received counters (the next frame counts as the first) and restart sending at 0."""
        for i in range(len(self._rx)):
            self._rx[i] = -1
            self._tx[i] = 0

    # ---- run time -----------------------------------------------------------------------------
    def decode(self, frame_id: int, data, length: int, out: np.ndarray) -> int:
        """Check E2E and write the physical values of one received frame.

        Parameters
        ----------
        frame_id : int
            CAN identifier.
        data : bytes, bytearray, or a 1-D uint8 buffer (memoryview, ndarray)
            Payload, at least ``length`` bytes (only the first ``length`` are used). bytes and
            bytearray are fastest; other buffers are wrapped in a memoryview per call.
        length : int
            Received payload length in bytes; must equal the DBC length.
        out : numpy.ndarray, 1-D float64, writable
            Receives the physical values (signal units, order of ``signal_names``) in
            ``out[:n_signals(idx)]``; untouched unless the status is 0..3.

        Returns
        -------
        int
            An ``E2E_*`` status (module docstring).
        """
        try:
            f = self._dec_by_id.get(frame_id)
            if f is None:
                return E2E_UNKNOWN_ID
            tp = type(data)
            if tp is not bytes and tp is not bytearray:
                # e.g. a row of a uint8 ndarray: a byte view indexes to Python ints, not numpy
                # scalars, which halves the cost of the unrolled CRC
                if tp is not memoryview:
                    data = memoryview(data)
                if data.format != "B" or data.ndim != 1:
                    return E2E_ERROR_ARGUMENT
            if out is self._out_obj:
                mv = self._out_mv
            else:
                mv = _float_view(out)
                if mv is None:
                    return E2E_ERROR_ARGUMENT
                self._out_obj, self._out_mv = out, mv
            return f(data, length, mv)
        except _CAUGHT:
            return E2E_ERROR_ARGUMENT

    def encode(self, frame_idx: int, values: np.ndarray, out: bytearray) -> int:
        """Pack one frame, with alive counter and CRC, into ``out[:length(frame_idx)]``.

        Parameters
        ----------
        frame_idx : int
            Frame index (``index_of``).
        values : numpy.ndarray, 1-D float64
            Physical values in DBC signal order (``signal_names``), signal units; the CRC and
            counter entries are ignored (the codec sets them), and so are a secured frame's
            Freshness and MAC entries (``rt.secoc`` signs the encoded frame).
        out : bytearray
            At least ``length(frame_idx)`` bytes; only those are written (a secured frame's bytes
            8..11 are written zero).

        Returns
        -------
        int
            ``ENC_OK``, ``ENC_CLAMPED`` (a value saturated to its DBC range), ``ENC_NAN`` (a NaN
            sent as the signal's minimum) or ``ENC_ERROR_ARGUMENT`` (bad index or buffer: nothing
            written, counter not advanced).
        """
        try:
            if frame_idx < 0:
                return ENC_ERROR_ARGUMENT
            f = self._enc[frame_idx]
            if values is self._val_obj:
                mv = self._val_mv
            else:
                mv = memoryview(values)
                if mv.format != "d" or mv.ndim != 1:
                    return ENC_ERROR_ARGUMENT
                self._val_obj, self._val_mv = values, mv
            return f(mv, out)
        except _CAUGHT:
            return ENC_ERROR_ARGUMENT

    def in_range(self, frame_idx: int, out: np.ndarray) -> bool:
        """True if every value in ``out[:n_signals]`` lies in its DBC [minimum, maximum] (NaN: False)."""
        try:
            k = 0
            for lo, hi in self._limits[frame_idx]:
                if not lo <= out[k] <= hi:
                    return False
                k += 1
            return True
        except _CAUGHT:
            return False
