"""Reference CRCs computed bit by bit from their definitions (not the codec's tables), for tests."""


def crc8_bitwise(data: bytes) -> int:
    """CRC-8 SAE J1850 with init 0 and no xorout (the E2E P11 effective parameters), bit by bit."""
    c = 0
    for b in data:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, the E2E P05 CRC), bit by bit."""
    c = 0xFFFF
    for b in data:
        c ^= b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) & 0xFFFF if c & 0x8000 else (c << 1) & 0xFFFF
    return c
