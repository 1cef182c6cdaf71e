"""Counters that cannot lie (issue 12 item 7): samples lost never exceed the samples expected.

The reported case: a CPU-starved SocketCAN run said ``imu_samples_lost 346117`` when 886 samples
had been sent. Each forward SampleCounter gap (up to 32767) was counted as lost, and a chain that
resynchronised backwards (three samples behind in a row) could count the same span again, so two
interleaved sample streams (a stale sender beside the real one, or counters corrupted with a valid
CRC) made the count grow by about 30,000 per alternation.
"""

from __future__ import annotations

import math

import numpy as np

import dbc
from dut_helpers import Scene, sample_signals
from dut_shim import AlignmentConfig, Shim, ShimConfig

CONTRACT = dbc.load("classic")
RATE = 100.0
DT = 1.0 / RATE
SCENE = Scene(lat=math.radians(36.0), heading=math.radians(40.0), rate_hz=RATE)


def make_shim(**align):
    cfg = ShimConfig(latitude_rad=SCENE.lat, rate_hz=RATE, gyro_weight_rad=SCENE.gyro_weight,
                     accel_weight_mps=SCENE.accel_weight,
                     alignment=AlignmentConfig(**({"coarse_s": 1.0, "fine_s": 5.0, "settle_s": 1.0} | align)))
    return Shim(cfg, CONTRACT)


def deliver(shim, enc, k, now_s):
    """One sample k (its SampleCounter is k mod 65536, its counts the scene's at k) at receive time now_s."""
    row = SCENE.counts(np.array([k]))[0]
    for fr in enc.encode_stream("imu_sample", sample_signals(k, row), timestamp=now_s):
        shim.on_frame(fr, now_s)


def test_two_interleaved_sample_streams_never_count_more_lost_than_sent():
    # Stream A at k = 1, 2, ...; stream B (a stale sender) 30,000 samples ahead. They alternate in
    # runs of 3 (enough for the backward resynchronisation), one sample per tick. The DUT cannot
    # know which is right; it must not invent losses: lost <= expected <= sent. On the old code
    # lost grew by ~29,990 per switch to B (12 switches: about 360,000 lost of 72 sent).
    shim = make_shim()
    enc = CONTRACT.encoder()
    sent = 0
    ka, kb = 0, 30_000
    tick = 0
    for _ in range(12):
        for _ in range(3):
            ka += 1
            tick += 1
            deliver(shim, enc, ka, tick * DT)
            shim.tick(tick * DT)
            sent += 1
        for _ in range(3):
            kb += 1
            tick += 1
            deliver(shim, enc, kb, tick * DT)
            shim.tick(tick * DT)
            sent += 1
    c = shim.counters
    assert c["imu_samples_lost"] <= sent, c["imu_samples_lost"]
    assert c["imu_samples_lost"] <= c["imu_samples_expected"] <= sent
    assert c["imu_samples_valid"] + c["imu_samples_lost"] + c["implausible"] <= c["imu_samples_expected"]
    assert c["counter_jumps"] >= 1  # the forward jumps are named as such, not as losses


def test_a_real_gap_after_a_long_stall_is_still_counted_lost():
    # The other side: the sender really produced the samples skipped (the receive clock advanced
    # with them), so the gap is a loss: exactly the skipped count, and lost <= expected.
    shim = make_shim(coarse_s=30.0, fine_s=120.0)
    enc = CONTRACT.encoder()
    for k in range(1, 51):
        deliver(shim, enc, k, k * DT)
        shim.tick(k * DT)
    for k in range(51, 2051):  # 2,000 samples lost on the bus: the DUT only ticks
        shim.tick(k * DT)
    for k in range(2051, 2101):
        deliver(shim, enc, k, k * DT)
        shim.tick(k * DT)
    c = shim.counters
    assert c["imu_samples_lost"] == 2000 and c["counter_jumps"] == 0
    assert c["imu_samples_expected"] == 2100 and c["imu_samples_valid"] == 100


def test_a_jump_beyond_the_receive_time_is_a_jump_not_a_loss():
    # A single forward jump of 20,000 samples arriving one tick after its predecessor: the sender
    # cannot have produced them in 10 ms (the allowance is timeout_periods dt + max_invalid_s =
    # 0.55 s = 55 samples), so nothing is counted lost; the chain re-references on the new counter.
    shim = make_shim()
    enc = CONTRACT.encoder()
    for k in range(1, 21):
        deliver(shim, enc, k, k * DT)
        shim.tick(k * DT)
    deliver(shim, enc, 20_021, 21 * DT)
    c = shim.counters
    assert c["imu_samples_lost"] == 0 and c["counter_jumps"] == 1 and c["imu_samples_expected"] == 21
