"""CRC8 SAE-J1850 and the status codes of the AUTOSAR-E2E-style frame protection (docs/ARCHITECTURE.md).

Parameters (AUTOSAR SWS CRC, ``Crc_CalculateCRC8``): polynomial 0x1D, initial value 0xFF, final XOR
0xFF, not reflected; check value over b"123456789" is 0x4B. The frame CRC runs over the frame's 16-bit
E2E data ID (low byte, high byte) then payload bytes 1..7 in one pass (see ``frame_crc``).

The table (256 entries) is built at import so the run-time cost is one lookup per byte.

The status codes below are the one definition for the codec (``rt.codec``, which re-exports them)
and the core. Receive statuses follow the AUTOSAR E2E profile 1 check status names; 0..3 mean the
CRC was valid and the payload was decoded, 4 and up mean it was not.
"""

from __future__ import annotations

# --- receive (decode) statuses, in the order of the checks ---
#: fresh frame: alive counter +1 (or the first valid frame after configure/reset)
E2E_OK = 0
#: same counter as the previous frame (payload decoded; the caller decides whether to use it)
E2E_REPEATED = 1
#: counter advanced by 2..1+max_lost: frames were lost in between
E2E_OK_SOME_LOST = 2
#: counter jumped further, or is the never-sent 15
E2E_WRONG_SEQUENCE = 3
#: CRC mismatch: payload not decoded, counter state untouched
E2E_ERROR_CRC = 4
#: frame length differs from the DBC's
E2E_ERROR_LENGTH = 5
#: frame ID not in the DBC
E2E_UNKNOWN_ID = 6
#: the caller's buffers are unusable (out not a writable 1-D float64 array of n_signals, data not
#: bytes-like); 7 is left free: it was the never-reported "no new data"
E2E_ERROR_ARGUMENT = 8

# --- send (encode) statuses; a bad argument wins over NaN, NaN over clamping ---
#: every value encoded as given (to the nearest raw integer)
ENC_OK = 0
#: at least one value saturated to its DBC [minimum, maximum]
ENC_CLAMPED = 1
#: at least one NaN, sent as the signal's minimum
ENC_NAN = 2
#: bad frame index or buffers; nothing encoded
ENC_ERROR_ARGUMENT = 3

POLY = 0x1D
INIT = 0xFF
XOR_OUT = 0xFF


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


TABLE: tuple[int, ...] = _make_table(POLY)


def crc8_sae_j1850(data, init: int = INIT) -> int:
    """CRC8 SAE-J1850 of ``data``.

    Parameters
    ----------
    data : bytes-like or iterable of int 0..255
    init : int
        Register start value (0xFF per the standard). To continue a CRC over a further chunk, pass
        ``previous_result ^ XOR_OUT``.

    Returns
    -------
    int
        CRC 0..255 (final XOR 0xFF applied).
    """
    crc = init & 0xFF
    t = TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc ^ XOR_OUT


def data_id_state(data_id: int) -> int:
    """CRC register after the 16-bit data ID (low byte first), before any payload byte.

    Precomputed once per frame at configure time so the run-time CRC covers only the payload.
    """
    return TABLE[TABLE[INIT ^ (data_id & 0xFF)] ^ ((data_id >> 8) & 0xFF)]


def frame_crc(data_id: int, data, length: int = 8) -> int:
    """Frame CRC (byte 0) over the data ID (low byte first) and ``data[1:length]``."""
    crc = data_id_state(data_id)
    t = TABLE
    for i in range(1, length):
        crc = t[crc ^ data[i]]
    return crc ^ XOR_OUT
