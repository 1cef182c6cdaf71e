"""Transmitter: frames decode through the dbc codec to the encoded counts (both layouts, over
python-can's virtual bus), status cycle, fault hook, transmit-queue-full retry and drop."""

import itertools
import math
import time

import can
import numpy as np
import pytest

import dbc
from emulator import ConfigError, Dither, ImuConfig, ImuGenerator, SimulatedClock, TemperatureModel, Transmitter, generate

_ids = itertools.count()


def _channel():
    return f"emulator-test-{next(_ids)}-{id(object())}"


def _cfg(**kw):
    base = dict(latitude_rad=math.radians(36.37), heading_rad=1.0, rate_hz=400, gyro_weight_rad=1e-8,
                accel_weight_mps=1e-6, temperature=TemperatureModel(enabled=True, gyro_tau_s=0.1, accel_tau_s=0.05),
                dither=Dither(amplitude_rad=1e-4, output="raw"))
    base.update(kw)
    return ImuConfig(**base)


def _drain(rx):
    out = []
    m = rx.recv(0)
    while m is not None:
        out.append(m)
        m = rx.recv(0)
    return out


@pytest.mark.parametrize("layout", ["classic", "fd"])
def test_frames_decode_to_the_encoded_counts_over_the_virtual_bus(layout):
    contract = dbc.load(layout)
    ch = _channel()
    tx_bus = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    rx = can.Bus(interface="virtual", channel=ch)
    try:
        cfg = _cfg()
        chunk = generate(cfg, np.random.default_rng(3), 200)
        tx = Transmitter(tx_bus, contract, cfg)
        for i in range(len(chunk)):
            tx.send(tx.frames_for_sample(chunk, i))
        frames = _drain(rx)
    finally:
        tx_bus.shutdown()
        rx.shutdown()
    checker = contract.checker()
    n_sample_msgs = len(contract.streams["imu_sample"])
    assert len(frames) == 200 * n_sample_msgs + 200 // 40  # 400 Hz, status every 100 ms
    assert tx.frames_sent == len(frames) and tx.tx_drops == 0 and tx.stats.samples == 200
    got = {}  # k mod 65536 -> merged signals of the imu_sample stream
    status = []
    for fr in frames:
        r = checker.check(fr)
        assert r.usable, r
        if r.stream == "imu_sample":
            got.setdefault(r.signals["SampleCounter"], {}).update(r.signals)
            assert fr.timestamp == pytest.approx(r.signals["SampleCounter"] / 400.0, abs=1e-12)
        else:
            assert r.stream == "imu_status"
            status.append((fr.timestamp, r.signals))
    assert sorted(got) == chunk.k.tolist()
    for i, k in enumerate(chunk.k.tolist()):
        s = got[k]
        assert [s["GyroCountX"], s["GyroCountY"], s["GyroCountZ"]] == (chunk.gyro_counts[i] % 2**32).tolist()
        assert [s["AccelCountX"], s["AccelCountY"], s["AccelCountZ"]] == (chunk.accel_counts[i] % 2**32).tolist()
    assert [round(t * 1000) for t, _ in status] == [100, 200, 300, 400, 500]
    for t, s in status:
        i = int(round(t * 400)) - 1
        assert s["TimeTag"] == round(t * 1000)
        # 0.05 degC per LSB on the wire: decoded within half an LSB
        assert s["GyroTemp"] == pytest.approx(chunk.gyro_temp_degC[i], abs=0.025 + 1e-9)
        assert s["AccelTemp"] == pytest.approx(chunk.accel_temp_degC[i], abs=0.025 + 1e-9)
        assert s["WarmingUp"] == int(chunk.warming_up[i])
        assert s["DitherRaw"] == 1 and s["GyroBitFail"] == 0 and s["AccelBitFail"] == 0
    assert status[0][1]["WarmingUp"] == 1 and status[-1][1]["WarmingUp"] == 0  # 25 degC to heat, tau 0.1 s: within 0.5 degC after 0.1 ln(50) = 0.39 s


def test_sample_counter_and_counts_wrap_on_the_wire():
    contract = dbc.load("fd")
    # ~0.9 * 2**31 accel counts per sample on z: wraps the 32-bit counter every ~2 samples
    q = 9.8 / 400 / (0.9 * 2**31)
    cfg = ImuConfig(latitude_rad=0.0, rate_hz=400, accel_weight_mps=q)
    gen = ImuGenerator(cfg, np.random.default_rng(0))
    gen.next_chunk(65530)
    chunk = gen.next_chunk(12)
    tx = Transmitter(None, contract, cfg)
    checker = contract.checker()
    counters = []
    for i in range(len(chunk)):
        (frame,) = [f for f in tx.frames_for_sample(chunk, i) if f.arbitration_id == contract.spec("IMU_SAMPLE").frame_id]
        s = checker.check(frame).signals
        counters.append(s["SampleCounter"])
        assert s["AccelCountZ"] == int(chunk.accel_counts[i, 2]) % 2**32
    assert counters == [65531, 65532, 65533, 65534, 65535, 0, 1, 2, 3, 4, 5, 6]
    assert chunk.accel_counts[-1, 2] > 2**32 * 1000


def test_status_cycle_must_be_a_whole_number_of_samples():
    with pytest.raises(ConfigError, match=r"rate_hz = 333.0 must give a whole number of samples per status cycle of 100 ms"):
        Transmitter(None, dbc.load("classic"), ImuConfig(latitude_rad=0.1, rate_hz=333))


class _DropEvery:
    """A trivial test fault: drops one message of the sample stream every n-th sample."""

    def __init__(self, name, n):
        self.name, self.n = name, n
        self.bound = None

    def bind(self, tx):
        self.bound = tx
        self.frame_id = tx.contract.spec(self.name).frame_id

    def apply(self, frames, t_s, k):
        if k % self.n == 0:
            return [f for f in frames if f.arbitration_id != self.frame_id]
        return frames


class _FreezeCounter:
    """Re-encodes one message with its E2E counter frozen from sample k0 on (through the encoder)."""

    def __init__(self, name, k0):
        self.name, self.k0 = name, k0

    def bind(self, tx):
        self.tx = tx
        self.frame_id = tx.contract.spec(self.name).frame_id
        self.frozen = None

    def apply(self, frames, t_s, k):
        out = []
        for f in frames:
            if f.arbitration_id == self.frame_id and k >= self.k0:
                r = self.tx.contract.checker().check(f)  # a fresh checker: just decode
                if self.frozen is None:
                    self.frozen = r.counter
                signals = r.signals
                f = self.tx.encoder.encode(self.name, signals, timestamp=t_s, counter=self.frozen, advance=False)
            out.append(f)
        return out


def test_fault_hook_acts_on_the_frame_stream_before_sending():
    contract = dbc.load("classic")
    cfg = _cfg()
    chunk = generate(cfg, np.random.default_rng(1), 40)
    calls = []

    def spy(frames, t_s, k):
        calls.append((k, t_s, len(frames)))
        return frames

    drop = _DropEvery("IMU_GYRO_Y", 5)
    freeze = _FreezeCounter("IMU_ACCEL_Z", 30)
    tx = Transmitter(None, contract, cfg, faults=[drop, freeze, spy])
    assert drop.bound is tx
    checker = contract.checker()
    statuses = {"IMU_GYRO_Y": [], "IMU_ACCEL_Z": []}
    for i in range(len(chunk)):
        for f in tx.frames_for_sample(chunk, i):
            r = checker.check(f)
            if r.name in statuses:
                statuses[r.name].append((int(chunk.k[i]), r.status))
    # the spy (last in the list) sees what the others left: 5 frames on every 5th sample, else 6,
    # plus the status frame at k = 40
    assert [c[2] for c in calls] == [(5 if k % 5 == 0 else 6) + (1 if k == 40 else 0) for k in range(1, 41)]
    assert [c[0] for c in calls] == list(range(1, 41)) and calls[0][1] == pytest.approx(1 / 400)
    gy = dict(statuses["IMU_GYRO_Y"])
    assert 5 not in gy and gy[6] == dbc.Status.OK_SOME_LOST  # one frame lost, within tolerance
    az = dict(statuses["IMU_ACCEL_Z"])
    assert az[29] == dbc.Status.OK and all(az[k] == dbc.Status.REPEATED for k in range(31, 41))


def test_a_fault_must_be_callable_or_have_apply():
    with pytest.raises(TypeError, match="a fault must have apply"):
        Transmitter(None, dbc.load("classic"), _cfg(), faults=[42])


class _FlakyBus(can.BusABC):
    """Fails the first ``fail`` sends of every frame with CanOperationError (like ENOBUFS)."""

    def __init__(self, fail, clock=None, work_s=0.0):
        self.fail_each = fail
        self.left = fail
        self.sent = []
        self.attempts = 0
        self.clock = clock
        self.work_s = work_s
        super().__init__(channel="flaky")

    def send(self, msg, timeout=None):
        self.attempts += 1
        if self.clock is not None:
            self.clock.advance(self.work_s)
        if self.left > 0:
            self.left -= 1
            raise can.CanOperationError("Failed to transmit: [Errno 105] No buffer space available")
        self.sent.append(msg)
        self.left = self.fail_each

    def _recv_internal(self, timeout):
        return None, False


def test_full_transmit_queue_is_retried_until_it_goes_through():
    clock = SimulatedClock()
    bus = _FlakyBus(fail=3)
    cfg = _cfg()
    chunk = generate(cfg, np.random.default_rng(0), 2)
    tx = Transmitter(bus, dbc.load("classic"), cfg, clock=clock, retry_timeout_s=0.01, retry_interval_s=1e-4)
    n = tx.send(tx.frames_for_sample(chunk, 0))
    bus.shutdown()
    assert n == 6 and len(bus.sent) == 6 and tx.tx_drops == 0
    assert tx.tx_retries == 18 and bus.attempts == 24
    assert clock.now_s == pytest.approx(18 * 1e-4)  # slept one retry interval per failure


def test_a_queue_that_stays_full_counts_every_frame_as_a_drop_at_its_deadline():
    clock = SimulatedClock(start_s=100.0)
    bus = _FlakyBus(fail=10**9)
    cfg = _cfg()
    chunk = generate(cfg, np.random.default_rng(0), 1)
    tx = Transmitter(bus, dbc.load("classic"), cfg, clock=clock, retry_interval_s=1e-4)
    deadline = 100.0025
    n = tx.send(tx.frames_for_sample(chunk, 0), deadline=deadline)
    bus.shutdown()
    assert n == 0 and tx.tx_drops == 6 and tx.frames_sent == 0
    assert "No buffer space available" in tx.last_error
    # retried up to the deadline, never past it: the last sleep is clipped to the deadline
    assert clock.now_s == pytest.approx(deadline, abs=1e-12)
    assert tx.stats.tx_drops == 6


def test_virtual_bus_with_a_full_receive_queue_is_a_counted_drop():
    ch = _channel()
    tx_bus = can.Bus(interface="virtual", channel=ch)
    rx = can.Bus(interface="virtual", channel=ch, rx_queue_size=3)  # a receiver that stopped reading
    try:
        cfg = _cfg()
        chunk = generate(cfg, np.random.default_rng(0), 1)
        tx = Transmitter(tx_bus, dbc.load("classic"), cfg, retry_timeout_s=0.05, retry_interval_s=1e-3)
        t0 = time.monotonic()
        n = tx.send(tx.frames_for_sample(chunk, 0))
        elapsed = time.monotonic() - t0
    finally:
        tx_bus.shutdown()
        rx.shutdown()
    assert n == 3 and tx.frames_sent == 3 and tx.tx_drops == 3
    assert "CanOperationError" in tx.last_error
    # each of the 3 dropped frames waited out its 50 ms (the virtual bus blocks in put() for the
    # timeout it is given); an upper bound generous for a loaded machine
    assert 3 * 0.05 <= elapsed < 3 * 0.05 + 2.0
