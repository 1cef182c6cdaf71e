"""CRC algorithms of the AUTOSAR E2E profiles, table-driven.

Only this module knows a polynomial. Check values (ASCII "123456789") are asserted in
tests/dbc/test_crc.py: CRC-8/SAE-J1850 0x4B, the same with init 0 and no xorout 0x37,
CRC-8H2F 0xDF, CRC-16/CCITT-FALSE 0x29B1.
"""

from __future__ import annotations


def _table8(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


def _table16(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        c = byte << 8
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFFFF if c & 0x8000 else (c << 1) & 0xFFFF
        table.append(c)
    return tuple(table)


_J1850 = _table8(0x1D)
J1850_TABLE = _J1850  # for the codec's precomputed-prefix fast path
_H2F = _table8(0x2F)
_CCITT = _table16(0x1021)


def crc8_sae_j1850(data: bytes, init: int = 0xFF, xorout: int = 0xFF) -> int:
    """CRC-8 SAE J1850 (poly 0x1D). Standard parameters init 0xFF, xorout 0xFF.

    Inside E2E profiles 1 and 11 the effective parameters are init 0x00 and xorout 0x00.
    """
    c = init
    t = _J1850
    for b in data:
        c = t[c ^ b]
    return c ^ xorout


def crc8_h2f(data: bytes, init: int = 0xFF, xorout: int = 0xFF) -> int:
    """CRC-8H2F (AUTOSAR, poly 0x2F, init 0xFF, xorout 0xFF), used by E2E profile 2."""
    c = init
    t = _H2F
    for b in data:
        c = t[c ^ b]
    return c ^ xorout


def crc16_ccitt_false(data: bytes, init: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout), E2E profile 5."""
    c = init
    t = _CCITT
    for b in data:
        c = ((c << 8) & 0xFFFF) ^ t[(c >> 8) ^ b]
    return c
