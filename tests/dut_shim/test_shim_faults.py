"""FAULT: entered and published when the input is invalid beyond tolerance; never ALIGNED after.

Restart policy under test (documented in dut_shim/shim.py): "restart" begins a fresh alignment
(coarse again) once the IMU stream has been VALID with no new fault event for
faults.restart_valid_s; "latch" stays in FAULT until reset().
"""

import math

import can
import numpy as np
import pytest

import dbc
from dut_helpers import Run, Scene, decode_outputs, sample_signals, status_signals
from dut_shim import (
    FAULT_IMPLAUSIBLE, FAULT_IMU_BIT, FAULT_SAMPLE_LOSS, AlignState, AlignmentConfig, DitherConfig, FaultConfig,
    Shim, ShimConfig, fault_names,
)

CONTRACT = dbc.load("classic")
RATE = 50.0
DT = 1.0 / RATE
SCENE = Scene(lat=math.radians(-20.0), heading=math.radians(250.0), rate_hz=RATE)
COARSE_S, FINE_S = 2.0, 4.0


def make_shim(restart="restart", tx_bus=None, dither=None, **faults):
    cfg = ShimConfig(latitude_rad=SCENE.lat, rate_hz=RATE, gyro_weight_rad=SCENE.gyro_weight,
                     accel_weight_mps=SCENE.accel_weight,
                     alignment=AlignmentConfig(coarse_s=COARSE_S, fine_s=FINE_S, settle_s=1.0),
                     faults=FaultConfig(restart=restart, **faults), dither=dither or DitherConfig())
    return Shim(cfg, CONTRACT, tx_bus=tx_bus)


class Sim:
    """A stationary IMU sending at RATE, the shim ticking on the same (IMU) clock."""

    def __init__(self, shim, scene=SCENE):
        self.shim, self.scene = shim, scene
        self.enc = CONTRACT.encoder()
        self.run = Run()
        self.now = 0.0
        self.k = 0
        self.count_offset = np.zeros(6, dtype=np.int64)
        self.status = {}

    def send(self, n, *, silent=False, keep_counting=True, status_every=5):
        for _ in range(n):
            self.now += DT
            if not silent or keep_counting:
                self.k += 1
            if not silent:
                row = (self.scene.counts(np.array([self.k]))[0] + self.count_offset) % 2**32
                frames = self.enc.encode_stream("imu_sample", sample_signals(self.k, row))
                if self.k % status_every == 0:
                    frames.append(self.enc.encode("IMU_STATUS", status_signals(self.k * DT, **self.status)))
                for f in frames:
                    self.shim.on_frame(f, self.now)
            decode_outputs(CONTRACT, self.shim.tick(self.now), self.run)

    def states(self):
        return [s["AlignState"] for s in self.run.states]


def test_silent_imu_beyond_tolerance_faults_and_is_published():
    sim = Sim(make_shim(restart="latch"))
    sim.send(int((COARSE_S + 1.0) * RATE))  # in FINE
    assert sim.shim.state is AlignState.FINE
    sim.send(int(0.4 * RATE), silent=True)  # 0.4 s < max_invalid_s = 0.5 s: hold, say so
    assert sim.shim.state is AlignState.FINE
    last = sim.run.states[-1]
    assert last["AlignState"] == AlignState.FINE and last["FaultTimeout"] == 1 and last["FaultImuInvalid"] == 0
    sim.send(int(0.3 * RATE), silent=True)  # now 0.7 s without data
    assert sim.shim.state is AlignState.FAULT
    last = sim.run.states[-1]
    assert last["AlignState"] == AlignState.FAULT and last["FaultImuInvalid"] == 1 and last["FaultTimeout"] == 1
    # states go on being published on the receive clock while the IMU is silent (100 ms cycle)
    assert sum(1 for s in sim.run.states if s["AlignState"] == AlignState.FAULT) >= 1
    # data come back; latched: FAULT forever, never ALIGNED, although the alignment's timeline
    # (coarse + fine) has long passed
    sim.send(int((COARSE_S + FINE_S + 3) * RATE))
    assert sim.shim.state is AlignState.FAULT
    assert AlignState.ALIGNED not in sim.states()
    assert sim.run.states[-1]["FaultImuInvalid"] == 1 and sim.run.states[-1]["FaultTimeout"] == 1
    assert fault_names(sim.shim.fault_bits) == ["FaultImuInvalid", "FaultTimeout"]  # live timeout cleared
    # the operator resets: a fresh alignment, ALIGNED only after a full coarse + fine
    sim.shim.reset()
    k_reset = sim.k
    sim.send(int((COARSE_S + FINE_S) * RATE) + 2)
    aligned = [s for s in sim.run.states if s["AlignState"] == AlignState.ALIGNED]
    assert aligned and all(s["SampleCounter"] >= k_reset + (COARSE_S + FINE_S) * RATE for s in aligned)
    assert all(s["FaultImuInvalid"] == 0 for s in aligned)


def test_restart_policy_starts_a_fresh_coarse_alignment():
    shim = make_shim(restart="restart", restart_valid_s=1.0)
    sim = Sim(shim)
    sim.send(int((COARSE_S + 1.0) * RATE))
    sim.send(int(1.0 * RATE), silent=True)
    assert shim.state is AlignState.FAULT
    k_back = sim.k + 1
    sim.send(int(0.8 * RATE))  # VALID again after 6 samples, but not yet for 1 s
    assert shim.state is AlignState.FAULT
    sim.send(int(0.5 * RATE))
    assert shim.state is AlignState.COARSE and shim.counters["restarts"] == 1
    restart = next(s for s in sim.run.states if s["SampleCounter"] > k_back and s["AlignState"] == AlignState.COARSE)
    k_restart = restart["SampleCounter"] - round(restart["ElapsedTime"] * RATE)
    # the restart comes restart_valid_s (1 s) after the stream turned VALID (6 samples after k_back)
    assert abs(k_restart - (k_back + 5 + RATE * 1.0)) <= 2
    assert restart["FaultImuInvalid"] == 0 and restart["FaultTimeout"] == 0
    sim.send(int((COARSE_S + FINE_S) * RATE))
    aligned = [s for s in sim.run.states if s["AlignState"] == AlignState.ALIGNED]
    assert aligned, "the restarted alignment reaches ALIGNED"
    # first ALIGNED output on the 100 ms grid (every 5th sample) at or after the end of fine
    assert 0 <= aligned[0]["SampleCounter"] - (k_restart + (COARSE_S + FINE_S) * RATE) < 5
    assert aligned[0]["ElapsedTime"] == pytest.approx((aligned[0]["SampleCounter"] - k_restart) / RATE, abs=0.006)
    # nothing ALIGNED between the fault and the end of the restarted alignment's fine phase
    first_fault = next(s["SampleCounter"] for s in sim.run.states if s["AlignState"] == AlignState.FAULT)
    assert all(s["SampleCounter"] >= k_restart + (COARSE_S + FINE_S) * RATE
               for s in sim.run.states if s["AlignState"] == AlignState.ALIGNED)
    assert first_fault < k_restart


def test_bit_failure_faults_and_clears():
    shim = make_shim(restart="restart", restart_valid_s=0.5)
    sim = Sim(shim)
    sim.send(int(1.0 * RATE))
    sim.status = {"gyro_bit": 1}
    sim.send(10)
    assert shim.state is AlignState.FAULT and sim.run.states[-1]["FaultImuBit"] == 1
    sim.send(int(2.0 * RATE))
    assert shim.state is AlignState.FAULT  # the BIT still fails: no restart
    sim.status = {}
    sim.send(int(0.8 * RATE))
    assert shim.state is AlignState.COARSE and shim.counters["bit_failures"] > 0


def test_dither_mode_contradicting_the_imu_is_an_imu_fault():
    shim = make_shim(restart="latch")  # configured "stripped"
    sim = Sim(shim)
    sim.status = {"dither_raw": 1}
    sim.send(20)
    assert shim.state is AlignState.FAULT and shim.fault_bits & FAULT_IMU_BIT
    assert shim.counters["dither_mismatch"] > 0


def test_permanent_count_jump_is_implausible_then_recovers():
    shim = make_shim(restart="restart", restart_valid_s=0.5)
    sim = Sim(shim)
    sim.send(int((COARSE_S + 0.5) * RATE))
    sim.count_offset[1] = 10**8  # gyro y jumps by 0.1 rad once and stays there (a corrupted counter)
    sim.send(20)
    assert shim.state is AlignState.FAULT
    assert shim.fault_bits & FAULT_IMPLAUSIBLE and not shim.fault_bits & FAULT_SAMPLE_LOSS
    assert shim.counters["implausible"] == shim.config.faults.max_lost_samples + 1
    sim.send(int(1.0 * RATE))
    assert shim.state is AlignState.COARSE  # re-referenced on the new counts, fresh alignment


def test_sender_restart_during_fine_faults_then_resynchronises():
    shim = make_shim(restart="restart", restart_valid_s=0.5)
    sim = Sim(shim)
    sim.send(int((COARSE_S + 1.0) * RATE))
    sim.enc.reset()
    sim.k = 0  # the IMU restarted: sample counter, rolling counts and E2E counters from zero
    sim.send(int(1.5 * RATE))
    faults = [s for s in sim.run.states if s["AlignState"] == AlignState.FAULT]
    assert faults and faults[0]["FaultSampleLoss"] == 1
    assert shim.state is AlignState.COARSE and shim.counters["resyncs"] >= 1
    assert shim.imu_time_s == pytest.approx(sim.k * DT)  # the new time base


def test_no_aligned_for_an_alignment_with_invalid_input_even_at_its_end():
    # the fault comes 0.1 s before the fine phase would end: ALIGNED must not follow
    shim = make_shim(restart="latch")
    sim = Sim(shim)
    sim.send(int((COARSE_S + FINE_S - 0.1) * RATE))
    sim.send(int(1.0 * RATE), silent=True)
    sim.send(int(2.0 * RATE))
    assert AlignState.ALIGNED not in sim.states() and shim.state is AlignState.FAULT


def test_frames_are_sent_on_the_tx_bus(tmp_path):
    ch = f"dut-tx-{tmp_path.name}"
    tx = can.Bus(interface="virtual", channel=ch)
    rx = can.Bus(interface="virtual", channel=ch)
    try:
        shim = make_shim(tx_bus=tx)
        sim = Sim(shim)
        sim.send(30)
        got = []
        while (m := rx.recv(timeout=0.0)) is not None:
            got.append(m)
        assert len(got) == shim.counters["ins_sent"] > 0
        chk = CONTRACT.checker()
        assert all(chk.check(m).usable for m in got)
    finally:
        tx.shutdown()
        rx.shutdown()


def test_dead_accelerometers_fault_the_coarse_alignment_instead_of_crashing():
    # all-zero accelerometer increments pass the default plausibility (| |f| - g | = g <= 2 g) but
    # leave the coarse alignment without a vertical: FAULT (Implausible), no exception
    class Frozen(Scene):
        def counts(self, k):
            c = Scene.counts(self, k)
            c[:, 3:] = 0  # the accelerometer counters never move
            return c

    shim = make_shim(restart="latch")
    sim = Sim(shim, scene=Frozen(**SCENE.__dict__))
    sim.send(int((COARSE_S + 0.5) * RATE))
    assert shim.state is AlignState.FAULT and shim.fault_bits & FAULT_IMPLAUSIBLE
