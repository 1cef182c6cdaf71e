"""BlockMonitor judges a block of frames as Monitor judges them one by one (issue 19).

The frames of a run with every fault kind (read back from its recording), and hand-made oddities
(remote, short and error frames, unknown IDs, a SampleCounter that restarts), go to both monitors:
one frame at a time, and in blocks of several sizes; every count, the timeline rows, the states
and the unwrapped IMU sample index must be equal.
"""

from __future__ import annotations

import copy

import can
import numpy as np
import pytest

import dbc
from bench.run import runner
from bench.run.monitor import Monitor
from bench.run.monitor_block import BlockMonitor
from bench.scenario import load_scenario, override
from tests.bench.test_memory_transport import FAULTS, FAULTS_END_S


def _truth(k):
    return (1e-6 * k, -2e-6 * k, 0.5)


def _feed(frames, contract, blocks):
    rows_a, rows_b = [], []
    a = Monitor(contract, 100.0, _truth, on_row=rows_a.append)
    b = BlockMonitor(contract, 100.0, _truth, on_row=rows_b.append)
    for f in frames:
        a.on_frame(f)
    i = 0
    rng = np.random.default_rng(len(frames))
    while i < len(frames):
        n = int(rng.integers(1, blocks + 1))
        b.on_frames(frames[i:i + n])
        if rng.random() < 0.5:
            b.on_block_end()
        i += n
    a.flush()
    b.flush()
    return a, b, rows_a, rows_b


def _same(a, b, rows_a, rows_b):
    assert b.counts == a.counts
    assert rows_b == rows_a
    assert b.states_seen == a.states_seen and b.k_imu_latest == a.k_imu_latest and b.last_state == a.last_state


@pytest.mark.slow  # one 10 s run with every fault kind, then the monitors over its frames
@pytest.mark.parametrize("layout", dbc.LAYOUTS)
def test_block_monitor_is_the_monitor_over_a_faulted_run(tmp_path, layout):
    s = override(load_scenario("paper-fig6-8"), {"imu.layout": layout, "faults": FAULTS})
    res = runner.run(s, runner.RunOptions(out_dir=tmp_path / "r", plot=False, duration_s=FAULTS_END_S)).to_json()
    frames = list(can.LogReader(res["artifacts"]["log"]))
    contract = dbc.load(layout)
    fed = {blocks: _feed(frames, contract, blocks) for blocks in (1, 7, 5000)}
    for blocks in fed:
        _same(*fed[blocks])
    a = fed[1][0]  # the frame-by-frame monitor (the same in each feed: it sees one frame at a time)
    # the restart and the frames held back (delay, jitter, reorder) send the SampleCounter backwards
    assert a.counts.imu_restarts >= 1 and a.counts.error_frames > 0 and a.counts.unknown_frames > 0


def test_block_monitor_is_the_monitor_over_odd_frames():
    c = dbc.load("classic")
    enc = c.encoder()
    frames = []
    for k in list(range(1, 40)) + list(range(1, 30)):  # the SampleCounter restarts (an IMU restart)
        sig = {"SampleCounter": k, "GyroCountX": k, "GyroCountY": 2 * k, "GyroCountZ": 3, "AccelCountX": 4,
               "AccelCountY": 5, "AccelCountZ": 6}
        frames += enc.encode_stream("imu_sample", sig, timestamp=k / 100.0)
    spec = c.stream_messages("imu_sample")[0]
    odd = copy.copy(frames[10])
    odd.is_remote_frame = True
    short = copy.copy(frames[20])
    short.data = bytearray(frames[20].data[:-1])
    flag = copy.copy(frames[30])
    flag.is_extended_id = 0  # a falsy ID type that is not False
    frames[5:5] = [odd, short, can.Message(is_error_frame=True, check=False),
                   can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x01", check=False), flag]
    assert spec.frame_id == frames[0].arbitration_id
    for blocks in (1, 3, 1000):
        _same(*_feed(frames, c, blocks))
