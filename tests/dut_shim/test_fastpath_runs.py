"""Whole in-process runs: the DUT shim against tests/dut_shim/shim_reference.py's straightforward
one, artifacts byte for byte.

Each case runs twice through ``bench.run.runner`` (the same emulator, faults, bus, monitor and
recorder), once with ``dut_shim.Shim`` and once with :class:`ReferenceShim` (``shim_factory``).
The recording (frames.log, the DUT's INS frames among the IMU's), timeline.csv and result.json
must be identical, but for what differs between any two runs: wall-clock fields, artifact paths,
and the virtual channel name error frames carry (it holds the process id).
"""

import json
import re
from pathlib import Path

import pytest

from bench.run import runner
from bench.scenario import load_scenario, override
from shim_reference import ReferenceShim

FAULTS = [
    {"kind": "drop", "target": "all", "start_s": 3.0, "rate": 0.2, "duration_s": 1.0},
    {"kind": "stall", "start_s": 4.5, "duration_s": 0.3},
    {"kind": "duplicate", "target": "all", "start_s": 5.0, "duration_s": 0.3},
    {"kind": "reorder", "target": "IMU_GYRO_X", "start_s": 5.5, "count": 3},
    {"kind": "corrupt", "target": "IMU_ACCEL_Y", "start_s": 6.0, "count": 5},
    {"kind": "corrupt_valid_crc", "target": "IMU_GYRO_X", "start_s": 6.5, "count": 2, "signal": "GyroCountX",
     "offset": 1000},
    {"kind": "jump_counter", "target": "IMU_GYRO_X", "start_s": 7.0, "count": 1, "by": 3},
    {"kind": "wrong_dlc", "target": "IMU_GYRO_Y", "start_s": 7.5, "count": 2},
    {"kind": "error_frames", "start_s": 8.0, "count": 3},
    {"kind": "flood", "start_s": 8.5, "load": 0.05, "duration_s": 0.3},
]
_WALL = ("wall_s", "realtime_factor")


def _scrub(o):
    if isinstance(o, dict):
        return {k: _scrub(v) for k, v in o.items() if k not in _WALL and k != "artifacts"}
    if isinstance(o, list):
        return [_scrub(v) for v in o]
    return o


def _artifacts(tmp: Path, scenario, factory):
    out = tmp / ("ref" if factory else "fast")
    runner.run(scenario, runner.RunOptions(out_dir=out, plot=False, duration_s=12.0, shim_factory=factory))
    log = re.sub(r"imu-bench-\d+-\d+", "CHANNEL", (out / "frames.log").read_text())
    return log, (out / "timeline.csv").read_text(), _scrub(json.loads((out / "result.json").read_text()))


@pytest.mark.slow  # four pairs of 12 s runs
@pytest.mark.parametrize("name,changes", [
    ("paper-fig6-8", {"faults": FAULTS}),
    ("paper-fd", {"faults": [f for f in FAULTS if "IMU_" not in f.get("target", "")]}),
    ("paper-thermal", {"alignment.mode": "kalman", "faults": FAULTS[:3]}),
    ("late-start", {}),
])
def test_runs_with_the_fast_shim_equal_runs_with_the_reference(tmp_path, name, changes):
    s = override(load_scenario(name), changes) if changes else load_scenario(name)
    fast = _artifacts(tmp_path, s, None)
    ref = _artifacts(tmp_path, s, lambda cfg, contract, bus: ReferenceShim(cfg, contract, tx_bus=bus))
    assert fast[0] == ref[0]  # frames.log
    assert fast[1] == ref[1]  # timeline.csv
    assert fast[2] == ref[2]  # result.json
    assert fast[2]["frames"]["ins_received"] > 0
