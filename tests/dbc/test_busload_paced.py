"""dbc.busload.check_paced: a paced run's frames against the wire, figures worked out by hand.

Worst-case frame lengths (dbc/busload.py's formulas, written out):
- classic, 11-bit ID, 8 data bytes: 47 + 8*8 = 111 bits unstuffed, of which 34 + 64 = 98 are
  stuffed, worst case floor((98 - 1) / 4) = 24 stuff bits: 135 bits; at 1 Mbit/s 135 us, so the bus
  carries at most 1e6 / 135 = 7,407.4 frames/s;
- CAN FD, 11-bit ID, arbitration phase 17 + floor(16 / 4) = 4 stuff + 13 = 34 bits at the nominal rate;
  data phase 5 + 8n + floor((5 + 8n - 1) / 4) + 5 + CRC + ceil(CRC / 4) bits at the data rate:
  n = 32: 5 + 256 + 65 + 5 + 21 + 6 = 358; n = 20: 5 + 160 + 41 + 5 + 21 + 6 = 238;
  n = 12: 5 + 96 + 25 + 5 + 17 + 5 = 153.
"""

from dataclasses import dataclass

import pytest

import dbc
from dbc.busload import check_paced, classic_frame_bits, fd_frame_bits


def test_the_hand_counted_frame_lengths():
    assert classic_frame_bits(8) == 135
    assert fd_frame_bits(32) == (34, 358) and fd_frame_bits(20) == (34, 238) and fd_frame_bits(12) == (34, 153)


def test_classic_paper_layout_at_100_hz():
    # 6 IMU frames x 100 Hz = 600, IMU_STATUS 10/s, INS_STATE 10, INS_ROLL/PITCH/HEADING 30,
    # INS_DIAG_* (5 messages) 50: 700 frames/s of 135 bits = 94,500 bit/s of 1,000,000
    load = check_paced(dbc.load("classic"), 100, 1.0, 1_000_000)
    assert load.frames_per_s == pytest.approx(700.0, rel=1e-12)
    assert load.fraction == pytest.approx(0.0945, rel=1e-12)
    assert not load.warn and not load.refuse and load.message == ""


@pytest.mark.parametrize("speed,warn,refuse", [
    (8.0, False, False),   # 8 x 0.0945 = 0.756
    (9.0, True, False),    # 0.8505 > 0.8
    (10.5, True, False),   # 0.99225, still fits
    (11.0, True, True),    # 1.0395 > 1
])
def test_classic_speed_thresholds(speed, warn, refuse):
    load = check_paced(dbc.load("classic"), 100, speed, 1_000_000)
    assert load.fraction == pytest.approx(0.0945 * speed, rel=1e-12)
    assert (load.warn, load.refuse) == (warn, refuse)
    if refuse:
        assert "exceeds the wire's capacity" in load.message and f"{0.0945 * speed:.0%}" in load.message
        assert f"{700 * speed:,.0f} frames/s" in load.message and f"speed {speed:g}" in load.message
    elif warn:
        assert "is above 80%" in load.message


@dataclass
class _Spec:
    name: str
    length: int
    is_fd: bool
    bitrate_switch: bool
    cycle_time_ms: int


class _OneStream:
    """A contract with one 8-byte classic sample message and nothing else."""

    layout = "test"
    is_fd = False
    streams = {"imu_sample": ("M",)}

    def stream_messages(self, stream):
        return (_Spec("M", 8, False, False, 10),)


def test_one_megabit_carries_7407_classic_frames_per_second():
    # 7,407 x 135 = 999,945 bit/s: fits; 7,408 x 135 = 1,000,080: refused
    assert check_paced(_OneStream(), 7407, 1.0, 1_000_000).fraction == pytest.approx(0.999945, rel=1e-12)
    assert not check_paced(_OneStream(), 7407, 1.0, 1_000_000).refuse
    assert check_paced(_OneStream(), 7408, 1.0, 1_000_000).refuse
    # and 80 %: 5,925 x 135 = 799,875 (no warning), 5,926 x 135 = 800,010 (warned)
    assert not check_paced(_OneStream(), 5925, 1.0, 1_000_000).warn
    assert check_paced(_OneStream(), 5926, 1.0, 1_000_000).warn


def test_fd_layout_uses_both_bit_rates():
    # at 400 Hz, 1 Mbit/s nominal and 4 Mbit/s data, per frame (34 / 1e6 + data bits / 4e6) s:
    # IMU_SAMPLE (32 B) 34 + 89.5 = 123.5 us x 400 = 0.0494; IMU_STATUS, INS_STATE (12 B) 34 + 38.25 =
    # 72.25 us x 10 each; INS_ATTITUDE (20 B) 34 + 59.5 = 93.5 us x 10; INS_DIAG (32 B) 123.5 us x 10
    expected = 0.0494 + 2 * 0.0007225 + 0.000935 + 0.001235  # 0.053015
    load = check_paced(dbc.load("fd"), 400, 1.0, 1_000_000, 4_000_000)
    assert load.fraction == pytest.approx(expected, rel=1e-12) and load.frames_per_s == pytest.approx(440.0)
    assert check_paced(dbc.load("fd"), 400, 8.0, 1_000_000, 4_000_000).fraction == pytest.approx(8 * expected)
    # without a data rate the data phase runs at the nominal rate: IMU_SAMPLE 34 + 358 = 392 us x 400 = 0.1568
    slow = check_paced(dbc.load("fd"), 400, 1.0, 1_000_000)
    assert slow.fraction == pytest.approx(0.1568 + 2 * 10 * 187e-6 + 10 * 272e-6 + 10 * 392e-6, rel=1e-12)


@pytest.mark.parametrize("args,text", [((0, 1.0, 1e6), "rate_hz must be a number > 0, got 0"),
                                       ((100, -1.0, 1e6), "speed must be a number > 0, got -1.0"),
                                       ((100, 1.0, 0), "bit rate must be a number > 0, got 0")])
def test_bad_figures_are_named(args, text):
    with pytest.raises(ValueError, match=text):
        check_paced(dbc.load("classic"), *args)
