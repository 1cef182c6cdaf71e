"""Receiving: E2E validity state machine, sample assembly, unwrapping, loss, plausibility, fuzz.

Most checks compare two runs sample for sample: a faulted stream must give *exactly* the numbers
of a clean stream that lacks the same samples (a bad frame updates nothing; halves of two
samples are never combined; held samples are used unchanged once the stream is VALID again).
"""

import math

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import dbc
from dut_helpers import Run, Scene, decode_outputs, sample_signals, status_signals
from dut_shim import AlignState, AlignmentConfig, Shim, ShimConfig, StreamState
from dut_shim.alignment import FAULT_IMU_INVALID

CONTRACT = dbc.load("classic")
RATE = 50.0
DT = 1.0 / RATE
SCENE = Scene(lat=math.radians(36.37), heading=math.radians(40.0), roll=0.01, pitch=-0.005, rate_hz=RATE)


def make_shim(contract=CONTRACT, **align_kw):
    kw = dict(initial="given", fine_s=6.0, settle_s=2.0, initial_heading_rad=math.radians(40.0),
              initial_roll_rad=0.01, initial_pitch_rad=-0.005)
    kw.update(align_kw)
    cfg = ShimConfig(latitude_rad=SCENE.lat, rate_hz=RATE, gyro_weight_rad=SCENE.gyro_weight,
                     accel_weight_mps=SCENE.accel_weight, alignment=AlignmentConfig(**kw))
    return Shim(cfg, contract)


class Feeder:
    """Encodes the scene's samples with one sender encoder and feeds a shim in lock-step."""

    def __init__(self, shim, contract=CONTRACT, scene=SCENE):
        self.shim, self.contract, self.scene = shim, contract, scene
        self.enc = contract.encoder()
        self.run = Run()

    def frames(self, k, counts=None):
        row = self.scene.counts(np.array([k]))[0] if counts is None else counts
        return self.enc.encode_stream("imu_sample", sample_signals(k, row), timestamp=k * DT)

    def deliver(self, frames, now_s):
        for f in frames:
            self.shim.on_frame(f, now_s)

    def tick(self, now_s):
        decode_outputs(self.contract, self.shim.tick(now_s), self.run)

    def step(self, k, mutate=None):
        fs = self.frames(k)
        if mutate is not None:
            fs = mutate(fs)
        self.deliver(fs, k * DT)
        self.tick(k * DT)


def final(shim):
    return shim.attitude() + shim.diag()


def run_clean(n, drop=(), skip=(), shim=None):
    """The reference: n samples; those in `drop` are lost on the bus (the sender encoded them,
    its E2E counters advanced), those in `skip` were never produced (no E2E gap at all)."""
    shim = shim or make_shim()
    f = Feeder(shim)
    for k in range(1, n + 1):
        if k in drop:
            f.frames(k)
            f.tick(k * DT)
        elif k in skip:
            f.tick(k * DT)
        else:
            f.step(k)
    return shim, f


def test_validity_never_seen_valid_stale_recovered():
    shim = make_shim()
    f = Feeder(shim)
    # never seen: NODATA, WAIT published on the receive clock, no fault bits
    for j in range(1, 12):
        f.tick(j * DT)
    assert shim.stream_states["imu_sample"] is StreamState.NODATA
    assert f.run.states and all(s["AlignState"] == AlignState.WAIT for s in f.run.states)
    assert all(s["FaultImuInvalid"] == s["FaultTimeout"] == 0 for s in f.run.states)
    # valid: INIT for the first min_ok - 1 checks, VALID at the 6th
    t0 = 1.0
    seen = []
    for k in range(1, 21):
        fs = f.frames(k)
        f.deliver(fs, t0 + k * DT)
        f.tick(t0 + k * DT)
        seen.append(shim.stream_states["imu_sample"])
    assert seen[:5] == [StreamState.INIT] * 5 and seen[5] is StreamState.VALID and set(seen[5:]) == {StreamState.VALID}
    assert shim.state is AlignState.FINE
    # stale: the sender stalls (its counters stop); the window drains to INVALID after 3 empty
    # checks (6 OK needed of 8), the deadline (5 periods) sets FaultTimeout on the bus
    states, timeouts = [], []
    for j in range(1, 9):
        f.tick(t0 + (20 + j) * DT)
        states.append(shim.stream_states["imu_sample"])
        timeouts.append(f.run.states[-1]["FaultTimeout"] if f.run.states[-1] else None)
    assert states[:2] == [StreamState.VALID] * 2 and states[2] is StreamState.INVALID
    assert shim.fault_bits & 8 and f.run.states[-1]["FaultTimeout"] == 1  # 8 = FaultTimeout
    assert shim.state is AlignState.FINE  # 8 periods (0.16 s) < max_invalid_s (0.5 s): hold
    # recovered: samples resume with the next counter; VALID again after 6 good checks
    states = []
    for i, k in enumerate(range(21, 40)):
        now = t0 + (28 + i + 1) * DT
        f.deliver(f.frames(k), now)
        f.tick(now)
        states.append(shim.stream_states["imu_sample"])
    assert StreamState.VALID in states and states[-1] is StreamState.VALID
    assert shim.fault_bits == 0 and shim.counters["imu_samples_lost"] == 0
    assert shim.state is AlignState.FINE


def _bad_copies(n_copies):
    """A frame hook adding ``n_copies`` copies of the sample's first frame with one flipped bit (bad CRC)."""
    def hook(fs):
        bad = []
        for j in range(n_copies):
            d = bytearray(fs[j % len(fs)].data)
            d[5] ^= 0x10
            bad.append(can.Message(arbitration_id=fs[j % len(fs)].arbitration_id, data=bytes(d), is_extended_id=False))
        return fs + bad
    return hook


def test_bad_counter_invalid_recovered_and_holding_changes_nothing():
    # A burst of bad-CRC copies beside the good frames of samples 100..103, 20 per sample: over
    # the window (8 checks, 8 good samples) 80 error frames > e2e_max_error_ratio (2) x 8, so the
    # stream is INVALID although each sample arrived; the good frames keep coming and are held,
    # then used unchanged once the burst has left the window: the clean run's result, to the bit.
    n = 400
    ref, _ = run_clean(n)
    shim = make_shim()
    f = Feeder(shim)
    states = []
    for k in range(1, n + 1):
        f.step(k, _bad_copies(20) if 100 <= k <= 103 else None)
        states.append(shim.stream_states["imu_sample"])
    assert states[98] is StreamState.VALID and states[102] is StreamState.INVALID
    assert states[-1] is StreamState.VALID
    assert shim.counters["crc_errors"] == 80 and shim.counters["samples_held"] > 0
    assert shim.state is AlignState.ALIGNED and shim.fault_bits == 0
    assert final(shim) == final(ref)


def test_garbage_from_a_second_sender_below_the_ratio_is_discarded():
    # Issue 13 item 14: about 150 bad frames/s from a second sender beside a 100 Hz IMU whose every
    # sample arrives, i.e. 1.5 per sample (alternately 1 and 2): each bad frame is an error for
    # itself only; every check saw its good sample, and 1.5 < e2e_max_error_ratio = 2 error frames
    # per good sample over the window, so the stream stays VALID: no fault, nothing lost, and the
    # result is the clean run's to the last bit. (Before: FAULT FaultImuInvalid, 0 samples lost.)
    n = 400
    ref, _ = run_clean(n)
    shim = make_shim()
    f = Feeder(shim)
    states = set()
    for k in range(1, n + 1):
        f.step(k, _bad_copies(1 + k % 2))
        if k > 10:
            states.add(shim.stream_states["imu_sample"])
    assert states == {StreamState.VALID}
    assert shim.counters["crc_errors"] == sum(1 + k % 2 for k in range(1, n + 1))
    assert shim.counters["imu_samples_lost"] == 0 and shim.fault_bits == 0 and shim.counters["faults"] == 0
    assert shim.state is AlignState.ALIGNED and final(shim) == final(ref)


def test_garbage_above_the_ratio_makes_the_stream_invalid_and_faults():
    # The other side of the threshold: 3 bad frames per good sample, sustained (3 > 2): the window
    # sums 24 error frames against 8 good samples, so the stream is INVALID although every sample
    # arrives, and after max_invalid_s the alignment faults with FaultImuInvalid (no samples lost).
    n = 400
    shim = make_shim()
    f = Feeder(shim)
    for k in range(1, n + 1):
        f.step(k, _bad_copies(3) if k > 50 else None)
    assert shim.stream_states["imu_sample"] is StreamState.INVALID
    assert shim.state is AlignState.FAULT and shim.fault_bits & FAULT_IMU_INVALID
    assert shim.counters["imu_samples_lost"] == 0


def test_e2e_counter_jump_discards_and_resynchronises():
    # A forced E2E counter jump (beyond E2EMaxDeltaCounter) on every frame of sample 50 makes
    # them WRONG_SEQUENCE: the sample is not used and the checker resynchronises on it; three
    # such samples in a row drain the window (INVALID), then it recovers.
    n = 300
    shim = make_shim()
    f = Feeder(shim)
    states = []
    for k in range(1, n + 1):
        fs = f.frames(k)
        if k in (50, 51, 52):  # re-encode each frame with its E2E counter 6 ahead of the sequence
            jumped = []
            for fr in fs:
                name = CONTRACT.by_id[(fr.arbitration_id, False)].name
                jumped.append(f.enc.encode(name, CONTRACT.checker().decode(fr),
                                           counter=(f.enc.peek_counter(name) + 6) % 15))
            fs = jumped
        f.deliver(fs, k * DT)
        f.tick(k * DT)
        states.append(shim.stream_states["imu_sample"])
    assert shim.counters["counter_errors"] == 6 * 3
    assert StreamState.INVALID in states[50:60] and states[-1] is StreamState.VALID
    ref, _ = run_clean(n, skip={50, 51, 52})
    assert shim.counters["imu_samples_lost"] == 3
    assert final(shim) == final(ref)  # the lost samples were bridged exactly as in the reference


def test_no_partial_update_from_a_sample_with_a_bad_frame():
    n = 300
    ref, _ = run_clean(n, skip={77})
    shim = make_shim()
    f = Feeder(shim)

    def flip_gyro_z(fs):
        fr = fs[2]
        d = bytearray(fr.data)
        d[6] ^= 0x01  # GyroCountZ changes by 2^16 counts: CRC no longer matches
        return fs[:2] + [can.Message(arbitration_id=fr.arbitration_id, data=bytes(d), is_extended_id=False)] + fs[3:]

    for k in range(1, n + 1):
        f.step(k, flip_gyro_z if k == 77 else None)
    assert shim.counters["crc_errors"] == 1
    assert shim.counters["imu_samples_lost"] == 1
    assert final(shim) == final(ref)


def test_halves_of_two_samples_are_never_mixed():
    # sample 60 loses its accelerometer frames, sample 61 its gyro frames: the gyro half of 60 and
    # the accelerometer half of 61 would make a complete-looking sample; both must be dropped.
    n = 300
    ref, _ = run_clean(n, skip={60, 61})
    shim = make_shim()
    f = Feeder(shim)
    for k in range(1, n + 1):
        if k == 60:
            f.step(k, lambda fs: fs[:3])
        elif k == 61:
            f.step(k, lambda fs: fs[3:])
        else:
            f.step(k)
    assert shim.counters["imu_samples_lost"] == 2
    assert final(shim) == final(ref)


def test_interleaved_frames_of_two_samples_assemble_correctly():
    n = 300
    ref, _ = run_clean(n)
    shim = make_shim()
    f = Feeder(shim)
    pending = None
    for k in range(1, n + 1):
        fs = f.frames(k)
        if k == 90:  # hold back half of 90 and deliver it among 91's frames
            pending = fs[3:]
            f.deliver(fs[:3], k * DT)
        elif k == 91:
            f.deliver(fs[:2] + pending + fs[2:], k * DT)
        else:
            f.deliver(fs, k * DT)
        f.tick(k * DT)
    assert shim.counters["imu_samples_lost"] == 0 and shim.counters["imu_samples_incomplete"] == 0
    assert final(shim) == final(ref)


def test_conflicting_copy_of_a_frame_voids_the_sample():
    # a second, different, CRC-valid frame of IMU_GYRO_X with the same SampleCounter: which copy
    # is right is unknowable, so the whole sample is void
    n = 200
    ref, _ = run_clean(n, skip={70})
    shim = make_shim()
    f = Feeder(shim)
    for k in range(1, n + 1):
        fs = f.frames(k)
        if k == 70:
            sig = CONTRACT.checker().decode(fs[0])
            sig["GyroCountX"] = (sig["GyroCountX"] + 1000) % 2**32
            fs = fs[:1] + [f.enc.encode("IMU_GYRO_X", sig)] + fs[1:]
        f.deliver(fs, k * DT)
        f.tick(k * DT)
    assert shim.counters["conflicting_frames"] == 1
    assert final(shim) == final(ref)


@pytest.mark.parametrize("lost", [1, 2, 3])
def test_losses_within_tolerance_are_bridged_and_counted(lost):
    # E2E (P11, E2EMaxDeltaCounter 2): a loss of 1 frame per message is OK_SOME_LOST; a loss of
    # n >= 2 is WRONG_SEQUENCE for the next frame too, so n + 1 samples are unusable.
    n = 400
    drop = set(range(120, 120 + lost))
    shim, _ = run_clean(n, drop=drop)
    unusable = lost if lost == 1 else lost + 1
    assert shim.counters["imu_samples_lost"] == unusable
    assert shim.state is AlignState.ALIGNED and shim.fault_bits == 0
    # bridging spreads the exact total over the gap: the attitude stays within the quantisation
    # scale of the clean run (the rolling counts lose no angle or velocity)
    ref, _ = run_clean(n)
    a, b = np.array(final(shim)[:2]), np.array(final(ref)[:2])
    assert np.max(np.abs(a - b)) < 1e-8


def test_loss_beyond_tolerance_is_a_fault():
    # max_lost_samples = 4: losing 4 (5 unusable with the E2E resynchronisation) faults; the
    # restart policy (default "restart") starts a fresh alignment 1 s after the stream is VALID
    # again, which cannot reach ALIGNED within this run (fine_s = 6 s)
    shim, f = run_clean(400, drop=set(range(120, 124)))
    faults = [s for s in f.run.states if s["AlignState"] == AlignState.FAULT]
    assert faults and all(s["FaultSampleLoss"] == 1 for s in faults)
    assert faults[0]["SampleCounter"] in range(119, 131)  # the hold publishes the last used sample
    assert not any(s["AlignState"] == AlignState.ALIGNED for s in f.run.states)
    assert shim.counters["restarts"] == 1 and shim.state is AlignState.FINE


def test_rolling_counter_wrap_and_offset_start():
    # counts that do not start at zero and wrap past 2^32 during the run (accelerometer z wraps
    # every 2^32 * 1e-7 / 9.8 = 44 s at this weight; the offsets make every axis wrap early)
    offsets = (2**32 - 3000, 2**32 - 7, 2**31 + 5, 2**32 - 100000, 2**32 - 1, 2**32 - 5 * 10**6)
    sc_off = Scene(**{**SCENE.__dict__, "offsets": offsets})
    ref = make_shim(start_s=1.0)
    shim = make_shim(start_s=1.0)
    fr, fo = Feeder(ref), Feeder(shim, scene=sc_off)
    for k in range(1, 500):
        fr.step(k)
        fo.step(k)
    c = sc_off.counts(np.array([1, 499]))
    assert (c[1] < c[0]).any()  # some counter really wrapped
    assert final(shim) == final(ref)  # the increments are the same integers


def test_sample_counter_wrap_and_epoch_from_the_time_tag():
    # a late joiner: the shim first sees sample 65500 (655 s after power-on); the IMU status
    # TimeTag resolves the 65536-epoch, so the IMU time base continues through the wrap.
    k0 = 65500
    for with_status in (True, False):
        shim = make_shim()
        f = Feeder(shim)
        for k in range(k0, k0 + 100):
            fs = f.frames(k)
            if with_status:
                fs = [f.enc.encode("IMU_STATUS", status_signals(k * DT))] + fs
            f.deliver(fs, k * DT)
            f.tick(k * DT)
        last = k0 + 99
        if with_status:
            assert shim.imu_time_s == pytest.approx(last * DT)
        else:  # no time tag: epoch 0 is assumed
            assert shim.imu_time_s == pytest.approx((last % 65536 + 65536) * DT)
        assert shim.counters["imu_samples_lost"] == 0 and shim.state is AlignState.FINE
        assert (last - f.run.states[-1]["SampleCounter"]) % 65536 < 5  # published every 5th sample


def test_implausible_increment_with_good_crc_is_counted_and_not_used():
    n = 300
    ref, _ = run_clean(n, skip={150})
    shim = make_shim()
    f = Feeder(shim)
    for k in range(1, n + 1):
        if k == 150:
            counts = SCENE.counts(np.array([k]))[0].copy()
            counts[0] = (counts[0] + 5 * 10**7) % 2**32  # +0.05 rad in 20 ms: 2.5 rad/s > 10 deg/s
            fs = f.frames(k, counts)
            f.deliver(fs, k * DT)
            f.tick(k * DT)
        else:
            f.step(k)
    assert shim.counters["implausible"] == 1 and shim.counters["crc_errors"] == 0
    assert shim.state is AlignState.ALIGNED
    assert final(shim) == final(ref)  # the next good sample bridged over it, as over a lost one


def test_specific_force_far_from_gravity_is_implausible():
    shim = make_shim()
    f = Feeder(shim)
    for k in range(1, 100):
        if k == 50:
            counts = SCENE.counts(np.array([k]))[0].copy()
            counts[5] = (counts[5] + 6 * 10**6) % 2**32  # +0.6 m/s in 20 ms: 30 m/s^2 more than g
            f.deliver(f.frames(k, counts), k * DT)
            f.tick(k * DT)
        else:
            f.step(k)
    assert shim.counters["implausible"] == 1


def test_error_frames_remote_frames_unknown_ids_are_ignored():
    shim = make_shim()
    f = Feeder(shim)
    junk = [can.Message(is_error_frame=True),
            can.Message(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, dlc=8),
            can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x01\x02"),
            can.Message(arbitration_id=0x100, is_extended_id=True, data=b"\x00" * 8)]
    short = can.Message(arbitration_id=0x100, is_extended_id=False, data=b"\x00" * 3)
    for k in range(1, 200):
        f.step(k, lambda fs: junk[:2] + fs[:3] + junk[2:] + fs[3:] + ([short] if k == 100 else []))
    ref, _ = run_clean(199)
    c = shim.counters
    assert c["error_frames"] == 199 and c["remote_frames"] == 199 and c["unknown_ids"] == 2 * 199
    # a wrong-length frame on an IMU ID is an E2E error (one is within max_error) but changes nothing
    assert c["length_errors"] == 1
    assert final(shim) == final(ref)


@pytest.mark.slow  # 300 examples, two layouts (about 2 s of CPU: a shim per example and layout)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(
    st.sampled_from([0x100, 0x101, 0x105, 0x110, 0x200, 0x213, 0x7FF, 0x0, 0x1FFFFFFF]),
    st.booleans(), st.binary(min_size=0, max_size=64), st.booleans(), st.booleans(), st.booleans()),
    min_size=1, max_size=40))
def test_no_frame_makes_the_shim_raise(frames):
    for layout in ("classic", "fd"):
        shim = make_shim(dbc.load(layout))
        t = 0.0
        for fid, ext, data, err, rtr, fd in frames:
            if fid > 0x7FF:
                ext = True
            msg = can.Message(arbitration_id=fid, is_extended_id=ext, data=data, is_error_frame=err,
                              is_remote_frame=rtr and not fd, is_fd=fd, check=False)
            t += 0.001
            shim.on_frame(msg, t)
            shim.tick(t)
        c = shim.counters
        assert c["frames_received"] == len(frames)
        accounted = sum(c[n] for n in ("imu_frames", "status_frames", "other_frames", "unknown_ids", "error_frames",
                                       "remote_frames", "crc_errors", "length_errors", "counter_errors",
                                       "repeated_frames", "undecodable"))
        assert accounted == len(frames)
        assert shim.state is AlignState.WAIT


def test_sender_restart_in_wait_resynchronises_without_a_fault():
    shim = make_shim(start_s=5.0)
    f = Feeder(shim)
    for k in range(1, 100):
        f.step(k)
    f.enc.reset()  # the IMU restarts: E2E counters and the sample counter from zero
    t_base = 100 * DT
    for k in range(1, 120):
        fs = f.frames(k)
        f.deliver(fs, t_base + k * DT)
        f.tick(t_base + k * DT)
    assert shim.counters["resyncs"] >= 1
    assert shim.state in (AlignState.WAIT, AlignState.FINE) and shim.fault_bits == 0
    assert shim.imu_time_s == pytest.approx(119 * DT)  # the new time base
