"""bench.run.lockstep: the one frame loop, on a fake DUT (what it is given, when, in which order)."""

import can

from bench.run.buses import unique_virtual_channel
from bench.run.lockstep import DirectTransport, Step, VirtualBusTransport, run_lockstep, timestamped_steps

RATE = 100.0
DT = 1.0 / RATE


def msg(i, t=0.0):
    return can.Message(arbitration_id=i, data=bytes([i & 0xFF]), timestamp=t, is_extended_id=False)


class FakeDut:
    """Records its calls; each tick returns one frame (ID 0x500 + k) and sends it on ``bus`` if given."""

    def __init__(self, bus=None):
        self.calls = []
        self.bus = bus

    def on_frame(self, frame, now_s):
        self.calls.append(("frame", frame.arbitration_id, round(now_s / DT)))

    def tick(self, now_s):
        k = round(now_s / DT)
        self.calls.append(("tick", k))
        out = [msg(0x500 + k, now_s)]
        if self.bus is not None:
            for f in out:
                self.bus.send(f)
        return out


class Seen:
    def __init__(self):
        self.frames, self.ticks, self.blocks = [], [], []

    def on_frame(self, frame):
        self.frames.append(frame.arbitration_id)

    def on_tick(self, step, dut, out):
        self.ticks.append((step.k, [f.arbitration_id for f in out]))

    def on_block_end(self, step):
        self.blocks.append(step.k)


def test_each_step_delivers_then_ticks_then_observes_the_duts_frames():
    dut, seen = FakeDut(), Seen()
    steps = [Step(1, DT, [msg(1), msg(2)]), Step(2, 2 * DT, [msg(3)], True)]
    stats = run_lockstep(steps, DirectTransport(), dut, (seen,))
    assert dut.calls == [("frame", 1, 1), ("frame", 2, 1), ("tick", 1), ("frame", 3, 2), ("tick", 2)]
    assert seen.frames == [1, 2, 0x501, 3, 0x502]
    assert seen.ticks == [(1, [0x501]), (2, [0x502])] and seen.blocks == [2]
    assert (stats.steps, stats.source_frames, stats.delivered_frames, stats.dut_frames) == (2, 3, 3, 2)


def test_stop_is_asked_before_each_step():
    dut = FakeDut()
    n = iter(range(10))
    stats = run_lockstep((Step(k, k * DT, [msg(k)]) for k in range(1, 6)), DirectTransport(), dut,
                         stop=lambda: next(n) >= 2)
    assert stats.stopped and stats.steps == 2 and dut.calls[-1] == ("tick", 2)


def test_the_virtual_bus_carries_both_ways_and_a_dropped_frame_is_simply_absent():
    ch = unique_virtual_channel("lockstep-test")
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    rx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True, receive_own_messages=True)
    try:
        def send(frames):  # drops ID 2, as a transmitter that ran out of retries would
            for f in frames:
                if f.arbitration_id != 2:
                    tx.send(f)

        dut, seen = FakeDut(bus=rx), Seen()
        stats = run_lockstep([Step(1, DT, [msg(1), msg(2), msg(3)], True)], VirtualBusTransport(send, rx, purge=(tx,)),
                             dut, (seen,))
        assert [c for c in dut.calls if c[0] == "frame"] == [("frame", 1, 1), ("frame", 3, 1)]
        assert seen.frames == [1, 3, 0x501]  # the DUT's frame read back from the bus
        assert stats.delivered_frames == 2 and tx.recv(0) is None  # the sender's copy purged
    finally:
        tx.shutdown()
        rx.shutdown()


def test_timestamped_steps_put_frames_on_their_sample_and_late_ones_on_the_next():
    items = [(3 * DT, msg(1)), (3 * DT, msg(2)), (2 * DT, msg(3)), (5 * DT, msg(0x200)), (5 * DT, msg(4))]
    steps = list(timestamped_steps(items, RATE, skip=lambda f: f.arbitration_id == 0x200, n_samples=7))
    assert [(s.k, [f.arbitration_id for f in s.frames]) for s in steps] == [
        (1, []), (2, []), (3, [1, 2, 3]), (4, []), (5, [4]), (6, []), (7, [])]
    assert all(s.t_s == s.k * DT for s in steps)


def test_timestamped_steps_end_at_the_last_frame_even_a_skipped_one():
    steps = list(timestamped_steps([(DT, msg(1)), (4 * DT, msg(0x200))], RATE, skip=lambda f: f.arbitration_id == 0x200))
    assert [s.k for s in steps] == [1, 2, 3, 4]
    assert list(timestamped_steps([], RATE)) == []


def test_the_loop_replays_a_recording_into_a_dut_exactly_as_replay_does(tmp_path):
    """The replay-into-DUT loop (bench.replay.into_dut.replay_into_shim) and this loop fed by
    timestamped_steps give the DUT the same calls: its INS frames are byte for byte the same.
    A delay fault makes frames arrive late (stamped before the step they reach)."""
    import dbc
    import dut_shim
    from bench.replay.compare import is_ins
    from bench.replay.into_dut import fed_frames, replay_into_shim
    from bench.replay.logs import read_log
    from bench.run import runner, wiring
    from bench.scenario import load_scenario, override

    s = override(load_scenario("paper-fig6-8"), {"run.duration_s": 4.0, "faults": [
        {"kind": "delay", "target": "IMU_GYRO_Y", "start_s": 1.0, "count": 3, "delay_samples": 2},
        {"kind": "drop", "target": "imu_sample", "start_s": 2.0, "count": 2}]})
    runner.run(s, runner.RunOptions(out_dir=tmp_path / "r", plot=False))
    contract = dbc.load("classic")
    cfg = wiring.shim_config(s)
    rate = float(cfg.rate_hz)
    source = read_log(tmp_path / "r" / "frames.log")
    old = replay_into_shim(fed_frames(source, rate, contract), dut_shim.Shim(cfg, contract), rate, contract=contract)

    class Out:
        def __init__(self):
            self.frames = []

        def on_tick(self, step, dut, out):
            self.frames.extend(out)

    got = Out()
    steps = timestamped_steps(fed_frames(source, rate, contract), rate,
                              skip=lambda f: not f.is_error_frame and is_ins(contract, f))
    run_lockstep(steps, DirectTransport(), dut_shim.Shim(cfg, contract), (got,))
    assert len(old) > 300
    assert [(f.arbitration_id, bytes(f.data), f.timestamp) for f in got.frames] == \
           [(f.arbitration_id, bytes(f.data), f.timestamp) for f in old]


class ChattyDut(FakeDut):
    """Also sends on its bus outside its tick (after every third frame it receives): the frames wait
    on the bus's one queue and come out ahead of the next ones."""

    def on_frame(self, frame, now_s):
        super().on_frame(frame, now_s)
        if frame.arbitration_id % 3 == 0:
            self.bus.send(msg(0x600 + frame.arbitration_id, now_s))


class Frames:
    """A frame observer keeping what it saw (as python-can delivered it), one at a time or a batch."""

    def __init__(self, batched: bool):
        self.seen = []
        if batched:
            self.on_frames = lambda fs: self.seen.extend(fs)

    def on_frame(self, frame):
        self.seen.append(frame)


def _wire(f):
    return (f.arbitration_id, bytes(f.data), f.timestamp, f.channel, f.is_rx, f.is_extended_id, f.dlc)


def test_memory_transport_delivers_what_the_virtual_bus_delivers():
    from bench.run.memory import MemoryTransport

    def steps():
        return [Step(k, k * DT, [msg(10 * k + j, k * DT) for j in range(4)], k % 3 == 0) for k in range(1, 10)]

    ch = unique_virtual_channel("lockstep-eq")
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    rx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True, receive_own_messages=True)
    try:
        dut_v, seen_v = ChattyDut(bus=rx), Frames(batched=False)
        stats_v = run_lockstep(steps(), VirtualBusTransport(lambda fs: [tx.send(f) for f in fs], rx, purge=(tx,)),
                               dut_v, (seen_v,))
    finally:
        tx.shutdown()
        rx.shutdown()
    for batched in (False, True):
        counted = []
        mem = MemoryTransport(ch, sent=lambda fs: counted.append(len(fs)))
        dut_m, seen_m = ChattyDut(bus=mem.bus), Frames(batched=batched)
        stats_m = run_lockstep(steps(), mem, dut_m, (seen_m,))
        mem.close()
        assert [_wire(f) for f in seen_m.seen] == [_wire(f) for f in seen_v.seen]
        assert dut_m.calls == dut_v.calls and stats_m == stats_v and sum(counted) == 36
    assert any(f.arbitration_id >= 0x600 for f in seen_v.seen)  # the chatty frames were there to be ordered
