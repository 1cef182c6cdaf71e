"""Fuzzing the DUT shim's receiver: random frames never raise, and never corrupt its state.

A hypothesis property drives random frames through ``Shim.on_frame``/``tick``: any 11- or
29-bit ID (the contract's own IDs often), any DLC 0-8 and every CAN FD length, any payload,
error and remote frames, FD flags on classical IDs, and frames of the contract's messages with a
*valid* CRC around a random payload (random E2E counters, sample counters, rolling counts, BIT
and temperature bits), which get past the CRC into assembly, sequencing and plausibility. After
the garbage, a valid IMU stream from the emulator must still bring the shim to ALIGNED, with the
attitude within the oracle's tolerance of its prediction.
"""

import functools
import math

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dbc
import dut_shim
import emulator
from bench import oracle
from bench.run import wiring
from bench.scenario import load_scenario, override
from dbc.busload import FD_LENGTHS

FINE_S = 2.0
VALID_S = 4.0  # the valid stream: a restart after restart_valid_s plus a whole fine alignment fit in it
SCEN = override(load_scenario("paper-fig6-8"), {"imu.accel.warmup_ug": [0.0, 0.0, 0.0], "alignment.fine_s": FINE_S})


def _valid_stream(layout):
    """The frames of VALID_S seconds of an ideal stationary IMU, per sample (generated once)."""
    s = override(SCEN, {"imu.layout": layout})
    c = dbc.load(layout)
    cfg = wiring.imu_config(s)
    n = int(round(VALID_S * cfg.rate_hz))
    chunk = emulator.ImuGenerator(cfg, np.random.default_rng(1)).next_chunk(n)
    bus = can.Bus(interface="virtual", channel=f"fuzz-{layout}-{id(c)}")
    try:
        tx = emulator.Transmitter(bus, c, cfg)
        per_sample = [tx.frames_for_sample(chunk, i) for i in range(n)]
    finally:
        bus.shutdown()
    return s, c, per_sample


STREAMS = {layout: _valid_stream(layout) for layout in ("classic", "fd")}


def _nominal_counts():
    """Per-sample counts of the stationary IMU (zero attitude): Earth rate and gravity over one period."""
    cfg = wiring.imu_config(SCEN)
    lat, dt = cfg.latitude_rad, 1.0 / cfg.rate_hz
    w = (0.0, emulator.OMEGA_IE * math.cos(lat), emulator.OMEGA_IE * math.sin(lat))
    f = (0.0, 0.0, emulator.gravity_mps2(lat, cfg.height_m))
    return {**{f"GyroCount{a}": wi * dt / cfg.gyro_weight_rad for a, wi in zip("XYZ", w)},
            **{f"AccelCount{a}": fi * dt / cfg.accel_weight_mps for a, fi in zip("XYZ", f)}}


NOMINAL_COUNTS = _nominal_counts()


def frames(contract):
    """Lists of (frames, tick?) items: random frames, or one whole sample with valid CRCs and
    random counters and counts (which gets as far as the alignment's plausibility check)."""
    known = [(s.frame_id, s.is_extended_id, s) for s in contract.messages]
    sample_msgs = contract.streams["imu_sample"]
    any_len = st.one_of(st.integers(0, 8), st.sampled_from(FD_LENGTHS))
    u32 = st.integers(0, 2 ** 32 - 1)

    @st.composite
    def random_frames(draw, shared):
        kind = draw(st.sampled_from(["raw", "raw", "known", "known_length", "valid_crc", "valid_crc", "sample",
                                     "plausible", "plausible", "error", "remote"]))
        if kind == "error":
            return [can.Message(is_error_frame=True, check=False)]
        if kind in ("sample", "plausible"):
            enc = contract.encoder() if kind == "sample" else shared  # shared: E2E counters in sequence
            if kind == "sample":
                sig = {"SampleCounter": draw(st.integers(0, 65535)), "GyroCountX": draw(u32), "GyroCountY": draw(u32),
                       "GyroCountZ": draw(u32), "AccelCountX": draw(u32), "AccelCountY": draw(u32),
                       "AccelCountZ": draw(u32)}
            else:  # near a stationary IMU's counts at a small sample index: consecutive ones are plausible
                k = draw(st.integers(0, 40))
                noise = draw(st.lists(st.integers(-3, 3), min_size=6, max_size=6))
                sig = {"SampleCounter": k, **{n: (round(k * c) + e) % 2 ** 32
                                              for (n, c), e in zip(NOMINAL_COUNTS.items(), noise)}}
            if kind == "plausible":
                return [enc.encode(m, sig) for m in sample_msgs]
            modulus = contract.spec(sample_msgs[0]).e2e.profile.counter_modulus
            return [enc.encode(m, sig, counter=draw(st.integers(0, modulus - 1))) for m in sample_msgs]
        if kind in ("known", "known_length", "valid_crc"):
            fid, ext, spec = draw(st.sampled_from(known))
        else:
            ext = draw(st.booleans())
            fid = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF))
            spec = None
        if kind == "remote":
            return [can.Message(arbitration_id=fid, is_extended_id=ext, is_remote_frame=True,
                                dlc=draw(st.integers(0, 8)), check=False)]
        if kind in ("valid_crc", "known_length"):
            data = bytearray(draw(st.binary(min_size=spec.length, max_size=spec.length)))
            if kind == "valid_crc":
                e = spec.e2e
                n = e.profile.crc_bits // 8
                data[e.crc_byte: e.crc_byte + n] = e.crc(data).to_bytes(n, "little")
            return [can.Message(arbitration_id=fid, is_extended_id=ext, data=bytes(data), is_fd=spec.is_fd,
                                bitrate_switch=spec.is_fd, check=False)]
        n = draw(any_len)
        return [can.Message(arbitration_id=fid, is_extended_id=ext, data=draw(st.binary(min_size=n, max_size=n)),
                            is_fd=n > 8 or draw(st.booleans()), check=False)]

    @st.composite
    def garbage(draw):
        shared = contract.encoder()
        # each item: frames, and whether the receive clock then ticks one IMU period
        return draw(st.lists(st.tuples(random_frames(shared), st.booleans()), max_size=120))

    return garbage()


def _check(layout, garbage):
    scen, contract, per_sample = STREAMS[layout]
    cfg = wiring.shim_config(scen)
    dt = 1.0 / cfg.rate_hz
    shim = dut_shim.Shim(cfg, contract)
    t = 0.0
    for batch, advance in garbage:
        for frame in batch:
            shim.on_frame(frame, t)  # must not raise, whatever the frame
        if advance:
            t += dt
            shim.tick(t)
    t0 = t
    for k, sample in enumerate(per_sample, start=1):
        now = t0 + k * dt
        for f in sample:
            shim.on_frame(f, now)
        shim.tick(now)
    assert int(shim.state) == 3, (shim.state, shim.fault_bits, dict(shim.counters))  # ALIGNED
    # ALIGNED means the alignment started at least fine_s before the end: judge it as an alignment
    # started that late (the shortest averaging time, the widest tolerance; no warm-up, so the
    # prediction does not depend on when it started)
    pred, tol = _judged_late(layout)
    roll, pitch, heading = shim.attitude()
    err = {"roll": roll, "pitch": pitch, "heading": (heading + math.pi) % (2 * math.pi) - math.pi}
    for axis, e in err.items():
        p = float(np.atleast_1d(getattr(pred, f"{axis}_err_rad"))[0])
        bound = float(np.atleast_1d(getattr(tol, f"{axis}_rad"))[0])
        assert abs(e - p) <= bound, (axis, e, p, bound)


@functools.cache
def _judged_late(layout):
    """The oracle's prediction and tolerance at the valid stream's end for an alignment started
    FINE_S before it: the same scenario and time for every example of a layout, so computed once."""
    scen, _contract, per_sample = STREAMS[layout]
    t_end = len(per_sample) * (1.0 / wiring.shim_config(scen).rate_hz)
    late = override(scen, {"alignment.start_s": t_end - FINE_S})
    return oracle.predict(late, [t_end]), oracle.tolerance(late, [t_end])


SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large], derandomize=True)


def test_the_valid_stream_alone_aligns():
    _check("classic", [])
    _check("fd", [])


@pytest.mark.slow  # 60 examples of whole alignments (about 2 s of CPU)
@settings(max_examples=60, **SETTINGS)
@given(garbage=frames(dbc.load("classic")))
def test_garbage_then_valid_stream_classic(garbage):
    _check("classic", garbage)


@settings(max_examples=25, **SETTINGS)
@given(garbage=frames(dbc.load("fd")))
def test_garbage_then_valid_stream_fd(garbage):
    _check("fd", garbage)
