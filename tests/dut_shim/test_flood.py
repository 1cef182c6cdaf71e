"""The DUT keeps its tick under any bus load (issue 13 item 9), on a bus that never runs dry.

``EndlessBus`` answers every ``recv`` at once with another frame, the worst a flood can do to a
receiver (``cangen -g 0`` on the IMU's own IDs). Before the receive budget, the drain before each
tick never ended: the loop ticked once, and neither ``duration_s`` nor the stop event was looked
at again (each test below runs the loop in a thread with a deadline, so the old code fails them
instead of hanging).
"""

from __future__ import annotations

import math
import threading
import time

import can
import pytest

import dbc
from dut_shim import AlignState, StreamState, AlignmentConfig, Shim, ShimConfig, run_on_bus
from dut_shim.alignment import FAULT_IMU_INVALID
from dut_shim.runner import receive_budget
from tests.hostprobe import Probe

CONTRACT = dbc.load("classic")
RATE = 100.0


class EndlessBus(can.BusABC):
    """A bus whose receive queue is never empty: garbage (bad CRC) on an IMU sample ID."""

    def __init__(self, arbitration_id=0x100, **kw):
        self.arbitration_id = arbitration_id
        self.sent = []
        self.reads = 0
        super().__init__(channel="endless", **kw)

    def _recv_internal(self, timeout):
        self.reads += 1
        data = bytes(((self.reads * 37 + i) & 0xFF for i in range(8)))
        return can.Message(arbitration_id=self.arbitration_id, data=data, is_extended_id=False), True

    def send(self, msg, timeout=None):
        self.sent.append(msg)


def shim():
    cfg = ShimConfig(latitude_rad=math.radians(45.0), rate_hz=RATE, gyro_weight_rad=1e-8, accel_weight_mps=1e-6,
                     alignment=AlignmentConfig(coarse_s=1.0, fine_s=2.0, settle_s=1.0))
    return Shim(cfg, CONTRACT)


def run_in_thread(target, deadline_s):
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("r", target()), daemon=True)
    t0 = time.monotonic()
    th.start()
    th.join(deadline_s)
    return out.get("r"), time.monotonic() - t0, th.is_alive()


def measure_idle_tick_rate(duration_s):
    """The loop's tick rate on this host with nothing to read (the baseline the flood is judged by)."""
    class Quiet(EndlessBus):
        def _recv_internal(self, timeout):
            if timeout:
                time.sleep(timeout)
            return None, True
    s = shim()
    summ = run_on_bus(s, Quiet(), duration_s=duration_s)
    return summ.ticks / summ.duration_s


def probe_host():
    """This host now: sleeps one tick period apart, and a tick's worst drain (one receive budget of
    flood frames read and checked by a scratch shim) as the unit of work."""
    s, bus = shim(), EndlessBus()
    budget = receive_budget(s)
    try:
        return Probe(period_s=1 / RATE, duration_s=0.2,
                     work=lambda: [s.on_frame(bus.recv(0.0), 0.0) for _ in range(budget)])
    finally:
        bus.shutdown()


def ends_within(h):
    """How long after its deadline (or its stop event) a flooded loop may end, and the thread that ran
    it be joined: the tick under way (one period, at most one budget of work) plus the next
    wake-up's lateness, and the joining thread's own wake-up. Factor 3 for a host whose load moves."""
    return 1 / RATE + 3 * (h.work_max_s + 2 * h.late_max_s)


def test_budget_is_derived_from_the_traffic_of_one_tick():
    # classic layout: 6 frames per sample, IMU_STATUS every 100 ms (0.1 per 10 ms tick), 2 error
    # frames per good sample tolerated: 2 x 8.1 = 16.2 -> 17
    assert receive_budget(shim()) == 17


@pytest.mark.slow  # 2.7 s on the real clock: a 2 s flooded loop, a 0.5 s quiet baseline, the host probes
def test_a_flood_on_the_imu_ids_keeps_the_tick_honours_the_duration_and_faults():
    host = probe_host()
    base_hz = measure_idle_tick_rate(0.5)
    s = shim()
    bus = EndlessBus()
    duration = 2.0
    with host:
        summ, took, alive = run_in_thread(lambda: run_on_bus(s, bus, duration_s=duration), duration + 5.0)
    assert not alive, "the loop ignored duration_s under the flood"
    # duration: the loop checks it between any two frames; a tick costs at most budget frames
    # plus half a period, so it ends within one period of the deadline (+ thread join)
    host.check("flooded loop's wall time past its duration", took - duration, ends_within)
    rate = summ.ticks / summ.duration_s
    # at least 90 % of what this host ticks with a quiet bus (measured above), and of nominal if it can
    assert rate >= 0.9 * min(RATE, base_hz), (rate, base_hz, host.text())
    # every tick that ran on time was overloaded (the queue never empties) and counted as such; a
    # late tick has the tokens of the time it missed and may stop at its half-period cap instead
    assert summ.overload_ticks + summ.late_ticks + summ.capped_ticks >= summ.ticks - 1
    assert summ.overload_ticks > summ.ticks / 2 and s.counters["overload_ticks"] == summ.overload_ticks
    # the token bucket starts with one budget and refills one budget per period
    assert summ.frames_received <= summ.budget_frames * (summ.ticks + 2)
    # nothing usable arrived: never VALID, never ALIGNED, and the INS state kept being published
    # on the receive clock (INS_STATE is 0x200)
    assert s.stream_states["imu_sample"] is not StreamState.VALID and s.state is not AlignState.ALIGNED
    assert any(m.arbitration_id == 0x200 for m in bus.sent)


def test_a_flood_during_an_alignment_raises_fault_imu_invalid():
    # The shim aligning (lock-step input first), then the endless flood: overloaded checks are E2E
    # errors, the stream goes INVALID, and after max_invalid_s (0.5 s) the alignment FAULTs.
    import numpy as np

    from dut_helpers import Scene, sample_signals
    scene = Scene(lat=math.radians(45.0), rate_hz=RATE, gyro_weight=1e-8, accel_weight=1e-6)
    s = shim()
    enc = CONTRACT.encoder()
    n = 150  # lock-step up to receive time -0.01 s; the loop's own clock then starts at 0
    for k in range(1, n + 1):
        t = (k - n - 1) / RATE
        for fr in enc.encode_stream("imu_sample", sample_signals(k, scene.counts(np.array([k]))[0])):
            s.on_frame(fr, t)
        s.tick(t)
    assert s.state in (AlignState.COARSE, AlignState.FINE) and s.stream_states["imu_sample"] is StreamState.VALID
    summ, took, alive = run_in_thread(lambda: run_on_bus(s, EndlessBus(), duration_s=1.5), 8.0)
    assert not alive
    assert s.state is AlignState.FAULT and s.fault_bits & FAULT_IMU_INVALID
    assert s.counters["overload_ticks"] > 0


class BurstBus(EndlessBus):
    """Quiet, except for one burst of ``n`` frames queued at once ``at_s`` into the run (a sender
    that was held up by the host sends its backlog)."""

    def __init__(self, n, at_s, **kw):
        super().__init__(**kw)
        self.n, self.at_s, self.t0 = n, at_s, time.monotonic()

    def _recv_internal(self, timeout):
        if self.n > 0 and time.monotonic() - self.t0 >= self.at_s:
            self.n -= 1
            return super()._recv_internal(timeout)[0], True
        if timeout:
            time.sleep(min(timeout, 0.001))
        return None, True


@pytest.mark.slow  # two 1 s loops on the real clock; check keeps the flood during an alignment and the stop event
def test_a_burst_within_the_bucket_is_no_overload_a_longer_one_is():
    # The bucket holds max_invalid_s / dt = 50 budgets (850 frames): a backlog of 40 samples' frames
    # (240, a sender held up for 0.4 s) is read at once, no overload; 5,000 frames at once are more
    # than the bucket can hold, and the ticks during which it ran dry are overloaded.
    s = shim()
    summ, _, alive = run_in_thread(lambda: run_on_bus(s, BurstBus(240, 0.3), duration_s=1.0), 6.0)
    assert not alive and summ.overload_ticks == 0 and summ.frames_received == 240
    s = shim()
    summ, _, alive = run_in_thread(lambda: run_on_bus(s, BurstBus(5000, 0.3), duration_s=1.0), 6.0)
    assert not alive and summ.overload_ticks > 0


def test_the_stop_event_ends_a_flooded_loop_promptly():
    host = probe_host()
    s = shim()
    stop = threading.Event()
    timer = threading.Timer(0.5, stop.set)
    with host:
        timer.start()
        summ, took, alive = run_in_thread(lambda: run_on_bus(s, EndlessBus(), stop_event=stop), 5.0)
        timer.cancel()
    assert not alive and summ.stopped_by == "stop"
    # within the tick under way of the event, which itself comes late by one wake-up at most
    host.check("flooded loop's wall time past its stop event", took - 0.5,
               lambda h: ends_within(h) + 3 * h.late_max_s)
