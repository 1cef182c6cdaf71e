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

A paced run is checked against the wire before its first frame (:func:`check_paced`): the frames
per second of every stream of the contract (the sample stream at ``rate_hz``, the others at their
DBC cycle times, all times ``speed``) at their worst-case length, against the bit rate. So at
1 Mbit/s a classic 8-byte frame takes 135 bit times and the bus carries at most
1,000,000 / 135 = 7,407 frames/s. Above :data:`WARN_FRACTION` of that time the run is warned about,
above :data:`REFUSE_FRACTION` refused (its frames cannot all reach the wire: the transmit queue
would fill and frames be dropped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

WARN_FRACTION = 0.8
"""Above this fraction of the bus time a paced run is warned about (arbitration delays grow)."""
REFUSE_FRACTION = 1.0
"""Above this fraction the frames do not fit on the wire: the run is refused."""
SAMPLE_STREAM = "imu_sample"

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


@dataclass(frozen=True)
class Load:
    """The worst-case bus load of a paced run: ``fraction`` of the bus time, ``frames_per_s``, and
    ``warn`` (above :data:`WARN_FRACTION`), ``refuse`` (above :data:`REFUSE_FRACTION`), ``message``
    (one line with the figures; empty when neither)."""

    fraction: float
    frames_per_s: float
    bitrate: float
    data_bitrate: float | None
    warn: bool
    refuse: bool
    message: str


def _rate(text: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{text} must be a number > 0, got {value!r}") from None
    if not (v > 0.0 and math.isfinite(v)):
        raise ValueError(f"{text} must be a number > 0, got {value!r}")
    return v


def paced_frames(contract: Any, rate_hz: float, speed: float = 1.0) -> list[tuple[str, int, bool, bool, float]]:
    """``(message, n_bytes, is_fd, bitrate_switch, frames_per_s)`` of every message of the contract's
    streams in a paced run: the sample stream's at ``rate_hz x speed``, the others' at ``1000 /
    cycle_time_ms x speed`` (the status frame every status cycle, the DUT's output at its cycles)."""
    out = []
    for stream in contract.streams:
        for m in contract.stream_messages(stream):
            per_s = rate_hz if stream == SAMPLE_STREAM else 1000.0 / m.cycle_time_ms
            out.append((m.name, int(m.length), bool(m.is_fd), bool(m.bitrate_switch), per_s * speed))
    return out


def check_paced(contract: Any, rate_hz: float, speed: float, bitrate: float,
                data_bitrate: float | None = None) -> Load:
    """The worst-case load of a paced run of ``contract`` at ``rate_hz`` and ``speed`` on a bus of
    ``bitrate`` (nominal) and ``data_bitrate`` (CAN FD data phase, for frames with bit-rate switching;
    None: the nominal rate). Raises ValueError on a rate or bit rate that is not a number > 0."""
    rate_hz, speed, bitrate = _rate("rate_hz", rate_hz), _rate("speed", speed), _rate("bit rate", bitrate)
    data = None if data_bitrate is None else _rate("data bit rate", data_bitrate)
    frames = paced_frames(contract, rate_hz, speed)
    fraction = 0.0
    per_s = 0.0
    for _name, n, fd, brs, f in frames:
        fraction += f * frame_time_s(n, fd, bitrate, (data or bitrate) if brs else bitrate)
        per_s += f
    warn, refuse = fraction > WARN_FRACTION, fraction > REFUSE_FRACTION
    message = ""
    if warn or refuse:
        rates = f"{bitrate:,.0f} bit/s" + (f" (data {data:,.0f} bit/s)" if data is not None and contract.is_fd else "")
        what = (f"bus load {fraction:.0%} of {rates} at worst-case bit stuffing: {per_s:,.0f} frames/s "
                f"({contract.layout if hasattr(contract, 'layout') else 'contract'} layout, {rate_hz:g} Hz, "
                f"speed {speed:g})")
        message = (f"{what} exceeds the wire's capacity ({REFUSE_FRACTION:.0%}): lower the speed or the rate, "
                   "or raise the bit rate" if refuse else f"{what} is above {WARN_FRACTION:.0%}")
    return Load(fraction, per_s, bitrate, data, warn, refuse, message)
