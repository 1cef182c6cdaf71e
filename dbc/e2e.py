"""AUTOSAR end-to-end protection profiles, as declared by DBC message attributes.

A message declares its protection with the attributes ``E2EProfile`` ("P11" or "P05"),
``E2EDataID`` (16 bit, implicit: mixed into the CRC, never sent), ``E2ECounterSignal``,
``E2ECRCSignal`` and ``E2EMaxDeltaCounter``.

- P11 (classical CAN): CRC-8 SAE J1850 with effective init 0x00 and xorout 0x00, computed over
  the Data ID low byte, the Data ID high byte (Data ID mode BOTH), then every payload byte
  except the CRC byte, in order. Counter 4 bit, 0..14.
- P05 (CAN FD): CRC-16/CCITT-FALSE over every payload byte except the two CRC bytes, then the
  Data ID low byte and high byte. CRC little-endian. Counter 8 bit, 0..255.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from dbc.crc import crc8_sae_j1850, crc16_ccitt_false


@dataclass(frozen=True)
class Profile:
    name: str
    crc_bits: int
    counter_bits: int
    counter_modulus: int  # counter runs 0 .. counter_modulus - 1
    compute: Callable[[bytes, int], int]  # (payload without CRC bytes, data_id) -> crc


def _p11(body: bytes, data_id: int) -> int:
    return crc8_sae_j1850(bytes((data_id & 0xFF, (data_id >> 8) & 0xFF)) + body, 0x00, 0x00)


def _p05(body: bytes, data_id: int) -> int:
    return crc16_ccitt_false(body + bytes((data_id & 0xFF, (data_id >> 8) & 0xFF)))


PROFILES: dict[str, Profile] = {
    "P11": Profile("P11", crc_bits=8, counter_bits=4, counter_modulus=15, compute=_p11),
    "P05": Profile("P05", crc_bits=16, counter_bits=8, counter_modulus=256, compute=_p05),
}


@dataclass(frozen=True)
class E2EConfig:
    """The protection of one message, read from its DBC attributes."""

    profile: Profile
    data_id: int
    counter_signal: str
    crc_signal: str
    max_delta_counter: int
    crc_byte: int  # first byte of the CRC signal (byte-aligned, little-endian)
    counter_start_bit: int

    def crc(self, data: bytes | bytearray) -> int:
        """CRC of a whole frame's payload (the CRC bytes themselves are skipped)."""
        n = self.profile.crc_bits // 8
        body = bytes(data[: self.crc_byte]) + bytes(data[self.crc_byte + n :])
        return self.profile.compute(body, self.data_id)
