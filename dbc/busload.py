"""Bits on the wire per frame with worst-case bit stuffing, and the bus load of a layout.

Classical CAN, 11-bit ID, n data bytes: 47 + 8n bits without stuffing; the 34 + 8n bits from
SOF to the end of the CRC are stuffed, worst case one stuff bit per 4 after the first:
``47 + 8n + floor((34 + 8n - 1) / 4)`` (111 to 135 bits for 8 bytes). 29-bit ID: 67 + 8n plus
``floor((54 + 8n - 1) / 4)``.

CAN FD with bit-rate switching, 11-bit ID, n data bytes (n in 0..8, 12, 16, 20, 24, 32, 48, 64):
- arbitration phase at the nominal rate: SOF, 11 ID bits, RRS, IDE, FDF, res, BRS = 17 bits,
  dynamically stuffed (worst case floor((17 - 1) / 4) = 4), then after the CRC the CRC
  delimiter, ACK slot, ACK delimiter, EOF 7 and intermission 3 = 13 bits;
- data phase at the data rate: ESI, DLC 4, the data, dynamically stuffed (worst case
  floor((5 + 8n - 1) / 4)), the stuff count (4 bits with its fixed stuff bit: 5), the CRC
  (17 bits for n <= 16, 21 above) with one fixed stuff bit per 4 bits (ceil(CRC / 4)).
This is the worst case used for the load tables; real frames are shorter.
"""

from __future__ import annotations

import math

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def classic_frame_bits(n_bytes: int, extended: bool = False, stuffing: bool = True) -> int:
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"classical CAN data length must be 0..8 bytes, got {n_bytes}")
    base, stuffed = (67, 54) if extended else (47, 34)
    bits = base + 8 * n_bytes
    if stuffing:
        bits += (stuffed + 8 * n_bytes - 1) // 4
    return bits


def fd_frame_bits(n_bytes: int) -> tuple[int, int]:
    """(bits at the nominal rate, bits at the data rate) of an 11-bit-ID CAN FD frame, worst case."""
    if n_bytes not in FD_LENGTHS:
        raise ValueError(f"CAN FD data length must be one of {FD_LENGTHS}, got {n_bytes}")
    nominal = 17 + (17 - 1) // 4 + 13
    crc = 17 if n_bytes <= 16 else 21
    data = 5 + 8 * n_bytes + (5 + 8 * n_bytes - 1) // 4 + 5 + crc + math.ceil(crc / 4)
    return nominal, data


def frame_time_s(n_bytes: int, is_fd: bool, nominal_bps: float, data_bps: float | None = None) -> float:
    """Worst-case time one frame occupies the bus."""
    if is_fd:
        nom, dat = fd_frame_bits(n_bytes)
        return nom / nominal_bps + dat / (data_bps or nominal_bps)
    return classic_frame_bits(n_bytes) / nominal_bps


def bus_load(frames: list[tuple[int, bool, float]], nominal_bps: float, data_bps: float | None = None) -> float:
    """Fraction of bus time used by (n_bytes, is_fd, frames_per_s) entries, worst-case stuffing."""
    return sum(rate * frame_time_s(n, fd, nominal_bps, data_bps) for n, fd, rate in frames)
