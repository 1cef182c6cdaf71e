"""CRC check values and AUTOSAR vectors from ../shared/brief/can.md (independent of our code)."""

import pytest

from dbc.crc import crc8_h2f, crc8_sae_j1850, crc16_ccitt_false
from dbc.e2e import PROFILES

CHECK = b"123456789"


def test_check_values():
    assert crc8_sae_j1850(CHECK) == 0x4B
    assert crc8_sae_j1850(CHECK, 0x00, 0x00) == 0x37
    assert crc8_h2f(CHECK) == 0xDF
    assert crc16_ccitt_false(CHECK) == 0x29B1


@pytest.mark.parametrize(
    "data, j1850, h2f",
    [
        ("00000000", 0x59, 0x12),
        ("F20183", 0x37, 0xC2),
        ("0FAA0055", 0x79, 0xC6),
        ("332255AABBCCDDEEFF", 0xCB, 0x11),
    ],
)
def test_autosar_crc_library_vectors(data, j1850, h2f):
    b = bytes.fromhex(data)
    assert crc8_sae_j1850(b) == j1850
    assert crc8_h2f(b) == h2f


@pytest.mark.parametrize("counter, crc", [(0, 0xCC), (1, 0x91)])
def test_profile_11_vector(counter, crc):
    # P1/P11 BOTH, Data ID 0x123, 8 zero bytes with the counter in the low nibble of byte 1:
    # the CRC covers everything but byte 0 (the CRC byte itself).
    body = bytes([counter]) + bytes(6)
    assert PROFILES["P11"].compute(body, 0x123) == crc
