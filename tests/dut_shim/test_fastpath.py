"""The shim's fast paths against the straightforward ones (tests/dut_shim/shim_reference.py).

Two shims with the same configuration get the same frames at the same times: clean samples of a
stationary IMU (tests/dut_shim/dut_helpers.py's closed forms, with IMU_STATUS every tenth
sample), damaged by tests/dbc/frame_mutations.py, plus stalls, samples out of order and a sender
restart. After every tick the two must agree exactly: every counter, the published INS frames
(bytes, IDs, timestamps), the alignment state, the stream states and the fault bits. The
reference also has the 91661b9 stream monitors and (fixed-gain) alignment, so the published
loop's quaternion and velocities being bit-identical cover the inlined per-sample arithmetic.
"""

import math
import random

import numpy as np
import pytest

import dbc
from dut_helpers import Scene, sample_signals, status_signals
from dut_shim import AlignmentConfig, Shim, ShimConfig
from dut_shim.config import FaultConfig
from shim_reference import ReferenceShim
from tests.dbc.frame_mutations import mutate

RATE = 100.0
DT = 1.0 / RATE
SCENE = Scene(lat=math.radians(36.37), heading=math.radians(40.0), roll=0.01, pitch=-0.005, rate_hz=RATE)
N = 2500  # 25 s: WAIT, COARSE and FINE (coarse 5 s from 1 s), faults and restarts on the way


def _config(mode: str) -> ShimConfig:
    return ShimConfig(latitude_rad=SCENE.lat, rate_hz=RATE, gyro_weight_rad=SCENE.gyro_weight,
                      accel_weight_mps=SCENE.accel_weight,
                      alignment=AlignmentConfig(start_s=1.0, coarse_s=5.0, fine_s=10.0, settle_s=1.0, mode=mode),
                      faults=FaultConfig(restart="restart", restart_valid_s=0.5))


def _samples(layout: str, seed: int):
    """(time, frames) per sample: damaged frames, some stalls, reordering across samples, a restart."""
    c = dbc.load(layout)
    enc = c.encoder()
    rng = random.Random(seed)
    counts = SCENE.counts(np.arange(1, N + 1))
    held = []
    for k in range(1, N + 1):
        t = k * DT
        sc = k if k < 1800 else k - 1700  # the sender restarts its SampleCounter at sample 1800
        fs = enc.encode_stream("imu_sample", sample_signals(sc, counts[k - 1]), timestamp=t)
        if k % 10 == 0:
            fs += enc.encode_stream("imu_status", status_signals(t, gyro_bit=int(1200 <= k < 1210)), timestamp=t)
        if 900 <= k < 915 or 1500 <= k < 1540:  # stalls: short (bridged or held) and long (a fault)
            fs = []
        fs = mutate(fs, rng, c, p_damage=0.15)
        if rng.random() < 0.02:  # this sample's frames arrive with the next sample's
            held, fs = fs, held
        else:
            fs, held = held + fs, []
        yield t, fs


def _state(shim, out):
    return (dict(shim.counters), [(f.arbitration_id, bytes(f.data), f.timestamp, f.is_fd) for f in out],
            int(shim.state), {k: int(v) for k, v in shim.stream_states.items()}, shim.fault_bits,
            shim.last_decode_error, shim.alignment.q, shim.diag())  # the loop's floats, bit for bit


@pytest.mark.slow  # 25 s of samples through two shims: several seconds per case
@pytest.mark.parametrize("layout,mode", [("classic", "fixed-gain"), ("classic", "kalman"), ("fd", "fixed-gain")])
def test_fast_receive_path_is_the_reference_on_damaged_streams(layout, mode):
    c = dbc.load(layout)
    fast, ref = Shim(_config(mode), c), ReferenceShim(_config(mode), c)
    for t, fs in _samples(layout, seed=17):
        for f in fs:
            fast.on_frame(f, t)
            ref.on_frame(f, t)
        a, b = _state(fast, fast.tick(t)), _state(ref, ref.tick(t))
        assert a == b, t
    # the streams exercised what the receive path decides (else the comparison proved less)
    cnt = fast.counters
    needed = ["crc_errors", "length_errors", "counter_errors", "repeated_frames", "unknown_ids", "error_frames",
              "remote_frames", "imu_samples_lost", "e2e_frames_lost", "faults", "restarts", "samples_held",
              "bit_failures", "implausible", "imu_samples_out_of_sequence"]
    # one frame per sample (FD) completes at once: a second copy is a repeated sample, not a conflict
    needed += ["conflicting_frames", "imu_samples_incomplete"] if layout == "classic" else ["imu_samples_repeated"]
    for name in needed:
        assert cnt[name] > 0, (name, cnt)
    assert fast.counters["ins_sent"] > 0


def test_undecodable_frames_take_the_same_path():
    """A frame the codec cannot look at (no payload object at all) is counted the same way."""
    import can

    c = dbc.load("classic")
    fast, ref = Shim(_config("fixed-gain"), c), ReferenceShim(_config("fixed-gain"), c)
    spec = c.messages[0]
    bad = can.Message(arbitration_id=spec.frame_id, is_extended_id=False, data=b"\0" * spec.length, check=False)
    bad.data = "x" * spec.length  # a str where the bytes belong
    for shim in (fast, ref):
        shim.on_frame(bad, 0.01)
    assert _state(fast, []) == _state(ref, [])
    assert fast.counters["undecodable"] == 1
