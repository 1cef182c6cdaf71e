"""Generate docs/wire-contract.md from the DBC files (``imu-bench wiredoc``)."""

from __future__ import annotations

import math

from dbc.busload import bus_load, classic_frame_bits, fd_frame_bits
from dbc.contract import LAYOUTS, load

# the resolution limits stated in the contract (issue: no ambiguous wrap between two samples
# for these weights at rates up to 400 Hz)
MIN_GYRO_WEIGHT_ARCSEC = 0.001
MIN_ACCEL_WEIGHT_MPS = 1e-6
MAX_RATE_HZ = 400
FD_DATA_BPS = 2_000_000
ARCSEC = math.pi / (180 * 3600)


def max_unambiguous_per_second(counter_bits: int, weight: float, rate_hz: float) -> float:
    """Largest rate (weight units per second) whose per-sample increment stays below half the counter range."""
    return (2 ** (counter_bits - 1) - 1) * weight * rate_hz


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


def _per_sample_frames(c, rate_hz: float) -> list[tuple[int, bool, float]]:
    out = []
    for m in c.messages:
        if m.stream == "imu_sample":
            rate = rate_hz
        else:
            rate = 1000.0 / m.cycle_time_ms
        out.append((m.length, m.is_fd, rate))
    return out


def render() -> str:
    lines = [
        "# Wire contract",
        "",
        "<!-- Generated from dbc/files/*.dbc by `imu-bench wiredoc`; do not edit by hand. "
        "tests/dbc/test_wiredoc.py fails when this file is stale. -->",
        "",
        "Two layouts carry the same signal names. Classical CAN (11-bit IDs, 8 bytes, E2E profile 11)"
        " is the default; CAN FD (one frame per IMU sample, bit-rate switching, E2E profile 5) is"
        " selected per scenario (`imu.layout = \"fd\"`). All signals are little-endian (Intel)."
        " Counts are raw (factor 1, unit count): the weight of a count is IMU calibration data.",
        "",
        "E2E: P11 = CRC-8 SAE J1850 (effective init 0x00, xorout 0x00) over Data ID low, Data ID high,"
        " then every byte except the CRC byte; 4-bit counter 0..14. P05 = CRC-16/CCITT-FALSE over every"
        " byte except the two CRC bytes, then Data ID low, high; 8-bit counter. The Data ID is never"
        " sent. `E2EMaxDeltaCounter` is the largest counter step still accepted as 'some lost'.",
        "",
        "## Counter ranges",
        "",
        "32-bit rolling counters are unwrapped as the signed difference of two consecutive samples,"
        " so a per-sample increment must stay below 2^31 counts. The largest rates that can be carried"
        f" at the finest supported weights ({MIN_GYRO_WEIGHT_ARCSEC} arcsec/count,"
        f" {MIN_ACCEL_WEIGHT_MPS:g} m/s/count):",
        "",
        "| rate | max angular rate | max specific force |",
        "|---|---|---|",
    ]
    for rate in (100, 200, 400):
        w = max_unambiguous_per_second(32, MIN_GYRO_WEIGHT_ARCSEC * ARCSEC, rate)
        a = max_unambiguous_per_second(32, MIN_ACCEL_WEIGHT_MPS, rate)
        lines.append(f"| {rate} Hz | {math.degrees(w):,.0f} deg/s | {a:,.0f} m/s^2 ({a / 9.80665:,.0f} g) |")
    lines += ["", "## Bus load (worst-case bit stuffing)", ""]
    lines.append(f"Classical frame of 8 bytes: {classic_frame_bits(8, stuffing=False)} to {classic_frame_bits(8)} bits."
                 f" CAN FD frames are counted at 500 kbit/s nominal and {FD_DATA_BPS // 1_000_000} Mbit/s data rate."
                 " Status and INS messages at their cycle times; IMU sample messages at the IMU rate.")
    lines += ["", "| layout | frames per IMU sample | 100 Hz | 200 Hz | 400 Hz |", "|---|---|---|---|---|"]
    for layout in LAYOUTS:
        c = load(layout)
        n = len(c.streams["imu_sample"])
        for bps, label in ((500_000, "500 kbit/s"), (1_000_000, "1 Mbit/s")):
            loads = []
            for rate in (100, 200, 400):
                loads.append(f"{100 * bus_load(_per_sample_frames(c, rate), bps, FD_DATA_BPS):.1f} %")
            name = f"{layout} @ {label}" + (f" / {FD_DATA_BPS // 1_000_000} Mbit/s" if layout == "fd" else "")
            lines.append(f"| {name} | {n} | " + " | ".join(loads) + " |")
    lines += ["", "Keep the nominal load well below 50 %: at 400 Hz the classical layout needs 1 Mbit/s.", ""]
    for layout in LAYOUTS:
        c = load(layout)
        lines += [f"## Layout `{layout}` ({c.path.name})", ""]
        lines += ["| message | ID | bytes | cycle | stream | E2E | Data ID | sender | comment |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for m in c.messages:
            sender = ",".join(c.db.get_message_by_name(m.name).senders)
            bits = (f"{classic_frame_bits(m.length)} bits" if not m.is_fd
                    else "%d+%d bits" % fd_frame_bits(m.length))
            lines.append(f"| `{m.name}` | 0x{m.frame_id:03X} | {m.length} ({bits}) | {m.cycle_time_ms} ms | {m.stream} |"
                         f" {m.e2e.profile.name} | 0x{m.e2e.data_id:04X} | {sender} | {m.comment} |")
        lines.append("")
        for m in c.messages:
            lines += [f"### `{m.name}` (0x{m.frame_id:03X})", "",
                      "| signal | start bit | bits | signed | factor | offset | min | max | unit | comment |",
                      "|---|---|---|---|---|---|---|---|---|---|"]
            for s in m.signals:
                lines.append(f"| `{s.name}` | {s.start} | {s.length} | {'yes' if s.signed else 'no'} | {_fmt(s.scale)} |"
                             f" {_fmt(s.offset)} | {_fmt(s.minimum)} | {_fmt(s.maximum)} | {s.unit} | {s.comment} |")
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"
