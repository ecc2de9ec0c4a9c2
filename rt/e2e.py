"""CRC8 SAE-J1850 for the AUTOSAR-E2E-style frame protection (docs/ARCHITECTURE.md).

Parameters (AUTOSAR SWS CRC, ``Crc_CalculateCRC8``): polynomial 0x1D, initial value 0xFF, final XOR
0xFF, not reflected; check value over b"123456789" is 0x4B. The frame CRC runs over the frame's 16-bit
E2E data ID (low byte, high byte) then payload bytes 1..7 in one pass (see ``frame_crc``).

The table (256 entries) is built at import so the run-time cost is one lookup per byte.
"""

from __future__ import annotations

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
