"""Independent reference for the tests: CRC-8 SAE-J1850 one bit at a time (not table driven)."""


def crc8_bitwise(data: bytes) -> int:
    """Poly 0x1D, init 0xFF, xorout 0xFF, MSB first, not reflected; check("123456789") = 0x4B."""
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF
